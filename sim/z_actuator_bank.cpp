#include "sim/z_actuator_bank.hpp"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <unsupported/Eigen/MatrixFunctions>

#include "sim/units.hpp"

namespace stmarray::sim {

namespace {

constexpr double kMaxDrive_V = 1e6;
constexpr double kMaxForce_N = 1e3;
constexpr int kMemsIntervals = 512;   // table nodes at ke = j * h, h = kMemsKeSpan k / 512
constexpr double kMemsKeSpan = 1.28;  // ke in [0, 1.28 k]; beyond, the last node is used
constexpr int kStride = 9;            // coefficients per table node
constexpr std::uint64_t kDefaultSeedBase = 0x7A0C7A70ULL;
constexpr double kInf = std::numeric_limits<double>::infinity();

inline double sanitize(double x, double limit) noexcept {
  x = (x == x) ? x : 0.0;
  return x < -limit ? -limit : (x > limit ? limit : x);
}

std::string num(double x) { return std::to_string(x); }

// Exact ZOH discretisation of m z'' + c z' + (k - ke) z = F over T, and the exact covariance of
// the thermal force noise (two-sided intensity q = 2 k_B T c) by Van Loan's method. The matrix
// exponentials run in the scaled state (z, z'/w0), where every entry of A T is O(w0 T), and the
// noise block is computed for unit intensity and scaled afterwards (it enters linearly), so the
// exponentials never see the 1e-20-ish SI magnitudes.
void discretise(double w0, double Q, double k, double ke, double T, double temperature_K,
                double* out) {
  const double m = k / (w0 * w0);
  const double c = m * w0 / Q;
  const double kl = k - ke;
  Eigen::Matrix2d A;
  A << 0.0, w0, -w0 * kl / k, -w0 / Q;
  Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
  M.topLeftCorner<2, 2>() = A * T;
  M(1, 2) = T;  // unit input into the scaled velocity; the real input is F / (m w0)
  const Eigen::Matrix3d E = M.exp();
  const double p00 = E(0, 0), p01 = E(0, 1) / w0, p10 = E(1, 0) * w0, p11 = E(1, 1);
  const double g0 = E(0, 2) / (m * w0), g1 = E(1, 2) / m;
  out[0] = p00 - ke * g0;
  out[1] = p01;
  out[2] = p10 - ke * g1;
  out[3] = p11;
  out[4] = g0;
  out[5] = g1;
  out[6] = out[7] = out[8] = 0.0;
  if (!(temperature_K > 0.0)) return;

  const double q = 2.0 * kBoltzmann_J_per_K * temperature_K * c;
  const double scale = q / ((m * w0) * (m * w0));  // intensity into the scaled velocity
  Eigen::Matrix2d Qd;
  const Eigen::Matrix2d Phi = E.topLeftCorner<2, 2>();
  if (w0 * T / Q < 20.0 || !(kl > 0.0)) {
    // Van Loan: exp([[-A, Qc], [0, A^T]] T) = [[., E12], [0, E22]], Phi = E22^T, Qd = Phi E12.
    Eigen::Matrix4d V = Eigen::Matrix4d::Zero();
    V.topLeftCorner<2, 2>() = -A * T;
    V(1, 3) = T;  // Qc = diag(0, 1) (unit intensity)
    V.bottomRightCorner<2, 2>() = A.transpose() * T;
    const Eigen::Matrix4d EV = V.exp();
    Qd = EV.bottomRightCorner<2, 2>().transpose() * EV.topRightCorner<2, 2>();
  } else {
    // Long samples: exp(-A T) would overflow or cancel; the same covariance follows from the
    // stationary one, Qd = P - Phi P Phi^T (exact for a stable system).
    Eigen::Matrix2d P = Eigen::Matrix2d::Zero();
    // Stationary scaled covariance for unit intensity: z'' + (w0/Q) z' + w0^2 (kl/k) z = w0 u
    // in scaled units gives var(z) = 1 / (2 (w0/Q) (kl/k)), var(z'/w0) = 1 / (2 w0 / Q).
    P(0, 0) = 1.0 / (2.0 * (w0 / Q) * (kl / k));
    P(1, 1) = 1.0 / (2.0 * (w0 / Q));
    Qd = P - Phi * P * Phi.transpose();
  }
  Qd *= scale;
  const double a = Qd(0, 0), b = 0.5 * (Qd(0, 1) + Qd(1, 0)), d = Qd(1, 1);
  const double l00 = std::sqrt(std::max(a, 0.0));
  const double l10 = l00 > 0.0 ? b / l00 : 0.0;
  const double l11 = std::sqrt(std::max(d - l10 * l10, 0.0));
  out[6] = l00;
  out[7] = l10 * w0;
  out[8] = l11 * w0;
}


// The piezotube pass over tips [b, e): exact ZOH of the linear resonator with the drive force
// (and an extra force when f_in is not null). Out of line over restrict pointers so it
// vectorises (inlined into step(), GCC 12 leaves it scalar); the same operations for every lane.
[[gnu::noinline]] void zoh_range(const double* __restrict u_in, const double* __restrict f_in,
                                 const double* __restrict kf, const double* __restrict p00,
                                 const double* __restrict p01, const double* __restrict p10,
                                 const double* __restrict p11, const double* __restrict g0,
                                 const double* __restrict g1, double* __restrict z,
                                 double* __restrict v, double max_drive_V, double max_force_N,
                                 Eigen::Index b, Eigen::Index e) noexcept {
  if (f_in != nullptr) {
    for (Eigen::Index k = b; k < e; ++k) {
      const double F = kf[k] * sanitize(u_in[k], max_drive_V) + sanitize(f_in[k], max_force_N);
      const double zk = z[k], vk = v[k];
      z[k] = p00[k] * zk + p01[k] * vk + g0[k] * F;
      v[k] = p10[k] * zk + p11[k] * vk + g1[k] * F;
    }
  } else {
    for (Eigen::Index k = b; k < e; ++k) {
      const double F = kf[k] * sanitize(u_in[k], max_drive_V);
      const double zk = z[k], vk = v[k];
      z[k] = p00[k] * zk + p01[k] * vk + g0[k] * F;
      v[k] = p10[k] * zk + p11[k] * vk + g1[k] * F;
    }
  }
}

// The mechanical stop, pull-in flags and the outputs in nm over tips [b, e) (restrict,
// vectorises).
[[gnu::noinline]] void stop_range(const double* __restrict stop, std::uint8_t* __restrict pulled,
                                  double* __restrict z, double* __restrict v,
                                  double* __restrict z_nm, double* __restrict v_nm, Eigen::Index b,
                                  Eigen::Index e) noexcept {
  for (Eigen::Index k = b; k < e; ++k) {
    const bool hit = z[k] > stop[k];
    pulled[k] = static_cast<std::uint8_t>(pulled[k] | (hit ? 1 : 0));
    z[k] = hit ? stop[k] : z[k];
    v[k] = hit ? 0.0 : v[k];
    z_nm[k] = z[k] * kNmPerM;
    v_nm[k] = v[k] * kNmPerM;
  }
}

// Thermal kicks: z += l00 n0, v += l10 n0 + l11 n1 over tips [b, e) (restrict, vectorises).
[[gnu::noinline]] void thermal_range(const double* __restrict l00, const double* __restrict l10,
                                     const double* __restrict l11, const double* __restrict n0,
                                     const double* __restrict n1, double* __restrict z,
                                     double* __restrict v, Eigen::Index b, Eigen::Index e) noexcept {
  for (Eigen::Index k = b; k < e; ++k) {
    z[k] += l00[k] * n0[k];
    v[k] += l10[k] * n0[k] + l11[k] * n1[k];
  }
}

}  // namespace

// --- parameters -----------------------------------------------------------------------------

ZActuatorParams ZActuatorParams::piezotube() { return ZActuatorParams{}; }

ZActuatorParams ZActuatorParams::mems() {
  ZActuatorParams p;
  p.kind = ActuatorKind::mems;
  p.resonance_hz = 25e3;
  p.quality_factor = 100.0;
  p.stiffness_N_per_m = 100.0;
  p.temperature_K = 300.0;
  p.gap_nm = 2000.0;
  p.electrode_area_m2 = 3.6e-10;
  p.bias_V = 150.0;
  return p;
}

void ZActuatorParams::validate() const {
  const auto positive = [](double x) { return x > 0.0 && std::isfinite(x); };
  if (kind != ActuatorKind::piezotube && kind != ActuatorKind::mems)
    throw std::invalid_argument("ZActuatorParams: kind must be piezotube or mems");
  if (!positive(resonance_hz))
    throw std::invalid_argument("ZActuatorParams: resonance_hz must be finite and > 0, got " +
                                num(resonance_hz));
  if (!positive(quality_factor))
    throw std::invalid_argument("ZActuatorParams: quality_factor must be finite and > 0, got " +
                                num(quality_factor));
  if (!positive(stiffness_N_per_m))
    throw std::invalid_argument("ZActuatorParams: stiffness_N_per_m must be finite and > 0, got " +
                                num(stiffness_N_per_m));
  if (!(temperature_K >= 0.0) || !std::isfinite(temperature_K))
    throw std::invalid_argument(
        "ZActuatorParams: temperature_K must be finite and >= 0 (0 "
        "disables thermal noise), got " +
        num(temperature_K));
  if (kind == ActuatorKind::piezotube) {
    if (!std::isfinite(sensitivity_nm_per_V))
      throw std::invalid_argument("ZActuatorParams: sensitivity_nm_per_V must be finite, got " +
                                  num(sensitivity_nm_per_V));
    return;
  }
  if (!positive(gap_nm))
    throw std::invalid_argument("ZActuatorParams: gap_nm (g0) must be finite and > 0, got " +
                                num(gap_nm));
  if (!positive(electrode_area_m2))
    throw std::invalid_argument("ZActuatorParams: electrode_area_m2 must be finite and > 0, got " +
                                num(electrode_area_m2));
  if (!std::isfinite(bias_V))
    throw std::invalid_argument("ZActuatorParams: bias_V must be finite, got " + num(bias_V));
  const double g0 = gap_nm * 1e-9;
  const double v_pull_in = std::sqrt(8.0 * stiffness_N_per_m * g0 * g0 * g0 /
                                     (27.0 * kVacuumPermittivity_F_per_m * electrode_area_m2));
  if (!(std::abs(bias_V) < v_pull_in))
    throw std::invalid_argument("ZActuatorParams: |bias_V| = " + num(std::abs(bias_V)) +
                                " V is at or beyond the pull-in voltage " + num(v_pull_in) +
                                " V of this MEMS (sqrt(8 k g0^3 / (27 eps0 A))); lower the bias "
                                "or raise k or g0");
}

// --- bank -----------------------------------------------------------------------------------

ZActuatorBank::ZActuatorBank(Eigen::Index n_tips, double sample_rate_hz)
    : sample_rate_hz_(sample_rate_hz) {
  if (n_tips < 0)
    throw std::invalid_argument("ZActuatorBank: n_tips must be >= 0, got " +
                                std::to_string(n_tips));
  if (!(sample_rate_hz > 0.0) || !std::isfinite(sample_rate_hz))
    throw std::invalid_argument("ZActuatorBank: sample_rate_hz must be finite and > 0, got " +
                                num(sample_rate_hz));
  const ZActuatorParams def = ZActuatorParams::piezotube();
  params_.assign(static_cast<std::size_t>(n_tips), def);
  z_nm_ = Eigen::ArrayXd::Zero(n_tips);
  v_nm_per_s_ = Eigen::ArrayXd::Zero(n_tips);
  z_m_ = Eigen::ArrayXd::Zero(n_tips);
  v_m_per_s_ = Eigen::ArrayXd::Zero(n_tips);
  for (auto* a : {&p00_, &p01_, &p10_, &p11_, &g0_, &g1_, &l00_, &l10_, &l11_, &force_gain_N_per_V_,
                  &mems_coef_, &mems_gap_m_, &mems_bias_V_, &stop_m_})
    a->setZero(n_tips);
  is_mems_.setZero(n_tips);
  pulled_in_.setZero(n_tips);
  noisy_.setZero(n_tips);
  piezo_noisy_.setZero(n_tips);
  table_.assign(static_cast<std::size_t>(n_tips), nullptr);
  table_data_.assign(static_cast<std::size_t>(n_tips), nullptr);
  inv_h_m_per_N_.setZero(n_tips);
  rng_ = RngBank(n_tips);
  for (Eigen::Index k = 0; k < n_tips; ++k)
    rng_.seed(k, derive_seed(kDefaultSeedBase, static_cast<std::uint64_t>(k)));
  n0_.setZero(n_tips);
  n1_.setZero(n_tips);
  if (n_tips > 0) {
    // Every tip starts as the default piezotube: discretise once and copy.
    configure(0, def);
    for (Eigen::Index k = 1; k < n_tips; ++k) {
      for (auto* a : {&p00_, &p01_, &p10_, &p11_, &g0_, &g1_, &l00_, &l10_, &l11_,
                      &force_gain_N_per_V_, &mems_coef_, &mems_gap_m_, &mems_bias_V_, &stop_m_})
        (*a)[k] = (*a)[0];
      noisy_[k] = noisy_[0];
    }
    piezo_noisy_ = (is_mems_ == 0 && noisy_ != 0).cast<std::uint8_t>();
    n_mems_ = (is_mems_ != 0).count();
    n_piezo_noisy_ = (piezo_noisy_ != 0).count();
  }
}

Eigen::Index ZActuatorBank::check(Eigen::Index tip, const char* where) const {
  if (tip < 0 || tip >= z_m_.size())
    throw std::out_of_range(std::string("ZActuatorBank::") + where + ": tip " +
                            std::to_string(tip) + " out of range [0, " +
                            std::to_string(z_m_.size()) + ")");
  return tip;
}

std::shared_ptr<const ZActuatorBank::Table> ZActuatorBank::table_for(const ZActuatorParams& p) {
  for (const auto& t : distinct_tables_)
    if (t->resonance_hz == p.resonance_hz && t->quality_factor == p.quality_factor &&
        t->stiffness_N_per_m == p.stiffness_N_per_m && t->temperature_K == p.temperature_K)
      return t;
  auto t = std::make_shared<Table>();
  t->resonance_hz = p.resonance_hz;
  t->quality_factor = p.quality_factor;
  t->stiffness_N_per_m = p.stiffness_N_per_m;
  t->temperature_K = p.temperature_K;
  t->n_intervals = kMemsIntervals;
  const double h = kMemsKeSpan * p.stiffness_N_per_m / kMemsIntervals;
  t->inv_h_m_per_N = 1.0 / h;
  t->c.resize(static_cast<std::size_t>((kMemsIntervals + 1) * kStride));
  const double w0 = kTwoPi * p.resonance_hz, T = 1.0 / sample_rate_hz_;
  for (int j = 0; j <= kMemsIntervals; ++j)
    discretise(w0, p.quality_factor, p.stiffness_N_per_m, j * h, T, p.temperature_K,
               t->c.data() + static_cast<std::size_t>(j * kStride));
  distinct_tables_.push_back(t);
  return t;
}

void ZActuatorBank::configure(Eigen::Index tip, const ZActuatorParams& p) {
  check(tip, "configure");
  p.validate();
  const auto t = static_cast<std::size_t>(tip);
  params_[t] = p;
  const Eigen::Index was_mems = is_mems_[tip], was_piezo_noisy = piezo_noisy_[tip];
  const double w0 = kTwoPi * p.resonance_hz, T = 1.0 / sample_rate_hz_;
  if (p.kind == ActuatorKind::piezotube) {
    double c[kStride];
    discretise(w0, p.quality_factor, p.stiffness_N_per_m, 0.0, T, p.temperature_K, c);
    p00_[tip] = c[0];
    p01_[tip] = c[1];
    p10_[tip] = c[2];
    p11_[tip] = c[3];
    g0_[tip] = c[4];
    g1_[tip] = c[5];
    l00_[tip] = c[6];
    l10_[tip] = c[7];
    l11_[tip] = c[8];
    force_gain_N_per_V_[tip] = p.stiffness_N_per_m * p.sensitivity_nm_per_V * 1e-9;
    mems_coef_[tip] = 0.0;
    mems_gap_m_[tip] = kInf;
    mems_bias_V_[tip] = 0.0;
    stop_m_[tip] = kInf;
    is_mems_[tip] = 0;
    table_[t] = nullptr;
  } else {
    // The piezotube pass leaves MEMS tips untouched: identity map, no force, no noise.
    p00_[tip] = 1.0;
    p01_[tip] = 0.0;
    p10_[tip] = 0.0;
    p11_[tip] = 1.0;
    g0_[tip] = g1_[tip] = l00_[tip] = l10_[tip] = l11_[tip] = 0.0;
    force_gain_N_per_V_[tip] = 0.0;
    mems_coef_[tip] = 0.5 * kVacuumPermittivity_F_per_m * p.electrode_area_m2;
    mems_gap_m_[tip] = p.gap_nm * 1e-9;
    mems_bias_V_[tip] = p.bias_V;
    stop_m_[tip] = p.gap_nm * 1e-9 / 3.0;
    is_mems_[tip] = 1;
    table_[t] = table_for(p);
  }
  table_data_[t] = table_[t] ? table_[t]->c.data() : nullptr;
  inv_h_m_per_N_[tip] = table_[t] ? table_[t]->inv_h_m_per_N : 0.0;
  noisy_[tip] = p.temperature_K > 0.0 ? 1 : 0;
  z_m_[tip] = v_m_per_s_[tip] = 0.0;
  z_nm_[tip] = v_nm_per_s_[tip] = 0.0;
  pulled_in_[tip] = 0;
  // Counts kept per call (O(1)), so configuring every tip of a large bank stays linear.
  piezo_noisy_[tip] = static_cast<std::uint8_t>(!is_mems_[tip] && noisy_[tip]);
  n_mems_ += is_mems_[tip] - was_mems;
  n_piezo_noisy_ += piezo_noisy_[tip] - was_piezo_noisy;
}

const ZActuatorParams& ZActuatorBank::params(Eigen::Index tip) const {
  return params_[static_cast<std::size_t>(check(tip, "params"))];
}

void ZActuatorBank::set_seed(Eigen::Index tip, std::uint64_t seed) {
  rng_.seed(check(tip, "set_seed"), seed);
}

void ZActuatorBank::set_thermal_noise(bool enabled) noexcept { thermal_enabled_ = enabled; }

bool ZActuatorBank::any_pulled_in() const noexcept { return (pulled_in_ != 0).any(); }

void ZActuatorBank::clear_pull_in(Eigen::Index tip) { pulled_in_[check(tip, "clear_pull_in")] = 0; }

bool ZActuatorBank::equilibrium_m(Eigen::Index tip, double drive_V, double& z_m, double extra_force_N) const noexcept {
  const double u = sanitize(drive_V, kMaxDrive_V);
  const ZActuatorParams& p = params_[static_cast<std::size_t>(tip)];
  const double F = std::isfinite(extra_force_N) ? extra_force_N : 0.0;
  if (!is_mems_[tip]) {
    z_m = (force_gain_N_per_V_[tip] * u + F) / p.stiffness_N_per_m;
    return true;
  }
  // (k z - F) (g0 - z)^2 = C V^2 on [F/k, fold], where the left side rises monotonically to
  // its maximum (the pull-in point; at g0/3 without F). Bisection to the last bit: robust up
  // to the fold.
  const double k = p.stiffness_N_per_m, g0 = mems_gap_m_[tip], V = mems_bias_V_[tip] + u;
  const double y = mems_coef_[tip] * V * V;
  const double stop = F == 0.0 ? stop_m_[tip] : std::min(stop_m_[tip], g0 / 3.0 + 2.0 * F / (3.0 * k));
  const auto lhs = [&](double z) { return (k * z - F) * (g0 - z) * (g0 - z); };
  if (y > lhs(stop)) {
    z_m = stop;
    return false;
  }
  double lo = std::min(0.0, F / k), hi = stop;
  for (int it = 0; it < 200; ++it) {
    const double mid = 0.5 * (lo + hi);
    if (mid <= lo || mid >= hi) break;
    (lhs(mid) < y ? lo : hi) = mid;
  }
  const double r_lo = y - lhs(lo);
  const double r_hi = lhs(hi) - y;
  z_m = r_lo <= r_hi ? lo : hi;
  return true;
}

double ZActuatorBank::electrostatic_stiffness(Eigen::Index tip, double drive_V,
                                              double z_m) const noexcept {
  if (!is_mems_[tip]) return 0.0;
  const double V = mems_bias_V_[tip] + sanitize(drive_V, kMaxDrive_V);
  const double d = mems_gap_m_[tip] - z_m;
  return 2.0 * mems_coef_[tip] * V * V / (d * d * d);
}

ZActuatorBank::Coefficients ZActuatorBank::coefficients(Eigen::Index tip,
                                                        double ke) const noexcept {
  if (!is_mems_[tip])
    return {p00_[tip], p01_[tip], p10_[tip], p11_[tip], g0_[tip],
            g1_[tip],  l00_[tip], l10_[tip], l11_[tip]};
  const double s =
      std::min(std::max(ke, 0.0) * inv_h_m_per_N_[tip], static_cast<double>(kMemsIntervals));
  const int j = std::min(static_cast<int>(s), kMemsIntervals - 1);
  const double f = s - j;
  const double* a = table_data_[static_cast<std::size_t>(tip)] + j * kStride;
  const double* b = a + kStride;
  double c[kStride];
  for (int i = 0; i < kStride; ++i) c[i] = a[i] + f * (b[i] - a[i]);
  return {c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]};
}

