// ArrayEngine's per-tip procedures (approach, switch-over, constant current and di/dz engage,
// withdraw, hold, lateral position) and the refusals that keep each one safe on the tip and its
// channel mates. Configuration and calibration are in array_engine.cpp, stepping in
// array_engine_run.cpp.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/engine_stages.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {

void ArrayEngine::require_no_constant_current_mate(Eigen::Index tip, const char* what) const {
  // A constant-current loop on a shared channel reads the channel's whole DC current: a second
  // tip tunnelling there would move it off its gap.
  for (int j : bank_->topology().tips_on(channel_of_[tip])) {
    if (j == tip) continue;
    const loop::ZMode m = loops_.mode(j);
    if (m == loop::ZMode::constant_current || m == loop::ZMode::switching_over)
      throw std::logic_error(tip_msg(
          tip, std::string("cannot ") + what + ": tip " + std::to_string(j) +
                   ", on the same current channel, is " + loop::to_string(m) +
                   ", which reads the channel's whole DC current; a second tip tunnelling there "
                   "would move it off its gap. Withdraw tip " + std::to_string(j) +
                   " or finish its switch-over to di/dz first"));
  }
}

loop::ApproachParams ArrayEngine::prepare_approach(Eigen::Index tip, double setpoint_A, double bias_V,
                                                   const loop::ApproachParams& params, double others_A) {
  check_idle(tip, "begin_approach");
  if (!std::isfinite(bias_V))
    throw std::invalid_argument(tip_msg(tip, "approach: bias_V must be finite, got " + num_text(bias_V)));
  // The junction carries sigma V_b e^{-2 kappa gap}: at a bias this small a nA-scale set-point
  // needs a gap inside contact (or none at all), and the approach would drive into the sample.
  require_tunnelling_bias(tip, bias_V, "approach");
  if (loops_.busy(tip) || loops_.mode(tip) == loop::ZMode::constant_current ||
      loops_.mode(tip) == loop::ZMode::constant_didz)
    throw std::logic_error(tip_msg(tip, std::string("approach needs a withdrawn tip; it is ") +
                                            loop::to_string(loops_.mode(tip))));
  if (loops_.retracting(tip))
    throw std::logic_error(tip_msg(tip, "it is still retracting (rate-limited, so that its "
                                        "mechanically coupled neighbours can follow); approach "
                                        "once it is fully retracted"));
  require_no_constant_current_mate(tip, "approach");
  loop::ApproachParams p = params;
  p.setpoint_A = setpoint_A;
  if (channel_is_shared(tip)) {
    require_separable(tip, lock_in_.params(tip));
    if (!(tip_mod_nm_[tip] >= kMinToneDetectionModulation_nm))
      throw std::invalid_argument(tip_msg(
          tip, "a shared channel detects tunnelling from the tip's own tone, which needs a modulation "
               "of at least " + num_text(kMinToneDetectionModulation_nm) + " nm at the tip; it has " +
               num_text(tip_mod_nm_[tip]) + " nm (below it the tone drowns in the channel's noise: "
               "1e-6 nm drove both tips of a channel into the surface, 1e-5 nm engaged them 2 nm away)"));
    p.detection = loop::Detection::tone;
    p.didz_setpoint_A = predicted_didz_raw_A(tip, setpoint_A);
  }
  if (setpoint_A > 0.0 && setpoint_A < 1e-6)  // p.validate() names a set-point out of range
    require_channel_headroom(tip, setpoint_A, p.detection == loop::Detection::tone ? tip_mod_nm_[tip] : 0.0, others_A,
                             "an approach to " + num_text(setpoint_A) + " A" +
                                 (others_A > 0.0 ? " (with the mates approached with it)" : ""),
                             /*leaves_its_gap=*/true);
  const double gain = z_gain_nm_per_V_[tip];
  // Current detection reacts within the preamp's delay; tone detection within the lock-in's
  // settling, so near the surface the fine extension may advance only ~0.1 nm (under the
  // detection margin) in that time: the tone's pace. Until the channel carries any tunnelling
  // current (a tenth of the detection threshold: ln 10 / 2 kappa ~ 0.16 nm before it, against
  // ~0.08 nm of travel in the preamp's delay at full speed) a tone-detecting tip may ramp faster:
  // at the speed asked for, or by default at the current-detection speed, capped there (a faster
  // tone ramp overshot into the surface: 1000 nm/s reached 0.16 nm). Beside mates already
  // tunnelling the channel always carries current: the whole ramp is at the tone's pace then.
  constexpr double kCurrentSpeed_nm_per_s = 400.0;
  const bool chosen = p.speed_V_per_s <= 0.0;
  const bool tone = p.detection == loop::Detection::tone;
  const double pace = tone ? std::min(kCurrentSpeed_nm_per_s, 0.1 / lpf_settle_time_s(tip)) : kCurrentSpeed_nm_per_s;
  if (tone) {
    const double fast = chosen ? kCurrentSpeed_nm_per_s : std::min(p.speed_V_per_s * gain, kCurrentSpeed_nm_per_s);
    if (!chosen && fast > pace) p.speed_V_per_s = pace / gain;
    if (chosen || fast > pace) {
      p.fast_speed_factor = std::min(1000.0, fast / pace);
      p.fast_until_current_A = 0.1 * p.detect_fraction * setpoint_A;
    }
  }
  // Mechanically coupled, this tip's sweep pushes its neighbours by c S per nm (S: their
  // softening near the range's end), and an engaged neighbour follows a push only at its loop's
  // velocity constant (~2 pi f_c per nm of error): faster, it is driven into the surface (a
  // 3x3 MEMS grid at c 0.02 lost its centre tip). Cap the sweep so that all its neighbours'
  // pushes together move each of them at what its loop follows within kNeighbourError_nm.
  const double u_lo = bank_->z_command_min_V(), u_hi = bank_->z_command_max_V();
  const double coupling = bank_->mechanical_coupling();
  const double softening = coupling > 0.0 ? bank_->static_compliance_gain(tip, u_hi) : 1.0;
  const std::vector<int> neighbours = bank_->neighbours(tip);
  double cap_nm_per_s = std::numeric_limits<double>::infinity();
  if (coupling > 0.0 && !neighbours.empty()) {
    constexpr double kNeighbourError_nm = 0.02;
    std::size_t most = 0;
    for (int j : neighbours) most = std::max(most, bank_->neighbours(j).size());
    const double fc = tone ? designed_crossover_hz(tip) : config_.cc_crossover_hz;
    cap_nm_per_s = kTwoPi * fc * kNeighbourError_nm / (coupling * static_cast<double>(most) * softening);
  }
  if (tone && p.fast_speed_factor > 1.0) p.fast_speed_factor = std::max(1.0, std::min(p.fast_speed_factor, cap_nm_per_s / pace));
  if (!chosen && p.speed_V_per_s * gain > cap_nm_per_s) p.speed_V_per_s = cap_nm_per_s / gain;
  if (chosen) p.speed_V_per_s = std::min(pace, cap_nm_per_s) / gain;
  if (bank_->electrostatic_resonance_hz() > 0.0 && p.speed_profile_V_per_s.empty()) {
    // An electrostatic actuator's nm per V grows along its range (the V^2 law): at the speed
    // in V that is right at its most sensitive end it would crawl near full retraction (70x
    // slower; a speed asked for in nm/s took 20 s over 40 nm). Ramp at the same nm/s everywhere
    // instead (capped at 100x the base speed).
    const double speed_nm_per_s = p.speed_V_per_s * gain;
    p.speed_profile_V_per_s = sensitivity_grid(tip);
    for (double& v : p.speed_profile_V_per_s)
      v = v > gain / 100.0 ? speed_nm_per_s / v : 100.0 * p.speed_V_per_s;
  }
  const double z_lo = bank_->static_extension_nm(tip, u_lo);
  const double range_nm = bank_->static_extension_nm(tip, u_hi) - z_lo;
  if (p.coarse_step_nm <= 0.0) p.coarse_step_nm = 0.6 * range_nm;
  // A sweep that found nothing leaves the surface anywhere beyond its end: a step of nearly the
  // whole range could put the tip on it (900 nm of a piezotube's 945 drove one 163 nm in).
  if (range_nm > 0.0 && !(p.coarse_step_nm <= 0.9 * range_nm))
    throw std::invalid_argument(tip_msg(tip, "approach: coarse_step_nm = " + num_text(p.coarse_step_nm) +
                                                 " nm must be at most 0.9 of the fine range (" + num_text(range_nm) +
                                                 " nm): the surface may lie just beyond the end of a sweep"));
  // The coarse step waits until the actuator has rung down from the jump back: a Q of 15 at
  // 4 kHz takes ~9 ms from the whole range to 0.5 nm, and after the 2 ms default the tip was
  // still 164 nm out when the step came. Q from the response's peak over its low-frequency gain.
  if (const double f_res = bank_->actuator_resonance_hz(); f_res > 0.0 && range_nm > 0.0) {
    const double peak = std::abs(bank_->z_response_nm_per_V(tip, f_res));
    const double base = std::abs(bank_->z_response_nm_per_V(tip, 0.01 * f_res));
    const double q = base > 0.0 ? std::max(0.5, peak / base) : 0.5;
    const double ring_down_s = q / (0.5 * kTwoPi * f_res) * std::log(std::max(1.0, range_nm / 0.5));
    p.retract_wait_s = std::max(p.retract_wait_s, ring_down_s);
  }
  // Engage only with headroom left to follow the surface, at both ends of the range. Each end
  // adds what mechanically coupled neighbours moving over their whole ranges can push or pull
  // this tip (c per neighbour, times the actuator's softening near its end: ~3.7 for the MEMS
  // default).
  const double push = coupling * static_cast<double>(neighbours.size()) * range_nm * softening;
  const auto u_at_extension = [&](double z_nm) { return command_at_extension_V(tip, z_lo + z_nm); };
  // Extension: a tenth of the range. Found beyond it, the tip steps closer and finds the surface
  // again mid-range. At most 0.35 of the range, so that a coarse step of 0.6 of it lands inside.
  const double top_headroom = std::min(0.35 * range_nm, 0.1 * range_nm + push);
  if (std::isinf(p.max_engage_u_V) && range_nm > 0.0) p.max_engage_u_V = u_at_extension(range_nm - top_headroom);
  if (std::isinf(p.min_engage_u_V) && range_nm > 0.0) {
    // Retraction: what the surface rises within a field (single steps of 0.136 nm, a bunch of
    // them, the modulation, a loop's overshoot) does not scale with the actuator's range, and is
    // far less than the extension's allowance for a tilt: kRetractHeadroom_nm, at most 0.3 of
    // the range. Found before it, the tip steps back by half the window's top: the surface then
    // lies between the bottom and the top, and a tip that started inside the set-point gap
    // steps back again until it does.
    constexpr double kRetractHeadroom_nm = 2.0;
    const double bottom_headroom = std::min(0.3 * range_nm, kRetractHeadroom_nm + push);
    p.min_engage_u_V = u_at_extension(bottom_headroom);
  }
  if (p.back_step_nm <= 0.0 && range_nm > 0.0) p.back_step_nm = 0.5 * (range_nm - top_headroom);
  // A tip that jumps back to start reads where it was until its signal settles (the lock-in's
  // step response to 10 %, for tone detection; the actuator's retract wait for the current).
  if (p.detect_holdoff_s < 0.0) p.detect_holdoff_s = tone ? lpf_settle_time_s(tip) : p.retract_wait_s;
  if (p.back_holdoff_s < 0.0) {
    // A step back starts from a signal up to full scale (a clipped channel). Tone: the lock-in's
    // step response to 0.1 %. Current: the notches' ring-down (each band-pass decays as
    // e^(-pi B t)) from full scale on every notch of the channel to a tenth of the threshold.
    if (tone) {
      p.back_holdoff_s = lock_in_.settle_time_s(tip, 1e-3);
    } else {
      const double full_scale_A = bank_->adc_full_scale_V() * inv_gain_V_per_A_[channel_of_[tip]];
      const double notches = static_cast<double>(config_.notch.harmonics) *
                             static_cast<double>(bank_->topology().tips_on(channel_of_[tip]).size());
      const double ratio = full_scale_A * notches / (0.1 * p.detect_fraction * setpoint_A);
      p.back_holdoff_s = p.retract_wait_s + std::log(std::max(ratio, 1.0)) / (0.5 * kTwoPi * config_.notch.bandwidth_hz);
    }
    p.back_holdoff_s = std::min(p.back_holdoff_s, 10.0);
  }
  if (tone && p.null_feedthrough) {
    // The background: measured once the tone has ramped in and the lock-in has settled to 0.1 %,
    // averaged over 20 ms or four settling times (noise), whichever is more.
    const double ramp_s = 1.0 / (ramp_step_ * fs_);
    if (!(p.null_settle_s > 0.0)) p.null_settle_s = std::min(10.0, ramp_s + lock_in_.settle_time_s(tip, 1e-3));
    if (!(p.null_window_s > 0.0)) p.null_window_s = std::min(10.0, std::max(0.02, 4.0 * lpf_settle_time_s(tip)));
  }
  p.validate();
  return p;
}

