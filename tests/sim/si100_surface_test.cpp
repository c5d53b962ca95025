// Si(100)-2x1:H surface: lattice periodicity (FFT), steps, dimer maxima, dangling bonds,
// phi-sigma correlation, determinism far from the origin, locality of lithography, cost.

#include "sim/si100_surface.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <complex>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <stdexcept>
#include <vector>

#include "sim/lattice_hash.hpp"
#include "sim/surface_cache.hpp"
#include "sim/units.hpp"

namespace stmarray::sim {
namespace {

using Steps = Si100Surface::Steps;

Si100Surface::Params clean_params() {
  Si100Surface::Params p;
  p.steps = Steps::kNone;
  p.natural_db_fraction = 0.0;
  p.defect_density_per_nm2 = 0.0;
  return p;
}

// |F(kx, 0)| and |F(0, ky)| of a mean-removed N x N height grid (separable DFT); returns the
// bins of the largest nonzero-frequency component along each axis.
struct AxisPeaks {
  int kx_bin = 0;
  int ky_bin = 0;
};
AxisPeaks fft_axis_peaks(const Si100Surface& s, double x0, double y0, double length_nm, int n) {
  std::vector<double> h(static_cast<std::size_t>(n * n));
  double mean = 0.0;
  for (int iy = 0; iy < n; ++iy)
    for (int ix = 0; ix < n; ++ix) {
      const double v = s.sample(x0 + length_nm * ix / n, y0 + length_nm * iy / n).height_nm;
      h[static_cast<std::size_t>(iy * n + ix)] = v;
      mean += v;
    }
  mean /= n * n;
  std::vector<std::complex<double>> tw(static_cast<std::size_t>(n));
  for (int k = 0; k < n; ++k) tw[static_cast<std::size_t>(k)] = std::polar(1.0, -kTwoPi * k / n);
  // Full 2-D DFT, rows then columns.
  std::vector<std::complex<double>> rows(static_cast<std::size_t>(n * n));
  for (int iy = 0; iy < n; ++iy)
    for (int kx = 0; kx < n; ++kx) {
      std::complex<double> acc = 0.0;
      for (int ix = 0; ix < n; ++ix)
        acc += (h[static_cast<std::size_t>(iy * n + ix)] - mean) *
               tw[static_cast<std::size_t>((kx * ix) % n)];
      rows[static_cast<std::size_t>(iy * n + kx)] = acc;
    }
  auto spectrum = [&](int kx, int ky) {
    std::complex<double> acc = 0.0;
    for (int iy = 0; iy < n; ++iy)
      acc +=
          rows[static_cast<std::size_t>(iy * n + kx)] * tw[static_cast<std::size_t>((ky * iy) % n)];
    return std::abs(acc);
  };
  AxisPeaks out;
  double best_x = -1, best_y = -1;
  for (int k = 1; k < n / 2; ++k) {
    const double ax = spectrum(k, 0), ay = spectrum(0, k);
    if (ax > best_x) best_x = ax, out.kx_bin = k;
    if (ay > best_y) best_y = ay, out.ky_bin = k;
  }
  return out;
}

TEST(Si100Surface, DimerRowFftPeaksOnBothTerraceOrientations) {
  const double length_nm = 25.0;  // not commensurate with the lattice on purpose
  const int n = 256;              // 0.098 nm spacing: Nyquist 5.1 / nm
  const double along = length_nm / 0.384, across = length_nm / 0.768;  // expected bins
  {
    const Si100Surface s(clean_params());  // terrace 0: rows along x
    const AxisPeaks pk = fft_axis_peaks(s, 0.0, 0.0, length_nm, n);
    std::printf("terrace 0: kx peak bin %d (expect %.2f), ky peak bin %d (expect %.2f)\n",
                pk.kx_bin, along, pk.ky_bin, across);
    EXPECT_LE(std::abs(pk.kx_bin - along), 1.0);
    EXPECT_LE(std::abs(pk.ky_bin - across), 1.0);
  }
  {
    Si100Surface::Params p = clean_params();
    p.steps = Steps::kSingleStraight;
    p.single_step_x_nm = -100.0;  // all of the grid on terrace 1: rows along y
    const Si100Surface s(p);
    ASSERT_EQ(s.terrace_at(3.0, 3.0), 1);
    const AxisPeaks pk = fft_axis_peaks(s, 0.0, 0.0, length_nm, n);
    std::printf("terrace 1: kx peak bin %d (expect %.2f), ky peak bin %d (expect %.2f)\n",
                pk.kx_bin, across, pk.ky_bin, along);
    EXPECT_LE(std::abs(pk.kx_bin - across), 1.0);
    EXPECT_LE(std::abs(pk.ky_bin - along), 1.0);
  }
  {
    // Same spectrum 1e5 nm from the origin: the phase reduction in turns keeps the lattice exact.
    const Si100Surface s(clean_params());
    const AxisPeaks pk = fft_axis_peaks(s, 1.0e5 + 0.1234, -1.0e5 + 0.567, length_nm, n);
    std::printf("terrace 0 at (1e5, -1e5) nm: kx bin %d, ky bin %d\n", pk.kx_bin, pk.ky_bin);
    EXPECT_LE(std::abs(pk.kx_bin - along), 1.0);
    EXPECT_LE(std::abs(pk.ky_bin - across), 1.0);
    // And the lattice is periodic there to sub-femtometre precision.
    const double x = 1.0e5 + 0.3, y = -1.0e5 + 0.2;
    EXPECT_NEAR(s.sample(x, y).height_nm, s.sample(x + 7 * 0.384, y + 3 * 0.768).height_nm, 1e-9);
  }
}

double median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
  return v[v.size() / 2];
}

TEST(Si100Surface, SingleStepMeasures0136nmFromTerraceMedians) {
  Si100Surface::Params p;  // default DBs and defects present
  p.steps = Steps::kSingleStraight;
  p.single_step_x_nm = 10.0;
  p.seed = 11;
  const Si100Surface s(p);
  // Two regions of 10 x 10 cells each, >= 1.5 nm from the edge, on the same sampling grid
  // phase so both orientations contribute the same distribution of lattice heights.
  const double side_nm = 10 * 0.768, dx = 0.768 / 16;
  std::vector<double> lo, hi;
  for (int iy = 0; iy < 160; ++iy)
    for (int ix = 0; ix < 160; ++ix) {
      lo.push_back(s.sample(1 * 0.768 + ix * dx, iy * dx).height_nm);   // x in [0.77, 8.45)
      hi.push_back(s.sample(15 * 0.768 + ix * dx, iy * dx).height_nm);  // x in [11.52, 19.2)
    }
  ASSERT_NEAR(side_nm, 160 * dx, 1e-12);
  const double step = median(hi) - median(lo);
  std::printf("single step: median difference %.5f nm (expect 0.136)\n", step);
  EXPECT_NEAR(step, 0.136, 0.01 * 0.136);
  // Rows turn 90 degrees across it.
  EXPECT_EQ(s.terrace_at(9.0, 0.0), 0);
  EXPECT_EQ(s.terrace_at(11.0, 0.0), 1);
  EXPECT_TRUE(Si100Surface::rows_along_x(0));
  EXPECT_FALSE(Si100Surface::rows_along_x(1));
  // Continuous across the edge: no jump between samples 5 pm apart.
  double max_jump = 0.0;
  for (double x = 9.0; x < 11.0; x += 0.005)
    max_jump = std::max(max_jump,
                        std::abs(s.sample(x + 0.005, 1.0).height_nm - s.sample(x, 1.0).height_nm));
  std::printf("single step: largest height change over 5 pm: %.4f nm\n", max_jump);
  EXPECT_LT(max_jump, 0.01);
}

TEST(Si100Surface, VicinalStaircaseTerracesAre0136nmApartAndLevelledHeightsStayBounded) {
  Si100Surface::Params p;
  p.level_mean_plane = false;
  p.seed = 5;
  const Si100Surface s(p);
  // Medians over bands in the middle of terraces 0..4 (edges run along y, meander <= 2.5 nm).
  std::vector<double> medians;
  for (int n = 0; n < 5; ++n) {
    // 10 x 40 lattice cells on one sampling phase (see the single-step test).
    std::vector<double> band;
    const double x0 = 0.768 * std::ceil((n * 40.0 + 10.0) / 0.768), dx = 0.768 / 16;
    for (int iy = 0; iy < 640; ++iy)
      for (int ix = 0; ix < 160; ++ix) band.push_back(s.sample(x0 + ix * dx, iy * dx).height_nm);
    EXPECT_EQ(s.terrace_at(n * 40.0 + 12.0, 5.0), n);
    medians.push_back(median(band));
  }
  for (int n = 1; n < 5; ++n) {
    const double d =
        medians[static_cast<std::size_t>(n)] - medians[static_cast<std::size_t>(n - 1)];
    std::printf("vicinal: terrace %d - %d median step %.5f nm\n", n, n - 1, d);
    EXPECT_NEAR(d, 0.136, 0.01 * 0.136);
  }

  // Levelled (default): heights bounded across a 2e5 nm square; unlevelled grows with the
  // terrace index (n * 0.136 nm at n ~ 2500).
  const Si100Surface levelled(Si100Surface::Params{});
  double h_max = 0.0;
  for (int i = 0; i < 2000; ++i) {
    const double x = -1e5 + 2e5 * unit_from_hash(mix64(i)),
                 y = -1e5 + 2e5 * unit_from_hash(mix64(i + 7777));
    h_max = std::max(h_max, std::abs(levelled.sample(x, y).height_nm));
  }
  std::printf("levelled vicinal: max |h| over 2000 points in a 2e5 nm square: %.3f nm\n", h_max);
  EXPECT_LT(h_max, 0.136 * 1.1 + 0.05 + 0.2 + 0.12);
  EXPECT_NEAR(s.sample(1e5 + 10.0, 0.0).height_nm, 2500 * 0.136, 0.3);

  // Edge shape: rough S_B edges (rows of the upper terrace across the edge) and smooth S_A.
  auto edge_x = [&](std::int64_t edge, double y) {
    double lo = edge * 40.0 - 10, hi = edge * 40.0 + 10;
    for (int it = 0; it < 60; ++it) {
      const double mid = 0.5 * (lo + hi);
      (s.terrace_at(mid, y) >= edge ? hi : lo) = mid;
    }
    return 0.5 * (lo + hi);
  };
  double sb_range[2] = {1e9, -1e9}, sa_range[2] = {1e9, -1e9};
  for (double y = 0; y < 200; y += 0.5) {
    const double e2 = edge_x(2, y) - 80.0, e3 = edge_x(3, y) - 120.0;  // edge 2: S_B, edge 3: S_A
    sb_range[0] = std::min(sb_range[0], e2), sb_range[1] = std::max(sb_range[1], e2);
    sa_range[0] = std::min(sa_range[0], e3), sa_range[1] = std::max(sa_range[1], e3);
  }
  std::printf("edge meander peak-to-peak over 200 nm: S_B %.2f nm, S_A %.2f nm\n",
              sb_range[1] - sb_range[0], sa_range[1] - sa_range[0]);
  EXPECT_GT(sb_range[1] - sb_range[0], 2.0);
  EXPECT_LE(sb_range[1] - sb_range[0], 2 * 2.5 + 1e-6);
  EXPECT_LE(sa_range[1] - sa_range[0], 2 * 0.6 + 1e-6);
}

int count_maxima(const std::vector<double>& v) {
  int n = 0;
  for (std::size_t i = 1; i + 1 < v.size(); ++i)
    if (v[i] > v[i - 1] && v[i] >= v[i + 1]) ++n;
  return n;
}

TEST(Si100Surface, ElevenMaximaAlong4224nmOfADimerRow) {
  const Si100Surface s(clean_params());
  // Along the centre of row r = 3 (y = 3 * 0.768), starting between two dimers.
  const double x0 = 10 * 0.384 + 0.192, y = 3 * 0.768;
  std::vector<double> prof;
  for (double x = x0; x <= x0 + 4.224 + 1e-9; x += 0.002) prof.push_back(s.sample(x, y).height_nm);
  const int maxima = count_maxima(prof);
  const auto [mn, mx] = std::minmax_element(prof.begin(), prof.end());
  std::printf("along row: %d maxima over 4.224 nm, corrugation %.1f pm peak-to-peak\n", maxima,
              1e3 * (*mx - *mn));
  EXPECT_EQ(maxima, 11);
  EXPECT_GT(*mx - *mn, 0.010);
  EXPECT_LT(*mx - *mn, 0.100);
  // Across rows: maxima on the row centres, 0.768 nm apart.
  std::vector<double> across;
  for (double yy = 0.384; yy <= 0.384 + 5 * 0.768 + 1e-9; yy += 0.002)
    across.push_back(s.sample(x0 + 0.192, yy).height_nm);
  const auto [amn, amx] = std::minmax_element(across.begin(), across.end());
  std::printf("across rows: %d maxima over 5 row spacings, corrugation %.1f pm\n",
              count_maxima(across), 1e3 * (*amx - *amn));
  EXPECT_EQ(count_maxima(across), 5);
  EXPECT_GT(*amx - *amn, 0.010);
  EXPECT_LT(*amx - *amn, 0.100);
}

TEST(Si100Surface, DepassivatedSiteIsBrightWithHalfBarrierAndHigherConductanceLocally) {
  Si100Surface s(clean_params());
  const SiteId id = s.nearest_site(5.1, 4.9);
  ASSERT_TRUE(s.site_exists(id));
  ASSERT_TRUE(s.is_passivated(id));
  const auto pos = s.site_position(id);
  EXPECT_NEAR(std::hypot(pos.x_nm - 5.1, pos.y_nm - 4.9), 0.0, 0.3);
  // The other H of the same dimer sits 0.23 nm across the row.
  SiteId partner = id;
  partner.side = 1 - id.side;
  const auto pp = s.site_position(partner);
  EXPECT_NEAR(std::hypot(pp.x_nm - pos.x_nm, pp.y_nm - pos.y_nm), 0.23, 1e-12);

  // Fields on a grid around the site, before and after.
  const int n = 121;
  const double half = 3.0, dx = 2 * half / (n - 1);
  std::vector<SurfaceSample> before;
  for (int i = 0; i < n * n; ++i)
    before.push_back(s.sample(pos.x_nm - half + dx * (i % n), pos.y_nm - half + dx * (i / n)));
  const SurfaceSample c0 = s.sample(pos.x_nm, pos.y_nm);
  const std::uint64_t gen0 = s.occupancy_generation();
  EXPECT_TRUE(s.depassivate(id));
  EXPECT_FALSE(s.depassivate(id));  // already gone
  EXPECT_FALSE(s.is_passivated(id));
  EXPECT_TRUE(s.is_passivated(partner));
  EXPECT_GT(s.occupancy_generation(), gen0);
  EXPECT_EQ(s.depassivated_count(), 1u);
  const SurfaceSample c1 = s.sample(pos.x_nm, pos.y_nm);
  std::printf("DB centre: dh %.4f nm, phi %.4f -> %.4f eV (x%.3f), sigma x%.3f\n",
              c1.height_nm - c0.height_nm, c0.barrier_eV, c1.barrier_eV,
              c1.barrier_eV / c0.barrier_eV, c1.conductance_S / c0.conductance_S);
  EXPECT_NEAR(c1.height_nm - c0.height_nm, 0.12, 1e-12);
  EXPECT_NEAR(c1.barrier_eV / c0.barrier_eV, 0.5, 1e-12);
  EXPECT_NEAR(c1.conductance_S / c0.conductance_S, 2.0, 1e-12);

  double max_change_outside = 0.0, max_change_inside = 0.0, fwhm_area = 0.0;
  for (int i = 0; i < n * n; ++i) {
    const double x = pos.x_nm - half + dx * (i % n), y = pos.y_nm - half + dx * (i / n);
    const SurfaceSample a = s.sample(x, y);
    const SurfaceSample& b = before[static_cast<std::size_t>(i)];
    const double change =
        std::max({std::abs(a.height_nm - b.height_nm), std::abs(a.barrier_eV - b.barrier_eV),
                  std::abs(a.conductance_S - b.conductance_S) * 1e4});
    const double r = std::hypot(x - pos.x_nm, y - pos.y_nm);
    if (r >= 0.53)
      max_change_outside = std::max(max_change_outside, change);
    else
      max_change_inside = std::max(max_change_inside, change);
    if (a.height_nm - b.height_nm > 0.06) fwhm_area += dx * dx;
  }
  const double fwhm = 2 * std::sqrt(fwhm_area / kPi);
  std::printf("DB: change beyond 0.53 nm %.3g, inside %.3g; bump FWHM %.3f nm\n",
              max_change_outside, max_change_inside, fwhm);
  EXPECT_EQ(max_change_outside, 0.0);
  EXPECT_GT(max_change_inside, 0.1);
  EXPECT_NEAR(fwhm, 0.42, 0.03);

  // A written line saturates (union coverage) instead of piling up: phi stays > 0.
  for (int j = -5; j <= 5; ++j)
    for (int side = 0; side < 2; ++side) s.depassivate({id.terrace, id.row, id.dimer + j, side});
  const SurfaceSample line = s.sample(pos.x_nm + 0.192, pos.y_nm);
  EXPECT_GT(line.barrier_eV, 0.45 * 2.0 * 0.95);
  EXPECT_LT(line.height_nm - c0.height_nm, 0.12 + 0.05);

  s.clear_lithography();
  EXPECT_TRUE(s.is_passivated(id));
  EXPECT_EQ(s.sample(pos.x_nm, pos.y_nm).height_nm, c0.height_nm);

  EXPECT_THROW(s.depassivate({0, 0, 0, 2}), std::invalid_argument);
}

TEST(Si100Surface, NaturalDanglingBondsHaveTheRequestedFractionNearAndFar) {
  Si100Surface::Params p;
  p.natural_db_fraction = 0.02;
  p.seed = 3;
  const Si100Surface s(p);
  Si100Surface::Params p0 = p;
  p0.natural_db_fraction = 0.0;
  const Si100Surface ref(p0);  // same lattice, no natural DBs
  std::vector<SiteId> sites;
  for (const auto& [x, y] : {std::pair{15.0, 15.0}, std::pair{1.0e5 + 15.0, -1.0e5 + 3.0}}) {
    s.sites_near(x, y, 30.0, sites);
    int dbs = 0;
    double ratio_sum = 0.0;
    int ratio_n = 0;
    for (const SiteId& id : sites) {
      if (!s.is_natural_dangling_bond(id)) continue;
      ++dbs;
      EXPECT_FALSE(s.is_passivated(id));
      const auto q = s.site_position(id);
      ratio_sum += s.sample(q.x_nm, q.y_nm).barrier_eV / ref.sample(q.x_nm, q.y_nm).barrier_eV;
      ++ratio_n;
    }
    const double frac = double(dbs) / double(sites.size());
    std::printf(
        "natural DBs around (%.0f, %.0f): %d of %zu sites = %.4f (expect 0.02); "
        "mean phi ratio at them %.3f\n",
        x, y, dbs, sites.size(), frac, ratio_sum / ratio_n);
    EXPECT_NEAR(frac, 0.02, 0.003);
    EXPECT_NEAR(ratio_sum / ratio_n, 0.5, 0.03);
    // H site density 6.78e14 / cm^2 = 6.78 / nm^2.
    EXPECT_NEAR(double(sites.size()) / (kPi * 900.0), 6.78, 0.1);
  }
}

double correlation(const std::vector<double>& a, const std::vector<double>& b) {
  double ma = 0, mb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) ma += a[i], mb += b[i];
  ma /= a.size(), mb /= b.size();
  double sab = 0, saa = 0, sbb = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    sab += (a[i] - ma) * (b[i] - mb);
    saa += (a[i] - ma) * (a[i] - ma);
    sbb += (b[i] - mb) * (b[i] - mb);
  }
  return sab / std::sqrt(saa * sbb);
}

struct FieldStats {
  double corr_phi_sigma = 0, rel_rms_phi = 0, rel_rms_sigma = 0, corr_h_phi = 0;
};
FieldStats field_stats(const Si100Surface& s, double x0, double y0, double side, double dx) {
  std::vector<double> h, phi, sig;
  for (double y = y0; y < y0 + side; y += dx)
    for (double x = x0; x < x0 + side; x += dx) {
      const SurfaceSample v = s.sample(x, y);
      h.push_back(v.height_nm), phi.push_back(v.barrier_eV), sig.push_back(v.conductance_S);
    }
  auto rel_rms = [](const std::vector<double>& v) {
    double m = 0, q = 0;
    for (double e : v) m += e;
    m /= v.size();
    for (double e : v) q += (e - m) * (e - m);
    return std::sqrt(q / v.size()) / m;
  };
  FieldStats st;
  st.rel_rms_phi = rel_rms(phi);
  st.rel_rms_sigma = rel_rms(sig);
  if (st.rel_rms_phi > 0 && st.rel_rms_sigma > 0) st.corr_phi_sigma = correlation(phi, sig);
  if (st.rel_rms_phi > 0) st.corr_h_phi = correlation(h, phi);
  return st;
}

TEST(Si100Surface, PhiSigmaCorrelationFollowsTheParameter) {
  for (const double rho : {-1.0, -0.5, 0.0, 0.5, 1.0}) {
    Si100Surface::Params p = clean_params();
    p.phi_sigma_correlation = rho;
    const FieldStats st = field_stats(Si100Surface(p), 0.0, 0.0, 12.288, 0.048);
    std::printf("rho %+.1f: corr(phi, sigma) %+.4f, rms phi %.4f, rms sigma %.4f\n", rho,
                st.corr_phi_sigma, st.rel_rms_phi, st.rel_rms_sigma);
    EXPECT_NEAR(st.corr_phi_sigma, rho, 0.03);
    EXPECT_NEAR(st.rel_rms_phi, 0.02, 0.001);
    EXPECT_NEAR(st.rel_rms_sigma, 0.02, 0.001);
    if (rho == -1.0) {
      EXPECT_LT(st.corr_phi_sigma, -0.99);
      EXPECT_LT(st.corr_h_phi, -0.9);  // the bright dimers have the lower barrier
    }
  }
  // With long-wave textures, over a larger area the correlation still follows.
  Si100Surface::Params p = clean_params();
  p.long_wave_fraction = 0.5;
  p.long_wave_max_nm = 10.0;
  for (const double rho : {-1.0, 0.0}) {
    p.phi_sigma_correlation = rho;
    const FieldStats st = field_stats(Si100Surface(p), 0.0, 0.0, 100.0, 0.2);
    std::printf("long-wave 0.5, rho %+.1f: corr %+.4f, rms phi %.4f\n", rho, st.corr_phi_sigma,
                st.rel_rms_phi);
    EXPECT_NEAR(st.corr_phi_sigma, rho, 0.1);
    EXPECT_NEAR(st.rel_rms_phi, 0.02, 0.004);
  }
}

