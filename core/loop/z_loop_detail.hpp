// Internal to the z-loop bank's sources (z_loop_*.cpp): the per-mode phases and small helpers.
#pragma once

#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>

namespace stmarray::loop::z_loop_detail {

// Approach phases; switch-over phases; withdrawn: soft phase, rate-limited ramp.
inline constexpr std::uint8_t kPhaseExtend = 0, kPhaseRetract = 1, kPhaseCoarse = 2, kPhaseHoldoff = 4,
                               kPhaseNull = 5, kPhaseReturn = 6;
inline constexpr std::uint8_t kPhaseSettle = 0, kPhaseAverage = 1;
inline constexpr std::uint8_t kPhaseSoft = 1, kPhaseRamp = 2;

inline constexpr double kPiD = 3.14159265358979323846;

inline void require(bool ok, const std::string& message) {
  if (!ok) throw std::invalid_argument(message);
}
inline std::int64_t samples_for(double seconds, double fs) {
  return static_cast<std::int64_t>(std::llround(seconds * fs));
}

}  // namespace stmarray::loop::z_loop_detail
