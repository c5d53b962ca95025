// Validation (PHYSICS.md targets 6 and the surface table): a di/dz-mode image of Si(100)-2x1:H
// shows the lattice at its true periods, a single-layer step at its true height, and 11 dimers
// along a 4.224 nm profile on a dimer row.

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "core/scan/scan_runner.hpp"
#include "sim/si100_surface.hpp"
#include "sim/units.hpp"
#include "tests/scan/scan_test_support.hpp"

namespace stmarray::scan {
namespace {

using testing::Rig;
using testing::RigOptions;

// Power of the Hann-windowed, mean-removed series v (spacing dx) at spatial frequency f.
double power_at(const std::vector<double>& v, double dx, double f) {
  const std::size_t n = v.size();
  double mean = 0;
  for (double x : v) mean += x;
  mean /= n;
  std::complex<double> s = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double w = 0.5 - 0.5 * std::cos(kTwoPi * (i + 0.5) / n);
    s += w * (v[i] - mean) * std::polar(1.0, -kTwoPi * f * dx * i);
  }
  return std::norm(s);
}

// Frequency of the largest summed power over series in [f_lo, f_hi], refined parabolically.
double peak_frequency(const std::vector<std::vector<double>>& series, double dx, double f_lo,
                      double f_hi) {
  const int steps = 1200;
  std::vector<double> p(steps + 1, 0.0);
  for (int i = 0; i <= steps; ++i) {
    const double f = f_lo + (f_hi - f_lo) * i / steps;
    for (const auto& s : series) p[i] += power_at(s, dx, f);
  }
  int best = 1;
  for (int i = 1; i < steps; ++i)
    if (p[i] > p[best]) best = i;
  const double a = p[best - 1], b = p[best], c = p[best + 1];
  const double shift = 0.5 * (a - c) / (a - 2 * b + c);
  return f_lo + (f_hi - f_lo) * (best + shift) / steps;
}

ScanResult scan(Rig& r, const ScanJobSpec& job) {
  ScanRunner runner(*r.engine, *r.geometry);
  return runner.run(job);
}

TEST(LatticeImage, DidzTopographyShowsDimerAndRowPeriods) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  sp.seed = 21;
  RigOptions o;
  Rig r = testing::make_rig(std::make_shared<sim::Si100Surface>(sp), o);
  testing::engage(r, {0});
  ScanJobSpec job;
  job.tile_nm = 6.0;  // incommensurate with both periods
  job.pixels = 96;
  job.lines = 64;
  job.speed_nm_per_s = 15.0;
  const ScanResult res = scan(r, job);
  const ScanTile& t = res.tiles[0];
  ASSERT_TRUE(t.valid());
  const double dx = t.pixel_nm;
  for (const io::Image* img : {&t.forward.topography_nm, &t.backward.topography_nm}) {
    std::vector<std::vector<double>> rows, cols;
    for (Eigen::Index i = 0; i < img->rows(); ++i) {
      rows.emplace_back();
      for (Eigen::Index j = 0; j < img->cols(); ++j) rows.back().push_back((*img)(i, j));
    }
    for (Eigen::Index j = 0; j < img->cols(); ++j) {
      cols.emplace_back();
      for (Eigen::Index i = 0; i < img->rows(); ++i) cols.back().push_back((*img)(i, j));
    }
    const double f_along = peak_frequency(rows, dx, 1.6, 4.0);
    const double f_across = peak_frequency(cols, dx, 0.8, 2.0);
    const double want_along = 1.0 / sp.dimer_spacing_nm, want_across = 1.0 / sp.row_spacing_nm;
    std::printf("%s: along rows %.4f /nm (1/0.384 = %.4f), across %.4f /nm (1/0.768 = %.4f)\n",
                img == &t.forward.topography_nm ? "forward" : "backward", f_along, want_along,
                f_across, want_across);
    RecordProperty(img == &t.forward.topography_nm ? "f_along_fwd" : "f_along_bwd",
                   std::to_string(f_along));
    RecordProperty(img == &t.forward.topography_nm ? "f_across_fwd" : "f_across_bwd",
                   std::to_string(f_across));
    EXPECT_NEAR(f_along, want_along, 0.01 * want_along);
    EXPECT_NEAR(f_across, want_across, 0.02 * want_across);
  }
}

