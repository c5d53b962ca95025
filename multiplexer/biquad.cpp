#include "multiplexer/biquad.hpp"

#include <cmath>
#include <limits>
#include <numbers>
#include <sstream>
#include <stdexcept>
#include <string>

namespace stmarray::mux {
namespace {

constexpr double kPi = std::numbers::pi;

[[noreturn]] void fail(const std::string& what) { throw std::invalid_argument(what); }

void check_sample_rate(const char* who, double sample_rate_hz) {
  if (!(std::isfinite(sample_rate_hz) && sample_rate_hz > 0.0)) {
    std::ostringstream m;
    m << who << ": sample_rate_hz = " << sample_rate_hz << " is invalid; it must be finite and > 0";
    fail(m.str());
  }
}

// 0 < f < fs/2, the open interval where the bilinear pre-warp tan(pi f / fs) is finite and > 0.
void check_inside_nyquist(const char* who, const char* name, double f_hz, double sample_rate_hz) {
  check_sample_rate(who, sample_rate_hz);
  if (!(std::isfinite(f_hz) && f_hz > 0.0 && f_hz < 0.5 * sample_rate_hz)) {
    std::ostringstream m;
    m << who << ": " << name << " = " << f_hz << " Hz is invalid; it must lie in (0, "
      << 0.5 * sample_rate_hz << ") Hz, i.e. above 0 and below Nyquist for sample_rate_hz = "
      << sample_rate_hz;
    fail(m.str());
  }
}

// Pre-warped analog frequency of the bilinear map s = (1 - z^-1) / (1 + z^-1): an analog
// frequency K maps exactly onto the digital frequency f.
double prewarp(double f_hz, double sample_rate_hz) { return std::tan(kPi * f_hz / sample_rate_hz); }

// Bilinear image of K / (s + K).
Biquad first_order_lowpass(double k) {
  const double norm = 1.0 / (1.0 + k);
  Biquad q;
  q.b0 = k * norm;
  q.b1 = q.b0;
  q.b2 = 0.0;
  q.a1 = (k - 1.0) * norm;
  q.a2 = 0.0;
  return q;
}

// Bilinear image of K^2 / (s^2 + (K / Q) s + K^2).
Biquad second_order_lowpass(double k, double q_factor) {
  const double k2 = k * k;
  const double norm = 1.0 / (1.0 + k / q_factor + k2);
  Biquad q;
  q.b0 = k2 * norm;
  q.b1 = 2.0 * q.b0;
  q.b2 = q.b0;
  q.a1 = 2.0 * (k2 - 1.0) * norm;
  q.a2 = (1.0 - k / q_factor + k2) * norm;
  return q;
}

}  // namespace

std::complex<double> Biquad::response(double frequency_hz, double sample_rate_hz) const {
  const std::complex<double> z1 = std::polar(1.0, -2.0 * kPi * frequency_hz / sample_rate_hz);
  const std::complex<double> num = b0 + z1 * (b1 + z1 * b2);
  const std::complex<double> den = 1.0 + z1 * (a1 + z1 * a2);
  return num / den;
}

std::vector<Biquad> design_lowpass(LowpassKind kind, int order, double cutoff_hz,
                                   double sample_rate_hz) {
  if (order < 1 || order > 8) {
    std::ostringstream m;
    m << "design_lowpass: order = " << order << " is invalid; valid orders are 1..8";
    fail(m.str());
  }
  check_inside_nyquist("design_lowpass", "cutoff_hz", cutoff_hz, sample_rate_hz);
  const double k = prewarp(cutoff_hz, sample_rate_hz);
  std::vector<Biquad> sections;
  switch (kind) {
    case LowpassKind::butterworth: {
      // Poles of the order-n Butterworth prototype come in conjugate pairs with
      // 1/Q = 2 sin(pi (2i + 1) / (2n)); an odd order adds the real pole at -1.
      for (int i = 0; i < order / 2; ++i) {
        const double inv_q = 2.0 * std::sin(kPi * (2.0 * i + 1.0) / (2.0 * order));
        sections.push_back(second_order_lowpass(k, 1.0 / inv_q));
      }
      if (order % 2 == 1) sections.push_back(first_order_lowpass(k));
      break;
    }
    case LowpassKind::rc_cascade: {
      // |H1|^2 = K1^2 / (K1^2 + tan^2(pi f / fs)) exactly, so n identical sections are -3 dB
      // together at fc when each is 10 log10(2) / n dB down there.
      const double k1 = k / std::sqrt(std::pow(2.0, 1.0 / order) - 1.0);
      sections.assign(static_cast<std::size_t>(order), first_order_lowpass(k1));
      break;
    }
    default:
      fail("design_lowpass: unknown LowpassKind; valid kinds are butterworth and rc_cascade");
  }
  return sections;
}

Biquad design_highpass_first_order(double cutoff_hz, double sample_rate_hz) {
  check_inside_nyquist("design_highpass_first_order", "cutoff_hz", cutoff_hz, sample_rate_hz);
  // Bilinear image of s / (s + K).
  const double k = prewarp(cutoff_hz, sample_rate_hz);
  const double norm = 1.0 / (1.0 + k);
  Biquad q;
  q.b0 = norm;
  q.b1 = -norm;
  q.a1 = (k - 1.0) * norm;
  return q;
}

Biquad design_notch(double center_hz, double bandwidth_hz, double depth_db,
                    double sample_rate_hz) {
  check_inside_nyquist("design_notch", "center_hz", center_hz, sample_rate_hz);
  check_inside_nyquist("design_notch", "bandwidth_hz", bandwidth_hz, sample_rate_hz);
  if (std::isnan(depth_db) || depth_db <= 0.0) {
    std::ostringstream m;
    m << "design_notch: depth_db = " << depth_db
      << " is invalid; it must be > 0 (attenuation at the centre, dB) or +infinity for true zeros";
    fail(m.str());
  }
  // Unit-peak band-pass BP = (1 - A(z)) / 2 with A a second-order all-pass: peak exactly 1 at
  // w0 (cos w0 = beta) and -3 dB points exactly bandwidth apart (alpha from tan(Bw / 2)).
  const double w0 = 2.0 * kPi * center_hz / sample_rate_hz;
  const double t = std::tan(kPi * bandwidth_hz / sample_rate_hz);
  const double alpha = (1.0 - t) / (1.0 + t);
  const double beta = std::cos(w0);
  // BP = c (1 - z^-2) / (1 - beta (1 + alpha) z^-1 + alpha z^-2)
  const double c = 0.5 * (1.0 - alpha);
  const double g = std::isinf(depth_db) ? 0.0 : std::pow(10.0, -depth_db / 20.0);
  const double w = (1.0 - g) * c;
  Biquad q;
  q.a1 = -beta * (1.0 + alpha);
  q.a2 = alpha;
  q.b1 = q.a1;
  if (g == 0.0) {
    // b0 == b2 bit for bit puts the zeros exactly on the unit circle: a true null at f0.
    q.b0 = q.b2 = 0.5 * (1.0 + alpha);
  } else {
    q.b0 = 1.0 - w;
    q.b2 = alpha + w;
  }
  return q;
}

std::complex<double> cascade_response(const std::vector<Biquad>& sections, double frequency_hz,
                                      double sample_rate_hz) {
  std::complex<double> h = 1.0;
  for (const Biquad& q : sections) h *= q.response(frequency_hz, sample_rate_hz);
  return h;
}

}  // namespace stmarray::mux
