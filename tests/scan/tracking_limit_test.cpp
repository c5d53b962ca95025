// The tracking check (core/scan/tracking_limit.hpp). On the seed-7 Si(100)-2x1:H surface a
// dangling bond sits at (-6.62, -4.19) nm: a 16 nm tile of 128 lines at 25 nm/s crosses it and,
// without the check, the di/dz loop lags it far enough that the current reaches the ADC's
// 10 nA full scale and the tip is withdrawn although it never comes within 0.8 nm of the
// surface. The runner must refuse that job and name the limit; the limit must separate losing
// the tip from keeping it on the same dangling bond; fast scans of a bare lattice stay allowed.

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/scan/raster_schedule.hpp"
#include "core/scan/scan_runner.hpp"
#include "core/scan/tracking_limit.hpp"
#include "sim/si100_surface.hpp"
#include "sim/units.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

std::shared_ptr<sim::Si100Surface> seed7(bool features = true) {
  sim::Si100Surface::Params p;  // the defaults, as stmarray.Surface.si100_h(seed=7) has them
  p.seed = 7;
  if (!features) {
    p.natural_db_fraction = 0.0;
    p.defect_density_per_nm2 = 0.0;
  }
  return std::make_shared<sim::Si100Surface>(p);
}

// One tip, field centre at origin_nm, resting at rest_nm (scanner frame) while it approaches
// and switches to di/dz.
Rig didz_tip(std::shared_ptr<const sim::Surface> surface, Eigen::Vector2d origin_nm,
             Eigen::Vector2d rest_nm) {
  RigOptions o;
  o.chip.field_nm = 32.0;
  o.chip.chip_origin_nm = origin_nm;
  o.seed = 7;
  Rig r = testing::make_rig(std::move(surface), o);
  r.engine->set_lateral_nm(0, rest_nm.x(), rest_nm.y());
  testing::engage(r, {0});
  return r;
}

TrackingAssessment assess(const Rig& r, ScanJobSpec spec) {
  if (spec.tips.empty()) spec.tips = {0};
  const Eigen::Vector2d rest(r.engine->lateral_x_nm()[0], r.engine->lateral_y_nm()[0]);
  RasterSchedule schedule(spec, r.engine->sample_rate_hz(), r.engine->sample(), rest.norm());
  return assess_tracking(spec, schedule, *r.engine, *r.geometry, 0);
}

TEST(TrackingLimit, RefusesATileItsTipCannotTrackAndNamesTheLimit) {
  Rig r = didz_tip(seed7(), {0.0, 0.0}, {0.0, 0.0});
  ScanJobSpec job;
  job.tile_nm = 16.0;
  job.pixels = 128;
  job.speed_nm_per_s = 25.0;
  std::vector<ScanStatus> statuses;
  ScanRunOptions opt;
  opt.on_status = [&](const ScanStatus& s) { statuses.push_back(s); };
  ScanRunner runner(*r.engine, *r.geometry);
  const std::int64_t before = r.engine->sample();
  std::string what;
  try {
    runner.run(job, opt);
  } catch (const std::invalid_argument& e) {
    what = e.what();
  }
  ASSERT_FALSE(what.empty()) << "the job ran although its tip cannot track it";
  EXPECT_NE(what.find("tracking limit"), std::string::npos) << what;
  EXPECT_NE(what.find("tip 0"), std::string::npos) << what;
  EXPECT_EQ(r.engine->sample(), before) << "nothing may run before the check";
  ASSERT_FALSE(statuses.empty());
  EXPECT_EQ(statuses.back().state, JobState::rejected);
  EXPECT_EQ(statuses.back().reason, what);

  const TrackingAssessment a = assess(r, job);
  std::printf("16 nm tile at 25 nm/s: limit %.2f nm/s (tip %d, slope %.1f /nm at (%.2f, %.2f) nm, "
              "peak ln %.2f, headroom ln %.2f)\n",
              a.max_speed_nm_per_s, a.limiting_tip, a.tips[0].feature_ln_slope_per_nm,
              a.tips[0].feature_nm.x(), a.tips[0].feature_nm.y(), a.tips[0].predicted_peak_ln,
              a.tips[0].headroom_ln);
  EXPECT_GT(a.max_speed_nm_per_s, 15.0);
  EXPECT_LT(a.max_speed_nm_per_s, 25.0);
  EXPECT_NEAR(a.tips[0].feature_nm.x(), -6.62, 0.3);
  EXPECT_NEAR(a.tips[0].feature_nm.y(), -4.19, 0.3);
  EXPECT_TRUE(a.tips[0].adc_limited);

  // The same tile at 8 nm/s is well inside the limit.
  job.speed_nm_per_s = 8.0;
  EXPECT_FALSE(assess(r, job).marginal());
}