void ArrayEngine::require_no_held_neighbour_in_reach(Eigen::Index tip, const std::vector<bool>& approached) const {
  // A sweep pushes a coupled neighbour by c S per nm; an engaged one follows (prepare_approach
  // caps the speed for it), a held one does not: held 1.67 nm out, a neighbour stepped back and
  // swept 95 nm at c 0.01 and drove it to 0.69 nm (9.3 nA), blinding the channel.
  constexpr double kHeldPush_nm = 0.1;
  const double c = bank_->mechanical_coupling();
  if (!(c > 0.0)) return;
  const double u_lo = bank_->z_command_min_V(), u_hi = bank_->z_command_max_V();
  const double range_nm = bank_->static_extension_nm(tip, u_hi) - bank_->static_extension_nm(tip, u_lo);
  for (int j : bank_->neighbours(tip)) {
    if (approached[static_cast<std::size_t>(j)] || loops_.mode(j) != loop::ZMode::hold || !(held_dc_A_[j] > 0.0))
      continue;
    const double push_nm = c * range_nm * bank_->static_compliance_gain(j, u_hi);
    if (push_nm > kHeldPush_nm)
      throw std::logic_error(tip_msg(
          tip, "approach: its sweep can push its neighbour tip " + std::to_string(j) + ", held where it tunnels, by up to " +
                   num_text(push_nm) + " nm (mechanical coupling " + num_text(c) +
                   "), and a held tip does not follow the push: engage tip " + std::to_string(j) +
                   " again, withdraw it, or approach it together with this one"));
  }
}

