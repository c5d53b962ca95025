// Offline single lock-in: same arithmetic as the bank, block processing continues in time.
#include "multiplexer/lock_in.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;
constexpr double kPi = std::numbers::pi;

Eigen::ArrayXd tone(long n, double f, double a, double theta, long start = 0) {
  Eigen::ArrayXd x(n);
  for (long i = 0; i < n; ++i) x(i) = a * std::sin(2 * kPi * f * (start + i) / kFs + theta);
  return x;
}

TEST(LockIn, RecoversAmplitudeAndPhaseOfABlock) {
  LockInParams p;
  p.frequency_hz = 3137.0;
  p.lpf_cutoff_hz = 500.0;
  LockIn li(kFs, p);
  const auto out = li.process(tone(20000, p.frequency_hz, 0.042, -1.3));
  double worst_a = 0.0, worst_p = 0.0;
  for (long i = 10000; i < 20000; ++i) {
    worst_a = std::max(worst_a, std::abs(out.amplitude(i) / 0.042 - 1.0));
    worst_p = std::max(worst_p, std::abs(std::remainder(out.phase_rad(i) + 1.3, 2 * kPi)));
    EXPECT_NEAR(out.x(i), 0.021 * std::cos(-1.3), 1e-3 * 0.021);
    EXPECT_NEAR(out.y(i), 0.021 * std::sin(-1.3), 1e-3 * 0.021);
  }
  std::printf("[measured] LockIn 3137 Hz, BW8 500 Hz: amplitude error %.3g, phase error %.3g rad\n",
              worst_a, worst_p);
  EXPECT_LT(worst_a, 1e-3);
  EXPECT_LT(worst_p, 1e-3);
  EXPECT_EQ(li.params().lpf_cutoff_hz, 500.0);
  EXPECT_EQ(li.sample_rate_hz(), kFs);
}

TEST(LockIn, TwoBlocksEqualOneBlockAndResetRestarts) {
  LockInParams p;
  LockIn whole(kFs, p), split(kFs, p);
  const Eigen::ArrayXd x = tone(3000, p.frequency_hz, 1.0, 0.2) + 0.1;
  const auto a = whole.process(x);
  const auto b1 = split.process(x.head(1234));
  const auto b2 = split.process(x.tail(3000 - 1234));
  for (long i = 0; i < 3000; ++i) {
    const double xs = i < 1234 ? b1.x(i) : b2.x(i - 1234);
    ASSERT_EQ(a.x(i), xs) << i;
  }
  whole.reset();
  const auto again = whole.process(x);
  for (long i = 0; i < 3000; ++i) ASSERT_EQ(a.y(i), again.y(i));
}

TEST(LockIn, IsTheBankArithmetic) {
  LockInParams p;
  p.lpf_order = 3;
  p.lpf_kind = LowpassKind::rc_cascade;
  LockIn li(kFs, p);
  LockInBank bank(1, kFs, p);
  OscillatorBank osc(1, kFs);
  osc.set_frequency(0, p.frequency_hz);
  const Eigen::ArrayXd x = tone(2000, 2100.0, 0.5, 0.0);
  const auto out = li.process(x);
  Eigen::ArrayXd s(1);
  for (long i = 0; i < 2000; ++i) {
    s(0) = x(i);
    bank.step(s, osc.sin(), osc.cos());
    osc.step();
    ASSERT_EQ(out.x(i), bank.x()(0));
    ASSERT_EQ(out.y(i), bank.y()(0));
  }
}

TEST(LockIn, RejectsInvalidParameters) {
  LockInParams p;
  p.lpf_order = 9;
  EXPECT_THROW(LockIn(kFs, p), std::invalid_argument);
  p = LockInParams{};
  p.frequency_hz = 50e3;
  EXPECT_THROW(LockIn(kFs, p), std::invalid_argument);
  EXPECT_THROW(LockIn(-1.0, LockInParams{}), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux
