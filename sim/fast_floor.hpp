#pragma once
// floor / ceil to integers without a libm call. Baseline x86-64 (no SSE4.1 roundsd) compiles
// std::floor to a function call, and the surface takes ~15 floors per sample.
//
//   floor_to_int64(x) = largest integer <= x,   ceil_to_int64(x) = smallest integer >= x
//
// Exact for finite |x| < 2^62 (callers keep coordinates far inside that).

#include <cstdint>

namespace stmarray::sim {

inline std::int64_t floor_to_int64(double x) noexcept {
  const auto i = static_cast<std::int64_t>(x);  // truncates toward zero
  return i - static_cast<std::int64_t>(static_cast<double>(i) > x);
}

inline std::int64_t ceil_to_int64(double x) noexcept {
  const auto i = static_cast<std::int64_t>(x);
  return i + static_cast<std::int64_t>(static_cast<double>(i) < x);
}

inline double floor_fast(double x) noexcept { return static_cast<double>(floor_to_int64(x)); }

}  // namespace stmarray::sim
