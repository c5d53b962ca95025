// Set-points and bias through the engine: checked against what the tip's channel can carry and
// what its junction can tunnel before anything changes.

#include <cmath>
#include <stdexcept>
#include <string>

#include "core/engine/array_engine.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {

namespace {

// Loops that read the tunnelling current (or the lock-in on it).
bool reads_current(loop::ZMode m) {
  return m == loop::ZMode::approaching || m == loop::ZMode::constant_current ||
         m == loop::ZMode::switching_over || m == loop::ZMode::constant_didz;
}

}  // namespace

void ArrayEngine::require_tunnelling_bias(Eigen::Index tip, double bias_V, const std::string& what) const {
  if (!(std::abs(bias_V) >= kMinApproachBias_V))
    throw std::invalid_argument(tip_msg(tip, what + ": |bias_V| must be at least " + num_text(kMinApproachBias_V) +
                                                 " V (no tunnelling current to read below it), got " +
                                                 num_text(bias_V)));
}

double ArrayEngine::dc_for_didz_A(Eigen::Index tip, double didz_raw_A) const {
  const double raw_per_A = predicted_didz_raw_A(tip, 1e-9) / 1e-9;
  return raw_per_A > 0.0 ? didz_raw_A / raw_per_A : 0.0;
}

double ArrayEngine::held_current_A(Eigen::Index tip) const {
  check(tip);
  switch (loops_.mode(tip)) {
    case loop::ZMode::withdrawn:
      return 0.0;
    case loop::ZMode::constant_didz: {
      const double dc = dc_for_didz_A(tip, loops_.didz_setpoint_A(tip));
      return dc > 0.0 ? dc : loops_.cc_setpoint_A(tip);
    }
    case loop::ZMode::hold:  // what its loop held when it was put on hold, if known
      return held_dc_A_[tip] > 0.0 ? held_dc_A_[tip] : loops_.cc_setpoint_A(tip);
    default:  // approaching, constant current, switching over
      return loops_.cc_setpoint_A(tip);
  }
}

void ArrayEngine::require_channel_headroom(Eigen::Index tip, double dc_A, double modulation_nm, double others_A,
                                           const std::string& what, bool leaves_its_gap) const {
  const int c = channel_of_[tip];
  double peak_A = dc_A;
  const bool modulated = modulation_nm > 0.0;
  if (modulated) {
    // At the gap that carries dc_A the current swings to dc e^x / I0(x), x = 2 kappa a.
    const double x = nominal_two_kappa_per_nm() * modulation_nm;
    peak_A = dc_A / std::cyl_bessel_i(0.0, x) * std::exp(x);
  }
  double mates_A = others_A;
  for (int j : bank_->topology().tips_on(c))
    if (j != tip) mates_A += held_current_A(j);
  // The channel's current now (notch-filtered, at the last sample) may show more than the
  // mates' set-points say: a held mate carries whatever its gap gives (3.5 nA, counted as its
  // 0.5 nA set-point). Only where this tip's own share is known: a withdrawn one may be the very
  // tip that clips the channel (started too close, which its approach is there to step back), and
  // so may a held one that is approached (the surface rose under it: 9.5 nA of its own had been
  // counted as its withdrawn mates').
  const loop::ZMode own = loops_.mode(tip);
  if (bank_->topology().tips_on(c).size() > 1 && own != loop::ZMode::withdrawn && own != loop::ZMode::approaching &&
      !leaves_its_gap) {
    const double now_A = std::exp(ln_current_A_[tip]) - held_current_A(tip);
    if (std::isfinite(now_A) && now_A > mates_A) mates_A = now_A;
  }
  const double full_A = bank_->adc_full_scale_V() * inv_gain_V_per_A_[c];
  if (!(peak_A + mates_A < 0.8 * full_A)) {
    std::string detail = num_text(peak_A) + " A" + (modulated ? " at the modulation's peaks" : "");
    if (mates_A > 0.0) detail += " plus " + num_text(mates_A) + " A of its channel mates'";
    throw std::invalid_argument(tip_msg(
        tip, what + " would take its channel's current to ~" + detail + ", past 80 % of the ADC's " +
                 num_text(full_A) + " A full scale at this preamp gain: the channel would clip" +
                 (mates_A > 0.0 ? " and blind every tip on it" : " and the tip be withdrawn as crashed") +
                 ". Give a smaller set-point, or a lower preamp gain"));
  }
}

void ArrayEngine::set_cc_setpoint_A(Eigen::Index tip, double setpoint_A) {
  check_idle(tip, "set_cc_setpoint_A");
  const loop::ZMode m = loops_.mode(tip);
  // The range first (the loop bank's message), then the channel where the set-point is held.
  if (!(setpoint_A > 0.0 && setpoint_A < 1e-6))
    throw std::invalid_argument(tip_msg(tip, "constant-current set-point must be in (0, 1 uA), got " +
                                                 num_text(setpoint_A)));
  if (m == loop::ZMode::constant_current || m == loop::ZMode::switching_over || m == loop::ZMode::approaching)
    require_channel_headroom(tip, setpoint_A, modulation_on_[tip] ? tip_mod_nm_[tip] : 0.0, 0.0,
                             "a constant-current set-point of " + num_text(setpoint_A) + " A");
  loops_.set_cc_setpoint_A(tip, setpoint_A);
}

void ArrayEngine::set_didz_setpoint_A(Eigen::Index tip, double setpoint_A) {
  check_idle(tip, "set_didz_setpoint_A");
  if (!(setpoint_A > 0.0 && setpoint_A < 1e-6))
    throw std::invalid_argument(tip_msg(tip, "di/dz set-point must be in (0, 1 uA), got " + num_text(setpoint_A)));
  if (loops_.mode(tip) == loop::ZMode::constant_didz) {
    const double dc = dc_for_didz_A(tip, setpoint_A);
    if (dc > 0.0)
      require_channel_headroom(tip, dc, tip_mod_nm_[tip], 0.0,
                               "a di/dz set-point of " + num_text(setpoint_A) + " A (a DC current of ~" +
                                   num_text(dc) + " A at the nominal barrier)");
  }
  loops_.set_didz_setpoint_A(tip, setpoint_A);
}

void ArrayEngine::set_bias_V(Eigen::Index tip, double bias_V) {
  check_idle(tip, "set_bias_V");
  const loop::ZMode m = loops_.mode(tip);
  // A loop on a junction that carries no current drives the tip into the sample: withdraw or
  // hold it first. (A NaN is the bank's to name.)
  if (reads_current(m) && std::isfinite(bias_V))
    require_tunnelling_bias(tip, bias_V, std::string("set_bias_V while it is ") + loop::to_string(m));
  bank_->set_bias_V(tip, bias_V);  // the bank's own range check
}

void ArrayEngine::enforce_bias_interlock() noexcept {
  for (Eigen::Index k = 0; k < n_; ++k)
    if (reads_current(loops_.mode(k)) && !(std::abs(bank_->bias_V(k)) >= kMinApproachBias_V))
      loops_.fault_withdraw(k, loop::LoopEvent::bias_withdrawn);
}

}  // namespace stmarray::engine
