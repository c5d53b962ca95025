#include "core/engine/engine_stages.hpp"

#include "sim/vector_math.hpp"

namespace stmarray::engine::stages {

namespace {
constexpr double kLn2 = 0.69314718055994530942;

// One tip's tone amplitude this sample (the envelope's part, on or not, plus the fade) and the
// ramps' next state; shared by command and command_scaled, so both give the same bits.
struct ToneStep {
  double on_part, fade;
};
inline ToneStep tone_step(std::int64_t on, double was, double e, double a, double f,
                          double fade_step, double de, double& e_next, double& f_next,
                          double& step_next) noexcept {
  const bool off_now = was != 0.0 && on == 0;
  const double fs = off_now ? f + a : f;
  const double st = off_now ? (fs < 0.0 ? -fs : fs) * de : fade_step;
  const double down = fs - st, up = fs + st;
  f_next = fs > 0.0 ? (down > 0.0 ? down : 0.0) : (up < 0.0 ? up : 0.0);
  step_next = st;
  const double e_up = e + de;
  e_next = on ? (e_up < 1.0 ? e_up : 1.0) : e;
  return {on ? a : 0.0, fs};
}

// command's loop, with every array a restrict parameter (restrict locals copied from the
// ToneRamp's members do not let GCC 12 vectorise it).
template <bool kDrive>
[[gnu::noinline]] void command_lanes(const double* __restrict u, const std::uint8_t* __restrict mod_on,
                                     const double* __restrict mod_V, const double* __restrict sin,
                                     double* __restrict envelope, double* __restrict fade,
                                     double* __restrict fade_step, double* __restrict was_on,
                                     double de, double* __restrict u_cmd, double* __restrict drive,
                                     long t0, long t1) noexcept {
  // The flag widened to 64 bits first, and the last sample's kept as a double: with bytes
  // beside doubles GCC 12 leaves the loop scalar.
  for (long k = t0; k < t1; ++k) {
    const std::int64_t on = mod_on[k];
    const double was = was_on[k];
    double e_next, f_next, st_next;
    const ToneStep t = tone_step(on, was, envelope[k], envelope[k] * mod_V[k], fade[k],
                                 fade_step[k], de, e_next, f_next, st_next);
    u_cmd[k] = u[k] + (t.on_part + t.fade) * sin[k];
    if constexpr (kDrive) drive[k] = t.on_part + t.fade;
    envelope[k] = e_next;
    fade[k] = f_next;
    fade_step[k] = st_next;
    was_on[k] = on != 0 ? 1.0 : 0.0;
  }
}

// Nothing fading and no flag changed since the last sample (the steady state): the same bits
// from fewer streams (with f = 0, (e a + 0) sin is e a sin).
[[gnu::noinline]] bool steady_tones(const std::uint8_t* __restrict mod_on, const double* __restrict fade,
                                    const double* __restrict was_on, long t0, long t1) noexcept {
  std::int64_t changed = 0;
  for (long k = t0; k < t1; ++k) {
    const std::int64_t on = mod_on[k];
    const double was = was_on[k];
    changed |= ((fade[k] != 0.0) | ((on != 0) != (was != 0.0))) ? 1 : 0;
  }
  return changed == 0;
}

template <bool kDrive>
[[gnu::noinline]] void steady_command(const double* __restrict u, const std::uint8_t* __restrict mod_on,
                                      const double* __restrict mod_V, const double* __restrict sin,
                                      double* __restrict envelope, double de, double* __restrict u_cmd,
                                      double* __restrict drive, long t0, long t1) noexcept {
  // Everything computed, then selected: written with the products inside the conditional, GCC
  // 12 does not vectorise it.
  for (long k = t0; k < t1; ++k) {
    const std::int64_t on = mod_on[k];
    const double e = envelope[k];
    const double a = e * mod_V[k];
    const double tone = (on ? a : 0.0) + 0.0;
    u_cmd[k] = u[k] + tone * sin[k];
    if constexpr (kDrive) drive[k] = tone;
    const double e_up = e + de;
    const double capped = e_up < 1.0 ? e_up : 1.0;
    envelope[k] = on ? capped : e;
  }
}
}  // namespace

void command(const double* u, const std::uint8_t* mod_on, const double* mod_V, const double* sin,
             const ToneRamp& ramp, double* u_cmd, long t0, long t1) noexcept {
  const bool steady = steady_tones(mod_on, ramp.fade_V, ramp.was_on, t0, t1);
  if (steady && ramp.drive_V == nullptr)
    steady_command<false>(u, mod_on, mod_V, sin, ramp.envelope, ramp.de, u_cmd, nullptr, t0, t1);
  else if (steady)
    steady_command<true>(u, mod_on, mod_V, sin, ramp.envelope, ramp.de, u_cmd, ramp.drive_V, t0, t1);
  else if (ramp.drive_V == nullptr)
    command_lanes<false>(u, mod_on, mod_V, sin, ramp.envelope, ramp.fade_V, ramp.fade_step_V, ramp.was_on,
                         ramp.de, u_cmd, nullptr, t0, t1);
  else
    command_lanes<true>(u, mod_on, mod_V, sin, ramp.envelope, ramp.fade_V, ramp.fade_step_V, ramp.was_on,
                        ramp.de, u_cmd, ramp.drive_V, t0, t1);
}

void command_scaled(const double* u, const std::uint8_t* mod_on, const double* mod_V,
                    const double* sin, const double* response, double u_lo, double u_hi,
                    const ToneRamp& ramp, double* u_cmd, long t0, long t1) noexcept {
  constexpr int P = kModScalePoints;
  const double to_x = (P - 1) / (u_hi - u_lo);
  for (long k = t0; k < t1; ++k) {
    const double s = modulation_scale_at(response + static_cast<long>(P) * k, u[k], u_lo, to_x);
    const std::int64_t on = mod_on[k];
    const double was = ramp.was_on[k];
    double e_next, f_next, st_next;
    const ToneStep t = tone_step(on, was, ramp.envelope[k], ramp.envelope[k] * mod_V[k],
                                 ramp.fade_V[k], ramp.fade_step_V[k], ramp.de, e_next, f_next,
                                 st_next);
    u_cmd[k] = u[k] + (t.on_part + t.fade) * s * sin[k];
    if (ramp.drive_V != nullptr) ramp.drive_V[k] = (t.on_part + t.fade) * s;
    ramp.envelope[k] = e_next;
    ramp.fade_V[k] = f_next;
    ramp.fade_step_V[k] = st_next;
    ramp.was_on[k] = on != 0 ? 1.0 : 0.0;
  }
}

[[gnu::noinline]] STMARRAY_WIDE_SIMD void subtract_null(double* __restrict in, const double* __restrict sin,
                                                       const double* __restrict cos, const double* __restrict nx,
                                                       const double* __restrict ny,
                                                       const double* __restrict drive, long t0,
                                                       long t1) noexcept {
  for (long k = t0; k < t1; ++k) in[k] -= 2.0 * drive[k] * (nx[k] * sin[k] + ny[k] * cos[k]);
}

[[gnu::noinline]] STMARRAY_WIDE_SIMD void channel_stage(const double* __restrict channel_V,
                                     const double* __restrict notch_V,
                                     const double* __restrict inv_gain, double rail_V,
                                     std::uint8_t* __restrict chan_sat,
                                     double* __restrict ln_channel, long c0, long c1) noexcept {
  for (long c = c0; c < c1; ++c) {
    const double v = channel_V[c];
    chan_sat[c] = (v < 0.0 ? -v : v) >= rail_V ? 1 : 0;
    const double n = notch_V[c];
    const double i_abs = (n < 0.0 ? -n : n) * inv_gain[c];
    const double ln = sim::vlog(i_abs > 1e-300 ? i_abs : 1e-300);
    ln_channel[c] = i_abs > 1e-300 ? ln : kLnFloor;
  }
}

[[gnu::noinline]] void fan_out(const double* __restrict channel_V,
                               const std::uint8_t* __restrict chan_sat, const int* __restrict ch,
                               double* __restrict lock_in_in, std::uint8_t* __restrict saturated,
                               long t0, long t1) noexcept {
  // Two loops: the doubles' gather vectorises, the bytes' does not.
  for (long k = t0; k < t1; ++k) lock_in_in[k] = channel_V[ch[k]];
  for (long k = t0; k < t1; ++k) saturated[k] = chan_sat[ch[k]];
}

[[gnu::noinline]] STMARRAY_WIDE_SIMD void logs(const double* __restrict x, const double* __restrict y,
                            const double* __restrict ln_channel, const double* __restrict ln_gain,
                            const int* __restrict ch, double* __restrict ln_current,
                            double* __restrict ln_didz, long t0, long t1) noexcept {
  // ln A = ln 2 + ln(X^2 + Y^2) / 2 with A >= 1e-300: one log and no square root.
  constexpr double kFloor = 0.25 * 1e-300 * 1e-300;
  for (long k = t0; k < t1; ++k) {
    const double p = x[k] * x[k] + y[k] * y[k];
    const int c = ch[k];
    ln_current[k] = ln_channel[c];
    ln_didz[k] = (kLn2 + 0.5 * sim::vlog(p > kFloor ? p : kFloor)) - ln_gain[c];
  }
}

[[gnu::noinline]] STMARRAY_WIDE_SIMD void accumulate(const double* __restrict notch_V,
                                  const double* __restrict inv_gain, const double* __restrict x,
                                  const double* __restrict y, const int* __restrict ch,
                                  double* __restrict acc_i, double* __restrict acc_a,
                                  double* __restrict acc_dc, long t0, long t1) noexcept {
  for (long k = t0; k < t1; ++k) {
    const int c = ch[k];
    const double g = inv_gain[c];
    acc_i[k] += notch_V[c] * g;
    acc_a[k] += 2.0 * __builtin_sqrt(x[k] * x[k] + y[k] * y[k]) * g;
  }
  if (acc_dc != nullptr) {
    for (long k = t0; k < t1; ++k) {
      const double n = notch_V[ch[k]];
      acc_dc[k] += (n < 0.0 ? -n : n) * inv_gain[ch[k]];
    }
  }
}

}  // namespace stmarray::engine::stages
