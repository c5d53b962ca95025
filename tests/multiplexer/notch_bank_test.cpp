// Notch bank: >= 40 dB at the five harmonics of each tone, unit DC, negligible loss elsewhere.
#include "multiplexer/notch_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <numbers>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;
constexpr double kPi = std::numbers::pi;

double db(std::complex<double> h) { return 20.0 * std::log10(std::abs(h)); }

TEST(NotchBank, DefaultsAttenuateFiveHarmonicsOfTwoKilohertzByAtLeast40dB) {
  // Five channels, all notching 2 kHz; channel h-1 is fed the h-th harmonic in the time domain.
  NotchBank bank(5, kFs, 1);
  for (int c = 0; c < 5; ++c) bank.set_tones(c, {2000.0});
  EXPECT_EQ(bank.notch_frequencies_hz(0).size(), 5u);
  Eigen::ArrayXd x(5), peak = Eigen::ArrayXd::Zero(5);
  const long kSamples = 40000, kSettled = 30000;
  for (long i = 0; i < kSamples; ++i) {
    for (int c = 0; c < 5; ++c) x(c) = std::sin(2 * kPi * 2000.0 * (c + 1) * i / kFs);
    bank.step(x);
    if (i >= kSettled) peak = peak.max(x.abs());
  }
  for (int h = 1; h <= 5; ++h) {
    const double resp_db = -db(bank.response(0, 2000.0 * h));
    const double meas_db = -20 * std::log10(peak(h - 1));
    std::printf("[measured] notch at %d kHz: response %.2f dB, time-domain %.2f dB\n", 2 * h,
                resp_db, meas_db);
    EXPECT_GE(resp_db, 40.0);
    EXPECT_GE(meas_db, 40.0);
    EXPECT_NEAR(resp_db, 60.0, 0.5);  // the depth asked for, neighbours add little
  }
}

TEST(NotchBank, PassesDcWithUnitGainAndFarFrequenciesWithUnderPointOnedBLoss) {
  NotchBank bank(1, kFs, 1);
  bank.set_tones(0, {2000.0});
  EXPECT_NEAR(std::abs(bank.response(0, 0.0)), 1.0, 1e-12);
  double worst = 0.0;
  for (double f : {300.0, 1000.0, 3000.0, 5000.0, 7000.0, 9000.0, 11000.0, 15000.0, 30000.0,
                   49000.0}) {
    const double loss = -db(bank.response(0, f));
    worst = std::max(worst, loss);
    EXPECT_LT(loss, 0.1) << f;
  }
  std::printf("[measured] worst loss >= 1 kHz from every notch: %.4f dB\n", worst);
  // Time domain: settled DC passes unchanged; unsettled DC converges to it.
  bank.settle(0, 0.5e-9);
  Eigen::ArrayXd x(1);
  for (int i = 0; i < 1000; ++i) {
    x(0) = 0.5e-9;
    bank.step(x);
    ASSERT_NEAR(x(0), 0.5e-9, 1e-21);
  }
  bank.reset();
  for (int i = 0; i < 30000; ++i) {
    x(0) = 1.0;
    bank.step(x);
  }
  EXPECT_NEAR(x(0), 1.0, 1e-9);
}

TEST(NotchBank, HarmonicsAboveNyquistAreNotchedAtTheirAlias) {
  const double fs = 50e3;
  NotchBank bank(1, fs, 1);
  bank.set_tones(0, {12000.0});  // 12, 24, 36 -> 14, 48 -> 2, 60 -> 10 kHz
  auto got = bank.notch_frequencies_hz(0);
  std::sort(got.begin(), got.end());
  const std::vector<double> want = {2000.0, 10000.0, 12000.0, 14000.0, 24000.0};
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < want.size(); ++i) EXPECT_NEAR(got[i], want[i], 1e-6);
  for (double f : want) EXPECT_GE(-db(bank.response(0, f)), 40.0) << f;
  // Coinciding harmonics are built once: 3 kHz and 6 kHz give 3,6,9,12,15 and 18,24,30->20.
  NotchBank two(1, fs, 2);
  two.set_tones(0, {3000.0, 6000.0});
  EXPECT_EQ(two.notch_frequencies_hz(0).size(), 8u);
  // 12.5 kHz at 50 kHz: 25 kHz is Nyquist and 50 kHz folds onto DC, neither is notched (a DC
  // notch would remove the current itself); 37.5 and 62.5 fold back onto 12.5.
  NotchBank fold(1, fs, 1);
  fold.set_tones(0, {12500.0});
  ASSERT_EQ(fold.notch_frequencies_hz(0).size(), 1u);
  EXPECT_NEAR(std::abs(fold.response(0, 0.0)), 1.0, 1e-12);
}

TEST(NotchBank, SeveralTonesPerChannelAndInfiniteDepth) {
  NotchParams p;
  p.depth_db = std::numeric_limits<double>::infinity();
  NotchBank bank(2, kFs, 4, p);
  const std::vector<double> tones = {2000.0, 2650.0, 3310.0, 4170.0};
  bank.set_tones(1, tones);
  EXPECT_EQ(bank.tones(1), tones);
  double shallowest = 1e300;
  for (double f : tones) {
    for (int h = 1; h <= 5; ++h) shallowest = std::min(shallowest, -db(bank.response(1, h * f)));
  }
  std::printf("[measured] 4 tones, infinite depth: shallowest of 20 notches %.1f dB\n", shallowest);
  EXPECT_GT(shallowest, 200.0);  // true zeros: only rounding is left
  EXPECT_NEAR(std::abs(bank.response(1, 0.0)), 1.0, 1e-12);
  // Channel 0 has no tones: identity.
  EXPECT_EQ(std::abs(bank.response(0, 2000.0)), 1.0);
}

TEST(NotchBank, RejectsInvalidSettings) {
  NotchBank bank(2, kFs, 2);
  EXPECT_THROW(bank.set_tones(0, {1000.0, 2000.0, 3000.0}), std::invalid_argument);
  EXPECT_THROW(bank.set_tones(0, {50e3}), std::invalid_argument);
  EXPECT_THROW(bank.set_tones(0, {0.0}), std::invalid_argument);
  EXPECT_THROW(bank.set_tones(2, {1000.0}), std::invalid_argument);
  EXPECT_THROW(bank.tones(-1), std::invalid_argument);
  NotchParams p;
  p.harmonics = 0;
  EXPECT_THROW(NotchBank(1, kFs, 1, p), std::invalid_argument);
  p = NotchParams{};
  p.bandwidth_hz = 0.0;
  EXPECT_THROW(NotchBank(1, kFs, 1, p), std::invalid_argument);
  p = NotchParams{};
  p.bandwidth_hz = 60e3;
  EXPECT_THROW(NotchBank(1, kFs, 1, p), std::invalid_argument);
  p = NotchParams{};
  p.depth_db = 0.0;
  EXPECT_THROW(NotchBank(1, kFs, 1, p), std::invalid_argument);
  EXPECT_THROW(NotchBank(1, kFs, 0), std::invalid_argument);
  EXPECT_THROW(NotchBank(1, 0.0, 1), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux
