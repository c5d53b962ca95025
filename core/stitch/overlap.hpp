// overlap.hpp — where two placed tiles overlap, in the first tile's pixel coordinates.
//
// The overlap of tile b seen from tile a is the bounding box, in a's pixels, of b's pixel-centre
// rectangle shrunk by `inset_b_px` (per axis of b) (mapped through both transforms, eq. (1) of
// tile.hpp), intersected with a's rectangle shrunk by `inset_a_px`. With the small rotations of a
// tip array (≪ 1°) the box equals the true overlap to within a fraction of a pixel; callers keep a
// margin.
#pragma once

#include <optional>

#include "core/stitch/registration.hpp"
#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

std::optional<PixelRect> overlap_in_a(const Tile& a, const TileTransform& ta, const Tile& b,
                                      const TileTransform& tb, double inset_a_px = 0.0,
                                      const Eigen::Vector2d& inset_b_px = Eigen::Vector2d::Zero());

}  // namespace stmarray::stitch
