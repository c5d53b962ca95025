// The array: independence of tips, thread-count invariance, frequency-division multiplexing on
// a shared preamp (rejection measured against the planner's guarantee), per-tip detection.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "sim/surface.hpp"
#include "sim/units.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray {
namespace {

struct ArrayRig {
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<engine::ArrayEngine> eng;
};

ArrayRig make(tips::SimulatedTipBankConfig cfg, int threads = 1, double modulation_nm = 0.0) {
  ArrayRig r;
  auto surface = std::make_shared<sim::CorrugatedSurface>(sim::CorrugatedSurface::Params{});
  r.bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
  engine::EngineConfig ec;
  ec.modulation_amplitude_nm = modulation_nm;  // 0: the lock-in's amplitude in volts
  ec.threads = threads;
  ec.min_tips_per_thread = ec.min_tips_per_thread_sample_by_sample = 16;
  r.eng = std::make_unique<engine::ArrayEngine>(r.bank, ec);
  return r;
}

engine::TraceRecorder run_recorded(engine::ArrayEngine& e, double seconds, std::int64_t decimation = 100) {
  engine::TraceRecorder rec(e.n_tips(), 0);
  engine::RunControl ctl;
  ctl.observer = &rec;
  ctl.decimation = decimation;
  e.run_seconds(seconds, ctl);
  return rec;
}

// Approach every tip, run a fixed time, switch over, run a fixed time (fixed durations keep
// different-sized arrays on the same time grid).
void approach_and_switch(engine::ArrayEngine& e) {
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) e.begin_approach(k, 0.5e-9, -2.5);
  e.run_seconds(0.8);
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) {
    ASSERT_EQ(e.loops().mode(k), loop::ZMode::constant_current) << "tip " << k;
    e.begin_switch_over(k);
  }
  e.run_seconds(0.7);
  for (Eigen::Index k = 0; k < e.n_tips(); ++k) ASSERT_EQ(e.loops().mode(k), loop::ZMode::constant_didz);
}

TEST(ArrayEngine, DedicatedTipsBehaveExactlyLikeSingleTipRuns) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 4;
  cfg.seed = 5;
  cfg.initial_gap_nm = 20.0;
  ArrayRig big = make(cfg);
  approach_and_switch(*big.eng);
  const engine::TraceRecorder all = run_recorded(*big.eng, 0.1);
  double worst = 0.0;
  for (int k = 0; k < 4; ++k) {
    tips::SimulatedTipBankConfig one = cfg;
    one.n_tips = 1;
    one.first_tip_id = k;
    ArrayRig single = make(one);
    approach_and_switch(*single.eng);
    const engine::TraceRecorder r = run_recorded(*single.eng, 0.1);
    ASSERT_EQ(r.n_blocks(), all.n_blocks());
    for (std::int64_t b = 0; b < r.n_blocks(); ++b) {
      worst = std::max(worst, std::abs(r.topography_nm[b] - all.topography_nm[b * 4 + k]));
      worst = std::max(worst, std::abs(r.didz_raw_A[b] - all.didz_raw_A[b * 4 + k]) * 1e9);
      worst = std::max(worst, std::abs(r.current_A[b] - all.current_A[b * 4 + k]) * 1e9);
    }
  }
  std::printf("dedicated N=4 vs 4 single-tip runs: worst difference %.3g (nm / nA)\n", worst);
  EXPECT_LE(worst, 1e-12);
}

