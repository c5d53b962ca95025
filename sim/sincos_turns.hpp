#pragma once
// sin and cos of an angle given in turns (1 turn = 2 pi rad), for the surface's hot path.
//
//   q = round(4 t),  r = t - q/4 in [-1/8, 1/8],  x = 2 pi r  (|x| <= pi/4)
//   sin x, cos x by Taylor polynomials to x^9 / x^10   (error < 2e-9 on |x| <= pi/4)
//   (sin, cos)(2 pi t) = (sin, cos)(x) rotated by q quarter turns
//
// Why not std::sin: the surface is evaluated per tip per engine sample (10^8 calls per simulated
// second at 1024 tips), the phase of a lattice cosine is naturally a number of periods (turns),
// and a fixed polynomial gives bit-identical fields on every libm. Reducing in turns keeps the
// phase exact far from the origin (at 10^5 nm the lattice phase is still resolved to ~1e-11
// periods). Accuracy 2e-9 of the amplitude is far below anything the simulator resolves.

#include <cstdint>

#include "sim/fast_floor.hpp"
#include "sim/units.hpp"

namespace stmarray::sim {

struct SinCos {
  double sin = 0.0;
  double cos = 1.0;
};

inline SinCos sincos_turns(double turns) noexcept {
  const std::int64_t qi = floor_to_int64(4.0 * turns + 0.5);
  const double x = kTwoPi * (turns - 0.25 * static_cast<double>(qi));
  const double x2 = x * x;
  // Degree 9 / 10 Taylor polynomials: truncation < 2e-9 (sin), < 1.2e-10 (cos) at pi/4, i.e.
  // < 1e-19 m on a corrugation of tens of pm, at half the latency of full double precision.
  const double s =
      x * (1.0 + x2 * (-1.0 / 6 + x2 * (1.0 / 120 + x2 * (-1.0 / 5040 + x2 * (1.0 / 362880)))));
  const double c =
      1.0 + x2 * (-0.5 +
                  x2 * (1.0 / 24 + x2 * (-1.0 / 720 + x2 * (1.0 / 40320 + x2 * (-1.0 / 3628800)))));
  // Rotate by q quarter turns: (s, c), (c, -s), (-s, -c), (-c, s) for q mod 4 = 0..3, written
  // with selects instead of a switch, because for random points the quadrant is random and a
  // jump table mispredicts. Two's complement & keeps the residues right for q < 0.
  const bool swap = (qi & 1) != 0;
  const double sin_sign = (qi & 2) != 0 ? -1.0 : 1.0;
  const double cos_sign = ((qi + 1) & 2) != 0 ? -1.0 : 1.0;
  return {sin_sign * (swap ? c : s), cos_sign * (swap ? s : c)};
}

}  // namespace stmarray::sim
