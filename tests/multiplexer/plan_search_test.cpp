// The search's allowed set: the actuator resonance counts where sampling shows
// it, so a resonance above Nyquist is guarded at its alias, for f and for 2f.
#include "multiplexer/plan_search.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

namespace stmarray::mux {
namespace {

// The nearest k fs +- f_r to x, counted by trying every k (independent of
// fold_hz).
double nearest_image_hz(double x, double fr, double fs) {
  double best = INFINITY;
  for (int k = -6; k <= 6; ++k) {
    best = std::min({best, std::abs(x - (k * fs + fr)), std::abs(x - (k * fs - fr))});
  }
  return best;
}

// A MEMS actuator (25 kHz) sampled at 40 kHz responds at 15 kHz as at 25 kHz;
// QA found a tone planned at 14883.7 Hz, 116 Hz from that alias.
FrequencyPlanRequest mems_at_40k() {
  FrequencyPlanRequest r;
  r.tips_per_channel = 4;
  r.sample_rate_hz = 40e3;
  r.band_lo_hz = 8e3;
  r.band_hi_hz = 19.5e3;
  r.lpf_order = 4;
  r.lpf_cutoff_hz = 150.0;
  r.actuator_resonance_hz = 25e3;
  r.resonance_guard_hz = 500.0;
  r.modulation_depth = 0.7248;
  return r;
}

TEST(PlanSearch, ResonanceDistanceIsToTheNearestImageOfTheResonance) {
  for (double fs : {40e3, 100e3}) {
    for (double fr : {4e3, 25e3, 61e3}) {
      for (double x = 100.0; x < fs; x += 377.0) {
        EXPECT_NEAR(resonance_distance_hz(x, fr, fs), nearest_image_hz(x, fr, fs), 1e-9)
            << x << " " << fr << " " << fs;
      }
    }
  }
  EXPECT_NEAR(resonance_distance_hz(14883.7, 25e3, 40e3), 116.3, 1e-6);
}

TEST(PlanSearch, AResonanceAboveNyquistIsGuardedAtItsAliasForFAndTwoF) {
  const FrequencyPlanRequest r = mems_at_40k();
  for (const ToneInterval& iv : allowed_intervals(r)) {
    EXPECT_TRUE(iv.hi <= 14500.0 + 1e-9 || iv.lo >= 15500.0 - 1e-9) << iv.lo << ".." << iv.hi;
    // 2f near 15 kHz (f near 7.5 kHz) and near 25 kHz (f near 12.5 kHz).
    EXPECT_TRUE(iv.hi <= 12250.0 + 1e-9 || iv.lo >= 12750.0 - 1e-9) << iv.lo << ".." << iv.hi;
  }
  const FrequencyPlan p = plan_frequencies(r);
  for (double f : p.frequencies_hz) {
    EXPECT_GE(nearest_image_hz(f, r.actuator_resonance_hz, r.sample_rate_hz), 500.0 - 1e-9) << f;
    EXPECT_GE(nearest_image_hz(2 * f, r.actuator_resonance_hz, r.sample_rate_hz), 500.0 - 1e-9) << f;
  }
  const std::string v = plan_violations({14883.7}, r);
  EXPECT_NE(v.find("f0 = 14883.7 Hz is within 500 Hz of the actuator resonance "
                   "25000 Hz"),
            std::string::npos)
      << v;
  EXPECT_NE(v.find("shows at 15000 Hz"), std::string::npos) << v;
  EXPECT_EQ(plan_violations(p.frequencies_hz, r), "");
}

}  // namespace
}  // namespace stmarray::mux
