// Tests for core/stitch/global_solve: exact recovery from exact correspondences, gauge from the
// priors, outlier rejection, pinned similarity.
#include "core/stitch/global_solve.hpp"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {
namespace {

struct Problem {
  std::vector<SolveTile> tiles;
  std::vector<SolvePair> pairs;
  std::vector<TileTransform> truth;
  int n_tips = 0;
};

// nx × ny tiles of 200 px at 0.1 nm with 20 % overlap; tips own blocks of 2x2 tiles.
Problem make_problem(int nx, int ny, double scale_err, double rot_err, double noise_px,
                     unsigned seed) {
  Problem P;
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 1);
  const double px = 0.1, step = 160 * px;
  const int tips_x = (nx + 1) / 2;
  P.n_tips = tips_x * ((ny + 1) / 2);
  std::vector<double> s(P.n_tips), th(P.n_tips);
  for (int t = 0; t < P.n_tips; ++t) {
    s[t] = 1 + scale_err * u(rng);
    th[t] = rot_err * u(rng);
  }
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      const int tip = (x / 2) + tips_x * (y / 2);
      SolveTile t{Eigen::Vector2d(x * step, y * step), px, tip};
      TileTransform tr;
      tr.scale = s[tip];
      tr.rotation_rad = th[tip];
      tr.translation_nm = t.nominal_nm + Eigen::Vector2d(0.05 * u(rng), 0.05 * u(rng));
      P.tiles.push_back(t);
      P.truth.push_back(tr);
    }
  auto add = [&](int i, int j, bool horizontal) {
    SolvePair p{i, j, {}, true};
    for (int w = 0; w < 3; ++w) {
      const Eigen::Vector2d ui =
          horizontal ? Eigen::Vector2d(180, 33 + 66 * w) : Eigen::Vector2d(33 + 66 * w, 180);
      Eigen::Vector2d uj = P.truth[j].to_tile(P.truth[i].to_mosaic(ui, px), px);
      uj += noise_px * Eigen::Vector2d(n(rng), n(rng));
      p.windows.push_back(SolveWindow{ui, uj, Eigen::Matrix2d::Identity() * 400.0});
    }
    P.pairs.push_back(p);
  };
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      if (x + 1 < nx) add(y * nx + x, y * nx + x + 1, true);
      if (y + 1 < ny) add(y * nx + x, (y + 1) * nx + x, false);
    }
  return P;
}

// RMS (px) of corner/centre positions after removing the best-fit similarity (the gauge, which
// only the priors fix).
double rms_after_similarity(const Problem& P, const SolveResult& r) {
  std::vector<Eigen::Vector2d> pe, pt;
  for (std::size_t k = 0; k < P.tiles.size(); ++k) {
    TileTransform e = P.truth[k];
    e.translation_nm = r.translation_nm[k];
    e.scale = r.scale[P.tiles[k].tip_index];
    e.rotation_rad = r.rotation_rad[P.tiles[k].tip_index];
    for (const Eigen::Vector2d& u :
         {Eigen::Vector2d(0, 0), Eigen::Vector2d(199, 199), Eigen::Vector2d(100, 100)}) {
      pe.push_back(e.to_mosaic(u, 0.1));
      pt.push_back(P.truth[k].to_mosaic(u, 0.1));
    }
  }
  Eigen::MatrixXd A(2 * pe.size(), 4);
  Eigen::VectorXd b(2 * pe.size());
  for (std::size_t n = 0; n < pe.size(); ++n) {
    A.row(2 * n) << pe[n].x(), -pe[n].y(), 1, 0;
    A.row(2 * n + 1) << pe[n].y(), pe[n].x(), 0, 1;
    b.segment<2>(2 * n) = pt[n];
  }
  const Eigen::VectorXd g = A.colPivHouseholderQr().solve(b);
  return std::sqrt((A * g - b).squaredNorm() / pe.size()) / 0.1;
}

