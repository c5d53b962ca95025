#pragma once
// z actuators, one per tip: a second-order mechanical resonator driven by a force.
//
//   m z'' + c z' + k z = F + F_ext + F_thermal,   w0 = sqrt(k/m), Q = m w0 / c
//
//   piezotube:  F = k * s * v                     (s = z sensitivity in nm/V; static z = s v)
//   MEMS:       F = eps0 A (V_dc + v)^2 / (2 (g0 - z)^2)   electrostatic, attracts toward the
//               electrode; the static equilibrium is lost at z = g0/3 (pull-in)
//
// z is the extension toward the sample (nm; the tip-bank turns it into a gap). v is the drive
// from the HV amplifier (V). The linear part is discretised exactly by zero-order hold through
// the matrix exponential of the 2x2 state matrix; the force is held over each sample (for the
// MEMS the force is evaluated at the start of the sample from the current z). Thermal force
// noise (one-sided PSD 4 k_B T c) is added with the exact discrete covariance of the continuous
// process, so the stationary displacement variance is k_B T / k at any sample rate.
//
// Pull-in: when a MEMS actuator's z passes g0/3 it is flagged pulled_in, the state is clamped
// at the mechanical stop (z = g0/3 .. never the electrode), and it stays flagged until reset().
// Nothing here returns NaN.

#include <Eigen/Core>
#include <complex>
#include <cstdint>
#include <vector>

#include "sim/random.hpp"

namespace stmarray::sim {

enum class ActuatorKind : std::uint8_t { piezotube, mems };

struct ZActuatorParams {
  ActuatorKind kind = ActuatorKind::piezotube;
  double resonance_hz = 4000.0;
  double quality_factor = 15.0;
  double stiffness_N_per_m = 1.0e5;  // piezotube: stiff, so thermal motion is negligible
  double temperature_K = 300.0;      // 0 disables thermal noise
  // piezotube
  double sensitivity_nm_per_V = 3.5;  // [model]; with G_h 13.5: 47 nm per DAC volt
  // MEMS
  double gap_nm = 2000.0;             // g0 [model]
  double electrode_area_m2 = 3.6e-10; // ~19 um square plate [model]
  double bias_V = 150.0;              // V_dc added to the drive so the V^2 law is monotonic

  static ZActuatorParams piezotube();  // f0 4 kHz, Q 15, 3.5 nm/V [model]
  static ZActuatorParams mems();       // f0 25 kHz, Q 100, k 100 N/m, g0 2 um [model]
  void validate() const;               // throws std::invalid_argument with what and why
};

class ZActuatorBank {
 public:
  ZActuatorBank(Eigen::Index n_tips, double sample_rate_hz);
  void configure(Eigen::Index tip, const ZActuatorParams& params);
  const ZActuatorParams& params(Eigen::Index tip) const;
  void set_seed(Eigen::Index tip, std::uint64_t seed);
  void set_thermal_noise(bool enabled) noexcept;

  // Reset every actuator to its static equilibrium under drive_V (MEMS: the stable root).
  void reset(const Eigen::ArrayXd& drive_V);
  // One sample. extra_force_N: crosstalk or any external force per tip (may be zero).
  void step(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N) noexcept;

  const Eigen::ArrayXd& displacement_nm() const noexcept { return z_nm_; }
  const Eigen::ArrayXd& velocity_nm_per_s() const noexcept { return v_nm_per_s_; }
  bool pulled_in(Eigen::Index tip) const noexcept { return pulled_in_[tip] != 0; }
  bool any_pulled_in() const noexcept;

  // Static displacement for a constant drive (MEMS: stable equilibrium, NaN-free; returns
  // g0/3 and sets *pull_in = true when no equilibrium exists).
  double static_displacement_nm(Eigen::Index tip, double drive_V, bool* pull_in = nullptr) const;
  // Small-signal response dz/dv at frequency f around the drive operating point (nm/V), from
  // the exact discretised model (ZOH), linearised for the MEMS.
  std::complex<double> response_nm_per_V(Eigen::Index tip, double frequency_hz,
                                         double drive_V_operating) const;
  // Same, for the continuous-time model (for tests that compare the two).
  std::complex<double> continuous_response_nm_per_V(Eigen::Index tip, double frequency_hz,
                                                    double drive_V_operating) const;
  // Stationary thermal displacement variance, k_B T / k, in nm^2.
  double thermal_variance_nm2(Eigen::Index tip) const;

 private:
  // implementation-defined SoA state: per-tip 2x2 Phi, 2x1 Gamma (per newton), noise Cholesky,
  // z, v, flags, Rng per tip
  double sample_rate_hz_;
  bool thermal_enabled_ = true;
  std::vector<ZActuatorParams> params_;
  Eigen::ArrayXd z_nm_, v_nm_per_s_;
  Eigen::ArrayXd p00_, p01_, p10_, p11_, g0_, g1_, l00_, l10_, l11_;
  Eigen::ArrayXd force_gain_, mems_coef_, mems_gap_nm_, mems_bias_V_, stop_nm_;
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> is_mems_, pulled_in_;
  std::vector<Rng> rng_;
};

}  // namespace stmarray::sim
