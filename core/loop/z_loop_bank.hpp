#pragma once
// The z loops of all tips: modes, procedures and the PI controllers, stepped once per sample.
//
// Per tip, per sample (T = 1/fs), with the measured log signals of that sample:
//
//   constant current:  e = ln(I_sp) − ln|i_notch|        (i_notch: notch-filtered DC current, A)
//   constant di/dz:    e = ln(A_sp) − ln A               (A: raw lock-in amplitude, A)
//   u = PI(e)  (see pi_bank.hpp);  topography follows from −u scaled by the z sensitivity
//
// Modes and procedures (DESIGN.md "The seed"):
//   withdrawn       u held at u_min (fully retracted), modulation off
//   approaching     fine extension: u ramps up until tunnelling is detected (DC current above a
//                   fraction of the set-point, or, on a shared channel, the tip's own tone
//                   amplitude above a fraction of its expected di/dz); at full extension without
//                   contact: retract, one coarse step, repeat [paper]; detection engages the loop
//                   bumplessly (constant current, or constant di/dz on a shared channel)
//   constant_current
//   switching_over  modulation on while constant current keeps holding the DC current; wait for
//                   the lock-in (and the loop's answer to the Bessel DC rise) to settle, average
//                   ln A, take it as the di/dz set-point, swap controllers without a bump [paper]
//   constant_didz
//   hold            u frozen (a fixed gap, for measurements with the loop open); the modulation
//                   stays as it was, so lock-ins keep reading the held tips
//
// Safety, every sample: a measured signal far above its set-point (by crash_ln_margin, for
// crash_samples in a row) or a saturated current channel is a tip crash; an actuator pull-in
// reported by the bank is a pull-in fault. Both withdraw that tip only.
//
// step() is noexcept and allocation-free; procedures are started from the API between steps.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/loop/pi_bank.hpp"

