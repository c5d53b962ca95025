// levelling.hpp — global height levelling: one offset and plane per tile from all overlaps.
//
// Levelled height of tile k at tile coordinates x_t (nm, about the tile centre, tile.hpp):
//   z̃_k = z_k − L_k(x_t),   L_k = z0_k + gx_k·x_t + gy_k·y_t
// Every overlap sample (tile i pixel u_i, the same place u_j in tile j, cubic-interpolated)
// gives d = z_i(u_i) − z_j(u_j) = L_i(x_i) − L_j(x_j) + noise (none where either has no data). Robustness: per pair a plane is
// fitted to d by Huber IRLS (k·σ_MAD) and its weights are kept, so defects and the edges of
// steps that are imperfectly registered do not bias the solve. Step heights are preserved by
// construction: both tiles see the same step at the same place, so it cancels in d, and an
// offset plus plane cannot remove a step inside a tile.
// The weighted normal equations (3 unknowns per tile) are solved with SimplicialLDLT. Gauge:
// the first tile's offset is fixed at 0; a tiny ridge fixes the common tilt (mean slope
// correction 0) and tiles without overlaps (left unlevelled).
#pragma once

#include <utility>
#include <vector>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct LevelOptions {
  int stride_px = 2;     // sample every n-th pixel of the overlap
  double huber_k = 2.0;  // in units of the robust residual sigma
  int irls_iterations = 5;
  int edge_margin_px = 1;  // ignore this many pixels at tile borders
  int threads = 0;         // over pairs; 0 = 2
};

struct LevelResult {
  std::vector<double> pair_rms_before_nm;  // RMS of d per pair, before levelling
  std::vector<double> pair_rms_after_nm;   // RMS of d − L_i + L_j after levelling
  double overlap_rms_nm = 0;               // over all samples of all pairs, after
  std::size_t samples = 0;
};

// Solves L_k and writes z_offset_nm, slope_x, slope_y into `transforms` (geometry is read).
// `pairs` are indices into `tiles`. Throws std::invalid_argument for mismatched sizes.
LevelResult level_tiles(const std::vector<Tile>& tiles, std::vector<TileTransform>& transforms,
                        const std::vector<std::pair<int, int>>& pairs, const LevelOptions& opt);

// RMS (nm) of the levelled height difference over the overlaps of `pairs`, sampled as in
// level_tiles, with the geometry and levelling of `transforms` (e.g. the truth, in tests).
double overlap_height_rms_nm(const std::vector<Tile>& tiles,
                             const std::vector<TileTransform>& transforms,
                             const std::vector<std::pair<int, int>>& pairs, int stride_px = 2,
                             int edge_margin_px = 1);

}  // namespace stmarray::stitch