TEST(GlobalSolve, ExactCorrespondencesRecoverRelativeGeometry) {
  const Problem P = make_problem(4, 4, 0.003, 0.0035, 0.0, 1);
  SolveOptions o;
  const SolveResult r = solve_global(P.tiles, P.n_tips, P.pairs, o);
  // Exact data leave only the priors' pull (σ_T = 0.2 nm against 0.05 px window noise weights):
  // residuals and relative errors are tiny but not zero.
  EXPECT_LT(r.residual_rms_px, 1e-3);
  EXPECT_LT(rms_after_similarity(P, r), 1e-3);
  for (int t = 1; t < P.n_tips; ++t) {
    const int k0 = 0, kt = [&] {
      for (int k = 0;; ++k)
        if (P.tiles[k].tip_index == t) return k;
    }();
    EXPECT_NEAR(r.scale[t] / r.scale[0], P.truth[kt].scale / P.truth[k0].scale, 1e-5);
    EXPECT_NEAR(r.rotation_rad[t] - r.rotation_rad[0],
                P.truth[kt].rotation_rad - P.truth[k0].rotation_rad, 1e-5);
  }
  // the gauge stays close to the nominal frame: mean scale ≈ 1 within the truth's mean error
  double mean_scale = 0;
  for (double s : r.scale) mean_scale += s / P.n_tips;
  EXPECT_NEAR(mean_scale, 1.0, 0.003);
  EXPECT_EQ(std::count(r.tile_connected.begin(), r.tile_connected.end(), true), 16);
}

TEST(GlobalSolve, NoisyCorrespondencesAverageDown) {
  const Problem P = make_problem(6, 6, 0.003, 0.0035, 0.05, 2);
  const SolveResult r = solve_global(P.tiles, P.n_tips, P.pairs, SolveOptions{});
  const double rms = rms_after_similarity(P, r);
  std::printf(
      "[global solve] 36 tiles, 0.05 px window noise: position RMS %.4f px, residual %.4f px\n",
      rms, r.residual_rms_px);
  EXPECT_LT(rms, 0.1);
  EXPECT_NEAR(r.residual_rms_px, 0.05 * std::sqrt(2.0), 0.03);
}

TEST(GlobalSolve, RejectsAnOutlierPairAndResolves) {
  Problem P = make_problem(4, 4, 0.0, 0.0, 0.02, 3);
  for (SolveWindow& w : P.pairs[5].windows) w.u_j.x() += 6.4;  // a wrong-period match
  SolveOptions o;
  o.estimate_similarity = false;
  const SolveResult r = solve_global(P.tiles, P.n_tips, P.pairs, o);
  EXPECT_TRUE(r.pair_outlier[5]);
  EXPECT_EQ(std::count(r.pair_outlier.begin(), r.pair_outlier.end(), true), 1);
  EXPECT_GT(r.pair_residual_px[5], 3.0);
  EXPECT_LT(rms_after_similarity(P, r), 0.05);
  for (double s : r.scale) EXPECT_DOUBLE_EQ(s, 1.0);  // pinned
}

TEST(GlobalSolve, TenThousandTilesWithinOneSecond) {
  const Problem P = make_problem(100, 100, 0.003, 0.0035, 0.02, 4);
  const auto t0 = std::chrono::steady_clock::now();
  const SolveResult r = solve_global(P.tiles, P.n_tips, P.pairs, SolveOptions{});
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("[global solve] 10^4 tiles, %zu pairs, %d tips: %.3f s, %d rounds, %d steps\n",
              P.pairs.size(), P.n_tips, s, r.rounds, r.gauss_newton_steps);
  EXPECT_LT(s, 2.0);  // the benchmark checks ≤ 1 s on an idle machine; this guards regressions
  EXPECT_LT(rms_after_similarity(P, r), 0.1);
}

// One tip, n × n tiles of 200 px at 0.1 nm (20 % overlap) exactly at their nominal places with
// scale s; every window's u_j carries Gaussian noise of noise_px, its information says σ_px.
Problem one_tip_grid(int n, double s, double noise_px, unsigned seed, double sigma_px = 0.05) {
  Problem P;
  P.n_tips = 1;
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> g(0, 1);
  const double px = 0.1, step = 160 * px;
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      P.tiles.push_back(SolveTile{Eigen::Vector2d(x * step, y * step), px, 0});
      TileTransform tr;
      tr.scale = s;
      tr.translation_nm = P.tiles.back().nominal_nm;
      P.truth.push_back(tr);
    }
  const Eigen::Matrix2d info = Eigen::Matrix2d::Identity() / (sigma_px * sigma_px);
  auto add = [&](int i, int j, bool horizontal) {
    SolvePair p{i, j, {}, true};
    for (int w = 0; w < 3; ++w) {
      const Eigen::Vector2d ui =
          horizontal ? Eigen::Vector2d(180, 33 + 66 * w) : Eigen::Vector2d(33 + 66 * w, 180);
      const Eigen::Vector2d uj = P.truth[j].to_tile(P.truth[i].to_mosaic(ui, px), px) +
                                 noise_px * Eigen::Vector2d(g(rng), g(rng));
      p.windows.push_back(SolveWindow{ui, uj, info});
    }
    P.pairs.push_back(p);
  };
  for (int y = 0; y < n; ++y)
    for (int x = 0; x < n; ++x) {
      if (x + 1 < n) add(y * n + x, y * n + x + 1, true);
      if (y + 1 < n) add(y * n + x, (y + 1) * n + x, false);
    }
  return P;
}

