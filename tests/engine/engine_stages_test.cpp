// The tone on the z command (stages::command): ramps in, fades out, cross-fades an amplitude
// change, and leaves a tip that never ramps or fades with exactly the bits of u + e a sin.

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <vector>

#include "core/engine/engine_stages.hpp"

using namespace stmarray::engine;

namespace {

struct Tones {
  explicit Tones(int n) : u(n, 0.25), sin(n, 0.0), mod_V(n, 0.05), envelope(n, 1.0), fade(n, 0.0),
                          step(n, 0.0), u_cmd(n, 0.0), was(n, 1.0), on(n, 1) {}
  std::vector<double> u, sin, mod_V, envelope, fade, step, u_cmd, was;
  std::vector<std::uint8_t> on;
  stages::ToneRamp ramp(double de) { return {envelope.data(), fade.data(), step.data(), was.data(), de}; }
  void run(double de, long sample) {
    for (std::size_t k = 0; k < sin.size(); ++k) sin[k] = std::sin(0.3 * static_cast<double>(sample) + 0.7 * k);
    stages::command(u.data(), on.data(), mod_V.data(), sin.data(), ramp(de), u_cmd.data(), 0,
                    static_cast<long>(u.size()));
  }
  // The amplitude this sample put on the command (the tone's sin is never 0 here).
  double amplitude(std::size_t k) const { return (u_cmd[k] - u[k]) / sin[k]; }
};

}  // namespace

TEST(ToneOnCommand, NeverRampedGivesExactlyTheTone) {
  Tones t(37);  // an odd count: SIMD lanes and a scalar tail
  for (long n = 0; n < 20; ++n) {
    t.run(0.01, n);
    for (std::size_t k = 0; k < t.u.size(); ++k) EXPECT_EQ(t.u_cmd[k], t.u[k] + 1.0 * t.mod_V[k] * t.sin[k]);
  }
}

TEST(ToneOnCommand, ATipFadingElsewhereInTheRangeLeavesTheOthersBitsAsTheSteadyPath) {
  // One fading tip sends the whole range down the fading path instead of the steady one: the
  // other tips must give the same bits on either.
  Tones steady(37), mixed(37);
  mixed.fade[5] = 0.01;
  mixed.step[5] = 0.0002;
  for (long n = 0; n < 10; ++n) {
    steady.run(0.01, n);
    mixed.run(0.01, n);
    for (std::size_t k = 0; k < steady.u.size(); ++k) {
      if (k == 5) continue;
      EXPECT_EQ(mixed.u_cmd[k], steady.u_cmd[k]) << "tip " << k << ", sample " << n;
    }
  }
  EXPECT_NE(mixed.u_cmd[5], steady.u_cmd[5]);
}

TEST(ToneOnCommand, SwitchedOffFadesOutLinearlyOverTheRamp) {
  Tones t(11);
  const double de = 1.0 / 50.0;
  t.run(de, 0);  // on
  for (auto& o : t.on) o = 0;
  double last = 0.05;
  for (long n = 1; n <= 50; ++n) {
    t.run(de, n);
    for (std::size_t k = 0; k < t.u.size(); ++k) {
      const double a = t.amplitude(k);
      // 0.05, then down by 0.001 a sample (the level before the step is applied this sample)
      EXPECT_NEAR(a, 0.05 * (1.0 - (n - 1) * de), 1e-12) << "sample " << n;
      EXPECT_LE(a, last + 1e-15);
    }
    last = t.amplitude(0);
  }
  t.run(de, 51);
  for (std::size_t k = 0; k < t.u.size(); ++k) {
    EXPECT_EQ(t.fade[k], 0.0);
    EXPECT_EQ(t.u_cmd[k], t.u[k] + 0.0 * t.sin[k]);  // nothing left
  }
}

TEST(ToneOnCommand, AnAmplitudeChangeCrossFades) {
  // As ArrayEngine::set_modulation does: the fade takes the difference, the tone the new value.
  Tones t(9);
  const double de = 1.0 / 40.0, old_V = 0.05, new_V = 0.02;
  for (std::size_t k = 0; k < t.u.size(); ++k) {
    t.fade[k] = t.envelope[k] * (old_V - new_V);
    t.step[k] = std::abs(t.fade[k]) * de;
    t.mod_V[k] = new_V;
  }
  for (long n = 0; n <= 40; ++n) {
    t.run(de, n);
    EXPECT_NEAR(t.amplitude(3), new_V + (old_V - new_V) * (1.0 - n * de), 1e-12) << "sample " << n;
  }
  t.run(de, 41);
  EXPECT_NEAR(t.amplitude(3), new_V, 1e-15);
  // Upwards the same way: the fade is negative and rises to 0.
  for (std::size_t k = 0; k < t.u.size(); ++k) {
    t.fade[k] = t.envelope[k] * (new_V - old_V);
    t.step[k] = std::abs(t.fade[k]) * de;
    t.mod_V[k] = old_V;
  }
  t.run(de, 42);
  EXPECT_NEAR(t.amplitude(3), new_V, 1e-12);
  for (long n = 43; n < 90; ++n) t.run(de, n);
  EXPECT_NEAR(t.amplitude(3), old_V, 1e-15);
}

TEST(ToneOnCommand, SwitchedBackOnMidFadeRampsFromWhereTheFadeIs) {
  // Off, half faded, on again with the envelope restarted (ArrayEngine::arm_ramp): the fade
  // keeps falling while the envelope rises, so the sum never steps.
  Tones t(5);
  const double de = 1.0 / 20.0;
  t.run(de, 0);
  for (auto& o : t.on) o = 0;
  for (long n = 1; n <= 10; ++n) t.run(de, n);
  const double before = t.amplitude(1);
  for (auto& o : t.on) o = 1;
  for (auto& e : t.envelope) e = 0.0;
  double prev = before;
  for (long n = 11; n <= 40; ++n) {
    t.run(de, n);
    EXPECT_LT(std::abs(t.amplitude(1) - prev), 0.05 * de + 1e-12) << "sample " << n;
    prev = t.amplitude(1);
  }
  EXPECT_NEAR(t.amplitude(1), 0.05, 1e-12);
}
