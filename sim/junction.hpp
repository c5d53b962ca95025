#pragma once
// Tunnelling junction.
//
//   i = sigma * V_b * exp(-2 kappa * delta),   2 kappa = 10.25 * sqrt(phi[eV]) per nm
//
// delta = gap in nm (tip apex to surface), sigma in S, V_b the sample bias in V, i in A (sign of
// V_b: negative sample bias gives negative current). For delta <= 0 the tip is in contact and the
// current saturates at sigma * V_b (sigma defaults to the conductance quantum, so that is the
// point-contact limit): the model never overflows and never returns NaN. A NaN gap counts as
// contact, a NaN or non-positive barrier as no barrier (i = sigma * V_b), and the gap and
// barrier are capped at 1e6 so 2 kappa * delta is finite (exp underflows to 0 long before).
// At phi = 2 eV the current falls one decade per ln(10) / 14.496 = 0.1588 nm.
//
// Stateless; no sample period. Barrier height from gap modulation (PHYSICS.md):
//   phi[eV] = 0.952 * (d ln|i| / dz[angstrom])^2

#include <Eigen/Core>
#include <cmath>

#include "sim/units.hpp"
#include "sim/vector_math.hpp"

namespace stmarray::sim {

struct Junction {
  // 2 kappa in 1/nm for a barrier of phi eV.
  static double two_kappa_per_nm(double barrier_eV) noexcept;
  // Inline and branch-free (the exponential is sim::vexp), so loops over tips vectorise.
  static double current_A(double gap_nm, double barrier_eV, double conductance_S,
                          double bias_V) noexcept {
    return conductance_S * bias_V * vexp(-safe_two_kappa(barrier_eV) * safe_gap(gap_nm));
  }
  // Batch over tips (same formula, vectorisable).
  static void current_A(const Eigen::ArrayXd& gap_nm, const Eigen::ArrayXd& barrier_eV,
                        const Eigen::ArrayXd& conductance_S, const Eigen::ArrayXd& bias_V,
                        Eigen::ArrayXd& current_A) noexcept;
  // Gap in nm at which |i| equals |current_A| (inverse of the law above); 0 at the contact
  // current. Throws std::invalid_argument unless 0 < |current_A| <= |sigma V_b| and phi > 0.
  static double gap_for_current_nm(double current_A, double barrier_eV, double conductance_S,
                                   double bias_V);
  // Barrier height phi = 0.952 * (d ln|i| / dz[angstrom])^2 from di/dz in A/m and i in A
  // (signs cancel). Returns 0 for i == 0 or non-finite input.
  static double barrier_from_didz_eV(double didz_A_per_m, double current_A) noexcept;

 private:
  // Guards that keep the exponent finite for any input: a NaN or negative gap is contact, a NaN
  // or negative barrier is no barrier, and both are capped so that 2kappa * delta never becomes
  // inf * 0. At the caps exp(-x) is already 0 to double precision.
  static constexpr double kMaxGap_nm = 1e6;
  static constexpr double kMaxBarrier_eV = 1e6;
  static double safe_gap(double gap_nm) noexcept {
    const double g = gap_nm > 0.0 ? gap_nm : 0.0;  // NaN compares false -> contact
    return g < kMaxGap_nm ? g : kMaxGap_nm;
  }
  static double safe_two_kappa(double barrier_eV) noexcept {
    const double b = barrier_eV > 0.0 ? barrier_eV : 0.0;
    return kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(b < kMaxBarrier_eV ? b : kMaxBarrier_eV);
  }
};

}  // namespace stmarray::sim
