// stitch_metrics.hpp — test-side measures of stitching accuracy against known truth.
//
// position_rms_px: every tile's four corners and centre are placed with the estimated and the
// true transforms; the best similarity p_t ≈ A·p_e + t (4 dof: the absolute frame, which images
// cannot determine and the priors only fix loosely) is removed; the RMS of what is left, in
// pixels, is the stitching error.
#pragma once

#include <Eigen/Dense>
#include <cmath>
#include <vector>

#include "core/stitch/tile.hpp"

namespace stmarray::stitch::metrics {

inline double position_rms_px(const std::vector<Tile>& tiles, const std::vector<TileTransform>& est,
                              const std::vector<TileTransform>& truth) {
  std::vector<Eigen::Vector2d> pe, pt;
  for (std::size_t k = 0; k < tiles.size(); ++k) {
    const double w = tiles[k].height_nm.cols() - 1.0, h = tiles[k].height_nm.rows() - 1.0;
    for (const Eigen::Vector2d& u :
         {Eigen::Vector2d(0, 0), Eigen::Vector2d(w, 0), Eigen::Vector2d(0, h),
          Eigen::Vector2d(w, h), Eigen::Vector2d(w / 2, h / 2)}) {
      pe.push_back(est[k].to_mosaic(u, tiles[k].pixel_nm));
      pt.push_back(truth[k].to_mosaic(u, tiles[k].pixel_nm));
    }
  }
  Eigen::MatrixXd A(2 * pe.size(), 4);
  Eigen::VectorXd b(2 * pe.size());
  for (std::size_t n = 0; n < pe.size(); ++n) {
    A.row(2 * n) << pe[n].x(), -pe[n].y(), 1, 0;
    A.row(2 * n + 1) << pe[n].y(), pe[n].x(), 0, 1;
    b(2 * n) = pt[n].x();
    b(2 * n + 1) = pt[n].y();
  }
  const Eigen::Vector4d g = A.colPivHouseholderQr().solve(b);
  const Eigen::VectorXd r = A * g - b;
  return std::sqrt(r.squaredNorm() / pe.size()) / tiles.front().pixel_nm;
}

// Error (px) of a pair's measured correspondence against the truth, worst window.
inline double pair_match_error_px(const Tile& a, const TileTransform& ta, const Tile& b,
                                  const TileTransform& tb, const Eigen::Vector2d& u_a,
                                  const Eigen::Vector2d& u_b) {
  const Eigen::Vector2d truth_b = tb.to_tile(ta.to_mosaic(u_a, a.pixel_nm), b.pixel_nm);
  return (truth_b - u_b).norm();
}

}  // namespace stmarray::stitch::metrics