TEST(ArrayEngine, OneAndTwoThreadsGiveIdenticalResultsWithCrosstalkOn) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 64;
  cfg.seed = 9;
  cfg.topology = mux::ChannelTopology::shared(64, 4);
  cfg.initial_gap_nm = 8.0;
  cfg.crosstalk.mechanical_coupling = 1e-3;
  cfg.crosstalk.self_capacitance_F = 2e-15;
  cfg.crosstalk.neighbour_capacitance_F = 1e-15;
  std::vector<engine::TraceRecorder> recs;
  for (int threads : {1, 2}) {
    ArrayRig r = make(cfg, threads);
    mux::FrequencyPlanRequest req = r.eng->frequency_plan_request();
    r.eng->apply_frequency_plan(mux::plan_frequencies(req));
    EXPECT_EQ(r.eng->effective_threads(), threads);
    for (Eigen::Index k = 0; k < 64; ++k) r.eng->begin_approach(k, 0.5e-9, -2.5);
    recs.push_back(run_recorded(*r.eng, 0.5));
  }
  ASSERT_EQ(recs[0].n_blocks(), recs[1].n_blocks());
  std::size_t differing = 0;
  for (std::size_t i = 0; i < recs[0].topography_nm.size(); ++i) {
    differing += recs[0].topography_nm[i] != recs[1].topography_nm[i];
    differing += recs[0].didz_raw_A[i] != recs[1].didz_raw_A[i];
    differing += recs[0].gap_nm[i] != recs[1].gap_nm[i];
  }
  EXPECT_EQ(differing, 0u);
  // And the run did something: tips found the surface by their own tones.
  int engaged = 0;
  for (std::size_t k = 0; k < 64; ++k) engaged += recs[0].mode[recs[0].mode.size() - 64 + k] == 4;
  if (engaged != 64) {
    for (std::size_t k = 0; k < 64; ++k)
      std::printf("tip %zu mode %d status %d\n", k, recs[0].mode[recs[0].mode.size() - 64 + k],
                  recs[0].status[recs[0].status.size() - 64 + k]);
  }
  EXPECT_EQ(engaged, 64);
}

// 16 tips on ONE preamp, noise off, loops held at tunnelling gaps. Removing tip j's tone must
// change every other tip's lock-in amplitude by less than the plan's guaranteed rejection.
struct SharedSixteen {
  ArrayRig rig;
  mux::FrequencyPlan plan;
  std::vector<double> setpoint_A;
};

SharedSixteen shared_sixteen(double mechanical_coupling = 0.0) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 16;
  cfg.seed = 21;
  cfg.topology = mux::ChannelTopology::shared(16, 16);
  cfg.shot_noise = cfg.preamp_noise = cfg.thermal_noise = cfg.quantization = false;
  cfg.crosstalk.mechanical_coupling = mechanical_coupling;
  // 16 x 0.5 nA on one preamp would sit at 8 V of a 10 V ADC at 1 V/nA: a shared channel needs a
  // gain scaled to its tip count.
  cfg.preamp.gain_V_per_A = 2.5e8;
  SharedSixteen s;
  s.rig = make(cfg);
  mux::FrequencyPlanRequest req = s.rig.eng->frequency_plan_request();
  req.band_lo_hz = 10e3;
  req.band_hi_hz = 19e3;
  req.lpf_cutoff_hz = 50.0;
  s.plan = mux::plan_frequencies(req);
  s.rig.eng->apply_frequency_plan(s.plan);
  // Put every tip at a tunnelling gap with the actuator retracted and engage di/dz feedback at
  // its own set-point (slightly different per tip), then let it settle.
  for (Eigen::Index k = 0; k < 16; ++k) {
    // Mid-range (u = 0), ~0.1 nm beyond the set-point gap, so a withdrawal has room to be smooth.
    const double ext = s.rig.bank->static_extension_nm(k, 0.0);
    s.rig.bank->set_base_nm(k, 1.05 + 0.01 * k + ext);
    s.setpoint_A.push_back(s.rig.eng->predicted_didz_raw_A(k, 0.5e-9) * (1.0 + 0.01 * k));
    s.rig.eng->hold_at(k, 0.0, true);  // modulation on at a fixed gap: let the lock-ins settle
  }
  s.rig.eng->run_seconds(0.05);
  // Mechanical crosstalk moves every tip with its neighbours: re-aim the coarse positions at the
  // intended gaps from where the tips actually are, then let the lock-ins settle.
  for (Eigen::Index k = 0; k < 16; ++k)
    s.rig.bank->set_base_nm(k, s.rig.bank->base_nm()[k] + (1.05 + 0.01 * k) - s.rig.bank->gap_nm()[k]);
  s.rig.eng->run_seconds(0.3);
  for (Eigen::Index k = 0; k < 16; ++k) s.rig.eng->engage_didz(k, s.setpoint_A[k]);
  engine::TraceRecorder rec = run_recorded(*s.rig.eng, 0.6, 1000);
  if (std::getenv("STMARRAY_DEBUG")) {
    for (std::int64_t b = 0; b < rec.n_blocks(); b += 20)
      std::printf("t=%.3f tip0 mode %d status %d A=%.4g sp=%.4g gap=%.3f u=%.3f\n", rec.time_s[b], rec.mode[b * 16],
                  rec.status[b * 16], rec.didz_raw_A[b * 16], s.setpoint_A[0], rec.gap_nm[b * 16], rec.u_V[b * 16]);
  }
  return s;
}

