// The interference model: LPF rejection matches the real designs, hand-checked products and
// aliases, and the planner's incremental probe agrees with the from-scratch evaluation.
#include "multiplexer/interference_model.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;

InterferenceModel model(int harmonics = 5, int im = 3, LowpassKind kind = LowpassKind::butterworth,
                        int order = 8, double fc = 300.0) {
  return InterferenceModel(kFs, harmonics, im, kind, order, fc);
}

TEST(InterferenceModel, RejectionIsTheDesignedLpfMagnitude) {
  double worst = 0.0;
  for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
    for (int order : {1, 2, 4, 8}) {
      for (double fc : {100.0, 300.0, 700.0}) {
        const auto m = model(5, 3, kind, order, fc);
        const auto lpf = design_lowpass(kind, order, fc, kFs);
        for (double d : {10.0, 150.0, 300.0, 700.0, 2000.0, 9000.0, 30000.0}) {
          const double ref = -20 * std::log10(std::abs(cascade_response(lpf, d, kFs)));
          if (ref > 250.0) continue;  // below the double-precision floor of the direct form
          worst = std::max(worst, std::abs(m.rejection_db(d) - ref));
          EXPECT_NEAR(m.rejection_db(d), ref, 1e-6 + 1e-9 * ref) << order << " " << fc << " " << d;
          // Periodic and even in the offset, like any digital response.
          EXPECT_NEAR(m.rejection_db(-d), m.rejection_db(d), 1e-9);
          EXPECT_NEAR(m.rejection_db(kFs + d), m.rejection_db(d), 1e-6);
        }
      }
    }
  }
  std::printf("[measured] max |model rejection - designed LPF rejection| = %.3g dB\n", worst);
}

TEST(InterferenceModel, OffsetForRejectionInvertsRejection) {
  for (LowpassKind kind : {LowpassKind::butterworth, LowpassKind::rc_cascade}) {
    for (int order : {1, 3, 8}) {
      const auto m = model(5, 3, kind, order, 300.0);
      for (double r : {3.0103, 20.0, 60.0, 120.0}) {
        const double d = m.offset_for_rejection_hz(r);
        EXPECT_NEAR(m.rejection_db(d), r, 1e-9 * r) << order;
      }
      EXPECT_NEAR(m.offset_for_rejection_hz(10 * std::log10(2.0)), 300.0, 1e-9);
    }
  }
  // Butterworth 8 at 300 Hz: 60 dB needs 10^(6/16) * 300 Hz ~ 711 Hz (bilinear warp aside).
  const double d60 = model().offset_for_rejection_hz(60.0);
  std::printf("[measured] Butterworth 8 / 300 Hz: 60 dB at %.2f Hz offset\n", d60);
  EXPECT_NEAR(d60, 300.0 * std::pow(10.0, 6.0 / 16.0), 1.0);
}

TEST(InterferenceModel, HandCheckedProducts) {
  const auto m = model();
  InterferenceModel::Worst w;
  // Two tones: the closest interferer is the other tone itself.
  EXPECT_NEAR(m.min_offset_hz({2000.0, 2300.0}, &w), 300.0, 1e-9);
  // Equally spaced: 2*f1 - f2 lands exactly on f0.
  EXPECT_NEAR(m.min_offset_hz({2000.0, 2500.0, 3000.0}, &w), 0.0, 1e-9);
  EXPECT_EQ(w.interferer, "|2*f1 - f2|");
  EXPECT_EQ(w.victim, 0);
  EXPECT_NEAR(m.rejection_db({2000.0, 2500.0, 3000.0}), 0.0, 1e-12);
  // Without intermodulation the same set is limited by spacing alone.
  EXPECT_NEAR(model(5, 0).min_offset_hz({2000.0, 2500.0, 3000.0}), 500.0, 1e-9);
  // 2000 and 4100 Hz: the difference product 2100 Hz sits 100 Hz from f0 ...
  EXPECT_NEAR(m.min_offset_hz({2000.0, 4100.0}, &w), 100.0, 1e-9);
  EXPECT_EQ(w.interferer, "|f0 - f1|");
  EXPECT_EQ(w.victim, 0);
  // ... and without intermodulation the harmonic 2 * 2000 sits 100 Hz from f1.
  EXPECT_NEAR(model(5, 0).min_offset_hz({2000.0, 4100.0}, &w), 100.0, 1e-9);
  EXPECT_EQ(w.interferer, "2*f0");
  EXPECT_EQ(w.victim, 1);
  // With harmonics = 1 it does not count: then DC, 2000 Hz below f0, is the closest.
  EXPECT_NEAR(model(1, 0).min_offset_hz({2000.0, 4100.0}, &w), 2000.0, 1e-9);
  EXPECT_EQ(w.interferer, "DC");
  // Single tone: DC (offset f), its own harmonics ((h-1) f) and the mixer image (2 f).
  EXPECT_NEAR(m.min_offset_hz({3000.0}, &w), 3000.0, 1e-9);
  // 30 kHz alone, no harmonics: DC at 30 kHz offset, image 2 f = 60 kHz folds to 40 kHz.
  EXPECT_NEAR(model(1, 0).min_offset_hz({30000.0}, &w), 30000.0, 1e-9);
  EXPECT_EQ(w.interferer, "DC");
}

