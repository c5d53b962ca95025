#include "core/engine/bessel_ratio.hpp"

#include <cmath>
#include <limits>

namespace stmarray::engine {

double bessel_ratio(double x) { return 2.0 * std::cyl_bessel_i(1.0, x) / std::cyl_bessel_i(0.0, x); }

double invert_bessel_ratio(double y) {
  if (!(y > 0.0) || !(y < 2.0)) return std::numeric_limits<double>::quiet_NaN();
  double lo = 0.0, hi = 50.0, x = y;  // y ~ x for small x
  for (int it = 0; it < 60; ++it) {
    const double i0 = std::cyl_bessel_i(0.0, x), i1 = std::cyl_bessel_i(1.0, x);
    const double f = 2.0 * i1 / i0 - y;
    if (std::abs(f) < 1e-14) break;
    if (f > 0) hi = x; else lo = x;
    // d/dx (2 I1/I0) = 2 (I1' I0 - I1 I1) / I0^2 with I1' = I0 - I1/x
    const double d1 = x > 1e-12 ? i0 - i1 / x : 0.5;
    const double df = 2.0 * (d1 * i0 - i1 * i1) / (i0 * i0);
    double next = df > 0 ? x - f / df : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    x = next;
  }
  return x;
}

}  // namespace stmarray::engine
