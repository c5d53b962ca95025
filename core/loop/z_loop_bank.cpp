#include "core/loop/z_loop_bank.hpp"
#include "core/loop/z_loop_detail.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::loop {

using namespace z_loop_detail;

const char* to_string(ZMode m) noexcept {
  switch (m) {
    case ZMode::withdrawn: return "withdrawn";
    case ZMode::approaching: return "approaching";
    case ZMode::constant_current: return "constant_current";
    case ZMode::switching_over: return "switching_over";
    case ZMode::constant_didz: return "constant_didz";
    case ZMode::hold: return "hold";
  }
  return "unknown";
}

const char* to_string(TipStatus s) noexcept {
  switch (s) {
    case TipStatus::idle: return "idle";
    case TipStatus::tracking: return "tracking";
    case TipStatus::saturated: return "saturated";
    case TipStatus::tip_crash: return "tip_crash";
    case TipStatus::pull_in: return "pull_in";
    case TipStatus::fault: return "fault";
    case TipStatus::approaching: return "approaching";
    case TipStatus::channel_blinded: return "channel_blinded";
  }
  return "unknown";
}

const char* to_string(LoopEvent e) noexcept {
  switch (e) {
    case LoopEvent::none: return "none";
    case LoopEvent::tunnelling_detected: return "tunnelling_detected";
    case LoopEvent::coarse_step: return "coarse_step";
    case LoopEvent::engage_window_exceeded: return "engage_window_exceeded";
    case LoopEvent::engage_window_undershot: return "engage_window_undershot";
    case LoopEvent::bias_withdrawn: return "bias_withdrawn";
    case LoopEvent::approach_failed_too_close: return "approach_failed_too_close";
    case LoopEvent::approach_failed: return "approach_failed";
    case LoopEvent::switch_over_done: return "switch_over_done";
    case LoopEvent::crash_withdrawn: return "crash_withdrawn";
    case LoopEvent::pull_in_withdrawn: return "pull_in_withdrawn";
    case LoopEvent::withdrawn: return "withdrawn";
    case LoopEvent::blinded_withdrawn: return "blinded_withdrawn";
  }
  return "unknown";
}

void LoopGains::validate() const {
  require(std::isfinite(cc_ki_V_per_s) && cc_ki_V_per_s > 0,
          "gains: cc_ki_V_per_s must be > 0, got " + num_text(cc_ki_V_per_s));
  require(std::isfinite(didz_ki_V_per_s) && didz_ki_V_per_s > 0,
          "gains: didz_ki_V_per_s must be > 0, got " + num_text(didz_ki_V_per_s));
  require(std::isfinite(omega_c_rad_s) && omega_c_rad_s > 0,
          "gains: omega_c_rad_s must be > 0, got " + num_text(omega_c_rad_s));
}

void SwitchOverParams::validate() const {
  require(std::isfinite(settle_s) && settle_s >= 0, "switch-over: settle_s must be >= 0");
  require(std::isfinite(average_s) && average_s > 0, "switch-over: average_s must be > 0");
}

void SafetyParams::validate() const {
  require(std::isfinite(crash_ln_margin) && crash_ln_margin > 0,
          "safety: crash_ln_margin must be > 0");
  require(crash_samples >= 1, "safety: crash_samples must be >= 1");
}