TEST(SharedChannel, SixteenTonesOnOnePreampRejectEachOtherAsPlanned) {
  SharedSixteen base = shared_sixteen();
  // Each tip holds its own di/dz set-point.
  const engine::TraceRecorder settled = run_recorded(*base.rig.eng, 0.2);
  for (int k = 0; k < 16; ++k) {
    double a = 0;
    for (std::int64_t b = 0; b < settled.n_blocks(); ++b) a += settled.didz_raw_A[b * 16 + k];
    a /= settled.n_blocks();
    EXPECT_NEAR(a, base.setpoint_A[k], 2e-3 * base.setpoint_A[k]) << "tip " << k;
    EXPECT_EQ(base.rig.eng->loops().status(k), loop::TipStatus::tracking);
  }
  std::printf("plan: %s\n", base.plan.describe().c_str());

  double worst_db = 1e9, worst_z_pm = 0.0, bound_z_pm = 1e9;
  for (int j : {0, 7, 15}) {
    SharedSixteen a = shared_sixteen(), b = shared_sixteen();
    // Open loop: hold every tip (modulation stays on), then remove tip j's tone in b only.
    for (Eigen::Index k = 0; k < 16; ++k) { a.rig.eng->hold(k); b.rig.eng->hold(k); }
    b.rig.eng->set_modulation(j, b.rig.eng->modulation_frequency_hz(j), 0.0);
    a.rig.eng->run_seconds(0.3);
    b.rig.eng->run_seconds(0.3);
    const engine::TraceRecorder ra = run_recorded(*a.rig.eng, 0.2, 10), rb = run_recorded(*b.rig.eng, 0.2, 10);
    // The planner rates an interferer against its own amplitude: tip j's tone as the ADC sees it.
    double a_j = 0;
    for (std::int64_t t = 0; t < ra.n_blocks(); ++t) a_j += ra.didz_raw_A[t * 16 + j];
    a_j /= ra.n_blocks();
    for (int k = 0; k < 16; ++k) {
      if (k == j) continue;
      double diff = 0;
      for (std::int64_t t = 0; t < ra.n_blocks(); ++t)
        diff = std::max(diff, std::abs(ra.didz_raw_A[t * 16 + k] - rb.didz_raw_A[t * 16 + k]));
      const double db = diff > 0 ? -20.0 * std::log10(diff / a_j) : 400.0;
      worst_db = std::min(worst_db, db);
    }
    // Closed loop: withdraw tip j in one of two identical di/dz arrays; the others' z may move
    // by at most the rejection-limited error of ln A over 2 kappa, with every interferer on the
    // channel (the DC step of tip j's current included) counted at its real amplitude.
    SharedSixteen c = shared_sixteen(), d = shared_sixteen();
    d.rig.eng->withdraw(j);
    const engine::TraceRecorder rc = run_recorded(*c.rig.eng, 0.6), rd = run_recorded(*d.rig.eng, 0.6);
    const double two_kappa = kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(2.0);
    if (std::getenv("STMARRAY_DEBUG") && j == 0) {
      for (std::int64_t t = 0; t < rc.n_blocks(); t += 20)
        std::printf("t=%.3f dA1=%.3g dA5=%.3g dA15=%.3g dz1=%.3g di=%.3g A1=%.4g gapj=%.3f/%.3f\n", rc.time_s[t],
                    rc.didz_raw_A[t * 16 + 1] - rd.didz_raw_A[t * 16 + 1],
                    (rc.didz_raw_A[t * 16 + 5] - rd.didz_raw_A[t * 16 + 5]) / rc.didz_raw_A[t * 16 + 5],
                    (rc.didz_raw_A[t * 16 + 15] - rd.didz_raw_A[t * 16 + 15]) / rc.didz_raw_A[t * 16 + 15],
                    rc.topography_nm[t * 16 + 1] - rd.topography_nm[t * 16 + 1],
                    rc.current_A[t * 16 + 1] - rd.current_A[t * 16 + 1], rc.didz_raw_A[t * 16 + 1],
                    rc.gap_nm[t * 16], rd.gap_nm[t * 16]);
    }
    for (int k = 0; k < 16; ++k) {
      if (k == j) continue;
      double dz = 0;
      for (std::int64_t t = 0; t < rc.n_blocks(); ++t)
        dz = std::max(dz, std::abs(rc.topography_nm[t * 16 + k] - rd.topography_nm[t * 16 + k]));
      // Interferer amplitude relative to tip k's own first harmonic at the ADC: tip j's DC
      // current (0.5 nA) plus its tone, over tip k's raw amplitude.
      const double rel = (0.5e-9 + c.setpoint_A[j]) / c.setpoint_A[k];
      const double bound_nm = std::pow(10.0, -base.plan.guaranteed_rejection_db / 20.0) * rel / two_kappa;
      worst_z_pm = std::max(worst_z_pm, dz * 1e3);
      bound_z_pm = std::min(bound_z_pm, bound_nm * 1e3);
      EXPECT_LE(dz, bound_nm) << "tip " << k << " when tip " << j << " withdraws";
      EXPECT_EQ(c.rig.eng->loops().status(k), loop::TipStatus::tracking);
    }
  }
  std::printf("shared 16 on one preamp: guaranteed %.2f dB, measured worst %.2f dB; withdrawing a tip "
              "moved the others by at most %.3g pm (bound %.3g pm)\n",
              base.plan.guaranteed_rejection_db, worst_db, worst_z_pm, bound_z_pm);
  RecordProperty("guaranteed_rejection_db", std::to_string(base.plan.guaranteed_rejection_db));
  RecordProperty("measured_rejection_db", std::to_string(worst_db));
  EXPECT_GE(worst_db, base.plan.guaranteed_rejection_db);
}

