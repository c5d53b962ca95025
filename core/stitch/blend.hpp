// blend.hpp — feather blending of placed, levelled tiles onto one mosaic grid.
//
//   M(p) = Σ_k w_k(u_k)·z̃_k(u_k) / Σ_k w_k(u_k),   u_k = tile k's pixel at mosaic point p
//   w_k(c, r) = min(1, d_x/F)·min(1, d_y/F),  d_x = min(c, cols−1−c) + ½ (likewise d_y)
// so weights fall linearly to the tile edges over F = feather_px pixels, and seams vanish
// where tiles overlap. z̃_k is the levelled height (tile.hpp); extra channels present in every
// tile are blended with the same weights, unlevelled. Samples are cubic (bilinear in the
// outermost pixel ring). The mosaic pixel (0, 0) centre sits at origin_nm; the grid spans every
// tile's corner pixel centres, a point within 1e-6 px of a tile's edge counting as inside (so
// rounding never drops a tile's last row or column: one tile gives a mosaic of its own shape,
// weight > 0 everywhere); pixels not covered by any tile are 0 with weight 0.
// Pixels without data (NaN): a sample whose support holds one is the bilinear mean of the finite
// neighbours, its weight w_k scaled by max(0, 2·share − 1) with share the part of the bilinear
// weight they carry (sample_with_data): 0 within half a pixel of a lost pixel's centre, full on
// the lines beside it. The mosaic takes such places from other tiles, or has weight 0 there. A channel sample without data counts for that
// channel only; a covered pixel no tile has the channel for is NaN in it. Parallel over bands of mosaic rows (no shared writes).
#pragma once

#include <map>
#include <string>
#include <vector>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct BlendOptions {
  double pixel_nm = 0;    // mosaic pixel; 0: mean tile pixel size
  double feather_px = 0;  // F; 0: automatic (a quarter of the smaller tile side)
  int threads = 0;        // 0: hardware concurrency, at most 2 on this project's machines
};

struct Mosaic {
  Image height_nm;
  Image weight;                           // Σ w_k; 0 = not covered
  std::map<std::string, Image> channels;  // channels present in every tile
  double pixel_nm = 0;
  Eigen::Vector2d origin_nm{0, 0};  // mosaic position of pixel (0, 0) centre
};

// Throws std::invalid_argument for size mismatches or a mosaic above 2^28 pixels.
Mosaic blend_mosaic(const std::vector<Tile>& tiles, const std::vector<TileTransform>& transforms,
                    const BlendOptions& opt);

}  // namespace stmarray::stitch
