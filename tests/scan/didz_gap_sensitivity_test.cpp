// Validation (PHYSICS.md "What di/dz mode changes", target 5): with both loops tracking (slow
// scan) over a flat surface whose barrier height phi and conductance sigma vary, the image error
// is the gap variation, and the ratio RMS error (di/dz) / RMS error (constant current) matches
// the steady-state prediction
//
//   2 kappa0 d_cc = eps_sigma - kappa0 delta0 eps_phi
//   2 kappa0 d_dz = eps_sigma - (kappa0 delta0 - 1/2) eps_phi
//
// evaluated with the fields at the true pixel positions, relative to the operating point (phi0,
// sigma0: their means along the scanned line; linearising about the surface's nominal values
// instead is off by the line's mean eps, ~2 % here), and the operating gaps delta0 measured in
// the run (kappa0 from phi0). Then, as a finding, both modes at the paper's parameters.
//
// The lock-in measures 2 I1(x) i0 rather than x i0 (x = 2 kappa a), which makes the di/dz loop
// hold ln(2 kappa)^beta with beta = x I0(x) / I1(x) - 1 (1.13 at the paper's a = 0.05 nm) instead
// of ln(2 kappa): the printed "Bessel" prediction replaces 1/2 by beta/2.

#include <gtest/gtest.h>

#include <cmath>
#include <complex>
#include <cstdio>
#include <string>
#include <vector>

#include "core/scan/scan_runner.hpp"
#include "sim/si100_surface.hpp"
#include "sim/units.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

struct Case {
  const char* name;
  double barrier_rel_rms, conductance_rel_rms, correlation;
};

struct Outcome {
  double measured, predicted, predicted_bessel, kappa_per_nm, delta_cc_nm, delta_dz_nm, rms_cc_nm,
      rms_dz_nm;
};

double rms_about_mean(const std::vector<double>& v) {
  double s = 0, s2 = 0;
  for (double x : v) {
    s += x;
    s2 += x * x;
  }
  const double m = s / v.size();
  return std::sqrt(std::max(0.0, s2 / v.size() - m * m));
}

