#pragma once
// Ground truth of a scan on a simulated bank: where every pixel truly was and what height the
// surface had there.
//
//   r_k[n] = origin_k + (1 + s_k) R(theta_k) cmd_k[n] + o_k + d_k t_bank[n]       (nm)
//   t_bank[n] = (n + bank_offset) / fs,  bank_offset = bank samples - engine samples at creation
//   truth pixel = mean over the pixel's S samples of r_k[n] and of h(r_k[n])
//
// origin, s, theta, o, d are read from the bank's configuration (its ground truth), cmd from the
// RasterTrajectory (creep included), so positions equal the bank's own true_x/true_y bit for
// bit. Heights are sampled from the bank's surface; O(S) surface samples per pixel, the same
// work as the simulation's own surface lookups.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/scan/raster_trajectory.hpp"
#include "core/scan/scan_result.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {

class ScanTruthModel {
 public:
  ScanTruthModel(const tips::SimulatedTipBank& bank, std::int64_t engine_sample_now);

  Eigen::Vector2d true_position_nm(Eigen::Index tip, const Eigen::Vector2d& command_nm,
                                   std::int64_t engine_sample) const noexcept;
  // The bank's lateral error of a tip (zero if the bank has none).
  tips::LateralError lateral_error(Eigen::Index tip) const;
  // Fills truth_forward, truth_backward, true_origin_nm and has_truth of a tile (pixels and
  // lines already set); with heights = false only positions.
  void fill(const RasterTrajectory& trajectory, Eigen::Index tip, int tile, bool heights,
            ScanTile& out) const;

 private:
  const tips::SimulatedTipBank& bank_;
  std::int64_t bank_offset_;
};

}  // namespace stmarray::scan
