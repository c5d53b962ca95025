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

bool Quantizer::saturates(double v) const noexcept {
  return v <= -range_V || v >= range_V - lsb_V();  // NaN: false
}

}  // namespace stmarray::sim
