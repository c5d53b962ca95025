#pragma once
// Helpers shared by the sim tests: steady-state sine response of a stepped bank, and the exact
// alias sum that relates a ZOH-discretised system to its continuous model.

#include <complex>
#include <functional>

#include "sim/units.hpp"

namespace stmarray::sim::test {

// ZOH(jw) = (1 - e^{-jwT}) / (jwT): the DAC's hold, including its half-sample delay.
inline std::complex<double> zoh(double w, double T) {
  if (w == 0.0) return 1.0;
  const std::complex<double> jwT(0.0, w * T);
  return (1.0 - std::exp(-jwT)) / jwT;
}

// Exact identity for a strictly proper H_c under ZOH input, sampled output:
//   H_d(e^{jwT}) = sum_k H_c(j(w + k ws)) ZOH(j(w + k ws)),  ws = 2 pi / T
inline std::complex<double> alias_sum(const std::function<std::complex<double>(double)>& Hc_of_w,
                                      double w, double T, int terms) {
  const double ws = kTwoPi / T;
  std::complex<double> sum = Hc_of_w(w) * zoh(w, T);
  for (int k = terms; k >= 1; --k) {  // smallest terms first
    sum += Hc_of_w(w + k * ws) * zoh(w + k * ws, T);
    sum += Hc_of_w(w - k * ws) * zoh(w - k * ws, T);
  }
  return sum;
}

// Complex amplitude Y / U of y for input u[n] = cos(w n T), measured over n_measure samples
// (an integer number of periods) after n_settle samples. step(u) must advance one sample;
// output() returns y[n] before the step with u[n], so the ratio includes the model's delay.
template <class Step, class Output>
std::complex<double> measure_sine(Step step, Output output, double frequency_hz, double fs,
                                  int n_settle, int n_measure, double amplitude = 1.0,
                                  double offset_out = 0.0) {
  const double w = kTwoPi * frequency_hz / fs;
  std::complex<double> acc = 0.0;
  for (int n = 0; n < n_settle + n_measure; ++n) {
    if (n >= n_settle) acc += (output() - offset_out) * std::polar(1.0, -w * n);
    step(amplitude * std::cos(w * n));
  }
  return 2.0 * acc / static_cast<double>(n_measure) / amplitude;
}

}  // namespace stmarray::sim::test