ZLoopBank::ZLoopBank(Eigen::Index n, double fs, double u_min_V, double u_max_V)
    : fs_(fs), u_min_(u_min_V), u_max_(u_max_V), pi_(n, fs) {
  require(n >= 1, "ZLoopBank: n must be >= 1");
  require(fs > 0, "ZLoopBank: sample rate must be > 0");
  require(u_min_V < u_max_V, "ZLoopBank: u_min_V must be below u_max_V");
  gains_.assign(n, LoopGains{});
  approach_.assign(n, ApproachParams{});
  switch_.assign(n, SwitchOverParams{});
  crash_margin_ = Eigen::ArrayXd::Constant(n, SafetyParams{}.crash_ln_margin);
  crash_samples_ = Eigen::ArrayXi::Constant(n, SafetyParams{}.crash_samples);
  mode_ = status_ = event_ = phase_ = active_ = modulation_ = hold_mod_ = shares_channel_ = MaskArray::Zero(n);
  u_ = Eigen::ArrayXd::Constant(n, u_min_);
  ln_fast_until_ = Eigen::ArrayXd::Constant(n, -std::numeric_limits<double>::infinity());
  pending_step_nm_ = Eigen::ArrayXd::Zero(n);
  null_u_ = Eigen::ArrayXd::Constant(n, u_min_);
  channel_ = Eigen::ArrayXi::Zero(n);
  unclipped_run_ = Eigen::ArrayXi::Constant(n, 1 << 30);
  clip_tried_ = clip_stepping_ = null_flag_ = null_pending_ = MaskArray::Zero(n);
  fast_gain_ = fast_growth_ = Eigen::ArrayXd::Ones(n);
  clip_leader_.assign(1, -1);
  clip_busy_.assign(1, 0);
  error_ = ln_sum_ = hold_u_ = soft_u0_ = soft_travel_ = retract_fast_V_ = retract_step_V_ =
      Eigen::ArrayXd::Zero(n);
  ln_cc_sp_ = Eigen::ArrayXd::Constant(n, std::log(0.5e-9));
  ln_dz_sp_ = Eigen::ArrayXd::Constant(n, std::log(0.165e-9));
  timer_ = event_sample_ = count_ = Eigen::Array<std::int64_t, Eigen::Dynamic, 1>::Zero(n);
  coarse_steps_ = crash_count_ = sat_count_ = Eigen::ArrayXi::Zero(n);
  for (Eigen::Index k = 0; k < n; ++k) configure_pi(k, gains_[k].cc_ki_V_per_s);
  glide_path_.assign(static_cast<std::size_t>(n), {});
  glide_next_.assign(static_cast<std::size_t>(n), 0);
}

void ZLoopBank::check(Eigen::Index k) const {
  if (k < 0 || k >= size())
    throw std::out_of_range("tip index " + std::to_string(k) + " out of range [0, " +
                            std::to_string(size()) + ")");
}

void ZLoopBank::configure_pi(Eigen::Index k, double ki) {
  PiParams p;
  p.ki_V_per_s = ki;
  p.omega_c_rad_s = gains_[k].omega_c_rad_s;
  p.u_min_V = u_min_;
  p.u_max_V = u_max_;
  pi_.configure(k, p);
}

void ZLoopBank::set_gains(Eigen::Index k, const LoopGains& g) {
  check(k);
  g.validate();
  const LoopGains& now = gains_[k];
  if (g.cc_ki_V_per_s == now.cc_ki_V_per_s && g.didz_ki_V_per_s == now.didz_ki_V_per_s &&
      g.omega_c_rad_s == now.omega_c_rad_s)
    return;  // the same gains: the running integrator is left as it is
  gains_[k] = g;
  // Reconfigure the running controller without a bump: keep u, re-preset the integrator.
  const ZMode m = mode(k);
  const double ki = (m == ZMode::constant_didz) ? g.didz_ki_V_per_s : g.cc_ki_V_per_s;
  configure_pi(k, ki);
  pi_.preset(k, u_[k], error_[k]);
}

void ZLoopBank::set_gain_schedule(Eigen::Index k, const double* factors) {
  check(k);
  // A running controller takes the new schedule without a bump: keep u, re-preset.
  pi_.set_schedule(k, u_min_, u_max_, factors);
  pi_.preset(k, u_[k], error_[k]);
}

void ZLoopBank::set_safety(Eigen::Index k, const SafetyParams& p) {
  check(k);
  p.validate();
  crash_margin_[k] = p.crash_ln_margin;
  crash_samples_[k] = p.crash_samples;
}

SafetyParams ZLoopBank::safety(Eigen::Index k) const {
  check(k);
  SafetyParams p;
  p.crash_ln_margin = crash_margin_[k];
  p.crash_samples = crash_samples_[k];
  return p;
}

