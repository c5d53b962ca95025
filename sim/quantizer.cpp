#include "sim/quantizer.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::sim {

void Quantizer::validate() const {
  if (bits < 1 || bits > 52)
    throw std::invalid_argument(
        "Quantizer: bits must be in 1..52 (codes must be exact in a "
        "double), got " +
        std::to_string(bits));
  if (!(range_V > 0.0) || !std::isfinite(range_V))
    throw std::invalid_argument(
        "Quantizer: range_V must be finite and > 0 (the converter spans "
        "+-range_V), got " +
        std::to_string(range_V));
}

double Quantizer::lsb_V() const noexcept { return 2.0 * range_V / std::ldexp(1.0, bits); }

double Quantizer::quantize(double v) const noexcept {
  if (std::isnan(v)) return 0.0;
  // Two's-complement codes -2^(bits-1) .. 2^(bits-1) - 1; clip in code space so that inf and
  // huge inputs never reach a double-to-integer conversion.
  const double half_codes = std::ldexp(1.0, bits - 1);
  double code = std::floor(v / lsb_V() + 0.5);  // mid-tread, ties round up
  if (code < -half_codes) code = -half_codes;
  if (code > half_codes - 1.0) code = half_codes - 1.0;
  return code * lsb_V();
}

bool Quantizer::saturates(double v) const noexcept {
  return v <= -range_V || v >= range_V - lsb_V();  // NaN: false
}

}  // namespace stmarray::sim