void ZActuatorBank::reset(const Eigen::ArrayXd& drive_V) { reset(drive_V, Eigen::ArrayXd()); }

void ZActuatorBank::reset(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N) {
  if (drive_V.size() != z_m_.size() || (extra_force_N.size() != 0 && extra_force_N.size() != z_m_.size()))
    throw std::invalid_argument("ZActuatorBank::reset: drive_V has " + std::to_string(drive_V.size()) +
                                " entries and extra_force_N " + std::to_string(extra_force_N.size()) +
                                ", the bank has " + std::to_string(z_m_.size()) + " tips");
  for (Eigen::Index k = 0; k < z_m_.size(); ++k) {
    double z = 0.0;
    const bool ok = equilibrium_m(k, drive_V[k], z, extra_force_N.size() != 0 ? extra_force_N[k] : 0.0);
    z_m_[k] = z;
    v_m_per_s_[k] = 0.0;
    pulled_in_[k] = ok ? 0 : 1;
  }
  z_nm_ = z_m_ * kNmPerM;
  v_nm_per_s_.setZero();
}

void ZActuatorBank::step(const Eigen::ArrayXd& drive_V) noexcept {
  static const Eigen::ArrayXd kNone;
  step(drive_V, kNone);
}

void ZActuatorBank::step(const Eigen::ArrayXd& drive_V,
                         const Eigen::ArrayXd& extra_force_N) noexcept {
  step(drive_V, extra_force_N, 0, z_m_.size());
}