void ZLoopBank::set_cc_setpoint_A(Eigen::Index k, double sp) {
  check(k);
  require(std::isfinite(sp) && sp > 0 && sp < 1e-6,
          "constant-current set-point must be in (0, 1 uA), got " + num_text(sp));
  ln_cc_sp_[k] = std::log(sp);
}

void ZLoopBank::set_didz_setpoint_A(Eigen::Index k, double sp) {
  check(k);
  require(std::isfinite(sp) && sp > 0 && sp < 1e-6,
          "di/dz set-point (raw lock-in amplitude) must be in (0, 1 uA), got " + num_text(sp));
  ln_dz_sp_[k] = std::log(sp);
  glide_path_[static_cast<std::size_t>(k)].clear();
}

double ZLoopBank::cc_setpoint_A(Eigen::Index k) const {
  check(k);
  return std::exp(ln_cc_sp_[k]);
}
double ZLoopBank::didz_setpoint_A(Eigen::Index k) const {
  check(k);
  if (gliding(k)) return std::exp(glide_path_[static_cast<std::size_t>(k)].back());
  return std::exp(ln_dz_sp_[k]);
}

void ZLoopBank::begin_switch_over(Eigen::Index k, const SwitchOverParams& p) {
  check(k);
  p.validate();
  if (mode(k) != ZMode::constant_current)
    throw std::logic_error("switch-over needs the tip in constant_current mode; tip " +
                           std::to_string(k) + " is " + to_string(mode(k)));
  switch_[k] = p;
  mode_[k] = static_cast<std::uint8_t>(ZMode::switching_over);
  phase_[k] = kPhaseSettle;
  timer_[k] = samples_for(p.settle_s, fs_);
  ln_sum_[k] = 0.0;
  count_[k] = 0;
}

void ZLoopBank::engage_constant_current(Eigen::Index k, double ln_current_now) {
  check(k);
  configure_pi(k, gains_[k].cc_ki_V_per_s);
  const double e0 = ln_cc_sp_[k] - ln_current_now;
  pi_.preset(k, u_[k], e0);
  mode_[k] = static_cast<std::uint8_t>(ZMode::constant_current);
  status_[k] = static_cast<std::uint8_t>(TipStatus::tracking);
  crash_count_[k] = 0;
}

void ZLoopBank::engage_didz(Eigen::Index k, double ln_didz_now) {
  check(k);
  configure_pi(k, gains_[k].didz_ki_V_per_s);
  const double e0 = ln_dz_sp_[k] - ln_didz_now;
  pi_.preset(k, u_[k], e0);
  mode_[k] = static_cast<std::uint8_t>(ZMode::constant_didz);
  status_[k] = static_cast<std::uint8_t>(TipStatus::tracking);
  crash_count_[k] = 0;
}

void ZLoopBank::hold(Eigen::Index k) noexcept {
  error_[k] = 0.0;  // no loop, no error (the record would keep the last one)
  hold_u_[k] = u_[k];
  hold_mod_[k] = modulation_[k];
  mode_[k] = static_cast<std::uint8_t>(ZMode::hold);
  status_[k] = static_cast<std::uint8_t>(TipStatus::idle);
}

void ZLoopBank::hold(Eigen::Index k, bool modulation_on) noexcept {
  hold(k);
  hold_mod_[k] = modulation_on ? 1 : 0;
}

void ZLoopBank::hold_at(Eigen::Index k, double u_V, bool modulation_on) noexcept {
  u_[k] = std::min(std::max(u_V, u_min_), u_max_);
  hold(k, modulation_on);
}

void ZLoopBank::withdraw(Eigen::Index k) noexcept { withdraw(k, 0.0, 0.0); }

