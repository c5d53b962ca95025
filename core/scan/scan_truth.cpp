#include "core/scan/scan_truth.hpp"

#include <cmath>

namespace stmarray::scan {

ScanTruthModel::ScanTruthModel(const tips::SimulatedTipBank& bank, std::int64_t engine_sample_now)
    : bank_(bank),
      bank_offset_(std::llround(bank.time_s() * bank.sample_rate_hz()) - engine_sample_now) {}

tips::LateralError ScanTruthModel::lateral_error(Eigen::Index tip) const {
  const auto& le = bank_.config().lateral_error;
  return le.empty() ? tips::LateralError{} : le.at(static_cast<std::size_t>(tip));
}

Eigen::Vector2d ScanTruthModel::true_position_nm(Eigen::Index k, const Eigen::Vector2d& c,
                                                 std::int64_t n) const noexcept {
  const Eigen::Vector2d o = bank_.origin_nm(k);
  const auto& le = bank_.config().lateral_error;
  if (le.empty()) return {o.x() + c.x(), o.y() + c.y()};
  // The bank's arithmetic, in its order (tips/simulated_tip_bank.cpp, step()).
  const tips::LateralError& e = le[static_cast<std::size_t>(k)];
  const double t = static_cast<double>(n + bank_offset_) / bank_.sample_rate_hz();
  const double s = 1.0 + e.scale, co = std::cos(e.rotation_rad), si = std::sin(e.rotation_rad);
  const double cx = s * (co * c.x() - si * c.y());
  const double cy = s * (si * c.x() + co * c.y());
  return {o.x() + cx + e.offset_x_nm + e.drift_x_nm_per_s * t,
          o.y() + cy + e.offset_y_nm + e.drift_y_nm_per_s * t};
}

void ScanTruthModel::fill(const RasterTrajectory& traj, Eigen::Index k, int m, bool heights,
                          ScanTile& out) const {
  const RasterSchedule& sch = traj.schedule();
  const int P = sch.pixels(), L = sch.lines();
  const std::int64_t S = sch.samples_per_pixel();
  const sim::Surface& surface = bank_.surface();
  // true_position_nm() with the per-tip trigonometry hoisted out of the sample loop (same
  // arithmetic, so still the bank's positions bit for bit).
  const bool has_error = !bank_.config().lateral_error.empty();
  const tips::LateralError e = lateral_error(k);
  const double sc = 1.0 + e.scale, co = std::cos(e.rotation_rad), si = std::sin(e.rotation_rad);
  const Eigen::Vector2d o = bank_.origin_nm(k);
  const double fs = bank_.sample_rate_hz();
  for (int d = 0; d < 2; ++d) {
    const Direction dir = d == 0 ? Direction::forward : Direction::backward;
    ScanTruth& t = d == 0 ? out.truth_forward : out.truth_backward;
    t.x_nm.resize(L, P);
    t.y_nm.resize(L, P);
    if (heights) t.height_nm.resize(L, P);
    for (int r = 0; r < L; ++r) {
      for (int p = 0; p < P; ++p) {
        const std::int64_t n0 = sch.pixel_first_sample(m, r, dir, p);
        double sx = 0.0, sy = 0.0, sh = 0.0;
        for (std::int64_t j = 0; j < S; ++j) {
          const Eigen::Vector2d c = traj.command_nm(k, n0 + j);
          double qx, qy;
          if (has_error) {
            const double tt = static_cast<double>(n0 + j + bank_offset_) / fs;
            const double cx = sc * (co * c.x() - si * c.y());
            const double cy = sc * (si * c.x() + co * c.y());
            qx = o.x() + cx + e.offset_x_nm + e.drift_x_nm_per_s * tt;
            qy = o.y() + cy + e.offset_y_nm + e.drift_y_nm_per_s * tt;
          } else {
            qx = o.x() + c.x();
            qy = o.y() + c.y();
          }
          sx += qx;
          sy += qy;
          if (heights) sh += surface.sample(qx, qy).height_nm;
        }
        const double inv = 1.0 / static_cast<double>(S);
        t.x_nm(r, p) = sx * inv;
        t.y_nm(r, p) = sy * inv;
        if (heights) t.height_nm(r, p) = static_cast<float>(sh * inv);
      }
    }
  }
  out.true_origin_nm = {out.truth_forward.x_nm(0, 0), out.truth_forward.y_nm(0, 0)};
  out.has_truth = true;
}

}  // namespace stmarray::scan