TEST(SharedChannel, MechanicalCrosstalkEffectReportedSeparately) {
  // With c/k = 5e-3 between grid neighbours, raising tip 5's di/dz set-point by 2x moves it
  // ln(2)/2kappa closer to the surface; its neighbours (1, 4, 6, 9 on the 4x4 grid) are pulled
  // along through the chip and their loops answer by c times that move in topography. A far
  // tip (15) does not move.
  SharedSixteen c = shared_sixteen(5e-3), d = shared_sixteen(5e-3);
  d.rig.eng->loops().set_didz_setpoint_A(5, 2.0 * d.setpoint_A[5]);
  const engine::TraceRecorder rc = run_recorded(*c.rig.eng, 0.6), rd = run_recorded(*d.rig.eng, 0.6);
  const std::int64_t last = rc.n_blocks() - 1;
  const double dz5 = rd.topography_nm[last * 16 + 5] - rc.topography_nm[last * 16 + 5];
  const double two_kappa = kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(2.0);
  EXPECT_NEAR(dz5, -std::log(2.0) / two_kappa, 0.05 * std::log(2.0) / two_kappa);  // topography = -extension
  double neighbour = 0;
  for (int k : {1, 4, 6, 9}) {
    const double dz = std::abs(rd.topography_nm[last * 16 + k] - rc.topography_nm[last * 16 + k]);
    neighbour = std::max(neighbour, dz);
    EXPECT_NEAR(dz, 5e-3 * std::abs(dz5), 0.5 * 5e-3 * std::abs(dz5)) << "tip " << k;
    EXPECT_EQ(d.rig.eng->loops().status(k), loop::TipStatus::tracking);
  }
  const double far = std::abs(rd.topography_nm[last * 16 + 15] - rc.topography_nm[last * 16 + 15]);
  std::printf("mechanical crosstalk 5e-3: tip 5 moves %.2f pm; its neighbours' images shift %.3f pm, "
              "a far tip %.2g pm\n", dz5 * 1e3, neighbour * 1e3, far * 1e3);
  EXPECT_LT(far, 0.1 * neighbour);
}