TEST(InterferenceModel, HarmonicsAboveNyquistFoldBack) {
  const auto m = model();
  InterferenceModel::Worst w;
  // 5 * 19 kHz = 95 kHz appears at 100 - 95 = 5 kHz, 100 Hz from a tone at 5.1 kHz.
  EXPECT_NEAR(m.min_offset_hz({5100.0, 19000.0}, &w), 100.0, 1e-9);
  EXPECT_EQ(w.interferer, "5*f1");
  EXPECT_EQ(w.victim, 0);
  EXPECT_DOUBLE_EQ(w.interferer_hz, 95000.0);
  // Mixer image of a tone near Nyquist folds to fs - 2 f.
  EXPECT_NEAR(model(1, 0).min_offset_hz({49000.0}, &w), 2000.0, 1e-9);
  EXPECT_EQ(w.interferer, "mixer image 2*f0");
  EXPECT_NEAR(m.fold(123456.0), 23456.0, 1e-9);
  EXPECT_NEAR(m.fold(-70000.0), 30000.0, 1e-9);
  EXPECT_NEAR(m.fold(60000.0), 40000.0, 1e-9);
}

TEST(InterferenceModel, ProbeAgreesWithTheFromScratchEvaluation) {
  std::mt19937_64 rng(77);
  std::uniform_real_distribution<double> f(1000.0, 40000.0);
  double worst = 0.0;
  for (int trial = 0; trial < 200; ++trial) {
    const int n = 1 + trial % 9;
    const auto m = model(1 + trial % 5, trial % 6, LowpassKind::butterworth, 8, 300.0);
    std::vector<double> others;
    for (int i = 0; i < n - 1; ++i) others.push_back(f(rng));
    const InterferenceModel::Probe p(m, others);
    for (int k = 0; k < 5; ++k) {
      const double x = f(rng);
      std::vector<double> all = others;
      all.push_back(x);
      const double direct = m.min_offset_hz(all);
      const double probed = std::min(p.fixed_min_offset_hz(), p.offset_involving_hz(x));
      worst = std::max(worst, std::abs(direct - probed));
      ASSERT_NEAR(probed, direct, 1e-7) << "trial " << trial;
    }
  }
  std::printf("[measured] probe vs from-scratch: max difference %.3g Hz over 1000 sets\n", worst);
}

TEST(InterferenceModel, RejectsInvalidArguments) {
  constexpr auto bw = LowpassKind::butterworth;
  EXPECT_THROW(InterferenceModel(0.0, 5, 3, bw, 8, 300), std::invalid_argument);
  EXPECT_THROW(InterferenceModel(kFs, 0, 3, bw, 8, 300), std::invalid_argument);
  EXPECT_THROW(InterferenceModel(kFs, 5, 11, bw, 8, 300), std::invalid_argument);
  EXPECT_THROW(InterferenceModel(kFs, 5, 3, bw, 9, 300), std::invalid_argument);
  EXPECT_THROW(InterferenceModel(kFs, 5, 3, bw, 8, 5e4), std::invalid_argument);
  const auto m = model();
  EXPECT_THROW(m.min_offset_hz({2000.0, 50000.0}), std::invalid_argument);
  EXPECT_THROW(m.min_offset_hz({0.0}), std::invalid_argument);
  EXPECT_EQ(m.min_offset_hz({}), std::numeric_limits<double>::infinity());
}

}  // namespace
}  // namespace stmarray::mux