void ZActuatorBank::step(const Eigen::ArrayXd& drive_V, const Eigen::ArrayXd& extra_force_N,
                         Eigen::Index begin, Eigen::Index end) noexcept {
  const Eigen::Index n = z_m_.size();
  assert(drive_V.size() == n);
  const bool has_force = extra_force_N.size() == n;
  assert(has_force || extra_force_N.size() == 0);
  const double* u_in = drive_V.data();
  const double* f_in = has_force ? extra_force_N.data() : nullptr;
  double* z = z_m_.data();
  double* v = v_m_per_s_.data();
  const std::uint8_t* mems = is_mems_.data();
  const std::uint8_t* noisy = noisy_.data();
  const bool thermal = thermal_enabled_;

  // Pass 1, piezotubes (contiguous, vectorisable): exact ZOH of the linear resonator. MEMS tips
  // carry an identity map with zero input here, so they pass through unchanged.
  if (n_mems_ < n) {
    const double *p00 = p00_.data(), *p01 = p01_.data(), *p10 = p10_.data(), *p11 = p11_.data();
    const double *g0 = g0_.data(), *g1 = g1_.data(), *kf = force_gain_N_per_V_.data();
    zoh_range(u_in, has_force ? f_in : nullptr, kf, p00, p01, p10, p11, g0, g1, z, v, kMaxDrive_V,
              kMaxForce_N, begin, end);
    if (thermal) {
      // Two draws per noisy piezotube, from its own stream (n0 then n1); a masked-out tip draws
      // nothing and its zero draws add nothing.
      const double *l00 = l00_.data(), *l10 = l10_.data(), *l11 = l11_.data();
      const std::uint8_t* mask = n_piezo_noisy_ == n ? nullptr : piezo_noisy_.data();
      double* n0 = n0_.data();
      double* n1 = n1_.data();
      rng_.normal(n0, begin, end, mask);
      rng_.normal(n1, begin, end, mask);
      thermal_range(l00, l10, l11, n0, n1, z, v, begin, end);
    }
  }

  // Pass 2, MEMS: electrostatic force at z[n], its stiffness integrated exactly through the
  // interpolated table (see header).
  if (n_mems_ > 0) {
    for (Eigen::Index k = begin; k < end; ++k) {
      if (!mems[k]) continue;
      const double u = sanitize(u_in[k], kMaxDrive_V);
      const double fe = f_in ? sanitize(f_in[k], kMaxForce_N) : 0.0;
      const double zk = z[k], vk = v[k];
      const double g = mems_gap_m_[k];
      const double d = std::max(g - zk, g - stop_m_[k]);
      const double inv_d = 1.0 / d;
      const double V = mems_bias_V_[k] + u;
      const double Fe = mems_coef_[k] * V * V * inv_d * inv_d;
      const double ke = 2.0 * Fe * inv_d;
      const double s = std::min(ke * inv_h_m_per_N_[k], static_cast<double>(kMemsIntervals));
      const int j = std::min(static_cast<int>(s), kMemsIntervals - 1);
      const double f = s - j;
      const double* a = table_data_[static_cast<std::size_t>(k)] + j * kStride;
      const double* b = a + kStride;
      const double F = Fe + fe;
      double zn = (a[0] + f * (b[0] - a[0])) * zk + (a[1] + f * (b[1] - a[1])) * vk +
                  (a[4] + f * (b[4] - a[4])) * F;
      double vn = (a[2] + f * (b[2] - a[2])) * zk + (a[3] + f * (b[3] - a[3])) * vk +
                  (a[5] + f * (b[5] - a[5])) * F;
      if (thermal && noisy[k]) {
        const double n0 = rng_.normal(k);
        const double n1 = rng_.normal(k);
        zn += (a[6] + f * (b[6] - a[6])) * n0;
        vn += (a[7] + f * (b[7] - a[7])) * n0 + (a[8] + f * (b[8] - a[8])) * n1;
      }
      z[k] = zn;
      v[k] = vn;
    }
  }

  // Pass 3 (contiguous): mechanical stop at g0/3 (+inf for piezotubes), flags, outputs in nm.
  stop_range(stop_m_.data(), pulled_in_.data(), z, v, z_nm_.data(), v_nm_per_s_.data(), begin, end);
}

