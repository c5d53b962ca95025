#include "sim/noise.hpp"

#include <cmath>

#include "sim/units.hpp"

namespace stmarray::sim {

double white_noise_sigma(double one_sided_psd, double sample_rate_hz) noexcept {
  const double s = one_sided_psd > 0.0 ? one_sided_psd : 0.0;
  const double fs = sample_rate_hz > 0.0 ? sample_rate_hz : 0.0;
  return std::sqrt(s * fs * 0.5);
}

double shot_noise_sigma_A(double current_A, double sample_rate_hz) noexcept {
  return white_noise_sigma(2.0 * kElementaryCharge_C * std::abs(current_A), sample_rate_hz);
}

}  // namespace stmarray::sim