double ArrayEngine::command_at_extension_V(Eigen::Index tip, double z_nm) const {
  double a = bank_->z_command_min_V(), b = bank_->z_command_max_V();  // extension grows with u
  for (int it = 0; it < 60; ++it) {
    const double m = 0.5 * (a + b);
    (bank_->static_extension_nm(tip, m) < z_nm ? a : b) = m;
  }
  return a;
}

void ArrayEngine::start_approach(Eigen::Index tip, const loop::ApproachParams& p) {
  bank_->clear_fault(tip);
  loops_.clear_fault(tip);
  // A coupled tip held where it is sweeps on from there. Without a background for its tone, it
  // measures one first, this far behind: tunnelling falls by e^(-2 kappa z), e^-30 at 1 eV.
  constexpr double kOutOfReach_nm = 3.0;
  const double u = loops_.u_V()[tip];
  const double measure_at =
      null_on_[tip] != 0 ? std::numeric_limits<double>::quiet_NaN()
                         : command_at_extension_V(tip, bank_->static_extension_nm(tip, u) - kOutOfReach_nm);
  loops_.begin_approach(tip, p, measure_at);
}

void ArrayEngine::begin_approach(Eigen::Index tip, double setpoint_A, double bias_V,
                                 const loop::ApproachParams& params) {
  begin_approach(std::vector<Eigen::Index>{tip}, setpoint_A, bias_V, std::vector<loop::ApproachParams>{params});
}