void ZLoopBank::withdraw(Eigen::Index k, double soft_travel_V, double soft_time_s) noexcept {
  mode_[k] = static_cast<std::uint8_t>(ZMode::withdrawn);
  error_[k] = 0.0;
  const auto s = static_cast<TipStatus>(status_[k]);
  if (s != TipStatus::tip_crash && s != TipStatus::pull_in && s != TipStatus::fault &&
      s != TipStatus::channel_blinded)
    status_[k] = static_cast<std::uint8_t>(TipStatus::idle);
  const std::int64_t n = samples_for(soft_time_s, fs_);
  if (soft_travel_V > 0.0 && n > 0 && u_[k] > u_min_) {
    soft_u0_[k] = u_[k];
    soft_travel_[k] = soft_travel_V;
    // The tone stays on while the tip retracts: its amplitude then fades with the current
    // (smoothly) instead of stopping at once, which would splatter into neighbouring passbands.
    hold_mod_[k] = modulation_[k];
    timer_[k] = n;
    count_[k] = n;  // total length of the soft phase
    phase_[k] = kPhaseSoft;
  } else if (retract_step_V_[k] > 0.0 && u_[k] > u_min_) {
    phase_[k] = kPhaseRamp;  // rate-limited from where the tip is
  } else {
    phase_[k] = 0;
    u_[k] = u_min_;
  }
  event_[k] = static_cast<std::uint8_t>(LoopEvent::withdrawn);
  event_sample_[k] = sample_;
}

void ZLoopBank::set_retraction(Eigen::Index k, double fast_V, double rate_V_per_s) {
  check(k);
  if (!(fast_V >= 0.0 && std::isfinite(fast_V)) || !(rate_V_per_s >= 0.0 && std::isfinite(rate_V_per_s)))
    throw std::invalid_argument("retraction: fast_V and rate_V_per_s must be finite and >= 0, got " +
                                num_text(fast_V) + " and " + num_text(rate_V_per_s));
  retract_fast_V_[k] = fast_V;
  retract_step_V_[k] = rate_V_per_s / fs_;
}

void ZLoopBank::set_shares_channel(Eigen::Index k, bool shared) {
  check(k);
  shares_channel_[k] = shared ? 1 : 0;
}

void ZLoopBank::set_channel(Eigen::Index k, int channel) {
  check(k);
  require(channel >= 0, "set_channel: channel must be >= 0, got " + std::to_string(channel));
  channel_[k] = channel;
  if (static_cast<std::size_t>(channel) >= clip_leader_.size()) {
    clip_leader_.resize(static_cast<std::size_t>(channel) + 1, -1);
    clip_busy_.resize(static_cast<std::size_t>(channel) + 1, 0);
  }
}

void ZLoopBank::clear_fault(Eigen::Index k) noexcept {
  if (mode(k) == ZMode::withdrawn) status_[k] = static_cast<std::uint8_t>(TipStatus::idle);
}

bool ZLoopBank::retracting(Eigen::Index k) const noexcept {
  // The ramp, or a soft phase that will end in one; a soft phase alone may be cut short.
  return mode(k) == ZMode::withdrawn && u_[k] > u_min_ && retract_step_V_[k] > 0.0 &&
         (phase_[k] == kPhaseRamp || phase_[k] == kPhaseSoft);
}

bool ZLoopBank::busy(Eigen::Index k) const noexcept {
  const ZMode m = mode(k);
  return m == ZMode::approaching || m == ZMode::switching_over;
}

void ZLoopBank::fault_withdraw(Eigen::Index k, LoopEvent why) noexcept {
  if (k < 0 || k >= size()) return;
  trip(k, TipStatus::fault, why, sample_);
  active_[k] = 0;
}

void ZLoopBank::trip(Eigen::Index k, TipStatus status, LoopEvent event,
                     std::int64_t now) noexcept {
  mode_[k] = static_cast<std::uint8_t>(ZMode::withdrawn);
  error_[k] = 0.0;
  status_[k] = static_cast<std::uint8_t>(status);
  event_[k] = static_cast<std::uint8_t>(event);
  event_sample_[k] = now;
  if (retract_step_V_[k] > 0.0 && status != TipStatus::pull_in) {
    // Out of tunnelling at once, the rest of the way at the rate the neighbours can follow (a
    // pulled-in electrostatic actuator must be released at once).
    u_[k] = std::max(u_min_, u_[k] - retract_fast_V_[k]);
    phase_[k] = u_[k] > u_min_ ? kPhaseRamp : 0;
  } else {
    phase_[k] = 0;  // a trip retracts at once
    u_[k] = u_min_;
  }
}

