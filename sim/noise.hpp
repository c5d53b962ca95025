#pragma once
// White-noise bookkeeping: a one-sided PSD S (unit^2/Hz) sampled at fs has per-sample
// standard deviation sqrt(S * fs / 2).
//
//   shot noise of a current i:   S = 2 e |i|            -> sigma = sqrt(e |i| fs)
//   preamp input current noise:  S = density^2         -> sigma = density * sqrt(fs / 2)
//
// Negative PSDs, rates or NaN give 0 (never NaN); shot noise uses |i| so either bias sign works.

namespace stmarray::sim {

double white_noise_sigma(double one_sided_psd, double sample_rate_hz) noexcept;
double shot_noise_sigma_A(double current_A, double sample_rate_hz) noexcept;

}  // namespace stmarray::sim