void ArrayEngine::begin_approach(const std::vector<Eigen::Index>& tips, double setpoint_A, double bias_V,
                                 const std::vector<loop::ApproachParams>& params) {
  if (params.size() != 1 && params.size() != tips.size())
    throw std::invalid_argument("begin_approach: give one ApproachParams for all tips or one per tip (" +
                                std::to_string(tips.size()) + " tips, " + std::to_string(params.size()) +
                                " params)");
  std::vector<bool> seen(static_cast<std::size_t>(n_), false);
  std::vector<loop::ApproachParams> ready;
  ready.reserve(tips.size());
  for (std::size_t i = 0; i < tips.size(); ++i) {
    const Eigen::Index k = tips[i];
    check(k);
    if (seen[static_cast<std::size_t>(k)])
      throw std::invalid_argument("begin_approach: tip " + std::to_string(k) + " is listed twice");
    seen[static_cast<std::size_t>(k)] = true;
  }
  // Withdrawn mates approached with a tip will carry the set-point too.
  std::vector<int> joining(static_cast<std::size_t>(n_channels_), 0);
  for (Eigen::Index k : tips)
    if (loops_.mode(k) == loop::ZMode::withdrawn) ++joining[static_cast<std::size_t>(channel_of_[k])];
  for (std::size_t i = 0; i < tips.size(); ++i) {
    const Eigen::Index k = tips[i];
    const int mates = joining[static_cast<std::size_t>(channel_of_[k])] - (loops_.mode(k) == loop::ZMode::withdrawn ? 1 : 0);
    ready.push_back(prepare_approach(k, setpoint_A, bias_V, params[params.size() == 1 ? 0 : i], mates * setpoint_A));
    require_no_held_neighbour_in_reach(k, seen);
  }
  // Every tip passed: set the biases (put back as they were if the bank refuses one), then start.
  std::vector<double> before;
  before.reserve(tips.size());
  try {
    for (Eigen::Index k : tips) {
      before.push_back(bank_->bias_V(k));
      bank_->set_bias_V(k, bias_V);
    }
  } catch (...) {
    for (std::size_t i = 0; i < before.size(); ++i) bank_->set_bias_V(tips[i], before[i]);
    throw;
  }
  for (std::size_t i = 0; i < tips.size(); ++i) {
    arm_ramp(tips[i]);  // a tone-detecting approach switches the modulation on
    start_approach(tips[i], ready[i]);
  }
}