TEST(Si100Surface, PhiAloneAndSigmaAloneModes) {
  Si100Surface::Params p = clean_params();
  p.conductance_rel_rms = 0.0;
  p.barrier_rel_rms = 0.03;
  FieldStats st = field_stats(Si100Surface(p), 0.0, 0.0, 6.144, 0.048);
  std::printf("phi alone: rms phi %.4f, rms sigma %.3g\n", st.rel_rms_phi, st.rel_rms_sigma);
  EXPECT_NEAR(st.rel_rms_phi, 0.03, 0.0015);
  EXPECT_LT(st.rel_rms_sigma, 1e-12);  // constant up to the rounding of the mean
  p.conductance_rel_rms = 0.03;
  p.barrier_rel_rms = 0.0;
  st = field_stats(Si100Surface(p), 0.0, 0.0, 6.144, 0.048);
  std::printf("sigma alone: rms phi %.3g, rms sigma %.4f\n", st.rel_rms_phi, st.rel_rms_sigma);
  EXPECT_LT(st.rel_rms_phi, 1e-12);
  EXPECT_NEAR(st.rel_rms_sigma, 0.03, 0.0015);
  // Smooth on the lattice scale: largest change of phi/phi0 between points 10 pm apart.
  p.barrier_rel_rms = 0.03;
  const Si100Surface s(p);
  double max_step = 0.0;
  for (double x = 0; x < 3.0; x += 0.01)
    max_step = std::max(
        max_step, std::abs(s.sample(x + 0.01, 0.3).barrier_eV - s.sample(x, 0.3).barrier_eV) / 2.0);
  std::printf("phi/phi0 change over 10 pm: max %.2g\n", max_step);
  EXPECT_LT(max_step, 0.005);
}

