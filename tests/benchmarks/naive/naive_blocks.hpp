#pragma once
// The per-tip blocks of the frozen naive reference engine (naive_engine.hpp), each stepped one
// sample at a time, in double. FROZEN BASELINE like the engine that uses them: never optimise
// (see naive_engine.hpp for why).
//
//   Block           one input, one output, one virtual step() per sample
//   FirstOrderLag   y[n+1] = a y[n] + b x[n]                    (HV amplifier, preamp)
//   BiquadChain     biquads in transposed direct form II:  y = b0 x + s1,
//                   s1' = b1 x - a1 y + s2,  s2' = b2 x - a2 y   (HPF, LPF, notches)
//   quantize        lsb clamp(floor(v / lsb + 1/2), -2^(b-1), 2^(b-1) - 1), lsb = 2 range / 2^b
//   tunnel_current_A  i = sigma V_b exp(-10.25 sqrt(phi) gap)  (gap nm, phi eV; gap, phi >= 0)
//   shot_sigma_A    sqrt(e |i| fs) per sample (A)
//   PiezoActuator   x[n+1] = Phi x[n] + Gamma F[n] + L w[n], x = (z m, z' m/s), F = k s_z v (N):
//                   exact ZOH of m z'' + c z' + k z = F from a 3x3 matrix exponential; L the
//                   Cholesky factor of the Van Loan covariance of the thermal force (2 k_B T c)
//   SinCosOscillator  std::sin / std::cos of 2 pi f (n - n0) / fs every sample
//   LockIn          ac = HPF(x); X + jY = (LPF(ac s) + j LPF(ac c)) / H_hpf(f); ln(2 |X + jY|)
//   PiController    Tustin PI with integrator clamping (core/loop/pi_bank.hpp's equations)
//
// Sample period T = 1 / fs throughout; units as named (V, A, nm, m, Hz).

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <unsupported/Eigen/MatrixFunctions>
#include <utility>
#include <vector>

#include "multiplexer/biquad.hpp"
#include "sim/quantizer.hpp"
#include "sim/random.hpp"
#include "sim/units.hpp"
#include "sim/z_actuator_bank.hpp"

namespace stmarray::engine::naive {

// ---------------------------------------------------------------------------------------------
// Blocks: one input, one output, state inside, one virtual call per sample.

class Block {
 public:
  virtual ~Block() = default;
  virtual double step(double x) noexcept = 0;
};

// y[n+1] = a y[n] + b x[n]; step() returns y[n+1].
class FirstOrderLag final : public Block {
 public:
  FirstOrderLag(double a, double b, double y0) : a_(a), b_(b), y_(y0) {}
  double step(double x) noexcept override {
    y_ = a_ * y_ + b_ * x;
    return y_;
  }
  double output() const noexcept { return y_; }

 private:
  double a_, b_, y_;
};

// A cascade of biquads in transposed direct form II, one section after the other.
class BiquadChain final : public Block {
 public:
  explicit BiquadChain(std::vector<mux::Biquad> sections)
      : sections_(std::move(sections)), s1_(sections_.size(), 0.0), s2_(sections_.size(), 0.0) {}
  double step(double x) noexcept override {
    for (std::size_t i = 0; i < sections_.size(); ++i) x = section(i, x);
    return x;
  }