Outcome run_case(const Case& c) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  sp.row_corrugation_nm = sp.dimer_corrugation_nm = 0.0;  // flat: the image error is the gap error
  sp.natural_db_fraction = 0.0;
  sp.defect_density_per_nm2 = 0.0;
  sp.long_wave_fraction = 1.0;  // electronic fields vary slowly, far under both loop bandwidths
  sp.long_wave_min_nm = 12.0;
  sp.long_wave_max_nm = 40.0;
  sp.barrier_rel_rms = c.barrier_rel_rms;
  sp.conductance_rel_rms = c.conductance_rel_rms;
  sp.phi_sigma_correlation = c.correlation;
  sp.seed = 4;
  auto surface = std::make_shared<sim::Si100Surface>(sp);
  RigOptions o;
  o.chip.cols = 2;  // two tips over the same spot (pitch 0): tip 0 constant current, tip 1 di/dz
  o.noise = false;  // the statistic is a deterministic gap error of a few pm
  o.quantization = false;
  Rig r = testing::make_rig(surface, o);
  testing::engage(r, {1});
  EXPECT_EQ(r.engine->loops().mode(0), loop::ZMode::constant_current);

  ScanJobSpec job;
  job.tile_nm = 24.0;
  job.pixels = 96;
  job.lines = 1;
  job.speed_nm_per_s = 4.0;  // the shortest wavelength passes at 0.33 Hz
  ScanRunOptions opt;
  // The operating gap is the mean over every sample (block ends would sample the modulation at
  // one phase): record the bank's gap per pixel.
  opt.sampled_truth = true;
  ScanRunner runner(*r.engine, *r.geometry);
  const ScanResult res = runner.run(job, opt);
  for (const ScanTile& t : res.tiles) EXPECT_TRUE(t.valid()) << "tip " << t.tip;

  // The operating point: the mean fields along the scanned line (both tips see the same line).
  const ScanTruth& line = res.tile(1, 0).truth_forward;
  double phi0 = 0, sigma0 = 0;
  for (Eigen::Index j = 0; j < line.x_nm.cols(); ++j) {
    const sim::SurfaceSample s = surface->sample(line.x_nm(0, j), line.y_nm(0, j));
    phi0 += s.barrier_eV / line.x_nm.cols();
    sigma0 += s.conductance_S / line.x_nm.cols();
  }
  const double two_kappa = kTwoKappa_per_nm_per_sqrt_eV * std::sqrt(phi0), kappa = 0.5 * two_kappa;
  Outcome out{};
  out.kappa_per_nm = kappa;
  auto mean_gap = [&](int tip) {
    const ScanTile& t = res.tile(tip, 0);
    return 0.5 * (testing::mean_of(t.truth_forward.sampled_gap_nm) +
                  testing::mean_of(t.truth_backward.sampled_gap_nm));
  };
  out.delta_cc_nm = mean_gap(0);
  out.delta_dz_nm = mean_gap(1);
  const double x = two_kappa * r.engine->tip_modulation_nm(1);
  const double beta = x * std::cyl_bessel_i(0.0, x) / std::cyl_bessel_i(1.0, x) - 1.0;
  std::vector<double> err_cc, err_dz, pred_cc, pred_dz, pred_dz_bessel;
  for (int d = 0; d < 2; ++d) {
    const ScanTile &tc = res.tile(0, 0), &tz = res.tile(1, 0);
    const io::Image& ic = d ? tc.backward.topography_nm : tc.forward.topography_nm;
    const io::Image& iz = d ? tz.backward.topography_nm : tz.forward.topography_nm;
    const ScanTruth& tr = d ? tz.truth_backward : tz.truth_forward;
    for (Eigen::Index j = 0; j < ic.cols(); ++j) {
      err_cc.push_back(ic(0, j) - tc.truth_forward.height_nm(0, j));
      err_dz.push_back(iz(0, j) - tr.height_nm(0, j));
      const sim::SurfaceSample s = surface->sample(tr.x_nm(0, j), tr.y_nm(0, j));
      const double e_phi = s.barrier_eV / phi0 - 1.0, e_sigma = s.conductance_S / sigma0 - 1.0;
      pred_cc.push_back((e_sigma - kappa * out.delta_cc_nm * e_phi) / two_kappa);
      pred_dz.push_back((e_sigma - (kappa * out.delta_dz_nm - 0.5) * e_phi) / two_kappa);
      pred_dz_bessel.push_back((e_sigma - (kappa * out.delta_dz_nm - 0.5 * beta) * e_phi) /
                               two_kappa);
    }
  }
  out.rms_cc_nm = rms_about_mean(err_cc);
  out.rms_dz_nm = rms_about_mean(err_dz);
  out.measured = out.rms_dz_nm / out.rms_cc_nm;
  out.predicted = rms_about_mean(pred_dz) / rms_about_mean(pred_cc);
  out.predicted_bessel = rms_about_mean(pred_dz_bessel) / rms_about_mean(pred_cc);
  std::printf(
      "%-16s delta0 cc %.4f nm, di/dz %.4f nm (2 kappa0 delta0 = %.2f); rms error cc %.3f pm, "
      "di/dz %.3f pm;"
      " ratio %.4f, predicted %.4f (Bessel-exact %.4f, beta %.3f), predicted rms cc %.3f pm\n",
      c.name, out.delta_cc_nm, out.delta_dz_nm, two_kappa * out.delta_dz_nm, out.rms_cc_nm * 1e3,
      out.rms_dz_nm * 1e3, out.measured, out.predicted, out.predicted_bessel, beta,
      rms_about_mean(pred_cc) * 1e3);
  return out;
}

void record(const char* name, const Outcome& o) {
  ::testing::Test::RecordProperty(std::string(name) + "_ratio", std::to_string(o.measured));
  ::testing::Test::RecordProperty(std::string(name) + "_predicted", std::to_string(o.predicted));
  ::testing::Test::RecordProperty(std::string(name) + "_predicted_bessel",
                                  std::to_string(o.predicted_bessel));
}

TEST(DidzGapSensitivity, BarrierVaryingAloneScalesByOneMinusOneOverTwoKappaDelta) {
  const Outcome o = run_case({"phi alone", 0.05, 0.0, 0.0});
  record("phi_alone", o);
  // The closed form for phi alone, from the measured operating gaps.
  const double kappa = o.kappa_per_nm;
  const double closed = (kappa * o.delta_dz_nm - 0.5) / (kappa * o.delta_cc_nm);
  std::printf("phi alone: 1 - 1/(2 kappa0 delta0) = %.4f\n",
              1.0 - 1.0 / (2 * kappa * o.delta_dz_nm));
  EXPECT_NEAR(o.predicted, closed, 1e-3 * closed);
  EXPECT_NEAR(o.measured, o.predicted, 0.05 * o.predicted);
  EXPECT_NEAR(o.measured, o.predicted_bessel, 0.01 * o.predicted_bessel);
  EXPECT_LT(o.measured, 1.0);
  // The gap error itself: delta0 eps_phi / 2 in constant current.
  EXPECT_GT(o.rms_cc_nm, 0.005);
}

