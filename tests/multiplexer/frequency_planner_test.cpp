// Frequency planner: accepted plans meet the rejection they report (checked by an independent
// brute force), combs sit on integer multiples, impossible requests report a self-consistent
// largest count, the actuator resonance is avoided, and the tone-count trade-off shows.
#include "multiplexer/frequency_planner.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <ctime>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <string>
#include <tuple>
#include <vector>

#include "multiplexer/interference_model.hpp"

namespace stmarray::mux {
namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Process CPU time: what the planner costs, independent of how busy the shared machine is.
double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

void print_plan(const char* name, const FrequencyPlan& p, double seconds) {
  std::printf("[measured] %s (%.3f s):", name, seconds);
  for (double f : p.frequencies_hz) std::printf(" %.1f", f);
  std::printf(" Hz\n[measured]   rejection %.2f dB, closest interferer %.2f Hz (%s), "
              "loop bw %.2f Hz, max cutoff %.1f Hz -> %.2f Hz\n",
              p.guaranteed_rejection_db, p.min_offset_hz, p.worst_interferer.c_str(),
              p.loop_bandwidth_limit_hz, p.max_lpf_cutoff_hz, p.max_loop_bandwidth_hz);
}

void expect_in_band(const FrequencyPlan& p, const FrequencyPlanRequest& r) {
  ASSERT_EQ(p.frequencies_hz.size(), static_cast<std::size_t>(r.tips_per_channel));
  for (std::size_t k = 0; k < p.frequencies_hz.size(); ++k) {
    EXPECT_GE(p.frequencies_hz[k], r.band_lo_hz);
    EXPECT_LE(p.frequencies_hz[k], r.band_hi_hz);
    if (k > 0) {
      EXPECT_GT(p.frequencies_hz[k], p.frequencies_hz[k - 1]);
    }
  }
  EXPECT_EQ(plan_violations(p.frequencies_hz, r), "");
}

// Written independently of InterferenceModel: every component enumerated explicitly, aliases
// found by trying every |g - m fs|, and the attenuation taken from the designed filter itself.
double brute_force_rejection_db(const std::vector<double>& f, const FrequencyPlanRequest& r) {
  const double fs = r.sample_rate_hz;
  const auto lpf = design_lowpass(r.lpf_kind, r.lpf_order, r.lpf_cutoff_hz, fs);
  const int n = static_cast<int>(f.size());
  double worst_gain = 0.0;
  auto hit = [&](int k, double g) {
    for (int m = -20; m <= 20; ++m) {
      const double a = std::abs(g - m * fs);
      if (a > 0.5 * fs) continue;  // not the alias in [0, fs/2]
      // The mixer output at |a - f_k| and a + f_k (the latter aliased again if above fs/2).
      const double lo = std::abs(a - f[k]);
      const double hi = a + f[k] <= 0.5 * fs ? a + f[k] : fs - (a + f[k]);
      for (double d : {lo, hi}) {
        worst_gain = std::max(worst_gain, std::abs(cascade_response(lpf, d, fs)));
      }
    }
  };
  for (int k = 0; k < n; ++k) {
    hit(k, 0.0);                                         // DC
    worst_gain = std::max(worst_gain, std::abs(cascade_response(lpf, 2 * f[k], fs)));  // image
    for (int j = 0; j < n; ++j) {
      for (int h = 1; h <= r.harmonics; ++h) {
        if (j == k && h == 1) continue;
        hit(k, h * f[j]);
      }
      for (int i = 0; i < n; ++i) {
        if (i == j) continue;
        for (int a = 1; a <= r.intermod_order; ++a) {
          for (int b = 1; a + b <= r.intermod_order; ++b) {
            hit(k, a * f[i] + b * f[j]);
            hit(k, std::abs(a * f[i] - b * f[j]));
          }
        }
      }
    }
  }
  return -20.0 * std::log10(worst_gain);
}

TEST(FrequencyPlanner, FourTonesWithThePapersLockInAreAccepted) {
  FrequencyPlanRequest r;  // 4 per channel, 2-9 kHz, Butterworth 8 at 300 Hz, 60 dB
  const auto t0 = std::chrono::steady_clock::now();
  const FrequencyPlan p = plan_frequencies(r);
  const double s = seconds_since(t0);
  print_plan("4 tones 2-9 kHz 300 Hz", p, s);
  expect_in_band(p, r);
  EXPECT_GE(p.guaranteed_rejection_db, r.min_rejection_db);
  EXPECT_DOUBLE_EQ(guaranteed_rejection_db(p.frequencies_hz, r), p.guaranteed_rejection_db);
  EXPECT_EQ(p.comb_base_hz, 0.0);
  EXPECT_NE(p.describe().find("guaranteed rejection"), std::string::npos);
  std::printf("%s\n", p.describe().c_str());
}

TEST(FrequencyPlanner, SixteenTonesAreAcceptedWellUnderASecond) {
  FrequencyPlanRequest r;
  r.tips_per_channel = 16;
  r.lpf_cutoff_hz = 30.0;  // 16 tones in 2-9 kHz need a narrow lock-in
  auto t0 = std::chrono::steady_clock::now();
  double c0 = cpu_seconds();
  const FrequencyPlan p = plan_frequencies(r);
  const double s = seconds_since(t0), cpu = cpu_seconds() - c0;
  print_plan("16 tones 2-9 kHz 30 Hz", p, s);
  std::printf("[measured]   CPU %.3f s\n", cpu);
  expect_in_band(p, r);
  EXPECT_GE(p.guaranteed_rejection_db, r.min_rejection_db);
  EXPECT_GE(guaranteed_rejection_db(p.frequencies_hz, r), r.min_rejection_db);
  EXPECT_LT(cpu, 1.0);

  FrequencyPlanRequest o;  // an octave band keeps 2f and f_i + f_j out of it
  o.tips_per_channel = 16;
  o.band_lo_hz = 10e3;
  o.band_hi_hz = 19e3;
  o.lpf_cutoff_hz = 50.0;
  t0 = std::chrono::steady_clock::now();
  c0 = cpu_seconds();
  const FrequencyPlan q = plan_frequencies(o);
  const double so = seconds_since(t0), cpu_o = cpu_seconds() - c0;
  print_plan("16 tones 10-19 kHz 50 Hz", q, so);
  std::printf("[measured]   CPU %.3f s\n", cpu_o);
  expect_in_band(q, o);
  EXPECT_GE(q.guaranteed_rejection_db, o.min_rejection_db);
  EXPECT_LT(cpu_o, 1.0);
}

TEST(FrequencyPlanner, BruteForceConfirmsTheReportedRejection) {
  FrequencyPlanRequest r;
  r.tips_per_channel = 6;
  r.band_lo_hz = 3000.0;
  r.band_hi_hz = 21000.0;  // 5th harmonics up to 105 kHz: aliasing matters
  r.lpf_cutoff_hz = 100.0;
  r.lpf_order = 4;
  const FrequencyPlan p = plan_frequencies(r);
  const double brute = brute_force_rejection_db(p.frequencies_hz, r);
  print_plan("6 tones 3-21 kHz BW4 100 Hz", p, 0.0);
  std::printf("[measured] brute force %.4f dB vs reported %.4f dB\n", brute,
              p.guaranteed_rejection_db);
  EXPECT_NEAR(brute, p.guaranteed_rejection_db, 0.01);
  EXPECT_GE(brute, r.min_rejection_db);
  // And on sets that are bad on purpose, including an alias landing in a passband.
  for (const std::vector<double>& f :
       {std::vector<double>{2000, 2500, 3000}, std::vector<double>{5100, 19000},
        std::vector<double>{4000, 6100, 7900, 13000}}) {
    EXPECT_NEAR(brute_force_rejection_db(f, r), guaranteed_rejection_db(f, r), 0.01);
  }
}

TEST(FrequencyPlanner, PeriodicCombSitsOnIntegerMultiplesAndAvoidsEquallySpacedProducts) {
  FrequencyPlanRequest r;
  r.periodic_comb = true;
  r.tips_per_channel = 8;
  r.lpf_cutoff_hz = 100.0;
  const FrequencyPlan p = plan_frequencies(r);
  print_plan("comb 8 tones 2-9 kHz 100 Hz", p, 0.0);
  std::printf("[measured]   comb base %.4f Hz (fs / base = %.6f)\n", p.comb_base_hz,
              r.sample_rate_hz / p.comb_base_hz);
  expect_in_band(p, r);
  ASSERT_GT(p.comb_base_hz, 0.0);
  for (double f : p.frequencies_hz) {
    EXPECT_NEAR(f / p.comb_base_hz, std::round(f / p.comb_base_hz), 1e-9);
  }
  EXPECT_NEAR(r.sample_rate_hz / p.comb_base_hz, std::round(r.sample_rate_hz / p.comb_base_hz),
              1e-9);
  EXPECT_GE(p.guaranteed_rejection_db, r.min_rejection_db);
  EXPECT_GE(p.min_offset_hz, p.comb_base_hz * (1 - 1e-9));
  // Eight consecutive multiples of the same base: 2 f_i - f_j falls exactly on a tone.
  std::vector<double> even;
  const double first = std::ceil(r.band_lo_hz / p.comb_base_hz);
  for (int i = 0; i < 8; ++i) even.push_back((first + i) * p.comb_base_hz);
  const double even_db = guaranteed_rejection_db(even, r);
  std::printf("[measured]   equally spaced comb on the same base: %.3g dB\n", even_db);
  EXPECT_LT(even_db, 1e-6);

  // A given base.
  FrequencyPlanRequest g = r;
  g.comb_base_hz = 125.0;
  const FrequencyPlan pg = plan_frequencies(g);
  EXPECT_EQ(pg.comb_base_hz, 125.0);
  for (double f : pg.frequencies_hz) EXPECT_NEAR(f / 125.0, std::round(f / 125.0), 1e-9);
  EXPECT_GE(pg.guaranteed_rejection_db, g.min_rejection_db);
  print_plan("comb 8 tones on 125 Hz", pg, 0.0);
}

TEST(FrequencyPlanner, ImpossibleRequestReportsASelfConsistentLargestCount) {
  FrequencyPlanRequest r;
  r.tips_per_channel = 64;
  r.band_lo_hz = 2000.0;
  r.band_hi_hz = 3000.0;
  int largest = -1;
  try {
    plan_frequencies(r);
    ADD_FAILURE() << "64 tones in 2-3 kHz at 300 Hz cannot fit";
  } catch (const InfeasiblePlan& e) {
    largest = e.largest_feasible_count();
    const std::string m = e.what();
    std::printf("[measured] %s\n", m.c_str());
    EXPECT_EQ(e.requested_count(), 64);
    EXPECT_NE(m.find("64 tones"), std::string::npos);
    EXPECT_NE(m.find("Largest count that fits with these settings: " + std::to_string(largest)),
              std::string::npos);
    for (const char* advice : {"band_hi_hz", "lpf_cutoff_hz", "lpf_order", "fewer tips",
                               "harmonics", "intermod_order"}) {
      EXPECT_NE(m.find(advice), std::string::npos) << advice;
    }
  }
  ASSERT_GE(largest, 1);
  r.tips_per_channel = largest;
  EXPECT_NO_THROW(plan_frequencies(r));
  r.tips_per_channel = largest + 1;
  EXPECT_THROW(plan_frequencies(r), InfeasiblePlan);

  // A case the spacing bound does not settle: 8 tones in 2-9 kHz at 300 Hz.
  FrequencyPlanRequest h;
  h.tips_per_channel = 8;
  const auto t0 = std::chrono::steady_clock::now();
  try {
    plan_frequencies(h);
    ADD_FAILURE() << "8 tones in 2-9 kHz at 300 Hz, 60 dB, were expected not to fit";
  } catch (const InfeasiblePlan& e) {
    const double s = seconds_since(t0);
    std::printf("[measured] (%.3f s) %s\n", s, e.what());
    const int l = e.largest_feasible_count();
    EXPECT_GE(l, 4);
    EXPECT_LT(l, 8);
    EXPECT_GT(e.best_rejection_db(), 0.0);
    EXPECT_LT(e.best_rejection_db(), h.min_rejection_db);
    h.tips_per_channel = l;
    EXPECT_GE(plan_frequencies(h).guaranteed_rejection_db, h.min_rejection_db);
    h.tips_per_channel = l + 1;
    EXPECT_THROW(plan_frequencies(h), InfeasiblePlan);
  }
}

// One or two tones in a band reaching above fs/3 leave room for fewer than four comb slots per
// fs; the planner must still plan them (or refuse cleanly), and a refusal's largest count must
// then plan.
TEST(FrequencyPlanner, FewTonesInABandReachingPastAThirdOfFsArePlanned) {
  for (const auto& [n, lo, hi, fs] : std::vector<std::tuple<int, double, double, double>>{
           {1, 2e3, 34e3, 1e5}, {1, 2e3, 45e3, 1e5}, {2, 2e3, 36e3, 1e5}, {2, 2e3, 40e3, 1e5},
           {1, 2e3, 9e3, 2e4}, {2, 2e3, 9e3, 2e4}}) {
    FrequencyPlanRequest r;
    r.tips_per_channel = n;
    r.band_lo_hz = lo;
    r.band_hi_hz = hi;
    r.sample_rate_hz = fs;
    FrequencyPlan p;
    ASSERT_NO_THROW(p = plan_frequencies(r)) << n << " tones in " << lo << "-" << hi << " Hz at " << fs;
    ASSERT_EQ(p.frequencies_hz.size(), static_cast<std::size_t>(n));
    for (double f : p.frequencies_hz) {
      EXPECT_GE(f, lo);
      EXPECT_LE(f, hi);
    }
    EXPECT_GE(p.guaranteed_rejection_db, r.min_rejection_db);
  }
  FrequencyPlanRequest r;
  r.tips_per_channel = 3;
  r.band_lo_hz = 2e3;
  r.band_hi_hz = 9e3;
  r.sample_rate_hz = 2e4;
  try {
    plan_frequencies(r);
  } catch (const InfeasiblePlan& e) {
    r.tips_per_channel = e.largest_feasible_count();
    EXPECT_NO_THROW(plan_frequencies(r)) << "the largest count that fits, " << r.tips_per_channel;
  }
}

TEST(FrequencyPlanner, ActuatorResonanceGuardIsRespectedForFAndTwoF) {
  FrequencyPlanRequest free_r;
  const FrequencyPlan free_p = plan_frequencies(free_r);
  // Put the resonance right on a tone the free plan chose, and on twice another one.
  FrequencyPlanRequest r = free_r;
  r.actuator_resonance_hz = free_p.frequencies_hz[1];
  r.resonance_guard_hz = 500.0;
  EXPECT_NE(plan_violations(free_p.frequencies_hz, r), "");
  const FrequencyPlan p = plan_frequencies(r);
  print_plan("4 tones, resonance on a free-plan tone", p, 0.0);
  expect_in_band(p, r);
  for (double f : p.frequencies_hz) {
    EXPECT_GE(std::abs(f - r.actuator_resonance_hz), r.resonance_guard_hz) << f;
    EXPECT_GE(std::abs(2 * f - r.actuator_resonance_hz), r.resonance_guard_hz) << f;
  }
  EXPECT_GE(p.guaranteed_rejection_db, r.min_rejection_db);

  FrequencyPlanRequest r2 = free_r;
  r2.actuator_resonance_hz = 2.0 * free_p.frequencies_hz[0];  // 2f of the lowest tone
  r2.resonance_guard_hz = 400.0;
  EXPECT_NE(plan_violations(free_p.frequencies_hz, r2).find("2*f0"), std::string::npos);
  const FrequencyPlan p2 = plan_frequencies(r2);
  print_plan("4 tones, resonance at 2 f0 of the free plan", p2, 0.0);
  EXPECT_EQ(plan_violations(p2.frequencies_hz, r2), "");

  // A guard that swallows the whole band.
  FrequencyPlanRequest r3 = free_r;
  r3.actuator_resonance_hz = 5500.0;
  r3.resonance_guard_hz = 4000.0;
  try {
    plan_frequencies(r3);
    ADD_FAILURE() << "no room expected";
  } catch (const InfeasiblePlan& e) {
    EXPECT_EQ(e.largest_feasible_count(), 0);
    EXPECT_NE(std::string(e.what()).find("resonance"), std::string::npos);
  }
}

TEST(FrequencyPlanner, MoreTonesPerChannelMeanCloserTonesAndASlowerLoop) {
  // The trade-off: more tips on a channel pack the tones closer (min offset falls), so the
  // highest LPF cutoff that still gives the rejection falls and with it the loop bandwidth and
  // the scan speed. The requested LPF's own loop bandwidth does not depend on the count.
  FrequencyPlanRequest r;
  r.lpf_cutoff_hz = 30.0;
  double prev_offset = 1e300, prev_bw = 1e300, first_bw = 0.0, last_bw = 0.0;
  for (int n : {2, 4, 8, 16}) {
    r.tips_per_channel = n;
    const FrequencyPlan p = plan_frequencies(r);
    std::printf("[measured] n = %2d: min offset %8.2f Hz, max cutoff %8.2f Hz, max loop bw %7.2f Hz"
                ", requested-LPF loop bw %.2f Hz, %.1f nm/s for 0.4 nm features at max\n",
                n, p.min_offset_hz, p.max_lpf_cutoff_hz, p.max_loop_bandwidth_hz,
                p.loop_bandwidth_limit_hz, p.max_loop_bandwidth_hz * 0.4);
    EXPECT_LE(p.min_offset_hz, prev_offset + 1e-9) << n;
    EXPECT_LE(p.max_loop_bandwidth_hz, prev_bw + 1e-9) << n;
    EXPECT_NEAR(p.loop_bandwidth_limit_hz,
                lpf_phase_lag_frequency_hz(r.lpf_kind, r.lpf_order, r.lpf_cutoff_hz,
                                           r.sample_rate_hz),
                1e-9);
    EXPECT_NEAR(p.max_scan_speed_nm_per_s(0.384), p.loop_bandwidth_limit_hz * 0.384, 1e-9);
    // The reported max cutoff really is where the rejection meets the requirement.
    FrequencyPlanRequest at = r;
    at.lpf_cutoff_hz = p.max_lpf_cutoff_hz;
    EXPECT_NEAR(guaranteed_rejection_db(p.frequencies_hz, at), r.min_rejection_db, 1e-6);
    prev_offset = p.min_offset_hz;
    prev_bw = p.max_loop_bandwidth_hz;
    if (n == 2) first_bw = p.max_loop_bandwidth_hz;
    last_bw = p.max_loop_bandwidth_hz;
  }
  EXPECT_LT(last_bw, 0.2 * first_bw);
}

TEST(FrequencyPlanner, LoopBandwidthIsWhereTheLpfLagsFortyFiveDegrees) {
  // First order: exactly at the cutoff (bilinear pre-warp).
  EXPECT_NEAR(lpf_phase_lag_frequency_hz(LowpassKind::butterworth, 1, 300.0, 1e5), 300.0, 1e-6);
  for (int order : {2, 4, 8}) {
    const double f = lpf_phase_lag_frequency_hz(LowpassKind::butterworth, order, 300.0, 1e5);
    double lag = 0.0;
    for (const Biquad& q : design_lowpass(LowpassKind::butterworth, order, 300.0, 1e5)) {
      lag -= std::arg(q.response(f, 1e5));
    }
    EXPECT_NEAR(lag, std::numbers::pi / 4, 1e-9);
    // Proportional to the cutoff, as the paper's 300 / 500 / 700 Hz choice implies.
    const double f700 = lpf_phase_lag_frequency_hz(LowpassKind::butterworth, order, 700.0, 1e5);
    EXPECT_NEAR(f700 / f, 700.0 / 300.0, 0.01);
    std::printf("[measured] Butterworth %d: 45 deg lag at %.2f Hz (300 Hz), %.2f Hz (700 Hz)\n",
                order, f, f700);
  }
}

TEST(FrequencyPlanner, IsDeterministic) {
  FrequencyPlanRequest r;
  r.tips_per_channel = 12;
  r.lpf_cutoff_hz = 40.0;
  const auto a = plan_frequencies(r), b = plan_frequencies(r);
  EXPECT_EQ(a.frequencies_hz, b.frequencies_hz);
  EXPECT_EQ(a.guaranteed_rejection_db, b.guaranteed_rejection_db);
}

TEST(FrequencyPlanner, RejectsInvalidRequests) {
  auto bad = [](auto mutate, const char* needle) {
    FrequencyPlanRequest r;
    mutate(r);
    try {
      plan_frequencies(r);
      ADD_FAILURE() << "accepted: " << needle;
    } catch (const InfeasiblePlan&) {
      ADD_FAILURE() << "InfeasiblePlan instead of a validation error: " << needle;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  bad([](auto& r) { r.tips_per_channel = 0; }, "tips_per_channel");
  bad([](auto& r) { r.band_hi_hz = r.band_lo_hz; }, "band_hi_hz");
  bad([](auto& r) { r.band_hi_hz = 50e3; }, "band_hi_hz");
  bad([](auto& r) { r.band_lo_hz = 0.0; }, "band_lo_hz");
  bad([](auto& r) { r.lpf_order = 0; }, "lpf_order");
  bad([](auto& r) { r.lpf_order = 9; }, "lpf_order");
  bad([](auto& r) { r.lpf_cutoff_hz = 50e3; }, "lpf_cutoff_hz");
  bad([](auto& r) { r.harmonics = 0; }, "harmonics");
  bad([](auto& r) { r.intermod_order = -1; }, "intermod_order");
  bad([](auto& r) { r.sample_rate_hz = 0.0; }, "sample_rate_hz");
  bad([](auto& r) { r.actuator_resonance_hz = -5.0; }, "actuator_resonance_hz");
  bad([](auto& r) { r.resonance_guard_hz = -1.0; }, "resonance_guard_hz");
  bad([](auto& r) {  // no nearer than a tone's passband
    r.actuator_resonance_hz = 4e3;
    r.resonance_guard_hz = 1e-9;
  }, "at least lpf_cutoff_hz");
  bad([](auto& r) { r.min_rejection_db = std::nan(""); }, "min_rejection_db");
  bad([](auto& r) { r.comb_base_hz = 100.0; }, "periodic_comb");
  bad([](auto& r) {
    r.periodic_comb = true;
    r.comb_base_hz = std::sqrt(2.0) * 100.0;  // no small integer ratio to fs
  }, "comb_base_hz");
  FrequencyPlan p;
  EXPECT_THROW(p.max_scan_speed_nm_per_s(0.0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux

namespace stmarray::mux {
namespace {

FrequencyPlanRequest request(int tips, double band_lo_hz, double band_hi_hz, int lpf_order, double cutoff_hz,
                             double min_rejection_db) {
  FrequencyPlanRequest r;
  r.tips_per_channel = tips;
  r.band_lo_hz = band_lo_hz;
  r.band_hi_hz = band_hi_hz;
  r.lpf_order = lpf_order;
  r.lpf_cutoff_hz = cutoff_hz;
  r.min_rejection_db = min_rejection_db;
  return r;
}

// The junction's h-th harmonic below its first: 20 log10(I_1(x) / I_h(x)), against the
// standard library's modified Bessel functions.
TEST(FrequencyPlanner, UnmodelledHarmonicLevelIsTheBesselRatio) {
  for (double x : {0.05, 0.725, 1.452, 4.0}) {
    for (int h : {2, 3, 6, 9}) {
      const double want = 20.0 * std::log10(std::cyl_bessel_i(1.0, x) / std::cyl_bessel_i(double(h), x));
      EXPECT_NEAR(harmonic_level_db(h, x), want, 1e-9 * std::abs(want) + 1e-9) << x << " " << h;
    }
  }
  EXPECT_TRUE(std::isinf(harmonic_level_db(6, 0.0)));
  EXPECT_EQ(harmonic_level_db(1, 0.7), 0.0);
  EXPECT_THROW(harmonic_level_db(0, 0.7), std::invalid_argument);
  EXPECT_THROW(harmonic_level_db(3, -1.0), std::invalid_argument);
}

// With the modulation depth known, the harmonics not kept clear count where the plan's tones put
// them (6 x 15 kHz folds onto 10 kHz), and tones one of them would break are replaced by tones
// that keep it clear as well.
TEST(FrequencyPlanner, HarmonicsAboveTheModelledOnesCapTheGuaranteeOrAreKeptClearToo) {
  FrequencyPlanRequest r = request(2, 3e3, 15e3, 8, 30.0, 100.0);
  const FrequencyPlan unknown = plan_frequencies(r);
  EXPECT_GT(unknown.guaranteed_rejection_db, 200.0);  // the model alone: far above
  r.modulation_depth = 0.725;                          // 0.05 nm at 2 eV
  const FrequencyPlan capped = plan_frequencies(r);
  // The tones of widest spacing put the 6th harmonic, 101.6 dB down at this depth, at zero
  // offset from a passband: the guarantee was capped there. The planner now keeps it clear too
  // and maximises again, and the plan guarantees what its own harmonics leave.
  EXPECT_GT(capped.guaranteed_rejection_db, harmonic_level_db(6, 0.725) + 10.0) << capped.worst_interferer;
  EXPECT_GE(capped.unmodelled_harmonic_db, capped.guaranteed_rejection_db);
  EXPECT_LE(capped.aggregate_rejection_db, capped.guaranteed_rejection_db);
  EXPECT_NEAR(guaranteed_rejection_db(capped.frequencies_hz, r), capped.guaranteed_rejection_db, 1e-9);
  // Twice the modulation: the 6th harmonic is 72.6 dB down, and where the tones above put it it
  // would break the 100 dB. The planner keeps it clear too (as harmonics = 6 would) instead of
  // refusing, and says so in the guarantee: every harmonic left out meets the request.
  r.modulation_depth = 1.452;
  const FrequencyPlan deep = plan_frequencies(r);
  EXPECT_GE(deep.unmodelled_harmonic_db, r.min_rejection_db);
  EXPECT_GE(deep.guaranteed_rejection_db, r.min_rejection_db);
  EXPECT_NEAR(guaranteed_rejection_db(deep.frequencies_hz, r), deep.guaranteed_rejection_db, 1e-9);
  FrequencyPlanRequest six = r;
  six.harmonics = 6;
  EXPECT_GE(guaranteed_rejection_db(deep.frequencies_hz, six), r.min_rejection_db);
  r.harmonics = 7;
  EXPECT_NO_THROW(plan_frequencies(r));
  // Where no harmonic left out lands near a passband, a deep modulation costs nothing: the
  // default band at a 30 Hz LPF and 110 dB (its first near miss is the 13th harmonic).
  FrequencyPlanRequest d = request(4, 2e3, 9e3, 8, 30.0, 110.0);
  d.modulation_depth = 0.725;
  const FrequencyPlan wide = plan_frequencies(d);
  EXPECT_GT(wide.unmodelled_harmonic_db, 150.0);
  EXPECT_GT(wide.guaranteed_rejection_db, 150.0);
}

// All interferers at once can do worse than the closest one alone: with a first-order LPF the
// aggregate bound is well below the per-interferer guarantee; with eighth order, closer.
TEST(FrequencyPlanner, TheAggregateBoundSumsEveryInterfererAndNeverExceedsThePerInterfererOne) {
  const FrequencyPlanRequest r = request(8, 5e3, 12e3, 1, 1.0, 40.0);
  const FrequencyPlan p = plan_frequencies(r);
  const InterferenceModel m(r.sample_rate_hz, r.harmonics, r.intermod_order, r.lpf_kind, r.lpf_order,
                            r.lpf_cutoff_hz);
  EXPECT_NEAR(p.aggregate_rejection_db, m.aggregate_rejection_db(p.frequencies_hz), 1e-9);
  EXPECT_LT(p.aggregate_rejection_db, p.guaranteed_rejection_db - 6.0);
  // One tone: only its own image and harmonics remain; the sum is at least the closest alone.
  const std::vector<double> one{7000.0};
  EXPECT_LE(m.aggregate_rejection_db(one), m.rejection_db(one) + 1e-9);
  EXPECT_TRUE(std::isinf(m.aggregate_rejection_db({})));
  EXPECT_TRUE(std::isinf(guaranteed_rejection_db({}, r)));
}

// An electrostatic actuator pushes at 2f; above fs/4, 2f aliases to fs - 2f in the sampled
// drive, and that too must keep off the resonance.
TEST(FrequencyPlanner, TheTwoFGuardCoversItsAliasAboveAQuarterOfTheSampleRate) {
  FrequencyPlanRequest r;
  r.tips_per_channel = 1;
  r.band_lo_hz = 37e3;
  r.band_hi_hz = 38e3;
  r.actuator_resonance_hz = 25e3;
  r.resonance_guard_2f = true;
  const FrequencyPlan p = plan_frequencies(r);
  const double f = p.frequencies_hz.at(0);
  EXPECT_GE(std::abs((r.sample_rate_hz - 2.0 * f) - r.actuator_resonance_hz), r.resonance_guard_hz - 1e-6) << f;
  EXPECT_NE(plan_violations({37500.0}, r).find("aliases to 25000 Hz"), std::string::npos);
  r.resonance_guard_2f = false;  // a linear actuator does not push at 2f
  EXPECT_EQ(plan_violations({37500.0}, r), "");
}

TEST(FrequencyPlanner, ACombBaseWithTooFewSlotsBelowTheSampleRateIsRefusedByName) {
  FrequencyPlanRequest r;
  r.periodic_comb = true;
  r.comb_base_hz = 5e4;
  try {
    r.validate();
    ADD_FAILURE() << "accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("comb_base_hz"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace stmarray::mux

namespace stmarray::mux {
namespace {

// Removing one tone takes away everything it brings at once: for 2 and 3 kHz, tone 0 and its
// own second harmonic both sit 1 kHz from tone 1's passband, so the removal bound is below the
// single-interferer guarantee (by what the harmonic, 15 dB down at depth 0.725, adds).
TEST(FrequencyPlanner, TheRemovalBoundAddsWhatOneToneBrings) {
  const InterferenceModel m(1e5, 5, 3, LowpassKind::butterworth, 8, 300.0);
  const std::vector<double> tones{2000.0, 3000.0};
  const double single = m.rejection_db(tones);
  const double unknown = m.removal_rejection_db(tones, 0.0, 1.0);    // every component at unit level
  const double junction = m.removal_rejection_db(tones, 0.725, 0.0);  // harmonics as the junction makes them
  EXPECT_LE(unknown, single);
  EXPECT_LT(junction, single - 0.5);
  EXPECT_GT(junction, single - 3.0);
  EXPECT_GE(junction, unknown);
  EXPECT_TRUE(std::isinf(m.removal_rejection_db({7000.0}, 0.725, 1.0)));
  FrequencyPlanRequest r;
  r.intermod_level = 1.5;
  EXPECT_THROW(r.validate(), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux
