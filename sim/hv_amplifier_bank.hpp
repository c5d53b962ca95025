#pragma once
// High-voltage amplifier, one per tip: gain G_h with a first-order pole f_h.
//
//   continuous:  tau * dv/dt = G_h * u - v,  tau = 1 / (2 pi f_h)
//   discrete (exact for u held over the sample, ZOH):  v[n+1] = a v[n] + (1 - a) G_h u[n],
//   a = exp(-T / tau),  T = 1 / sample_rate_hz
//
// in: u (DAC output, V) per tip;  out: v (actuator drive, V) per tip. step(u[n]) leaves v[n+1]
// in output_V(), so response() = b / (e^{jwT} - a) includes that one-sample delay; its DC
// value is G_h. Defaults: 13.5 [paper], 20 kHz pole [model]. Any pole > 0 is exact (no
// stability limit); gain may be any finite value (negative for an inverting amplifier).

#include <Eigen/Core>
#include <complex>
#include <vector>

namespace stmarray::sim {

struct HvAmplifierParams {
  double gain = 13.5;     // [paper]
  double pole_hz = 20e3;  // [model]
  void validate() const;
};

class HvAmplifierBank {
 public:
  HvAmplifierBank(Eigen::Index n_tips, double sample_rate_hz);
  void configure(Eigen::Index tip, const HvAmplifierParams& params);
  const HvAmplifierParams& params(Eigen::Index tip) const;
  void reset(const Eigen::ArrayXd& u_V);  // to the steady state of a constant input
  void step(const Eigen::ArrayXd& u_V) noexcept;
  void step(const Eigen::ArrayXd& u_V, Eigen::Index begin, Eigen::Index end) noexcept;  // tips [begin, end)
  const Eigen::ArrayXd& output_V() const noexcept { return v_; }
  std::complex<double> response(Eigen::Index tip, double frequency_hz) const;  // V/V, ZOH-exact

 private:
  double sample_rate_hz_;
  std::vector<HvAmplifierParams> params_;
  Eigen::ArrayXd a_, b_, v_;
};

}  // namespace stmarray::sim