TEST(GlobalSolve, NoisyMatchesLeaveScaleAndPositionsUnbiased) {
  // The noise sits in the measured points u_j. A residual whose noise term scales with the
  // unknown scale lets least squares shrink the scale to shrink the noise (by 0.06 % here; the
  // stitcher's windows are more confident and it was 0.6 %). One tip's overlaps all show the
  // same displacement, so only the priors fix its scale: the data give T_k = T̄ + a·D_k, and
  // the nominal positions N_k (spread Σ|N_k − N̄|² = s²·ΣD²) pull a to s with weight
  // I = ΣD²/σ_T², the scale prior to 1 with 1/σ_s²: a = 1 + (s − 1)·I/(I + 1/σ_s²).
  // Noise must not move the mean of that (200 seeds, within 3 standard errors; the spread is
  // ~5e-5), nor the tiles' absolute positions by more than 0.03 px on average.
  const SolveOptions o;
  for (double s_true : {1.0, 1.003}) {
    const Problem exact = one_tip_grid(3, s_true, 0.0, 99);
    const SolveResult r0 = solve_global(exact.tiles, 1, exact.pairs, o);
    Eigen::Vector2d mean_nominal(0, 0);
    for (const SolveTile& t : exact.tiles) mean_nominal += t.nominal_nm / exact.tiles.size();
    double spread_nm2 = 0;
    for (const SolveTile& t : exact.tiles)
      spread_nm2 += (t.nominal_nm - mean_nominal).squaredNorm();
    const double info = spread_nm2 / (s_true * s_true) / (o.prior_sigma_nm * o.prior_sigma_nm);
    const double ws = 1.0 / (o.scale_prior_sigma * o.scale_prior_sigma);
    EXPECT_NEAR(r0.scale[0], 1.0 + (s_true - 1.0) * info / (info + ws), 1e-7);

    double sum = 0, sum2 = 0, pos_err_px = 0;
    const int seeds = 200;
    for (int seed = 0; seed < seeds; ++seed) {
      const Problem P = one_tip_grid(3, s_true, 0.05, 100 + seed);
      const SolveResult r = solve_global(P.tiles, 1, P.pairs, o);
      const double e = r.scale[0] - r0.scale[0];
      sum += e;
      sum2 += e * e;
      for (std::size_t k = 0; k < P.tiles.size(); ++k)
        pos_err_px += (r.translation_nm[k] - r0.translation_nm[k]).norm() / 0.1 /
                      (seeds * static_cast<double>(P.tiles.size()));
    }
    const double mean = sum / seeds, sd = std::sqrt(std::max(0.0, sum2 / seeds - mean * mean));
    std::printf(
        "[global solve] true scale %.3f: noise-free solve %.6f (priors' share %.1f %%); 0.05 px "
        "noise: mean scale change %.1e (sd %.1e), mean |T change| %.4f px\n",
        s_true, r0.scale[0], 100 * ws / (info + ws), mean, sd, pos_err_px);
    EXPECT_LT(std::abs(mean), 3 * sd / std::sqrt(seeds));
    EXPECT_LT(sd, 2e-4);
    EXPECT_LT(pos_err_px, 0.03);
  }
}

TEST(GlobalSolve, ValidatesInput) {
  Problem P = make_problem(2, 2, 0, 0, 0, 5);
  EXPECT_THROW(solve_global(P.tiles, 0, P.pairs, SolveOptions{}), std::invalid_argument);
  P.pairs[0].j = 99;
  EXPECT_THROW(solve_global(P.tiles, P.n_tips, P.pairs, SolveOptions{}), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::stitch