namespace stmarray::loop {

using MaskArray = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>;

enum class ZMode : std::uint8_t {
  withdrawn = 0,
  approaching = 1,
  constant_current = 2,
  switching_over = 3,
  constant_didz = 4,
  hold = 5,
};

enum class TipStatus : std::uint8_t {
  idle = 0,       // withdrawn or holding, nothing wrong
  tracking = 1,   // a loop is engaged and within its limits
  saturated = 2,  // a loop is engaged but its output sits on a limit
  tip_crash = 3,  // withdrawn after a crash
  pull_in = 4,    // withdrawn after an actuator pull-in
  fault = 5,      // withdrawn after a procedure failed (e.g. approach found no surface)
  approaching = 6,
  // Withdrawn because its shared preamp stayed clipped for 0.5 ms. A tip that touches, or
  // meets a step far taller than its loop can follow, clips the preamp at once, before its own
  // lock-in (tens of ms) could show it; a clipped channel carries no tone, so which of its tips
  // caused it cannot be told, and every engaged tip on it is withdrawn as channel_blinded, the
  // one that touched included. (Simulation truth: SimulatedTipBank::contact_samples.)
  channel_blinded = 7,
};

enum class Detection : std::uint8_t { current = 0, tone = 1 };

// What happened most recently to a tip (for status reporting and tests).
enum class LoopEvent : std::uint8_t {
  none = 0,
  tunnelling_detected,
  coarse_step,
  approach_failed,
  switch_over_done,
  crash_withdrawn,
  pull_in_withdrawn,
  withdrawn,
  blinded_withdrawn,  // the channel clipped long enough to blind this tip's lock-in
  engage_window_exceeded,  // found tunnelling too near the end of its range: stepping closer
  engage_window_undershot,  // tunnelling at the start of its range (too close): stepping back
  bias_withdrawn,  // its bias was set below what tunnels while its loop read the current
  approach_failed_too_close,  // max_coarse_steps ran out stepping back: still too close
};

const char* to_string(ZMode mode) noexcept;
const char* to_string(TipStatus status) noexcept;
const char* to_string(LoopEvent event) noexcept;

struct LoopGains {
  double cc_ki_V_per_s = 1.0;
  double didz_ki_V_per_s = 0.5;
  double omega_c_rad_s = 1e4;  // [paper]
  void validate() const;
};

struct ApproachParams {
  double setpoint_A = 0.5e-9;         // constant-current set-point to engage at [paper]
  double didz_setpoint_A = 0.0;       // tone detection: expected raw lock-in amplitude at contact
  Detection detection = Detection::current;
  double speed_V_per_s = 0.0;         // fine-extension ramp of u; 0 = engine chooses
  // Optional: the ramp speed at n points evenly over [u_min, u_max] (linear in between), for an
  // actuator whose nm per V varies along its range (electrostatic); empty = speed_V_per_s.
  std::vector<double> speed_profile_V_per_s;
  double detect_fraction = 0.25;      // detection threshold relative to the set-point
  // Tone detection only: while the tip's channel current stays below fast_until_current_A
  // (nothing on the channel tunnels yet), ramp fast_speed_factor times faster. The current
  // reacts within the preamp's delay, the tone within the lock-in's settling: far from the
  // surface a tip need not crawl at the tone's pace. 1 = off.
  double fast_speed_factor = 1.0;
  double fast_until_current_A = 0.0;
  // Tunnelling found with u above this is not engaged: the tip would hold the surface at the end
  // of its range, with nothing left to follow it (mechanically coupled neighbours moving off
  // pulled such tips out of reach), so it retracts and coarse-steps closer instead. (The sweep
  // itself still runs to the end of the range: stopped at the window, coupled MEMS grids did
  // worse.) +inf = anywhere; the engine sets it (ArrayEngine::begin_approach).
  double max_engage_u_V = std::numeric_limits<double>::infinity();
  // The other end: tunnelling found with u below this (a tip that starts within reach of the
  // surface, or reaches it within the first few nm of its sweep) would hold the surface with
  // nothing left to retract over (a MEMS tip started 1 nm away engaged 0.5 nm from the end and
  // saturated; started 0.5 nm away, a tip read 30x its set-point at full retraction and was
  // tripped as a crash, though withdrawing could not move it). It retracts and coarse-steps back
  // by back_step_nm instead, and reads above the crash margin there are no crash. -inf = anywhere
  // (and no step back); the engine sets both (ArrayEngine::begin_approach).
  double min_engage_u_V = -std::numeric_limits<double>::infinity();
  double back_step_nm = 0.0;          // > 0 when min_engage_u_V is finite
  // After a step back, the signal still shows where the tip was (the notches ring down from a
  // clipped channel over ~15 ms at 100 Hz wide; a lock-in settles): the tip waits this long at
  // full retraction before its sweep may detect anything. < 0 = none here, the engine's choice
  // when given to ArrayEngine::begin_approach.
  double back_holdoff_s = -1.0;
  double coarse_step_nm = 0.0;        // must be below the fine range; 0 = engine chooses
  int max_coarse_steps = 40;          // steps closer and steps back together
  double retract_wait_s = 2e-3;       // let the actuator settle retracted before a coarse step
                                      // (ArrayEngine::begin_approach: at least its ring-down)
  // A tip that starts the approach by jumping back to full retraction (begin_approach) waits
  // this long there before its sweep may detect anything: what it reads until then is from
  // where it was (a tip held tunnelling, its lock-in still full, had engaged di/dz at once,
  // 2.5 nm from the surface, and walked back over tens of ms). The engine sets it to the
  // signal's settling: the lock-in's for tone detection (< 0, the default). 0 = none.
  double detect_holdoff_s = -1.0;
  double coarse_step_s = 5e-3;        // time one coarse step occupies
  // Tone detection: the lock-in's background. Capacitive feedthrough of the drive (i = C dV/dt,
  // 90 degrees from the tunnelling signal, 18 pA at 8 fF on a MEMS tip) reads as a tone with no
  // surface in reach: above the detection threshold, tips "engaged" 34 nm away. So a tip first
  // sits at full retraction for null_settle_s (the tone's ramp and the lock-in's settling), then
  // its lock-in output over null_window_s is the background the engine subtracts, per volt of
  // the tone's drive, from then on (ArrayEngine::feedthrough_null_A), and it waits null_settle_s
  // more while the lock-in settles onto the difference. Again after every step
  // back: a tip that started within reach read tunnelling in it, and its detection below the
  // window steps it back. 0 = none here; the engine sets both (null_feedthrough = false: none).
  bool null_feedthrough = true;
  double null_settle_s = 0.0;
  double null_window_s = 0.0;
  void validate() const;
};

struct SwitchOverParams {
  double settle_s = 0.4;   // modulation on, lock-in and CC loop settle
  double average_s = 0.2;  // average ln A over this window for the set-point
  void validate() const;
};

struct SafetyParams {
  double crash_ln_margin = 3.4;  // ln(30): a signal 30x above its set-point is a crash
  int crash_samples = 3;
  void validate() const;
};

class ZLoopBank {
 public:
  ZLoopBank() = default;
  ZLoopBank(Eigen::Index n, double sample_rate_hz, double u_min_V, double u_max_V);
  Eigen::Index size() const noexcept { return static_cast<Eigen::Index>(mode_.size()); }
  double sample_rate_hz() const noexcept { return fs_; }

  // --- per-tip settings (between steps; validate and throw) ---
  void set_gains(Eigen::Index k, const LoopGains& gains);
  const LoopGains& gains(Eigen::Index k) const { return gains_.at(k); }
  // Scales both loops' gains by s(u) along the command range (PiBank::set_schedule:
  // PiBank::kSchedulePoints factors over [u_min, u_max]); all ones removes it. The gains above
  // are those at s = 1.
  void set_gain_schedule(Eigen::Index k, const double* factors);
  double gain_schedule_factor(Eigen::Index k, double u_V) const noexcept {
    return pi_.schedule_factor(k, u_V);
  }
  void set_safety(Eigen::Index k, const SafetyParams& p);
  SafetyParams safety(Eigen::Index k) const;
  // The tip shares its current channel with others: when the channel clips for long enough, the
  // tip is withdrawn as channel_blinded (a mate's current may have caused it) rather than as a
  // crash of its own. Default: not shared.
  void set_shares_channel(Eigen::Index k, bool shared);
  // The tip's current channel (0 for all by default): a clipped channel at the start of an
  // approach steps back one suspect at a time (the one whose tone reads strongest), not all.
  void set_channel(Eigen::Index k, int channel);
  // How a withdrawal retracts the tip when its actuator moves its neighbours (mechanical
  // crosstalk): a trip first steps back by fast_V (out of tunnelling), then every withdrawal
  // ramps to full retraction at rate_V_per_s instead of jumping there, so that neighbours feel
  // a small step and a slow ramp their loops follow. rate_V_per_s = 0 (default): jump at once.
  void set_retraction(Eigen::Index k, double fast_V, double rate_V_per_s);
  void set_cc_setpoint_A(Eigen::Index k, double setpoint_A);
  void set_didz_setpoint_A(Eigen::Index k, double setpoint_A);  // ends a glide
  double cc_setpoint_A(Eigen::Index k) const;
  double didz_setpoint_A(Eigen::Index k) const;  // a glide's destination while it glides
  // Moves a tip's di/dz set-point along ln_path (ln A, one value per sample, from the next
  // step on), then keeps its last value: what the lock-in will read while its filters follow
  // a change the tip makes at a fixed gap (ArrayEngine::set_modulation, an amplitude changed
  // in constant di/dz). Only in constant_didz (else std::logic_error); a glide ends early when
  // the tip leaves that mode or its set-point is set.
  void glide_didz_setpoint(Eigen::Index k, std::vector<double> ln_path);
  bool gliding(Eigen::Index k) const noexcept { return !glide_path_[static_cast<std::size_t>(k)].empty(); }

