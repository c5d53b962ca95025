// Tests for core/stitch/lattice_period on the Si(100)-2x1 synthetic lattice.
#include "core/stitch/lattice_period.hpp"

#include <gtest/gtest.h>

#include <random>

#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

TEST(LatticePeriod, FindsDimerAndRowSpacing) {
  SyntheticLatticeParams p;
  p.tips_x = p.tips_y = p.tiles_per_tip_x = p.tiles_per_tip_y = 1;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  const Eigen::Vector2d period = estimate_lattice_period_px(syn.tiles[0].height_nm) * p.pixel_nm;
  std::printf("[period] x %.4f nm (0.384), y %.4f nm (0.768)\n", period.x(), period.y());
  EXPECT_NEAR(period.x(), 0.384, 0.384 * 0.03);
  EXPECT_NEAR(period.y(), 0.768, 0.768 * 0.03);
}

TEST(LatticePeriod, RowsTurnedAfterAStepSwapTheAxes) {
  SyntheticLatticeParams p;
  p.tips_x = p.tips_y = p.tiles_per_tip_x = p.tiles_per_tip_y = 1;
  p.step_x_nm = {-1.0};  // the whole tile is on the turned terrace
  const SyntheticTiles syn = make_synthetic_tiles(p);
  const Eigen::Vector2d period = estimate_lattice_period_px(syn.tiles[0].height_nm) * p.pixel_nm;
  EXPECT_NEAR(period.x(), 0.768, 0.768 * 0.03);
  EXPECT_NEAR(period.y(), 0.384, 0.384 * 0.03);
}

TEST(LatticePeriod, WhiteNoiseHasNoPeriod) {
  std::mt19937 rng(1);
  std::normal_distribution<float> n;
  Image z(128, 128);
  for (Eigen::Index k = 0; k < z.size(); ++k) z.data()[k] = n(rng);
  EXPECT_EQ(estimate_lattice_period_px(z), Eigen::Vector2d(0, 0));
}

}  // namespace
}  // namespace stmarray::stitch
