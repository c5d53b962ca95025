// ZLoopBank's approach (see z_loop_bank.hpp, ApproachParams): fine sweeps from full retraction,
// coarse steps closer or back, detection by current or by the tip's own tone.
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "core/loop/z_loop_bank.hpp"
#include "core/loop/z_loop_detail.hpp"
#include "sim/units.hpp"

namespace stmarray::loop {

using namespace z_loop_detail;

void ApproachParams::validate() const {
  require(std::isfinite(setpoint_A) && setpoint_A > 0 && setpoint_A < 1e-6,
          "approach: setpoint_A must be in (0, 1 uA), got " + num_text(setpoint_A));
  require(detection == Detection::current || (std::isfinite(didz_setpoint_A) && didz_setpoint_A > 0),
          "approach: tone detection needs didz_setpoint_A > 0");
  require(std::isfinite(speed_V_per_s) && speed_V_per_s > 0,
          "approach: speed_V_per_s must be > 0, got " + num_text(speed_V_per_s));
  require(speed_profile_V_per_s.empty() || speed_profile_V_per_s.size() >= 2,
          "approach: speed_profile_V_per_s needs at least 2 points (or none), got " +
              std::to_string(speed_profile_V_per_s.size()));
  for (double v : speed_profile_V_per_s)
    require(std::isfinite(v) && v > 0, "approach: every speed_profile_V_per_s entry must be > 0, got " + num_text(v));
  require(!std::isnan(max_engage_u_V), "approach: max_engage_u_V must not be NaN");
  require(!std::isnan(min_engage_u_V) && min_engage_u_V < max_engage_u_V,
          "approach: min_engage_u_V must be below max_engage_u_V, got " + num_text(min_engage_u_V) + " and " +
              num_text(max_engage_u_V));
  require(std::isinf(min_engage_u_V) || (std::isfinite(back_step_nm) && back_step_nm > 0),
          "approach: back_step_nm must be > 0 with a finite min_engage_u_V, got " + num_text(back_step_nm));
  require(detect_fraction > 0 && detect_fraction <= 1,
          "approach: detect_fraction must be in (0, 1], got " + num_text(detect_fraction));
  require(std::isfinite(fast_speed_factor) && fast_speed_factor >= 1.0 && fast_speed_factor <= 1000.0,
          "approach: fast_speed_factor must be in [1, 1000], got " + num_text(fast_speed_factor));
  require(fast_speed_factor == 1.0 || (std::isfinite(fast_until_current_A) && fast_until_current_A > 0.0 &&
                                       fast_until_current_A < detect_fraction * setpoint_A),
          "approach: a fast ramp needs 0 < fast_until_current_A < detect_fraction x setpoint_A, got " +
              num_text(fast_until_current_A));
  require(std::isfinite(coarse_step_nm) && coarse_step_nm > 0,
          "approach: coarse_step_nm must be > 0, got " + num_text(coarse_step_nm));
  require(max_coarse_steps >= 0, "approach: max_coarse_steps must be >= 0");
  require(retract_wait_s >= 0 && coarse_step_s >= 0 && std::isfinite(detect_holdoff_s) &&
              detect_holdoff_s <= 10.0 && std::isfinite(back_holdoff_s) && back_holdoff_s <= 10.0,
          "approach: waits must be >= 0 s (the detection hold-off finite, at most 10 s; < 0 is none "
          "here, the engine's own choice when given to ArrayEngine::begin_approach)");
  require(std::isfinite(null_settle_s) && null_settle_s >= 0.0 && null_settle_s <= 10.0 &&
              std::isfinite(null_window_s) && null_window_s >= 0.0 && null_window_s <= 10.0,
          "approach: null_settle_s and null_window_s must be in [0, 10] s, got " + num_text(null_settle_s) +
              " and " + num_text(null_window_s));
}

namespace {
bool nulls(const ApproachParams& p) {
  return p.null_feedthrough && p.detection == Detection::tone && p.null_window_s > 0.0;
}
// The background's window, then as long again as the settling before it: the lock-in's step
// from taking it off its input (an 8th-order Butterworth overshoots 16 %, which read as a tone).
std::int64_t null_samples(const ApproachParams& p, double fs) {
  return std::max<std::int64_t>(1, samples_for(p.null_window_s, fs)) + samples_for(p.null_settle_s, fs);
}
}  // namespace

void ZLoopBank::begin_approach(Eigen::Index k, const ApproachParams& p, double measure_at_u_V) {
  check(k);
  p.validate();
  approach_[k] = p;
  error_[k] = 0.0;
  ln_cc_sp_[k] = std::log(p.setpoint_A);
  if (p.detection == Detection::tone) ln_dz_sp_[k] = std::log(p.didz_setpoint_A);
  ln_fast_until_[k] = p.fast_speed_factor > 1.0 ? std::log(p.fast_until_current_A)
                                                : -std::numeric_limits<double>::infinity();
  mode_[k] = static_cast<std::uint8_t>(ZMode::approaching);
  status_[k] = static_cast<std::uint8_t>(TipStatus::approaching);
  phase_[k] = kPhaseExtend;
  coarse_steps_[k] = 0;
  clip_tried_[k] = clip_stepping_[k] = 0;  // an earlier approach's step back, cut short, is over
  null_pending_[k] = 0;
  fast_gain_[k] = p.fast_speed_factor;
  fast_growth_[k] = std::exp(std::log(p.fast_speed_factor) / static_cast<double>(std::max<std::int64_t>(1, samples_for(kFastRecovery_s, fs_))));
  crash_count_[k] = 0;
  count_[k] = 0;
  // A fine sweep starts from full retraction, except where actuators are mechanically coupled
  // (rate-limited retraction): a held tip jumping back there would throw its neighbours off
  // their surfaces, so it sweeps on from where it is held. Nothing lies between: a surface closer
  // than that would already be touching it, and is detected at once.
  const bool jumps_back = u_[k] > u_min_ && retract_step_V_[k] <= 0.0;
  const std::int64_t wait = jumps_back && p.detect_holdoff_s > 0.0 ? samples_for(p.detect_holdoff_s, fs_) : 0;
  if (jumps_back) u_[k] = u_min_;
  null_u_[k] = u_min_;
  if (nulls(p) && !(u_[k] > u_min_)) {
    // From full retraction: a coupled tip sweeping on from where it was held may tunnel.
    phase_[k] = kPhaseNull;
    timer_[k] = std::max(wait, samples_for(p.null_settle_s, fs_)) + null_samples(p, fs_);
  } else if (nulls(p) && !std::isnan(measure_at_u_V)) {
    // A coupled tip held on a tone whose background is not known (retuned while held): swept on
    // from there, it engaged on the unsubtracted feedthrough (+14 pm at 10 fF). It ramps back,
    // neighbours following, measures where it tunnels no more, and sweeps on from there.
    null_u_[k] = std::clamp(measure_at_u_V, u_min_, u_[k]);
    phase_[k] = kPhaseReturn;
  } else if (wait > 0) {
    phase_[k] = kPhaseHoldoff;
    timer_[k] = wait;
  }
}

void ZLoopBank::step_approach(Eigen::Index k, const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
                              const MaskArray& channel_saturated, Eigen::ArrayXd& coarse_request_nm,
                              std::int64_t now) noexcept {
  const double T = 1.0 / fs_;
  const ApproachParams& p = approach_[k];
  null_flag_[k] = 0;
  if (phase_[k] == kPhaseNull) {
    // Held at full retraction (or behind where a coupled tip was held) while the engine measures
    // the lock-in's background. A clip (a mate too close) blinds the lock-in: the tip goes on to
    // the sweep, where it waits blind with its mates, and measures once the channel has cleared
    // and settled (below).
    u_[k] = null_u_[k];
    const std::int64_t window = std::max<std::int64_t>(1, samples_for(p.null_window_s, fs_));
    const std::int64_t after = samples_for(p.null_settle_s, fs_);
    if (channel_saturated[k]) {
      null_pending_[k] = 1;
      phase_[k] = kPhaseExtend;
      clip_stepping_[k] = 0;  // its step back is done; a mate clips the channel now
      return;
    }
    if (timer_[k] > after && timer_[k] <= after + window) {
      null_flag_[k] = kNullMeasure;
      if (timer_[k] == after + window) null_flag_[k] |= kNullStart;
      if (timer_[k] == after + 1) null_flag_[k] |= kNullFinish;
    }
    if (--timer_[k] <= 0) {
      phase_[k] = kPhaseExtend;
      null_pending_[k] = 0;
      clip_stepping_[k] = 0;  // a step back, wait and background included, is done
    }
    return;
  }
  if (phase_[k] == kPhaseReturn) {
    // Ramped back (neighbours follow), then waits for its lock-in to settle from the tunnelling
    // it read, and measures.
    u_[k] = retract_step_V_[k] > 0.0 ? std::max(null_u_[k], u_[k] - retract_step_V_[k]) : null_u_[k];
    if (!(u_[k] > null_u_[k])) {
      phase_[k] = kPhaseNull;
      timer_[k] = samples_for(std::max(p.null_settle_s, p.back_holdoff_s), fs_) + null_samples(p, fs_);
    }
    return;
  }
  if (phase_[k] == kPhaseExtend && null_pending_[k] && (!(u_[k] > null_u_[k]) || retract_step_V_[k] <= 0.0) &&
      unclipped_run_[k] >= samples_for(std::max(p.null_settle_s, p.back_holdoff_s), fs_)) {
    // Settled since the clip, waiting where its window was cut short: settle, measure, settle.
    u_[k] = null_u_[k];
    phase_[k] = kPhaseNull;
    timer_[k] = samples_for(p.null_settle_s, fs_) + null_samples(p, fs_);
    return;
  }
  if (phase_[k] == kPhaseExtend) {
    // A clipped channel blinds the lock-ins, and they read again only once settled: a tone read
    // before that is the clip's (mates of a tip started too close stepped back on it).
    const bool tone_settled = p.detection != Detection::tone ||
                              unclipped_run_[k] >= samples_for(std::max(p.detect_holdoff_s, p.back_holdoff_s), fs_);
    const bool detected =
        p.detection == Detection::tone
            ? tone_settled && ln_didz_A[k] > ln_dz_sp_[k] + std::log(p.detect_fraction)
            : ln_current_A[k] > ln_cc_sp_[k] + std::log(p.detect_fraction);
    // Back to full retraction (ramped from where the tip is where the actuators are
    // coupled, so engaged neighbours can follow) before a coarse step.
    const auto retract_for_coarse_step = [&](double step_nm) {
      u_[k] = retract_step_V_[k] > 0.0 ? std::min(u_[k], u_max_) : u_min_;
      phase_[k] = kPhaseRetract;
      fast_gain_[k] = p.fast_speed_factor;  // the next sweep starts fast again
      timer_[k] = samples_for(p.retract_wait_s, fs_);
      pending_step_nm_[k] = step_nm;
    };
    // A clipped channel shows no tone: below the window, any of its tips there may be the one
    // too close (withdrawn at the bottom, it would stay clipped). One steps back at a time, the
    // one whose tone still reads strongest (choose_clip_suspects); the others wait at full
    // retraction until it is done, and step in turn if the channel stays clipped.
    const bool clipped = p.detection == Detection::tone && sat_count_[k] >= kBlindSaturationSamples;
    if (clipped && u_[k] < p.min_engage_u_V) {
      if (clip_leader_[static_cast<std::size_t>(channel_[k])] == k) {
        retract_for_coarse_step(-p.back_step_nm);
        clip_tried_[k] = 1;
        clip_stepping_[k] = 1;
        event_[k] = static_cast<std::uint8_t>(LoopEvent::engage_window_undershot);
        event_sample_[k] = now;
      }
      return;  // waits, blind
    }
    // Its background is still to be measured (a clip cut the window short): what it reads now
    // is the feedthrough too, so it detects nothing and waits at full retraction (above).
    if (null_pending_[k]) return;
    if (detected && u_[k] > p.max_engage_u_V) {
      // Found, but at the end of the range: step closer and find it again mid-range.
      retract_for_coarse_step(p.coarse_step_nm);
      event_[k] = static_cast<std::uint8_t>(LoopEvent::engage_window_exceeded);
      event_sample_[k] = now;
    } else if ((detected || (p.detection == Detection::current && channel_saturated[k])) &&
               u_[k] < p.min_engage_u_V) {
      // Found at the start of the range, or too close to tell: step back, find it mid-range.
      retract_for_coarse_step(-p.back_step_nm);
      event_[k] = static_cast<std::uint8_t>(LoopEvent::engage_window_undershot);
      event_sample_[k] = now;
    } else if (detected) {
      if (p.detection == Detection::tone) {
        configure_pi(k, gains_[k].didz_ki_V_per_s);
        pi_.preset(k, u_[k], ln_dz_sp_[k] - ln_didz_A[k]);
        mode_[k] = static_cast<std::uint8_t>(ZMode::constant_didz);
      } else {
        configure_pi(k, gains_[k].cc_ki_V_per_s);
        pi_.preset(k, u_[k], ln_cc_sp_[k] - ln_current_A[k]);
        mode_[k] = static_cast<std::uint8_t>(ZMode::constant_current);
      }
      status_[k] = static_cast<std::uint8_t>(TipStatus::tracking);
      event_[k] = static_cast<std::uint8_t>(LoopEvent::tunnelling_detected);
      event_sample_[k] = now;
      crash_count_[k] = 0;
      active_[k] = 1;
    } else {
      double v = p.speed_V_per_s;
      if (!p.speed_profile_V_per_s.empty()) {
        const auto last = static_cast<double>(p.speed_profile_V_per_s.size() - 1);
        const double x = std::clamp((u_[k] - u_min_) / (u_max_ - u_min_), 0.0, 1.0) * last;
        const auto i = std::min(static_cast<std::size_t>(x), p.speed_profile_V_per_s.size() - 2);
        const double f = x - static_cast<double>(i);
        v = p.speed_profile_V_per_s[i] * (1.0 - f) + p.speed_profile_V_per_s[i + 1] * f;
      }
      fast_gain_[k] = ln_current_A[k] >= ln_fast_until_[k] ? 1.0
                                                           : std::min(p.fast_speed_factor, fast_gain_[k] * fast_growth_[k]);
      v *= fast_gain_[k];
      u_[k] += v * T;
      if (u_[k] >= u_max_) retract_for_coarse_step(p.coarse_step_nm);  // nothing found
    }
  } else if (phase_[k] == kPhaseRetract) {
    if (retract_step_V_[k] > 0.0 && u_[k] > u_min_) {
      u_[k] = std::max(u_min_, u_[k] - retract_step_V_[k]);  // the wait starts at u_min
    } else {
      u_[k] = u_min_;
      if (--timer_[k] <= 0) {
        if (coarse_steps_[k] >= p.max_coarse_steps) {
          trip(k, TipStatus::fault,
               pending_step_nm_[k] < 0.0 ? LoopEvent::approach_failed_too_close : LoopEvent::approach_failed, now);
          return;
        }
        coarse_request_nm[k] = pending_step_nm_[k];
        ++coarse_steps_[k];
        event_[k] = static_cast<std::uint8_t>(LoopEvent::coarse_step);
        event_sample_[k] = now;
        phase_[k] = kPhaseCoarse;
        timer_[k] = samples_for(p.coarse_step_s, fs_);
      }
    }
  } else {  // a coarse step in progress, or the hold-off after the start's jump back
    u_[k] = u_min_;
    if (--timer_[k] <= 0) {
      const bool stepped_back = phase_[k] == kPhaseCoarse && pending_step_nm_[k] < 0.0;
      const bool after_back = stepped_back || (phase_[k] == kPhaseHoldoff && nulls(p));
      const std::int64_t wait = stepped_back && p.back_holdoff_s > 0.0 ? samples_for(p.back_holdoff_s, fs_) : 0;
      if (wait > 0) {
        phase_[k] = kPhaseHoldoff;
        timer_[k] = wait;
      } else if (after_back && nulls(p)) {
        // Measured again further away: a tip that started within reach read tunnelling in it.
        null_u_[k] = u_min_;
        phase_[k] = kPhaseNull;
        timer_[k] = null_samples(p, fs_);
      } else {
        phase_[k] = kPhaseExtend;
        timer_[k] = 0;
        clip_stepping_[k] = 0;  // its step back, wait included, is done
      }
    }
  }
}

void ZLoopBank::choose_clip_suspects(const Eigen::ArrayXd& ln_didz_A, Eigen::Index begin, Eigen::Index end) noexcept {
  // Only while some approaching tip sits blind on a clipped channel below its window.
  bool any = false;
  for (Eigen::Index k = begin; k < end; ++k) {
    if (sat_count_[k] == 0) clip_tried_[k] = 0;  // its channel cleared: a new clip starts afresh
    any |= mode_[k] == static_cast<std::uint8_t>(ZMode::approaching) && sat_count_[k] + 1 >= kBlindSaturationSamples;
  }
  if (!any) return;
  // Channels lie whole in [begin, end): first the ones with a step under way, then per channel
  // the suspect whose tone reads strongest against its set-point (the lowest index on a tie).
  for (Eigen::Index k = begin; k < end; ++k) {
    const auto c = static_cast<std::size_t>(channel_[k]);
    clip_leader_[c] = -1;
    clip_busy_[c] = 0;
  }
  for (Eigen::Index k = begin; k < end; ++k)
    if (mode_[k] == static_cast<std::uint8_t>(ZMode::approaching) && clip_stepping_[k])
      clip_busy_[static_cast<std::size_t>(channel_[k])] = 1;
  for (Eigen::Index k = begin; k < end; ++k) {
    const auto c = static_cast<std::size_t>(channel_[k]);
    const ApproachParams& p = approach_[k];
    if (clip_busy_[c] || mode_[k] != static_cast<std::uint8_t>(ZMode::approaching) || clip_tried_[k] ||
        phase_[k] != kPhaseExtend || p.detection != Detection::tone || !(u_[k] < p.min_engage_u_V) ||
        sat_count_[k] + 1 < kBlindSaturationSamples)
      continue;
    const int best = clip_leader_[c];
    if (best < 0 || ln_didz_A[k] - ln_dz_sp_[k] > ln_didz_A[best] - ln_dz_sp_[best]) clip_leader_[c] = static_cast<int>(k);
  }
}

}  // namespace stmarray::loop
