#pragma once
// A repeated line scan for every tip: trace and retrace along x at constant speed (a triangle
// wave), y fixed. Used for imaging a line while the loops run (e.g. the switch-over figure).
//
//   x(t) = x0 + L * tri(t / (2 L / v)),  tri: 0 -> 1 -> 0 over one period;  y(t) = y0
//
// t counts from the sample the trajectory was created at. Lengths in nm, speed in nm/s.

#include <cstdint>

#include "core/engine/array_engine.hpp"

namespace stmarray::scan {

class LineScanTrajectory final : public engine::LateralTrajectory {
 public:
  LineScanTrajectory(double sample_rate_hz, std::int64_t start_sample, double length_nm,
                     double speed_nm_per_s, double x0_nm = 0.0, double y0_nm = 0.0);
  void positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override;
  double x_at(std::int64_t sample) const noexcept;

 private:
  double fs_;
  std::int64_t start_;
  double length_nm_, speed_, x0_, y0_;
};

}  // namespace stmarray::scan