TEST(Si100Surface, SameSeedIsBitIdenticalAnywhere) {
  Si100Surface::Params p;
  p.long_wave_fraction = 0.3;
  p.natural_db_fraction = 0.05;
  p.defect_density_per_nm2 = 0.02;
  p.seed = 1234;
  const Si100Surface a(p), b(p);
  Si100Surface::Params q = p;
  q.seed = 1235;
  const Si100Surface c(q);
  int differ = 0;
  for (int i = 0; i < 20000; ++i) {
    const double x = -1e5 + 2e5 * unit_from_hash(mix64(3 * i)),
                 y = -1e5 + 2e5 * unit_from_hash(mix64(3 * i + 1));
    const SurfaceSample sa = a.sample(x, y), sb = b.sample(x, y), sc = c.sample(x, y);
    ASSERT_EQ(std::memcmp(&sa, &sb, sizeof sa), 0) << "at " << x << ", " << y;
    ASSERT_TRUE(std::isfinite(sa.height_nm) && sa.barrier_eV > 0 && sa.conductance_S > 0);
    if (sa.height_nm != sc.height_nm) ++differ;
  }
  EXPECT_GT(differ, 1000);  // another seed: other DBs, defects, meanders, textures
}

TEST(Si100Surface, SitesNearReturnsExistingSitesWithinTheRadiusAcrossEdges) {
  const Si100Surface s(Si100Surface::Params{});
  // A disc straddling the edge between terraces 0 and 1 (near x = 40 nm).
  const double x0 = 40.0, y0 = 3.0, r = 4.0;
  const std::vector<SiteId> sites = s.sites_near(x0, y0, r);
  int on0 = 0, on1 = 0;
  for (const SiteId& id : sites) {
    ASSERT_TRUE(s.site_exists(id));
    const auto q = s.site_position(id);
    ASSERT_LE(std::hypot(q.x_nm - x0, q.y_nm - y0), r + 1e-12);
    (id.terrace == 0 ? on0 : on1)++;
  }
  std::printf(
      "sites within 4 nm of an edge point: %zu (%d on terrace 0, %d on 1), density %.3f/nm^2\n",
      sites.size(), on0, on1, sites.size() / (kPi * r * r));
  EXPECT_GT(on0, 20);
  EXPECT_GT(on1, 20);
  EXPECT_NEAR(sites.size() / (kPi * r * r), 6.78, 0.5);
  EXPECT_THROW(s.sites_near(0, 0, 100.0), std::invalid_argument);
}