// --- analysis -------------------------------------------------------------------------------

double ZActuatorBank::static_displacement_nm(Eigen::Index tip, double drive_V,
                                             bool* pull_in) const {
  check(tip, "static_displacement_nm");
  double z = 0.0;
  const bool ok = equilibrium_m(tip, drive_V, z);
  if (pull_in) *pull_in = !ok;
  return z * kNmPerM;
}

std::complex<double> ZActuatorBank::response_nm_per_V(Eigen::Index tip, double frequency_hz,
                                                      double drive_V_operating) const {
  check(tip, "response_nm_per_V");
  double z = 0.0;
  if (!equilibrium_m(tip, drive_V_operating, z))
    throw std::invalid_argument("ZActuatorBank::response_nm_per_V: drive " +
                                num(drive_V_operating) + " V is past pull-in (" +
                                num(pull_in_drive_V(tip)) + " V); no operating point");
  double ke = 0.0, dFdv = force_gain_N_per_V_[tip];
  if (is_mems_[tip]) {
    const double V = mems_bias_V_[tip] + sanitize(drive_V_operating, kMaxDrive_V);
    const double d = mems_gap_m_[tip] - z;
    dFdv = 2.0 * mems_coef_[tip] * V / (d * d);
    ke = electrostatic_stiffness(tip, drive_V_operating, z);
  }
  const Coefficients c = coefficients(tip, ke);
  // Jacobian of the map at the equilibrium: Psi + Gamma ke e1^T (= Phi(ke) at table nodes).
  const double j00 = c.psi00 + c.g0 * ke, j01 = c.psi01, j10 = c.psi10 + c.g1 * ke, j11 = c.psi11;
  const std::complex<double> zc = std::polar(1.0, kTwoPi * frequency_hz / sample_rate_hz_);
  const std::complex<double> det = (zc - j00) * (zc - j11) - j01 * j10;
  return ((zc - j11) * c.g0 + j01 * c.g1) / det * dFdv * kNmPerM;
}