TEST(SharedChannel, EachTipDetectsTunnellingFromItsOwnTone) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 4;
  cfg.seed = 4;
  cfg.topology = mux::ChannelTopology::shared(4, 4);
  cfg.initial_gap_nm = 4.0;
  ArrayRig r = make(cfg);
  r.eng->apply_frequency_plan(mux::plan_frequencies(r.eng->frequency_plan_request()));
  // Tip k starts 4 nm of gap plus 0, 3, 6, 9 nm (in a shuffled order) from the surface.
  const int extra[4] = {6, 0, 9, 3};
  for (int k = 0; k < 4; ++k) r.bank->set_base_nm(k, r.bank->base_nm()[k] + extra[k]);
  for (int k = 0; k < 4; ++k) r.eng->begin_approach(k, 0.5e-9, -2.5);
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.eng->run_seconds(20.0, ctl);
  std::vector<std::pair<int, std::int64_t>> order;
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(r.eng->loops().mode(k), loop::ZMode::constant_didz) << "tip " << k;
    EXPECT_EQ(r.eng->loops().last_event(k), loop::LoopEvent::tunnelling_detected);
    EXPECT_GT(r.bank->min_gap_nm(k), 0.4);
    order.push_back({extra[k], r.eng->loops().event_sample(k)});
  }
  std::sort(order.begin(), order.end());
  for (int i = 1; i < 4; ++i) EXPECT_LT(order[i - 1].second, order[i].second);
  const engine::TraceRecorder rec = run_recorded(*r.eng, 0.2);
  for (int k = 0; k < 4; ++k) EXPECT_EQ(rec.status.back() == 1 || rec.status[rec.status.size() - 4 + k] == 1, true);
  // Constant current cannot separate tips on one preamp: refused with a reason.
  EXPECT_THROW(r.eng->engage_constant_current(0, 0.5e-9), std::logic_error);
}

// One tip of a shared channel starts 0.4 nm from the surface, inside its set-point gap, and
// clips the channel: every tip there sits at full retraction, blind, and none can tell whose
// current it is. Each one that is still below its engage window steps back (a withdrawal would
// not move it); the channel clears and all of them engage with room left to retract.
TEST(SharedChannel, ATipStartedInsideItsGapStepsBackAndItsMatesStillEngage) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 4;
  cfg.seed = 6;
  cfg.topology = mux::ChannelTopology::shared(4, 4);
  cfg.initial_gap_nm = 0.4;
  ArrayRig r = make(cfg);
  r.eng->apply_frequency_plan(mux::plan_frequencies(r.eng->frequency_plan_request()));
  for (int k = 1; k < 4; ++k) r.bank->set_base_nm(k, r.bank->base_nm()[k] + 30.0);
  for (int k = 0; k < 4; ++k) r.eng->begin_approach(k, 0.5e-9, -2.5);
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.eng->run_seconds(30.0, ctl);
  const double u_lo = r.bank->z_command_min_V();
  for (int k = 0; k < 4; ++k) {
    EXPECT_EQ(r.eng->loops().mode(k), loop::ZMode::constant_didz) << "tip " << k;
    EXPECT_EQ(r.eng->loops().status(k), loop::TipStatus::tracking) << "tip " << k;
    EXPECT_GT(r.bank->static_extension_nm(k, r.eng->loops().u_V()[k]) - r.bank->static_extension_nm(k, u_lo), 2.0)
        << "tip " << k;
    EXPECT_EQ(r.bank->contact_samples(k), 0) << "tip " << k;
  }
  EXPECT_GE(r.eng->loops().coarse_steps_taken(0), 1);
  // One suspect steps back at a time, and a mate's lock-in reads again only once settled after
  // the clip: every mate had stepped back with the culprit, 30 nm farther from the surface.
  int mates_steps = 0;
  for (int k = 1; k < 4; ++k) mates_steps += r.eng->loops().coarse_steps_taken(k);
  std::printf("[measured] mates' coarse steps %d (tip 0: %d)\n", mates_steps, r.eng->loops().coarse_steps_taken(0));
  EXPECT_LE(mates_steps, 1);
}

