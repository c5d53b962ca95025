#pragma once
// The engine's own per-tip stages for one shard, as plain loops over restrict pointers: no
// aliasing between the arrays, no branches in the loop bodies, so they vectorise (GCC does not
// vectorise the same loops written over the engine's members inside step_shard). Every lane
// does the same operations whatever its position, so results do not depend on shard bounds.
//
// Index ranges: tips [t0, t1), channels [c0, c1); ch[k] is tip k's channel.

#include <cstdint>

namespace stmarray::engine::stages {

inline constexpr double kLnFloor = -690.0;  // ln of ~1e-300 A: "no signal"

// Each tip's tone on the z command, per sample:
//   u_cmd = u + ((mod_on ? e a : 0) + f) sin,   e = mod_on ? min(1, e + de) : e
// The envelope e (1 unless a procedure switched the modulation on, see ArrayEngine::arm_ramp)
// ramps a tone in over 1 / de samples instead of stepping it on, which rings an actuator's
// resonance (a piezotube's Q 15 at 4 kHz threw 0.15-0.2 nm modulations into the surface).
// The fade f ramps out what a step would have cut: when mod_on falls (was_on set, mod_on
// clear) f takes the tone's e a, and every change of amplitude adds the difference
// (ArrayEngine::set_modulation); f then moves to 0 by fade_step = |f| de a sample. A tone
// stopped at once above a piezotube's resonance (58 mV at 23.7 kHz) rang it into the surface,
// clipped the shared preamp and blinded every mate.
// 1 * x and x + 0 are x exactly: a tip never ramped or faded gives the same bits as without
// either.
struct ToneRamp {
  double* envelope;
  double* fade_V;
  double* fade_step_V;
  double* was_on;  // 1 or 0 (a double, so the stage vectorises)
  double de;
  // Where not null, the tone's amplitude on the command this sample per tip, ((on ? e a : 0) + f)
  // (times s(u) in command_scaled): what subtract_null takes the background off with.
  double* drive_V = nullptr;
};
void command(const double* u, const std::uint8_t* mod_on, const double* mod_V, const double* sin,
             const ToneRamp& ramp, double* u_cmd, long t0, long t1) noexcept;

// The same with (e a + f) scaled by s(u) = 1 / r(u), r linear between kModScalePoints values per tip
// (row k of `response`, evenly over [u_lo, u_hi]): r is the actuator's response at the tone
// relative to where the tip was calibrated, so an actuator whose nm per V varies along its
// range keeps the same modulation at the tip wherever the loop holds it. An electrostatic
// actuator's response is close to linear in the command (force per volt grows with the
// voltage); its reciprocal is not, and interpolated directly it gave ~3 % too much modulation
// near full retraction.
inline constexpr int kModScalePoints = 33;
// s(u) = 1 / r(u) for one tip: r linear between the kModScalePoints values of `row`, evenly over
// the command range from u_lo, to_x = (kModScalePoints - 1) / (u_hi - u_lo); u beyond either
// end (or NaN) takes that end's value, never an index out of the row.
inline double modulation_scale_at(const double* row, double u, double u_lo, double to_x) noexcept {
  constexpr int P = kModScalePoints;
  double x = (u - u_lo) * to_x;
  x = x > 0.0 ? (x < P - 1 ? x : P - 1) : 0.0;
  const int i = x >= P - 1 ? P - 2 : static_cast<int>(x);
  const double f = x - i;
  return 1.0 / (row[i] * (1.0 - f) + row[i + 1] * f);
}
void command_scaled(const double* u, const std::uint8_t* mod_on, const double* mod_V,
                    const double* sin, const double* response, double u_lo, double u_hi,
                    const ToneRamp& ramp, double* u_cmd, long t0, long t1) noexcept;

// Per channel: saturation flag and ln|i| (A) of the notch-filtered signal (kLnFloor below
// 1e-300 A).
void channel_stage(const double* channel_V, const double* notch_V, const double* inv_gain,
                   double rail_V, std::uint8_t* chan_sat, double* ln_channel, long c0,
                   long c1) noexcept;

// Per tip: its channel's ADC sample and saturation flag.
void fan_out(const double* channel_V, const std::uint8_t* chan_sat, const int* ch,
             double* lock_in_in, std::uint8_t* saturated, long t0, long t1) noexcept;

// Per tip: its lock-in input less its background, in -= 2 d (nx sin + ny cos), which the lock-in
// reads as (X, Y) = (nx, ny) d (its correction undoes the AC coupling's gain and phase at the
// tone), d the tone's drive on the command this sample (ToneRamp::drive_V). A tip with no
// background (nx = ny = 0) keeps its bits.
void subtract_null(double* in, const double* sin, const double* cos, const double* nx, const double* ny,
                   const double* drive, long t0, long t1) noexcept;

// Per tip: ln of the raw lock-in amplitude A = 2 |X + jY| (A, floored at 1e-300 before the
// channel's gain is removed), and its channel's ln|i|.
void logs(const double* x, const double* y, const double* ln_channel, const double* ln_gain,
          const int* ch, double* ln_current, double* ln_didz, long t0, long t1) noexcept;

// Block accumulators: current (A, signed), raw amplitude (A), and |current| when no matched
// low-pass is used (acc_dc may be null otherwise).
void accumulate(const double* notch_V, const double* inv_gain, const double* x, const double* y,
                const int* ch, double* acc_i, double* acc_a, double* acc_dc, long t0,
                long t1) noexcept;

}  // namespace stmarray::engine::stages
