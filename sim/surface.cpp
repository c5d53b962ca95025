#include "sim/surface.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/sincos_turns.hpp"
#include "sim/units.hpp"
#include "sim/vector_math.hpp"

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

namespace {
// One point of the corrugated fields. The lattice cosines by sincos_turns (the phase in periods,
// a fixed polynomial: the same bits in a SIMD lane as in a scalar call, so sample() and
// sample_range() agree exactly, and ~10x cheaper than two std::cos per tip per sample).
struct Corrugation {
  double height_nm, barrier_eV, conductance_S;
};
inline Corrugation corrugation_at(const CorrugatedSurface::Params& p, double x_nm,
                                  double y_nm) noexcept {
  const double cx = sincos_turns(x_nm / p.period_x_nm).cos;
  const double cy = sincos_turns(y_nm / p.period_y_nm).cos;
  const double amp = p.amplitude_x_nm + p.amplitude_y_nm;
  // c in [-1, 1]: the normalised corrugation that also drives the electronic fields.
  const double c = amp > 0 ? (p.amplitude_x_nm * cx + p.amplitude_y_nm * cy) / amp : 0.0;
  return {p.amplitude_x_nm * cx + p.amplitude_y_nm * cy + (x_nm >= p.step_x_nm ? p.step_nm : 0.0),
          p.barrier_eV * (1.0 + p.barrier_rel * c), p.conductance_S * (1.0 + p.conductance_rel * c)};
}
}  // namespace

SurfaceSample CorrugatedSurface::sample(double x_nm, double y_nm) const {
  const Corrugation c = corrugation_at(params_, x_nm, y_nm);
  SurfaceSample s;
  s.height_nm = c.height_nm;
  s.barrier_eV = c.barrier_eV;
  s.conductance_S = c.conductance_S;
  return s;
}

STMARRAY_WIDE_SIMD void CorrugatedSurface::sample_range(const Eigen::ArrayXd& x_nm,
                                                        const Eigen::ArrayXd& y_nm,
                                                        Eigen::ArrayXd& height_nm,
                                                        Eigen::ArrayXd& barrier_eV,
                                                        Eigen::ArrayXd& conductance_S,
                                                        Eigen::Index begin,
                                                        Eigen::Index end) const noexcept {
  const Params p = params_;
  const double* __restrict x = x_nm.data();
  const double* __restrict y = y_nm.data();
  double* __restrict h = height_nm.data();
  double* __restrict phi = barrier_eV.data();
  double* __restrict sigma = conductance_S.data();
  for (Eigen::Index k = begin; k < end; ++k) {
    const Corrugation c = corrugation_at(p, x[k], y[k]);
    h[k] = c.height_nm;
    phi[k] = c.barrier_eV;
    sigma[k] = c.conductance_S;
  }
}

void CorrugatedSurface::sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                                    Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                                    Eigen::ArrayXd& conductance_S) const noexcept {
  sample_range(x_nm, y_nm, height_nm, barrier_eV, conductance_S, 0, x_nm.size());
}

}  // namespace stmarray::sim
