// RasterSchedule: pixel timing, the mapping sample -> pixel and back, commands whose pixel means
// are the pixel centres, and speeds within their limits.

#include "core/scan/raster_schedule.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace stmarray::scan {
namespace {

ScanJobSpec job() {
  ScanJobSpec s;
  s.tile_nm = 4.8;
  s.pixels = 32;  // 0.15 nm pixels
  s.lines = 6;
  s.speed_nm_per_s = 70.0;  // 214.3 samples per pixel at 100 kHz -> 214, 70.09 nm/s
  s.overlap = 0.2;
  s.tiles_x = 2;
  s.tiles_y = 2;
  s.line_settle_s = 0.0033;
  s.tile_settle_s = 0.01;
  s.tile_move_speed_nm_per_s = 300.0;
  return s;
}

TEST(RasterSchedule, PixelsLastAWholeNumberOfSamplesAndSegmentsWholePixels) {
  RasterSchedule r(job(), 1e5, 1234, 2.0);
  const std::int64_t S = r.samples_per_pixel();
  EXPECT_EQ(S, std::llround(1e5 * 0.15 / 70.0));
  EXPECT_NEAR(r.effective_speed_nm_per_s(), 1e5 * 0.15 / S, 1e-12);
  EXPECT_NEAR(r.effective_speed_nm_per_s(), 70.0, 70.0 * 0.5 / S);
  EXPECT_EQ(r.line_settle_samples() % S, 0);
  EXPECT_GE(r.line_settle_samples(), 330);
  EXPECT_EQ(r.tile_move_samples() % S, 0);
  EXPECT_GE(r.tile_move_samples(), r.move_ramp_samples() + 1000);
  EXPECT_EQ(r.line_samples(), r.line_settle_samples() + 2 * 32 * S);
  EXPECT_EQ(r.tile_samples(), r.tile_move_samples() + 6 * r.line_samples());
  EXPECT_EQ(r.total_samples(), 4 * r.tile_samples());
  EXPECT_EQ(r.at(1233).phase, RasterPhase::before);
  EXPECT_EQ(r.at(r.end_sample()).phase, RasterPhase::done);
}

TEST(RasterSchedule, EveryPixelMapsBackToItsFirstSampleAndAveragesToItsCentre) {
  const ScanJobSpec s = job();
  RasterSchedule r(s, 1e5, 0);
  const std::int64_t S = r.samples_per_pixel();
  const Eigen::Vector2d rest(0, 0);
  double worst = 0;
  for (int m = 0; m < 4; ++m)
    for (int line : {0, 3, 5})
      for (Direction d : {Direction::forward, Direction::backward})
        for (int px : {0, 1, 17, 31}) {
          const std::int64_t n0 = r.pixel_first_sample(m, line, d, px);
          const RasterPoint first = r.at(n0), last = r.at(n0 + S - 1), before = r.at(n0 - 1);
          ASSERT_EQ(first.phase,
                    d == Direction::forward ? RasterPhase::trace : RasterPhase::retrace);
          EXPECT_EQ(first.tile, m);
          EXPECT_EQ(first.line, line);
          EXPECT_EQ(first.pixel, px);
          EXPECT_EQ(last.pixel, px);
          EXPECT_EQ(first.in_segment % S, 0);
          EXPECT_TRUE(before.pixel != px || before.phase != first.phase);
          Eigen::Vector2d mean = Eigen::Vector2d::Zero();
          for (std::int64_t j = 0; j < S; ++j) mean += r.command_nm(n0 + j, rest);
          mean /= static_cast<double>(S);
          const Eigen::Vector2d centre =
              s.tile_origin_nm(m) + s.pixel_nm() * Eigen::Vector2d(px + 0.5, line + 0.5);
          worst = std::max(worst, (mean - centre).norm());
        }
  EXPECT_LT(worst, 1e-12);
}

TEST(RasterSchedule, CommandsMoveAtScanSpeedAndMovesStayUnderTheirLimit) {
  const ScanJobSpec s = job();
  const Eigen::Vector2d rest(1.5, -0.5);
  RasterSchedule r(s, 1e5, 0, rest.norm());
  const double fs = 1e5;
  double max_scan_step = 0, max_move_step = 0, max_y_step = 0;
  Eigen::Vector2d prev = r.command_nm(-1, rest);
  EXPECT_EQ(prev, rest);
  for (std::int64_t n = 0; n <= r.total_samples(); ++n) {
    const Eigen::Vector2d c = r.command_nm(n, rest);
    const RasterPoint p = r.at(n);
    const double step = (c - prev).norm();
    if ((p.phase == RasterPhase::trace || p.phase == RasterPhase::retrace) && p.in_segment > 0)
      max_scan_step = std::max(max_scan_step, step);
    if (p.phase == RasterPhase::tile_move) max_move_step = std::max(max_move_step, step);
    if (p.phase == RasterPhase::line_settle)
      max_y_step = std::max(max_y_step, std::abs(c.y() - prev.y()));
    prev = c;
  }
  EXPECT_NEAR(max_scan_step * fs, r.effective_speed_nm_per_s(), 1e-6);
  // Moves never outrun the scan (the loops stay engaged): min(300, 70) nm/s here.
  EXPECT_DOUBLE_EQ(s.move_speed_nm_per_s(), 70.0);
  EXPECT_LE(max_move_step * fs, s.move_speed_nm_per_s() * 1.001);
  EXPECT_GT(max_move_step * fs, 0.5 * s.move_speed_nm_per_s());
  // The step to the next line is spread over half the settle: pixel / (G / 2) per sample.
  EXPECT_NEAR(max_y_step, s.pixel_nm() / (0.5 * r.line_settle_samples()), 1e-12);
  EXPECT_EQ(r.command_nm(r.end_sample() + 10, rest), r.tile_end_nm(3));
}

TEST(RasterSchedule, RejectsPixelsShorterThanASample) {
  ScanJobSpec s = job();
  s.speed_nm_per_s = 1e5;
  EXPECT_THROW(RasterSchedule(s, 1e5, 0), std::invalid_argument);
  EXPECT_THROW(RasterSchedule(job(), -1.0, 0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::scan