TEST(LatticeImage, SingleStepMeasuresOneAtomicLayer) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kSingleStraight;
  sp.single_step_x_nm = 0.0;
  sp.natural_db_fraction = 0.0;  // a DB or adsorbate on one terrace would bias its median
  sp.defect_density_per_nm2 = 0.0;
  RigOptions o;
  Rig r = testing::make_rig(std::make_shared<sim::Si100Surface>(sp), o);
  testing::engage(r, {0});
  ScanJobSpec job;
  job.tile_nm = 4.0;
  job.pixels = 32;
  job.lines = 24;
  job.speed_nm_per_s = 15.0;
  const ScanResult res = scan(r, job);
  const ScanTile& t = res.tiles[0];
  ASSERT_TRUE(t.valid());
  for (int d = 0; d < 2; ++d) {
    const io::Image& img = d == 0 ? t.forward.topography_nm : t.backward.topography_nm;
    const ScanTruth& tr = d == 0 ? t.truth_forward : t.truth_backward;
    std::vector<double> lo, hi;
    for (Eigen::Index i = 0; i < img.rows(); ++i)
      for (Eigen::Index j = 0; j < img.cols(); ++j) {
        const double x = tr.x_nm(i, j);
        if (x < -0.6) lo.push_back(img(i, j));
        if (x > 0.6) hi.push_back(img(i, j));
      }
    auto mean = [](const std::vector<double>& v) {
      double s = 0;
      for (double x : v) s += x;
      return s / v.size();
    };
    const double step = mean(hi) - mean(lo);
    std::printf("%s step %.4f nm (single layer %.4f nm, %zu + %zu pixels)\n",
                d ? "backward" : "forward", step, sp.step_height_nm, lo.size(), hi.size());
    RecordProperty(d ? "step_bwd_nm" : "step_fwd_nm", std::to_string(step));
    EXPECT_NEAR(step, sp.step_height_nm, 0.03 * sp.step_height_nm);
  }
}

// Local maxima of a profile whose position lies in [begin, end) (neighbours may lie outside).
int count_peaks(const std::vector<double>& v, int begin, int end, double prominence) {
  int n = 0;
  for (int i = std::max(begin, 1); i < std::min<int>(end, v.size() - 1); ++i) {
    if (!(v[i] > v[i - 1] && v[i] >= v[i + 1])) continue;
    // Prominence: the profile must fall by `prominence` on both sides before rising above v[i].
    double left = v[i], right = v[i];
    for (int j = i - 1; j >= 0 && v[j] <= v[i]; --j) left = std::min(left, v[j]);
    for (int j = i + 1; j < static_cast<int>(v.size()) && v[j] <= v[i]; ++j)
      right = std::min(right, v[j]);
    if (v[i] - left >= prominence && v[i] - right >= prominence) ++n;
  }
  return n;
}

TEST(LatticeImage, ElevenDimersAlongA4224nmProfileOnADimerRow) {
  sim::Si100Surface::Params sp;
  sp.steps = sim::Si100Surface::Steps::kNone;
  sp.seed = 8;
  RigOptions o;
  Rig r = testing::make_rig(std::make_shared<sim::Si100Surface>(sp), o);
  testing::engage(r, {0});
  ScanJobSpec job;
  job.pixels = 110;
  job.tile_nm = 110 * 0.048;  // 8 pixels per dimer, the 4.224 nm profile is 88 pixels
  job.lines = 16;             // 0.768 nm: one row period
  job.speed_nm_per_s = 10.0;
  const ScanResult res = scan(r, job);
  const ScanTile& t = res.tiles[0];
  ASSERT_TRUE(t.valid());
  const io::Image& img = t.forward.topography_nm;
  // The line on a row centre is the brightest one.
  Eigen::Index best = 0;
  for (Eigen::Index i = 1; i < img.rows(); ++i)
    if (img.row(i).mean() > img.row(best).mean()) best = i;
  std::vector<double> prof(img.row(best).data(), img.row(best).data() + img.cols());
  // Peak threshold from the interquartile range (0.71 of the p-p of a sinusoid), so a dangling
  // bond on the line does not set the scale.
  std::vector<double> sorted = prof;
  std::sort(sorted.begin(), sorted.end());
  const double range = sorted[3 * sorted.size() / 4] - sorted[sorted.size() / 4];
  const int window = static_cast<int>(std::lround(4.224 / t.pixel_nm));
  std::printf("profile on line %ld (y = %.3f nm), IQR %.1f pm, window %d px:",
              static_cast<long>(best), t.truth_forward.y_nm(best, 0), range * 1e3, window);
  // Windows on clean row only (as one picks a profile): no dangling bond or defect under it.
  const double lattice_max_nm = sp.row_corrugation_nm + sp.dimer_corrugation_nm;
  int min_peaks = 1000, max_peaks = 0, windows = 0;
  for (int start = 0; start + window <= static_cast<int>(prof.size()); start += 2) {
    const auto truth = t.truth_forward.height_nm.row(best).segment(start, window);
    if (truth.maxCoeff() > lattice_max_nm + 0.005 || truth.minCoeff() < -lattice_max_nm - 0.005)
      continue;
    ++windows;
    const int n = count_peaks(prof, start, start + window, 0.35 * range);
    min_peaks = std::min(min_peaks, n);
    max_peaks = std::max(max_peaks, n);
  }
  std::printf(" %d..%d peaks over %d clean 4.224 nm windows\n", min_peaks, max_peaks, windows);
  ASSERT_GE(windows, 5);
  if (getenv("DUMP"))
    for (std::size_t i = 0; i < prof.size(); ++i)
      std::printf("%zu %.4f %.4f\n", i, prof[i], t.truth_forward.height_nm(best, i));
  RecordProperty("peaks_min", min_peaks);
  RecordProperty("peaks_max", max_peaks);
  EXPECT_EQ(min_peaks, 11);
  EXPECT_EQ(max_peaks, 11);
}

}  // namespace
}  // namespace stmarray::scan