// Capacitive feedthrough of the drive (PHYSICS.md: 1-10 fF) reads as a tone with no surface in
// reach: 13-23 pA, against a detection threshold of 8-12 pA. Unsubtracted, piezotube tips
// "engaged" di/dz 30-34 nm from the surface and MEMS tips used up their coarse steps. Each
// approach measures the background at full retraction and subtracts it, per volt of drive.
struct FeedthroughCase {
  bool mems;
  bool null_feedthrough;
};
std::vector<double> approach_with_feedthrough(FeedthroughCase c, double self_F, double neighbour_F,
                                              std::vector<double>* background_A = nullptr) {
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 3;
  cfg.seed = 8;
  cfg.topology = mux::ChannelTopology::shared(3, 3);
  cfg.initial_gap_nm = 40.0;
  if (c.mems) cfg.actuator = sim::ZActuatorParams::mems();
  cfg.crosstalk.self_capacitance_F = self_F;
  cfg.crosstalk.neighbour_capacitance_F = neighbour_F;
  ArrayRig r = make(cfg, 1, 0.05);  // Python's default modulation
  mux::FrequencyPlanRequest req = r.eng->frequency_plan_request();
  req.band_lo_hz = 5e3;
  req.band_hi_hz = 15e3;
  r.eng->apply_frequency_plan(mux::plan_frequencies(req));
  loop::ApproachParams p;
  p.null_feedthrough = c.null_feedthrough;
  r.eng->begin_approach({0, 1, 2}, 0.5e-9, -2.5, {p});
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.eng->run_seconds(30.0, ctl);
  r.eng->run_seconds(0.2);  // the loops settle
  const engine::TraceRecorder rec = run_recorded(*r.eng, 0.1, 1000);
  std::vector<double> gap;  // mean over 0.1 s; NaN: not in di/dz
  for (int k = 0; k < 3; ++k) {
    double sum = 0.0;
    for (std::int64_t b = 0; b < rec.n_blocks(); ++b) sum += rec.gap_nm[static_cast<std::size_t>(b * 3 + k)];
    const double mean = sum / static_cast<double>(rec.n_blocks());
    gap.push_back(r.eng->loops().mode(k) == loop::ZMode::constant_didz ? mean : std::nan(""));
    if (background_A) background_A->push_back(r.eng->feedthrough_null_A(k));
  }
  return gap;
}

TEST(SharedChannel, FeedthroughIsMeasuredAtFullRetractionAndSubtracted) {
  for (bool mems : {false, true}) {
    const std::vector<double> clean = approach_with_feedthrough({mems, true}, 0.0, 0.0);
    std::vector<double> background;
    const std::vector<double> gap = approach_with_feedthrough({mems, true}, 10e-15, 4e-15, &background);
    const std::vector<double> raw = approach_with_feedthrough({mems, false}, 10e-15, 4e-15);
    int raw_wrong = 0;
    for (int k = 0; k < 3; ++k) {
      std::printf("[measured] %s tip %d: gap %.4f nm (no feedthrough %.4f), background %.2f pA; unsubtracted %.2f nm\n",
                  mems ? "MEMS" : "piezotube", k, gap[k], clean[k], background[k] * 1e12, raw[k]);
      EXPECT_NEAR(gap[k], clean[k], 0.005) << "tip " << k;
      EXPECT_GT(background[k], 0.5e-12) << "tip " << k;
      raw_wrong += !(raw[k] < 2.0);  // NaN (not engaged) or engaged far off
    }
    EXPECT_GE(raw_wrong, 1) << "the case must need the subtraction";
  }
}

TEST(ArrayEngine, OnlyAnActuatorWhoseSensitivityVariesGetsAGainSchedule) {
  // A piezotube's nm per V is one value (its finite differences differ in the last bits): no
  // schedule, so its loops keep their bits and the benchmark its speed (a 1 + 1e-12 schedule
  // had cost 11 %). An electrostatic actuator's is raised where it moves less per volt.
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = 2;
  cfg.actuator = sim::ZActuatorParams::piezotube();
  ArrayRig piezo = make(cfg);
  for (double u : {-10.0, -9.0, -3.3, 0.0, 4.1, 10.0})
    EXPECT_EQ(piezo.eng->loops().gain_schedule_factor(0, u), 1.0) << u;
  cfg.actuator = sim::ZActuatorParams::mems();
  ArrayRig mems = make(cfg);
  const double lo = mems.bank->z_command_min_V(), hi = mems.bank->z_command_max_V();
  double largest = 0.0, smallest = 1e300;
  for (int i = 0; i <= 64; ++i) {
    const double u = lo + (hi - lo) * i / 64.0;
    const double s = mems.eng->loops().gain_schedule_factor(0, u);
    EXPECT_GE(s, 1.0 - 1e-12);
    EXPECT_LE(s, 100.0);
    // The designed loop gain k_i g(u) s(u) is the one at the peak sensitivity, wherever s is not capped.
    const double g = mems.bank->z_sensitivity_nm_per_V(0, u);
    if (s < 99.0) {
      EXPECT_NEAR(g * s / mems.eng->z_gain_nm_per_V(0), 1.0, 0.05) << "u " << u;
    }
    largest = std::max(largest, s);
    smallest = std::min(smallest, s);
  }
  EXPECT_GT(largest, 10.0);  // near full retraction it moves >10x less per volt
  EXPECT_NEAR(smallest, 1.0, 0.05);
}

}  // namespace
}  // namespace stmarray