void ZLoopBank::step(const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
                     const MaskArray& channel_saturated, const MaskArray& bank_fault,
                     Eigen::ArrayXd& u_V, MaskArray& modulation_on,
                     Eigen::ArrayXd& coarse_request_nm) noexcept {
  step(ln_current_A, ln_didz_A, channel_saturated, bank_fault, u_V, modulation_on, coarse_request_nm, 0,
       size());
  end_sample();
}

void ZLoopBank::step(const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
                     const MaskArray& channel_saturated, const MaskArray& bank_fault,
                     Eigen::ArrayXd& u_V, MaskArray& modulation_on, Eigen::ArrayXd& coarse_request_nm,
                     Eigen::Index begin, Eigen::Index end, std::int64_t ahead) noexcept {
  const std::int64_t now = sample_ + ahead;
  if (any_glide_) step_glides(begin, end);
  if (step_steady_didz(ln_didz_A, channel_saturated, bank_fault, u_V, modulation_on,
                       coarse_request_nm, begin, end))
    return;
  choose_clip_suspects(ln_didz_A, begin, end);
  for (Eigen::Index k = begin; k < end; ++k) {
    coarse_request_nm[k] = 0.0;
    active_[k] = 0;
    const ZMode m = static_cast<ZMode>(mode_[k]);

    if (bank_fault[k] && m != ZMode::withdrawn) {
      trip(k, TipStatus::pull_in, LoopEvent::pull_in_withdrawn, now);
      continue;
    }

    // Which signal is this tip's own? Tone when di/dz is engaged or detection is by tone.
    const bool tone = m == ZMode::constant_didz ||
                      (m == ZMode::approaching && approach_[k].detection == Detection::tone);
    const bool engaged = m == ZMode::constant_current || m == ZMode::switching_over ||
                         m == ZMode::constant_didz || m == ZMode::approaching;
    // An approaching tip below its engage window is as far back as its actuator goes: a signal
    // far above the set-point there means it started too close (the sweep steps it back), and
    // withdrawing it would not move it.
    const bool too_close_possible = m == ZMode::approaching && u_[k] < approach_[k].min_engage_u_V;
    unclipped_run_[k] = channel_saturated[k] ? 0 : std::min(unclipped_run_[k] + 1, 1 << 30);
    if (engaged) {
      sat_count_[k] = channel_saturated[k] ? sat_count_[k] + 1 : 0;
      const double over = tone ? ln_didz_A[k] - ln_dz_sp_[k] : ln_current_A[k] - ln_cc_sp_[k];
      bool crash = over > crash_margin_[k];
      if (!tone && channel_saturated[k]) crash = true;
      crash_count_[k] = crash && !too_close_possible ? crash_count_[k] + 1 : 0;
      if (crash_count_[k] >= crash_samples_[k]) {
        trip(k, TipStatus::tip_crash, LoopEvent::crash_withdrawn, now);
        continue;
      }
      // A long-clipped channel blinds the lock-ins too.
      if (tone && !too_close_possible && sat_count_[k] >= kBlindSaturationSamples) {
        trip(k, shares_channel_[k] ? TipStatus::channel_blinded : TipStatus::tip_crash,
             LoopEvent::blinded_withdrawn, now);
        continue;
      }
    }

    switch (m) {
      case ZMode::withdrawn:
        if (phase_[k] == kPhaseSoft && timer_[k] > 0) {
          // Soft retraction: raised-cosine in u over the first soft_travel (continuous slope at
          // both ends), then the jump to full retraction once the tip no longer tunnels.
          --timer_[k];
          const double s = 1.0 - static_cast<double>(timer_[k]) / static_cast<double>(count_[k]);
          u_[k] = std::max(u_min_, soft_u0_[k] - soft_travel_[k] * 0.5 * (1.0 - std::cos(kPiD * s)));
        } else if (retract_step_V_[k] > 0.0 && (phase_[k] == kPhaseSoft || phase_[k] == kPhaseRamp) &&
                   u_[k] > u_min_) {
          // Rate-limited retraction (set_retraction): a straight ramp down to u_min.
          phase_[k] = kPhaseRamp;
          u_[k] = std::max(u_min_, u_[k] - retract_step_V_[k]);
        } else {
          phase_[k] = 0;
          u_[k] = u_min_;
        }
        break;
      case ZMode::hold:
        u_[k] = hold_u_[k];
        break;
      case ZMode::approaching:
        step_approach(k, ln_current_A, ln_didz_A, channel_saturated, coarse_request_nm, now);
        break;
      case ZMode::constant_current:
        error_[k] = ln_cc_sp_[k] - ln_current_A[k];
        active_[k] = 1;
        break;
      case ZMode::switching_over: {
        error_[k] = ln_cc_sp_[k] - ln_current_A[k];
        active_[k] = 1;
        if (phase_[k] == kPhaseSettle) {
          if (--timer_[k] <= 0) {
            phase_[k] = kPhaseAverage;
            timer_[k] = std::max<std::int64_t>(1, samples_for(switch_[k].average_s, fs_));
            ln_sum_[k] = 0.0;
            count_[k] = 0;
          }
        } else {
          ln_sum_[k] += ln_didz_A[k];
          ++count_[k];
          if (--timer_[k] <= 0) {
            ln_dz_sp_[k] = ln_sum_[k] / static_cast<double>(count_[k]);
            // Bumpless swap: the di/dz controller starts from the present u.
            configure_pi(k, gains_[k].didz_ki_V_per_s);
            error_[k] = ln_dz_sp_[k] - ln_didz_A[k];
            pi_.preset(k, u_[k], error_[k]);
            mode_[k] = static_cast<std::uint8_t>(ZMode::constant_didz);
            event_[k] = static_cast<std::uint8_t>(LoopEvent::switch_over_done);
            event_sample_[k] = now;
            count_[k] = 0;
          }
        }
        break;
      }
      case ZMode::constant_didz:
        error_[k] = ln_dz_sp_[k] - ln_didz_A[k];
        active_[k] = 1;
        break;
    }
  }

  // In the approach branch, detection engages the loop this very sample: fill its error.
  for (Eigen::Index k = begin; k < end; ++k) {
    if (!active_[k]) continue;
    const ZMode m = static_cast<ZMode>(mode_[k]);
    error_[k] = (m == ZMode::constant_didz) ? ln_dz_sp_[k] - ln_didz_A[k]
                                            : ln_cc_sp_[k] - ln_current_A[k];
  }
  pi_.step(error_, active_, u_, begin, end);

  for (Eigen::Index k = begin; k < end; ++k) {
    if (active_[k]) {
      status_[k] = static_cast<std::uint8_t>(pi_.saturated(k) ? TipStatus::saturated : TipStatus::tracking);
    }
    modulation_[k] = modulates(k) ? 1 : 0;
  }
  const Eigen::Index m = end - begin;
  u_V.segment(begin, m) = u_.segment(begin, m);
  modulation_on.segment(begin, m) = modulation_.segment(begin, m);
}

bool ZLoopBank::modulates(Eigen::Index k) const noexcept {
  const ZMode m = static_cast<ZMode>(mode_[k]);
  const bool tone_approach = m == ZMode::approaching && approach_[static_cast<std::size_t>(k)].detection == Detection::tone;
  const bool held_on = (m == ZMode::hold || (m == ZMode::withdrawn && phase_[k] == kPhaseSoft)) && hold_mod_[k];
  return m == ZMode::switching_over || m == ZMode::constant_didz || tone_approach || held_on;
}

}  // namespace stmarray::loop
