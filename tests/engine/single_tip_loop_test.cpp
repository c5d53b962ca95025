// One simulated tip through the whole signal chain: approach, constant current, switch-over to
// constant di/dz, crash handling, barrier height. Numbers are checked against physics computed
// here from the bank's own calibration, never against constants copied from a run.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <memory>
#include <numeric>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/engine/trace_recorder.hpp"
#include "multiplexer/notch_bank.hpp"
#include "sim/junction.hpp"
#include "sim/surface.hpp"
#include "sim/units.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray {
namespace {

struct Rig {
  std::shared_ptr<sim::CorrugatedSurface> surface;
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<engine::ArrayEngine> eng;
};

Rig make_rig(bool noise = true, sim::CorrugatedSurface::Params sp = {}, double initial_gap_nm = 600.0,
             sim::ActuatorKind kind = sim::ActuatorKind::piezotube, engine::EngineConfig ec = {}) {
  Rig r;
  r.surface = std::make_shared<sim::CorrugatedSurface>(sp);
  tips::SimulatedTipBankConfig cfg;
  cfg.seed = 11;
  cfg.initial_gap_nm = initial_gap_nm;
  cfg.shot_noise = cfg.preamp_noise = cfg.thermal_noise = noise;
  cfg.quantization = noise;
  cfg.actuator = kind == sim::ActuatorKind::mems ? sim::ZActuatorParams::mems() : sim::ZActuatorParams::piezotube();
  r.bank = std::make_shared<tips::SimulatedTipBank>(cfg, r.surface);
  r.eng = std::make_unique<engine::ArrayEngine>(r.bank, ec);
  return r;
}

void approach(Rig& r, double setpoint_A = 0.5e-9) {
  r.eng->begin_approach(0, setpoint_A, -2.5);
  engine::RunControl ctl;
  ctl.until_idle = true;
  ctl.decimation = 100;
  r.eng->run_seconds(30.0, ctl);
  ASSERT_EQ(r.eng->loops().mode(0), loop::ZMode::constant_current)
      << loop::to_string(r.eng->loops().status(0));
  r.eng->run_seconds(0.1);
}

double mean(const std::vector<double>& v, std::size_t from, std::size_t to) {
  return std::accumulate(v.begin() + from, v.begin() + to, 0.0) / static_cast<double>(to - from);
}

// Switch over (0.3 s settle, 0.1 s average), then the mean barrier over 0.3 s of di/dz.
double switch_over_and_read_barrier(Rig& r) {
  loop::SwitchOverParams p;
  p.settle_s = 0.3;
  p.average_s = 0.1;
  r.eng->begin_switch_over(0, p);
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.eng->run_seconds(5.0, ctl);
  engine::TraceRecorder rec(1, 0);
  ctl.observer = &rec;
  ctl.until_idle = false;
  ctl.decimation = 1000;
  r.eng->run_seconds(0.3, ctl);
  return mean(rec.barrier_eV, 0, rec.barrier_eV.size());
}

TEST(SingleTip, ApproachHoldsTheConstantCurrentSetpointAtTheExpectedGap) {
  Rig r = make_rig();
  approach(r);
  engine::TraceRecorder rec(1, 0);
  engine::RunControl ctl;
  ctl.observer = &rec;
  r.eng->run_seconds(0.2, ctl);
  const double i = mean(rec.current_A, 0, rec.current_A.size());
  EXPECT_NEAR(std::abs(i), 0.5e-9, 0.005e-9);
  // Gap expected from the junction law for 0.5 nA at phi = 2 eV, sigma = 77.5 uS, -2.5 V.
  const double gap = sim::Junction::gap_for_current_nm(0.5e-9, 2.0, 77.5e-6, -2.5);
  EXPECT_NEAR(mean(rec.gap_nm, 0, rec.gap_nm.size()), gap, 0.01);
  EXPECT_GT(r.bank->min_gap_nm(0), 0.5);
  EXPECT_EQ(r.bank->contact_samples(0), 0);
}

TEST(SingleTip, ApproachWithCoarseStepsNeverTouches) {
  Rig r = make_rig(true, {}, 2500.0);
  approach(r);
  EXPECT_GE(r.eng->loops().coarse_steps_taken(0), 2);
  EXPECT_GT(r.bank->min_gap_nm(0), 0.5);
  EXPECT_EQ(r.bank->contact_samples(0), 0);
}

// The closed constant-current loop's step response against the linear prediction built from the
// calibrated responses: L(z) = K(z) 2 kappa Gz(z) [Gpre(z)/R] N(z) z^-1.
TEST(SingleTip, ConstantCurrentStepResponseMatchesTheLinearDesign) {
  sim::CorrugatedSurface::Params flat;
  flat.amplitude_x_nm = flat.amplitude_y_nm = 0.0;
  Rig r = make_rig(false, flat);
  approach(r);
  const double fs = r.eng->sample_rate_hz(), T = 1.0 / fs;
  const int n_fft = 1 << 15;
  const loop::LoopGains g = r.eng->loops().gains(0);
  const double two_kappa = 10.25 * std::sqrt(2.0), R = std::abs(r.bank->current_response_V_per_A(0, 0));
  mux::NotchBank notch(1, fs, 1, engine::EngineConfig{}.notch);
  notch.set_tones(0, {r.eng->modulation_frequency_hz(0)});
  std::vector<std::complex<double>> Tcl(n_fft);
  for (int m = 0; m < n_fft; ++m) {
    const int mm = m <= n_fft / 2 ? m : m - n_fft;
    const double f = mm * fs / n_fft;
    const std::complex<double> z = std::polar(1.0, 2 * kPi * f * T);
    const std::complex<double> K = m == 0 ? 1e12 : g.cc_ki_V_per_s * T / 2.0 * (z + 1.0) / (z - 1.0) +
                                                      g.cc_ki_V_per_s / g.omega_c_rad_s;
    const double fa = std::abs(f);
    std::complex<double> Gz = r.bank->z_response_nm_per_V(0, fa), Gp = r.bank->current_response_V_per_A(0, fa) / R,
                         N = notch.response(0, fa);
    if (f < 0) { Gz = std::conj(Gz); Gp = std::conj(Gp); N = std::conj(N); }
    const std::complex<double> L = K * two_kappa * Gz * Gp * N / z;
    Tcl[m] = L / (1.0 + L);
  }
  // Impulse response by inverse DFT (naive over the first 3000 samples), step = running sum.
  const int n_resp = 3000;
  std::vector<double> predicted(n_resp);
  double acc = 0;
  for (int n = 0; n < n_resp; ++n) {
    std::complex<double> h = 0;
    for (int m = 0; m < n_fft; ++m) h += Tcl[m] * std::polar(1.0, 2 * kPi * m * n / n_fft);
    acc += h.real() / n_fft;
    predicted[n] = acc;
  }
  // Measured: step the set-point by +10 % and follow ln|i| sample by sample.
  const double ln0 = std::log(0.5e-9), step = std::log(1.1);
  r.eng->loops().set_cc_setpoint_A(0, 0.55e-9);
  engine::TraceRecorder rec(1, 0);
  engine::RunControl ctl;
  ctl.observer = &rec;
  ctl.decimation = 1;
  r.eng->run(n_resp, ctl);
  std::vector<double> measured(n_resp);
  for (int n = 0; n < n_resp; ++n) measured[n] = (std::log(std::abs(rec.current_A[n])) - ln0) / step;
  const double over_pred = *std::max_element(predicted.begin(), predicted.end()) - 1.0;
  const double over_meas = *std::max_element(measured.begin(), measured.end()) - 1.0;
  auto rise = [&](const std::vector<double>& y, double level) {
    for (int n = 0; n < n_resp; ++n) if (y[n] >= level) return n;
    return n_resp;
  };
  const int t10p = rise(predicted, 0.1), t90p = rise(predicted, 0.9);
  const int t10m = rise(measured, 0.1), t90m = rise(measured, 0.9);
  RecordProperty("overshoot_predicted", std::to_string(over_pred));
  RecordProperty("overshoot_measured", std::to_string(over_meas));
  std::printf("CC step: overshoot predicted %.4f measured %.4f; 10-90%% rise predicted %d measured %d samples\n",
              over_pred, over_meas, t90p - t10p, t90m - t10m);
  EXPECT_LE(over_meas, over_pred + 0.02);
  EXPECT_NEAR(t90m - t10m, t90p - t10p, 0.15 * (t90p - t10p) + 3);
  EXPECT_NEAR(mean(measured, n_resp - 200, n_resp), 1.0, 0.01);
}

TEST(SingleTip, SwitchOverTakesThePapersSetpointSettlesAndDoesNotJump) {
  Rig r = make_rig();
  approach(r);
  // Expected raw lock-in amplitude from physics: tip modulation a from the calibration, Bessel
  // DC rise and first harmonic, preamp attenuation at f (PHYSICS.md works this to ~0.164 nA).
  const double f = r.eng->modulation_frequency_hz(0);
  const double a = r.eng->modulation_amplitude_V(0) * std::abs(r.bank->z_response_nm_per_V(0, f));
  const double x = 10.25 * std::sqrt(2.0) * a;
  const double i0 = 0.5e-9 / std::cyl_bessel_i(0.0, x);
  const double R = std::abs(r.bank->current_response_V_per_A(0, 0));
  const double expected = 2.0 * std::cyl_bessel_i(1.0, x) * i0 * std::abs(r.bank->current_response_V_per_A(0, f)) / R;

  const double t_start = r.eng->time_s();
  r.eng->begin_switch_over(0);
  engine::TraceRecorder rec(1, 0);
  engine::RunControl ctl;
  ctl.observer = &rec;
  ctl.until_idle = true;
  ctl.decimation = 100;
  r.eng->run_seconds(5.0, ctl);
  ASSERT_EQ(r.eng->loops().mode(0), loop::ZMode::constant_didz);
  const double duration = r.eng->time_s() - t_start;
  const double sp = r.eng->loops().didz_setpoint_A(0);
  std::printf("switch-over: set-point %.5f nA (physics %.5f nA, paper 0.165 nA) in %.3f s\n", sp * 1e9,
              expected * 1e9, duration);
  EXPECT_NEAR(sp, expected, 0.01 * expected);
  EXPECT_NEAR(sp, 0.165e-9, 0.03 * 0.165e-9);
  EXPECT_LE(duration, 1.0);

  // After the swap: settled (loop error small) and no z transient beyond the corrugation.
  const double z_before = rec.topography_nm.back();
  engine::TraceRecorder after(1, 0);
  ctl.observer = &after;
  ctl.until_idle = false;
  r.eng->run_seconds(0.3, ctl);
  double max_dev = 0, err2 = 0;
  for (std::size_t b = 0; b < after.error.size(); ++b) {
    max_dev = std::max(max_dev, std::abs(after.topography_nm[b] - z_before));
    err2 += after.error[b] * after.error[b];
  }
  const double err_rms = std::sqrt(err2 / after.error.size());
  const double corrugation = sim::CorrugatedSurface::Params{}.amplitude_x_nm;
  std::printf("after swap: max z deviation %.4f pm (corrugation amplitude %.1f pm), ln error rms %.2e\n",
              max_dev * 1e3, corrugation * 1e3, err_rms);
  EXPECT_LT(max_dev, 0.25 * corrugation);
  EXPECT_LT(err_rms, 0.01);
}

TEST(SingleTip, BarrierHeightRecoveredFromDidzAndCurrentAtTenPicometreModulation) {
  for (double phi : {2.0, 4.0}) {
    sim::CorrugatedSurface::Params sp;
    sp.barrier_eV = phi;
    sp.amplitude_x_nm = sp.amplitude_y_nm = 0.0;
    Rig r = make_rig(true, sp);
    // 0.01 nm at the tip: scale the paper's 0.8 mV by 0.01 / a(0.8 mV).
    const double f = r.eng->modulation_frequency_hz(0);
    const double a_per_V = std::abs(r.bank->z_response_nm_per_V(0, f));
    r.eng->set_modulation(0, f, 0.01 / a_per_V);
    approach(r);
    const double got = switch_over_and_read_barrier(r);
    std::printf("barrier %.2f eV recovered as %.4f eV at a = %.4f nm\n", phi, got, r.eng->tip_modulation_nm(0));
    EXPECT_NEAR(r.eng->tip_modulation_nm(0), 0.01, 1e-6);
    EXPECT_NEAR(got, phi, 0.03 * phi);
  }
}

TEST(SingleTip, StepUpBeyondTheLoopIsACrashWithdrawnBeforeContact) {
  sim::CorrugatedSurface::Params sp;
  Rig r = make_rig(true, sp);
  approach(r);
  const double gap = r.bank->gap_nm()[0];
  // Raise the surface under the tip by 70 % of the gap in one sample: far faster than any loop.
  sim::CorrugatedSurface::Params up = sp;
  up.step_x_nm = -1e9;
  up.step_nm = 0.7 * gap;
  r.bank->set_surface(std::make_shared<sim::CorrugatedSurface>(up));
  r.eng->run_seconds(0.05);
  EXPECT_EQ(r.eng->loops().mode(0), loop::ZMode::withdrawn);
  EXPECT_EQ(r.eng->loops().status(0), loop::TipStatus::tip_crash);
  EXPECT_EQ(r.eng->loops().last_event(0), loop::LoopEvent::crash_withdrawn);
  EXPECT_GT(r.bank->min_gap_nm(0), 0.0);
  EXPECT_EQ(r.bank->contact_samples(0), 0);
  EXPECT_GT(r.bank->gap_nm()[0], 100.0);  // fully retracted
  std::printf("crash: gap before %.3f nm, minimum %.3f nm, withdrawn at t=%.5f s\n", gap, r.bank->min_gap_nm(0),
              r.eng->loops().event_sample(0) / r.eng->sample_rate_hz());
}

TEST(SingleTip, MemsActuatorApproachesAndSwitchesOver) {
  Rig r = make_rig(true, {}, 300.0, sim::ActuatorKind::mems);
  approach(r);
  r.eng->begin_switch_over(0);
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.eng->run_seconds(5.0, ctl);
  EXPECT_EQ(r.eng->loops().mode(0), loop::ZMode::constant_didz);
  EXPECT_EQ(r.eng->loops().status(0), loop::TipStatus::tracking);
  EXPECT_GT(r.bank->min_gap_nm(0), 0.3);
  r.eng->run_seconds(0.2);
  EXPECT_EQ(r.eng->loops().status(0), loop::TipStatus::tracking);
}

// The modulation given at the tip, in nm: the engine sets each actuator's voltage for it. With
// the paper's 0.8 mV a MEMS tip moves only ~1.4 pm and its barrier reads from noise (a spread of
// 0.4 eV); at 10 pm it is recovered like the piezotube's.
// 900 nm from the surface a piezotube tip (945 nm of range) would find it with 5 % of its range
// left: it steps closer instead and engages mid-range.
TEST(SingleTip, ApproachEngagesOnlyWithRangeLeftToFollowTheSurface) {
  Rig r = make_rig(true, {}, 900.0);
  approach(r);
  const double u_lo = r.bank->z_command_min_V(), u_hi = r.bank->z_command_max_V();
  const double range = r.bank->static_extension_nm(0, u_hi) - r.bank->static_extension_nm(0, u_lo);
  const double used = r.bank->static_extension_nm(0, r.eng->loops().u_V()[0]) - r.bank->static_extension_nm(0, u_lo);
  EXPECT_EQ(r.eng->loops().coarse_steps_taken(0), 1);
  EXPECT_LT(used, 0.9 * range);
  EXPECT_GT(r.bank->min_gap_nm(0), 0.5);
}

// The other end of the range: a tip that starts inside the set-point gap (0.3 nm) read 30x its
// set-point at full retraction and was tripped as a crash, though withdrawing could not move it;
// one started 1.5 nm away engaged with 0.6 nm left to retract, a MEMS tip 1 nm away with 0.5 nm.
// Each steps back once and engages with room at both ends.
TEST(SingleTip, ApproachFromTooCloseStepsBackAndEngagesWithRangeLeftToRetract) {
  const struct {
    double gap_nm;
    sim::ActuatorKind kind;
  } cases[] = {{0.3, sim::ActuatorKind::piezotube},
               {1.5, sim::ActuatorKind::piezotube},
               {1.0, sim::ActuatorKind::mems}};
  for (const auto& c : cases) {
    SCOPED_TRACE("initial gap " + std::to_string(c.gap_nm) + " nm");
    Rig r = make_rig(true, {}, c.gap_nm, c.kind);
    approach(r);
    const double u_lo = r.bank->z_command_min_V(), u_hi = r.bank->z_command_max_V();
    const double z_lo = r.bank->static_extension_nm(0, u_lo);
    const double range = r.bank->static_extension_nm(0, u_hi) - z_lo;
    const double used = r.bank->static_extension_nm(0, r.eng->loops().u_V()[0]) - z_lo;
    EXPECT_EQ(r.eng->loops().coarse_steps_taken(0), 1);
    EXPECT_EQ(r.eng->loops().status(0), loop::TipStatus::tracking);
    EXPECT_GT(used, 2.0);
    EXPECT_LT(used, 0.9 * range);
    EXPECT_EQ(r.bank->contact_samples(0), 0);
  }
}

TEST(SingleTip, MemsBarrierRecoveredWithTheModulationGivenAtTheTip) {
  engine::EngineConfig ec;
  ec.modulation_amplitude_nm = 0.01;
  Rig r = make_rig(true, {}, 300.0, sim::ActuatorKind::mems, ec);
  EXPECT_NEAR(r.eng->tip_modulation_nm(0), 0.01, 1e-12);
  EXPECT_NEAR(r.eng->requested_modulation_nm(0), 0.01, 1e-12);
  // ~35x the piezotube's voltage for the same motion (the MEMS nm per V is that much smaller).
  EXPECT_GT(r.eng->modulation_amplitude_V(0), 3e-3);
  approach(r);
  const double got = switch_over_and_read_barrier(r);
  ASSERT_EQ(r.eng->loops().mode(0), loop::ZMode::constant_didz);
  std::printf("MEMS: barrier 2.00 eV recovered as %.4f eV at a = %.4f nm (%.2f mV)\n", got,
              r.eng->tip_modulation_nm(0), 1e3 * r.eng->modulation_amplitude_V(0));
  EXPECT_NEAR(got, 2.0, 0.06);
}

TEST(SingleTip, ModulationAtTheTipIsCheckedAgainstTheDacHeadroom) {
  Rig r = make_rig(false, {}, 300.0, sim::ActuatorKind::mems);  // reaches ~0.18 nm at 2 kHz
  const double f = r.eng->modulation_frequency_hz(0);
  const double reach_nm = 0.1 * std::abs(r.bank->z_response_nm_per_V(0, f));
  r.eng->set_modulation_nm(0, 0.02);
  EXPECT_NEAR(r.eng->tip_modulation_nm(0), 0.02, 1e-12);
  EXPECT_EQ(r.eng->modulation_frequency_hz(0), f);
  r.eng->set_modulation_nm(0, 0.0);
  EXPECT_EQ(r.eng->modulation_amplitude_V(0), 0.0);
  EXPECT_THROW(r.eng->set_modulation_nm(0, -0.01), std::invalid_argument);
  EXPECT_THROW(r.eng->set_modulation_nm(0, std::nan("")), std::invalid_argument);
  try {
    r.eng->set_modulation_nm(0, 1.01 * reach_nm);
    ADD_FAILURE() << "a modulation past the DAC headroom was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("reaches at most"), std::string::npos) << e.what();
  }
  EXPECT_EQ(r.eng->modulation_amplitude_V(0), 0.0);  // the refusal changed nothing
  // The same rules at construction.
  engine::EngineConfig ec;
  ec.modulation_amplitude_nm = 0.19;
  EXPECT_THROW(make_rig(false, {}, 300.0, sim::ActuatorKind::mems, ec), std::invalid_argument);
  ec.modulation_amplitude_nm = -1.0;
  EXPECT_THROW(make_rig(false, {}, 300.0, sim::ActuatorKind::mems, ec), std::invalid_argument);
}

TEST(SingleTip, EngineRejectsBadRequests) {
  Rig r = make_rig(false);
  EXPECT_THROW(r.eng->set_modulation(0, -5.0), std::invalid_argument);
  EXPECT_THROW(r.eng->set_modulation(0, 6e4), std::invalid_argument);
  EXPECT_THROW(r.eng->set_modulation(3, 2e3), std::out_of_range);
  // A negative amplitude is an error, not "keep the present one" (that is leaving it out).
  const double v_before = r.eng->modulation_amplitude_V(0), f_before = r.eng->modulation_frequency_hz(0);
  EXPECT_THROW(r.eng->set_modulation(0, 2.5e3, -0.5e-3), std::invalid_argument);
  EXPECT_THROW(r.eng->set_modulation(0, 2.5e3, std::nan("")), std::invalid_argument);
  EXPECT_EQ(r.eng->modulation_amplitude_V(0), v_before);
  EXPECT_EQ(r.eng->modulation_frequency_hz(0), f_before);
  r.eng->set_modulation(0, 2.5e3);
  EXPECT_EQ(r.eng->modulation_amplitude_V(0), v_before);
  EXPECT_EQ(r.eng->modulation_frequency_hz(0), 2.5e3);
  EXPECT_THROW(r.eng->begin_switch_over(0), std::logic_error);
  EXPECT_THROW(r.eng->begin_approach(0, -1e-9, -2.5), std::invalid_argument);
  EXPECT_THROW(r.eng->begin_approach(0, 0.5e-9, 50.0), std::invalid_argument);
  EXPECT_THROW(r.eng->run_seconds(-1.0), std::invalid_argument);
  EXPECT_THROW(r.eng->set_lateral_nm(0, std::nan(""), 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray
