// Tests for core/stitch/stitcher: accuracy against known truth on synthetic Si(100)-2x1:H-like
// tiles (synthetic_lattice.hpp), wrong-period safety, levelling and step heights, plain arrays.
#include "core/stitch/stitcher.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <random>

#include "core/stitch/synthetic_lattice.hpp"
#include "stitch/stitch_metrics.hpp"

namespace stmarray::stitch {
namespace {

constexpr double kDeg = M_PI / 180.0;

struct Scored {
  double rms_px = 0;
  int accepted_windows = 0;
  int wrong_accepted = 0;  // accepted windows more than 1 px from the truth
  double worst_window_px = 0;
};

Scored score(const SyntheticTiles& syn, const StitchResult& r) {
  Scored s;
  s.rms_px = metrics::position_rms_px(syn.tiles, r.transforms, syn.truth);
  for (const PairResult& p : r.pairs) {
    if (p.flag != PairFlag::kOk) continue;
    for (const WindowMatch& w : p.windows) {
      if (w.status != WindowStatus::kOk) continue;
      const double e = metrics::pair_match_error_px(syn.tiles[p.i], syn.truth[p.i], syn.tiles[p.j],
                                                    syn.truth[p.j], w.u_a, w.u_b);
      ++s.accepted_windows;
      s.worst_window_px = std::max(s.worst_window_px, e);
      s.wrong_accepted += e > 1.0;
    }
  }
  return s;
}

void report(const char* name, const StitchResult& r, const Scored& s) {
  std::printf(
      "[%s] pairs %d ok %d ambiguous %d no_match %d low_overlap %d outlier %d | "
      "RMS position error %.4f px, worst accepted window %.3f px, wrong accepted %d of %d, "
      "residual RMS %.4f px\n",
      name, r.summary.pairs, r.summary.ok, r.summary.ambiguous, r.summary.no_match,
      r.summary.low_overlap, r.summary.outlier, s.rms_px, s.worst_window_px, s.wrong_accepted,
      s.accepted_windows, r.summary.residual_rms_px);
}

TEST(Stitcher, QuarterPeriodPriorErrorNoScaleError) {
  // Per-tile prior error uniform in ±¼ period per axis (0.096 nm along rows, 0.192 nm across),
  // so pair offsets are off by up to half a period; 2x2 tips x 2x2 tiles, 42 candidate pairs.
  double worst = 0;
  for (std::uint64_t seed : {3u, 4u}) {
    SyntheticLatticeParams p;
    p.seed = seed;
    p.prior_error_nm = Eigen::Vector2d(0.25 * p.dimer_spacing_nm, 0.25 * p.row_spacing_nm);
    const SyntheticTiles syn = make_synthetic_tiles(p);
    const StitchResult r = stitch(syn.tiles);
    const Scored s = score(syn, r);
    report("quarter period", r, s);
    RecordProperty("rms_position_error_px_seed" + std::to_string(seed), std::to_string(s.rms_px));
    EXPECT_LE(s.rms_px, 0.05);
    EXPECT_EQ(s.wrong_accepted, 0);
    // all 24 edge-sharing pairs are used; the 18 corner-touching ones are too small to trust
    EXPECT_GE(r.summary.ok, 22);
    worst = std::max(worst, s.rms_px);
  }
  EXPECT_GT(worst, 0.0);
}

TEST(Stitcher, ScaleRotationAndDrift) {
  // Per-tip scale ±0.3 %, rotation ±0.2°, per-tile drift up to 1 px, 4 tips x 4 tiles.
  for (std::uint64_t seed : {3u, 9u}) {
    SyntheticLatticeParams p;
    p.seed = seed;
    p.tip_scale_error = 0.003;
    p.tip_rotation_error_rad = 0.2 * kDeg;
    p.drift_px = 1.0;
    const SyntheticTiles syn = make_synthetic_tiles(p);
    const StitchResult r = stitch(syn.tiles);
    const Scored s = score(syn, r);
    report("scale/rotation/drift", r, s);
    EXPECT_LE(s.rms_px, 0.1);
    EXPECT_EQ(s.wrong_accepted, 0);
    // the per-tip similarity is recovered relative to the mean (absolute gauge is the prior's)
    double mean_s = 0, mean_t = 0, mean_rs = 0, mean_rt = 0;
    for (std::size_t k = 0; k < syn.truth.size(); ++k) {
      mean_s += r.transforms[k].scale;
      mean_t += syn.truth[k].scale;
      mean_rs += r.transforms[k].rotation_rad;
      mean_rt += syn.truth[k].rotation_rad;
    }
    const double n = static_cast<double>(syn.truth.size());
    double worst_scale = 0, worst_rot = 0;
    for (std::size_t k = 0; k < syn.truth.size(); ++k) {
      worst_scale = std::max(worst_scale, std::abs((r.transforms[k].scale - mean_s / n) -
                                                   (syn.truth[k].scale - mean_t / n)));
      worst_rot = std::max(worst_rot, std::abs((r.transforms[k].rotation_rad - mean_rs / n) -
                                               (syn.truth[k].rotation_rad - mean_rt / n)));
    }
    std::printf("  relative scale error %.2e, rotation error %.4f deg\n", worst_scale,
                worst_rot / kDeg);
    EXPECT_LT(worst_scale, 3e-4);       // a tenth of the 0.3 % error
    EXPECT_LT(worst_rot, 0.02 * kDeg);  // a tenth of the 0.2° error
  }
}

TEST(Stitcher, WrongPeriodMatchesAreFlaggedNeverAccepted) {
  // Search window deliberately wider than a period (1.2 periods) and prior errors up to half a
  // period: lattice-equivalent peaks are inside the window. Every accepted pair must still be
  // the true match; the ones that cannot be told apart must be flagged ambiguous.
  int wrong = 0, accepted = 0, ambiguous = 0;
  for (std::uint64_t seed : {11u, 12u, 13u}) {
    SyntheticLatticeParams p;
    p.seed = seed;
    p.dangling_bond_fraction = 0.02;  // fewer defects: harder to tell periods apart
    p.prior_error_nm = Eigen::Vector2d(0.25 * p.dimer_spacing_nm, 0.25 * p.row_spacing_nm);
    const SyntheticTiles syn = make_synthetic_tiles(p);
    StitchOptions o;
    o.search_radius_nm = Eigen::Vector2d(1.2 * p.dimer_spacing_nm, 1.2 * p.row_spacing_nm);
    o.reregister_flagged = false;
    const StitchResult r = stitch(syn.tiles, o);
    const Scored s = score(syn, r);
    report("wide window", r, s);
    wrong += s.wrong_accepted;
    accepted += s.accepted_windows;
    ambiguous += r.summary.ambiguous;
  }
  std::printf(
      "  wide window: %d accepted windows, %d wrong-period accepted, %d pairs flagged ambiguous\n",
      accepted, wrong, ambiguous);
  EXPECT_EQ(wrong, 0);
  EXPECT_GT(ambiguous, 0);  // the test does exercise ambiguity
}

// Fits z = c0 + cx·x + cy·y + H·[x > x_step] to covered mosaic pixels within `half_nm` of the
// step (excluding ±gap_nm around it) and returns H.
double fitted_step_nm(const Image& z, const Image& weight, double pixel_nm,
                      const Eigen::Vector2d& origin, double x_step, double half_nm, double gap_nm) {
  Eigen::Matrix4d A = Eigen::Matrix4d::Zero();
  Eigen::Vector4d b = Eigen::Vector4d::Zero();
  for (Eigen::Index r = 0; r < z.rows(); ++r)
    for (Eigen::Index c = 0; c < z.cols(); ++c) {
      if (weight(r, c) <= 0) continue;
      const double x = origin.x() + c * pixel_nm - x_step, y = origin.y() + r * pixel_nm;
      if (std::abs(x) > half_nm || std::abs(x) < gap_nm) continue;
      const Eigen::Vector4d f(1.0, x, y, x > 0 ? 1.0 : 0.0);
      A += f * f.transpose();
      b += z(r, c) * f;
    }
  return A.ldlt().solve(b)(3);
}

TEST(Stitcher, LevellingKeepsOverlapsAtNoiseLevelAndPreservesSteps) {
  SyntheticLatticeParams p;
  p.seed = 21;
  p.step_x_nm = {21.7, 37.3};  // two single-layer steps, rows turn 90° at each
  p.z_offset_range_nm = 0.5;   // per-tile offsets ±0.5 nm …
  p.slope_range = 2e-3;        // … and planes ±2e-3 nm/nm (±0.015 nm across a tile)
  p.tip_scale_error = 0.003;
  p.tip_rotation_error_rad = 0.2 * kDeg;
  p.drift_px = 1.0;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  const StitchResult r = stitch(syn.tiles);
  EXPECT_EQ(score(syn, r).wrong_accepted, 0);

  std::vector<std::pair<int, int>> used;
  for (const PairResult& q : r.pairs)
    if (q.flag == PairFlag::kOk) used.emplace_back(q.i, q.j);
  ASSERT_GE(used.size(), 20u);
  // "noise alone": the same overlap samples with the true geometry and the true offsets/planes
  const double truth_rms = overlap_height_rms_nm(syn.tiles, syn.truth, used);
  std::vector<TileTransform> unlevelled = r.transforms;
  for (TileTransform& t : unlevelled) t.z_offset_nm = t.slope_x = t.slope_y = 0;
  const double raw_rms = overlap_height_rms_nm(syn.tiles, unlevelled, used);
  const double ratio = r.summary.overlap_height_rms_nm / truth_rms;
  std::printf(
      "[levelling] overlap RMS before %.4f nm, after %.5f nm, truth-levelled %.5f nm "
      "(sqrt(2)*noise = %.5f nm): ratio %.3f\n",
      raw_rms, r.summary.overlap_height_rms_nm, truth_rms, std::sqrt(2.0) * p.noise_nm, ratio);
  EXPECT_LE(ratio, 1.2);
  EXPECT_GT(raw_rms, 20 * r.summary.overlap_height_rms_nm);  // levelling did something

  // Step heights: fit the mosaic and the true surface (sampled on the same grid) identically.
  const SyntheticSurface surface(p);
  Image truth_z(r.mosaic_height_nm.rows(), r.mosaic_height_nm.cols());
  // the mosaic frame is the solved one; map it to the truth frame with the best similarity
  for (Eigen::Index y = 0; y < truth_z.rows(); ++y)
    for (Eigen::Index x = 0; x < truth_z.cols(); ++x)
      truth_z(y, x) = static_cast<float>(
          surface.height_nm(r.origin_nm.x() + x * r.pixel_nm, r.origin_nm.y() + y * r.pixel_nm));
  for (double xs : p.step_x_nm) {
    const double h_mosaic =
        fitted_step_nm(r.mosaic_height_nm, r.weight, r.pixel_nm, r.origin_nm, xs, 3.0, 0.6);
    const double h_truth = fitted_step_nm(truth_z, r.weight, r.pixel_nm, r.origin_nm, xs, 3.0, 0.6);
    std::printf(
        "[levelling] step at x=%.1f nm: mosaic %.5f nm, true surface %.5f nm, nominal %.3f nm, "
        "difference %.2f %%\n",
        xs, h_mosaic, h_truth, p.step_height_nm, 100 * (h_mosaic - h_truth) / p.step_height_nm);
    EXPECT_NEAR(h_mosaic, h_truth, 0.01 * p.step_height_nm);
  }
}

TEST(Stitcher, PlainArraysWithNominalPositionsFromAnyInstrument) {
  // Tiles built from flat float buffers (as from NumPy) of an aperiodic smooth random surface,
  // with nominal positions only: no lattice, so the radius falls back to fallback_radius_px.
  std::mt19937_64 rng(77);
  std::normal_distribution<double> n01(0, 1);
  const int W = 160, Hh = 120;
  const double px = 0.5;  // nm
  struct Blob {
    double x, y, a, s;
  };
  std::vector<Blob> blobs;
  std::uniform_real_distribution<double> ux(-10, 3 * W * px), us(1.5, 4.0);
  for (int k = 0; k < 1500; ++k) blobs.push_back({ux(rng), ux(rng), n01(rng), us(rng)});
  auto surface = [&](double x, double y) {
    double h = 0;
    for (const Blob& b : blobs) {
      const double d2 = (x - b.x) * (x - b.x) + (y - b.y) * (y - b.y);
      if (d2 < 25 * b.s * b.s) h += b.a * std::exp(-0.5 * d2 / (b.s * b.s));
    }
    return h;
  };
  std::vector<Tile> tiles;
  std::vector<TileTransform> truth;
  const Eigen::Vector2d shift_px[4] = {{0, 0}, {1.3, -0.7}, {-0.4, 1.6}, {0.9, 0.8}};
  for (int k = 0; k < 4; ++k) {
    const Eigen::Vector2d nominal((k % 2) * 0.8 * W * px, (k / 2) * 0.8 * Hh * px);
    std::vector<float> buffer(static_cast<std::size_t>(W * Hh));  // what NumPy would hand over
    for (int r = 0; r < Hh; ++r)
      for (int c = 0; c < W; ++c)
        buffer[static_cast<std::size_t>(r * W + c)] =
            static_cast<float>(surface(nominal.x() + (c + shift_px[k].x()) * px,
                                       nominal.y() + (r + shift_px[k].y()) * px) +
                               0.01 * n01(rng));
    Tile t;
    t.height_nm = Eigen::Map<const Image>(buffer.data(), Hh, W);
    t.pixel_nm = px;
    t.nominal_origin_nm = nominal;
    t.tip = k;  // four instruments' worth of independent scanners
    t.id = 100 + k;
    tiles.push_back(std::move(t));
    TileTransform tt;
    tt.translation_nm = nominal + shift_px[k] * px;
    truth.push_back(tt);
  }
  StitchOptions o;
  o.estimate_similarity = false;
  const StitchResult r = stitch(tiles, o);
  EXPECT_EQ(r.summary.lattice_period_nm, Eigen::Vector2d(0, 0));
  EXPECT_DOUBLE_EQ(r.summary.search_radius_nm.x(), o.fallback_radius_px * px);
  EXPECT_EQ(r.summary.ok, 4);  // the 4 edge-sharing pairs
  const double rms = metrics::position_rms_px(tiles, r.transforms, truth);
  std::printf("[plain arrays] ok %d of %d pairs, RMS position error %.4f px, mosaic %ldx%ld\n",
              r.summary.ok, r.summary.pairs, rms, static_cast<long>(r.mosaic_height_nm.cols()),
              static_cast<long>(r.mosaic_height_nm.rows()));
  EXPECT_LE(rms, 0.05);
  EXPECT_EQ(r.transforms[2].id, 102);
  EXPECT_GT((r.weight > 0).count(), static_cast<Eigen::Index>(0.95 * r.weight.size()));
}

TEST(Stitcher, LostScanLinesAreStitchedAround) {
  // Scan lines where a tip was not tracking are NaN (Array.scan): three tiles lose lines, one
  // of them inside an overlap, one a block of 4 lines. The stitch uses the rest: the same
  // pairs, positions as good as from the full tiles, no NaN in the mosaic, and the lost lines
  // outside overlaps uncovered (weight 0) rather than invented.
  SyntheticLatticeParams p;
  p.seed = 3;
  p.tips_x = p.tips_y = 1;
  const SyntheticTiles syn = make_synthetic_tiles(p);
  const StitchResult clean = stitch(syn.tiles);
  std::vector<Tile> lost = syn.tiles;
  lost[0].height_nm.row(40).setConstant(std::nanf(""));
  lost[1].height_nm.row(230).setConstant(std::nanf(""));  // in tile 1's overlap with tile 3
  lost[3].height_nm.middleRows(100, 4).setConstant(std::nanf(""));
  const StitchResult r = stitch(lost);
  const double rms_clean = metrics::position_rms_px(syn.tiles, clean.transforms, syn.truth);
  const double rms = metrics::position_rms_px(syn.tiles, r.transforms, syn.truth);
  std::printf("[lost lines] ok %d (full tiles %d), RMS position error %.4f px (full %.4f px)\n",
              r.summary.ok, clean.summary.ok, rms, rms_clean);
  EXPECT_EQ(r.summary.ok, clean.summary.ok);
  EXPECT_LT(rms, rms_clean + 0.01);
  EXPECT_TRUE(r.mosaic_height_nm.isFinite().all());
  const Eigen::Index uncovered = (r.weight == 0).count() - (clean.weight == 0).count();
  EXPECT_GT(uncovered, 0);
  EXPECT_LE(uncovered, 5 * 256);  // at most the lost lines outside overlaps
  EXPECT_LT(r.summary.overlap_height_rms_nm, 1.1 * clean.summary.overlap_height_rms_nm);
}

TEST(Stitcher, RejectsInvalidInput) {
  SyntheticLatticeParams p;
  p.tips_x = p.tips_y = 1;
  p.tile_cols = p.tile_rows = 64;
  SyntheticTiles syn = make_synthetic_tiles(p);
  std::vector<Tile> bad = syn.tiles;
  bad[1].pixel_nm *= 1.02;
  EXPECT_THROW(stitch(bad), std::invalid_argument);
  // 0.5 % between any two tiles, not from the mean: one tile of four 0.6 % off is only 0.45 %
  // from the mean, and two tiles 1 % apart are each 0.5 % from theirs
  bad = syn.tiles;
  bad[1].pixel_nm *= 1.006;
  EXPECT_THROW(stitch(bad), std::invalid_argument);
  bad[1].pixel_nm = syn.tiles[1].pixel_nm * 1.004;
  EXPECT_NO_THROW(stitch(bad));
  try {
    bad = {syn.tiles[0], syn.tiles[1]};
    bad[1].pixel_nm *= 1.01;
    stitch(bad);
    ADD_FAILURE() << "pixel sizes 1 % apart were accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("differ by 1.00 %"), std::string::npos) << e.what();
  }
  bad = syn.tiles;
  bad[1].id = bad[0].id;
  EXPECT_THROW(stitch(bad), std::invalid_argument);
  bad = syn.tiles;
  bad[2].height_nm(3, 3) = std::numeric_limits<float>::infinity();  // NaN is a pixel without data
  EXPECT_THROW(stitch(bad), std::invalid_argument);
  StitchOptions o;
  o.radius_fraction_of_period = 0.6;
  EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.ambiguity_ratio = 0.5;
  EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.search_radius_nm = Eigen::Vector2d(-1, 0.2);
  EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument);
  // nonsense that used to pass: an NCC threshold outside [−1, 1] or NaN, negative threads
  for (double ncc : {2.0, -1.5, std::nan("")}) {
    o = StitchOptions{};
    o.min_peak_ncc = ncc;
    EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument) << ncc;
  }
  o = StitchOptions{};
  o.threads = -1;
  EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.min_outlier_px = std::nan("");
  EXPECT_THROW(stitch(syn.tiles, o), std::invalid_argument);
  o = StitchOptions{};
  o.min_peak_ncc = -1.0;  // the ends of the range are fine
  EXPECT_NO_THROW(stitch(syn.tiles, o));
  EXPECT_EQ(stitch({}).transforms.size(), 0u);
}

}  // namespace
}  // namespace stmarray::stitch
