#include "core/scan/raster_trajectory.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::scan {

RasterTrajectory::RasterTrajectory(const RasterSchedule& schedule,
                                   std::vector<Eigen::Vector2d> rest_nm,
                                   std::vector<std::uint8_t> target, std::vector<CreepError> creep)
    : schedule_(schedule),
      rest_(std::move(rest_nm)),
      target_(std::move(target)),
      creep_(std::move(creep)) {
  const std::size_t n = rest_.size();
  if (n == 0) throw std::invalid_argument("raster trajectory: no tips");
  if (target_.size() != n || creep_.size() != n)
    throw std::invalid_argument(
        "raster trajectory: rest_nm, target and creep need one entry per tip (" +
        std::to_string(n) + ")");
  for (std::size_t k = 0; k < n; ++k) {
    if (!rest_[k].allFinite())
      throw std::invalid_argument("raster trajectory: rest_nm must be finite");
    if (!(creep_[k].fraction >= 0.0) || !(creep_[k].tau_s > 0.0))
      throw std::invalid_argument(
          "raster trajectory: creep needs fraction >= 0 and tau_s > 0 (tip " + std::to_string(k) +
          ")");
  }
  const int T = schedule_.n_tiles();
  const double fs = schedule_.sample_rate_hz();
  creep_sum_.assign(n * T, Eigen::Vector2d::Zero());
  creep_residual_.assign(n * T, Eigen::Vector2d::Zero());
  for (std::size_t k = 0; k < n; ++k) {
    if (!target_[k] || creep_[k].fraction == 0.0) continue;
    Eigen::Vector2d sum = Eigen::Vector2d::Zero(), residual = Eigen::Vector2d::Zero();
    const double decay_per_tile =
        std::exp(-static_cast<double>(schedule_.tile_samples()) / (creep_[k].tau_s * fs));
    for (int m = 0; m < T; ++m) {
      const Eigen::Vector2d from = m == 0 ? rest_[k] : schedule_.tile_end_nm(m - 1);
      const Eigen::Vector2d delta = schedule_.tile_start_nm(m) - from;
      if (m > 0) residual *= decay_per_tile;
      sum += delta;
      residual += delta;
      creep_sum_[k * T + m] = sum;
      creep_residual_[k * T + m] = residual;
    }
  }
}

Eigen::Vector2d RasterTrajectory::creep_nm(Eigen::Index k, std::int64_t sample) const noexcept {
  const CreepError& c = creep_[k];
  if (!target_[k] || c.fraction == 0.0 || sample < schedule_.start_sample())
    return Eigen::Vector2d::Zero();
  const int T = schedule_.n_tiles();
  const std::int64_t j = sample - schedule_.start_sample();
  const int m = static_cast<int>(std::min<std::int64_t>(j / schedule_.tile_samples(), T - 1));
  const double dt_s =
      static_cast<double>(j - m * schedule_.tile_samples()) / schedule_.sample_rate_hz();
  const double e = std::exp(-dt_s / c.tau_s);
  const std::size_t i = static_cast<std::size_t>(k) * T + m;
  return c.fraction * (creep_sum_[i] - e * creep_residual_[i]);
}

Eigen::Vector2d RasterTrajectory::command_nm(Eigen::Index k, std::int64_t sample) const noexcept {
  if (!target_[k]) return rest_[k];
  return schedule_.command_nm(sample, rest_[k]) + creep_nm(k, sample);
}

void RasterTrajectory::positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end,
                                 Eigen::ArrayXd& x_nm, Eigen::ArrayXd& y_nm) noexcept {
  for (Eigen::Index k = begin; k < end; ++k) {
    const Eigen::Vector2d c = command_nm(k, sample);
    x_nm[k] = c.x();
    y_nm[k] = c.y();
  }
}

}  // namespace stmarray::scan
