#pragma once
// PI controllers, one per tip, stepped together (state as arrays over tips).
//
//   K(s) = k_i (1/s + 1/w_c) = k_i / s + k_p,   k_p = k_i / w_c          [paper]
//
// Discretised with the bilinear (Tustin) rule for the integral term, which maps the PI zero at
// w_c and the integrator exactly onto the unit circle's frequency axis (warping is negligible
// at w_c = 1e4 rad/s, fs = 100 kHz):
//
//   I[n] = I[n-1] + k_i T (e[n] + e[n-1]) / 2
//   u[n] = I[n] + k_p e[n],   clamped to [u_min, u_max]
//
// Anti-windup by integrator clamping: when u would leave the limits, I is set so that u sits
// exactly on the limit, so the controller leaves saturation as soon as the error changes sign
// (no stored excess to unwind).
//
// Units: e is dimensionless (a difference of natural logs), k_i in V/s, u in V, T = 1/fs.
//
// Gain scheduling (optional, per tip): the error is multiplied by s(u) before the update, u the
// tip's previous output and s linear between points set evenly over [u_lo, u_hi]. Both gains
// scale together (the PI zero stays at w_c). A plant whose gain varies along the range (an
// electrostatic actuator's nm per V grows with the voltage) then keeps one crossover wherever
// the loop holds it. Tips without a schedule take e unchanged (bits as without the feature).

#include <Eigen/Core>
#include <cstdint>

namespace stmarray::loop {

struct PiParams {
  double ki_V_per_s = 1.0;
  double omega_c_rad_s = 1e4;  // [paper]
  double u_min_V = -10.0;
  double u_max_V = 10.0;
  void validate() const;  // throws std::invalid_argument
};

class PiBank {
 public:
  PiBank() = default;
  PiBank(Eigen::Index n, double sample_rate_hz);
  Eigen::Index size() const noexcept { return integral_.size(); }
  void configure(Eigen::Index k, const PiParams& params);
  PiParams params(Eigen::Index k) const;
  // Bumpless start: the next step with error e0 outputs exactly u.
  void preset(Eigen::Index k, double u_V, double e0) noexcept;
  // s(u) for tip k: kSchedulePoints finite factors in (0, 1e4] over [u_lo, u_hi]; all ones
  // removes it. Throws std::invalid_argument on anything else.
  static constexpr int kSchedulePoints = 33;
  void set_schedule(Eigen::Index k, double u_lo_V, double u_hi_V, const double* factors);
  double schedule_factor(Eigen::Index k, double u_V) const noexcept;  // 1 without a schedule
  // One sample for the tips whose active[k] != 0; inactive tips keep their state and output.
  void step(const Eigen::ArrayXd& error, const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& active,
            Eigen::ArrayXd& u_V) noexcept;
  void step(const Eigen::ArrayXd& error, const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& active,
            Eigen::ArrayXd& u_V, Eigen::Index begin, Eigen::Index end) noexcept;  // tips [begin, end)
  // step() with every tip of [begin, end) active (branch-free; the same results).
  void step_all(const Eigen::ArrayXd& error, Eigen::ArrayXd& u_V, Eigen::Index begin,
                Eigen::Index end) noexcept;
  bool saturated(Eigen::Index k) const noexcept { return saturated_[k] != 0; }
  const Eigen::Array<std::uint8_t, Eigen::Dynamic, 1>& saturated_flags() const noexcept {
    return saturated_;
  }
  double integral(Eigen::Index k) const noexcept { return integral_[k]; }

 private:
  // The error each tip's update takes: err itself, or err s(u) into scaled_ when any tip has
  // a schedule.
  const double* scheduled_error(const Eigen::ArrayXd& error, const Eigen::ArrayXd& u_V,
                                Eigen::Index begin, Eigen::Index end) noexcept;

  double period_s_ = 1e-5;
  Eigen::ArrayXd ki_T_half_, kp_, u_min_, u_max_, integral_, prev_error_;
  // Schedules: row k of schedule_ (kSchedulePoints) over [sched_lo_[k], sched_hi_[k]].
  bool any_schedule_ = false;
  Eigen::ArrayXd schedule_, sched_lo_, sched_inv_step_, scaled_;
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> has_schedule_;
  Eigen::Array<std::uint8_t, Eigen::Dynamic, 1> saturated_;
};

// Integral gain for a target crossover: below w_c the loop is k_i g / s, so |L| = 1 at
// w = 2 pi f_x when k_i = 2 pi f_x / g, with g the plant's DC gain (per V) from u to the
// controlled log signal (2 kappa dz/du for both modes).
double design_ki_for_crossover(double crossover_hz, double plant_gain_per_V);

}  // namespace stmarray::loop
