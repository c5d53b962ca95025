#include "core/scan/line_scan_trajectory.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::scan {

LineScanTrajectory::LineScanTrajectory(double fs, std::int64_t start, double length_nm,
                                       double speed_nm_per_s, double x0_nm, double y0_nm)
    : fs_(fs), start_(start), length_nm_(length_nm), speed_(speed_nm_per_s), x0_(x0_nm), y0_(y0_nm) {
  if (!(fs > 0)) throw std::invalid_argument("line scan: sample rate must be > 0");
  if (!(length_nm >= 0) || !std::isfinite(length_nm))
    throw std::invalid_argument("line scan: length_nm must be finite and >= 0, got " + std::to_string(length_nm));
  if (!(speed_nm_per_s > 0) || !std::isfinite(speed_nm_per_s))
    throw std::invalid_argument("line scan: speed_nm_per_s must be > 0, got " + std::to_string(speed_nm_per_s));
  if (!std::isfinite(x0_nm) || !std::isfinite(y0_nm))
    throw std::invalid_argument("line scan: the origin must be finite, got (" + std::to_string(x0_nm) +
                                ", " + std::to_string(y0_nm) + ") nm");
}

double LineScanTrajectory::x_at(std::int64_t sample) const noexcept {
  if (length_nm_ <= 0) return x0_;
  const double t = static_cast<double>(sample - start_) / fs_;
  const double period = 2.0 * length_nm_ / speed_;
  double phase = std::fmod(t / period, 1.0);
  if (phase < 0) phase += 1.0;
  const double tri = phase < 0.5 ? 2.0 * phase : 2.0 - 2.0 * phase;
  return x0_ + length_nm_ * tri;
}

void LineScanTrajectory::positions(std::int64_t sample, Eigen::Index begin, Eigen::Index end,
                                   Eigen::ArrayXd& x_nm, Eigen::ArrayXd& y_nm) noexcept {
  const double x = x_at(sample);
  x_nm.segment(begin, end - begin).setConstant(x);
  y_nm.segment(begin, end - begin).setConstant(y0_);
}

}  // namespace stmarray::scan
