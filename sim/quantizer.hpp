#pragma once

#include <cmath>
// DAC / ADC quantisation: bits over +-range_V, mid-tread rounding to the LSB 2*range/2^bits,
// clipping at the rails.
//
//   q(v) = lsb * clamp(floor(v / lsb + 1/2), -2^(bits-1), 2^(bits-1) - 1),  lsb = 2 range / 2^bits
//
// Two's-complement codes, so the rails are -range_V and +range_V - lsb (20 bits on +-10 V:
// lsb = 19.07 uV). NaN maps to 0, +-inf to the rails. saturates(v) tells whether v lies at or
// beyond a rail. Stateless; no sample period.

namespace stmarray::sim {

struct Quantizer {
  int bits = 20;
  double range_V = 10.0;

  void validate() const;  // throws std::invalid_argument: bits in 1..52, range_V > 0
  double lsb_V() const noexcept { return 2.0 * range_V / std::ldexp(1.0, bits); }
  // Never NaN: NaN maps to 0. Two's-complement codes -2^(bits-1) .. 2^(bits-1) - 1, clipped in
  // code space so that inf and huge inputs never reach a double-to-integer conversion. Inline:
  // it runs per tip and per channel every sample.
  double quantize(double v) const noexcept {
    if (v != v) return 0.0;
    const double lsb = lsb_V();
    const double half_codes = std::ldexp(1.0, bits - 1);
    double code = std::floor(v / lsb + 0.5);  // mid-tread, ties round up
    code = code < -half_codes ? -half_codes : code;
    code = code > half_codes - 1.0 ? half_codes - 1.0 : code;
    return code * lsb;
  }
  bool saturates(double v) const noexcept;   // |v| at or beyond the rail
};

}  // namespace stmarray::sim
