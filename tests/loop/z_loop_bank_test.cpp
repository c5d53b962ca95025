#include "core/loop/z_loop_bank.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace stmarray::loop {
namespace {

constexpr double kFs = 1e5;

// A static toy plant: gap = base - s*u, ln i = ln(i_ref) - 2k (gap - gap_ref); di/dz tracks i.
struct ToyPlant {
  double base_nm = 1200.0, s_nm_per_V = 47.0, two_kappa = 14.5, gap_ref = 0.9;
  double ln_i_ref = std::log(0.5e-9), ln_ratio = std::log(0.33);
  double gap(double u) const { return base_nm - s_nm_per_V * u; }
  double ln_i(double u) const { return ln_i_ref - two_kappa * (gap(u) - gap_ref); }
};

struct Harness {
  ZLoopBank loops{1, kFs, -10.0, 10.0};
  ToyPlant plant;
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Zero(1), ln_a = Eigen::ArrayXd::Zero(1), u = Eigen::ArrayXd::Zero(1),
                 coarse = Eigen::ArrayXd::Zero(1);
  MaskArray sat = MaskArray::Zero(1), fault = MaskArray::Zero(1), mod = MaskArray::Zero(1);
  double min_gap = 1e9;
  int coarse_moves = 0;
  void run(int samples, double extra_ln = 0.0) {
    for (int i = 0; i < samples; ++i) {
      const double uu = loops.u_V()[0];
      ln_i[0] = std::min(plant.ln_i(uu) + extra_ln, 0.0);
      ln_a[0] = ln_i[0] + plant.ln_ratio + (mod[0] ? 0.0 : -20.0);
      min_gap = std::min(min_gap, plant.gap(uu));
      loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
      if (coarse[0] != 0.0) {
        plant.base_nm -= coarse[0];
        ++coarse_moves;
      }
    }
  }
};

TEST(ZLoopBank, ApproachTakesCoarseStepsThenEngagesConstantCurrent) {
  Harness h;
  ApproachParams p;
  p.setpoint_A = 0.5e-9;
  p.speed_V_per_s = 8.0;
  p.coarse_step_nm = 300.0;
  h.loops.set_gains(0, LoopGains{2.0, 0.5, 1e4});
  h.loops.begin_approach(0, p);
  EXPECT_EQ(h.loops.mode(0), ZMode::approaching);
  h.run(30 * 100000);
  ASSERT_EQ(h.loops.mode(0), ZMode::constant_current) << to_string(h.loops.status(0));
  // Full extension (+470 nm) leaves gaps of 730, 430, 130 nm after 0, 1, 2 coarse steps of
  // 300 nm; the third step brings the surface within reach.
  EXPECT_EQ(h.loops.coarse_steps_taken(0), 3);
  EXPECT_EQ(h.coarse_moves, 3);
  EXPECT_NEAR(h.ln_i[0], std::log(0.5e-9), 1e-3);
  EXPECT_GT(h.min_gap, 0.5);  // detection at 0.25 x set-point stops the ramp in time
  EXPECT_EQ(h.loops.status(0), TipStatus::tracking);
}

TEST(ZLoopBank, ApproachFailsCleanlyWhenTheSurfaceIsOutOfReach) {
  Harness h;
  h.plant.base_nm = 1e5;
  ApproachParams p;
  p.speed_V_per_s = 200.0;
  p.coarse_step_nm = 300.0;
  p.max_coarse_steps = 2;
  h.loops.begin_approach(0, p);
  h.run(200000);
  EXPECT_EQ(h.loops.mode(0), ZMode::withdrawn);
  EXPECT_EQ(h.loops.status(0), TipStatus::fault);
  EXPECT_EQ(h.loops.last_event(0), LoopEvent::approach_failed);
  EXPECT_EQ(h.coarse_moves, 2);
  EXPECT_DOUBLE_EQ(h.u[0], -10.0);
}

// From 500 nm away at 8 V/s with 300 nm coarse steps: tunnelling within 5 s.
void approach_to_constant_current(Harness& h) {
  h.plant.base_nm = 500.0;
  ApproachParams p;
  p.speed_V_per_s = 8.0;
  p.coarse_step_nm = 300.0;
  h.loops.begin_approach(0, p);
  h.run(5 * 100000);
}

TEST(ZLoopBank, SwitchOverTakesTheMeanLnAmplitudeAndSwapsWithoutABump) {
  Harness h;
  approach_to_constant_current(h);
  ASSERT_EQ(h.loops.mode(0), ZMode::constant_current);
  const double u_before = h.u[0];
  SwitchOverParams sp;
  sp.settle_s = 0.1;
  sp.average_s = 0.05;
  h.loops.begin_switch_over(0, sp);
  h.run(14999);
  EXPECT_EQ(h.loops.mode(0), ZMode::switching_over);
  EXPECT_EQ(h.mod[0], 1);
  h.run(2);
  ASSERT_EQ(h.loops.mode(0), ZMode::constant_didz);
  EXPECT_EQ(h.loops.last_event(0), LoopEvent::switch_over_done);
  EXPECT_NEAR(std::log(h.loops.didz_setpoint_A(0)), std::log(0.5e-9) + h.plant.ln_ratio, 1e-6);
  h.run(20000);
  EXPECT_NEAR(h.u[0], u_before, 1e-6);  // no bump: the plant sits at the same gap
}

TEST(ZLoopBank, ADidzSetPointGlidesAlongItsPathOneValuePerSampleThenStays) {
  Harness h;
  approach_to_constant_current(h);
  ASSERT_EQ(h.loops.mode(0), ZMode::constant_current);
  EXPECT_THROW(h.loops.glide_didz_setpoint(0, {std::log(1e-10)}), std::logic_error);  // not in di/dz
  SwitchOverParams sp;
  sp.settle_s = 0.01;
  sp.average_s = 0.01;
  h.loops.begin_switch_over(0, sp);
  h.run(3000);
  ASSERT_EQ(h.loops.mode(0), ZMode::constant_didz);
  const double ln0 = std::log(h.loops.didz_setpoint_A(0));
  std::vector<double> path;
  for (int i = 0; i < 50; ++i) path.push_back(ln0 + 0.002 * (i + 1));
  EXPECT_THROW(h.loops.glide_didz_setpoint(0, {}), std::invalid_argument);
  EXPECT_THROW(h.loops.glide_didz_setpoint(0, {ln0, NAN}), std::invalid_argument);
  h.loops.glide_didz_setpoint(0, path);
  EXPECT_TRUE(h.loops.gliding(0));
  EXPECT_DOUBLE_EQ(std::log(h.loops.didz_setpoint_A(0)), path.back());  // where it goes
  for (int i = 0; i < 50; ++i) {
    h.run(1);
    // The error the loop acted on this sample: the path's value against the reading.
    EXPECT_NEAR(h.loops.error()[0], path[static_cast<std::size_t>(i)] - h.ln_a[0], 1e-12) << i;
  }
  EXPECT_FALSE(h.loops.gliding(0));
  h.run(1);
  EXPECT_NEAR(h.loops.error()[0], path.back() - h.ln_a[0], 1e-12);  // it stays at the end
  // Setting the set-point ends a glide; so does leaving constant di/dz (at its destination).
  h.loops.glide_didz_setpoint(0, path);
  h.loops.set_didz_setpoint_A(0, std::exp(ln0));
  EXPECT_FALSE(h.loops.gliding(0));
  h.run(1);
  EXPECT_NEAR(h.loops.error()[0], ln0 - h.ln_a[0], 1e-12);
  h.loops.glide_didz_setpoint(0, path);
  h.run(3);
  h.loops.hold(0);
  h.run(1);
  EXPECT_FALSE(h.loops.gliding(0));
  EXPECT_DOUBLE_EQ(std::log(h.loops.didz_setpoint_A(0)), path.back());
}

TEST(ZLoopBank, SwitchOverRefusedOutsideConstantCurrent) {
  ZLoopBank loops(1, kFs, -10, 10);
  EXPECT_THROW(loops.begin_switch_over(0, SwitchOverParams{}), std::logic_error);
}

TEST(ZLoopBank, CrashWithdrawsOnlyTheCrashedTip) {
  ZLoopBank loops(2, kFs, -10, 10);
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Constant(2, std::log(0.5e-9)), ln_a = ln_i, u(2), c(2);
  MaskArray sat = MaskArray::Zero(2), fault = MaskArray::Zero(2), mod(2);
  for (int k = 0; k < 2; ++k) loops.engage_constant_current(k, ln_i[k]);
  loops.step(ln_i, ln_a, sat, fault, u, mod, c);
  ln_i[1] += 5.0;  // 150x the set-point
  for (int i = 0; i < 3; ++i) loops.step(ln_i, ln_a, sat, fault, u, mod, c);
  EXPECT_EQ(loops.mode(0), ZMode::constant_current);
  EXPECT_EQ(loops.mode(1), ZMode::withdrawn);
  EXPECT_EQ(loops.status(1), TipStatus::tip_crash);
  EXPECT_DOUBLE_EQ(u[1], -10.0);
  // A bank fault (pull-in) is a pull-in status.
  fault[0] = 1;
  loops.step(ln_i, ln_a, sat, fault, u, mod, c);
  EXPECT_EQ(loops.status(0), TipStatus::pull_in);
  EXPECT_EQ(loops.last_event(0), LoopEvent::pull_in_withdrawn);
}

TEST(ZLoopBank, SaturatedChannelIsACrashInConstantCurrent) {
  ZLoopBank loops(1, kFs, -10, 10);
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Constant(1, std::log(0.5e-9)), ln_a = ln_i, u(1), c(1);
  MaskArray sat = MaskArray::Ones(1), fault = MaskArray::Zero(1), mod(1);
  loops.engage_constant_current(0, ln_i[0]);
  for (int i = 0; i < 3; ++i) loops.step(ln_i, ln_a, sat, fault, u, mod, c);
  EXPECT_EQ(loops.status(0), TipStatus::tip_crash);
}

// The steady constant-di/dz path (every tip of a range in di/dz, nothing happening) gives the
// same bits as the general step: bank A runs 8 di/dz tips alone (steady path whenever no trip is
// due); bank B runs the same 8 plus a ninth tip on hold, so its range always takes the general
// step. Inputs drive the PI into both limits, a blinding saturation streak and a crash.
TEST(ZLoopBank, SteadyDidzPathMatchesTheGeneralStepBitForBit) {
  constexpr int kTips = 8;
  ZLoopBank a(kTips, kFs, -10, 10), b(kTips + 1, kFs, -10, 10);
  Eigen::ArrayXd ln_i_a = Eigen::ArrayXd::Constant(kTips, std::log(0.5e-9));
  Eigen::ArrayXd ln_i_b = Eigen::ArrayXd::Constant(kTips + 1, std::log(0.5e-9));
  Eigen::ArrayXd ln_a_a = ln_i_a, ln_a_b = ln_i_b;
  Eigen::ArrayXd ua(kTips), ub(kTips + 1), ca(kTips), cb(kTips + 1);
  MaskArray sat_a = MaskArray::Zero(kTips), sat_b = MaskArray::Zero(kTips + 1);
  MaskArray fa = MaskArray::Zero(kTips), fb = MaskArray::Zero(kTips + 1), ma(kTips), mb(kTips + 1);
  for (int k = 0; k < kTips; ++k) {
    const LoopGains g{2.0, 40.0 + 10.0 * k, 1e4};
    a.set_gains(k, g);
    b.set_gains(k, g);
    a.set_didz_setpoint_A(k, 0.165e-9);
    b.set_didz_setpoint_A(k, 0.165e-9);
    a.engage_didz(k, std::log(0.165e-9));
    b.engage_didz(k, std::log(0.165e-9));
  }
  b.hold_at(kTips, 0.0, true);
  int steps_compared = 0, saturated_samples = 0;
  for (int n = 0; n < 60000; ++n) {
    for (int k = 0; k < kTips; ++k) {
      // Slow sweeps of +-2 in ln around the set-point drive the integrators to both limits.
      const double v = std::log(0.165e-9) + 2.0 * std::sin(2e-4 * n * (k + 1)) +
                       (n > 30000 && n < 30004 && k == 3 ? 8.0 : 0.0);  // crash on tip 3
      ln_a_a[k] = ln_a_b[k] = v;
      sat_a[k] = sat_b[k] = (n > 20000 && n < 20000 + 60 && k == 5) ? 1 : 0;  // blinding on tip 5
    }
    a.step(ln_i_a, ln_a_a, sat_a, fa, ua, ma, ca);
    b.step(ln_i_b, ln_a_b, sat_b, fb, ub, mb, cb);
    for (int k = 0; k < kTips; ++k) {
      ASSERT_EQ(ua[k], ub[k]) << "tip " << k << " sample " << n;
      ASSERT_EQ(ma[k], mb[k]) << "tip " << k << " sample " << n;
      ASSERT_EQ(a.mode(k), b.mode(k)) << "tip " << k << " sample " << n;
      ASSERT_EQ(a.status(k), b.status(k)) << "tip " << k << " sample " << n;
      saturated_samples += a.status(k) == TipStatus::saturated ? 1 : 0;
    }
    ++steps_compared;
  }
  EXPECT_EQ(steps_compared, 60000);
  EXPECT_GT(saturated_samples, 1000);  // the clamped branch of the PI was exercised
  EXPECT_EQ(a.status(3), TipStatus::tip_crash);
  EXPECT_EQ(a.status(5), TipStatus::tip_crash);  // blinded by its own channel's saturation streak
  EXPECT_EQ(a.last_event(5), LoopEvent::blinded_withdrawn);
  EXPECT_EQ(a.mode(0), ZMode::constant_didz);
}

// A clipped channel blinds the lock-ins of every tip on it: a tip alone on its channel caused it
// (a crash); a tip sharing the channel may only be a bystander of a mate's crash.
TEST(ZLoopBank, ABlindedTipOnASharedChannelIsNotReportedAsCrashed) {
  ZLoopBank loops(2, kFs, -10, 10);
  loops.set_shares_channel(0, true);
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Constant(2, std::log(0.5e-9)), ln_a = ln_i;
  Eigen::ArrayXd u(2), coarse(2);
  MaskArray sat = MaskArray::Ones(2), fault = MaskArray::Zero(2), mod(2);
  for (int k = 0; k < 2; ++k) {
    loops.set_didz_setpoint_A(k, 0.5e-9);
    loops.engage_didz(k, std::log(0.5e-9));
  }
  for (int n = 0; n < 60; ++n) loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  EXPECT_EQ(loops.mode(0), ZMode::withdrawn);
  EXPECT_EQ(loops.mode(1), ZMode::withdrawn);
  EXPECT_EQ(loops.status(0), TipStatus::channel_blinded);
  EXPECT_EQ(loops.status(1), TipStatus::tip_crash);
  EXPECT_EQ(loops.last_event(0), LoopEvent::blinded_withdrawn);
  EXPECT_EQ(loops.last_event(1), LoopEvent::blinded_withdrawn);
  EXPECT_STREQ(to_string(TipStatus::channel_blinded), "channel_blinded");
  loops.withdraw(0);  // a later withdraw keeps the reason
  EXPECT_EQ(loops.status(0), TipStatus::channel_blinded);
}

// With set_retraction a trip steps back by fast_V and then ramps to u_min at the given rate (so
// mechanically coupled neighbours are not thrown off); an operator withdraw ramps from where
// the tip is. Without it both jump to u_min at once.
TEST(ZLoopBank, RateLimitedRetractionStepsThenRamps) {
  ZLoopBank loops(3, kFs, -10, 10);
  loops.set_retraction(0, 0.5, 100.0);  // 0.5 V at once, then 100 V/s = 1 mV per sample
  loops.set_retraction(1, 0.5, 100.0);
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Constant(3, std::log(0.5e-9)), ln_a = ln_i;
  Eigen::ArrayXd u(3), coarse(3);
  MaskArray sat = MaskArray::Zero(3), fault = MaskArray::Zero(3), mod(3);
  for (int k = 0; k < 3; ++k) loops.hold_at(k, 2.0, false);
  for (int k = 0; k < 3; ++k) loops.engage_didz(k, std::log(0.5e-9));
  loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  const double u0 = u[0];
  ASSERT_NEAR(u0, 2.0, 0.01);
  // Tips 0 and 2 crash (di/dz far over the set-point for the crash samples); tip 1 is withdrawn.
  ln_a[0] = ln_a[2] = std::log(0.5e-9) + 10.0;
  loops.withdraw(1);
  int n = 0;
  while (loops.mode(0) != ZMode::withdrawn && n < 100) {
    loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
    ++n;
  }
  ASSERT_EQ(loops.mode(0), ZMode::withdrawn);
  EXPECT_EQ(loops.status(0), TipStatus::tip_crash);
  EXPECT_NEAR(u[0], u0 - 0.5, 0.02);  // the fast step (plus at most a few PI samples)
  EXPECT_EQ(u[2], -10.0);              // no retraction set: at once
  const double after_trip = u[0];
  for (int i = 0; i < 1000; ++i) loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  EXPECT_NEAR(u[0], after_trip - 1.0, 1e-9);  // 1000 samples x 1 mV
  EXPECT_GT(u[1], -10.0);
  EXPECT_LT(u[1], u0 - 0.9);
  for (int i = 0; i < 20000; ++i) loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  EXPECT_EQ(u[0], -10.0);
  EXPECT_EQ(u[1], -10.0);
  EXPECT_THROW(loops.set_retraction(0, -1.0, 1.0), std::invalid_argument);
}

// An approach of a held tip starts its sweep from full retraction, except where retraction is
// rate-limited (coupled actuators): there it sweeps on from where it is held, with no jump.
TEST(ZLoopBank, ACoupledHeldTipApproachesFromWhereItIsHeld) {
  ZLoopBank loops(2, kFs, -10, 10);
  loops.set_retraction(0, 0.5, 100.0);
  Eigen::ArrayXd ln_i = Eigen::ArrayXd::Constant(2, std::log(1e-13)), ln_a = ln_i;  // no current
  Eigen::ArrayXd u(2), coarse(2);
  MaskArray sat = MaskArray::Zero(2), fault = MaskArray::Zero(2), mod(2);
  for (int k = 0; k < 2; ++k) loops.hold_at(k, 3.0, false);
  loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  ApproachParams p;
  p.setpoint_A = 0.5e-9;
  p.speed_V_per_s = 10.0;  // 0.1 mV per sample
  p.coarse_step_nm = 500.0;
  for (int k = 0; k < 2; ++k) loops.begin_approach(k, p);
  loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  EXPECT_NEAR(u[0], 3.0 + 1e-4, 1e-9);    // coupled: on from the held 3 V
  EXPECT_NEAR(u[1], -10.0 + 1e-4, 1e-9);  // uncoupled: from full retraction, as before
  // And it still detects: current appears and tip 0 engages where it is.
  ln_i[0] = std::log(0.5e-9);
  loops.step(ln_i, ln_a, sat, fault, u, mod, coarse);
  EXPECT_EQ(loops.mode(0), ZMode::constant_current);
  EXPECT_NEAR(u[0], 3.0, 0.01);
}

TEST(ZLoopBank, ValidatesSettings) {
  ZLoopBank loops(1, kFs, -10, 10);
  EXPECT_THROW(loops.set_cc_setpoint_A(0, -1e-9), std::invalid_argument);
  EXPECT_THROW(loops.set_didz_setpoint_A(0, 0.0), std::invalid_argument);
  EXPECT_THROW(loops.set_gains(0, LoopGains{0.0, 1.0, 1e4}), std::invalid_argument);
  ApproachParams bad;
  bad.speed_V_per_s = 1.0;
  bad.coarse_step_nm = 10.0;
  bad.detect_fraction = 2.0;
  EXPECT_THROW(loops.begin_approach(0, bad), std::invalid_argument);
  EXPECT_THROW(loops.set_cc_setpoint_A(5, 1e-9), std::out_of_range);
  EXPECT_THROW(ZLoopBank(1, kFs, 1.0, -1.0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::loop
