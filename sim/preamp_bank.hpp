#pragma once
// Transimpedance current preamplifier, one per current channel.
//
//   first order:   H(s) = R / (1 + s/w_p)            (out = +R i at DC)
//   second order:  H(s) = R w_p^2 / (s^2 + (w_p/q) s + w_p^2)
//
// Input: the channel's total current (A), held over the sample; output V. Discretised exactly
// by ZOH of the state-space model. Input-referred current noise (white, density
// input_noise_A_per_rtHz, one-sided) is added to the input with variance density^2 * fs / 2.
// Defaults: 1 V/nA, 1.1 kHz, first order [paper, Femto DLPCA-200], 4 fA/sqrt(Hz) [lit].
//
// Sample period T = 1 / sample_rate_hz. step(i[n]) leaves y[n+1] in output_V();
// response_V_per_A() is the exact transfer function of that discrete model, e1^T (zI - Phi)^{-1}
// Gamma at z = e^{jwT} (one-sample delay included; DC value R). At the default 100 kHz the
// noise is 4 fA/rtHz * sqrt(50 kHz) = 0.894 pA rms per sample. A NaN input counts as 0 A.
// Noise draws come from the channel's stream (set_seed; the draws an Rng seeded the same way
// gives); none when disabled or the density is 0.

#include <Eigen/Core>
#include <complex>
#include <cstdint>
#include <vector>

#include "sim/random.hpp"

namespace stmarray::sim {

struct PreampParams {
  double gain_V_per_A = 1e9;
  double cutoff_hz = 1.1e3;
  int order = 1;                   // 1 or 2
  double quality_factor = 0.7071;  // second order only
  double input_noise_A_per_rtHz = 4e-15;
  void validate() const;
};

class PreampBank {
 public:
  PreampBank(Eigen::Index n_channels, double sample_rate_hz);
  void configure(Eigen::Index channel, const PreampParams& params);
  const PreampParams& params(Eigen::Index channel) const;
  // Per-sample standard deviation of the input current noise, density * sqrt(fs / 2) (A).
  double input_noise_sigma_A(Eigen::Index channel) const;
  void set_seed(Eigen::Index channel, std::uint64_t seed);
  void set_noise(bool enabled) noexcept;
  void reset(const Eigen::ArrayXd& current_A);  // steady state of a constant input
  void step(const Eigen::ArrayXd& current_A) noexcept;
  void step(const Eigen::ArrayXd& current_A, Eigen::Index begin, Eigen::Index end) noexcept;  // channels [begin, end)
  const Eigen::ArrayXd& output_V() const noexcept { return out_V_; }
  std::complex<double> response_V_per_A(Eigen::Index channel, double frequency_hz) const;

 private:
  Eigen::Index check(Eigen::Index channel, const char* where) const;

  double sample_rate_hz_;
  bool noise_enabled_ = true;
  std::vector<PreampParams> params_;
  Eigen::ArrayXd out_V_;
  Eigen::ArrayXd s0_, s1_;  // states
  Eigen::ArrayXd p00_, p01_, p10_, p11_, g0_, g1_, noise_sigma_A_;
  RngBank rng_;                                     // one stream per channel
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> noisy_;  // noise_sigma_A_ > 0
  Eigen::ArrayXd draw_;                              // scratch: this sample's draws
};

}  // namespace stmarray::sim