TEST(DidzGapSensitivity, ConductanceVaryingAloneGivesEqualErrors) {
  const Outcome o = run_case({"sigma alone", 0.0, 0.1, 0.0});
  record("sigma_alone", o);
  EXPECT_NEAR(o.predicted, 1.0, 1e-9);
  EXPECT_NEAR(o.measured, 1.0, 0.05);
  EXPECT_NEAR(o.measured, 1.0, 0.01);
}

TEST(DidzGapSensitivity, AntiCorrelatedFieldsFavourDidz) {
  const Outcome o = run_case({"anti-correlated", 0.05, 0.05, -1.0});
  record("anticorrelated", o);
  EXPECT_LT(o.predicted, 1.0);
  EXPECT_NEAR(o.measured, o.predicted, 0.05 * o.predicted);
  EXPECT_NEAR(o.measured, o.predicted_bessel, 0.01 * o.predicted_bessel);
  EXPECT_LT(o.measured, 1.0);
}

// Amplitude of the component at spatial frequency f (nm^-1) of v with spacing dx (Hann window).
double component_nm(const std::vector<double>& v, double dx, double f) {
  double mean = 0;
  for (double x : v) mean += x;
  mean /= v.size();
  std::complex<double> s = 0;
  double wsum = 0;
  for (std::size_t i = 0; i < v.size(); ++i) {
    const double w = 0.5 - 0.5 * std::cos(kTwoPi * (i + 0.5) / v.size());
    s += w * (v[i] - mean) * std::polar(1.0, -kTwoPi * f * dx * i);
    wsum += w;
  }
  return 2.0 * std::abs(s) / wsum;
}

// A finding, not a pass/fail claim: both modes at the paper's speed and pixel size.
TEST(DidzGapSensitivity, PapersParametersFinding) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  sp.seed = 12;
  auto surface = std::make_shared<sim::Si100Surface>(sp);
  RigOptions o;
  o.chip.cols = 2;
  Rig r = testing::make_rig(surface, o);
  testing::engage(r, {1});
  ScanJobSpec job;
  job.pixels = 256;
  job.tile_nm = 256 * 48.0 / 512;  // the paper's 48 nm / 512 px pixel, on a 24 nm line
  job.lines = 4;
  job.speed_nm_per_s = 100.0;
  ScanRunner runner(*r.engine, *r.geometry);
  const ScanResult res = runner.run(job);
  const double f_dimer = 1.0 / sp.dimer_spacing_nm;
  for (int k = 0; k < 2; ++k) {
    const ScanTile& t = res.tile(k, 0);
    ASSERT_TRUE(t.valid());
    for (int d = 0; d < 2; ++d) {
      const io::Image& img = d ? t.backward.topography_nm : t.forward.topography_nm;
      const ScanTruth& tr = d ? t.truth_backward : t.truth_forward;
      std::vector<double> err;
      double contrast = 0, contrast_truth = 0;
      for (Eigen::Index i = 0; i < img.rows(); ++i) {
        std::vector<double> line, truth;
        for (Eigen::Index j = 0; j < img.cols(); ++j) {
          err.push_back(img(i, j) - tr.height_nm(i, j));
          line.push_back(img(i, j));
          truth.push_back(tr.height_nm(i, j));
        }
        contrast += component_nm(line, t.pixel_nm, f_dimer) / img.rows();
        contrast_truth += component_nm(truth, t.pixel_nm, f_dimer) / img.rows();
      }
      const std::string key = std::string(k ? "didz" : "cc") + (d ? "_bwd" : "_fwd");
      const double e = rms_about_mean(err);
      std::printf(
          "paper parameters (%.1f nm/s, %.4f nm pixels) %-9s: rms(topography - h) %.2f pm, dimer "
          "contrast %.2f pm (true %.2f pm, ratio %.3f)\n",
          res.effective_speed_nm_per_s, t.pixel_nm, key.c_str(), e * 1e3, contrast * 1e3,
          contrast_truth * 1e3, contrast / contrast_truth);
      RecordProperty(key + "_rms_error_pm", std::to_string(e * 1e3));
      RecordProperty(key + "_dimer_contrast_ratio", std::to_string(contrast / contrast_truth));
      EXPECT_TRUE(std::isfinite(e));
    }
  }
}

}  // namespace
}  // namespace stmarray::scan
