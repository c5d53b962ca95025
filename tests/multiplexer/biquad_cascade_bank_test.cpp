// Lanes of biquad cascades stepped together must equal each lane run alone, bit for bit.
#include "multiplexer/biquad_cascade_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;

// Scalar transposed DF-II, written independently of the bank.
struct Reference {
  std::vector<Biquad> q;
  std::vector<double> s1, s2;
  explicit Reference(std::vector<Biquad> sections)
      : q(std::move(sections)), s1(q.size(), 0.0), s2(q.size(), 0.0) {}
  double step(double x) {
    for (std::size_t i = 0; i < q.size(); ++i) {
      const double y = q[i].b0 * x + s1[i];
      s1[i] = q[i].b1 * x - q[i].a1 * y + s2[i];
      s2[i] = q[i].b2 * x - q[i].a2 * y;
      x = y;
    }
    return x;
  }
};

std::vector<Biquad> random_design(std::mt19937_64& rng) {
  std::uniform_int_distribution<int> kind(0, 3), order(1, 8);
  std::uniform_real_distribution<double> fc(50.0, 20e3);
  switch (kind(rng)) {
    case 0: return design_lowpass(LowpassKind::butterworth, order(rng), fc(rng), kFs);
    case 1: return design_lowpass(LowpassKind::rc_cascade, order(rng), fc(rng), kFs);
    case 2: {
      std::vector<Biquad> s;
      const int n = order(rng);
      for (int i = 0; i < n; ++i) s.push_back(design_notch(fc(rng), 100.0, 60.0, kFs));
      return s;
    }
    default: return {};  // an all-identity lane
  }
}

TEST(BiquadCascadeBank, ManyLanesEqualSingleLanesBitForBit) {
  std::mt19937_64 rng(20240611);
  constexpr int kLanes = 37, kMaxSections = 8, kSamples = 4000;
  BiquadCascadeBank bank(kLanes, kMaxSections);
  std::vector<BiquadCascadeBank> singles;
  std::vector<Reference> refs;
  std::size_t most = 0;
  for (int l = 0; l < kLanes; ++l) {
    auto s = random_design(rng);
    most = std::max(most, s.size());
    bank.set_lane(l, s);
    singles.emplace_back(1, kMaxSections);
    singles.back().set_lane(0, s);
    refs.emplace_back(s);
  }
  EXPECT_EQ(bank.active_sections(), static_cast<int>(most));
  std::normal_distribution<double> noise(0.0, 1.0);
  Eigen::ArrayXd x(kLanes), one(1);
  long long compared = 0;
  for (int n = 0; n < kSamples; ++n) {
    for (int l = 0; l < kLanes; ++l) x(l) = noise(rng) + (n > 2000 ? 3.0 : 0.0);
    const Eigen::ArrayXd in = x;
    bank.step(x);
    for (int l = 0; l < kLanes; ++l) {
      one(0) = in(l);
      singles[l].step(one);
      const double r = refs[l].step(in(l));
      ASSERT_EQ(x(l), one(0)) << "lane " << l << " sample " << n;
      ASSERT_EQ(x(l), r) << "lane " << l << " sample " << n;
      ++compared;
    }
  }
  std::printf("[measured] %lld lane-samples identical bit for bit (37 lanes, up to %zu sections)\n",
              compared, most);
}

// Sections whose coefficients are equal on every lane run with broadcast coefficients; the
// bank must notice every change of that (a lane leaving or rejoining the common design, lane 0
// itself changing) or a lane would be filtered with another lane's coefficients.
TEST(BiquadCascadeBank, SharedCoefficientTrackingFollowsEveryChange) {
  constexpr int kLanes = 40, kSamples = 300;
  const auto a = design_lowpass(LowpassKind::butterworth, 8, 300, kFs);
  const auto b = design_lowpass(LowpassKind::butterworth, 8, 2000, kFs);
  BiquadCascadeBank bank(kLanes, 4);
  std::vector<std::vector<Biquad>> design(kLanes, a);
  for (int l = 0; l < kLanes; ++l) bank.set_lane(l, a);
  std::mt19937_64 rng(5);
  std::normal_distribution<double> noise(0.0, 1.0);
  auto check = [&](const char* stage) {
    bank.reset();
    std::vector<Reference> refs;
    for (int l = 0; l < kLanes; ++l) refs.emplace_back(design[static_cast<std::size_t>(l)]);
    Eigen::ArrayXd x(kLanes);
    for (int n = 0; n < kSamples; ++n) {
      for (int l = 0; l < kLanes; ++l) x(l) = noise(rng);
      const Eigen::ArrayXd in = x;
      bank.step(x, 0, 13);  // ranges that split blocks, as threads would
      bank.step(x, 13, kLanes);
      for (int l = 0; l < kLanes; ++l)
        ASSERT_EQ(x(l), refs[static_cast<std::size_t>(l)].step(in(l))) << stage << ", lane " << l;
    }
  };
  auto set = [&](int l, const std::vector<Biquad>& d) {
    bank.set_lane(l, d);
    design[static_cast<std::size_t>(l)] = d;
  };
  check("all lanes on one design");
  set(17, b);
  check("one lane leaves it");
  set(17, a);
  check("and rejoins");
  set(0, b);
  check("lane 0 changes");
  for (int l = 1; l < kLanes; ++l) set(l, b);
  check("every lane on the new design");
  set(kLanes - 1, {});
  check("the last lane empty");
}

