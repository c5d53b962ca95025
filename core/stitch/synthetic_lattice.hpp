// synthetic_lattice.hpp — seeded test tiles of a Si(100)-2x1:H-like surface with known truth.
//
// Surface, lattice frame (X along the dimer rows, Y across them):
//   h(X, Y) = Σ_sites A·[exp(−|r − r₊|²/2σ²) + exp(−|r − r₋|²/2σ²)] + defects + n_terrace·H_step
// with dimer sites at (i·a, j·b), a = 0.384 nm (dimer spacing), b = 0.768 nm (row spacing), the
// two H bumps of a dimer at Y = j·b ± d/2 (d = 0.23 nm). Sites are decided by a hash of
// (i, j, terrace, seed): a vacancy (no bumps) or a dangling bond (one H replaced by a brighter,
// wider bump). These sparse non-periodic defects are what makes the true offset identifiable
// among lattice-equivalent ones. Steps are lines x = step_x_nm[k]; every step raises the
// surface by step_height_nm along an erf edge of width step_width_nm (a discontinuity would
// alias when sampled) and (physically, for Si(100)) turns the rows by 90°, the two lattices
// cross-fading over the same edge.
// Tiles: a tips_x × tips_y array of tips, each scanning tiles_per_tip_x × tiles_per_tip_y
// tiles on a regular grid with the given overlap. Tile k of tip t samples, at pixel (c, r),
//   z(c, r) = h(T_k + s_t·R(θ_t)·[c, r]·pixel_nm) + z_k + gx_k·x_t + gy_k·y_t + noise
// where the truth is: s_t, θ_t uniform in ±tip_scale_error, ±tip_rotation_error_rad; the tile's
// centre sits at its nominal place plus a prior error uniform in ±prior_error_nm (per axis)
// plus a drift uniform in a disc of radius drift_px pixels; z_k, gx_k, gy_k uniform in
// ±z_offset_range_nm, ±slope_range. White Gaussian noise of noise_nm. Every draw is seeded.
#pragma once

#include <cstdint>
#include <vector>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct SyntheticLatticeParams {
  // surface
  double dimer_spacing_nm = 0.384;
  double row_spacing_nm = 0.768;
  double h_separation_nm = 0.23;
  double corrugation_nm = 0.03;
  double bump_sigma_nm = 0.10;
  double vacancy_fraction = 0.02;
  double dangling_bond_fraction = 0.05;
  double dangling_bond_height_nm = 0.06;
  double dangling_bond_sigma_nm = 0.15;
  std::vector<double> step_x_nm;
  double step_height_nm = 0.136;
  double step_width_nm = 0.3;  // σ of the erf edge: a tip images a step over ~0.5–1 nm
  bool rows_turn_at_steps = true;
  // layout
  int tips_x = 2, tips_y = 2;
  int tiles_per_tip_x = 2, tiles_per_tip_y = 2;
  int tile_cols = 256, tile_rows = 256;
  double pixel_nm = 0.06;
  double overlap_fraction = 0.15;
  // errors (truth relative to the nominal layout)
  Eigen::Vector2d prior_error_nm{0, 0};
  double drift_px = 0.0;
  double tip_scale_error = 0.0;
  double tip_rotation_error_rad = 0.0;
  double z_offset_range_nm = 0.0;
  double slope_range = 0.0;
  double noise_nm = 0.005;
  bool didz_channel = false;  // also make a "didz" channel (lattice only, own noise)
  std::uint64_t seed = 1;
};

// The continuous surface (heights in nm at mosaic positions in nm).
class SyntheticSurface {
 public:
  explicit SyntheticSurface(const SyntheticLatticeParams& p);
  double height_nm(double x_nm, double y_nm) const noexcept;
  double lattice_nm(double x_nm, double y_nm) const noexcept;  // without the steps
  double steps_nm(double x_nm) const noexcept;                 // the steps alone
  int terrace(double x_nm) const noexcept;

 private:
  double lattice_on(int terrace, double x_nm, double y_nm) const noexcept;

 public:
 private:
  SyntheticLatticeParams p_;
};

struct SyntheticTiles {
  std::vector<Tile> tiles;
  std::vector<TileTransform> truth;  // exact geometry and the offsets/slopes that were added
};

// Throws std::invalid_argument for a non-physical parameter (non-positive sizes, fractions
// outside [0, 1), overlap outside (0, 0.5]).
SyntheticTiles make_synthetic_tiles(const SyntheticLatticeParams& p);

}  // namespace stmarray::stitch
