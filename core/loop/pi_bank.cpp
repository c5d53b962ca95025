#include "core/loop/pi_bank.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "sim/units.hpp"

namespace stmarray::loop {

void PiParams::validate() const {
  if (!(ki_V_per_s >= 0.0) || !std::isfinite(ki_V_per_s))
    throw std::invalid_argument("PI: ki_V_per_s must be finite and >= 0, got " +
                                num_text(ki_V_per_s));
  if (!(omega_c_rad_s > 0.0) || !std::isfinite(omega_c_rad_s))
    throw std::invalid_argument("PI: omega_c_rad_s must be > 0, got " + num_text(omega_c_rad_s));
  if (!(u_min_V < u_max_V))
    throw std::invalid_argument("PI: u_min_V must be below u_max_V");
}

PiBank::PiBank(Eigen::Index n, double sample_rate_hz) : period_s_(1.0 / sample_rate_hz) {
  if (n < 1 || !(sample_rate_hz > 0.0)) throw std::invalid_argument("PiBank: n >= 1 and fs > 0 required");
  ki_T_half_ = kp_ = integral_ = prev_error_ = Eigen::ArrayXd::Zero(n);
  u_min_ = Eigen::ArrayXd::Constant(n, -10.0);
  u_max_ = Eigen::ArrayXd::Constant(n, 10.0);
  saturated_ = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>::Zero(n);
  for (Eigen::Index k = 0; k < n; ++k) configure(k, PiParams{});
}

void PiBank::configure(Eigen::Index k, const PiParams& p) {
  if (k < 0 || k >= size()) throw std::out_of_range("PiBank: tip index out of range");
  p.validate();
  ki_T_half_[k] = 0.5 * p.ki_V_per_s * period_s_;
  kp_[k] = p.ki_V_per_s / p.omega_c_rad_s;
  u_min_[k] = p.u_min_V;
  u_max_[k] = p.u_max_V;
}

PiParams PiBank::params(Eigen::Index k) const {
  PiParams p;
  p.ki_V_per_s = 2.0 * ki_T_half_[k] / period_s_;
  p.omega_c_rad_s = kp_[k] > 0 ? p.ki_V_per_s / kp_[k] : 1e4;
  p.u_min_V = u_min_[k];
  p.u_max_V = u_max_[k];
  return p;
}

void PiBank::set_schedule(Eigen::Index k, double u_lo_V, double u_hi_V, const double* factors) {
  if (k < 0 || k >= size()) throw std::out_of_range("PiBank: tip index out of range");
  if (!(std::isfinite(u_lo_V) && std::isfinite(u_hi_V) && u_lo_V < u_hi_V))
    throw std::invalid_argument("PiBank: a gain schedule needs u_lo < u_hi, both finite");
  bool ones = true;
  for (int i = 0; i < kSchedulePoints; ++i) {
    if (!(factors[i] > 0.0 && factors[i] <= 1e4))
      throw std::invalid_argument("PiBank: gain schedule factors must be in (0, 1e4], got " +
                                  num_text(factors[i]));
    ones = ones && factors[i] == 1.0;
  }
  if (schedule_.size() == 0) {
    schedule_ = Eigen::ArrayXd::Ones(size() * kSchedulePoints);
    sched_lo_ = Eigen::ArrayXd::Zero(size());
    sched_inv_step_ = Eigen::ArrayXd::Zero(size());
    scaled_ = Eigen::ArrayXd::Zero(size());
    has_schedule_ = Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>::Zero(size());
  }
  for (int i = 0; i < kSchedulePoints; ++i) schedule_[k * kSchedulePoints + i] = factors[i];
  sched_lo_[k] = u_lo_V;
  sched_inv_step_[k] = (kSchedulePoints - 1) / (u_hi_V - u_lo_V);
  has_schedule_[k] = ones ? 0 : 1;
  any_schedule_ = (has_schedule_ != 0).any();
}

double PiBank::schedule_factor(Eigen::Index k, double u_V) const noexcept {
  if (!any_schedule_ || !has_schedule_[k]) return 1.0;
  // Clamped to the table; linear between its points.
  const double x = std::min(std::max((u_V - sched_lo_[k]) * sched_inv_step_[k], 0.0),
                            static_cast<double>(kSchedulePoints - 1));
  const int i = std::min(static_cast<int>(x), kSchedulePoints - 2);
  const double w = x - i;
  const double* row = schedule_.data() + k * kSchedulePoints;
  return row[i] + w * (row[i + 1] - row[i]);
}

const double* PiBank::scheduled_error(const Eigen::ArrayXd& error, const Eigen::ArrayXd& u_V,
                                      Eigen::Index begin, Eigen::Index end) noexcept {
  if (!any_schedule_) return error.data();
  for (Eigen::Index k = begin; k < end; ++k)
    scaled_[k] = error[k] * schedule_factor(k, u_V[k]);  // x 1 exactly without a schedule
  return scaled_.data();
}

void PiBank::preset(Eigen::Index k, double u_V, double e0) noexcept {
  // u[n] = I[n-1] + ki T (e0 + e[n-1])/2 + kp e0 with e[n-1] := e0  ->  I[n-1] = u - (ki T + kp) e0
  // (e0 as the update will take it: scheduled at u).
  e0 *= schedule_factor(k, u_V);
  prev_error_[k] = e0;
  integral_[k] = u_V - (2.0 * ki_T_half_[k] + kp_[k]) * e0;
  saturated_[k] = 0;
}

void PiBank::step(const Eigen::ArrayXd& error, const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& active,
                  Eigen::ArrayXd& u_V) noexcept {
  step(error, active, u_V, 0, size());
}

namespace {

// One Tustin PI update with integrator clamping for tips [begin, end), branch-free: a clamped
// output sits on the limit and the integrator takes limit - p. With kMasked, tips whose active
// flag is 0 keep their state and output untouched.
template <bool kMasked>
void pi_update(const double* __restrict err, const std::uint8_t* __restrict active,
               const double* __restrict ki, const double* __restrict kp,
               const double* __restrict lo, const double* __restrict hi,
               double* __restrict integ, double* __restrict prev, std::uint8_t* __restrict sat,
               double* __restrict out, Eigen::Index begin, Eigen::Index end) noexcept {
  for (Eigen::Index k = begin; k < end; ++k) {
    const double e = err[k];
    const double integral = integ[k] + ki[k] * (e + prev[k]);
    const double p = kp[k] * e;
    const double u = integral + p;
    const bool above = u > hi[k];
    const bool below = !above && u < lo[k];
    const double uc = above ? hi[k] : (below ? lo[k] : u);
    const bool on = !kMasked || active[k] != 0;
    integ[k] = on ? ((above || below) ? uc - p : integral) : integ[k];
    prev[k] = on ? e : prev[k];
    sat[k] = on ? ((above || below) ? 1 : 0) : sat[k];
    out[k] = on ? uc : out[k];
  }
}

}  // namespace

void PiBank::step(const Eigen::ArrayXd& error, const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& active,
                  Eigen::ArrayXd& u_V, Eigen::Index begin, Eigen::Index end) noexcept {
  pi_update<true>(scheduled_error(error, u_V, begin, end), active.data(), ki_T_half_.data(), kp_.data(), u_min_.data(),
                  u_max_.data(), integral_.data(), prev_error_.data(), saturated_.data(), u_V.data(),
                  begin, end);
}

void PiBank::step_all(const Eigen::ArrayXd& error, Eigen::ArrayXd& u_V, Eigen::Index begin,
                      Eigen::Index end) noexcept {
  pi_update<false>(scheduled_error(error, u_V, begin, end), nullptr, ki_T_half_.data(), kp_.data(), u_min_.data(),
                   u_max_.data(), integral_.data(), prev_error_.data(), saturated_.data(),
                   u_V.data(), begin, end);
}

double design_ki_for_crossover(double crossover_hz, double plant_gain_per_V) {
  if (!(crossover_hz > 0.0) || !(plant_gain_per_V > 0.0))
    throw std::invalid_argument("design_ki_for_crossover: crossover_hz and plant gain must be > 0");
  return 2.0 * 3.14159265358979323846 * crossover_hz / plant_gain_per_V;
}

}  // namespace stmarray::loop
