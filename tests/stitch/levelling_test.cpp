// Tests for core/stitch/levelling: offsets and planes recovered up to the gauge, robustness.
#include "core/stitch/levelling.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <cstdio>

#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

std::vector<std::pair<int, int>> grid_pairs(int nx, int ny) {
  std::vector<std::pair<int, int>> p;
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      if (x + 1 < nx) p.emplace_back(y * nx + x, y * nx + x + 1);
      if (y + 1 < ny) p.emplace_back(y * nx + x, (y + 1) * nx + x);
    }
  return p;
}

// Largest error of the solved corrections after removing the gauge: a global plane
// g0 + gx·X + gy·Y (X, Y tile centres) in the offsets, and (gx, gy) in the slopes.
double worst_offset_error_nm(const SyntheticTiles& syn, const std::vector<TileTransform>& est,
                             double* worst_slope) {
  const std::size_t n = est.size();
  Eigen::MatrixXd A(n, 3);
  Eigen::VectorXd b(n);
  for (std::size_t k = 0; k < n; ++k) {
    const Eigen::Vector2d c =
        syn.truth[k].to_mosaic(Eigen::Vector2d(0.5 * (syn.tiles[k].height_nm.cols() - 1),
                                               0.5 * (syn.tiles[k].height_nm.rows() - 1)),
                               syn.tiles[k].pixel_nm);
    A.row(k) << 1, c.x(), c.y();
    b(k) = est[k].z_offset_nm - syn.truth[k].z_offset_nm;
  }
  const Eigen::Vector3d g = A.colPivHouseholderQr().solve(b);
  *worst_slope = 0;
  for (std::size_t k = 0; k < n; ++k)
    *worst_slope = std::max({*worst_slope, std::abs(est[k].slope_x - syn.truth[k].slope_x - g(1)),
                             std::abs(est[k].slope_y - syn.truth[k].slope_y - g(2))});
  return (A * g - b).cwiseAbs().maxCoeff();
}

TEST(Levelling, RecoversOffsetsAndPlanesUpToTheGauge) {
  SyntheticLatticeParams p;
  p.seed = 8;
  p.z_offset_range_nm = 1.0;
  p.slope_range = 3e-3;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  std::vector<TileTransform> tr = syn.truth;  // true geometry, levelling to be found
  for (TileTransform& t : tr) t.z_offset_nm = t.slope_x = t.slope_y = 0;
  const LevelResult r = level_tiles(syn.tiles, tr, grid_pairs(4, 4), LevelOptions{});
  double worst_slope = 0;
  const double worst = worst_offset_error_nm(syn, tr, &worst_slope);
  std::printf(
      "[levelling] worst offset error %.2e nm, slope error %.2e; overlap RMS %.5f nm "
      "(sqrt(2)*noise %.5f)\n",
      worst, worst_slope, r.overlap_rms_nm, std::sqrt(2.0) * p.noise_nm);
  // noise-limited: 0.005 nm per pixel over ~2500 samples per overlap strip
  EXPECT_LT(worst, 3e-3);        // of offsets spread over ±1 nm
  EXPECT_LT(worst_slope, 5e-4);  // of slopes spread over ±3e-3
  EXPECT_LT(r.overlap_rms_nm, 1.2 * std::sqrt(2.0) * p.noise_nm);
  EXPECT_EQ(tr[0].z_offset_nm, tr[0].z_offset_nm);
  EXPECT_NEAR(tr[0].z_offset_nm, 0.0, 1e-6);  // first tile's offset is the reference
  for (std::size_t q = 0; q < r.pair_rms_before_nm.size(); ++q)
    EXPECT_LT(r.pair_rms_after_nm[q], r.pair_rms_before_nm[q]);
}

TEST(Levelling, RobustToAContaminatedOverlap) {
  // A 0.5 nm "tip change" blob in one tile's overlap must not tilt or lift that tile.
  SyntheticLatticeParams p;
  p.seed = 9;
  p.z_offset_range_nm = 0.5;
  SyntheticTiles syn = make_synthetic_tiles(p);
  Image& z = syn.tiles[5].height_nm;
  for (int r = 100; r < 140; ++r)
    for (int c = 228; c < 256; ++c) z(r, c) += 0.5f;
  std::vector<TileTransform> tr = syn.truth;
  for (TileTransform& t : tr) t.z_offset_nm = t.slope_x = t.slope_y = 0;
  level_tiles(syn.tiles, tr, grid_pairs(4, 4), LevelOptions{});
  double worst_slope = 0;
  const double worst = worst_offset_error_nm(syn, tr, &worst_slope);
  std::printf("[levelling] with a 0.5 nm blob: worst offset error %.2e nm, slope %.2e\n", worst,
              worst_slope);
  EXPECT_LT(worst, 5e-3);  // 1 % of the blob
}

TEST(Levelling, ValidatesInput) {
  SyntheticLatticeParams p;
  p.tips_x = p.tips_y = 1;
  p.tile_cols = p.tile_rows = 32;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  std::vector<TileTransform> tr = syn.truth;
  EXPECT_THROW(level_tiles(syn.tiles, tr, {{0, 0}}, LevelOptions{}), std::invalid_argument);
  tr.pop_back();
  EXPECT_THROW(level_tiles(syn.tiles, tr, {{0, 1}}, LevelOptions{}), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
