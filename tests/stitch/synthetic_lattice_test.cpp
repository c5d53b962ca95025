// Tests for core/stitch/synthetic_lattice: determinism, truth consistency, layout.
#include "core/stitch/synthetic_lattice.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace stmarray::stitch {
namespace {

TEST(SyntheticLattice, SeededAndConsistentWithTruth) {
  SyntheticLatticeParams p;
  p.tile_cols = p.tile_rows = 64;
  p.noise_nm = 0;
  p.tip_scale_error = 0.003;
  p.tip_rotation_error_rad = 0.0035;
  p.z_offset_range_nm = 0.3;
  p.step_x_nm = {5.0};
  const SyntheticTiles a = make_synthetic_tiles(p), b = make_synthetic_tiles(p);
  ASSERT_EQ(a.tiles.size(), 16u);
  EXPECT_TRUE((a.tiles[5].height_nm == b.tiles[5].height_nm).all());  // same seed, same data
  p.seed = 2;
  EXPECT_FALSE((make_synthetic_tiles(p).tiles[5].height_nm == a.tiles[5].height_nm).all());
  // pixel values are the surface at the true positions plus the added offset/plane
  const SyntheticSurface s(p);
  const TileTransform& t = a.truth[6];
  const Eigen::Vector2d q = t.to_mosaic(Eigen::Vector2d(10, 20), p.pixel_nm);
  const double xt = (10 - 31.5) * p.pixel_nm, yt = (20 - 31.5) * p.pixel_nm;
  p.seed = 1;
  EXPECT_NEAR(
      a.tiles[6].height_nm(20, 10),
      SyntheticSurface(p).height_nm(q.x(), q.y()) + t.z_offset_nm + t.slope_x * xt + t.slope_y * yt,
      1e-6);
  // tips own 2x2 blocks and share their similarity
  EXPECT_EQ(a.tiles[0].tip, a.tiles[5].tip);
  EXPECT_EQ(a.truth[0].scale, a.truth[5].scale);
  EXPECT_NE(a.tiles[0].tip, a.tiles[2].tip);
  (void)s;
}

TEST(SyntheticLattice, StepRaisesTheSurfaceByItsHeight) {
  SyntheticLatticeParams p;
  p.step_x_nm = {0.0};
  const SyntheticSurface s(p);
  EXPECT_NEAR(s.steps_nm(5.0) - s.steps_nm(-5.0), 0.136, 1e-9);
  EXPECT_NEAR(s.steps_nm(0.0), 0.068, 1e-9);
  EXPECT_EQ(s.terrace(-0.1), 0);
  EXPECT_EQ(s.terrace(0.1), 1);
}

TEST(SyntheticLattice, RejectsNonPhysicalParameters) {
  SyntheticLatticeParams p;
  p.overlap_fraction = 0.7;
  EXPECT_THROW(make_synthetic_tiles(p), std::invalid_argument);
  p = SyntheticLatticeParams{};
  p.vacancy_fraction = 0.6;
  p.dangling_bond_fraction = 0.5;
  EXPECT_THROW(make_synthetic_tiles(p), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
