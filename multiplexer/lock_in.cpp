#include "multiplexer/lock_in.hpp"

#include <cmath>

namespace stmarray::mux {
namespace {

// Validates before the members that depend on valid parameters are built.
const LockInParams& validated(const LockInParams& p, double fs) {
  p.validate(fs);
  return p;
}

}  // namespace

LockIn::LockIn(double sample_rate_hz, const LockInParams& params)
    : fs_(sample_rate_hz),
      osc_(1, sample_rate_hz),
      bank_(1, sample_rate_hz, validated(params, sample_rate_hz)) {
  osc_.set_frequency(0, params.frequency_hz);
}

void LockIn::reset() noexcept {
  osc_.reset();
  bank_.reset();
}

LockInOutput LockIn::process(const Eigen::ArrayXd& input) {
  const Eigen::Index n = input.size();
  LockInOutput out;
  out.x.resize(n);
  out.y.resize(n);
  out.amplitude.resize(n);
  out.phase_rad.resize(n);
  Eigen::ArrayXd sample(1);
  for (Eigen::Index i = 0; i < n; ++i) {
    sample(0) = input(i);
    bank_.step(sample, osc_.sin(), osc_.cos());
    osc_.step();
    const double x = bank_.x()(0), y = bank_.y()(0);
    out.x(i) = x;
    out.y(i) = y;
    out.amplitude(i) = 2.0 * std::sqrt(x * x + y * y);
    out.phase_rad(i) = std::atan2(y, x);
  }
  return out;
}

}  // namespace stmarray::mux
