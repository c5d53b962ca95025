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
// listens to, V). Output units follow the input (V). Sample period T = 1 / sample_rate_hz.
//
// The AC coupling shifts a tone at frequency_hz by the HPF's phase (atan(f_hp / f), 10 mrad for
// 20 Hz at 2 kHz) and scales it by |H_hp(f)|; X and Y are corrected for both at frequency_hz, so
// a tone at the reference frequency reads exactly a/2 cos(theta), a/2 sin(theta). The reference
// passed to step() must therefore run at params(tip).frequency_hz.
//
// A component at f_ref + d reaches X + jY scaled by H_lpf(d) (d may be negative; |H| is even);
// in particular the mixer's own image at 2 f_ref leaves a ripple of relative size |H_lpf(2 f_ref)|
// on A.

#include <Eigen/Core>
#include <complex>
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
  // Throws std::invalid_argument: 0 < frequency_hz < fs/2, order 1..8, 0 < lpf_cutoff_hz < fs/2,
  // hpf_cutoff_hz == 0 or 0 < hpf_cutoff_hz < fs/2.
  void validate(double sample_rate_hz) const;
};

class LockInBank {
 public:
  static constexpr int kMaxLpfSections = 8;  // rc_cascade order 8

  LockInBank() = default;
  // Every tip starts configured with `initial` (validated against sample_rate_hz; the defaults
  // need fs > 4 kHz, pass other initial params for slower rates).
  LockInBank(Eigen::Index n_tips, double sample_rate_hz, const LockInParams& initial = {});
  Eigen::Index size() const noexcept { return n_; }
  double sample_rate_hz() const noexcept { return fs_; }
  // Validates params and zeroes that tip's filter state.
  void configure(Eigen::Index tip, const LockInParams& params);
  const LockInParams& params(Eigen::Index tip) const;
  void reset() noexcept;
  // All arrays have size() entries. Never allocates.
  void step(const Eigen::ArrayXd& input, const Eigen::ArrayXd& ref_sin,
            const Eigen::ArrayXd& ref_cos) noexcept;
  // Tips [begin, end) only (threads own disjoint ranges).
  void step(const Eigen::ArrayXd& input, const Eigen::ArrayXd& ref_sin, const Eigen::ArrayXd& ref_cos,
            Eigen::Index begin, Eigen::Index end) noexcept;
  const Eigen::ArrayXd& x() const noexcept { return x_; }
  const Eigen::ArrayXd& y() const noexcept { return y_; }
  // out is resized to size() (no allocation when it already has that size).
  void amplitude(Eigen::ArrayXd& out) const noexcept;       // 2 sqrt(X^2 + Y^2)
  void log_amplitude(Eigen::ArrayXd& out) const noexcept;   // ln A, floor at ln(1e-300)
  void phase_rad(Eigen::ArrayXd& out) const noexcept;
  // Time for the LPF step response to stay within rel_tol of its final value.
  double settle_time_s(Eigen::Index tip, double rel_tol = 1e-3) const;
  // The LPF cascade's response to a unit step from rest, one value per sample, up to the last
  // sample outside rel_tol of 1 (settle_time_s's samples); 1 from there on.
  std::vector<double> step_response(Eigen::Index tip, double rel_tol) const;
  // Complex LPF response at an offset frequency (for rejection predictions and loop models).
  std::complex<double> lpf_response(Eigen::Index tip, double frequency_hz) const;
  const std::vector<Biquad>& lpf_sections(Eigen::Index tip) const;

 private:
  void check_tip(Eigen::Index tip, const char* who) const;

  Eigen::Index n_ = 0;
  double fs_ = 1.0;
  std::vector<LockInParams> params_;
  std::vector<std::vector<Biquad>> lpf_sections_;
  BiquadCascadeBank hpf_, lpf_x_, lpf_y_;
  Eigen::ArrayXd ac_, mx_, my_, x_, y_;
  Eigen::ArrayXd corr_re_, corr_im_;  // 1 / H_hpf(frequency_hz), per tip
};

}  // namespace stmarray::mux