double ArrayEngine::lpf_settle_time_s(Eigen::Index tip) {
  // The step response is simulated; tips share a handful of LPF designs, so remember each.
  const mux::LockInParams& p = lock_in_.params(tip);
  for (const auto& [key, t] : settle_cache_)
    if (key.kind == p.lpf_kind && key.order == p.lpf_order && key.cutoff_hz == p.lpf_cutoff_hz) return t;
  const double t = lock_in_.settle_time_s(tip, 0.1);
  settle_cache_.push_back({SettleKey{p.lpf_kind, p.lpf_order, p.lpf_cutoff_hz}, t});
  return t;
}

void ArrayEngine::begin_switch_over(Eigen::Index tip, const loop::SwitchOverParams& params) {
  check_idle(tip, "begin_switch_over");
  if (!(tip_mod_nm_[tip] > 0))
    throw std::invalid_argument(tip_msg(tip, "switch-over needs a modulation amplitude > 0"));
  require_separable(tip, lock_in_.params(tip));  // no-op without channel mates
  // A lock-in switched on with the switch-over reads its tone only once its LPF has settled: a
  // set-point averaged before that is low (by 6 % at settle_s = 0, and 500x over one sample).
  if (!modulation_on_[tip]) {
    const double need = lock_in_.settle_time_s(tip, 1e-3) + config_.modulation_ramp_s;
    if (!(params.settle_s >= need))
      throw std::invalid_argument(tip_msg(tip, "switch-over: settle_s = " + num_text(params.settle_s) +
                                                   " s is shorter than its lock-in takes to settle (" +
                                                   num_text(need) + " s to 0.1 % after the tone's " +
                                                   num_text(config_.modulation_ramp_s) + " s ramp, " +
                                                   num_text(lock_in_.params(tip).lpf_cutoff_hz) +
                                                   " Hz LPF); the set-point would be read too low"));
  }
  // The modulation comes on at the constant-current gap: its peaks must fit the channel.
  require_channel_headroom(tip, held_current_A(tip), tip_mod_nm_[tip], 0.0,
                           "switching over at " + num_text(held_current_A(tip)) + " A with a modulation of " +
                               num_text(tip_mod_nm_[tip]) + " nm");
  arm_ramp(tip);
  loops_.begin_switch_over(tip, params);
}

