#include "core/stitch/synthetic_lattice.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>
#include <string>
#include <thread>

namespace stmarray::stitch {

namespace {

std::uint64_t mix64(std::uint64_t z) {
  z += 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

double site_uniform(long i, long j, int terrace, std::uint64_t seed) {
  std::uint64_t h = mix64(seed ^ 0x5171e5ull);
  h = mix64(h ^ static_cast<std::uint64_t>(i));
  h = mix64(h ^ static_cast<std::uint64_t>(j));
  h = mix64(h ^ static_cast<std::uint64_t>(terrace));
  return static_cast<double>(h >> 11) * 0x1.0p-53;
}

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("SyntheticLatticeParams: " + what);
}

}  // namespace

SyntheticSurface::SyntheticSurface(const SyntheticLatticeParams& p) : p_(p) {
  require(p.dimer_spacing_nm > 0 && p.row_spacing_nm > 0, "lattice spacings must be positive");
  require(p.bump_sigma_nm > 0 && p.dangling_bond_sigma_nm > 0 && p.step_width_nm > 0,
          "bump and step widths must be positive");
  require(p.vacancy_fraction >= 0 && p.dangling_bond_fraction >= 0 &&
              p.vacancy_fraction + p.dangling_bond_fraction < 1,
          "defect fractions must be ≥ 0 with a sum below 1");
  std::sort(p_.step_x_nm.begin(), p_.step_x_nm.end());
}

int SyntheticSurface::terrace(double x_nm) const noexcept {
  return static_cast<int>(std::upper_bound(p_.step_x_nm.begin(), p_.step_x_nm.end(), x_nm) -
                          p_.step_x_nm.begin());
}

double SyntheticSurface::steps_nm(double x_nm) const noexcept {
  double h = 0;
  const double k = 1.0 / (std::sqrt(2.0) * p_.step_width_nm);
  for (double xs : p_.step_x_nm) h += 0.5 * (1.0 + std::erf((x_nm - xs) * k));
  return h * p_.step_height_nm;
}

double SyntheticSurface::lattice_nm(double x_nm, double y_nm) const noexcept {
  // cross-fade between the lattices of the two terraces nearest to x across the step edge
  const int n = terrace(x_nm);
  const double k = 1.0 / (std::sqrt(2.0) * p_.step_width_nm);
  for (int m : {n - 1, n}) {
    if (m < 0 || m >= static_cast<int>(p_.step_x_nm.size())) continue;
    const double d = x_nm - p_.step_x_nm[m];
    if (std::abs(d) < 4 * p_.step_width_nm) {
      const double w_up = 0.5 * (1.0 + std::erf(d * k));
      return (1 - w_up) * lattice_on(m, x_nm, y_nm) + w_up * lattice_on(m + 1, x_nm, y_nm);
    }
  }
  return lattice_on(n, x_nm, y_nm);
}

double SyntheticSurface::lattice_on(int n, double x_nm, double y_nm) const noexcept {
  const bool turned = p_.rows_turn_at_steps && (n % 2 == 1);
  const double X = turned ? y_nm : x_nm, Y = turned ? x_nm : y_nm;
  const double a = p_.dimer_spacing_nm, b = p_.row_spacing_nm, half = 0.5 * p_.h_separation_nm;
  const long i0 = std::lround(X / a), j0 = std::lround(Y / b);
  const double k_bump = -0.5 / (p_.bump_sigma_nm * p_.bump_sigma_nm);
  const double k_db = -0.5 / (p_.dangling_bond_sigma_nm * p_.dangling_bond_sigma_nm);
  double h = 0;
  for (long j = j0 - 1; j <= j0 + 1; ++j) {
    for (long i = i0 - 1; i <= i0 + 1; ++i) {
      const double u = site_uniform(i, j, n, p_.seed);
      if (u < p_.vacancy_fraction) continue;  // missing dimer
      const double dx = X - i * a;
      const double dy0 = Y - j * b;
      const double e_plus = std::exp(k_bump * (dx * dx + (dy0 - half) * (dy0 - half)));
      const double e_minus = std::exp(k_bump * (dx * dx + (dy0 + half) * (dy0 + half)));
      if (u < p_.vacancy_fraction + p_.dangling_bond_fraction) {
        // dangling bond on the + or − H site (decided by the same draw)
        const bool plus = u < p_.vacancy_fraction + 0.5 * p_.dangling_bond_fraction;
        const double dyd = plus ? dy0 - half : dy0 + half;
        h += p_.corrugation_nm * (plus ? e_minus : e_plus) +
             p_.dangling_bond_height_nm * std::exp(k_db * (dx * dx + dyd * dyd));
      } else {
        h += p_.corrugation_nm * (e_plus + e_minus);
      }
    }
  }
  return h;
}

double SyntheticSurface::height_nm(double x_nm, double y_nm) const noexcept {
  return lattice_nm(x_nm, y_nm) + steps_nm(x_nm);
}

SyntheticTiles make_synthetic_tiles(const SyntheticLatticeParams& p) {
  require(p.tips_x > 0 && p.tips_y > 0 && p.tiles_per_tip_x > 0 && p.tiles_per_tip_y > 0,
          "tip and tile counts must be positive");
  require(p.tile_cols >= 16 && p.tile_rows >= 16, "tiles need at least 16x16 pixels");
  require(p.pixel_nm > 0, "pixel_nm must be positive");
  require(p.overlap_fraction > 0 && p.overlap_fraction <= 0.5,
          "overlap_fraction must be in (0, 0.5]");
  require(p.noise_nm >= 0 && p.drift_px >= 0, "noise and drift must be ≥ 0");
  const SyntheticSurface surface(p);

  const int nx = p.tips_x * p.tiles_per_tip_x, ny = p.tips_y * p.tiles_per_tip_y;
  const double step_x = (1 - p.overlap_fraction) * p.tile_cols * p.pixel_nm;
  const double step_y = (1 - p.overlap_fraction) * p.tile_rows * p.pixel_nm;
  const Eigen::Vector2d uc(0.5 * (p.tile_cols - 1), 0.5 * (p.tile_rows - 1));

  std::mt19937_64 rng(mix64(p.seed));
  std::uniform_real_distribution<double> u11(-1.0, 1.0);
  const int n_tips = p.tips_x * p.tips_y;
  std::vector<double> tip_scale(n_tips), tip_rot(n_tips);
  for (int t = 0; t < n_tips; ++t) {
    tip_scale[t] = 1.0 + p.tip_scale_error * u11(rng);
    tip_rot[t] = p.tip_rotation_error_rad * u11(rng);
  }

  SyntheticTiles out;
  out.tiles.resize(static_cast<std::size_t>(nx * ny));
  out.truth.resize(out.tiles.size());
  for (int gy = 0; gy < ny; ++gy) {
    for (int gx = 0; gx < nx; ++gx) {
      const int k = gy * nx + gx;
      const int tip = (gx / p.tiles_per_tip_x) + p.tips_x * (gy / p.tiles_per_tip_y);
      Tile& t = out.tiles[k];
      TileTransform& tr = out.truth[k];
      t.id = tr.id = k;
      t.tip = tr.tip = tip;
      t.pixel_nm = p.pixel_nm;
      const Eigen::Vector2d centre(gx * step_x + uc.x() * p.pixel_nm,
                                   gy * step_y + uc.y() * p.pixel_nm);
      t.nominal_origin_nm = centre - uc * p.pixel_nm;
      Eigen::Vector2d err(p.prior_error_nm.x() * u11(rng), p.prior_error_nm.y() * u11(rng));
      Eigen::Vector2d drift;
      do {
        drift = Eigen::Vector2d(u11(rng), u11(rng));
      } while (drift.squaredNorm() > 1.0);
      err += drift * p.drift_px * p.pixel_nm;
      tr.scale = tip_scale[tip];
      tr.rotation_rad = tip_rot[tip];
      tr.translation_nm = Eigen::Vector2d::Zero();
      // pixel (0,0) position such that the tile centre lands at centre + err
      tr.translation_nm = centre + err - (tr.to_mosaic(uc, p.pixel_nm) - tr.translation_nm);
      tr.z_offset_nm = p.z_offset_range_nm * u11(rng);
      tr.slope_x = p.slope_range * u11(rng);
      tr.slope_y = p.slope_range * u11(rng);
      tr.connected = true;
    }
  }

  // Pixel values: independent per tile (own noise stream), so tiles are generated in parallel.
  auto fill = [&](std::size_t k) {
    Tile& t = out.tiles[k];
    const TileTransform& tr = out.truth[k];
    std::mt19937_64 noise_rng(mix64(p.seed ^ mix64(0xA11CEull + k)));
    std::normal_distribution<double> noise(0.0, 1.0);
    t.height_nm.resize(p.tile_rows, p.tile_cols);
    Image didz;
    if (p.didz_channel) didz.resize(p.tile_rows, p.tile_cols);
    for (int r = 0; r < p.tile_rows; ++r) {
      for (int c = 0; c < p.tile_cols; ++c) {
        const Eigen::Vector2d q = tr.to_mosaic(Eigen::Vector2d(c, r), p.pixel_nm);
        const double xt = (c - uc.x()) * p.pixel_nm, yt = (r - uc.y()) * p.pixel_nm;
        const double lat = surface.lattice_nm(q.x(), q.y());
        const double z = lat + surface.steps_nm(q.x()) + tr.z_offset_nm + tr.slope_x * xt +
                         tr.slope_y * yt + p.noise_nm * noise(noise_rng);
        t.height_nm(r, c) = static_cast<float>(z);
        if (p.didz_channel)
          didz(r, c) = static_cast<float>(1.0 + 10.0 * lat + 0.01 * noise(noise_rng));
      }
    }
    if (p.didz_channel) t.channels["didz"] = std::move(didz);
  };
  const unsigned n_threads = std::max(1u, std::min(2u, std::thread::hardware_concurrency()));
  std::vector<std::thread> pool;
  for (unsigned w = 0; w < n_threads; ++w)
    pool.emplace_back([&, w] {
      for (std::size_t k = w; k < out.tiles.size(); k += n_threads) fill(k);
    });
  for (auto& th : pool) th.join();
  return out;
}

}  // namespace stmarray::stitch