std::complex<double> ZActuatorBank::continuous_response_nm_per_V(Eigen::Index tip,
                                                                 double frequency_hz,
                                                                 double drive_V_operating) const {
  check(tip, "continuous_response_nm_per_V");
  double z = 0.0;
  if (!equilibrium_m(tip, drive_V_operating, z))
    throw std::invalid_argument("ZActuatorBank::continuous_response_nm_per_V: drive " +
                                num(drive_V_operating) + " V is past pull-in (" +
                                num(pull_in_drive_V(tip)) + " V); no operating point");
  const ZActuatorParams& p = params_[static_cast<std::size_t>(tip)];
  double ke = 0.0, dFdv = force_gain_N_per_V_[tip];
  if (is_mems_[tip]) {
    const double V = mems_bias_V_[tip] + sanitize(drive_V_operating, kMaxDrive_V);
    const double d = mems_gap_m_[tip] - z;
    dFdv = 2.0 * mems_coef_[tip] * V / (d * d);
    ke = electrostatic_stiffness(tip, drive_V_operating, z);
  }
  const double w0 = kTwoPi * p.resonance_hz, k = p.stiffness_N_per_m;
  const double m = k / (w0 * w0), c = m * w0 / p.quality_factor, w = kTwoPi * frequency_hz;
  return dFdv / std::complex<double>(k - ke - m * w * w, c * w) * kNmPerM;
}

