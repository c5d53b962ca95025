#include "sim/junction.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::sim {

namespace {

// Guards that keep the exponent finite for any input: a NaN or negative gap is contact, a NaN or
// negative barrier is no barrier, and both are capped so that 2kappa * delta never becomes
// inf * 0. At the caps exp(-x) is already 0 to double precision.
constexpr double kMaxGap_nm = 1e6;
constexpr double kMaxBarrier_eV = 1e6;

inline double safe_gap(double gap_nm) noexcept {
  const double g = gap_nm > 0.0 ? gap_nm : 0.0;  // NaN compares false -> contact
  return g < kMaxGap_nm ? g : kMaxGap_nm;
}

inline double safe_two_kappa(double barrier_eV) noexcept {
  const double b = barrier_eV > 0.0 ? barrier_eV : 0.0;
  return kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(b < kMaxBarrier_eV ? b : kMaxBarrier_eV);
}

}  // namespace

double Junction::two_kappa_per_nm(double barrier_eV) noexcept { return safe_two_kappa(barrier_eV); }

double Junction::current_A(double gap_nm, double barrier_eV, double conductance_S,
                           double bias_V) noexcept {
  return conductance_S * bias_V * std::exp(-safe_two_kappa(barrier_eV) * safe_gap(gap_nm));
}

void Junction::current_A(const Eigen::ArrayXd& gap_nm, const Eigen::ArrayXd& barrier_eV,
                         const Eigen::ArrayXd& conductance_S, const Eigen::ArrayXd& bias_V,
                         Eigen::ArrayXd& current_A) noexcept {
  const Eigen::Index n = gap_nm.size();
  const double* g = gap_nm.data();
  const double* b = barrier_eV.data();
  const double* s = conductance_S.data();
  const double* v = bias_V.data();
  double* out = current_A.data();
  // std::exp per element rather than Eigen's packet exp: the packet and scalar-tail paths differ
  // in the last bit, which would make a tip's current depend on its position in the batch (and
  // so on thread count and tip grouping).
  for (Eigen::Index k = 0; k < n; ++k)
    out[k] = s[k] * v[k] * std::exp(-safe_two_kappa(b[k]) * safe_gap(g[k]));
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
