// The planner's decision: the largest count a refusal states is accepted and
// one more refused; keeping fewer harmonics clear never turns an accepted
// request into a refusal without a count; and, for seeded random requests,
// every accepted plan passes an independent recount (band, resonance images of
// f and 2f, every modelled interferer, the harmonics left out) while every
// refusal is an InfeasiblePlan whose largest count is accepted and whose count
// + 1 is refused.
#include "multiplexer/plan_decision.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <random>
#include <string>
#include <vector>

#include "multiplexer/biquad.hpp"

namespace stmarray::mux {
namespace {

double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

double alias_hz(double x, double fs) {  // |x - m fs| over every m, the smallest
  double best = INFINITY;
  for (int m = -40; m <= 40; ++m) best = std::min(best, std::abs(x - m * fs));
  return best;
}

// Worst rejection (dB) of anything reaching a passband, recounted from scratch:
// DC, harmonics 1..H of every tone (not a tone's own fundamental), two-tone
// products up to intermod_order, the mixer image, and with the depth known the
// harmonics above H at their junction level.
double recount_rejection_db(const std::vector<double>& f, const FrequencyPlanRequest& r) {
  const double fs = r.sample_rate_hz;
  const auto lpf = design_lowpass(r.lpf_kind, r.lpf_order, r.lpf_cutoff_hz, fs);
  auto rej = [&](double offset) { return -20.0 * std::log10(std::abs(cascade_response(lpf, offset, fs))); };
  double worst = INFINITY;
  auto hit = [&](std::size_t k, double g, double level_db) {
    for (double x : {g - f[k], g + f[k]}) worst = std::min(worst, level_db + rej(alias_hz(x, fs)));
  };
  const std::size_t n = f.size();
  for (std::size_t k = 0; k < n; ++k) {
    hit(k, 0.0, 0.0);
    worst = std::min(worst, rej(alias_hz(2 * f[k], fs)));
    for (std::size_t j = 0; j < n; ++j) {
      for (int h = 1; h <= r.harmonics; ++h) {
        if (j != k || h > 1) hit(k, h * f[j], 0.0);
      }
      if (r.modulation_depth > 0.0) {
        for (int h = r.harmonics + 1; h <= r.harmonics + 60; ++h) {
          hit(k, h * f[j], harmonic_level_db(h, r.modulation_depth));
        }
      }
      for (std::size_t i = 0; i < n; ++i) {
        if (i == j) continue;
        for (int a = 1; a <= r.intermod_order; ++a) {
          for (int b = 1; a + b <= r.intermod_order; ++b) {
            hit(k, a * f[i] + b * f[j], 0.0);
            hit(k, std::abs(a * f[i] - b * f[j]), 0.0);
          }
        }
      }
    }
  }
  return worst;
}

double nearest_image_hz(double x, double fr, double fs) {
  double best = INFINITY;
  for (int k = -6; k <= 6; ++k) {
    best = std::min({best, std::abs(x - (k * fs + fr)), std::abs(x - (k * fs - fr))});
  }
  return best;
}

// Empty if the plan passes the recount, else what failed.
std::string recount(const FrequencyPlan& p, const FrequencyPlanRequest& r) {
  std::string why;
  if (p.frequencies_hz.size() != static_cast<std::size_t>(r.tips_per_channel)) why += "count; ";
  for (double f : p.frequencies_hz) {
    if (f < r.band_lo_hz - 1e-9 || f > r.band_hi_hz + 1e-9) why += "band " + std::to_string(f) + "; ";
    if (r.actuator_resonance_hz > 0.0) {
      if (nearest_image_hz(f, r.actuator_resonance_hz, r.sample_rate_hz) < r.resonance_guard_hz - 1e-6)
        why += "f on resonance " + std::to_string(f) + "; ";
      if (r.resonance_guard_2f &&
          nearest_image_hz(2 * f, r.actuator_resonance_hz, r.sample_rate_hz) < r.resonance_guard_hz - 1e-6)
        why += "2f on resonance " + std::to_string(f) + "; ";
    }
  }
  const double db = recount_rejection_db(p.frequencies_hz, r);
  if (db < r.min_rejection_db - 1e-6) why += "recounted " + std::to_string(db) + " dB; ";
  if (db < p.guaranteed_rejection_db - 1e-3) why += "guarantee above recount; ";
  return why;
}

// plan_frequencies' answer for n tones: accepted (true), refused with
// InfeasiblePlan (false); any other exception fails the test.
bool accepted(FrequencyPlanRequest r, int n, InfeasiblePlan* refusal = nullptr) {
  r.tips_per_channel = n;
  try {
    const FrequencyPlan p = plan_frequencies(r);
    EXPECT_EQ(recount(p, r), "") << n << " tones";
    return true;
  } catch (const InfeasiblePlan& e) {
    if (refusal) *refusal = e;
    return false;
  }
}

void expect_true_largest_count(const FrequencyPlanRequest& r, const char* name) {
  InfeasiblePlan e("", 0, 0, 0.0);
  ASSERT_FALSE(accepted(r, r.tips_per_channel, &e)) << name;
  const int largest = e.largest_feasible_count();
  EXPECT_LT(largest, r.tips_per_channel) << name;
  if (largest >= 1) EXPECT_TRUE(accepted(r, largest)) << name << ": largest " << largest;
  if (largest + 1 < r.tips_per_channel) EXPECT_FALSE(accepted(r, largest + 1)) << name;
}

FrequencyPlanRequest simulated(const char* actuator, double fs) {
  FrequencyPlanRequest r;
  r.sample_rate_hz = fs;
  r.actuator_resonance_hz = std::string(actuator) == "mems" ? 25e3 : 4e3;
  r.modulation_depth = 0.726;
  r.intermod_level = 0.0;
  return r;
}

// QA's cases: each stated count was refused (a harmonic above `harmonics` broke
// it).
TEST(PlanDecision, TheLargestCountStatedIsAcceptedAndOneMoreRefused) {
  FrequencyPlanRequest a = simulated("piezotube", 100e3);
  a.tips_per_channel = 15;
  a.band_lo_hz = 7241.9;
  a.band_hi_hz = 21490.8;
  a.lpf_order = 4;
  a.harmonics = 3;
  a.min_rejection_db = 80.0;
  expect_true_largest_count(a, "piezotube, 15 tones, order 4, harmonics 3");
  FrequencyPlanRequest b = simulated("mems", 200e3);
  b.tips_per_channel = 15;
  b.band_lo_hz = 36682.3;
  b.band_hi_hz = 56034.2;
  b.harmonics = 4;
  b.min_rejection_db = 80.0;
  expect_true_largest_count(b, "MEMS at 200 kHz, 15 tones, harmonics 4");
  FrequencyPlanRequest c = simulated("piezotube", 50e3);
  c.tips_per_channel = 6;
  c.band_lo_hz = 9306.9;
  c.band_hi_hz = 10777.8;
  c.lpf_kind = LowpassKind::rc_cascade;
  c.harmonics = 3;
  c.intermod_order = 4;
  c.min_rejection_db = 80.0;
  c.periodic_comb = true;
  expect_true_largest_count(c, "piezotube comb, RC cascade 8");
}

// Keeping only the fundamentals clear (harmonics = 1) put one tone on 20 kHz =
// fs/5, whose 4th harmonic aliases onto itself, and refused even a single tip,
// while harmonics = 4 was accepted (the spacing-maximising search picks the
// largest comb base; the decision's tones are kept).
TEST(PlanDecision, KeepingFewerHarmonicsClearDoesNotTurnAnAcceptedRequestIntoARefusal) {
  FrequencyPlanRequest r = simulated("mems", 100e3);
  r.band_lo_hz = 5e3;
  r.band_hi_hz = 20e3;
  r.lpf_order = 4;
  r.lpf_cutoff_hz = 100.0;
  for (int n : {1, 2, 4}) {
    for (int h : {4, 1}) {
      r.harmonics = h;
      EXPECT_TRUE(accepted(r, n)) << n << " tones, harmonics " << h;
    }
  }
}

// Random requests over actuators, sample rates, bands, filters and counts
// (seeded).
TEST(PlanDecision, RandomRequestsArePlannedTruthfullyOrRefusedWithATrueLargestCount) {
  std::mt19937 rng(20261212);
  auto uni = [&](double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng); };
  auto pick = [&](int lo, int hi) { return std::uniform_int_distribution<int>(lo, hi)(rng); };
  const double t0 = cpu_seconds();
  int n_accepted = 0, n_refused = 0;
  for (int trial = 0; trial < 24; ++trial) {
    const double fs = std::vector<double>{40e3, 50e3, 100e3, 200e3}[pick(0, 3)];
    FrequencyPlanRequest r = simulated(pick(0, 1) ? "mems" : "piezotube", fs);
    if (pick(0, 4) == 0) r.actuator_resonance_hz = 0.0;
    r.band_lo_hz = uni(0.02, 0.3) * fs;
    r.band_hi_hz = std::min(0.49 * fs, r.band_lo_hz + uni(0.03, 0.2) * fs);
    r.lpf_kind = pick(0, 3) == 0 ? LowpassKind::rc_cascade : LowpassKind::butterworth;
    r.lpf_order = pick(2, 8);
    r.lpf_cutoff_hz = uni(30.0, 300.0);
    r.harmonics = pick(1, 5);
    r.intermod_order = pick(2, 3);
    r.min_rejection_db = uni(50.0, 90.0);
    r.modulation_depth = std::vector<double>{0.0, 0.726, 1.45}[pick(0, 2)];
    r.periodic_comb = pick(0, 6) == 0;
    r.tips_per_channel = pick(1, 6);
    char name[200];
    std::snprintf(name, sizeof name,
                  "trial %d: fs %g, band %.1f-%.1f, res %g, order %d at %.1f, H %d, "
                  "M %d, %.1f dB, depth %g, comb %d, n %d",
                  trial, fs, r.band_lo_hz, r.band_hi_hz, r.actuator_resonance_hz, r.lpf_order,
                  r.lpf_cutoff_hz, r.harmonics, r.intermod_order, r.min_rejection_db, r.modulation_depth,
                  r.periodic_comb, r.tips_per_channel);
    SCOPED_TRACE(name);
    InfeasiblePlan e("", 0, 0, 0.0);
    if (accepted(r, r.tips_per_channel, &e)) {
      ++n_accepted;
      continue;
    }
    ++n_refused;
    const int largest = e.largest_feasible_count();
    EXPECT_EQ(e.requested_count(), r.tips_per_channel);
    EXPECT_LT(largest, r.tips_per_channel);
    if (largest >= 1) EXPECT_TRUE(accepted(r, largest)) << "largest " << largest;
    if (largest + 1 < r.tips_per_channel) EXPECT_FALSE(accepted(r, largest + 1)) << "largest " << largest;
    for (const PlanChange& ch : e.suggested_changes()) {
      FrequencyPlanRequest q = ch.applied_to(r);
      EXPECT_TRUE(accepted(q, q.tips_per_channel)) << ch.field << " = " << ch.value;
    }
  }
  std::printf("[measured] %d accepted, %d refused, %.2f s CPU\n", n_accepted, n_refused, cpu_seconds() - t0);
  EXPECT_GE(n_accepted, 4);
  EXPECT_GE(n_refused, 4);
}

}  // namespace
}  // namespace stmarray::mux
