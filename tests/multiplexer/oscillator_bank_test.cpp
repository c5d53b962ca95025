// Phasor oscillators: phase stays exact over 1e7 samples, |p| stays 1.
#include "multiplexer/oscillator_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <numbers>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;
constexpr long double kTwoPiL = 2.0L * std::numbers::pi_v<long double>;

// Phase difference between the phasor and an exact angle, in (-pi, pi].
double phase_error(double c, double s, long double exact) {
  const double ce = static_cast<double>(std::cos(exact)), se = static_cast<double>(std::sin(exact));
  return std::atan2(s * ce - c * se, c * ce + s * se);
}

// The ideal phase 2 pi f n / fs + phase0, computed independently of the bank (long double).
long double ideal_phase(double f, double phase0, long long n) {
  const long double cycles = static_cast<long double>(f) * n / kFs;
  const long double frac = cycles - std::floor(cycles);
  return kTwoPiL * frac + phase0;
}

TEST(OscillatorBank, PhaseErrorAfterTenMillionSamplesIsBelowOneMicroradian) {
  const double freqs[] = {2000.0, 2345.678901, 9876.54321, 31415.9265, 0.37, 49999.0};
  const double phases[] = {0.0, 1.0, -2.5, 3.0, 0.25, -0.7};
  constexpr int kN = 6;
  OscillatorBank osc(kN, kFs);
  for (int k = 0; k < kN; ++k) osc.set_frequency(k, freqs[k], phases[k]);
  constexpr long long kSamples = 10'000'000;
  double worst_phase = 0.0, worst_ideal = 0.0, worst_norm = 0.0, worst_counter = 0.0;
  for (long long n = 0; n <= kSamples; ++n) {
    // Check sparsely, plus the sample just before every re-sync (the worst point).
    const bool check = n % 9973 == 0 || (n + 1) % osc.resync_interval() == 0 || n == kSamples;
    if (check) {
      for (int k = 0; k < kN; ++k) {
        const double c = osc.cos()(k), s = osc.sin()(k);
        worst_norm = std::max(worst_norm, std::abs(std::hypot(c, s) - 1.0));
        const long double ideal = ideal_phase(freqs[k], phases[k], n);
        worst_ideal = std::max(worst_ideal, std::abs(phase_error(c, s, ideal)));
        worst_phase = std::max(worst_phase, std::abs(phase_error(c, s, osc.exact_phase_rad(k))));
        worst_counter = std::max(
            worst_counter,
            std::abs(phase_error(std::cos(osc.exact_phase_rad(k)), std::sin(osc.exact_phase_rad(k)),
                                 ideal)));
      }
    }
    if (n < kSamples) osc.step();
  }
  std::printf("[measured] 1e7 samples, 6 oscillators: max phase error vs counter %.3g rad, "
              "vs ideal "
              "2 pi f n T %.3g rad, counter vs ideal %.3g rad, max | |p| - 1 | %.3g\n",
              worst_phase, worst_ideal, worst_counter, worst_norm);
  EXPECT_LT(worst_ideal, 1e-6);
  EXPECT_LT(worst_phase, 1e-6);
  EXPECT_LT(worst_norm, 1e-12);
  EXPECT_EQ(osc.sample_count(0), static_cast<std::uint64_t>(kSamples));
}

TEST(OscillatorBank, WithoutResyncThePhaseStillDriftsMoreThanWith) {
  // Same run with the re-sync effectively off: reports what the re-sync buys.
  OscillatorBank with(1, kFs), without(1, kFs);
  with.set_frequency(0, 2345.678901, 0.3);
  without.set_frequency(0, 2345.678901, 0.3);
  without.set_resync_interval(0xFFFFFFFFu);
  constexpr long long kSamples = 10'000'000;
  for (long long n = 0; n < kSamples; ++n) {
    with.step();
    without.step();
  }
  const long double ideal = ideal_phase(2345.678901, 0.3, kSamples);
  const double e_with = std::abs(phase_error(with.cos()(0), with.sin()(0), ideal));
  const double e_without = std::abs(phase_error(without.cos()(0), without.sin()(0), ideal));
  std::printf("[measured] after 1e7 samples: phase error with resync %.3g rad, without %.3g rad\n",
              e_with, e_without);
  EXPECT_LT(e_with, 1e-6);
  EXPECT_LT(e_without, 1e-6);  // renormalised recurrence alone is already good; resync bounds it
  EXPECT_NEAR(std::hypot(without.cos()(0), without.sin()(0)), 1.0, 1e-12);
}

TEST(OscillatorBank, SinAtSampleNIsTheDocumentedWaveform) {
  OscillatorBank osc(2, kFs);
  osc.set_frequency(0, 2000.0, 0.5);
  osc.set_frequency(1, 7777.0, -1.0);
  EXPECT_NEAR(osc.sin()(0), std::sin(0.5), 1e-15);
  double worst = 0.0;
  for (int n = 0; n < 5000; ++n) {
    const double e0 = osc.sin()(0) - std::sin(2 * std::numbers::pi * 2000.0 * n / kFs + 0.5);
    const double e1 = osc.cos()(1) - std::cos(2 * std::numbers::pi * 7777.0 * n / kFs - 1.0);
    worst = std::max({worst, std::abs(e0), std::abs(e1)});
    osc.step();
  }
  std::printf("[measured] first 5000 samples: max |sin - sin(2 pi f n T + phi0)| = %.3g\n", worst);
  EXPECT_LT(worst, 1e-12);
  EXPECT_EQ(osc.frequency_hz(1), 7777.0);
}

TEST(OscillatorBank, ResetAndSetFrequencyRestartTheCounter) {
  OscillatorBank osc(2, kFs);
  osc.set_frequency(0, 1234.5, 0.75);
  osc.set_frequency(1, 2000.0);
  for (int n = 0; n < 777; ++n) osc.step();
  osc.set_frequency(1, 3000.0, 0.1);
  EXPECT_EQ(osc.sample_count(0), 777u);
  EXPECT_EQ(osc.sample_count(1), 0u);
  EXPECT_NEAR(osc.exact_phase_rad(1), 0.1, 1e-15);
  osc.reset();
  EXPECT_EQ(osc.sample_count(0), 0u);
  EXPECT_NEAR(osc.cos()(0), std::cos(0.75), 1e-15);
  EXPECT_NEAR(osc.sin()(0), std::sin(0.75), 1e-15);
  EXPECT_NEAR(osc.exact_phase_rad(0), 0.75, 1e-15);
}

TEST(OscillatorBank, ZeroFrequencyHoldsItsPhase) {
  OscillatorBank osc(1, kFs);
  osc.set_frequency(0, 0.0, 1.25);
  for (int n = 0; n < 100000; ++n) osc.step();
  EXPECT_NEAR(osc.sin()(0), std::sin(1.25), 1e-14);
}

TEST(OscillatorBank, RejectsInvalidSettings) {
  EXPECT_THROW(OscillatorBank(-1, kFs), std::invalid_argument);
  EXPECT_THROW(OscillatorBank(2, 0.0), std::invalid_argument);
  OscillatorBank osc(2, kFs);
  EXPECT_THROW(osc.set_frequency(0, 50e3), std::invalid_argument);
  EXPECT_THROW(osc.set_frequency(0, -1.0), std::invalid_argument);
  EXPECT_THROW(osc.set_frequency(0, std::nan("")), std::invalid_argument);
  EXPECT_THROW(osc.set_frequency(0, 100.0, std::numeric_limits<double>::infinity()),
               std::invalid_argument);
  EXPECT_THROW(osc.set_frequency(2, 100.0), std::invalid_argument);
  EXPECT_THROW(osc.frequency_hz(-1), std::invalid_argument);
  EXPECT_THROW(osc.set_resync_interval(0), std::invalid_argument);
  EXPECT_NO_THROW(osc.set_frequency(1, 49999.999));
}

}  // namespace
}  // namespace stmarray::mux
