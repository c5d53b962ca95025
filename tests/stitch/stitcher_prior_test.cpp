// Tests for core/stitch/stitcher: a search window sized from the prior's
// uncertainty (StitchOptions::prior_uncertainty_nm) never accepts a
// wrong-period match, a wide window on a perfectly periodic lattice flags every
// pair, and pairs sheared by drift are flagged.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "core/stitch/stitcher.hpp"
#include "core/stitch/synthetic_lattice.hpp"
#include "stitch/stitch_metrics.hpp"

namespace stmarray::stitch {
namespace {

struct Scored {
  double rms_px = 0;
  int accepted_windows = 0;
  int wrong_accepted = 0;  // accepted windows more than 1 px from the truth
};

Scored score(const SyntheticTiles &syn, const StitchResult &r) {
  Scored s;
  s.rms_px = metrics::position_rms_px(syn.tiles, r.transforms, syn.truth);
  for (const PairResult &p : r.pairs) {
    if (p.flag != PairFlag::kOk) continue;
    for (const WindowMatch &w : p.windows) {
      if (w.status != WindowStatus::kOk) continue;
      ++s.accepted_windows;
      s.wrong_accepted +=
          metrics::pair_match_error_px(syn.tiles[p.i], syn.truth[p.i], syn.tiles[p.j],
                                       syn.truth[p.j], w.u_a, w.u_b) > 1.0;
    }
  }
  return s;
}

void report(const char *name, const StitchResult &r, const Scored &s) {
  std::printf(
      "[%s] R = (%.3f, %.3f) nm, several periods in window %d | pairs "
      "%d ok %d ambiguous %d "
      "no_match %d low_overlap %d sheared %d outlier %d | RMS position "
      "error %.4f px, wrong "
      "accepted %d of %d windows\n",
      name, r.summary.search_radius_nm.x(), r.summary.search_radius_nm.y(),
      r.summary.window_holds_several_periods, r.summary.pairs, r.summary.ok, r.summary.ambiguous,
      r.summary.no_match, r.summary.low_overlap, r.summary.sheared, r.summary.outlier, s.rms_px,
      s.wrong_accepted, s.accepted_windows);
}

// 2x2 tips of one tile each, 256 px at 0.06 nm, overlapping by half: prior
// errors uniform in ±0.8 nm per axis (±13 px: two dimer periods, one row
// period) — far beyond ½ period.
SyntheticLatticeParams large_prior_error(std::uint64_t seed) {
  SyntheticLatticeParams p;
  p.seed = seed;
  p.tiles_per_tip_x = p.tiles_per_tip_y = 1;
  p.overlap_fraction = 0.5;
  p.prior_error_nm = Eigen::Vector2d(0.8, 0.8);
  return p;
}

TEST(StitcherPrior, WindowCoversPriorUncertaintyAndNeverAcceptsWrongPeriod) {
  int wrong_new = 0, wrong_old = 0, ok_new = 0;
  double worst_rms = 0;
  for (std::uint64_t seed : {31u, 32u, 33u}) {
    const SyntheticLatticeParams p = large_prior_error(seed);
    const SyntheticTiles syn = make_synthetic_tiles(p);
    // today's default: a window of 0.45 period, which the prior error does not
    // fit in
    const StitchResult old = stitch(syn.tiles);
    const Scored so = score(syn, old);
    report("prior unknown (0.45 period)", old, so);
    wrong_old += so.wrong_accepted;
    // the uniform ±0.8 nm error has σ = 0.8/√3 nm per axis
    StitchOptions o;
    o.prior_uncertainty_nm = Eigen::Vector2d::Constant(0.8 / std::sqrt(3.0));
    const StitchResult r = stitch(syn.tiles, o);
    const Scored s = score(syn, r);
    report("prior uncertainty given", r, s);
    EXPECT_TRUE(r.summary.window_holds_several_periods);
    EXPECT_NEAR(r.summary.search_radius_nm.x(),
                3 * std::sqrt(2.0) * 0.8 / std::sqrt(3.0) + p.pixel_nm, 1e-12);
    wrong_new += s.wrong_accepted;
    ok_new += r.summary.ok;
    if (r.summary.ok >= 3) worst_rms = std::max(worst_rms, s.rms_px);
  }
  std::printf(
      "  wrong-period accepted windows: prior unknown %d, prior "
      "uncertainty given %d; "
      "%d pairs accepted with it, worst RMS %.4f px\n",
      wrong_old, wrong_new, ok_new, worst_rms);
  EXPECT_GT(wrong_old, 0);  // what the prior uncertainty fixes
  EXPECT_EQ(wrong_new, 0);
  EXPECT_GE(ok_new,
            9);  // of 12 edge-sharing pairs (4 per seed): defects make most unique
  // ±0.8 nm is 8x the quarter-period case (≤ 0.05 px there); more of
  // the accuracy now rests on the diagonal pairs' smaller overlaps
  EXPECT_LE(worst_rms, 0.08);
}

TEST(StitcherPrior, WideWindowOnPerfectLatticeFlagsEveryPair) {
  // No vacancies, no dangling bonds: every lattice-equivalent peak is as good
  // as the true one.
  SyntheticLatticeParams p = large_prior_error(34);
  p.vacancy_fraction = 0;
  p.dangling_bond_fraction = 0;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  StitchOptions o;
  o.prior_uncertainty_nm = Eigen::Vector2d::Constant(0.8 / std::sqrt(3.0));
  const StitchResult r = stitch(syn.tiles, o);
  const Scored s = score(syn, r);
  report("perfect lattice, wide window", r, s);
  EXPECT_EQ(r.summary.ok, 0);
  EXPECT_EQ(r.summary.ambiguous + r.summary.low_overlap, r.summary.pairs);
  EXPECT_GT(r.summary.ambiguous, 0);
}

TEST(StitcherPrior, WindowLargerThanOverlapIsLowOverlapNotAGuess) {
  SyntheticLatticeParams p = large_prior_error(35);
  const SyntheticTiles syn = make_synthetic_tiles(p);
  StitchOptions o;
  o.prior_uncertainty_nm = Eigen::Vector2d::Constant(3.0);  // R ≈ 12.8 nm > the 7.7 nm overlap
  const StitchResult r = stitch(syn.tiles, o);
  report("window > overlap", r, score(syn, r));
  EXPECT_EQ(r.summary.ok, 0);
  EXPECT_EQ(r.summary.low_overlap, r.summary.pairs);
}

// Two side-by-side tiles of one surface; b's line r is displaced along x by
// shear·r px, as a relative drift of the two tips along x during the scan would
// do.
std::vector<Tile> sheared_pair(double shear_px_per_line, std::uint64_t seed) {
  SyntheticLatticeParams p;
  p.seed = seed;
  const SyntheticSurface surface(p);
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0, p.noise_nm);
  const int n = 192;
  std::vector<Tile> tiles(2);
  for (int k = 0; k < 2; ++k) {
    Tile &t = tiles[k];
    t.pixel_nm = p.pixel_nm;
    t.nominal_origin_nm = Eigen::Vector2d(k * 0.5 * n * p.pixel_nm, 0.0);
    t.tip = t.id = k;
    t.height_nm.resize(n, n);
    for (int r = 0; r < n; ++r)
      for (int c = 0; c < n; ++c) {
        const double x =
            t.nominal_origin_nm.x() + (c + (k == 1 ? shear_px_per_line * r : 0.0)) * p.pixel_nm;
        t.height_nm(r, c) = static_cast<float>(surface.height_nm(x, r * p.pixel_nm) + noise(rng));
      }
  }
  return tiles;
}

TEST(StitcherPrior, PairShearedByDriftIsFlaggedNotAveraged) {
  for (std::uint64_t seed : {41u, 42u}) {
    StitchOptions o;
    o.estimate_similarity = false;
    // the prior must admit the drift (here up to ~10 px): with a window smaller
    // than the shear the outer windows' true peaks lie outside it, and on a
    // lattice their refinement can lock onto a lattice-equivalent point next to
    // the common peak instead
    o.prior_uncertainty_nm = Eigen::Vector2d::Constant(0.15);
    const StitchResult rigid = stitch(sheared_pair(0.0, seed), o);
    // 0.05 px per line: 9.6 px top to bottom, ~3 px between neighbouring
    // windows
    const StitchResult sheared = stitch(sheared_pair(0.05, seed), o);
    std::printf("[shear] seed %llu: rigid pair %s, sheared pair %s\n",
                static_cast<unsigned long long>(seed), to_string(rigid.pairs.at(0).flag),
                to_string(sheared.pairs.at(0).flag));
    EXPECT_EQ(rigid.pairs.at(0).flag, PairFlag::kOk);
    EXPECT_EQ(sheared.pairs.at(0).flag, PairFlag::kSheared);
    EXPECT_EQ(sheared.summary.sheared, 1);
  }
}

TEST(StitcherPrior, RejectsInvalidPriorOptions) {
  const std::vector<Tile> tiles = sheared_pair(0.0, 1);
  StitchOptions o;
  o.prior_uncertainty_nm = Eigen::Vector2d(-0.1, 0.1);
  EXPECT_THROW(stitch(tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.prior_uncertainty_k = 0;
  EXPECT_THROW(stitch(tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.max_shear = 0;
  EXPECT_THROW(stitch(tiles, o), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
