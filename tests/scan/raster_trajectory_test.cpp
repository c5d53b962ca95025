// RasterTrajectory: the raster per tip, creep after tile moves, held non-target tips, and
// tip-range calls that agree with whole-bank calls.

#include "core/scan/raster_trajectory.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace stmarray::scan {
namespace {

ScanJobSpec job() {
  ScanJobSpec s;
  s.tile_nm = 10.0;
  s.pixels = 10;
  s.lines = 4;
  s.speed_nm_per_s = 1000.0;  // 100 samples per pixel
  s.overlap = 0.0;
  s.tiles_x = 3;
  s.tile_settle_s = 0.5;
  s.tile_move_speed_nm_per_s = 1000.0;
  return s;
}

TEST(RasterTrajectory, CreepSettlesExponentiallyAfterEachTileMove) {
  RasterSchedule sch(job(), 1e5, 0);
  const CreepError creep{0.02, 0.3};
  RasterTrajectory t(sch, {sch.tile_start_nm(0), {0, 0}}, {1, 1}, {creep, CreepError{}});
  // Tip 0 rests exactly at tile 0's start: its first move is zero, the creep stays zero.
  EXPECT_LT(t.creep_nm(0, sch.tile_first_sample(0) + 20000).norm(), 1e-12);
  // Move to tile 1 is +10 nm along x (from the end of tile 0) and -3 nm along y.
  const Eigen::Vector2d delta = sch.tile_start_nm(1) - sch.tile_end_nm(0);
  EXPECT_NEAR(delta.x(), 10.0, 1e-12);
  const std::int64_t n1 = sch.tile_first_sample(1);
  ASSERT_GT(sch.tile_samples(), 50000);
  for (double after_s : {0.0, 0.2, 0.45}) {
    const std::int64_t n = n1 + static_cast<std::int64_t>(after_s * 1e5);
    const Eigen::Vector2d c = t.creep_nm(0, n);
    const double expected = 1.0 - std::exp(-after_s / creep.tau_s);
    EXPECT_NEAR(c.x(), creep.fraction * delta.x() * expected, 1e-9) << after_s;
    EXPECT_NEAR(c.y(), creep.fraction * delta.y() * expected, 1e-9) << after_s;
  }
  // Into tile 2: the creep of move 1 keeps settling and move 2 adds its own.
  const std::int64_t n2 = sch.tile_first_sample(2) + 12345;
  const double t1 = (n2 - n1) / 1e5, t2 = (n2 - sch.tile_first_sample(2)) / 1e5;
  const Eigen::Vector2d d2 = sch.tile_start_nm(2) - sch.tile_end_nm(1);
  const Eigen::Vector2d want = creep.fraction * (delta * (1 - std::exp(-t1 / creep.tau_s)) +
                                                 d2 * (1 - std::exp(-t2 / creep.tau_s)));
  EXPECT_LT((t.creep_nm(0, n2) - want).norm(), 1e-9);
  // Tip 1 has no creep: its command is the schedule's.
  EXPECT_EQ(t.command_nm(1, n2), sch.command_nm(n2, {0, 0}));
}

TEST(RasterTrajectory, NonTargetTipsHoldAndRangesMatchTheWholeBank) {
  RasterSchedule sch(job(), 1e5, 500);
  std::vector<Eigen::Vector2d> rest = {{1, 2}, {3, 4}, {5, 6}, {7, 8}};
  RasterTrajectory t(sch, rest, {1, 0, 1, 1}, std::vector<CreepError>(4, CreepError{0.01, 0.2}));
  Eigen::ArrayXd xa(4), ya(4), xb(4), yb(4);
  for (std::int64_t n : {0L, 600L, 40000L, 123456L, sch.end_sample() + 5}) {
    t.positions(n, 0, 4, xa, ya);
    t.positions(n, 0, 1, xb, yb);
    t.positions(n, 1, 3, xb, yb);
    t.positions(n, 3, 4, xb, yb);
    EXPECT_TRUE((xa == xb).all() && (ya == yb).all()) << n;
    EXPECT_EQ(xa[1], 3.0);
    EXPECT_EQ(ya[1], 4.0);
  }
  EXPECT_THROW(RasterTrajectory(sch, rest, {1, 1}, std::vector<CreepError>(4)),
               std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::scan
