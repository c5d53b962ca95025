// ScanRunner: job validation (rejected with a reason), invalid lines from tips that are not
// tracking, cancellation, target subsets, and the pixel binner's averaging against a direct
// block-by-block record.

#include "core/scan/scan_runner.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>

#include "core/engine/trace_recorder.hpp"
#include "sim/si100_surface.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

ScanJobSpec small_job() {
  ScanJobSpec job;
  job.tile_nm = 1.0;
  job.pixels = 8;
  job.lines = 4;
  job.speed_nm_per_s = 20.0;
  return job;
}

Rig two_tips() {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  RigOptions o;
  o.chip.cols = 2;
  o.chip.pitch_nm = 50.0;
  o.chip.field_nm = 20.0;
  return testing::make_rig(std::make_shared<sim::Si100Surface>(sp), o);
}

TEST(ScanRunner, RejectsAnInvalidJobWithItsReason) {
  Rig r = two_tips();
  ScanRunner runner(*r.engine, *r.geometry);
  std::vector<ScanStatus> st;
  ScanRunOptions opt;
  opt.on_status = [&](const ScanStatus& s) { st.push_back(s); };
  ScanJobSpec job = small_job();
  job.tile_nm = 30.0;  // larger than the 20 nm field
  EXPECT_THROW(runner.run(job, opt), std::invalid_argument);
  ASSERT_EQ(st.size(), 1u);
  EXPECT_EQ(st[0].state, JobState::rejected);
  EXPECT_NE(st[0].reason.find("field of 20"), std::string::npos) << st[0].reason;
  job = small_job();
  job.tips = {5};
  EXPECT_THROW(runner.run(job, opt), std::invalid_argument);
  EXPECT_NE(st.back().reason.find("tip 5 does not exist"), std::string::npos) << st.back().reason;
  job = small_job();
  opt.blocks_per_pixel = 7;  // 500 samples per pixel
  EXPECT_THROW(runner.run(job, opt), std::invalid_argument);
  EXPECT_EQ(r.engine->sample(), 0);  // nothing ran
}

TEST(ScanRunner, TipsThatAreNotTrackingGiveNaNLinesNeverSilentValues) {
  Rig r = two_tips();
  testing::engage(r, {0, 1});
  r.engine->withdraw(1);
  ScanRunner runner(*r.engine, *r.geometry);
  int valid = 0, invalid = 0;
  ScanRunOptions opt;
  opt.on_line = [&](const ScanLineRecord& l) {
    if (l.valid) {
      ++valid;
      for (float v : l.topography_nm) EXPECT_TRUE(std::isfinite(v));
    } else {
      ++invalid;
      EXPECT_EQ(l.tip, 1);
      for (float v : l.topography_nm) EXPECT_TRUE(std::isnan(v));
      for (float v : l.didz_raw_A) EXPECT_TRUE(std::isnan(v));
    }
  };
  const ScanResult res = runner.run(small_job(), opt);
  EXPECT_EQ(valid, 8);
  EXPECT_EQ(invalid, 8);
  EXPECT_TRUE(res.tile(0, 0).valid());
  EXPECT_FALSE(res.tile(1, 0).valid());
  EXPECT_TRUE(res.tile(1, 0).forward.topography_nm.isNaN().all());
  EXPECT_EQ(res.status.state, JobState::done);
  EXPECT_EQ(res.status.tips_failed, 1u);

  // Only the withdrawn tip: the job fails, with a reason.
  ScanJobSpec job = small_job();
  job.tips = {1};
  const ScanResult only = runner.run(job);
  EXPECT_EQ(only.status.state, JobState::failed);
  EXPECT_NE(only.status.reason.find("not tracking"), std::string::npos) << only.status.reason;
  ASSERT_EQ(only.tiles.size(), 1u);
  EXPECT_EQ(only.tiles[0].tip, 1);
}

TEST(ScanRunner, CancelStopsTheJobAndReportsIt) {
  Rig r = two_tips();
  testing::engage(r, {0});
  std::atomic<bool> cancel{false};
  ScanRunOptions opt;
  opt.cancel = &cancel;
  int lines = 0;
  opt.on_line = [&](const ScanLineRecord&) {
    if (++lines == 3) cancel = true;
  };
  ScanRunner runner(*r.engine, *r.geometry);
  const ScanResult res = runner.run(small_job(), opt);
  EXPECT_TRUE(res.cancelled);
  EXPECT_EQ(res.status.state, JobState::failed);
  EXPECT_EQ(res.status.reason, "cancelled");
  EXPECT_LT(res.status.progress, 1.0);
  EXPECT_LT(res.status.items_done, res.status.items_total);
  EXPECT_EQ(res.tile(0, 0).forward.line_valid[3], 0);  // never scanned: NaN, not valid
}

// Each pixel is the mean of exactly its samples: compare with the engine's own block record of
// the same run at one block per pixel (TraceRecorder as a second observer).
TEST(ScanRunner, PixelsAreTheMeansOfTheirBlocks) {
  Rig r = two_tips();
  testing::engage(r, {0, 1});
  engine::TraceRecorder rec(2, 0, false);
  ScanRunOptions opt;
  opt.observer = &rec;
  opt.blocks_per_pixel = 5;  // 625 samples per pixel in 5 blocks: the binner averages them
  ScanRunner runner(*r.engine, *r.geometry);
  const ScanJobSpec job = small_job();
  const ScanResult res = runner.run(job, opt);
  const RasterSchedule sch(res.spec, r.engine->sample_rate_hz(), 0);
  const double fs = r.engine->sample_rate_hz();
  const std::int64_t block = res.samples_per_pixel / 5;
  double worst = 0;
  for (const ScanTile& t : res.tiles)
    for (int line = 0; line < t.lines; ++line)
      for (int px = 0; px < t.pixels; ++px) {
        // Backward pixel px: time order reversed within the retrace.
        const std::int64_t first = std::llround(t.start_time_s * fs) + line * sch.line_samples() +
                                   (2 * t.pixels - 1 - px) * res.samples_per_pixel;
        const std::int64_t b0 = (first - std::llround(res.start_time_s * fs)) / block;
        double u = 0, i = 0;
        for (int j = 0; j < 5; ++j) {
          u += rec.u_V[(b0 + j) * 2 + t.tip] / 5;
          i += rec.current_A[(b0 + j) * 2 + t.tip] / 5;
        }
        worst = std::max(worst, std::abs(t.backward.topography_nm(line, px) -
                                         r.engine->topography_nm(t.tip, u)));
        EXPECT_NEAR(t.backward.current_A(line, px), i, 1e-6 * std::abs(i));
      }
  EXPECT_LT(worst, 1e-4);  // float32 of a ~470 nm topography: 3e-5 nm resolution
}

}  // namespace
}  // namespace stmarray::scan
