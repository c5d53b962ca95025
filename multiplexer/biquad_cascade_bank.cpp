#include "multiplexer/biquad_cascade_bank.hpp"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {
namespace {

bool is_identity(const Biquad& q) {
  return q.b0 == 1.0 && q.b1 == 0.0 && q.b2 == 0.0 && q.a1 == 0.0 && q.a2 == 0.0;
}
bool same(const Biquad& p, const Biquad& q) {
  return p.b0 == q.b0 && p.b1 == q.b1 && p.b2 == q.b2 && p.a1 == q.a1 && p.a2 == q.a2;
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
  const Eigen::Index blocks = (lanes + kBlock - 1) / kBlock;
  const Eigen::Index states = blocks * max_sections * kBlock;
  s1_ = s2_ = Eigen::ArrayXd::Zero(states);
  coef_ = Eigen::ArrayXd::Zero(states * kCoefs);
  uniform_coef_ = Eigen::ArrayXd::Zero(static_cast<Eigen::Index>(max_sections) * kCoefs);
  for (Eigen::Index b = 0; b < blocks; ++b)
    for (int s = 0; s < max_sections; ++s)
      coef_.segment(((b * max_sections + s) * kCoefs + kB0) * kBlock, kBlock).setOnes();
  for (int s = 0; s < max_sections; ++s) uniform_coef_[s * kCoefs + kB0] = 1.0;
  uniform_.assign(static_cast<std::size_t>(max_sections), 1);  // all identity: uniform
  differs_.assign(static_cast<std::size_t>(lanes) * static_cast<std::size_t>(max_sections), 0);
  differ_count_.assign(static_cast<std::size_t>(max_sections), 0);
  lane_used_.assign(static_cast<std::size_t>(lanes), 0);
  used_histogram_.assign(static_cast<std::size_t>(max_sections) + 1, 0);
  used_histogram_[0] = lanes;
}

Biquad BiquadCascadeBank::section(Eigen::Index lane, int s) const noexcept {
  return {coef_[coef_index(lane, s, kB0)], coef_[coef_index(lane, s, kB1)],
          coef_[coef_index(lane, s, kB2)], coef_[coef_index(lane, s, kA1)],
          coef_[coef_index(lane, s, kA2)]};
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
  int used = 0;
  for (int s = 0; s < max_sections_; ++s) {
    const Biquad q = s < static_cast<int>(sections.size()) ? sections[s] : Biquad::identity();
    coef_[coef_index(lane, s, kB0)] = q.b0;
    coef_[coef_index(lane, s, kB1)] = q.b1;
    coef_[coef_index(lane, s, kB2)] = q.b2;
    coef_[coef_index(lane, s, kA1)] = q.a1;
    coef_[coef_index(lane, s, kA2)] = q.a2;
    s1_[state_index(lane, s)] = 0.0;
    s2_[state_index(lane, s)] = 0.0;
    if (!is_identity(q)) used = s + 1;
  }
  update_uniform(lane);
  // The bank runs the highest section any lane uses, kept as a histogram of the lanes' counts:
  // O(max_sections) per call, so configuring every lane of a large bank stays linear.
  int& old_used = lane_used_[static_cast<std::size_t>(lane)];
  --used_histogram_[static_cast<std::size_t>(old_used)];
  ++used_histogram_[static_cast<std::size_t>(used)];
  old_used = used;
  active_sections_ = max_sections_;
  while (active_sections_ > 0 && used_histogram_[static_cast<std::size_t>(active_sections_)] == 0)
    --active_sections_;
}

void BiquadCascadeBank::update_uniform(Eigen::Index lane) {
  // Per section: which lanes differ from lane 0, and how many. Setting lane 0 re-compares every
  // lane (O(lanes)); any other lane only itself (O(1)), so configuring lanes 0, 1, ..., n-1 in
  // turn is linear in n.
  const auto S = static_cast<std::size_t>(max_sections_);
  auto set_differs = [&](Eigen::Index l, int s, bool d) {
    auto& f = differs_[static_cast<std::size_t>(l) * S + static_cast<std::size_t>(s)];
    if (f == d) return;
    f = d ? 1 : 0;
    auto& count = differ_count_[static_cast<std::size_t>(s)];
    count = d ? count + 1 : count - 1;
  };
  for (int s = 0; s < max_sections_; ++s) {
    const Biquad ref = section(0, s);
    if (lane == 0) {
      for (Eigen::Index l = 1; l < lanes_; ++l) set_differs(l, s, !same(section(l, s), ref));
    } else {
      set_differs(lane, s, !same(section(lane, s), ref));
    }
    const bool u = differ_count_[static_cast<std::size_t>(s)] == 0;
    uniform_[static_cast<std::size_t>(s)] = u ? 1 : 0;
    if (u) {
      uniform_coef_[s * kCoefs + kB0] = ref.b0;
      uniform_coef_[s * kCoefs + kB1] = ref.b1;
      uniform_coef_[s * kCoefs + kB2] = ref.b2;
      uniform_coef_[s * kCoefs + kA1] = ref.a1;
      uniform_coef_[s * kCoefs + kA2] = ref.a2;
    }
  }
}

std::vector<Biquad> BiquadCascadeBank::lane_sections(Eigen::Index lane) const {
  std::vector<Biquad> out;
  for (int s = 0; s < active_sections_; ++s) out.push_back(section(lane, s));
  return out;
}

void BiquadCascadeBank::reset() noexcept {
  s1_.setZero();
  s2_.setZero();
}

void BiquadCascadeBank::settle_lane(Eigen::Index lane, double constant_input) noexcept {
  if (lane < 0 || lane >= lanes_) return;
  double x = constant_input;
  for (int s = 0; s < max_sections_; ++s) {
    const Biquad q = section(lane, s);
    const double den = 1.0 + q.a1 + q.a2;
    // A pole at z = 1 has no steady state for a constant input; leave that section at rest.
    const double y = den != 0.0 ? (q.b0 + q.b1 + q.b2) / den * x : 0.0;
    // Fixed point of the transposed DF-II update with x and y constant.
    const double s2 = q.b2 * x - q.a2 * y;
    s2_[state_index(lane, s)] = s2;
    s1_[state_index(lane, s)] = q.b1 * x - q.a1 * y + s2;
    x = y;
  }
}

void BiquadCascadeBank::step(Eigen::ArrayXd& inout) noexcept { step(inout, 0, lanes_); }

namespace {
// The widest register of doubles the build targets, as a GCC/Clang vector: loads and stores are
// whole-register moves, so the compiler neither sends the cascade's running x through the stack
// (which Eigen's fixed-size arrays did, with a store-forwarding stall at every call) nor lowers a
// vector wider than its registers piece by piece (an 8-double vector on AVX2 made this stage 7x
// slower than on AVX-512). A block of kBlock lanes is kBlock / kWidth such registers.
#if defined(__AVX512F__)
constexpr Eigen::Index kWidth = 8;
#elif defined(__AVX__)
constexpr Eigen::Index kWidth = 4;
#else
constexpr Eigen::Index kWidth = 2;
#endif
static_assert(BiquadCascadeBank::kBlock % kWidth == 0, "a block is whole registers");
using Lanes = double __attribute__((vector_size(8 * kWidth)));
inline Lanes load(const double* p) noexcept {
  Lanes v;
  __builtin_memcpy(&v, p, sizeof v);
  return v;
}
inline void store(double* p, Lanes v) noexcept { __builtin_memcpy(p, &v, sizeof v); }
}  // namespace

template <int G>
void BiquadCascadeBank::step_blocks(double* io, Eigen::Index block) noexcept {
  // G consecutive blocks' whole cascades in registers, x kept there between sections; G
  // independent chains hide the per-section latency (y feeds the next section). Element-wise
  // the arithmetic is exactly step_lanes' (same operations in the same order, no contraction
  // into FMA), so a lane gives the same bits here as in a scalar remainder.
  constexpr Eigen::Index W = kBlock;
  constexpr int P = static_cast<int>(W / kWidth);  // registers per block
  const Eigen::Index stride = static_cast<Eigen::Index>(max_sections_) * W;  // between blocks
  // Register r = g * P + j holds lanes [j kWidth, (j + 1) kWidth) of block g.
  auto at = [&](int r) { return (r / P) * stride + (r % P) * kWidth; };
  Lanes x[G * P];
  for (int r = 0; r < G * P; ++r) x[r] = load(io + (block + r / P) * W + (r % P) * kWidth);
  double* s1 = s1_.data() + block * stride;
  double* s2 = s2_.data() + block * stride;
  const double* c = coef_.data() + block * stride * kCoefs;
  const std::uint8_t* uniform = uniform_.data();
  const double* uc = uniform_coef_.data();
  const int active = active_sections_;
  for (int s = 0; s < active; ++s, s1 += W, s2 += W, c += kCoefs * W, uc += kCoefs) {
    if (uniform[s]) {
      const double b0 = uc[kB0], b1 = uc[kB1], b2 = uc[kB2], a1 = uc[kA1], a2 = uc[kA2];
      for (int r = 0; r < G * P; ++r) {
        double* p1 = s1 + at(r);
        double* p2 = s2 + at(r);
        const Lanes y = b0 * x[r] + load(p1);
        store(p1, b1 * x[r] - a1 * y + load(p2));
        store(p2, b2 * x[r] - a2 * y);
        x[r] = y;
      }
    } else {
      for (int r = 0; r < G * P; ++r) {
        double* p1 = s1 + at(r);
        double* p2 = s2 + at(r);
        const double* cg = c + (r / P) * stride * kCoefs + (r % P) * kWidth;
        const Lanes y = load(cg + kB0 * W) * x[r] + load(p1);
        store(p1, load(cg + kB1 * W) * x[r] - load(cg + kA1 * W) * y + load(p2));
        store(p2, load(cg + kB2 * W) * x[r] - load(cg + kA2 * W) * y);
        x[r] = y;
      }
    }
  }
  for (int r = 0; r < G * P; ++r) store(io + (block + r / P) * W + (r % P) * kWidth, x[r]);
}

void BiquadCascadeBank::step_lanes(double* io, Eigen::Index begin, Eigen::Index end) noexcept {
  for (Eigen::Index l = begin; l < end; ++l) {
    double x = io[l];
    for (int s = 0; s < active_sections_; ++s) {
      const Eigen::Index i = state_index(l, s);
      double b0, b1, b2, a1, a2;
      if (uniform_[static_cast<std::size_t>(s)]) {
        const double* u = uniform_coef_.data() + s * kCoefs;
        b0 = u[kB0], b1 = u[kB1], b2 = u[kB2], a1 = u[kA1], a2 = u[kA2];
      } else {
        b0 = coef_[coef_index(l, s, kB0)], b1 = coef_[coef_index(l, s, kB1)];
        b2 = coef_[coef_index(l, s, kB2)], a1 = coef_[coef_index(l, s, kA1)];
        a2 = coef_[coef_index(l, s, kA2)];
      }
      const double y = b0 * x + s1_[i];
      s1_[i] = b1 * x - a1 * y + s2_[i];
      s2_[i] = b2 * x - a2 * y;
      x = y;
    }
    io[l] = x;
  }
}

void BiquadCascadeBank::step(Eigen::ArrayXd& inout, Eigen::Index begin, Eigen::Index end) noexcept {
  if (begin >= end || active_sections_ == 0) return;
  double* io = inout.data();
  const Eigen::Index first_full = (begin + kBlock - 1) / kBlock * kBlock;
  const Eigen::Index last_full = end / kBlock * kBlock;
  if (first_full >= last_full) {
    step_lanes(io, begin, end);
    return;
  }
  step_lanes(io, begin, first_full);
  Eigen::Index b = first_full / kBlock;
  const Eigen::Index b_end = last_full / kBlock;
  for (; b + 4 <= b_end; b += 4) step_blocks<4>(io, b);
  for (; b < b_end; ++b) step_blocks<1>(io, b);
  step_lanes(io, last_full, end);
}

}  // namespace stmarray::mux
