#pragma once
// The exponential junction under gap modulation delta(t) = delta0 + a sin(wt), x = 2 kappa a:
//
//   i(t) = i0 [I0(x) - 2 I1(x) sin(wt) - 2 I2(x) cos(2wt) ...]
//
// so the first harmonic over the DC current is y = 2 I1(x) / I0(x), rising monotonically from 0
// (y ~ x for small x) towards 2. The engine uses it both ways: to predict the raw lock-in
// amplitude for a DC set-point, and to recover 2 kappa (hence the barrier height) from a
// measured first harmonic and DC current without the small-modulation approximation.

namespace stmarray::engine {

// y = 2 I1(x) / I0(x) for x >= 0.
double bessel_ratio(double x);
// The x with bessel_ratio(x) = y (safeguarded Newton, |error| < 1e-14); NaN unless 0 < y < 2.
double invert_bessel_ratio(double y);

}  // namespace stmarray::engine
