// Calls the engine refuses leave it as it was.
//
// Retuning (set_modulation, set_lock_in, apply_frequency_plan) restarts a tip's lock-in and its
// channel's notches. It must never happen under a loop that reads them: a tip in constant di/dz
// whose lock-in restarts sees its signal vanish and is driven into the surface. Setting what is
// already set must change nothing at all.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "sim/surface.hpp"
#include "tests/benchmarks/naive/paired_engines.hpp"

namespace stmarray::engine {
namespace {

using naive::PairedEngines;
using naive::PairedSetup;

// `n` tips in closed-loop constant di/dz on a corrugated surface (tips_per_channel 1 or more).
PairedEngines tracking(Eigen::Index n, Eigen::Index tips_per_channel) {
  PairedSetup s;
  s.n_tips = n;
  s.tips_per_channel = tips_per_channel;
  s.seed = 77;
  PairedEngines p = naive::make_paired(
      s, std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{}));
  naive::engage_open_loop(p);
  p.optimised->run(2000);
  naive::close_loops(p);
  p.optimised->run(3000);
  return p;
}

Eigen::Index tracking_count(const ArrayEngine& e) {
  Eigen::Index n = 0;
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) n += e.loops().mode(k) == loop::ZMode::constant_didz;
  return n;
}

std::string message_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::logic_error& e) {
    return e.what();
  }
  return "";
}

TEST(Retune, SettingThePresentToneOnATrackingTipChangesNothing) {
  PairedEngines a = tracking(4, 4), b = tracking(4, 4);
  ASSERT_EQ(tracking_count(*a.optimised), 4);
  for (Eigen::Index k = 0; k < 4; ++k) {
    a.optimised->set_modulation(k, a.optimised->modulation_frequency_hz(k));
    a.optimised->set_modulation(k, a.optimised->modulation_frequency_hz(k),
                                a.optimised->modulation_amplitude_V(k));
    a.optimised->set_lock_in(k, a.optimised->lock_ins().params(k));
  }
  a.optimised->run(20000);
  b.optimised->run(20000);
  EXPECT_EQ(tracking_count(*a.optimised), 4);
  for (Eigen::Index k = 0; k < 4; ++k) {
    EXPECT_EQ(a.optimised->loops().u_V()[k], b.optimised->loops().u_V()[k]) << "tip " << k;
    EXPECT_EQ(a.bank->gap_nm()[k], b.bank->gap_nm()[k]) << "tip " << k;
  }
}

TEST(Retune, ChangingTheToneOfATrackingTipIsRefusedAndChangesNothing) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  ASSERT_EQ(tracking_count(e), 4);
  const double f0 = e.modulation_frequency_hz(2);
  const std::string m = message_of([&] { e.set_modulation(2, f0 + 50.0); });
  EXPECT_NE(m.find("tip 2"), std::string::npos) << m;
  EXPECT_NE(m.find("withdraw or hold"), std::string::npos) << m;
  EXPECT_EQ(e.modulation_frequency_hz(2), f0);
  mux::LockInParams lp = e.lock_ins().params(1);
  lp.lpf_cutoff_hz *= 0.9;
  EXPECT_NE(message_of([&] { e.set_lock_in(1, lp); }), "");
  e.run(20000);
  EXPECT_EQ(tracking_count(e), 4);  // nothing was restarted under the loops

  // A held tip may be retuned; its channel mates in di/dz keep tracking.
  e.hold(2, true);
  EXPECT_NO_THROW(e.set_modulation(2, f0 + 50.0));
  EXPECT_EQ(e.modulation_frequency_hz(2), f0 + 50.0);
  e.run(5000);
  EXPECT_EQ(e.loops().mode(2), loop::ZMode::hold);
  for (Eigen::Index k : {0, 1, 3}) EXPECT_EQ(e.loops().mode(k), loop::ZMode::constant_didz) << k;
}