 private:
  double section(std::size_t i, double x) noexcept {
    const mux::Biquad& q = sections_[i];
    const double y = q.b0 * x + s1_[i];
    s1_[i] = q.b1 * x - q.a1 * y + s2_[i];
    s2_[i] = q.b2 * x - q.a2 * y;
    return y;
  }
  std::vector<mux::Biquad> sections_;
  std::vector<double> s1_, s2_;
};

// ---------------------------------------------------------------------------------------------
// Small helpers, called per sample.

inline double quantize(const sim::Quantizer& q, double v) noexcept {
  if (std::isnan(v)) return 0.0;
  const double lsb = 2.0 * q.range_V / std::ldexp(1.0, q.bits);
  const double half = std::ldexp(1.0, q.bits - 1);
  double code = std::floor(v / lsb + 0.5);
  if (code < -half) code = -half;
  if (code > half - 1.0) code = half - 1.0;
  return code * lsb;
}

inline double tunnel_current_A(double gap_nm, double barrier_eV, double conductance_S,
                               double bias_V) noexcept {
  double g = gap_nm > 0.0 ? gap_nm : 0.0;
  if (g > 1e6) g = 1e6;
  double b = barrier_eV > 0.0 ? barrier_eV : 0.0;
  if (b > 1e6) b = 1e6;
  const double two_kappa_per_nm = kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(b);
  return conductance_S * bias_V * std::exp(-two_kappa_per_nm * g);
}

inline double shot_sigma_A(double current_A, double fs) noexcept {
  return std::sqrt(kElementaryCharge_C * std::abs(current_A) * fs);
}

// ---------------------------------------------------------------------------------------------
// The piezo actuator's exact discretisation, computed here (set-up only).

struct PiezoZoh {
  double p00, p01, p10, p11;  // Phi (SI state z m, z' m/s)
  double g0, g1;              // Gamma per newton
  double l00, l10, l11;       // Cholesky factor of the thermal noise covariance (SI)
  double force_per_V;         // k s_z (N per HV volt)
  double stiffness_N_per_m;
};

// m z'' + c z' + k z = F, w0 = sqrt(k/m), Q = m w0 / c, thermal force of two-sided intensity
// 2 k_B T c. Worked in the scaled state q = (z, z'/w0) so the exponentials see entries O(w0 T).
inline PiezoZoh discretise_piezo(const sim::ZActuatorParams& p, double fs, bool thermal) {
  const double T = 1.0 / fs, w0 = kTwoPi * p.resonance_hz, k = p.stiffness_N_per_m;
  const double m = k / (w0 * w0), c = m * w0 / p.quality_factor;
  Eigen::Matrix2d A;
  A << 0.0, w0, -w0, -w0 / p.quality_factor;  // q' = A q + (0, 1) F / (m w0)
  Eigen::Matrix3d aug = Eigen::Matrix3d::Zero();
  aug.topLeftCorner<2, 2>() = A * T;
  aug(1, 2) = T;
  const Eigen::Matrix3d e = aug.exp();
  PiezoZoh z{};
  z.p00 = e(0, 0);
  z.p01 = e(0, 1) / w0;
  z.p10 = e(1, 0) * w0;
  z.p11 = e(1, 1);
  z.g0 = e(0, 2) / (m * w0);
  z.g1 = e(1, 2) / m;
  z.force_per_V = k * p.sensitivity_nm_per_V * 1e-9;
  z.stiffness_N_per_m = k;
  z.l00 = z.l10 = z.l11 = 0.0;
  if (thermal && p.temperature_K > 0.0) {
    // Van Loan: exp([[-A, B B^T], [0, A^T]] T) = [[., F12], [0, F22]], Qd = F22^T F12 for unit
    // intensity in the scaled input, then scaled by (2 k_B T c) / (m w0)^2.
    Eigen::Matrix4d v = Eigen::Matrix4d::Zero();
    v.topLeftCorner<2, 2>() = -A * T;
    v(1, 3) = T;
    v.bottomRightCorner<2, 2>() = A.transpose() * T;
    const Eigen::Matrix4d ev = v.exp();
    Eigen::Matrix2d qd = ev.bottomRightCorner<2, 2>().transpose() * ev.topRightCorner<2, 2>();
    qd *= 2.0 * kBoltzmann_J_per_K * p.temperature_K * c / ((m * w0) * (m * w0));
    const double l00 = std::sqrt(std::max(qd(0, 0), 0.0));
    const double l10 = l00 > 0.0 ? 0.5 * (qd(0, 1) + qd(1, 0)) / l00 : 0.0;
    const double l11 = std::sqrt(std::max(qd(1, 1) - l10 * l10, 0.0));
    z.l00 = l00;
    z.l10 = l10 * w0;
    z.l11 = l11 * w0;
  }
  return z;
}

class PiezoActuator {
 public:
  // Starts at rest in the static equilibrium k z = F of a constant drive.
  PiezoActuator(const PiezoZoh& zoh, double drive0_V)
      : zoh_(zoh), z_m_(zoh.force_per_V * drive0_V / zoh.stiffness_N_per_m) {}
  // One sample under the drive held over it; returns z[n+1] in nm.
  double step(double drive_V, sim::Rng* thermal) noexcept {
    double u = drive_V == drive_V ? drive_V : 0.0;
    u = std::clamp(u, -1e6, 1e6);
    const double F = zoh_.force_per_V * u;
    double z = zoh_.p00 * z_m_ + zoh_.p01 * v_ + zoh_.g0 * F;
    double v = zoh_.p10 * z_m_ + zoh_.p11 * v_ + zoh_.g1 * F;
    if (thermal) {
      const double n0 = thermal->normal();
      const double n1 = thermal->normal();
      z += zoh_.l00 * n0;
      v += zoh_.l10 * n0 + zoh_.l11 * n1;
    }
    z_m_ = z;
    v_ = v;
    return z_m_ * kNmPerM;
  }
  double z_nm() const noexcept { return z_m_ * kNmPerM; }
  const PiezoZoh& zoh() const noexcept { return zoh_; }

