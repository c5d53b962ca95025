#include "sim/junction.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::sim {

double Junction::two_kappa_per_nm(double barrier_eV) noexcept { return safe_two_kappa(barrier_eV); }

void Junction::current_A(const Eigen::ArrayXd& gap_nm, const Eigen::ArrayXd& barrier_eV,
                         const Eigen::ArrayXd& conductance_S, const Eigen::ArrayXd& bias_V,
                         Eigen::ArrayXd& current_A) noexcept {
  const Eigen::Index n = gap_nm.size();
  const double* g = gap_nm.data();
  const double* b = barrier_eV.data();
  const double* s = conductance_S.data();
  const double* v = bias_V.data();
  double* out = current_A.data();
  // The scalar law per element (vexp, not Eigen's packet exp: Eigen's packet and scalar-tail
  // paths differ in the last bit, which would make a tip's current depend on its position in
  // the batch, and so on thread count and tip grouping).
  for (Eigen::Index k = 0; k < n; ++k) out[k] = Junction::current_A(g[k], b[k], s[k], v[k]);
}

double Junction::gap_for_current_nm(double current_A, double barrier_eV, double conductance_S,
                                    double bias_V) {
  if (!(barrier_eV > 0.0) || !std::isfinite(barrier_eV))
    throw std::invalid_argument(
        "Junction::gap_for_current_nm: barrier_eV must be finite and > 0, got " +
        std::to_string(barrier_eV));
  const double contact_A = std::abs(conductance_S * bias_V);
  if (!(contact_A > 0.0) || !std::isfinite(contact_A))
    throw std::invalid_argument(
        "Junction::gap_for_current_nm: |conductance_S * bias_V| must be finite and > 0 (no current "
        "flows at zero bias or conductance), got " +
        std::to_string(contact_A) + " A");
  const double target_A = std::abs(current_A);
  if (!(target_A > 0.0) || !(target_A <= contact_A))
    throw std::invalid_argument(
        "Junction::gap_for_current_nm: |current_A| must be in (0, " + std::to_string(contact_A) +
        "] A (the contact current sigma*|V_b|), got " + std::to_string(target_A));
  return std::log(contact_A / target_A) / safe_two_kappa(barrier_eV);
}

double Junction::barrier_from_didz_eV(double didz_A_per_m, double current_A) noexcept {
  if (!(current_A != 0.0) || !std::isfinite(current_A) || !std::isfinite(didz_A_per_m)) return 0.0;
  // d ln|i| / dz in 1/angstrom (1 m = 1e10 angstrom).
  const double dlni_dz_per_A = didz_A_per_m / current_A * 1e-10;
  return kBarrierFromDlnIdz_eV_A2 * dlni_dz_per_A * dlni_dz_per_A;
}

}  // namespace stmarray::sim