TEST(Retune, AChannelMateInConstantCurrentBlocksARetuneOfAWithdrawnTip) {
  PairedEngines p = tracking(2, 1);  // dedicated: channel mates do not exist
  PairedEngines q = tracking(4, 4);
  ArrayEngine& e = *q.optimised;
  // Tip 1 goes from di/dz to constant current once its mates are withdrawn and fully retracted.
  for (Eigen::Index k : {0, 2, 3}) e.withdraw(k);
  e.run(5000);
  e.engage_constant_current(1, 0.5e-9);
  const std::string m = message_of([&] { e.set_modulation(0, e.modulation_frequency_hz(0) + 30.0); });
  EXPECT_NE(m.find("tip 1, on the same current channel"), std::string::npos) << m;
  // On a dedicated channel a withdrawn tip retunes freely while its neighbour tracks.
  p.optimised->withdraw(0);
  EXPECT_NO_THROW(p.optimised->set_modulation(0, p.optimised->modulation_frequency_hz(0) + 30.0));
  p.optimised->run(10000);
  EXPECT_EQ(p.optimised->loops().mode(1), loop::ZMode::constant_didz);
}

TEST(Retune, AFrequencyPlanIsRefusedWhileAnyTipIsEngagedAndAppliedOnceAllAreWithdrawn) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  mux::FrequencyPlanRequest r = e.frequency_plan_request();
  r.band_lo_hz = 5000.0;
  r.band_hi_hz = 12000.0;
  const mux::FrequencyPlan plan = mux::plan_frequencies(r);
  e.withdraw(0);
  e.withdraw(1);
  e.run(50000);  // a shared channel's soft withdraw: back at full retraction
  const double f3 = e.modulation_frequency_hz(3);
  const std::string m = message_of([&] { e.apply_frequency_plan(plan); });
  EXPECT_NE(m.find("tip 2"), std::string::npos) << m;  // the first engaged tip
  EXPECT_EQ(e.modulation_frequency_hz(3), f3);         // nothing applied
  e.run(10000);
  EXPECT_EQ(e.loops().mode(2), loop::ZMode::constant_didz);
  EXPECT_EQ(e.loops().mode(3), loop::ZMode::constant_didz);
  e.withdraw(2);
  e.withdraw(3);
  // On their way out the tones still sound near the surface: not yet.
  const std::string w = message_of([&] { e.apply_frequency_plan(plan); });
  EXPECT_NE(w.find("tip 2: cannot take a new tone from a frequency plan while its tone sounds"), std::string::npos) << w;
  EXPECT_EQ(e.modulation_frequency_hz(3), f3);
  e.run(50000);
  EXPECT_NO_THROW(e.apply_frequency_plan(plan));
  for (Eigen::Index k = 0; k < 4; ++k)
    EXPECT_EQ(e.modulation_frequency_hz(k), plan.frequencies_hz[static_cast<std::size_t>(k)]);
}

TEST(Retune, ANewAmplitudeAloneRestartsNothingAndANaNAmplitudeIsRefused) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  const double f = e.modulation_frequency_hz(1), a = e.modulation_amplitude_V(1);
  // The gap over 0.05 s (the instantaneous one swings by the modulation).
  const auto mean_gap = [&] {
    TraceRecorder rec(4, 1);
    RunControl ctl;
    ctl.decimation = 5000;
    ctl.observer = &rec;
    e.run(5000, ctl);
    return rec.gap_nm.at(1);
  };
  e.run(5000);
  const double gap = mean_gap(), sp = e.loops().didz_setpoint_A(1);
  EXPECT_NO_THROW(e.set_modulation(1, f, 0.5 * a));  // tracking in di/dz: the set-point follows
  EXPECT_EQ(e.modulation_amplitude_V(1), 0.5 * a);
  EXPECT_NEAR(e.loops().didz_setpoint_A(1) / sp, 0.48, 0.01);  // I1(x/2) / I1(x), x ~ 0.8
  EXPECT_THROW(e.set_modulation(1, f, std::nan("")), std::invalid_argument);
  // Off would leave the loop (and its channel mates) blind.
  EXPECT_THROW(e.set_modulation(1, f, 0.0), std::logic_error);
  EXPECT_EQ(e.modulation_amplitude_V(1), 0.5 * a);
  e.run(20000);
  EXPECT_EQ(tracking_count(e), 4);
  // The tip kept its gap (with the set-point left as it was it would move ~50 pm closer).
  EXPECT_NEAR(mean_gap(), gap, 0.003);
}

