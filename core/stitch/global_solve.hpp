// global_solve.hpp — weighted least squares for per-tip similarity and per-tile translation.
//
// Unknowns: T_k (nm) per tile; a_t = (α_t, β_t) = s_t·(cos θ_t, sin θ_t) per tip, so that
//   p_k(u) = T_k + pixel_k·A(a_t)·u,   A(a) = [[α, −β], [β, α]]                      (1)
// (A(a) is multiplication by the complex number α + iβ). A window match says tile i's window
// centre u_i (exact: the window is put there) shows the same place as tile j's measured point
// u_j (the registration's estimate, with information W in tile j's px⁻²). The residual is taken
// where that noise is, in tile j's own pixels:
//   r = p_j⁻¹(p_i(u_i)) − u_j = A(a_j)⁻¹·(T_i − T_j + pixel_i·A(a_i)·u_i)/pixel_j − u_j     (2)
// so its covariance W⁻¹ does not depend on the unknowns. The difference p_i(u_i) − p_j(u_j) in
// nm would be linear, but its noise pixel_j·A(a_j)·δu_j shrinks with s_j: least squares then
// buys a smaller noise term with a smaller scale, against the scale prior, and the scale comes
// out low by up to ~σ_s²·Σχ² (0.6 % for four 160 px tiles with 5 pm height noise).
// (2) is nonlinear only through A(a_j)⁻¹; Gauss–Newton from the previous round's solution (the
// first from the nominal positions and a = (1, 0)) converges in a few steps since |a − 1| ≲ 1 %.
// Gauge and priors: T_k ~ N(nominal_k, σ_T²), a_t ~ N((1, 0), σ_s²) — the nominal positions fix
// the absolute frame (images alone only fix relative geometry). What they decide they decide by
// their weights, and noise adds no bias to it. In particular the overlaps of one tip's tiles all
// show the same displacement, so a tip's absolute scale is seen only through the nominal
// layout: the solve takes the precision-weighted mean of the layout's scale and the prior's 1
// (global_solve_test). Scale and rotation differences between tips come from the data.
// estimate_similarity = false pins a = (1, 0), and (2) is then linear (one step).
// Normal equations solved with Eigen::SimplicialLDLT (pattern analysed once; a factorisation is
// kept for the next step while the steps shrink fast, as the Jacobian barely moves).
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
  Eigen::Vector2d u_i{0, 0};  // px in tile i: where the window was put (exact)
  Eigen::Vector2d u_j{0, 0};  // px in tile j: the measured corresponding point
  Eigen::Matrix2d information = Eigen::Matrix2d::Identity();  // of u_j, tile j's px⁻²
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
  int max_gauss_newton_steps = 10;  // per round; ends once no tile moves ≥ 1e-6 px
};

struct SolveResult {
  std::vector<Eigen::Vector2d> translation_nm;  // per tile
  std::vector<double> scale, rotation_rad;      // per tip
  std::vector<double> pair_residual_px;         // per pair, after the final solve (also rejected)
  std::vector<bool> pair_outlier;               // rejected by the robust loop
  std::vector<bool> tile_connected;             // has an accepted (active, non-outlier) pair
  double residual_rms_px = 0;                   // over accepted windows
  int rounds = 0;
  int gauss_newton_steps = 0;  // over all rounds
};

// Throws std::invalid_argument for out-of-range tile or tip indices, non-positive sigmas or
// max_gauss_newton_steps < 1.
SolveResult solve_global(const std::vector<SolveTile>& tiles, int n_tips,
                         const std::vector<SolvePair>& pairs, const SolveOptions& opt);

}  // namespace stmarray::stitch
