#pragma once
// z actuators, one per tip: a second-order mechanical resonator driven by a force.
//
//   m z'' + c z' + k z = F + F_ext + F_thermal,   w0 = sqrt(k/m), Q = m w0 / c
//
//   piezotube:  F = k * s * v                     (s = z sensitivity in nm/V; static z = s v)
//   MEMS:       F = eps0 A (V_dc + v)^2 / (2 (g0 - z)^2)   electrostatic, attracts toward the
//               electrode; the static equilibrium is lost at z = g0/3 (pull-in)
//
// Sample period T = 1 / sample_rate_hz. in: drive v[n] (V, from the HV amplifier, held over the
// sample) and F_ext[n] (N, crosstalk etc., held) per tip; out: z (nm, extension toward the
// sample; the tip bank turns it into a gap) and z' (nm/s). step(v[n]) leaves z[n+1].
// State is SI (m, m/s) internally.
//
// Discretisation. The linear part is discretised exactly by zero-order hold through the matrix
// exponential of the 2x2 state matrix. For the MEMS the force depends on z, and a Q = 100
// resonator at w0 T = 1.57 (25 kHz at 100 kHz) is very sensitive to how that dependence is
// integrated: holding F(z[n]) over the sample (explicit) delays the electrostatic stiffness
// ke = dF/dz by ~T/2, which acts as a damping ~ke T/2 ~ 8 c: at the default bias the explicit
// map has Q 12 at 24.14 kHz instead of the linearised Q_eff 94.6 at 23.66 kHz (computed from
// its Jacobian).
// So each step linearises F about z[n] and integrates the stiffness k - ke(z[n]) exactly:
//
//   x[n+1] = Psi(ke) x[n] + Gamma(ke) (F(z[n], v[n]) + F_ext[n]) + w[n],
//   Psi(ke) = Phi(ke) - ke Gamma(ke) e1^T,   (Phi, Gamma) = ZOH of (k - ke, c, m)
//
// with (Psi, Gamma, noise factor) tabulated at 513 values of ke on [0, 1.28 k] (one table per
// distinct mechanics, shared by tips) and interpolated linearly. Since (I - Psi) e1 = k Gamma at
// every node, the interpolated map keeps the exact static equilibrium k z = F(z); its Jacobian
// at an equilibrium is the exact ZOH of the linearised system to O(h^2), h = 0.0025 k (1.3e-5
// relative in the response at the default operating point). Piezotubes have ke = 0 and use Phi
// directly (exact).
//
// Thermal force noise, one-sided PSD 4 k_B T c, is added with the exact discrete covariance of
// the continuous process (Van Loan: exp([[-A, B q B^T], [0, A^T]] T), q = 2 k_B T c, Cholesky
// factored), so the stationary displacement variance is k_B T / k_eff at any sample rate, with
// k_eff = k - ke the small-signal stiffness at the operating point (= k for a piezotube and for
// an unbiased MEMS; electrostatic softening raises the variance, as it does physically).
// Noise draws come from a per-tip Rng (set_seed); none are drawn when the noise is disabled or
// the temperature is 0.
//
// MEMS defaults (f0 25 kHz, Q 100, k 100 N/m, g0 2 um, A 3.6e-10 m^2, V_dc 150 V):
//   static extension at v = 0: 99.26 nm; ke = 10.44 N/m, k_eff = 89.56 N/m (f 23.66 kHz);
//   small-signal 1.478 nm/V at v = 0; pull-in at V_dc + v = sqrt(8 k g0^3 / (27 eps0 A))
//   = 272.70 V, i.e. drive v = +122.70 V (or -422.70 V); thermal rms 6.80 pm at 300 K.
//
// Pull-in: when a MEMS actuator's z passes g0/3 it is flagged pulled_in (sticky until reset()
// or clear_pull_in()) and z is held at a mechanical stop at g0/3 with zero velocity as long as
// the electrostatic force there exceeds the spring force; otherwise it is released. Inputs are
// sanitised (NaN -> 0, |drive| <= 1e6 V, |F_ext| <= 1e3 N), so nothing here returns NaN.

