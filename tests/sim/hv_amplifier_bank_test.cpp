#include "sim/hv_amplifier_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "sim/units.hpp"
#include "tests/sim/sim_test_util.hpp"

namespace stmarray::sim {
namespace {

constexpr double kFs = 1e5;

TEST(HvAmplifierBank, ResetGivesDcGain) {
  HvAmplifierBank hv(3, kFs);
  Eigen::ArrayXd u(3);
  u << -10.0, 0.5, 7.0;
  hv.reset(u);
  EXPECT_DOUBLE_EQ(hv.output_V()[1], 6.75);
  for (int n = 0; n < 100; ++n) hv.step(u);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(hv.output_V()[k], 13.5 * u[k], 1e-12);
  EXPECT_NEAR(std::abs(hv.response(0, 0.0)), 13.5, 1e-12);
}

TEST(HvAmplifierBank, StepMatchesContinuousAtSampleInstants) {
  HvAmplifierBank hv(1, kFs);
  hv.reset(Eigen::ArrayXd::Zero(1));
  const Eigen::ArrayXd u = Eigen::ArrayXd::Constant(1, 1.0);
  const double tau = 1.0 / (kTwoPi * 20e3);
  double worst = 0;
  for (int n = 1; n <= 200; ++n) {
    hv.step(u);
    const double analytic = 13.5 * (1.0 - std::exp(-n / kFs / tau));
    worst = std::max(worst, std::abs(hv.output_V()[0] - analytic) / 13.5);
  }
  std::printf("[measured] HV step vs continuous: worst relative error %.3g\n", worst);
  EXPECT_LT(worst, 1e-12);
}

TEST(HvAmplifierBank, ResponseIsExactForTheDiscreteModel) {
  HvAmplifierBank hv(1, kFs);
  Eigen::ArrayXd u(1);
  hv.reset(Eigen::ArrayXd::Zero(1));
  const auto step = [&](double x) {
    u[0] = x;
    hv.step(u);
  };
  const auto out = [&] { return hv.output_V()[0]; };
  const double T = 1.0 / kFs, wp = kTwoPi * 20e3;
  const auto Hc = [&](double w) { return 13.5 / std::complex<double>(1.0, w / wp); };
  for (double f : {100.0, 2000.0, 20000.0, 40000.0}) {
    const std::complex<double> H = hv.response(0, f);
    const std::complex<double> sim = test::measure_sine(step, out, f, kFs, 2000, 1000);
    const std::complex<double> exact = test::alias_sum(Hc, kTwoPi * f, T, 20000);
    std::printf(
        "[measured] HV %6.0f Hz: |H| %.6f, phase %.3f deg; sine sim err %.2g, alias-sum err %.2g\n",
        f, std::abs(H), std::arg(H) * 180 / kPi, std::abs(sim - H) / std::abs(H),
        std::abs(exact - H) / std::abs(H));
    EXPECT_LT(std::abs(sim - H) / std::abs(H), 1e-9) << f;
    EXPECT_LT(std::abs(exact - H) / std::abs(H), 1e-4) << f;
    if (f <= 2000.0) {
      EXPECT_NEAR(std::abs(H) / std::abs(Hc(kTwoPi * f)), 1.0, 0.01) << f;
    }
  }
  // At the pole the continuous model gives G / sqrt(2); the hold costs sinc(pi f / fs) more.
  EXPECT_NEAR(std::abs(Hc(wp)), 13.5 / std::sqrt(2.0), 1e-12);
}

TEST(HvAmplifierBank, Validation) {
  HvAmplifierParams p;
  p.pole_hz = 0.0;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p.pole_hz = 20e3;
  p.gain = std::nan("");
  EXPECT_THROW(p.validate(), std::invalid_argument);
  EXPECT_THROW(HvAmplifierBank(2, 0.0), std::invalid_argument);
  HvAmplifierBank hv(2, kFs);
  EXPECT_THROW(hv.configure(2, HvAmplifierParams{}), std::out_of_range);
  EXPECT_THROW(hv.reset(Eigen::ArrayXd::Zero(3)), std::invalid_argument);
  HvAmplifierParams q;
  q.gain = 20.0;
  hv.configure(1, q);
  EXPECT_EQ(hv.params(1).gain, 20.0);
  EXPECT_NEAR(std::abs(hv.response(1, 0.0)), 20.0, 1e-12);
}

}  // namespace
}  // namespace stmarray::sim