void ArrayEngine::engage_constant_current(Eigen::Index tip, double setpoint_A) {
  check_idle(tip, "engage_constant_current");
  const loop::ZMode own = loops_.mode(tip);
  if (own == loop::ZMode::withdrawn || own == loop::ZMode::approaching)
    throw std::logic_error(tip_msg(tip, std::string("constant current engages a tip that is tunnelling "
                                                    "(held, or in a loop); it is ") +
                                            loop::to_string(own) + ": approach it first"));
  if (channel_is_shared(tip)) {
    for (int j : bank_->topology().tips_on(channel_of_[tip])) {
      if (j == tip) continue;
      const loop::ZMode m = loops_.mode(j);
      if (m != loop::ZMode::withdrawn)
        throw std::logic_error(
            tip_msg(tip, "constant-current mode is refused on a shared channel while another tip "
                         "on it is engaged (tip " + std::to_string(j) + " is " + loop::to_string(m) +
                         "): the DC current is the sum of all its tips; use constant di/dz"));
      if (loops_.u_V()[j] > bank_->z_command_min_V())
        throw std::logic_error(
            tip_msg(tip, "constant-current mode is refused on a shared channel while another tip on "
                         "it is still retracting (tip " + std::to_string(j) +
                         "): its current is still on the channel; engage once it is fully retracted"));
    }
  }
  if (std::isfinite(setpoint_A) && setpoint_A > 0.0 && !(ln_current_A_[tip] > std::log(0.01 * setpoint_A)))
    throw std::logic_error(tip_msg(tip, "constant current engages a tip that is tunnelling; its current (" +
                                            num_text(std::exp(ln_current_A_[tip])) +
                                            " A) is below 1 % of the set-point " + num_text(setpoint_A) +
                                            " A: approach it first"));
  require_tunnelling_bias(tip, bank_->bias_V(tip), "constant current");
  if (setpoint_A > 0.0 && setpoint_A < 1e-6)  // the loop bank names a set-point out of range
    require_channel_headroom(tip, setpoint_A, modulation_on_[tip] ? tip_mod_nm_[tip] : 0.0, 0.0,
                             "constant current at " + num_text(setpoint_A) + " A");
  loops_.set_cc_setpoint_A(tip, setpoint_A);
  loops_.engage_constant_current(tip, ln_current_A_[tip]);
}

void ArrayEngine::withdraw(Eigen::Index tip) {
  check_idle(tip, "withdraw");
  if (channel_is_shared(tip)) {
    // Retract the first 1.5 nm (the current falls by ~e^-22) along a raised cosine, slowly
    // against the closest tone spacing: a tone whose amplitude changes in time T spreads over
    // ~1/T, and must stay out of its neighbours' passbands. 40 / spacing, at least 30 ms.
    const double t = std::max(0.03, min_tone_offset_hz_ > 0 ? 40.0 / min_tone_offset_hz_ : 0.03);
    loops_.withdraw(tip, 1.5 / z_gain_nm_per_V_[tip], t);
  } else {
    loops_.withdraw(tip);
  }
}

void ArrayEngine::hold(Eigen::Index tip) {
  check_idle(tip, "hold");
  held_dc_A_[tip] = held_dc_when_held(tip);
  loops_.hold(tip);
}

double ArrayEngine::held_dc_when_held(Eigen::Index tip) const {
  // What a loop held when it was put on hold. An approaching or withdrawn tip held none: its
  // set-point is no current it carries (a tip held 40 nm out mid-approach had counted as
  // holding 0.5 nA, and its neighbours' approaches were refused as pushing a tunnelling tip).
  switch (loops_.mode(tip)) {
    case loop::ZMode::hold:
      return held_dc_A_[tip];
    case loop::ZMode::approaching:
    case loop::ZMode::withdrawn:
      return 0.0;
    default:
      return held_current_A(tip);
  }
}

void ArrayEngine::require_tone_may_start(Eigen::Index tip) const {
  // A tone switched on where an engaged mate's loop would read it as its own (a silent tone
  // may sit anywhere): a mate had been driven 2.1 nm out to full retraction.
  if (!modulation_on_[tip] && modulation_V_[tip] > 0.0)
    require_separable(tip, lock_in_.params(tip), SeparableFrom::engaged_mates);
}

