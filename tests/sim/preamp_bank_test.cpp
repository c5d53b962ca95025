#include "sim/preamp_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "sim/random.hpp"
#include "sim/units.hpp"
#include "tests/sim/sim_test_util.hpp"

namespace stmarray::sim {
namespace {

constexpr double kFs = 1e5;

TEST(PreampBank, DcGainIsOneVoltPerNanoamp) {
  PreampBank pre(2, kFs);
  pre.set_noise(false);
  Eigen::ArrayXd i(2);
  i << 0.5e-9, -2e-9;
  pre.reset(i);
  EXPECT_DOUBLE_EQ(pre.output_V()[0], 0.5);
  for (int n = 0; n < 1000; ++n) pre.step(i);
  EXPECT_NEAR(pre.output_V()[0], 0.5, 1e-12);
  EXPECT_NEAR(pre.output_V()[1], -2.0, 1e-12);
  const std::complex<double> dc = pre.response_V_per_A(0, 0.0);
  std::printf("[measured] preamp DC gain %.12g V/A\n", dc.real());
  EXPECT_NEAR(dc.real() / 1e9, 1.0, 1e-12);
  EXPECT_NEAR(dc.imag(), 0.0, 1e-3);
}

TEST(PreampBank, FirstOrderMinus3dBAt1p1kHz) {
  PreampBank pre(1, kFs);
  const double R = 1e9;
  const double g = std::abs(pre.response_V_per_A(0, 1.1e3)) / R;
  // Bisect for the -3 dB frequency of the discrete model.
  double lo = 100, hi = 10e3;
  for (int it = 0; it < 60; ++it) {
    const double mid = 0.5 * (lo + hi);
    (std::abs(pre.response_V_per_A(0, mid)) / R > 1 / std::sqrt(2.0) ? lo : hi) = mid;
  }
  const double ph = std::arg(pre.response_V_per_A(0, 1.1e3)) * 180 / kPi;
  std::printf(
      "[measured] first-order preamp: |H(1.1 kHz)|/R = %.5f (1/sqrt2 = 0.70711), -3 dB at "
      "%.2f Hz, phase %.3f deg (-45 - half-sample delay %.3f)\n",
      g, lo, ph, 180.0 * 1.1e3 / kFs);
  EXPECT_NEAR(g / (1 / std::sqrt(2.0)), 1.0, 0.005);
  EXPECT_NEAR(lo / 1.1e3, 1.0, 0.01);
  EXPECT_NEAR(ph, -45.0 - 180.0 * 1.1e3 / kFs, 0.05);
}

TEST(PreampBank, SecondOrderResponse) {
  const double T = 1.0 / kFs, R = 1e9;
  for (double q : {0.7071, 2.0}) {
    PreampBank pre(1, kFs);
    pre.set_noise(false);
    PreampParams p;
    p.order = 2;
    p.quality_factor = q;
    pre.configure(0, p);
    const double wp = kTwoPi * p.cutoff_hz;
    const auto Hc = [&](double w) {
      return R * wp * wp / std::complex<double>(wp * wp - w * w, wp * w / q);
    };
    const double at_cutoff = std::abs(pre.response_V_per_A(0, p.cutoff_hz)) / R;
    std::printf("[measured] second-order preamp q=%.4f: |H(fc)|/R = %.5f (q = %.4f)\n", q,
                at_cutoff, q);
    EXPECT_NEAR(at_cutoff / q, 1.0, 0.01);
    double worst_zoh = 0, worst_alias = 0;
    for (double f = 50; f <= 10e3; f += 250) {
      const std::complex<double> H = pre.response_V_per_A(0, f);
      const std::complex<double> main = Hc(kTwoPi * f) * test::zoh(kTwoPi * f, T);
      worst_zoh = std::max(worst_zoh, std::abs(H - main) / std::abs(main));
      const std::complex<double> exact = test::alias_sum(Hc, kTwoPi * f, T, 2000);
      worst_alias = std::max(worst_alias, std::abs(H - exact) / std::abs(exact));
    }
    std::printf("[measured]   vs H_c*ZOH (<= 10 kHz): %.3g; vs exact alias sum: %.3g\n", worst_zoh,
                worst_alias);
    EXPECT_LT(worst_zoh, 0.005);
    EXPECT_LT(worst_alias, 1e-7);
    // Step response equals the continuous one at the sample instants.
    pre.reset(Eigen::ArrayXd::Zero(1));
    const Eigen::ArrayXd i = Eigen::ArrayXd::Constant(1, 1e-9);
    const double a = wp / (2 * q), wd = wp * std::sqrt(std::max(1 - 1 / (4 * q * q), 0.0));
    double worst = 0;
    for (int n = 1; n <= 500; ++n) {
      pre.step(i);
      const double t = n * T;
      const double analytic =
          1.0 - std::exp(-a * t) * (std::cos(wd * t) + a / wd * std::sin(wd * t));
      worst = std::max(worst, std::abs(pre.output_V()[0] - analytic));
    }
    std::printf("[measured]   step vs continuous: worst error %.3g V on a 1 V step\n", worst);
    EXPECT_LT(worst, 1e-9);
  }
}

TEST(PreampBank, ResponseMatchesSimulatedSine) {
  for (int order : {1, 2}) {
    PreampBank pre(1, kFs);
    pre.set_noise(false);
    PreampParams p;
    p.order = order;
    pre.configure(0, p);
    pre.reset(Eigen::ArrayXd::Zero(1));
    Eigen::ArrayXd i(1);
    const auto step = [&](double x) {
      i[0] = x;
      pre.step(i);
    };
    const auto out = [&] { return pre.output_V()[0]; };
    for (double f : {200.0, 1100.0, 5000.0}) {
      const std::complex<double> H = pre.response_V_per_A(0, f);
      const std::complex<double> sim = test::measure_sine(step, out, f, kFs, 4000, 2000, 1e-9);
      EXPECT_LT(std::abs(sim - H) / std::abs(H), 1e-8) << "order " << order << " f " << f;
    }
  }
}

TEST(PreampBank, InputNoiseSigma) {
  const double expected = 4e-15 * std::sqrt(kFs / 2);
  {
    // A preamp far faster than the sample rate passes the input noise straight through.
    PreampBank pre(1, kFs);
    PreampParams p;
    p.cutoff_hz = 1e9;
    pre.configure(0, p);
    pre.set_seed(0, 77);
    EXPECT_NEAR(pre.input_noise_sigma_A(0), expected, 1e-27);
    const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(1);
    pre.reset(zero);
    const int n = 200000;
    double var = 0;
    for (int k = 0; k < n; ++k) {
      pre.step(zero);
      const double i = pre.output_V()[0] / 1e9;
      var += i * i / n;
    }
    std::printf("[measured] preamp input noise sigma %.5g A (expected %.5g)\n", std::sqrt(var),
                expected);
    EXPECT_NEAR(std::sqrt(var) / expected, 1.0, 0.01);
  }
  {
    // Default 1.1 kHz first order: output variance R^2 sigma^2 (1 - a) / (1 + a).
    const int n_ch = 8, n = 250000;
    PreampBank pre(n_ch, kFs);
    for (int c = 0; c < n_ch; ++c) pre.set_seed(c, 1000 + c);
    const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(n_ch);
    pre.reset(zero);
    double var = 0;
    for (int k = 0; k < n; ++k) {
      pre.step(zero);
      if (k >= 1000) var += pre.output_V().square().sum();
    }
    var /= static_cast<double>(n - 1000) * n_ch;
    const double a = std::exp(-kTwoPi * 1.1e3 / kFs);
    const double theory = 1e18 * expected * expected * (1 - a) / (1 + a);
    std::printf("[measured] 1.1 kHz preamp output noise rms %.5g V (theory %.5g V)\n",
                std::sqrt(var), std::sqrt(theory));
    EXPECT_NEAR(var / theory, 1.0, 0.03);
  }
  {
    // Disabled noise: the output is exactly the filtered input; seeds do not matter.
    PreampBank a(1, kFs), b(1, kFs);
    a.set_noise(false);
    b.set_noise(false);
    b.set_seed(0, 12345);
    const Eigen::ArrayXd i = Eigen::ArrayXd::Constant(1, 1e-10);
    a.reset(i);
    b.reset(i);
    for (int k = 0; k < 100; ++k) {
      a.step(i);
      b.step(i);
    }
    EXPECT_EQ(a.output_V()[0], b.output_V()[0]);
    EXPECT_NEAR(a.output_V()[0], 0.1, 1e-13);
  }
}

TEST(PreampBank, SeededNoiseIsDeterministic) {
  PreampBank a(2, kFs), b(2, kFs);
  a.set_seed(0, 5);
  b.set_seed(0, 5);
  const Eigen::ArrayXd zero = Eigen::ArrayXd::Zero(2);
  a.reset(zero);
  b.reset(zero);
  for (int k = 0; k < 50; ++k) {
    a.step(zero);
    b.step(zero);
  }
  EXPECT_EQ(a.output_V()[0], b.output_V()[0]);
  EXPECT_NE(a.output_V()[0], a.output_V()[1]);
}

// Channel c's noise is exactly the draws of an Rng seeded as set_seed(c, ...) says, one per
// sample, and a channel whose noise density is 0 draws nothing: the noisy bank's output equals
// a noiseless bank's fed the input plus sigma * Rng::normal().
TEST(PreampBank, NoiseIsTheChannelsRngDrawsBitForBit) {
  constexpr Eigen::Index n = 11;
  PreampBank noisy(n, kFs), clean(n, kFs);
  clean.set_noise(false);
  PreampParams quiet;
  quiet.input_noise_A_per_rtHz = 0.0;
  noisy.configure(3, quiet);
  clean.configure(3, quiet);
  std::vector<Rng> ref;
  for (Eigen::Index c = 0; c < n; ++c) {
    noisy.set_seed(c, 1000 + static_cast<std::uint64_t>(c));
    ref.emplace_back(1000 + static_cast<std::uint64_t>(c));
  }
  EXPECT_EQ(noisy.input_noise_sigma_A(3), 0.0);
  Eigen::ArrayXd in(n), in_clean(n);
  for (int t = 0; t < 3000; ++t) {
    if (t == 2000) {  // channel 3 gets its noise back: its stream has not moved meanwhile
      noisy.configure(3, PreampParams{});
      clean.configure(3, PreampParams{});
      ASSERT_GT(noisy.input_noise_sigma_A(3), 0.0);
    }
    for (Eigen::Index c = 0; c < n; ++c) {
      in[c] = 1e-10 * std::sin(0.01 * t + static_cast<double>(c));
      const double sig = noisy.input_noise_sigma_A(c);
      in_clean[c] = sig > 0.0 ? in[c] + sig * ref[static_cast<std::size_t>(c)].normal() : in[c];
    }
    noisy.step(in);
    clean.step(in_clean);
    for (Eigen::Index c = 0; c < n; ++c)
      ASSERT_EQ(noisy.output_V()[c], clean.output_V()[c]) << "channel " << c << ", sample " << t;
  }
}

TEST(PreampBank, Validation) {
  PreampParams p;
  p.order = 3;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p.order = 2;
  p.quality_factor = 0.0;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p = PreampParams{};
  p.cutoff_hz = -1;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  p = PreampParams{};
  p.input_noise_A_per_rtHz = -1e-15;
  EXPECT_THROW(p.validate(), std::invalid_argument);
  EXPECT_THROW(PreampBank(1, std::nan("")), std::invalid_argument);
  PreampBank pre(1, kFs);
  EXPECT_THROW(pre.configure(1, PreampParams{}), std::out_of_range);
  EXPECT_THROW(pre.reset(Eigen::ArrayXd::Zero(2)), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::sim
