// lattice_period.hpp — shortest repeat distance of an image along x and along y.
//
// R_x(l) = Σ_r Σ_c d(r, c)·d(r, c + l) / Σ d²  with d(r, c) = z(r, c + 1) − z(r, c) minus its line
// mean, likewise along y. The first difference matters on real tiles: a step inside a tile
// makes the autocorrelation of z itself a slow ramp with no maximum at the lattice period
// (the period came out wrong or not at all), while in d it is one spike at lag 0; and d
// weights each period by its frequency, so the dimer period (0.384 nm, weak in scanned tiles)
// is not passed over for the row period (0.768 nm).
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
