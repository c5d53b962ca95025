// lattice_period.hpp — shortest repeat distance of an image along x and along y.
//
// R_x(l) = Σ_r Σ_c z̃(r, c)·z̃(r, c + l) / Σ z̃²  (z̃: each line minus its mean), likewise along y.
// The period is the first lag l ≥ 2 px at which R has a local maximum that rises at least
// `min_prominence` above the minimum before it and exceeds `min_peak`; refined by a parabola.
// Used to default the registration search radius to a fraction of the period: a lattice-
// equivalent (wrong) match lies one period away, so a window of ±0.45 period around the prior
// never contains one. Returns 0 for an axis without a repeat up to max_lag_px.
// Units: pixels. Cost: O(rows·cols·max_lag / row_stride).
#pragma once

#include <Eigen/Core>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct PeriodOptions {
  int max_lag_px = 64;
  int line_stride = 2;  // use every n-th line (speed)
  double min_peak = 0.15;
  double min_prominence = 0.1;
};

// (period along x, period along y) in pixels; 0 where none was found.
Eigen::Vector2d estimate_lattice_period_px(const Image& z, const PeriodOptions& opt = {});

}  // namespace stmarray::stitch