TEST(Refusals, ARefusedApproachLeavesTheBiasAsItWas) {
  PairedEngines p = tracking(2, 1);
  ArrayEngine& e = *p.optimised;
  e.withdraw(0);
  const double bias = p.bank->bias_V(0);
  loop::ApproachParams bad;
  bad.detect_fraction = 5.0;  // out of range
  EXPECT_THROW(e.begin_approach(0, 0.5e-9, bias + 1.0, bad), std::invalid_argument);
  EXPECT_EQ(p.bank->bias_V(0), bias);
  EXPECT_EQ(e.loops().mode(0), loop::ZMode::withdrawn);
}

TEST(Refusals, ATipWhoseToneAChannelMateAlsoUsesIsNotEngaged) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  for (Eigen::Index k = 0; k < 4; ++k) e.withdraw(k);
  e.run(200);
  // Tone 1 onto tip 0's (while configuring, transient collisions are allowed) ...
  ASSERT_NO_THROW(e.set_modulation(1, e.modulation_frequency_hz(0)));
  // ... but nothing may engage tip 1, nor tip 0, while they collide.
  const std::string m = message_of([&] { e.begin_approach(1, 0.5e-9, -2.5); });
  EXPECT_NE(m.find("tip 1: a tone at 2000 Hz is tip 0's tone too"), std::string::npos) << m;
  EXPECT_EQ(e.loops().mode(1), loop::ZMode::withdrawn);
  EXPECT_NE(message_of([&] { e.begin_approach(0, 0.5e-9, -2.5); }), "");
  EXPECT_NE(message_of([&] { e.begin_switch_over(0); }), "");
  // 30 Hz apart is still inside a 300 Hz LPF's passband; 700 Hz is well outside.
  e.set_modulation(1, 2030.0);
  EXPECT_NE(message_of([&] { e.begin_approach(1, 0.5e-9, -2.5); }), "");
  e.set_modulation(1, 2700.0);
  EXPECT_NO_THROW(e.begin_approach(1, 0.5e-9, -2.5));
}

}  // namespace
}  // namespace stmarray::engine

namespace stmarray::engine {
namespace {

// One run at a time: a second run, from another thread or from the run's own callback, is
// refused; so are setters from another thread while samples advance. The run's own callbacks
// may reconfigure tips (between samples).
TEST(RunGuard, ASecondRunAndSettersFromAnotherThreadAreRefusedCallbacksMayReconfigure) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  std::string nested;
  bool withdrew_in_callback = false;
  RunControl c;
  c.progress = [&](double) {
    if (nested.empty()) nested = message_of([&] { e.run(10); });
    if (!withdrew_in_callback) {
      e.withdraw(3);  // between samples: allowed
      withdrew_in_callback = true;
    }
  };
  const std::int64_t t0 = e.sample();
  const RunResult r = e.run(2000, c);
  EXPECT_EQ(r.samples, 2000);
  EXPECT_EQ(e.sample() - t0, 2000);  // the refused nested run stepped nothing
  EXPECT_NE(nested.find("a run is already in progress"), std::string::npos) << nested;
  EXPECT_TRUE(withdrew_in_callback);
  EXPECT_EQ(e.loops().mode(3), loop::ZMode::withdrawn);
  EXPECT_FALSE(e.running());
  EXPECT_FALSE(e.busy_elsewhere());