  // --- procedures ---
  // A coupled tip held above full retraction sweeps on from where it is held. Where the engine
  // holds no lock-in background for its present tone (retuned while held), it gives measure_at_u_V,
  // a command behind the held one out of tunnelling reach: the tip ramps back there, measures
  // the background, and sweeps on from there. NaN = none to measure.
  void begin_approach(Eigen::Index k, const ApproachParams& p,
                      double measure_at_u_V = std::numeric_limits<double>::quiet_NaN());
  // Requires constant_current; throws std::logic_error otherwise.
  void begin_switch_over(Eigen::Index k, const SwitchOverParams& p);
  // Engage constant current / di/dz directly from the present u (bumpless).
  void engage_constant_current(Eigen::Index k, double ln_current_now);
  void engage_didz(Eigen::Index k, double ln_didz_now);
  void hold(Eigen::Index k) noexcept;
  // Whether the tip's modulation is on from the next sample (step writes it to modulation_on).
  bool modulates(Eigen::Index k) const noexcept;
  // Hold with the modulation forced on or off (e.g. to let lock-ins read tips at a fixed gap).
  void hold(Eigen::Index k, bool modulation_on) noexcept;
  // Hold at a given controller output (clamped to the limits): a fixed gap chosen by u.
  void hold_at(Eigen::Index k, double u_V, bool modulation_on) noexcept;
  void withdraw(Eigen::Index k) noexcept;  // operator withdraw: status idle, at once (or ramped:
                                           // set_retraction)
  // Soft withdraw: u follows a raised cosine down by soft_travel_V over soft_time_s, then jumps
  // (or ramps, set_retraction) to full retraction. On a shared preamp an abrupt loss of one tip's current is a broadband
  // step every other lock-in sees; a smooth one stays inside the low-pass's stop band.
  void withdraw(Eigen::Index k, double soft_travel_V, double soft_time_s) noexcept;
  void clear_fault(Eigen::Index k) noexcept;  // after a crash/pull-in, back to idle
  // Withdrawn as a fault for a reason found outside the loop (status fault, last_event `why`).
  void fault_withdraw(Eigen::Index k, LoopEvent why) noexcept;

  // --- per sample ---
  // ln_current_A: ln of |notch-filtered current| per tip (A); ln_didz_A: ln of the raw lock-in
  // amplitude per tip (A); channel_saturated / bank_fault per tip. Writes u_V, modulation_on,
  // and coarse_request_nm (non-zero: ask the bank to move that tip's base by this much).
  void step(const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
            const MaskArray& channel_saturated, const MaskArray& bank_fault, Eigen::ArrayXd& u_V,
            MaskArray& modulation_on, Eigen::ArrayXd& coarse_request_nm) noexcept;
  // Threaded form: tips [begin, end) only, writing only those entries of the outputs. The
  // sample stepped is sample() + ahead: a time block steps a range of tips through several
  // samples before the next range; advance(n) then moves sample() past the n samples.
  void step(const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
            const MaskArray& channel_saturated, const MaskArray& bank_fault, Eigen::ArrayXd& u_V,
            MaskArray& modulation_on, Eigen::ArrayXd& coarse_request_nm, Eigen::Index begin,
            Eigen::Index end, std::int64_t ahead = 0) noexcept;
  void end_sample() noexcept {
    ++sample_;
    settle_glides();
  }
  void advance(std::int64_t samples) noexcept {
    sample_ += samples;
    settle_glides();
  }

  ZMode mode(Eigen::Index k) const noexcept { return static_cast<ZMode>(mode_[k]); }
  TipStatus status(Eigen::Index k) const noexcept { return static_cast<TipStatus>(status_[k]); }
  LoopEvent last_event(Eigen::Index k) const noexcept { return static_cast<LoopEvent>(event_[k]); }
  std::int64_t event_sample(Eigen::Index k) const noexcept { return event_sample_[k]; }
  int coarse_steps_taken(Eigen::Index k) const noexcept { return coarse_steps_[k]; }
  // Per tip, this sample, while its approach measures the lock-in's background
  // (ApproachParams::null_window_s): kNullMeasure, with kNullStart at the window's first sample
  // and kNullFinish at its last; else 0.
  static constexpr std::uint8_t kNullMeasure = 1, kNullFinish = 2, kNullStart = 4;
  const MaskArray& null_flags() const noexcept { return null_flag_; }
  const MaskArray& modes() const noexcept { return mode_; }
  const MaskArray& statuses() const noexcept { return status_; }
  // The loop error of the last sample: 0 for a tip in no loop (withdrawn, held, approaching).
  const Eigen::ArrayXd& error() const noexcept { return error_; }
  const Eigen::ArrayXd& u_V() const noexcept { return u_; }
  bool busy(Eigen::Index k) const noexcept;  // approaching or switching over
  // Withdrawn but still on its rate-limited way back (set_retraction).
  bool retracting(Eigen::Index k) const noexcept;
  std::int64_t sample() const noexcept { return sample_; }

