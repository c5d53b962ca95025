#pragma once
// DAC / ADC quantisation: bits over +-range_V, mid-tread rounding to the LSB 2*range/2^bits,
// clipping at the rails. saturated() tells whether the last value hit a rail.

namespace stmarray::sim {

struct Quantizer {
  int bits = 20;
  double range_V = 10.0;

  void validate() const;  // throws std::invalid_argument
  double lsb_V() const noexcept;
  double quantize(double v) const noexcept;  // never NaN: NaN maps to 0
  bool saturates(double v) const noexcept;   // |v| at or beyond the rail
};

}  // namespace stmarray::sim
