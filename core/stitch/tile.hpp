// tile.hpp — the plain data the stitcher works on: images with nominal positions, and the
// transform the stitcher solves for each of them.
//
// Geometry (all lengths in nm, mosaic frame x right, y down = increasing scan line):
//   p(c, r) = T + s·R(θ)·[c, r]ᵀ·pixel_nm                                  (1)
// maps tile pixel centre (column c, row r) to the mosaic. T (translation_nm) is where pixel
// (0, 0) lands; s and θ are shared by all tiles of one tip (its scanner's calibration), T is
// per tile (it absorbs offsets and drift). nominal_origin_nm is the prior on T with s = 1, θ = 0.
// Heights: the levelled height is h(c, r) − (z_offset_nm + slope_x·x_t + slope_y·y_t) with tile
// coordinates about the tile centre, x_t = (c − (cols−1)/2)·pixel_nm, y_t = (r −
// (rows−1)/2)·pixel_nm. A NaN height marks a pixel without data (a scan line during which the tip
// was not tracking): it carries no weight in registration, levelling and blending, and the mosaic
// takes that place from the other tiles (weight 0 where none has it). Nothing here knows about
// the engine: any instrument's images plus positions form Tiles.
#pragma once

#include <Eigen/Core>
#include <map>
#include <string>
#include <vector>

#include "core/io/image.hpp"

namespace stmarray::stitch {

using Image = io::Image;  // rows = scan lines along y, cols = pixels along x

struct Tile {
  Image height_nm;                          // topography, nm
  double pixel_nm = 0.0;                    // square pixel pitch, nm
  Eigen::Vector2d nominal_origin_nm{0, 0};  // prior mosaic position of pixel (0, 0) centre
  int tip = 0;                              // tiles of one tip share scale and rotation
  int id = 0;                               // caller's label, carried through to the results
  std::map<std::string, Image> channels;    // optional extra channels, same size as height_nm
};

struct TileTransform {
  int id = 0;
  int tip = 0;
  double scale = 1.0;                    // s in (1), shared by the tip's tiles
  double rotation_rad = 0.0;             // θ in (1), shared by the tip's tiles
  Eigen::Vector2d translation_nm{0, 0};  // T in (1)
  double z_offset_nm = 0.0;              // levelling: subtracted offset…
  double slope_x = 0.0;                  // …and plane, nm per nm, about the tile centre
  double slope_y = 0.0;
  bool connected = false;  // has at least one accepted pair (else prior only)

  // Mosaic position (nm) of tile pixel coordinates u = (c, r).
  Eigen::Vector2d to_mosaic(const Eigen::Vector2d& u_px, double pixel_nm) const;
  // Inverse of to_mosaic.
  Eigen::Vector2d to_tile(const Eigen::Vector2d& p_nm, double pixel_nm) const;
};

// Throws std::invalid_argument, the message starting with `who`, if the tile is smaller than
// 2x2, has a non-positive or non-finite pixel size or origin, an infinite height, no finite
// height at all, or a channel of the wrong size.
void validate_tile(const Tile& tile, const std::string& who);

// validate_tile for every tile (who = "tile <index in the list> (id <id>)"); also throws if two
// tiles share an id.
void validate_tiles(const std::vector<Tile>& tiles);

}  // namespace stmarray::stitch
