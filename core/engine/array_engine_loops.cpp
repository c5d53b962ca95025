// ArrayEngine: the loops' design. Gains designed per tip for its lock-in and actuator, a gain
// schedule along an actuator's range, and the margins a user's gains must leave. The rest of
// the configuration is in array_engine.cpp.
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/engine_stages.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {

ArrayEngine::LoopMargins ArrayEngine::loop_margins(Eigen::Index tip, double ki_V_per_s,
                                                   double omega_c_rad_s, bool didz) const {
  // The open loop, as the sampled loop sees it: PI (k_i / s + k_p) x 2 kappa x the actuator's
  // response (scaled to its largest nm per V, where the schedule's gains are) x what the loop
  // senses (di/dz: the lock-in LPFs on the envelope; constant current: the preamp) x one
  // sample's delay. Phase margin at the first crossover; gain margin at every -180 deg.
  const int c = channel_of_[tip];
  const double two_kappa = nominal_two_kappa_per_nm();
  const std::complex<double> z0 = bank_->z_response_nm_per_V(tip, 1e-3);
  const double g_scale = std::abs(z0) > 0.0 ? z_gain_nm_per_V_[tip] / std::abs(z0) : 0.0;
  const std::complex<double> pre0 = bank_->current_response_V_per_A(c, 1e-3);
  LoopMargins m;
  constexpr int kPoints = 1200;
  const double f_lo = 1e-2, f_hi = 0.45 * fs_;
  double phase_prev = 0.0, unwrapped = 0.0;
  bool crossed = false;
  double mag_prev = 0.0;
  for (int i = 0; i < kPoints; ++i) {
    const double f = f_lo * std::pow(f_hi / f_lo, i / (kPoints - 1.0));
    const double w = kTwoPi * f;
    const std::complex<double> j(0.0, 1.0);
    const std::complex<double> pi = ki_V_per_s / (j * w) + ki_V_per_s / omega_c_rad_s;
    const std::complex<double> sense =
        didz ? lock_in_.lpf_response(tip, f) : bank_->current_response_V_per_A(c, f) / pre0;
    const std::complex<double> L = pi * two_kappa * g_scale * bank_->z_response_nm_per_V(tip, f) *
                                   sense * std::exp(-j * w / fs_);
    const double mag = std::abs(L);
    double ph = std::arg(L);
    if (i == 0) {
      unwrapped = ph;
    } else {
      double d = ph - phase_prev;
      while (d > kTwoPi / 2) d -= kTwoPi;
      while (d < -kTwoPi / 2) d += kTwoPi;
      const double before = unwrapped;
      unwrapped += d;
      // Each pass through -180 deg (mod 360): the gain there must leave a margin.
      const double k_before = std::floor((before + kTwoPi / 2) / kTwoPi);
      const double k_after = std::floor((unwrapped + kTwoPi / 2) / kTwoPi);
      if (k_after != k_before) m.gain_margin = std::min(m.gain_margin, 1.0 / std::max(mag, mag_prev));
    }
    if (!crossed && mag < 1.0 && i > 0) {
      crossed = true;
      m.crossover_hz = f;
      double pm = std::fmod(unwrapped + kTwoPi / 2, kTwoPi);  // 180 deg + phase, in [0, 360)
      if (pm < 0) pm += kTwoPi;
      m.phase_margin_deg = pm * 360.0 / kTwoPi;
      if (m.phase_margin_deg > 180.0) m.phase_margin_deg -= 360.0;
    }
    phase_prev = ph;
    mag_prev = mag;
  }
  if (!crossed) m.phase_margin_deg = -180.0;  // never below 1: no loop a sampler can hold
  return m;
}

void ArrayEngine::set_gains(Eigen::Index tip, const loop::LoopGains& gains) {
  check_idle(tip, "set_gains");
  gains.validate();
  // A loop the sampled controller cannot hold is refused, not run (1e9 V/s engaged one tip and
  // blinded its whole shared channel; 3x the designed di/dz gain crashed a piezotube tip).
  constexpr double kMinPhaseMarginDeg = 20.0, kMinGainMargin = 1.5;
  const loop::LoopGains designed = designed_gains(tip);
  const auto check_ki = [&](const char* name, double ki, double designed_ki, bool didz) {
    const LoopMargins m = loop_margins(tip, ki, gains.omega_c_rad_s, didz);
    if (m.phase_margin_deg < kMinPhaseMarginDeg || m.gain_margin < kMinGainMargin)
      throw std::invalid_argument(tip_msg(
          tip, std::string(name) + " = " + num_text(ki) + " V/s with omega_c_rad_s = " +
                   num_text(gains.omega_c_rad_s) + " leaves the " + (didz ? "di/dz" : "constant-current") +
                   " loop a phase margin of " + num_text(m.phase_margin_deg) + " deg at " +
                   num_text(m.crossover_hz) + " Hz and a gain margin of " + num_text(m.gain_margin) +
                   "x (at least " + num_text(kMinPhaseMarginDeg) + " deg and " + num_text(kMinGainMargin) +
                   "x needed: the loop would ring or run away); the designed gain is " +
                   num_text(designed_ki) + " V/s"));
  };
  check_ki("cc_ki_V_per_s", gains.cc_ki_V_per_s, designed.cc_ki_V_per_s, false);
  check_ki("didz_ki_V_per_s", gains.didz_ki_V_per_s, designed.didz_ki_V_per_s, true);
  loops_.set_gains(tip, gains);
}

void ArrayEngine::schedule_gains(Eigen::Index k) {
  // The gains are designed at the actuator's largest nm per V (stable everywhere); where it
  // moves less per volt, the schedule raises them by g_max / g(u), so the loops keep their
  // designed crossover along the range. An electrostatic actuator's g grows with the voltage:
  // near full retraction it is ~60x below its peak, and a loop designed at the peak took
  // 0.26 s instead of 5 ms to follow a set-point step. The boost is capped where g(u) -> 0.
  // An actuator with one g everywhere gets no schedule (and the same bits as without).
  constexpr int P = loop::PiBank::kSchedulePoints;
  static_assert(P == stages::kModScalePoints, "one sensitivity grid for both tables");
  constexpr double kMaxGainBoost = 100.0;
  const std::vector<double> g = sensitivity_grid(k);
  const double g_max = z_gain_nm_per_V_[k];
  if (!(g_max > 0.0)) return;
  // One sensitivity to within rounding (a linear actuator's finite differences differ in the
  // last bits): no schedule, so the loops run as they would without one, bit for bit.
  const double g_min = *std::min_element(g.begin(), g.end());
  std::array<double, P> s{};
  s.fill(1.0);
  if (!(g_min > g_max * (1.0 - 1e-9)))
    for (int i = 0; i < P; ++i) {
      const double gi = g[static_cast<std::size_t>(i)];
      s[static_cast<std::size_t>(i)] = gi > g_max / kMaxGainBoost ? g_max / gi : kMaxGainBoost;
    }
  loops_.set_gain_schedule(k, s.data());
}

loop::LoopGains ArrayEngine::designed_gains(Eigen::Index tip) const {
  check(tip);
  const double two_kappa = nominal_two_kappa_per_nm();
  const double g = two_kappa * z_gain_nm_per_V_[tip];
  loop::LoopGains out;
  out.cc_ki_V_per_s = loop::design_ki_for_crossover(config_.cc_crossover_hz, g);
  out.didz_ki_V_per_s = loop::design_ki_for_crossover(designed_crossover_hz(tip), g);
  return out;
}

double ArrayEngine::designed_crossover_hz(Eigen::Index tip) const {
  if (config_.didz_crossover_hz > 0.0) return config_.didz_crossover_hz;
  const mux::LockInParams& p = lock_in_.params(tip);
  return 0.85 * mux::lpf_phase_lag_frequency_hz(p.lpf_kind, p.lpf_order, p.lpf_cutoff_hz, fs_);
}

}  // namespace stmarray::engine
