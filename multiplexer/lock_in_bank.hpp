#pragma once
// Digital lock-in amplifiers, one per tip, stepped together (state as arrays over tips).
//
//   x_ac  = HPF(x)                       first-order AC coupling, cutoff hpf_cutoff_hz
//   X     = LPF(x_ac * sin(w t))         in-phase      -> a/2 cos(theta)
//   Y     = LPF(x_ac * cos(w t))         quadrature    -> a/2 sin(theta)
//   A     = 2 sqrt(X^2 + Y^2),   theta = atan2(Y, X)
//
// for an input a sin(w t + theta). LPF: order 1..8, Butterworth (default) or RC cascade, -3 dB at
// lpf_cutoff_hz. The reference (sin, cos) comes from the caller's OscillatorBank so the same
// phasor drives the modulation. Input: one sample per tip (the sample of the channel that tip
// listens to, V). Output units follow the input (V).

#include <Eigen/Core>
#include <vector>

#include "multiplexer/biquad.hpp"
#include "multiplexer/biquad_cascade_bank.hpp"

namespace stmarray::mux {

struct LockInParams {
  double frequency_hz = 2000.0;   // [paper]
  double lpf_cutoff_hz = 300.0;   // [paper] 300 / 500 / 700 Hz
  int lpf_order = 8;
  LowpassKind lpf_kind = LowpassKind::butterworth;
  double hpf_cutoff_hz = 20.0;    // AC coupling; 0 disables
  void validate(double sample_rate_hz) const;  // throws std::invalid_argument
};

class LockInBank {
 public:
  LockInBank() = default;
  LockInBank(Eigen::Index n_tips, double sample_rate_hz);
  Eigen::Index size() const noexcept { return n_; }
  void configure(Eigen::Index tip, const LockInParams& params);
  const LockInParams& params(Eigen::Index tip) const;
  void reset() noexcept;
  void step(const Eigen::ArrayXd& input, const Eigen::ArrayXd& ref_sin,
            const Eigen::ArrayXd& ref_cos) noexcept;
  const Eigen::ArrayXd& x() const noexcept { return x_; }
  const Eigen::ArrayXd& y() const noexcept { return y_; }
  void amplitude(Eigen::ArrayXd& out) const noexcept;       // 2 sqrt(X^2 + Y^2)
  void log_amplitude(Eigen::ArrayXd& out) const noexcept;   // ln A, floor at ln(1e-300)
  void phase_rad(Eigen::ArrayXd& out) const noexcept;
  // Time for the LPF step response to stay within rel_tol of its final value.
  double settle_time_s(Eigen::Index tip, double rel_tol = 1e-3) const;
  // Complex LPF response at an offset frequency (for rejection predictions and loop models).
  std::complex<double> lpf_response(Eigen::Index tip, double frequency_hz) const;

 private:
  Eigen::Index n_ = 0;
  double fs_ = 1.0;
  std::vector<LockInParams> params_;
  BiquadCascadeBank hpf_, lpf_x_, lpf_y_;
  Eigen::ArrayXd ac_, mx_, my_, x_, y_;
};

}  // namespace stmarray::mux
