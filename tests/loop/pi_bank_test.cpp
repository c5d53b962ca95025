#include "core/loop/pi_bank.hpp"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <complex>

namespace stmarray::loop {
namespace {

constexpr double kFs = 1e5;
using MaskArray = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>;

PiBank one(double ki, double wc = 1e4, double umin = -10, double umax = 10) {
  PiBank pi(1, kFs);
  pi.configure(0, PiParams{ki, wc, umin, umax});
  return pi;
}

TEST(PiBank, ConstantErrorRampsAtKiWithProportionalOffset) {
  const double ki = 2.0, wc = 1e4, e = 0.05;
  PiBank pi = one(ki, wc);
  pi.preset(0, 0.0, e);
  Eigen::ArrayXd err = Eigen::ArrayXd::Constant(1, e), u(1);
  MaskArray active = MaskArray::Ones(1);
  const int n = 20000;  // 0.2 s
  for (int i = 0; i < n; ++i) pi.step(err, active, u);
  // preset makes the first output exactly 0; afterwards I grows by ki T e per sample.
  const double expected = ki * e * (n - 1) / kFs;
  EXPECT_NEAR(u[0], expected, 1e-12);
}

TEST(PiBank, TustinResponseMatchesContinuousPiBelowFiveKilohertz) {
  // Discrete K(z) = ki T/2 (z+1)/(z-1) + kp  vs  K(s) = ki (1/s + 1/wc).
  const double ki = 1.5, wc = 1e4, T = 1.0 / kFs;
  for (double f : {1.0, 10.0, 100.0, 1000.0, 5000.0}) {
    const std::complex<double> z = std::polar(1.0, 2 * M_PI * f * T);
    const std::complex<double> kd = ki * T / 2.0 * (z + 1.0) / (z - 1.0) + ki / wc;
    const std::complex<double> s(0.0, 2 * M_PI * f);
    const std::complex<double> kc = ki * (1.0 / s + 1.0 / wc);
    EXPECT_LT(std::abs(kd - kc) / std::abs(kc), 0.01) << f << " Hz";
  }
  // And the implementation realises K(z): drive a sinusoid, fit the steady-state output.
  PiBank pi = one(ki, wc, -1e9, 1e9);
  const double f = 300.0;
  Eigen::ArrayXd e(1), u(1);
  MaskArray active = MaskArray::Ones(1);
  std::complex<double> acc_u = 0, acc_e = 0;
  const int n = 100000;
  for (int i = 0; i < n; ++i) {
    e[0] = std::sin(2 * M_PI * f * i * T);
    pi.step(e, active, u);
    if (i >= n / 2) {
      const std::complex<double> ph = std::polar(1.0, -2 * M_PI * f * i * T);
      acc_u += u[0] * ph;
      acc_e += e[0] * ph;
    }
  }
  const std::complex<double> z = std::polar(1.0, 2 * M_PI * f * T);
  const std::complex<double> kd = ki * T / 2.0 * (z + 1.0) / (z - 1.0) + ki / wc;
  // The integrator's start-up offset adds a DC term that the Fourier sum at f rejects.
  EXPECT_NEAR(std::abs(acc_u / acc_e), std::abs(kd), 0.01 * std::abs(kd));
}

TEST(PiBank, AntiWindupLeavesSaturationOnTheFirstReversedSample) {
  PiBank pi = one(5.0, 1e4, -1.0, 1.0);
  pi.preset(0, 0.0, 0.0);
  Eigen::ArrayXd e = Eigen::ArrayXd::Constant(1, 2.0), u(1);
  MaskArray active = MaskArray::Ones(1);
  for (int i = 0; i < 100000; ++i) pi.step(e, active, u);  // 1 s far into saturation
  EXPECT_DOUBLE_EQ(u[0], 1.0);
  EXPECT_TRUE(pi.saturated(0));
  // A windup integrator would have stored ~5*2*1 = 10 V of excess and need ~1 s to unwind.
  e[0] = -0.01;
  pi.step(e, active, u);
  EXPECT_LT(u[0], 1.0);
  EXPECT_FALSE(pi.saturated(0));
  // And it keeps moving down at ki*e per second.
  const double u1 = u[0];
  for (int i = 0; i < 1000; ++i) pi.step(e, active, u);
  EXPECT_NEAR(u1 - u[0], 5.0 * 0.01 * 1000 / kFs, 1e-9);
}

TEST(PiBank, PresetIsBumpless) {
  PiBank pi = one(3.0);
  pi.preset(0, 1.234, -0.2);
  Eigen::ArrayXd e = Eigen::ArrayXd::Constant(1, -0.2), u(1);
  MaskArray active = MaskArray::Ones(1);
  pi.step(e, active, u);
  EXPECT_NEAR(u[0], 1.234, 1e-15);
}

TEST(PiBank, InactiveTipsKeepTheirOutput) {
  PiBank pi(2, kFs);
  Eigen::ArrayXd e = Eigen::ArrayXd::Constant(2, 1.0), u = Eigen::ArrayXd::Constant(2, 7.0);
  MaskArray active(2);
  active << 1, 0;
  pi.step(e, active, u);
  EXPECT_NE(u[0], 7.0);
  EXPECT_EQ(u[1], 7.0);
}

TEST(PiBank, RejectsBadParameters) {
  PiBank pi(1, kFs);
  EXPECT_THROW(pi.configure(0, PiParams{-1.0, 1e4, -1, 1}), std::invalid_argument);
  EXPECT_THROW(pi.configure(0, PiParams{1.0, 0.0, -1, 1}), std::invalid_argument);
  EXPECT_THROW(pi.configure(0, PiParams{1.0, 1e4, 1, -1}), std::invalid_argument);
  EXPECT_THROW(pi.configure(3, PiParams{}), std::out_of_range);
  EXPECT_THROW(design_ki_for_crossover(0.0, 1.0), std::invalid_argument);
  EXPECT_NEAR(design_ki_for_crossover(100.0, 2 * M_PI), 100.0, 1e-12);
}

TEST(PiBank, AGainScheduleScalesBothGainsAtTheTipsOwnOutput) {
  // A constant schedule of 3 is the same controller as ki 3x (the zero stays at w_c); within
  // one step the factor follows u linearly between the points.
  constexpr int P = PiBank::kSchedulePoints;
  std::array<double, P> three{};
  three.fill(3.0);
  PiBank scheduled = one(0.5), tripled = one(1.5);
  scheduled.set_schedule(0, -10.0, 10.0, three.data());
  scheduled.preset(0, 0.2, 0.01);
  tripled.preset(0, 0.2, 0.01);
  Eigen::ArrayXd a = Eigen::ArrayXd::Constant(1, 0.2), b = a, err(1);
  MaskArray active = MaskArray::Ones(1);
  for (int i = 0; i < 2000; ++i) {
    err[0] = 0.02 * std::sin(0.01 * i);
    scheduled.step(err, active, a);
    tripled.step(err, active, b);
    ASSERT_NEAR(a[0], b[0], 1e-13 * (1.0 + std::abs(b[0]))) << "sample " << i;
  }
  // Linear between points: 1 at u = -10, rising by 1 per point (0.625 V apart).
  std::array<double, P> ramp{};
  for (int i = 0; i < P; ++i) ramp[static_cast<std::size_t>(i)] = 1.0 + i;
  PiBank r = one(1.0);
  r.set_schedule(0, -10.0, 10.0, ramp.data());
  EXPECT_DOUBLE_EQ(r.schedule_factor(0, -10.0), 1.0);
  EXPECT_DOUBLE_EQ(r.schedule_factor(0, -10.0 + 0.625 * 2.5), 3.5);
  EXPECT_DOUBLE_EQ(r.schedule_factor(0, 10.0), 33.0);
  EXPECT_DOUBLE_EQ(r.schedule_factor(0, 50.0), 33.0);  // clamped to the table
  EXPECT_DOUBLE_EQ(r.schedule_factor(0, -50.0), 1.0);
}

TEST(PiBank, AScheduleOfOnesGivesTheBitsOfNoScheduleAndPresetStaysBumpless) {
  constexpr int P = PiBank::kSchedulePoints;
  std::array<double, P> ones{}, ramp{};
  ones.fill(1.0);
  for (int i = 0; i < P; ++i) ramp[static_cast<std::size_t>(i)] = 0.5 + 0.25 * i;
  PiBank plain(2, kFs), with(2, kFs);
  for (PiBank* pi : {&plain, &with})
    for (int k = 0; k < 2; ++k) pi->configure(k, PiParams{0.8, 1e4, -10, 10});
  with.set_schedule(0, -10.0, 10.0, ramp.data());
  with.set_schedule(0, -10.0, 10.0, ones.data());  // removed again
  with.set_schedule(1, -10.0, 10.0, ones.data());
  Eigen::ArrayXd u1 = Eigen::ArrayXd::Constant(2, 1.0), u2 = u1, err(2);
  MaskArray active = MaskArray::Ones(2);
  for (int i = 0; i < 500; ++i) {
    err << 0.01 * std::cos(0.03 * i), -0.02;
    plain.step_all(err, u1, 0, 2);
    with.step_all(err, u2, 0, 2);
    ASSERT_EQ(u1[0], u2[0]);
    ASSERT_EQ(u1[1], u2[1]);
  }
  // Bumpless with a schedule: the first output after preset is u exactly.
  PiBank s = one(0.8);
  s.set_schedule(0, -10.0, 10.0, ramp.data());
  s.preset(0, 2.7, 0.05);
  Eigen::ArrayXd u = Eigen::ArrayXd::Constant(1, 2.7), e = Eigen::ArrayXd::Constant(1, 0.05);
  MaskArray on = MaskArray::Ones(1);
  s.step(e, on, u);
  EXPECT_NEAR(u[0], 2.7, 1e-15);
}

TEST(PiBank, AGainScheduleRefusesWhatIsNoSchedule) {
  constexpr int P = PiBank::kSchedulePoints;
  std::array<double, P> f{};
  f.fill(1.0);
  PiBank pi = one(1.0);
  EXPECT_THROW(pi.set_schedule(1, -1, 1, f.data()), std::out_of_range);
  EXPECT_THROW(pi.set_schedule(0, 1, -1, f.data()), std::invalid_argument);
  EXPECT_THROW(pi.set_schedule(0, -1, NAN, f.data()), std::invalid_argument);
  for (double bad : {0.0, -1.0, double(NAN), double(INFINITY), 2e4}) {
    f[5] = bad;
    EXPECT_THROW(pi.set_schedule(0, -1, 1, f.data()), std::invalid_argument) << bad;
  }
  EXPECT_DOUBLE_EQ(pi.schedule_factor(0, 0.0), 1.0);  // nothing was set
}

}  // namespace
}  // namespace stmarray::loop
