#pragma once
// Physical constants and unit conversions shared by every room. SI unless the name says
// otherwise; lengths at the tip are in nanometres (names end in _nm).

#include <cstdio>
#include <string>

namespace stmarray {

// A quantity for an error message: 6 significant digits, so that 2e-9 A reads "2e-09", not
// std::to_string's "0.000000".
inline std::string num_text(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

inline constexpr double kPi = 3.14159265358979323846;
inline constexpr double kTwoPi = 2.0 * kPi;
inline constexpr double kElementaryCharge_C = 1.602176634e-19;
inline constexpr double kBoltzmann_J_per_K = 1.380649e-23;
inline constexpr double kVacuumPermittivity_F_per_m = 8.8541878128e-12;
inline constexpr double kConductanceQuantum_S = 7.748091729e-5;

// Tunnelling decay: 2*kappa = 1.025 * sqrt(phi[eV]) per angstrom = 10.25 * sqrt(phi) per nm.
inline constexpr double kTwoKappa_per_nm_per_sqrt_eV = 10.25;
// Barrier height from gap modulation: phi[eV] = 0.952 * (d ln i / dz[angstrom])^2.
inline constexpr double kBarrierFromDlnIdz_eV_A2 = 0.952;

inline constexpr double kNmPerM = 1e9;

}  // namespace stmarray
