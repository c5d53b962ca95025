#include "core/stitch/lattice_period.hpp"

#include <algorithm>
#include <vector>

namespace stmarray::stitch {

namespace {

// Autocorrelation of the first difference along lines [0, n_lines) of length len, taken from
// element (line·line_step + k·elem_step).
std::vector<double> autocorr(const float* base, int n_lines, int len, Eigen::Index line_step,
                             Eigen::Index elem_step, int stride, int max_lag) {
  std::vector<double> acc(static_cast<std::size_t>(max_lag + 1), 0.0);
  --len;  // differences
  std::vector<double> line(static_cast<std::size_t>(len));
  for (int l = 0; l < n_lines; l += stride) {
    double mean = 0;
    for (int k = 0; k < len; ++k)
      mean += line[k] = static_cast<double>(base[l * line_step + (k + 1) * elem_step]) -
                        base[l * line_step + k * elem_step];
    mean /= len;
    for (double& v : line) v -= mean;
    for (int lag = 0; lag <= max_lag; ++lag) {
      double s = 0;
      for (int k = 0; k + lag < len; ++k) s += line[k] * line[k + lag];
      acc[lag] += s / (len - lag);
    }
  }
  const double a0 = acc[0];
  if (a0 > 0)
    for (double& v : acc) v /= a0;
  return acc;
}

double first_period(const std::vector<double>& r, const PeriodOptions& opt) {
  double run_min = r.empty() ? 0 : r[0];
  for (std::size_t l = 1; l + 1 < r.size(); ++l) {
    run_min = std::min(run_min, r[l]);
    if (l < 2) continue;
    if (r[l] >= r[l - 1] && r[l] >= r[l + 1] && r[l] > opt.min_peak &&
        r[l] - run_min > opt.min_prominence) {
      const double den = r[l - 1] - 2 * r[l] + r[l + 1];
      const double sub = den < 0 ? 0.5 * (r[l - 1] - r[l + 1]) / den : 0.0;
      return static_cast<double>(l) + std::clamp(sub, -0.5, 0.5);
    }
  }
  return 0.0;
}

}  // namespace

Eigen::Vector2d estimate_lattice_period_px(const Image& z, const PeriodOptions& opt) {
  const int rows = static_cast<int>(z.rows()), cols = static_cast<int>(z.cols());
  const int lag_x = std::min(opt.max_lag_px, cols / 2), lag_y = std::min(opt.max_lag_px, rows / 2);
  const int stride = std::max(1, opt.line_stride);
  Eigen::Vector2d p(0, 0);
  if (lag_x >= 3) p.x() = first_period(autocorr(z.data(), rows, cols, cols, 1, stride, lag_x), opt);
  if (lag_y >= 3) p.y() = first_period(autocorr(z.data(), cols, rows, 1, cols, stride, lag_y), opt);
  return p;
}

}  // namespace stmarray::stitch
