#include "core/stitch/overlap.hpp"

#include <algorithm>
#include <cmath>

namespace stmarray::stitch {

std::optional<PixelRect> overlap_in_a(const Tile& a, const TileTransform& ta, const Tile& b,
                                      const TileTransform& tb, double inset_a_px,
                                      const Eigen::Vector2d& inset_b_px) {
  const double bw = b.height_nm.cols() - 1.0, bh = b.height_nm.rows() - 1.0;
  double lo_x = 1e300, lo_y = 1e300, hi_x = -1e300, hi_y = -1e300;
  const double xs[2] = {inset_b_px.x(), bw - inset_b_px.x()};
  const double ys[2] = {inset_b_px.y(), bh - inset_b_px.y()};
  if (xs[0] > xs[1] || ys[0] > ys[1]) return std::nullopt;
  // Corners of b, and the mid-points of its edges, so a slightly rotated b is bounded tightly
  // from inside: take the box of the inner hull (second-smallest/second-largest coordinates).
  double cx[4], cy[4];
  int k = 0;
  for (double y : ys)
    for (double x : xs) {
      const Eigen::Vector2d u =
          ta.to_tile(tb.to_mosaic(Eigen::Vector2d(x, y), b.pixel_nm), a.pixel_nm);
      cx[k] = u.x();
      cy[k] = u.y();
      ++k;
    }
  std::sort(cx, cx + 4);
  std::sort(cy, cy + 4);
  lo_x = cx[1];  // inner box of a rotated rectangle
  hi_x = cx[2];
  lo_y = cy[1];
  hi_y = cy[2];
  lo_x = std::max(lo_x, inset_a_px);
  lo_y = std::max(lo_y, inset_a_px);
  hi_x = std::min(hi_x, a.height_nm.cols() - 1.0 - inset_a_px);
  hi_y = std::min(hi_y, a.height_nm.rows() - 1.0 - inset_a_px);
  const int c0 = static_cast<int>(std::ceil(lo_x)), r0 = static_cast<int>(std::ceil(lo_y));
  const int c1 = static_cast<int>(std::floor(hi_x)), r1 = static_cast<int>(std::floor(hi_y));
  if (c1 < c0 || r1 < r0) return std::nullopt;
  return PixelRect{c0, r0, c1 - c0 + 1, r1 - r0 + 1};
}

}  // namespace stmarray::stitch