// A 2 nm tile whose first line runs over the dangling bond: above the predicted limit the tip is
// lost, below it the tip tracks every line (the check itself switched off).
TEST(TrackingLimit, TheLimitSeparatesLosingTheTipFromTrackingIt) {
  // Field centre 0.19 nm above the dangling bond's line, resting on that line left of the tile.
  const Eigen::Vector2d origin(-6.6, -4.0), rest(-2.0, -0.1875);
  ScanJobSpec job;
  job.tile_nm = 2.0;
  job.pixels = 16;
  job.lines = 4;  // lines at y = -4.1875 ... -3.8125 nm
  job.check_tracking = false;
  double limit = 0.0;
  {
    Rig r = didz_tip(seed7(), origin, rest);
    job.speed_nm_per_s = 20.0;
    const TrackingAssessment a = assess(r, job);
    limit = a.max_speed_nm_per_s;
    ASSERT_TRUE(std::isfinite(limit));
    EXPECT_NEAR(a.tips[0].feature_nm.x(), -6.62, 0.3);
  }
  for (const double f : {1.15, 0.85}) {
    Rig r = didz_tip(seed7(), origin, rest);
    job.speed_nm_per_s = f * limit;
    ScanRunner runner(*r.engine, *r.geometry);
    const ScanResult res = runner.run(job);
    const bool lost = res.status.tips_failed > 0;
    std::printf("%.2f x the %.2f nm/s limit: %s (status %s, min gap %.3f nm)\n", f, limit,
                lost ? "tip lost" : "tracked", loop::to_string(r.engine->loops().status(0)),
                r.bank->min_gap_nm(0));
    EXPECT_GT(r.bank->min_gap_nm(0), 0.5) << "the tip never comes near the surface";
    if (f > 1.0) {
      EXPECT_TRUE(lost) << "predicted to be lost at " << job.speed_nm_per_s << " nm/s";
      EXPECT_EQ(r.engine->loops().status(0), loop::TipStatus::tip_crash);
    } else {
      EXPECT_FALSE(lost) << "predicted to track at " << job.speed_nm_per_s << " nm/s";
      EXPECT_TRUE(res.tile(0, 0).valid());
    }
  }
}

TEST(TrackingLimit, FastScansOfABareLatticeStayAllowed) {
  Rig r = didz_tip(seed7(false), {0.0, 0.0}, {0.0, 0.0});
  ScanJobSpec job;
  job.tile_nm = 8.0;
  job.pixels = 64;
  job.speed_nm_per_s = 100.0;  // the paper's speed: the corrugation cannot lose a tip
  const TrackingAssessment a = assess(r, job);
  std::printf("bare lattice with steps at 100 nm/s: predicted peak ln %.2f (headroom ln %.2f), "
              "steepest slope %.1f /nm, limit %g nm/s\n",
              a.tips[0].predicted_peak_ln, a.tips[0].headroom_ln,
              a.tips[0].feature_ln_slope_per_nm, a.max_speed_nm_per_s);
  EXPECT_FALSE(a.exceeded()) << a.describe();
  EXPECT_FALSE(a.marginal()) << a.describe();
  EXPECT_GT(a.tips[0].feature_ln_slope_per_nm, 0.0);
  {  // and the tip does track it (steps included)
    ScanRunner runner(*r.engine, *r.geometry);
    const ScanResult res = runner.run(job);
    EXPECT_EQ(res.status.tips_failed, 0u) << loop::to_string(r.engine->loops().status(0));
    EXPECT_TRUE(res.tile(0, 0).valid());
  }

  // A feature slope given by hand (a surface the check cannot sample) limits even here:
  // v_max = min(H_adc, crash margin) K_v / (c s).
  job.feature_ln_slope_per_nm = 20.0;
  const TrackingAssessment b = assess(r, job);
  const TipTracking& t = b.tips[0];
  const double h = std::min(std::log(t.full_scale_A / t.operating_current_A),
                            loop::SafetyParams{}.crash_ln_margin);
  EXPECT_NEAR(b.max_speed_nm_per_s, h * t.velocity_constant_per_s / (kTrackingTransientFactor * 20.0),
              1e-9 * b.max_speed_nm_per_s);
  EXPECT_TRUE(b.exceeded());
  // The di/dz loop's velocity constant is 2 pi f_x (the engine's gain design, f_x ~ 39 Hz).
  EXPECT_NEAR(t.velocity_constant_per_s / (2.0 * kPi), 38.97, 0.5);

  // The tip's own crash margin, when tighter than the ADC headroom, sets the limit.
  loop::SafetyParams tight;
  tight.crash_ln_margin = 1.0;
  r.engine->loops().set_safety(0, tight);
  const TrackingAssessment c = assess(r, job);
  EXPECT_NEAR(c.max_speed_nm_per_s,
              std::min(std::log(t.full_scale_A / t.operating_current_A), 1.0) *
                  t.velocity_constant_per_s / (kTrackingTransientFactor * 20.0),
              1e-9 * c.max_speed_nm_per_s);
  EXPECT_LT(c.max_speed_nm_per_s, b.max_speed_nm_per_s);
}

TEST(TrackingLimit, ValidatesTheFeatureSlope) {
  ScanJobSpec job;
  job.feature_ln_slope_per_nm = -1.0;
  EXPECT_THROW(job.validate(), std::invalid_argument);
  job.feature_ln_slope_per_nm = std::nan("");
  EXPECT_THROW(job.validate(), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::scan
