// Tests for core/stitch/stitcher: pixel noise leaves the solved scale and tile positions
// unbiased (global_solve.hpp (2)), and a true scale error is recovered as far as the data and
// the priors determine it.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/stitch/stitcher.hpp"
#include "core/stitch/synthetic_lattice.hpp"

namespace stmarray::stitch {
namespace {

constexpr int kTilePx = 160;
constexpr double kPixelNm = 0.06;
constexpr double kStepNm = 0.75 * kTilePx * kPixelNm;  // 25 % overlap

struct Truth {
  std::vector<Tile> tiles;
  std::vector<double> scale;  // per tile
};

// 2x2 tiles exactly at their nominal places (the truth), tile k of tip tips[k] with scale
// scales[tips[k]], sampled from the synthetic surface (defects, no steps) plus white noise.
Truth grid_2x2(const std::vector<int>& tips, const std::vector<double>& scales, double noise_nm,
               std::uint64_t seed) {
  SyntheticLatticeParams p;
  p.seed = seed;
  p.dangling_bond_fraction = 0.1;
  const SyntheticSurface surface(p);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  Truth t;
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector2d origin(1.0 + (k % 2) * kStepNm, 1.0 + (k / 2) * kStepNm);
    const double s = scales[tips[k]];
    Tile tile;
    tile.height_nm.resize(kTilePx, kTilePx);
    for (int r = 0; r < kTilePx; ++r)
      for (int c = 0; c < kTilePx; ++c)
        tile.height_nm(r, c) = static_cast<float>(
            surface.height_nm(origin.x() + s * c * kPixelNm, origin.y() + s * r * kPixelNm) +
            noise_nm * g(rng));
    tile.pixel_nm = kPixelNm;
    tile.nominal_origin_nm = origin;
    tile.tip = tips[k];
    tile.id = k;
    t.tiles.push_back(std::move(tile));
    t.scale.push_back(s);
  }
  return t;
}

double worst_position_error_nm(const Truth& t, const StitchResult& r) {
  double worst = 0;
  for (std::size_t k = 0; k < t.tiles.size(); ++k)
    worst = std::max(worst, (r.transforms[k].translation_nm - t.tiles[k].nominal_origin_nm).norm());
  return worst;
}

bool edge_pairs_ok(const StitchResult& r) {
  int ok = 0;
  for (const PairResult& p : r.pairs)
    ok += p.flag == PairFlag::kOk && (p.j - p.i == 1 || p.j - p.i == 2) && !(p.i == 1 && p.j == 2);
  return ok == 4;
}

TEST(StitcherNoise, PixelNoiseDoesNotShrinkTheScale) {
  // One tip, true scale 1, tiles at their nominal places. The residual in nm shrank with the
  // scale, so noise bought a smaller scale: 0.63 % at 5 pm, 1.9 % at 10 pm, with tiles off by
  // 23 and 68 pm. Stated tolerance, per seed: |s − 1| < 3e-4 and every tile within 9 pm
  // (0.15 px) of the truth, for the 4 edge-sharing pairs all used (corner pairs may be flagged).
  for (double noise_nm : {0.0, 0.005, 0.010}) {
    double worst_scale = 0, worst_pos = 0;
    for (std::uint64_t seed : {1u, 2u, 3u}) {
      const Truth t = grid_2x2({0, 0, 0, 0}, {1.0}, noise_nm, seed);
      const StitchResult r = stitch(t.tiles);
      EXPECT_TRUE(edge_pairs_ok(r));
      worst_scale = std::max(worst_scale, std::abs(r.transforms[0].scale - 1.0));
      worst_pos = std::max(worst_pos, worst_position_error_nm(t, r));
    }
    std::printf("[noise %2.0f pm] worst |scale − 1| %.1e, worst tile position error %.2f pm\n",
                noise_nm * 1e3, worst_scale, worst_pos * 1e3);
    EXPECT_LT(worst_scale, 3e-4);
    EXPECT_LT(worst_pos, 0.009);
  }
}

TEST(StitcherNoise, TrueScaleErrorIsRecoveredAsFarAsTheDataAndPriorsFixIt) {
  // Tiles at scale 1.003, 5 pm noise, means over 12 seeds. One tip's overlaps all show one
  // displacement, so only the priors fix its absolute scale (global_solve_test: a = 1 +
  // (s − 1)·I/(I + 1/σ_s²), I = Σ|N_k − N̄|²/(s·σ_T)²): with σ_T = 0.05 nm that is 80 % of the
  // 0.3 %, with no scale prior to speak of all of it. Between two tips the data see the scale
  // ratio directly, whatever the priors. Stated tolerance: 1.5e-4 on each mean (the per-seed
  // spread is ~3e-4, so ~3 standard errors).
  const double s_true = 1.003;
  StitchOptions o;
  o.prior_sigma_nm = 0.05;
  StitchOptions o_free = o;
  o_free.scale_prior_sigma = 1.0;
  const double spread_nm2 = 4 * 2 * (0.5 * kStepNm) * (0.5 * kStepNm);
  const double info = spread_nm2 / (s_true * s_true * o.prior_sigma_nm * o.prior_sigma_nm);
  const double ws = 1.0 / (o.scale_prior_sigma * o.scale_prior_sigma);
  const double expected = 1.0 + (s_true - 1.0) * info / (info + ws);
  double mean_s = 0, mean_free = 0, mean_ratio = 0, worst_pos_free = 0;
  const std::vector<std::uint64_t> seeds{1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12};
  for (std::uint64_t seed : seeds) {
    const Truth one_tip = grid_2x2({0, 0, 0, 0}, {s_true}, 0.005, seed);
    mean_s += stitch(one_tip.tiles, o).transforms[0].scale / seeds.size();
    const StitchResult r_free = stitch(one_tip.tiles, o_free);
    mean_free += r_free.transforms[0].scale / seeds.size();
    worst_pos_free = std::max(worst_pos_free, worst_position_error_nm(one_tip, r_free));
    const Truth two_tips = grid_2x2({0, 1, 0, 1}, {1.0, s_true}, 0.005, seed);
    const StitchResult r2 = stitch(two_tips.tiles);
    EXPECT_TRUE(edge_pairs_ok(r2));
    mean_ratio += r2.transforms[1].scale / r2.transforms[0].scale / seeds.size();
  }
  std::printf(
      "[scale 1.003, 5 pm noise] one tip: %.5f (priors' MAP %.5f), without a scale prior "
      "%.5f (tiles within %.2f pm); two tips: scale ratio %.5f\n",
      mean_s, expected, mean_free, worst_pos_free * 1e3, mean_ratio);
  EXPECT_NEAR(mean_s, expected, 1.5e-4);
  EXPECT_NEAR(mean_free, s_true, 1.5e-4);
  EXPECT_LT(worst_pos_free, 0.006);
  EXPECT_NEAR(mean_ratio, s_true, 1.5e-4);
}

}  // namespace
}  // namespace stmarray::stitch