double ZActuatorBank::effective_stiffness_N_per_m(Eigen::Index tip,
                                                  double drive_V_operating) const {
  check(tip, "effective_stiffness_N_per_m");
  double z = 0.0;
  if (!equilibrium_m(tip, drive_V_operating, z))
    throw std::invalid_argument("ZActuatorBank::effective_stiffness_N_per_m: drive " +
                                num(drive_V_operating) + " V is past pull-in");
  return params_[static_cast<std::size_t>(tip)].stiffness_N_per_m -
         electrostatic_stiffness(tip, drive_V_operating, z);
}

double ZActuatorBank::thermal_variance_nm2(Eigen::Index tip, double drive_V_operating) const {
  const double k_eff = effective_stiffness_N_per_m(tip, drive_V_operating);
  const double T = params_[static_cast<std::size_t>(tip)].temperature_K;
  if (!thermal_enabled_ || !(T > 0.0)) return 0.0;
  return kBoltzmann_J_per_K * T / k_eff * kNmPerM * kNmPerM;
}

double ZActuatorBank::thermal_variance_nm2(Eigen::Index tip) const {
  return thermal_variance_nm2(tip, 0.0);
}

double ZActuatorBank::pull_in_drive_V(Eigen::Index tip) const {
  check(tip, "pull_in_drive_V");
  if (!is_mems_[tip]) return kInf;
  const ZActuatorParams& p = params_[static_cast<std::size_t>(tip)];
  const double g0 = mems_gap_m_[tip];
  return std::sqrt(8.0 * p.stiffness_N_per_m * g0 * g0 * g0 /
                   (27.0 * kVacuumPermittivity_F_per_m * p.electrode_area_m2)) -
         p.bias_V;
}

}  // namespace stmarray::sim