  // From another thread, while the run steps.
  std::atomic<bool> cancel{false};
  RunControl long_run;
  long_run.cancel = &cancel;
  std::thread runner([&] { e.run(100'000'000, long_run); });
  while (!e.running()) std::this_thread::yield();
  const double bias = e.bank().bias_V(0);
  const std::string run_msg = message_of([&] { e.run(10); });
  const std::string withdraw_msg = message_of([&] { e.withdraw(0); });
  const std::string retune_msg = message_of([&] { e.set_modulation(0, 7777.0); });
  const std::string bias_msg = message_of([&] { e.bank().set_bias_V(0, -1.0); });
  cancel = true;
  runner.join();
  EXPECT_NE(run_msg.find("already in progress"), std::string::npos) << run_msg;
  EXPECT_NE(withdraw_msg.find("ArrayEngine::withdraw: a run is stepping this engine"), std::string::npos)
      << withdraw_msg;
  EXPECT_NE(retune_msg.find("set_modulation"), std::string::npos) << retune_msg;
  EXPECT_NE(bias_msg.find("stepping this tip bank"), std::string::npos) << bias_msg;
  EXPECT_EQ(e.loops().mode(0), loop::ZMode::constant_didz);
  EXPECT_EQ(e.bank().bias_V(0), bias);
  EXPECT_NE(e.modulation_frequency_hz(0), 7777.0);
  // After the run everything is allowed again.
  EXPECT_NO_THROW(e.withdraw(0));
}

// Constant current reads a shared channel's whole DC current: while a tip is in it no mate may
// start tunnelling, and it engages only from a tunnelling tip whose mates are fully retracted.
TEST(Refusals, ConstantCurrentOnASharedChannelKeepsItsMatesAway) {
  PairedEngines p = tracking(2, 2);
  ArrayEngine& e = *p.optimised;
  e.withdraw(0);  // soft withdraw: 30 ms on its way out
  const std::string early = message_of([&] { e.engage_constant_current(1, 0.5e-9); });
  EXPECT_NE(early.find("still retracting (tip 0)"), std::string::npos) << early;
  e.run(5000);
  ASSERT_NO_THROW(e.engage_constant_current(1, 0.5e-9));
  const double bias = e.bank().bias_V(0);
  const std::string approach = message_of([&] { e.begin_approach(0, 0.5e-9, -1.0); });
  EXPECT_NE(approach.find("tip 1, on the same current channel, is constant_current"), std::string::npos)
      << approach;
  EXPECT_NE(message_of([&] { e.hold_at(0, 0.0, true); }), "");
  EXPECT_EQ(e.loops().mode(0), loop::ZMode::withdrawn);
  EXPECT_EQ(e.bank().bias_V(0), bias);
  e.run(2000);
  EXPECT_EQ(e.loops().mode(1), loop::ZMode::constant_current);

  // A withdrawn tip has no current to hold: constant current would drive it in unwatched.
  PairedEngines d = tracking(2, 1);
  d.optimised->withdraw(0);
  d.optimised->run(5000);
  const std::string m = message_of([&] { d.optimised->engage_constant_current(0, 0.5e-9); });
  EXPECT_NE(m.find("approach it first"), std::string::npos) << m;
  EXPECT_EQ(d.optimised->loops().mode(0), loop::ZMode::withdrawn);
}

// A multi-tip approach checks every tip and the bias before it starts any.
TEST(Refusals, AMultiTipApproachIsAllOrNothing) {
  PairedEngines p = tracking(4, 4);
  ArrayEngine& e = *p.optimised;
  for (Eigen::Index k = 0; k < 4; ++k) e.withdraw(k);
  e.run(5000);
  ASSERT_NO_THROW(e.set_modulation(2, e.modulation_frequency_hz(1)));  // tips 1 and 2 collide
  std::vector<double> bias;
  for (Eigen::Index k = 0; k < 4; ++k) bias.push_back(e.bank().bias_V(k));
  const std::vector<loop::ApproachParams> one{loop::ApproachParams{}};
  EXPECT_THROW(e.begin_approach(std::vector<Eigen::Index>{0, 1}, 0.5e-9, -1.0, one), std::invalid_argument);
  EXPECT_THROW(e.begin_approach(std::vector<Eigen::Index>{0, 0}, 0.5e-9, -1.0, one), std::invalid_argument);
  EXPECT_THROW(e.begin_approach(std::vector<Eigen::Index>{0, 3}, 0.5e-9, -25.0, one), std::invalid_argument);
  EXPECT_THROW(e.begin_approach(std::vector<Eigen::Index>{0, 3}, 0.5e-9, -1.0,
                                std::vector<loop::ApproachParams>(3)),
               std::invalid_argument);
  for (Eigen::Index k = 0; k < 4; ++k) {
    EXPECT_EQ(e.loops().mode(k), loop::ZMode::withdrawn) << k;
    EXPECT_EQ(e.bank().bias_V(k), bias[static_cast<std::size_t>(k)]) << k;
  }
  ASSERT_NO_THROW(e.begin_approach(std::vector<Eigen::Index>{0, 3}, 0.5e-9, -1.0, one));
  EXPECT_EQ(e.loops().mode(0), loop::ZMode::approaching);
  EXPECT_EQ(e.loops().mode(3), loop::ZMode::approaching);
  EXPECT_EQ(e.bank().bias_V(3), -1.0);
}

}  // namespace
}  // namespace stmarray::engine
