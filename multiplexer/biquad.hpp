#pragma once
// Second-order IIR sections and the filter designs the multiplexer uses.
//
//   H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)
//
// z^-1 is one sample period T = 1 / sample_rate_hz; frequencies are in Hz; the sections are
// linear, so signal units pass through. Run in transposed direct form II. A first-order
// section is a biquad with b2 = a2 = 0.
// Designs (bilinear transform with pre-warping at the defining frequency):
//   design_lowpass(butterworth, n, fc): order-n Butterworth, -3 dB at fc
//   design_lowpass(rc_cascade, n, fc):  n identical first-order sections placed so that the
//                                       whole cascade is -3 dB at fc (lock-in style)
//   design_highpass_first_order(fc):    AC coupling
//   design_notch(f0, bandwidth_hz, depth_db): H = 1 - (1 - 10^(-depth/20)) * BP(f0, bw), BP a
//                                       unit-peak band-pass; depth_db = inf gives true zeros
//                                       (b0 == b2 exactly); BP's -3 dB points are exactly
//                                       bandwidth_hz apart; H(DC) = H(Nyquist) = 1
// Butterworth: order n gives floor(n/2) biquads (1/Q = 2 sin(pi (2i+1) / 2n)) plus one
// first-order section when n is odd; |H|^2 = 1 / (1 + (tan(pi f/fs) / tan(pi fc/fs))^(2n)).
// rc_cascade: n first-order sections, each -3.01/n dB at fc.

#include <complex>
#include <vector>

namespace stmarray::mux {

struct Biquad {
  double b0 = 1.0, b1 = 0.0, b2 = 0.0, a1 = 0.0, a2 = 0.0;
  std::complex<double> response(double frequency_hz, double sample_rate_hz) const;
  static Biquad identity() { return {}; }
};

enum class LowpassKind { butterworth, rc_cascade };

// All designs validate and throw std::invalid_argument naming the bad value and the valid
// range (order 1..8, 0 < fc < fs/2, 0 < bandwidth < fs/2, depth_db > 0 or +inf, fs > 0).
std::vector<Biquad> design_lowpass(LowpassKind kind, int order, double cutoff_hz,
                                   double sample_rate_hz);
Biquad design_highpass_first_order(double cutoff_hz, double sample_rate_hz);
Biquad design_notch(double center_hz, double bandwidth_hz, double depth_db, double sample_rate_hz);

std::complex<double> cascade_response(const std::vector<Biquad>& sections, double frequency_hz,
                                      double sample_rate_hz);

}  // namespace stmarray::mux
