#pragma once
// The lateral trajectory of a tile scan: every target tip rasters its current tile (trace and
// retrace at constant speed, a settling move between lines and between tiles), all in
// lock-step on one RasterSchedule. Non-target tips hold their rest command.
//
// Per sample n and tip k (scanner frame, nm):
//
//   cmd_k[n] = raster_command(n, rest_k) + creep_k(n)
//   creep_k(n) = f_k sum_{m: n >= n_m} Delta_m (1 - exp(-(n - n_m) / (tau_k fs)))
//
// Delta_m is tile m's move (from the rest position, or from the end of tile m-1, to the start
// of tile m) and n_m the sample that move begins. Creep is modelled here, in the command the
// bank receives, because the bank's lateral model (tips::LateralError) has none; the bank then
// applies scale, rotation, offset and drift to cmd_k, so the whole ground truth is (1) of
// chip_geometry.hpp. Evaluated in closed form per tile, so positions() is a pure function of
// the sample: safe for concurrent disjoint tip ranges, allocation-free.

#include <Eigen/Core>
#include <cstdint>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/raster_schedule.hpp"

namespace stmarray::scan {

class RasterTrajectory final : public engine::LateralTrajectory {
 public:
  // rest_nm: each tip's command before the scan (scanner frame); target: 1 for tips that scan.
  // creep: one entry per tip (engine index).
  RasterTrajectory(const RasterSchedule& schedule, std::vector<Eigen::Vector2d> rest_nm,
                   std::vector<std::uint8_t> target, std::vector<CreepError> creep);

  void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override;

  // The command tip k receives at a sample (creep included).
  Eigen::Vector2d command_nm(Eigen::Index tip, std::int64_t sample) const noexcept;
  Eigen::Vector2d creep_nm(Eigen::Index tip, std::int64_t sample) const noexcept;
  const RasterSchedule& schedule() const noexcept { return schedule_; }
  Eigen::Index n_tips() const noexcept { return static_cast<Eigen::Index>(rest_.size()); }
  bool is_target(Eigen::Index tip) const noexcept { return target_[tip] != 0; }

 private:
  RasterSchedule schedule_;
  std::vector<Eigen::Vector2d> rest_;
  std::vector<std::uint8_t> target_;
  std::vector<CreepError> creep_;
  // Per tip and tile: D_m = sum_{m' <= m} Delta_m' and R_m = sum_{m' <= m} Delta_m'
  // exp(-(n_m - n_m') / (tau fs)), so creep = f (D_m - R_m exp(-(n - n_m) / (tau fs))).
  std::vector<Eigen::Vector2d> creep_sum_, creep_residual_;
};

}  // namespace stmarray::scan