TEST(Si100Surface, RejectsInvalidParameters) {
  Si100Surface::Params p;
  p.phi_sigma_correlation = -1.5;
  EXPECT_THROW(Si100Surface{p}, std::invalid_argument);
  p = {};
  p.terrace_width_nm = 5.0;  // narrower than the meander and feature margins allow
  EXPECT_THROW(Si100Surface{p}, std::invalid_argument);
  p = {};
  p.barrier_rel_rms = 0.5;
  EXPECT_THROW(Si100Surface{p}, std::invalid_argument);
  p = {};
  p.natural_db_fraction = -0.1;
  EXPECT_THROW(Si100Surface{p}, std::invalid_argument);
  const Si100Surface s(Si100Surface::Params{});
}

// Process CPU time (other engineers share the machine: wall time would count their work).
double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

TEST(Si100Surface, SampleCostPerPoint) {
  const Si100Surface s(Si100Surface::Params{});
  const int n = 200000;
  std::vector<double> xs(n), ys(n);
  for (int i = 0; i < n; ++i) {
    xs[static_cast<std::size_t>(i)] = -1e5 + 2e5 * unit_from_hash(mix64(2 * i));
    ys[static_cast<std::size_t>(i)] = -1e5 + 2e5 * unit_from_hash(mix64(2 * i + 1));
  }
  double sink = 0.0, ns_random = 1e300;
  for (int rep = 0; rep < 3; ++rep) {
    const double t0 = cpu_seconds();
    for (int i = 0; i < n; ++i)
      sink += s.sample(xs[static_cast<std::size_t>(i)], ys[static_cast<std::size_t>(i)]).height_nm;
    ns_random = std::min(ns_random, (cpu_seconds() - t0) * 1e9 / n);
  }

  // 1024 tips 100 um apart, each scanning along x at 100 nm/s at 100 kHz (1 pm per sample).
  const int tips = 1024, steps = 300;
  Eigen::ArrayXd x(tips), y(tips), h(tips), phi(tips), sig(tips);
  Si100SurfaceCache cache(s, {1.0, tips});
  double ns_many[2] = {1e300, 1e300};
  for (int rep = 0; rep < 3; ++rep)
    for (int pass = 0; pass < 2; ++pass) {
      const Surface& surf = pass == 0 ? static_cast<const Surface&>(s) : cache;
      const double t0 = cpu_seconds();
      for (int step = 0; step < steps; ++step) {
        for (int k = 0; k < tips; ++k) {
          x[k] = (k % 32) * 1.0e5 + 5.0 + 1e-3 * (rep * steps + step);
          y[k] = (k / 32) * 1.0e5 + 5.0;
        }
        surf.sample_many(x, y, h, phi, sig);
        sink += h[step % tips];
      }
      ns_many[pass] = std::min(ns_many[pass], (cpu_seconds() - t0) * 1e9 / (double(tips) * steps));
    }
  std::printf(
      "Si100Surface::sample(): %.1f ns per point (random points in a 2e5 nm square)\n"
      "sample_many, 1024 scanning tips: direct %.1f ns, Si100SurfaceCache %.1f ns per tip "
      "sample; cache rebuilds %llu (sink %g)\n",
      ns_random, ns_many[0], ns_many[1], static_cast<unsigned long long>(cache.stats().rebuilds),
      sink);
  // Loose bounds: a shared 2-core machine; the figures above are what to read.
  EXPECT_LT(ns_random, 2000.0);
  EXPECT_LT(ns_many[1], ns_many[0]);
}

}  // namespace
}  // namespace stmarray::sim