TEST(BiquadCascadeBank, TrailingIdentitySectionsAreSkippedAndRecomputed) {
  BiquadCascadeBank bank(3, 8);
  EXPECT_EQ(bank.active_sections(), 0);
  bank.set_lane(1, design_lowpass(LowpassKind::butterworth, 8, 300, kFs));  // 4 sections
  EXPECT_EQ(bank.active_sections(), 4);
  bank.set_lane(2, design_lowpass(LowpassKind::rc_cascade, 6, 300, kFs));
  EXPECT_EQ(bank.active_sections(), 6);
  bank.set_lane(2, {});
  EXPECT_EQ(bank.active_sections(), 4);
  EXPECT_EQ(bank.lane_sections(1).size(), 4u);
  // An untouched lane passes its input through unchanged.
  Eigen::ArrayXd x(3);
  x << 0.125, 1.0, -7.5;
  bank.step(x);
  EXPECT_EQ(x(0), 0.125);
  EXPECT_EQ(x(2), -7.5);
}

TEST(BiquadCascadeBank, SettleLaneRemovesTheStartUpTransient) {
  BiquadCascadeBank bank(2, 8);
  const auto lp = design_lowpass(LowpassKind::butterworth, 8, 300, kFs);
  const auto notch = std::vector<Biquad>{design_notch(2000, 100, 60, kFs),
                                         design_notch(4000, 100, 60, kFs)};
  bank.set_lane(0, lp);
  bank.set_lane(1, notch);
  bank.settle_lane(0, 2.5);
  bank.settle_lane(1, -1.25);
  Eigen::ArrayXd x(2);
  double worst = 0.0;
  for (int n = 0; n < 1000; ++n) {
    x << 2.5, -1.25;
    bank.step(x);
    worst = std::max({worst, std::abs(x(0) - 2.5), std::abs(x(1) + 1.25)});
  }
  std::printf("[measured] settled lanes: max |y - u| over 1000 samples = %.3g\n", worst);
  // Poles near z = 1 amplify rounding of the state by ~1 / (1 - |p|); 1e-11 is that floor.
  EXPECT_LT(worst, 1e-11);
  // Without settling the same low-pass starts at 0 and overshoots.
  bank.reset();
  x << 2.5, -1.25;
  bank.step(x);
  EXPECT_LT(std::abs(x(0)), 1e-3);
}

TEST(BiquadCascadeBank, ResetReturnsToTheFreshResponse) {
  BiquadCascadeBank a(1, 4), b(1, 4);
  const auto s = design_lowpass(LowpassKind::butterworth, 7, 1000, kFs);
  a.set_lane(0, s);
  b.set_lane(0, s);
  Eigen::ArrayXd x(1);
  for (int n = 0; n < 100; ++n) {
    x(0) = std::sin(0.1 * n);
    a.step(x);
  }
  a.reset();
  for (int n = 0; n < 100; ++n) {
    Eigen::ArrayXd xa(1), xb(1);
    xa(0) = xb(0) = std::cos(0.3 * n);
    a.step(xa);
    b.step(xb);
    ASSERT_EQ(xa(0), xb(0));
  }
}

TEST(BiquadCascadeBank, RejectsTooManySectionsAndBadLanes) {
  BiquadCascadeBank bank(2, 3);
  EXPECT_THROW(bank.set_lane(0, design_lowpass(LowpassKind::rc_cascade, 4, 300, kFs)),
               std::invalid_argument);
  EXPECT_THROW(bank.set_lane(2, {}), std::invalid_argument);
  EXPECT_THROW(bank.set_lane(-1, {}), std::invalid_argument);
  EXPECT_THROW(BiquadCascadeBank(-1, 2), std::invalid_argument);
  EXPECT_THROW(BiquadCascadeBank(2, -1), std::invalid_argument);
  EXPECT_NO_THROW(bank.set_lane(1, design_lowpass(LowpassKind::rc_cascade, 3, 300, kFs)));
}

}  // namespace
}  // namespace stmarray::mux