#include <Eigen/Core>
#include <complex>
#include <cstdint>
#include <memory>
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
  double gap_nm = 2000.0;              // g0 [model]
  double electrode_area_m2 = 3.6e-10;  // ~19 um square plate [model]
  double bias_V = 150.0;               // V_dc added to the drive so the V^2 law is monotonic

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

  // Reset every actuator to its static equilibrium under drive_V (MEMS: the stable root), and
  // an extra static force per tip (empty: none), e.g. its coupled neighbours' push.
  void reset(const Eigen::ArrayXd& drive_V);
  void reset(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N);
  // One sample. extra_force_N: crosstalk or any external force per tip (may be zero, or an
  // empty array for none). Both arrays hold one value per tip.
  void step(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N) noexcept;
  // The same for tips [begin, end) only (threads own disjoint ranges).
  void step(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N, Eigen::Index begin,
            Eigen::Index end) noexcept;
  void step(const Eigen::ArrayXd& drive_V) noexcept;  // no external force

  const Eigen::ArrayXd& displacement_nm() const noexcept { return z_nm_; }
  const Eigen::ArrayXd& velocity_nm_per_s() const noexcept { return v_nm_per_s_; }
  bool pulled_in(Eigen::Index tip) const noexcept { return pulled_in_[tip] != 0; }
  const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& pulled_in_flags() const noexcept { return pulled_in_; }
  bool any_pulled_in() const noexcept;
  // Clear a tip's sticky pull-in flag (the engine does this after withdrawing the tip).
  void clear_pull_in(Eigen::Index tip);

  // Static displacement for a constant drive (MEMS: stable equilibrium, NaN-free; returns
  // g0/3 and sets *pull_in = true when no equilibrium exists).
  double static_displacement_nm(Eigen::Index tip, double drive_V, bool* pull_in = nullptr) const;
  // Small-signal response dz/dv at frequency f around the drive operating point (nm/V), from
  // the discretised model step() runs: H(e^{jwT}) = e1^T (zI - J)^{-1} Gamma dF/dv, with J its
  // Jacobian at the equilibrium (MEMS: dF/dv and the negative stiffness dF/dz there). Includes
  // the one-sample delay of step(). Throws std::invalid_argument if the drive is past pull-in.
  // Note the DAC hold: at 100 kHz the discrete resonance peak is Q_eff * |sinc(pi f_r / fs)|,
  // 0.91 Q_eff for the MEMS (Q_eff = Q sqrt(k_eff / k) = 94.6 at V_dc 150 V).
  std::complex<double> response_nm_per_V(Eigen::Index tip, double frequency_hz,
                                         double drive_V_operating) const;
  // Same, for the continuous-time model: dF/dv / (k - dF/dz - m w^2 + j c w). The ZOH model
  // equals sum_k H_c(j(w + k ws)) ZOH(j(w + k ws)), ZOH(s) = (1 - e^{-sT}) / (sT).
  std::complex<double> continuous_response_nm_per_V(Eigen::Index tip, double frequency_hz,
                                                    double drive_V_operating) const;
  // Stationary thermal displacement variance k_B T / k_eff in nm^2 that step() produces, with
  // k_eff the small-signal stiffness at drive 0 (MEMS: at V_dc; piezotube: k). 0 when the
  // temperature is 0 or thermal noise is disabled.
  double thermal_variance_nm2(Eigen::Index tip) const;
  // Same at another operating drive (throws std::invalid_argument beyond pull-in).
  double thermal_variance_nm2(Eigen::Index tip, double drive_V_operating) const;
  // Small-signal stiffness k - dF/dz at the equilibrium under drive_V (N/m).
  double effective_stiffness_N_per_m(Eigen::Index tip, double drive_V_operating) const;
  // MEMS: the smallest positive drive (V) at which the static equilibrium is lost,
  // sqrt(8 k g0^3 / (27 eps0 A)) - V_dc; piezotube: +infinity.
  double pull_in_drive_V(Eigen::Index tip) const;

 private:
  // One tabulated discretisation: nodes at ke = j * h, j = 0..n_intervals, 9 coefficients each
  // (psi00, psi01, psi10, psi11, gamma0, gamma1, l00, l10, l11; SI). Shared by every tip with
  // the same mechanics and temperature; immutable once built.
  struct Table {
    double resonance_hz, quality_factor, stiffness_N_per_m, temperature_K;
    double inv_h_m_per_N;  // 1 / node spacing in ke (0 for a single-node table)
    int n_intervals;
    std::vector<double> c;
  };
  struct Coefficients {
    double psi00, psi01, psi10, psi11, g0, g1, l00, l10, l11;
  };
  Eigen::Index check(Eigen::Index tip, const char* where) const;
  std::shared_ptr<const Table> table_for(const ZActuatorParams& p);
  Coefficients coefficients(Eigen::Index tip, double ke_N_per_m) const noexcept;
  // Equilibrium under drive (m); false when none exists (pull-in).
  bool equilibrium_m(Eigen::Index tip, double drive_V, double& z_m, double extra_force_N = 0.0) const noexcept;
  double electrostatic_stiffness(Eigen::Index tip, double drive_V, double z_m) const noexcept;

  double sample_rate_hz_;
  bool thermal_enabled_ = true;
  std::vector<ZActuatorParams> params_;
  Eigen::ArrayXd z_nm_, v_nm_per_s_;  // outputs
  Eigen::ArrayXd z_m_, v_m_per_s_;    // state (SI)
  // Piezotube coefficients per tip (SI); identity / zero for MEMS tips, which use tables.
  Eigen::ArrayXd p00_, p01_, p10_, p11_, g0_, g1_, l00_, l10_, l11_;
  Eigen::ArrayXd force_gain_N_per_V_;  // piezotube k * s; 0 for MEMS
  Eigen::ArrayXd mems_coef_;           // eps0 A / 2 (N m^2 / V^2); 0 for piezotubes
  Eigen::ArrayXd mems_gap_m_, mems_bias_V_;
  Eigen::ArrayXd stop_m_;  // g0 / 3 for MEMS, +inf for piezotubes
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> is_mems_, pulled_in_, noisy_;
  std::vector<std::shared_ptr<const Table>> table_;  // per tip (MEMS only), owns table_data_
  std::vector<const double*> table_data_;            // per tip: table_[k]->c.data() or null
  Eigen::ArrayXd inv_h_m_per_N_;                     // per tip: table node spacing^-1
  std::vector<std::shared_ptr<const Table>> distinct_tables_;
  Eigen::Index n_mems_ = 0;
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> piezo_noisy_;  // piezotube with thermal noise
  Eigen::Index n_piezo_noisy_ = 0;
  RngBank rng_;                // one thermal-noise stream per tip
  Eigen::ArrayXd n0_, n1_;     // scratch: this sample's two draws per tip
};

}  // namespace stmarray::sim
