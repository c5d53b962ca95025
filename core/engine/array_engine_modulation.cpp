// ArrayEngine: the modulation of each tip (its tone and its amplitude, on the z command and at
// the tip) and the limits on it. Configuration is in array_engine.cpp.
#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/engine_stages.hpp"
#include "sim/units.hpp"

namespace stmarray::engine {

void ArrayEngine::set_modulation(Eigen::Index tip, double frequency_hz, std::optional<double> amplitude) {
  check_idle(tip, "set_modulation");
  const bool keep_amplitude = !amplitude.has_value();
  if (!keep_amplitude && (!(*amplitude >= 0.0) || std::signbit(*amplitude)))
    throw std::invalid_argument(tip_msg(tip, "modulation amplitude must be in [0, " +
                                                 num_text(kModulationHeadroom_V) + "] V, got " +
                                                 num_text(*amplitude) + " (leave it out to keep the present one)"));
  // Volts on the command now: an electrostatic tip held in its range has its volts scaled by
  // s(u) from the table last normalised elsewhere (a MEMS tip held 6 V into its range read
  // 0.328 nm for the 0.05 nm it had, and half its volts gave it 0.164 nm).
  const double present_V = modulation_amplitude_V(tip);
  const double amplitude_V = keep_amplitude ? present_V : *amplitude;
  // Setting what is already set changes nothing (and restarts nothing).
  if (frequency_hz == frequency_hz_[tip] && (keep_amplitude || amplitude_V == present_V)) return;
  if (!(frequency_hz > 0.0 && frequency_hz < 0.5 * fs_))
    throw std::invalid_argument(tip_msg(tip, "modulation frequency must be in (0, fs/2) = (0, " +
                                                 num_text(0.5 * fs_) + ") Hz, got " +
                                                 num_text(frequency_hz)));
  double a_nm = 0.0;  // the new amplitude at the tip, if one is given
  if (keep_amplitude) {
    // The same volts at another tone move the tip another depth (a piezotube's resonance,
    // a MEMS tip's roll-off): checked like a new amplitude.
    const double kept_nm = amplitude_V * std::abs(bank_->z_response_nm_per_V(tip, frequency_hz));
    const std::string problem = modulation_problem(tip, frequency_hz, kept_nm / (1.0 + 1e-9));
    if (!problem.empty())
      throw std::invalid_argument(tip_msg(
          tip, "its modulation of " + num_text(amplitude_V) + " V would be " + num_text(kept_nm) +
                   " nm at the tip at " + num_text(frequency_hz) + " Hz: " + problem +
                   "; give the amplitude at the tip as well (set_modulation_nm, or modulation_nm)"));
  } else {
    // A little over a limit is an amplitude set in nm coming back through volts.
    a_nm = amplitude_V * std::abs(bank_->z_response_nm_per_V(tip, frequency_hz));
    const std::string problem = modulation_problem(tip, frequency_hz, a_nm / (1.0 + 1e-9));
    if (!problem.empty())
      throw std::invalid_argument(tip_msg(tip, "a modulation of " + num_text(amplitude_V) + " V (" +
                                                   num_text(a_nm) + " nm at the tip here) " + problem));
    // Beyond the reach already, unless the actuator does not respond at all here.
    if (!(amplitude_V <= kModulationHeadroom_V))
      throw std::invalid_argument(tip_msg(tip, "modulation amplitude must be in [0, " +
                                                   num_text(kModulationHeadroom_V) + "] V (the DAC headroom "
                                                   "the loops keep), got " + num_text(amplitude_V)));
  }
  if (frequency_hz == frequency_hz_[tip]) {
    // Only the amplitude: nothing to restart (the lock-in and notches keep the same tone). But
    // the lock-in amplitude a loop holds scales with the modulation: in constant di/dz the
    // set-point follows it (at the gap it holds, the first harmonic goes as I1(2 kappa a), at the
    // nominal barrier), so the tip stays where it is; modulation off would leave that loop blind
    // (and, on a shared channel, every mate with it), and approach and switch-over are under way
    // on the amplitude they started with: refused.
    const loop::ZMode m = loops_.mode(tip);
    const bool didz = m == loop::ZMode::constant_didz && !loops_.busy(tip);
    if ((loops_.busy(tip) && !didz) || m == loop::ZMode::switching_over ||
        m == loop::ZMode::approaching || (didz && !(amplitude_V > 0.0)))
      throw std::logic_error(tip_msg(
          tip, "cannot " + std::string(amplitude_V > 0.0 ? "change its modulation amplitude" : "switch its modulation off") +
                   " while it is " + std::string(loop::to_string(m)) +
                   ": its loop reads the lock-in amplitude the modulation makes; hold the tip (or "
                   "switch it to constant current) first"));
    const double a_before = tip_mod_nm_[tip];
    if (modulation_on_[tip] && !(modulation_V_[tip] > 0.0) && amplitude_V > 0.0)
      require_separable(tip, lock_in_.params(tip), SeparableFrom::engaged_mates);  // a tone starts
    // A sounding tone at the gap the tip holds peaks at i0 e^x, i0 = DC / I0(x) fixed by the gap
    // (the mean current grows with the amplitude as I0): beyond the ADC the channel clips and
    // every tip on it goes blind. (A tone still off is checked when it starts.)
    if (modulation_on_[tip] && a_nm > a_before) {
      const double two_kappa = nominal_two_kappa_per_nm();
      const double dc_new = held_current_A(tip) / std::cyl_bessel_i(0.0, two_kappa * a_before) *
                            std::cyl_bessel_i(0.0, two_kappa * a_nm);
      require_channel_headroom(tip, dc_new, a_nm, 0.0,
                               "a modulation of " + num_text(a_nm) + " nm at the gap it holds (~" +
                                   num_text(held_current_A(tip)) + " A now)");
    }
    if (didz && a_before > 0.0) {
      // Everything checked before anything changes.
      const double two_kappa = nominal_two_kappa_per_nm();
      const double x_old = two_kappa * a_before, x_new = two_kappa * a_nm;
      const double sp = loops_.didz_setpoint_A(tip) * std::cyl_bessel_i(1.0, x_new) / std::cyl_bessel_i(1.0, x_old);
      const double sp_old = loops_.didz_setpoint_A(tip);
      loops_.set_didz_setpoint_A(tip, sp);  // validates; throws before the amplitude changes
      // The amplitude moves over the tone ramp (below: a step rings an actuator's resonance
      // into the channel) and the lock-in reads it through its LPFs. A set-point stepped with
      // it left the loop chasing the difference (a piezotube tip moved 37 pm when its
      // modulation doubled). So the set-point glides as the reading will, at a fixed gap: the
      // first harmonic follows I1(2 kappa a) as a ramps linearly from a_old to a_new over the
      // ramp's N samples, and the lock-in passes its changes through the LPFs' step response h.
      const std::vector<double> h = lock_in_.step_response(tip, 1e-9);  // then 1
      const auto n_ramp = static_cast<std::size_t>(std::max(1.0, std::round(1.0 / ramp_step_)));
      std::vector<double> rise(n_ramp);  // the first harmonic's change in each ramp sample
      double prev = sp_old;
      for (std::size_t m = 0; m < n_ramp; ++m) {
        const double r = static_cast<double>(m + 1) / static_cast<double>(n_ramp);
        const double c = sp_old * std::cyl_bessel_i(1.0, x_old + (x_new - x_old) * r) /
                         std::cyl_bessel_i(1.0, x_old);
        rise[m] = c - prev;
        prev = c;
      }
      rise.back() += sp - prev;  // ends exactly on the set-point
      std::vector<double> path(h.size() + n_ramp);
      const double floor_A = 1e-3 * std::min(sp_old, sp);
      for (std::size_t i = 0; i < path.size(); ++i) {
        double y = sp_old;
        for (std::size_t m = 0; m < n_ramp && m <= i; ++m)
          y += rise[m] * (i - m < h.size() ? h[i - m] : 1.0);
        path[i] = std::log(std::max(y, floor_A));
      }
      loops_.glide_didz_setpoint(tip, std::move(path));
    }
    // A tone sounding goes to its new amplitude over the ramp, not in a step (stages::command);
    // under constant di/dz the set-point glides with it (above). The fade is in the volts of
    // the new calibration: an electrostatic actuator's command is scaled by s(u) from a table
    // that update_calibration renormalises where the tip is now, and a fade kept in the old
    // table's volts jumped a MEMS tip's modulation by 1/s at the first sample (21 pm).
    const double v_old = modulation_V_[tip], s_old = modulation_scale(tip);
    modulation_V_[tip] = amplitude_V;
    update_calibration(tip);
    requested_mod_nm_[tip] = tip_mod_nm_[tip];
    if (modulation_on_[tip]) {
      const double e = envelope_[tip], s_new = modulation_scale(tip);
      fade_V_[tip] = (e * v_old + fade_V_[tip]) * (s_old / s_new) - e * amplitude_V;
      fade_step_V_[tip] = std::abs(fade_V_[tip]) * ramp_step_;
    }
    return;
  }
  mux::LockInParams p = lock_in_.params(tip);
  p.frequency_hz = frequency_hz;
  // The lock-in's filters must suit the new tone (an LPF below half of it), checked before
  // anything changes: a refused tone had left the amplitude changed and the calibration stale.
  p.validate(fs_);
  require_retunable(tip, "change its modulation");
  require_smooth_retune(tip, "change its modulation frequency", frequency_hz, amplitude_V);
  // A held tip's tone keeps sounding: moved onto an engaged mate's, that mate's loop reads it
  // as its own (a piezotube mate moved 45 pm).
  if (modulation_on_[tip] && amplitude_V > 0.0)
    require_separable(tip, p, SeparableFrom::engaged_mates);
  const double per_A_before = predicted_didz_raw_A(tip, 1.0);
  modulation_V_[tip] = amplitude_V;
  lock_in_.configure(tip, p);
  retune_tone(tip, frequency_hz);
  frequency_hz_[tip] = frequency_hz;
  refresh_notches(channel_of_[tip]);
  update_calibration(tip);
  requested_mod_nm_[tip] = tip_mod_nm_[tip];
  rescale_held_setpoint(tip, per_A_before);
}

void ArrayEngine::rescale_held_setpoint(Eigen::Index tip, double per_A_before) {
  // A held tip keeps its di/dz set-point for its gap; read at a new tone (the preamp's response
  // and the depth at the tip change with it) it meant another gap: engaged again with the value
  // it reported, a tip retuned by 1.5 kHz moved 33 pm. (Out of the loop's range: left as it is.)
  if (loops_.mode(tip) != loop::ZMode::hold || !(per_A_before > 0.0)) return;
  const double sp = loops_.didz_setpoint_A(tip) * predicted_didz_raw_A(tip, 1.0) / per_A_before;
  if (std::isfinite(sp) && sp > 0.0 && sp < 1e-6) loops_.set_didz_setpoint_A(tip, sp);
}

void ArrayEngine::require_smooth_retune(Eigen::Index tip, const char* what, double frequency_hz, double volts) const {
  // A fade runs on the tip's oscillator, so a retune ends it, and cut short it steps the
  // command: a held piezotube tip's 46 mV at 23.7 kHz, cut, rang the 4 kHz resonance 0.27 nm
  // towards the surface and blinded its seven mates. Harmless on a withdrawn tip back at full
  // retraction, unless the actuators are coupled and its ringing shakes its neighbours. On its
  // way there it is not: a shared channel's soft withdraw keeps the tone on near the surface for
  // tens of ms, and a retune from 23.7 kHz to 1 kHz rang such a tip 0.23 nm closer (8.9 nA).
  const bool withdrawn = loops_.mode(tip) == loop::ZMode::withdrawn;
  if (withdrawn && bank_->mechanical_coupling() == 0.0 && !(loops_.u_V()[tip] > bank_->z_command_min_V()))
    return;
  // A sounding tone goes on from the old frequency to the new with its phase, but the tip's
  // forced motion jumps to the new response, and the difference rings the actuator: from
  // 20-45 kHz to 2-3.45 kHz (across a piezotube's resonance) a held tip went from 0.83 to 0.52 nm,
  // 7.3 nA on a 0.5 nA set-point (0.33 nm estimated). A ring that keeps the tip's excursion
  // within the deepest modulation allowed (kMaxModulation_nm) is let through: a retune by tens
  // of Hz rings a few % of the modulation, one by 3 kHz above the resonance ~0.1 nm.
  if ((loops_.mode(tip) == loop::ZMode::hold || withdrawn) && loops_.modulates(tip) && modulation_V_[tip] > 0.0) {
    // The forced motion's phasors before and after; what does not match, in position and in
    // velocity over the resonance's, rings at the resonance.
    const std::complex<double> x_old = modulation_amplitude_V(tip) * bank_->z_response_nm_per_V(tip, frequency_hz_[tip]);
    const std::complex<double> x_new = volts * bank_->z_response_nm_per_V(tip, frequency_hz);
    const double f_res = bank_->actuator_resonance_hz();
    const double jump_nm = std::abs(x_new - x_old) +
                           (f_res > 0.0 ? std::abs(frequency_hz * x_new - frequency_hz_[tip] * x_old) / f_res : 0.0);
    // The ring comes on top of the modulation at the new tone: the volts are kept, so a MEMS tip
    // retuned from 37 kHz to 5 kHz went from 0.05 to 0.15 nm, and with the ring came 0.25 nm
    // closer (3.5 nA on a 0.5 nA set-point) where the old modulation had let it through.
    const double mod_new_nm = std::abs(x_new);
    if (jump_nm + mod_new_nm > kMaxModulation_nm)
      throw std::logic_error(tip_msg(
          tip, std::string("cannot ") + what + " while its tone sounds: at " + num_text(frequency_hz) +
                   " Hz its motion would jump by up to " + num_text(jump_nm) + " nm and ring the actuator, "
                   "which with its " + num_text(mod_new_nm) + " nm modulation there is more than the " +
                   num_text(kMaxModulation_nm) + " nm a tip may move; " +
                   (withdrawn ? "let its withdrawal finish first (run the array until it is back at full retraction)"
                              : "switch its modulation off first (hold it without, or modulation_nm = 0), let it "
                                "fade out, then retune")));
  }
  // A tone switched off (hold, withdraw) since the last sample starts its fade at the next
  // sample or the one after (stages::command reads the loops' last decision).
  const bool switched_off = (modulation_on_[tip] != 0 && !loops_.modulates(tip)) ||
                            (modulation_on_[tip] == 0 && was_on_[tip] != 0.0);
  const bool starts = switched_off && envelope_[tip] * modulation_V_[tip] > 0.0;
  const double fade = starts ? envelope_[tip] * modulation_V_[tip] + fade_V_[tip] : fade_V_[tip];
  const double step = starts ? std::abs(fade) * ramp_step_ : fade_step_V_[tip];
  if (fade == 0.0 || std::abs(fade) < step) return;  // or under a sample's step left
  const double left_s = std::abs(fade) / std::max(step, 1e-300) / fs_;
  throw std::logic_error(tip_msg(tip, std::string("cannot ") + what + " while its tone is still ramping in or out (" +
                                          num_text(1e3 * left_s) + " ms left): a retune would cut the fade "
                                          "short and step the command; run the array that long first"));
}

void ArrayEngine::retune_tone(Eigen::Index tip, double frequency_hz) {
  // The fade of an earlier tone runs on the tip's oscillator: carried to the new frequency, a
  // 58 mV fade at 23.7 kHz became 58 mV at the 4 kHz resonance and drove the tip 12 nm into
  // the surface. It ends here (only a withdrawn, uncoupled tip at full retraction gets here mid-fade:
  // require_smooth_retune). A tone still sounding steps from the old frequency to the new: retune a
  // tip held with its modulation off, after its fade, for no step at all.
  fade_V_[tip] = 0.0;
  fade_step_V_[tip] = 0.0;
  // From the phase it has: restarted from phase 0, a tone still sounding jumped in phase, and a
  // +30 Hz retune rang a held piezotube tip at 14.8 kHz 0.46 nm towards the surface (its mates
  // blinded), by the instant of the retune.
  osc_.set_frequency(tip, frequency_hz, osc_.exact_phase_rad(tip));
  clear_null(tip);  // feedthrough goes with the frequency (C dV/dt, the drive's response)
}

double ArrayEngine::modulation_frequency_hz(Eigen::Index tip) const {
  check(tip);
  return frequency_hz_[tip];
}
double ArrayEngine::modulation_amplitude_V(Eigen::Index tip) const {
  check(tip);
  return modulation_V_[tip] * modulation_scale(tip);  // as on the command now (stages::command_scaled)
}

void ArrayEngine::rebase_modulation(Eigen::Index tip) {
  const double s = modulation_scale(tip);
  modulation_V_[tip] *= s;
  fade_V_[tip] *= s;
  fade_step_V_[tip] *= s;
}

double ArrayEngine::modulation_reach_nm(Eigen::Index tip, double frequency_hz) const {
  // The command is scaled along the range so the tip keeps its modulation (stages::
  // command_scaled): where the actuator responds least, the DAC headroom sets the reach.
  const double lo = bank_->z_command_min_V(), hi = bank_->z_command_max_V();
  double least = std::abs(bank_->z_response_nm_per_V(tip, frequency_hz));
  for (int i = 0; i < stages::kModScalePoints; ++i)
    least = std::min(least, std::abs(bank_->z_response_at_nm_per_V(
                                tip, frequency_hz, lo + (hi - lo) * i / (stages::kModScalePoints - 1.0))));
  return kModulationHeadroom_V * least;
}

std::string ArrayEngine::modulation_problem(Eigen::Index tip, double frequency_hz, double a_nm) const {
  if (!(a_nm <= kMaxModulation_nm))
    return "is more than the " + num_text(kMaxModulation_nm) + " nm allowed at the tip";
  const double reach = modulation_reach_nm(tip, frequency_hz);
  if (!(a_nm <= reach))
    return "needs more than the DAC headroom (" + num_text(kModulationHeadroom_V) + " V) where the actuator "
           "responds least along its range: at " + num_text(frequency_hz) + " Hz it reaches at most " +
           num_text(reach) + " nm";
  return {};
}

void ArrayEngine::set_modulation_nm(Eigen::Index tip, double amplitude_nm) {
  check_idle(tip, "set_modulation_nm");
  if (!(amplitude_nm >= 0.0 && amplitude_nm <= kMaxModulation_nm))
    throw std::invalid_argument(tip_msg(tip, "modulation amplitude at the tip must be in [0, " +
                                                 num_text(kMaxModulation_nm) + "] nm, got " +
                                                 num_text(amplitude_nm)));
  // set_modulation checks the reach (in nm: the amplitude comes back through volts exactly).
  const double g = std::abs(bank_->z_response_nm_per_V(tip, frequency_hz_[tip]));
  if (!(g > 0.0) && amplitude_nm > 0.0)
    throw std::invalid_argument(tip_msg(tip, "the actuator does not respond at " + num_text(frequency_hz_[tip]) + " Hz"));
  set_modulation(tip, frequency_hz_[tip], amplitude_nm > 0.0 ? amplitude_nm / g : 0.0);
}

double ArrayEngine::tip_modulation_nm(Eigen::Index tip) const {
  check(tip);
  return tip_mod_nm_[tip];
}

double ArrayEngine::modulation_scale(Eigen::Index tip) const {
  // stages::command_scaled's s(u) at the tip's present command: 1 / r(u), r linear in its row.
  if (mod_response_.empty()) return 1.0;
  constexpr int P = stages::kModScalePoints;
  const double lo = bank_->z_command_min_V(), hi = bank_->z_command_max_V();
  return stages::modulation_scale_at(mod_response_.data() + static_cast<std::size_t>(tip) * P,
                                     u_[tip], lo, (P - 1) / (hi - lo));
}

double ArrayEngine::tone_drive_V(Eigen::Index tip) const {
  const double on = modulation_on_[tip] != 0 ? envelope_[tip] * modulation_V_[tip] : 0.0;
  return (on + fade_V_[tip]) * modulation_scale(tip);
}

double ArrayEngine::feedthrough_null_A(Eigen::Index tip) const {
  check(tip);
  return 2.0 * std::hypot(null_x_[tip], null_y_[tip]) * std::abs(tone_drive_V(tip)) *
         inv_gain_V_per_A_[channel_of_[tip]];
}

void ArrayEngine::clear_null(Eigen::Index tip) {
  null_x_[tip] = null_y_[tip] = null_sum_x_[tip] = null_sum_y_[tip] = null_sum_drive_[tip] = 0.0;
  null_on_[tip] = null_clipped_[tip] = 0;
}

void ArrayEngine::measure_nulls(Eigen::Index t0, Eigen::Index t1) noexcept {
  // The window's lock-in output over the tone's drive, added to the background already taken
  // off (it reads what is left); a clip in the window leaves the old one.
  const loop::MaskArray& flag = loops_.null_flags();
  const double* x = lock_in_.x().data();
  const double* y = lock_in_.y().data();
  for (Eigen::Index k = t0; k < t1; ++k) {
    if (flag[k] == 0) continue;
    if (flag[k] & loop::ZLoopBank::kNullStart) {  // a window cut short before leaves its sums
      null_sum_x_[k] = null_sum_y_[k] = null_sum_drive_[k] = 0.0;
      null_clipped_[k] = 0;
    }
    null_sum_x_[k] += x[k];
    null_sum_y_[k] += y[k];
    null_sum_drive_[k] += tone_drive_V(k);
    null_clipped_[k] |= channel_saturated_[k];
    if (flag[k] & loop::ZLoopBank::kNullFinish) {
      if (!null_clipped_[k] && null_sum_drive_[k] != 0.0) {
        null_x_[k] += null_sum_x_[k] / null_sum_drive_[k];
        null_y_[k] += null_sum_y_[k] / null_sum_drive_[k];
        null_on_[k] = 1;
      }
      null_sum_x_[k] = null_sum_y_[k] = null_sum_drive_[k] = 0.0;
      null_clipped_[k] = 0;
    }
  }
}

double ArrayEngine::requested_modulation_nm(Eigen::Index tip) const {
  check(tip);
  return requested_mod_nm_[tip];
}

}  // namespace stmarray::engine