 private:
  void check(Eigen::Index k) const;
  // A channel clipped this long blinds every lock-in on it: withdraw all its engaged tips.
  static constexpr int kBlindSaturationSamples = 50;
  void trip(Eigen::Index k, TipStatus status, LoopEvent event, std::int64_t now) noexcept;
  // One approaching tip's sample (z_loop_approach.cpp).
  void step_approach(Eigen::Index k, const Eigen::ArrayXd& ln_current_A, const Eigen::ArrayXd& ln_didz_A,
                     const MaskArray& channel_saturated, Eigen::ArrayXd& coarse_request_nm,
                     std::int64_t now) noexcept;
  // The common case of step() (every tip of the range in constant di/dz, nothing happening):
  // returns false, having written nothing, when the range needs the general step.
  bool step_steady_didz(const Eigen::ArrayXd& ln_didz_A, const MaskArray& channel_saturated,
                        const MaskArray& bank_fault, Eigen::ArrayXd& u_V, MaskArray& modulation_on,
                        Eigen::ArrayXd& coarse_request_nm, Eigen::Index begin,
                        Eigen::Index end) noexcept;
  void configure_pi(Eigen::Index k, double ki) ;

  double fs_ = 1e5;
  double u_min_ = -10.0, u_max_ = 10.0;
  PiBank pi_;
  std::vector<LoopGains> gains_;
  std::vector<ApproachParams> approach_;
  std::vector<SwitchOverParams> switch_;
  Eigen::ArrayXd crash_margin_;   // per tip: SafetyParams::crash_ln_margin
  Eigen::ArrayXi crash_samples_;  // per tip: SafetyParams::crash_samples
  MaskArray mode_, status_, event_, phase_, active_, modulation_, hold_mod_, shares_channel_;
  Eigen::ArrayXd u_, error_, ln_cc_sp_, ln_dz_sp_, ln_sum_, hold_u_, soft_u0_,
      soft_travel_, retract_fast_V_, retract_step_V_;  // retract_step_V_: per sample, 0 = jump
  Eigen::ArrayXd ln_fast_until_;  // approach: ln of fast_until_current_A, -inf without a fast ramp
  Eigen::ArrayXd pending_step_nm_;  // approach: the coarse step after the retract wait (< 0: back)
  // A clipped channel below the engage window: per tip its channel, whether it stepped back for
  // this clip (cleared once the channel clears) and whether that step is under way; per channel
  // the suspect chosen this sample (-1: none) and whether a mate's step is under way.
  Eigen::ArrayXi channel_;
  Eigen::ArrayXi unclipped_run_;  // samples since the tip's channel last clipped (capped)
  MaskArray clip_tried_, clip_stepping_;
  MaskArray null_flag_;  // null_flags()
  // Approach: the background is still to be measured (a clip cut its window short).
  MaskArray null_pending_;
  Eigen::ArrayXd null_u_;  // approach: where the background is measured (u_min, or a held tip's)
  // Approach: the fast ramp's factor now, in [1, fast_speed_factor], and its growth a sample. It
  // drops to 1 at once when the channel carries current and grows back over kFastRecovery_s:
  // switched back at once, the ramp's own feedthrough (C dV/dt, above the threshold at full
  // speed, below it at the tone's pace) toggled the speed every 14 samples, a sawtooth in the
  // tone band that read as a tone (a MEMS tip at 10 fF stepped back 40 times).
  static constexpr double kFastRecovery_s = 0.02;
  Eigen::ArrayXd fast_gain_, fast_growth_;
  std::vector<int> clip_leader_;
  std::vector<std::uint8_t> clip_busy_;
  void choose_clip_suspects(const Eigen::ArrayXd& ln_didz_A, Eigen::Index begin, Eigen::Index end) noexcept;
  Eigen::Array<std::int64_t, Eigen::Dynamic, 1> timer_, event_sample_, count_;
  Eigen::ArrayXi coarse_steps_, crash_count_, sat_count_;
  std::int64_t sample_ = 0;
  // Set-point glides (glide_didz_setpoint): per tip the path and the next index; any_glide_
  // says whether a step needs to look, and is only cleared between steps (settle_glides).
  std::vector<std::vector<double>> glide_path_;
  std::vector<std::size_t> glide_next_;
  bool any_glide_ = false;
  void step_glides(Eigen::Index begin, Eigen::Index end) noexcept;
  void settle_glides() noexcept;
};

}  // namespace stmarray::loop