void ArrayEngine::arm_ramp(Eigen::Index tip) {
  if (!modulation_on_[tip]) envelope_[tip] = 0.0;  // switched on from off: ramp it in
}

void ArrayEngine::hold(Eigen::Index tip, bool modulation_on) {
  check_idle(tip, "hold");
  if (modulation_on) require_tone_may_start(tip);
  if (modulation_on && !modulation_on_[tip]) {
    // Held, the gap stays: the current swings about i0 = its DC now, to i0 e^x (a mean of i0 I0(x)).
    const double x = nominal_two_kappa_per_nm() * tip_mod_nm_[tip];
    require_channel_headroom(tip, held_current_A(tip) * std::cyl_bessel_i(0.0, x), tip_mod_nm_[tip], 0.0,
                             "its modulation of " + num_text(tip_mod_nm_[tip]) + " nm switched on at the ~" +
                                 num_text(held_current_A(tip)) + " A it holds");
  }
  if (modulation_on) arm_ramp(tip);
  held_dc_A_[tip] = held_dc_when_held(tip);
  loops_.hold(tip, modulation_on);
}

void ArrayEngine::hold_at(Eigen::Index tip, double u_V, bool modulation_on) {
  check_idle(tip, "hold_at");
  const double lo = bank_->z_command_min_V();
  const double hi = bank_->z_command_max_V();
  if (!(u_V >= lo && u_V <= hi))
    throw std::invalid_argument(tip_msg(tip, "hold_at: u_V must be in [" + num_text(lo) + ", " +
                                                 num_text(hi) + "] V, got " + num_text(u_V)));
  if (u_V > lo) require_no_constant_current_mate(tip, "hold_at");  // fully retracted: harmless
  if (modulation_on) require_tone_may_start(tip);
  if (modulation_on) arm_ramp(tip);
  held_dc_A_[tip] = 0.0;  // a gap chosen by hand: its current is not known here
  loops_.hold_at(tip, u_V, modulation_on);
}

void ArrayEngine::engage_didz(Eigen::Index tip, double setpoint_A) {
  check_idle(tip, "engage_didz");
  if (!(tip_mod_nm_[tip] > 0))
    throw std::invalid_argument(tip_msg(tip, "di/dz feedback needs a modulation amplitude > 0"));
  require_separable(tip, lock_in_.params(tip));  // no-op without channel mates
  require_no_constant_current_mate(tip, "engage di/dz");
  if (!modulation_on_[tip])
    throw std::logic_error(tip_msg(tip, "di/dz feedback needs a lock-in reading, and the tip's modulation "
                                        "is off (its lock-in reads only noise): hold it with modulation on "
                                        "(hold(tip, true)) until the lock-in settles first"));
  if (!(ln_didz_A_[tip] > stages::kLnFloor + 1.0))
    throw std::logic_error(tip_msg(tip, "di/dz feedback needs a valid lock-in reading: hold the tip "
                                        "with modulation on until the lock-in settles first"));
  require_tunnelling_bias(tip, bank_->bias_V(tip), "di/dz feedback");
  const double dc = dc_for_didz_A(tip, setpoint_A);
  if (setpoint_A > 0.0 && setpoint_A < 1e-6 && dc > 0.0)
    require_channel_headroom(tip, dc, tip_mod_nm_[tip], 0.0,
                             "di/dz at " + num_text(setpoint_A) + " A (a DC current of ~" + num_text(dc) +
                                 " A at the nominal barrier)");
  loops_.set_didz_setpoint_A(tip, setpoint_A);
  loops_.engage_didz(tip, ln_didz_A_[tip]);
}

void ArrayEngine::set_lateral_nm(Eigen::Index tip, double x_nm, double y_nm) {
  check_idle(tip, "set_lateral_nm");
  if (!std::isfinite(x_nm) || !std::isfinite(y_nm))
    throw std::invalid_argument(tip_msg(tip, "lateral position must be finite"));
  x_nm_[tip] = x_nm;
  y_nm_[tip] = y_nm;
}

}  // namespace stmarray::engine
