// global_solve.hpp — weighted least squares for per-tip similarity and per-tile translation.
//
// Unknowns: T_k (nm) per tile; (α_t, β_t) = s_t·(cos θ_t, sin θ_t) per tip, so that
//   p_k(u) = T_k + pixel_k·[[α, −β], [β, α]]·u                                   (1)
// is linear in every unknown. A window match says tile i's point u_i and tile j's point u_j are
// the same place:  r = p_i(u_i) − p_j(u_j) = 0,  weighted by its information matrix W (px⁻²,
// converted to nm⁻²). Tips' scale and rotation show up only through how the displacement
// varies along an overlap between different tips, so several windows per pair are needed.
// Gauge and priors: T_k ~ N(nominal_k, σ_T²), (α, β) ~ N((1, 0), σ_s²) — the nominal positions
// fix the absolute frame (images alone only fix relative geometry); with σ_T ≫ measurement
// noise they do not bias relative positions. estimate_similarity = false pins (α, β) = (1, 0).
// Solved as normal equations with Eigen::SimplicialLDLT (pattern analysed once).
// Outliers: pair residual ρ = RMS over its windows of |r| in px; pairs with ρ > max(k·1.4826·MAD,
// min_outlier_px) are rejected, largest first and at most one per tile per round (a bad pair
// inflates its neighbours' residuals too), then re-solved, until none is rejected.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace stmarray::stitch {

struct SolveTile {
  Eigen::Vector2d nominal_nm{0, 0};
  double pixel_nm = 1.0;
  int tip_index = 0;  // 0 … n_tips−1
};

struct SolveWindow {
  Eigen::Vector2d u_i{0, 0}, u_j{0, 0};                       // px in tiles i and j
  Eigen::Matrix2d information = Eigen::Matrix2d::Identity();  // px⁻²
};

struct SolvePair {
  int i = 0, j = 0;
  std::vector<SolveWindow> windows;
  bool active = true;  // false: not used (flagged before the solve)
};

struct SolveOptions {
  double prior_sigma_nm = 0.2;
  double scale_prior_sigma = 0.01;
  bool estimate_similarity = true;
  double outlier_k = 5.0;
  double min_outlier_px = 0.25;
  int max_rounds = 10;
};

struct SolveResult {
  std::vector<Eigen::Vector2d> translation_nm;  // per tile
  std::vector<double> scale, rotation_rad;      // per tip
  std::vector<double> pair_residual_px;         // per pair, after the final solve (also rejected)
  std::vector<bool> pair_outlier;               // rejected by the robust loop
  std::vector<bool> tile_connected;             // has an accepted (active, non-outlier) pair
  double residual_rms_px = 0;                   // over accepted windows
  int rounds = 0;
};

// Throws std::invalid_argument for out-of-range tile or tip indices or non-positive sigmas.
SolveResult solve_global(const std::vector<SolveTile>& tiles, int n_tips,
                         const std::vector<SolvePair>& pairs, const SolveOptions& opt);

}  // namespace stmarray::stitch
