#include "sim/surface.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::sim {

void Surface::sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                          Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                          Eigen::ArrayXd& conductance_S) const noexcept {
  for (Eigen::Index k = 0; k < x_nm.size(); ++k) {
    const SurfaceSample s = sample(x_nm[k], y_nm[k]);
    height_nm[k] = s.height_nm;
    barrier_eV[k] = s.barrier_eV;
    conductance_S[k] = s.conductance_S;
  }
}

void Surface::sample_range(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                           Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                           Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                           Eigen::Index end) const noexcept {
  for (Eigen::Index k = begin; k < end; ++k) {
    const SurfaceSample s = sample(x_nm[k], y_nm[k]);
    height_nm[k] = s.height_nm;
    barrier_eV[k] = s.barrier_eV;
    conductance_S[k] = s.conductance_S;
  }
}

CorrugatedSurface::CorrugatedSurface(const Params& params) { set_params(params); }

void CorrugatedSurface::set_params(const Params& p) {
  if (!(p.period_x_nm > 0) || !(p.period_y_nm > 0))
    throw std::invalid_argument("CorrugatedSurface: periods must be > 0 nm");
  if (!(p.barrier_eV > 0))
    throw std::invalid_argument("CorrugatedSurface: barrier_eV must be > 0, got " +
                                std::to_string(p.barrier_eV));
  if (!(p.conductance_S > 0))
    throw std::invalid_argument("CorrugatedSurface: conductance_S must be > 0");
  if (std::abs(p.barrier_rel) >= 1 || std::abs(p.conductance_rel) >= 1)
    throw std::invalid_argument(
        "CorrugatedSurface: |barrier_rel| and |conductance_rel| must be < 1 so the fields stay "
        "positive");
  params_ = p;
}

SurfaceSample CorrugatedSurface::sample(double x_nm, double y_nm) const {
  const Params& p = params_;
  const double cx = std::cos(kTwoPi * x_nm / p.period_x_nm);
  const double cy = std::cos(kTwoPi * y_nm / p.period_y_nm);
  const double amp = p.amplitude_x_nm + p.amplitude_y_nm;
  // c in [-1, 1]: the normalised corrugation that also drives the electronic fields.
  const double c = amp > 0 ? (p.amplitude_x_nm * cx + p.amplitude_y_nm * cy) / amp : 0.0;
  SurfaceSample s;
  s.height_nm = p.amplitude_x_nm * cx + p.amplitude_y_nm * cy + (x_nm >= p.step_x_nm ? p.step_nm : 0.0);
  s.barrier_eV = p.barrier_eV * (1.0 + p.barrier_rel * c);
  s.conductance_S = p.conductance_S * (1.0 + p.conductance_rel * c);
  return s;
}

}  // namespace stmarray::sim