 private:
  PiezoZoh zoh_;
  double z_m_ = 0.0, v_ = 0.0;
};

// sin and cos from the tip's own sample counter, computed with std::sin / std::cos every sample.
class SinCosOscillator {
 public:
  void set(double frequency_hz, double fs, std::int64_t start_sample) {
    frequency_hz_ = frequency_hz;
    fs_ = fs;
    start_ = start_sample;
  }
  void at(std::int64_t sample, double& s, double& c) const noexcept {
    const double turns = frequency_hz_ * static_cast<double>(sample - start_) / fs_;
    const double phase = kTwoPi * (turns - std::floor(turns));
    s = std::sin(phase);
    c = std::cos(phase);
  }
  double frequency_hz() const noexcept { return frequency_hz_; }

 private:
  double frequency_hz_ = 0.0, fs_ = 1.0;
  std::int64_t start_ = 0;
};

struct LockIn {
  std::unique_ptr<Block> hpf, lpf_x, lpf_y;
  double corr_re = 1.0, corr_im = 0.0;  // 1 / H_hpf(f)
  double x = 0.0, y = 0.0;
  void step(double in, double s, double c) noexcept {
    const double ac = hpf ? hpf->step(in) : in;
    const double fx = lpf_x->step(ac * s);
    const double fy = lpf_y->step(ac * c);
    x = fx * corr_re - fy * corr_im;
    y = fy * corr_re + fx * corr_im;
  }
  double log_amplitude() const noexcept {
    const double a = 2.0 * std::sqrt(x * x + y * y);
    return std::log(a > 1e-300 ? a : 1e-300);
  }
};

struct PiController {
  double ki_T_half = 0.0, kp = 0.0, u_min = -10.0, u_max = 10.0;
  double integral = 0.0, prev_error = 0.0;
  bool saturated = false;
  void configure(double ki_V_per_s, double omega_c_rad_s, double fs) {
    ki_T_half = 0.5 * ki_V_per_s * (1.0 / fs);
    kp = ki_V_per_s / omega_c_rad_s;
  }
  void preset(double u, double e0) noexcept {
    prev_error = e0;
    integral = u - (2.0 * ki_T_half + kp) * e0;
    saturated = false;
  }
  double step(double e) noexcept {
    double i = integral + ki_T_half * (e + prev_error);
    const double p = kp * e;
    double u = i + p;
    saturated = false;
    if (u > u_max) {
      u = u_max;
      i = u - p;
      saturated = true;
    } else if (u < u_min) {
      u = u_min;
      i = u - p;
      saturated = true;
    }
    integral = i;
    prev_error = e;
    return u;
  }
};

}  // namespace stmarray::engine::naive
