#include <algorithm>
#include "multiplexer/biquad_cascade_bank.hpp"

#include <sstream>
#include <stdexcept>

namespace stmarray::mux {
namespace {

bool is_identity(double b0, double b1, double b2, double a1, double a2) {
  return b0 == 1.0 && b1 == 0.0 && b2 == 0.0 && a1 == 0.0 && a2 == 0.0;
}

}  // namespace

BiquadCascadeBank::BiquadCascadeBank(Eigen::Index lanes, int max_sections)
    : lanes_(lanes), max_sections_(max_sections) {
  if (lanes < 0) {
    std::ostringstream m;
    m << "BiquadCascadeBank: lanes = " << lanes << " is invalid; it must be >= 0";
    throw std::invalid_argument(m.str());
  }
  if (max_sections < 0) {
    std::ostringstream m;
    m << "BiquadCascadeBank: max_sections = " << max_sections << " is invalid; it must be >= 0";
    throw std::invalid_argument(m.str());
  }
  const auto n = static_cast<std::size_t>(max_sections);
  b0_.assign(n, Eigen::ArrayXd::Ones(lanes));
  for (auto* v : {&b1_, &b2_, &a1_, &a2_, &s1_, &s2_}) v->assign(n, Eigen::ArrayXd::Zero(lanes));
  uniform_.assign(n, 1);  // all identity: uniform
  lane_used_.assign(static_cast<std::size_t>(lanes), 0);
}

void BiquadCascadeBank::set_lane(Eigen::Index lane, const std::vector<Biquad>& sections) {
  if (lane < 0 || lane >= lanes_) {
    std::ostringstream m;
    m << "BiquadCascadeBank::set_lane: lane = " << lane << " is out of range [0, " << lanes_ << ")";
    throw std::invalid_argument(m.str());
  }
  if (sections.size() > static_cast<std::size_t>(max_sections_)) {
    std::ostringstream m;
    m << "BiquadCascadeBank::set_lane: " << sections.size()
      << " sections given but this bank holds at most max_sections = " << max_sections_
      << " per lane";
    throw std::invalid_argument(m.str());
  }
  for (int s = 0; s < max_sections_; ++s) {
    const Biquad q = s < static_cast<int>(sections.size()) ? sections[s] : Biquad::identity();
    b0_[s](lane) = q.b0;
    b1_[s](lane) = q.b1;
    b2_[s](lane) = q.b2;
    a1_[s](lane) = q.a1;
    a2_[s](lane) = q.a2;
    s1_[s](lane) = 0.0;
    s2_[s](lane) = 0.0;
  }
  // Highest non-identity section of this lane; the bank runs the maximum over lanes. O(lanes)
  // integer work per call (configuring every lane stays cheap at thousands of lanes).
  int used = 0;
  for (int s = max_sections_ - 1; s >= 0; --s) {
    if (!is_identity(b0_[s](lane), b1_[s](lane), b2_[s](lane), a1_[s](lane), a2_[s](lane))) {
      used = s + 1;
      break;
    }
  }
  update_uniform(lane);
  if (lane_used_.size() != static_cast<std::size_t>(lanes_)) lane_used_.assign(lanes_, 0);
  lane_used_[static_cast<std::size_t>(lane)] = used;
  active_sections_ = 0;
  for (int u : lane_used_) active_sections_ = std::max(active_sections_, u);
}

std::vector<Biquad> BiquadCascadeBank::lane_sections(Eigen::Index lane) const {
  std::vector<Biquad> out;
  for (int s = 0; s < active_sections_; ++s) {
    out.push_back({b0_[s](lane), b1_[s](lane), b2_[s](lane), a1_[s](lane), a2_[s](lane)});
  }
  return out;
}

void BiquadCascadeBank::reset() noexcept {
  for (int s = 0; s < max_sections_; ++s) {
    s1_[s].setZero();
    s2_[s].setZero();
  }
}

void BiquadCascadeBank::settle_lane(Eigen::Index lane, double constant_input) noexcept {
  if (lane < 0 || lane >= lanes_) return;
  double x = constant_input;
  for (int s = 0; s < max_sections_; ++s) {
    const double b0 = b0_[s](lane), b1 = b1_[s](lane), b2 = b2_[s](lane);
    const double a1 = a1_[s](lane), a2 = a2_[s](lane);
    const double den = 1.0 + a1 + a2;
    // A pole at z = 1 has no steady state for a constant input; leave that section at rest.
    const double y = den != 0.0 ? (b0 + b1 + b2) / den * x : 0.0;
    // Fixed point of the transposed DF-II update with x and y constant.
    s2_[s](lane) = b2 * x - a2 * y;
    s1_[s](lane) = b1 * x - a1 * y + s2_[s](lane);
    x = y;
  }
}

void BiquadCascadeBank::step(Eigen::ArrayXd& inout) noexcept { step(inout, 0, lanes_); }

void BiquadCascadeBank::update_uniform(Eigen::Index lane) {
  if (uniform_.size() != static_cast<std::size_t>(max_sections_)) uniform_.assign(max_sections_, 1);
  auto same = [&](int s, Eigen::Index l) {
    return b0_[s](l) == b0_[s](0) && b1_[s](l) == b1_[s](0) && b2_[s](l) == b2_[s](0) &&
           a1_[s](l) == a1_[s](0) && a2_[s](l) == a2_[s](0);
  };
  for (int s = 0; s < max_sections_; ++s) {
    if (lane != 0 && uniform_[s] && !same(s, lane)) {
      uniform_[s] = 0;
    } else if (lane == 0 || !uniform_[s]) {
      bool all = true;
      for (Eigen::Index l = 1; l < lanes_ && all; ++l) all = same(s, l);
      uniform_[s] = all ? 1 : 0;
    }
  }
}

void BiquadCascadeBank::step(Eigen::ArrayXd& inout, Eigen::Index begin, Eigen::Index end) noexcept {
  const Eigen::Index n = end;
  double* __restrict io = inout.data();
  for (int s = 0; s < active_sections_; ++s) {
    if (uniform_[s]) {
      // Every lane has the same coefficients (one LPF design for all tips, one tone set on
      // every channel): broadcast them and stream only the states.
      const double b0 = b0_[s](0), b1 = b1_[s](0), b2 = b2_[s](0), a1 = a1_[s](0), a2 = a2_[s](0);
      double* __restrict s1 = s1_[s].data();
      double* __restrict s2 = s2_[s].data();
      for (Eigen::Index l = begin; l < n; ++l) {
        const double x = io[l];
        const double y = b0 * x + s1[l];
        s1[l] = b1 * x - a1 * y + s2[l];
        s2[l] = b2 * x - a2 * y;
        io[l] = y;
      }
      continue;
    }
    const double* __restrict b0 = b0_[s].data();
    const double* __restrict b1 = b1_[s].data();
    const double* __restrict b2 = b2_[s].data();
    const double* __restrict a1 = a1_[s].data();
    const double* __restrict a2 = a2_[s].data();
    double* __restrict s1 = s1_[s].data();
    double* __restrict s2 = s2_[s].data();
    for (Eigen::Index l = begin; l < n; ++l) {
      const double x = io[l];
      const double y = b0[l] * x + s1[l];
      s1[l] = b1[l] * x - a1[l] * y + s2[l];
      s2[l] = b2[l] * x - a2[l] * y;
      io[l] = y;
    }
  }
}

}  // namespace stmarray::mux
