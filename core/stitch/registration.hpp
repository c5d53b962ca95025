// registration.hpp — pairwise registration of one overlap window, restricted around a prior.
//
// Model: for window pixels u of tile a, b(u + s) ≈ g·a(u) + c₀ + c_x·x + c_y·y; the shift s is
// sought only within |s − s_pred| ≤ R per axis, because an atomic lattice repeats: outside a
// fraction of the period an unconstrained correlation has lattice-equivalent peaks of nearly
// the same height and locks onto the wrong one.
// R covers the prior's uncertainty (the stitcher sets it from prior_uncertainty_nm). When R is
// below half a lattice period the window holds one lattice-equivalent peak and the prior alone
// resolves the period; when it is wider, several lie inside and only an aperiodic feature (a
// defect, dangling bond, step) can make the true one stand out — step 2 demands that it does.
// Steps:
//  1. Normalised cross-correlation (cv::matchTemplate, TM_CCOEFF_NORMED) at integer shifts over
//     an extended map of half-size ⌈R + G + 2⌉ px per axis: the window plus a guard band G
//     (default R/2; the stitcher makes it reach a lattice period beyond the window, so the
//     lattice-equivalents of a peak near the window's edge are all on the map).
//  2. best = highest local maximum inside the window; second = next local maximum inside the
//     window at least 2 px away. x is "clearly better" than y if (1 − y) ≥ ambiguity_ratio·(1 − x)
//     and x − y ≥ min_peak_margin. Ambiguous unless the best is clearly better than the second,
//     or if a local maximum outside the window is clearly better than the best (the prior does
//     not contain the true match; outside peaks merely as high are the lattice's equivalents,
//     which the prior excludes). Ambiguous windows are never used.
//     Each window's own map is searched as well (own_shift_px, own_unique: its own best peak
//     clearly beats its others), so the caller can tell windows that disagree about the shift —
//     a pair that is not one rigid offset (drift shears tiles along the slow axis) — from a
//     pair that is merely ambiguous.
//  3. Sub-pixel: parabolic fit on the NCC peak, then Gauss–Newton (Lucas–Kanade) on the cubic-
//     interpolated image with gain, offset and plane terms (tiles of different tips differ in
//     z offset and tilt), iterated to |Δs| < lk_tolerance_px.
//  4. information = (σ²·(JᵀJ)⁻¹ + σ_min²·I)⁻¹ for s, px⁻², from the LK residual σ² and a floor
//     σ_min for model error — the global solve's weight.
// Pixels without data (NaN): the NCC of step 1 takes them as 0 (the registration copy's plane);
// step 3 leaves out every residual whose pixel in a, or cubic support in b, holds one, and gives
// up (kRefineFailed) on a window where that is more than half of it.
// Units: pixels of the two tiles (which have equal nominal pixel size). Allocates small buffers.
#pragma once

#include <Eigen/Core>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct PixelRect {
  int c0 = 0, r0 = 0, cols = 0, rows = 0;  // columns c0 … c0+cols−1, rows r0 … r0+rows−1
};

struct RegistrationOptions {
  Eigen::Vector2d search_radius_px{2.0, 2.0};  // R per axis (x, y)
  // G per axis; negative = R/2 (map half-size ⌈1.5·R + 2⌉, as before guards were configurable)
  Eigen::Vector2d guard_px{-1.0, -1.0};
  double ambiguity_ratio = 1.5;                // see step 2; ≥ 1
  double min_peak_margin = 0.05;               // see step 2; NCC units, ≥ 0
  double min_peak_ncc = 0.3;                   // below: low quality
  // Floor on the shift's standard deviation: the LK covariance only knows about noise, not
  // about model error (interpolation, intensity model, sharp features), so without a floor a
  // few windows on sharp edges would claim 10x the weight of the rest and bend the solve.
  double min_sigma_px = 0.02;
  int lk_max_iterations = 20;
  double lk_tolerance_px = 1e-4;
};

enum class WindowStatus { kOk, kAmbiguous, kNoPeak, kLowQuality, kRefineFailed, kOutOfBounds };
const char* to_string(WindowStatus s) noexcept;

struct WindowMatch {
  Eigen::Vector2d u_a{0, 0};  // window centre in tile a pixels
  Eigen::Vector2d u_b{0, 0};  // measured corresponding point in tile b pixels
  Eigen::Matrix2d information = Eigen::Matrix2d::Zero();  // of u_b, px⁻²
  double peak_ncc = -1;
  double second_ncc = -1;  // −1: no second peak inside the window
  double peak_ratio = 0;   // (1 − second)/(1 − best); large = unique; 0 if no second
  int lk_iterations = 0;
  WindowStatus status = WindowStatus::kNoPeak;
  // this window's own NCC peak inside the search window (integer shift u_b − u_a, px) and
  // whether it clearly beats the window's other peaks and reaches min_peak_ncc
  Eigen::Vector2d own_shift_px{0, 0};
  bool own_unique = false;
};

// Half-size ⌈R + G + 2⌉ of the correlation map computed for radius R and guard G (per axis;
// a negative guard means R/2).
Eigen::Vector2i registration_margin_px(
    const Eigen::Vector2d& search_radius_px,
    const Eigen::Vector2d& guard_px = Eigen::Vector2d(-1.0, -1.0)) noexcept;

// Registers the windows of one overlap together: their NCC maps (indexed by integer shift from
// each window's rounded prediction) are summed with weights = window pixel counts, the peak
// test of step 2 is made once on the sum — a defect anywhere along the overlap then separates
// the true match from lattice-equivalent ones — and every window is refined (step 3) from the
// common peak. Returns one WindowMatch per window; all share the pair-level status, except
// windows whose own refinement fails. peak_ncc/second_ncc/peak_ratio are the combined map's.
std::vector<WindowMatch> register_windows(const Image& a, const Image& b,
                                          const std::vector<PixelRect>& wins,
                                          const std::vector<Eigen::Vector2d>& s_pred,
                                          const RegistrationOptions& opt);

// Registers window `win` of image a against image b, whose pixel u + s_pred is the predicted
// match of a's pixel u (register_windows with one window). The searched part of b (window moved by
// s_pred ± margin ± 2) must lie inside b, else status kOutOfBounds. Throws std::invalid_argument
// for a radius ≤ 0 or a window smaller than 4x4 or outside a.
WindowMatch register_window(const Image& a, const Image& b, const PixelRect& win,
                            const Eigen::Vector2d& s_pred, const RegistrationOptions& opt);

}  // namespace stmarray::stitch
