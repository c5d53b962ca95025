#include "sim/si100_surface.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "sim/fast_floor.hpp"
#include "sim/lattice_hash.hpp"
#include "sim/sincos_turns.hpp"
#include "sim/units.hpp"

namespace stmarray::sim {

namespace {

constexpr double kFar_nm = std::numeric_limits<double>::infinity();
constexpr double kDefectCell_nm = 8.0;
constexpr int kMaxDefectsPerCell = 8;
constexpr int kMaxDbsPerBlock = 64;

// Hash purposes: independent streams from one seed.
constexpr std::uint64_t kPurposeDb = 0xdb;
constexpr std::uint64_t kPurposeDefect = 0xdef;
constexpr std::uint64_t kPurposeMeander = 0x5e9;
constexpr std::uint64_t kPurposeLongWave = 0x10e;

// Per-terrace phase increments of the meander components (irrational, so no two edges match).
constexpr std::array<double, 3> kMeanderTerraceStep = {0.6180339887, 0.4142135624, 0.7320508076};
constexpr std::array<double, 3> kMeanderWeight = {0.6, 0.3, 0.1};  // sum 1: peak = amplitude
constexpr std::array<double, 3> kMeanderWavelengthRatio = {1.0, 0.4, 0.17};

// 6 z^5 - 15 z^4 + 10 z^3 on [0, 1], clamped: 0 below, exactly 1 above.
inline double smootherstep(double z) noexcept {
  if (!(z > 0.0)) return 0.0;
  if (z >= 1.0) return 1.0;
  return z * z * z * (z * (6.0 * z - 15.0) + 10.0);
}

// b = (1 - r^2/R^2)^4 given q = r^2/R^2 < 1.
inline double bump(double q) noexcept {
  const double w = 1.0 - q;
  const double w2 = w * w;
  return w2 * w2;
}

// Poisson count from a uniform u, inverse CDF, capped at kmax.
inline int poisson_from_uniform(double u, double lambda, double p0, int kmax) noexcept {
  double p = p0;
  double cdf = p0;
  int k = 0;
  while (u >= cdf && k < kmax) {
    ++k;
    p *= lambda / k;
    cdf += p;
  }
  return k;
}

void require(bool ok, const std::string& what) {
  if (!ok) throw std::invalid_argument("Si100Surface: " + what);
}

std::string num(double v) { return std::to_string(v); }

}  // namespace

Si100Surface::Si100Surface(const Params& p) : params_(p) {
  require(p.dimer_spacing_nm > 0 && p.row_spacing_nm > 0,
          "dimer_spacing_nm and row_spacing_nm must be > 0 (Si(100): 0.384 and 0.768)");
  require(
      p.h_pair_separation_nm >= 0 && p.h_pair_separation_nm < p.row_spacing_nm,
      "h_pair_separation_nm must be in [0, row_spacing_nm), got " + num(p.h_pair_separation_nm));
  require(p.row_corrugation_nm >= 0 && p.dimer_corrugation_nm >= 0,
          "corrugation amplitudes must be >= 0 nm");
  require(p.step_height_nm >= 0, "step_height_nm must be >= 0 (Si(100) single layer: 0.136)");
  require(std::isfinite(p.single_step_x_nm), "single_step_x_nm must be finite");
  require(p.step_edge_width_nm > 0 && p.step_edge_width_nm <= 5,
          "step_edge_width_nm must be in (0, 5], got " + num(p.step_edge_width_nm));
  require(p.sb_meander_nm >= 0 && p.sa_meander_nm >= 0, "meander amplitudes must be >= 0 nm");
  require(p.meander_wavelength_nm > 0, "meander_wavelength_nm must be > 0");
  require(std::isfinite(p.staircase_direction_rad), "staircase_direction_rad must be finite");
  require(p.barrier_eV > 0, "barrier_eV must be > 0, got " + num(p.barrier_eV));
  require(p.conductance_S > 0, "conductance_S must be > 0, got " + num(p.conductance_S));
  require(p.barrier_rel_rms >= 0 && p.barrier_rel_rms <= 0.2 && p.conductance_rel_rms >= 0 &&
              p.conductance_rel_rms <= 0.2,
          "barrier_rel_rms and conductance_rel_rms must be in [0, 0.2] so the fields stay "
          "positive (textures peak at <= 4.8 rms)");
  require(p.phi_sigma_correlation >= -1 && p.phi_sigma_correlation <= 1,
          "phi_sigma_correlation must be in [-1, 1], got " + num(p.phi_sigma_correlation));
  require(p.electronic_dimer_share >= 0 && p.electronic_dimer_share <= 1,
          "electronic_dimer_share must be in [0, 1]");
  require(p.long_wave_fraction >= 0 && p.long_wave_fraction <= 1,
          "long_wave_fraction must be in [0, 1]");
  require(p.long_wave_min_nm > 0 && p.long_wave_max_nm >= p.long_wave_min_nm,
          "need 0 < long_wave_min_nm <= long_wave_max_nm");
  require(p.natural_db_fraction >= 0 && p.natural_db_fraction <= 0.2,
          "natural_db_fraction must be in [0, 0.2], got " + num(p.natural_db_fraction));
  require(p.db_radius_nm > 0 && p.db_radius_nm <= 1.5,
          "db_radius_nm must be in (0, 1.5], got " + num(p.db_radius_nm));
  require(p.db_barrier_ratio > 0 && p.db_barrier_ratio <= 2,
          "db_barrier_ratio must be in (0, 2] (paper: about 0.5)");
  require(p.db_conductance_ratio > 0 && p.db_conductance_ratio <= 100,
          "db_conductance_ratio must be in (0, 100]");
  require(p.defect_density_per_nm2 >= 0 && p.defect_density_per_nm2 <= 0.03,
          "defect_density_per_nm2 must be in [0, 0.03], got " + num(p.defect_density_per_nm2));
  require(p.vacancy_share >= 0 && p.vacancy_share <= 1, "vacancy_share must be in [0, 1]");
  require(p.vacancy_radius_nm > 0 && p.vacancy_radius_nm <= 0.25 * kDefectCell_nm &&
              p.adsorbate_radius_nm > 0 && p.adsorbate_radius_nm <= 0.25 * kDefectCell_nm,
          "defect radii must be in (0, 2] nm");
  require(p.vacancy_conductance_ratio > 0, "vacancy_conductance_ratio must be > 0");

  inv_dimer_ = 1.0 / p.dimer_spacing_nm;
  inv_row_ = 1.0 / p.row_spacing_nm;
  inv_terrace_width_ = 1.0 / p.terrace_width_nm;
  inv_edge_width_ = 1.0 / p.step_edge_width_nm;
  cos_dir_ = std::cos(p.staircase_direction_rad);
  sin_dir_ = std::sin(p.staircase_direction_rad);
  // Edge n is the lower edge of terrace n; it is S_B when the rows of terrace n cross it. Edges
  // run along (-sin, cos): rows along x (even n) cross it when the edge is closer to y than x.
  sb_parity_ = std::abs(sin_dir_) < std::sqrt(0.5) ? 0 : 1;

  meander_max_nm_ = std::max(p.sb_meander_nm, p.sa_meander_nm);
  for (int k = 0; k < 3; ++k) {
    meander_weight_[k] = kMeanderWeight[k];
    meander_inv_wavelength_per_nm_[k] =
        1.0 / (p.meander_wavelength_nm * kMeanderWavelengthRatio[k]);
    meander_phase_turns_[k] = unit_from_hash(lattice_hash(p.seed, kPurposeMeander, k, 0, 0));
    meander_slope_max_ +=
        meander_max_nm_ * kMeanderWeight[k] * kTwoPi * meander_inv_wavelength_per_nm_[k];
  }
  if (p.steps != Steps::kVicinal) meander_slope_max_ = 0.0;

  db_radius2_nm2_ = p.db_radius_nm * p.db_radius_nm;
  db_inv_radius2_ = 1.0 / db_radius2_nm2_;
  db_edge_margin_nm_ = p.db_radius_nm * (1.0 + meander_slope_max_) + 0.01;
  if (p.steps == Steps::kVicinal) {
    require(meander_slope_max_ < 0.5,
            "the step meander is too steep (slope " + num(meander_slope_max_) +
                "): lower sb/sa_meander_nm or raise meander_wavelength_nm");
    const double need = 2 * meander_max_nm_ + 4 * (db_edge_margin_nm_ + p.step_edge_width_nm);
    require(p.terrace_width_nm >= need,
            "terrace_width_nm must be >= " + num(need) +
                " nm (2 x meander + 4 x (DB radius + edge width)), got " + num(p.terrace_width_nm));
  }

  saturation_nm_ = std::max(db_edge_margin_nm_, p.step_edge_width_nm);
  db_hasher_ = LatticeHasher(p.seed, kPurposeDb);
  defect_hasher_ = LatticeHasher(p.seed, kPurposeDefect);
  db_block_lambda_ = kSitesPerBlock * p.natural_db_fraction;
  db_block_p0_ = std::exp(-db_block_lambda_);
  defect_cell_lambda_ = p.defect_density_per_nm2 * kDefectCell_nm * kDefectCell_nm;
  defect_cell_p0_ = std::exp(-defect_cell_lambda_);
  defect_radius_max_nm_ = std::max(p.vacancy_radius_nm, p.adsorbate_radius_nm);

  const double share = p.electronic_dimer_share;
  // Var of (1-w) cos t + w cos s (1 + cos t)/2 over a cell: (1-w)^2/2 + 3 w^2/16.
  texture_norm_ = 1.0 / std::sqrt((1 - share) * (1 - share) / 2 + 3 * share * share / 16);
  lattice_weight_ = std::sqrt(1.0 - p.long_wave_fraction);
  long_weight_ = std::sqrt(p.long_wave_fraction);
  independent_weight_ =
      std::sqrt(std::max(0.0, 1.0 - p.phi_sigma_correlation * p.phi_sigma_correlation));

  // Long-wave textures: three plane waves each, log-uniform wavelengths, random directions.
  // sum of 3 cosines * sqrt(2/3) has unit rms.
  for (int tex = 0; tex < 2; ++tex) {
    std::array<LongWave, 3>& waves = tex == 0 ? long_wave_phi_ : long_wave_ind_;
    for (int k = 0; k < 3; ++k) {
      const std::uint64_t h = lattice_hash(p.seed, kPurposeLongWave, tex, k, 0);
      const double lambda_nm =
          p.long_wave_min_nm * std::pow(p.long_wave_max_nm / p.long_wave_min_nm, unit_from_hash(h));
      const double theta = kTwoPi * unit_from_hash(mix64(h));
      waves[k].kx_turns_per_nm = std::cos(theta) / lambda_nm;
      waves[k].ky_turns_per_nm = std::sin(theta) / lambda_nm;
      waves[k].phase_turns = unit_from_hash(mix64(mix64(h)));
    }
  }
}

// --- terraces ---------------------------------------------------------------------------------

double Si100Surface::meander_nm(std::int64_t edge, double v_nm) const noexcept {
  const double amp = meander_amplitude_nm(edge);
  if (amp == 0.0) return 0.0;
  double m = 0.0;
  const double e = static_cast<double>(edge);
  for (int k = 0; k < 3; ++k) {
    // The per-edge phase is reduced to [0, 1) first so huge edge indices keep full precision.
    double ph = meander_phase_turns_[k] + e * kMeanderTerraceStep[k];
    ph -= floor_fast(ph);
    m += meander_weight_[k] * sincos_turns(v_nm * meander_inv_wavelength_per_nm_[k] + ph).sin;
  }
  return amp * m;
}

Si100Surface::TerraceLocation Si100Surface::locate(double x_nm, double y_nm) const noexcept {
  const Params& p = params_;
  switch (p.steps) {
    case Steps::kNone:
      return {0, kFar_nm, kFar_nm, x_nm};
    case Steps::kSingleStraight:
      if (x_nm >= p.single_step_x_nm) return {1, x_nm - p.single_step_x_nm, kFar_nm, x_nm};
      return {0, kFar_nm, p.single_step_x_nm - x_nm, x_nm};
    case Steps::kVicinal:
    default: {
      // Edge k lies at u = k W + m_k(v) with |m_k| <= A_k < W/2. Every use of the distances to the
      // edges saturates beyond saturation_nm_ (step blend, lattice fade, DB terrace checks), so
      // where the nominal edges are farther than A_k + saturation_nm_ a lower bound serves and
      // no meander is evaluated: the common case, ~90% of a terrace.
      const double u = x_nm * cos_dir_ + y_nm * sin_dir_;
      const double w = p.terrace_width_nm;
      const std::int64_t t0 = floor_to_int64(u * inv_terrace_width_);
      const double f = u - static_cast<double>(t0) * w;  // in [0, W)
      const double lo_bound = f - meander_amplitude_nm(t0);
      const double hi_bound = w - f - meander_amplitude_nm(t0 + 1);
      if (lo_bound > saturation_nm_ && hi_bound > saturation_nm_)
        return {t0, lo_bound, hi_bound, u};
      const double v = -x_nm * sin_dir_ + y_nm * cos_dir_;
      if (f < 0.5 * w) {
        // Near edge t0; edge t0+1 is >= W/2 - A away, far beyond saturation.
        const double e0 = static_cast<double>(t0) * w + meander_nm(t0, v);
        if (u < e0) return {t0 - 1, w - meander_amplitude_nm(t0 - 1), e0 - u, u};
        return {t0, u - e0, hi_bound, u};
      }
      const double e1 = static_cast<double>(t0 + 1) * w + meander_nm(t0 + 1, v);
      if (u < e1) return {t0, lo_bound, e1 - u, u};
      return {t0 + 1, u - e1, 2.0 * w - f - meander_amplitude_nm(t0 + 2), u};
    }
  }
}

std::int64_t Si100Surface::terrace_at(double x_nm, double y_nm) const noexcept {
  return locate(x_nm, y_nm).n;
}

double Si100Surface::step_height_nm(const TerraceLocation& loc) const noexcept {
  const Params& p = params_;
  // Continuous across an edge: half a step at the edge itself, a full step w/2 either side.
  double h = p.step_height_nm *
             (static_cast<double>(loc.n - 1) + smootherstep(0.5 + loc.d_lo_nm * inv_edge_width_) +
              smootherstep(0.5 - loc.d_hi_nm * inv_edge_width_));
  if (p.steps == Steps::kVicinal && p.level_mean_plane)
    h -= p.step_height_nm * loc.u_nm * inv_terrace_width_;
  return h;
}

// --- dangling bonds ---------------------------------------------------------------------------

std::uint64_t Si100Surface::natural_mask(const SiteBlockKey& key) const noexcept {
  if (db_block_lambda_ == 0.0) return 0;
  const std::uint64_t h = db_hasher_(key.terrace, key.row_block, key.dimer_block);
  const double u = unit_from_hash(h);
  if (u < db_block_p0_) return 0;  // the common case: no DB in these 64 sites
  const int k = poisson_from_uniform(u, db_block_lambda_, db_block_p0_, kMaxDbsPerBlock);
  std::uint64_t mask = 0;
  for (int i = 0; i < k; ++i) mask |= std::uint64_t{1} << (hash_combine(h, i + 1) >> 58);
  return mask;
}

void Si100Surface::accumulate_dbs(std::int64_t terrace, double x_nm, double y_nm,
                                  bool check_existence, double& keep) const noexcept {
  const Params& p = params_;
  const bool along_x = rows_along_x(terrace);
  const double s = along_x ? x_nm : y_nm;
  const double t = along_x ? y_nm : x_nm;
  const double a = p.dimer_spacing_nm, b = p.row_spacing_nm, hs = 0.5 * p.h_pair_separation_nm;
  const double r_db = p.db_radius_nm;
  const auto r_lo = ceil_to_int64((t - r_db - hs) * inv_row_);
  const auto r_hi = floor_to_int64((t + r_db + hs) * inv_row_);
  const auto j_lo = ceil_to_int64((s - r_db) * inv_dimer_);
  const auto j_hi = floor_to_int64((s + r_db) * inv_dimer_);
  for (std::int64_t rb = floor_div(r_lo, kBlockRows); rb <= floor_div(r_hi, kBlockRows); ++rb) {
    for (std::int64_t jb = floor_div(j_lo, kBlockDimers); jb <= floor_div(j_hi, kBlockDimers);
         ++jb) {
      const SiteBlockKey key{terrace, rb, jb};
      std::uint64_t mask = natural_mask(key) | written_.find(key);
      while (mask != 0) {
        const int bit = std::countr_zero(mask);
        mask &= mask - 1;
        const SiteId id = site_of(key, bit);
        const double ds = s - static_cast<double>(id.dimer) * a;
        const double dt = t - (static_cast<double>(id.row) * b + (id.side ? hs : -hs));
        const double r2 = ds * ds + dt * dt;
        if (r2 >= db_radius2_nm2_) continue;
        if (check_existence && !site_exists(id)) continue;
        keep *= 1.0 - bump(r2 * db_inv_radius2_);
      }
    }
  }
}

// --- defects ----------------------------------------------------------------------------------

int Si100Surface::defect_count(std::int64_t cx, std::int64_t cy, std::uint64_t& h) const noexcept {
  h = defect_hasher_(cx, cy);
  const double u = unit_from_hash(h);
  if (u < defect_cell_p0_) return 0;  // the common case: an empty 8 nm cell
  return poisson_from_uniform(u, defect_cell_lambda_, defect_cell_p0_, kMaxDefectsPerCell);
}

Si100Surface::PointDefect Si100Surface::defect_at(std::int64_t cx, std::int64_t cy, std::uint64_t h,
                                                  int i) const noexcept {
  const Params& p = params_;
  const std::uint64_t hx = hash_combine(h, i + 1);
  const std::uint64_t hy = mix64(hx);
  const std::uint64_t ht = mix64(hy);
  PointDefect d;
  // Centres stay defect_radius_max_nm_ inside their cell, so a point only ever sees the defects
  // of its own cell: one hash per sample. (Defects of neighbouring cells are thereby never closer
  // than 2 radii, invisible at a few defects per 100 nm^2.)
  const double m = defect_radius_max_nm_ / kDefectCell_nm;
  d.x_nm = (static_cast<double>(cx) + m + (1.0 - 2.0 * m) * unit_from_hash(hx)) * kDefectCell_nm;
  d.y_nm = (static_cast<double>(cy) + m + (1.0 - 2.0 * m) * unit_from_hash(hy)) * kDefectCell_nm;
  if (unit_from_hash(ht) < p.vacancy_share) {
    d.inv_radius2_per_nm2 = 1.0 / (p.vacancy_radius_nm * p.vacancy_radius_nm);
    d.height_nm = -p.vacancy_depth_nm;
    d.conductance_rel = p.vacancy_conductance_ratio - 1.0;
  } else {
    d.inv_radius2_per_nm2 = 1.0 / (p.adsorbate_radius_nm * p.adsorbate_radius_nm);
    d.height_nm = p.adsorbate_height_nm;
    d.conductance_rel = 0.0;
  }
  return d;
}

namespace {
inline void add_defect(const Si100Surface::PointDefect& d, double x_nm, double y_nm,
                       double& height_nm, double& conductance_factor) noexcept {
  const double dx = x_nm - d.x_nm, dy = y_nm - d.y_nm;
  const double q = (dx * dx + dy * dy) * d.inv_radius2_per_nm2;
  if (q >= 1.0) return;
  const double w = bump(q);
  height_nm += d.height_nm * w;
  conductance_factor *= 1.0 + d.conductance_rel * w;
}
}  // namespace

void Si100Surface::accumulate_defects(double x_nm, double y_nm, DefectSum& sum) const noexcept {
  if (defect_cell_lambda_ == 0.0) return;
  const std::int64_t cx = floor_to_int64(x_nm * (1.0 / kDefectCell_nm));
  const std::int64_t cy = floor_to_int64(y_nm * (1.0 / kDefectCell_nm));
  std::uint64_t h = 0;
  const int n = defect_count(cx, cy, h);
  for (int i = 0; i < n; ++i)
    add_defect(defect_at(cx, cy, h, i), x_nm, y_nm, sum.height_nm, sum.conductance_factor);
}

// --- fields -----------------------------------------------------------------------------------

double Si100Surface::long_wave(const std::array<LongWave, 3>& waves, double x_nm,
                               double y_nm) const noexcept {
  double g = 0.0;
  for (const LongWave& w : waves)
    g += sincos_turns(w.kx_turns_per_nm * x_nm + w.ky_turns_per_nm * y_nm + w.phase_turns).cos;
  return g * 0.81649658092772603;  // sqrt(2/3): unit rms
}

SurfaceSample Si100Surface::compose(std::int64_t terrace, double step_h_nm, double fade,
                                    double x_nm, double y_nm, double db_coverage,
                                    const DefectSum& def) const noexcept {
  const Params& p = params_;
  const bool along_x = rows_along_x(terrace);
  const double s = along_x ? x_nm : y_nm;
  const double t = along_x ? y_nm : x_nm;
  const SinCos ls = sincos_turns(s * inv_dimer_);
  const SinCos lt = sincos_turns(t * inv_row_);
  const double envelope = 0.5 * (1.0 + lt.cos);
  const double h_lat = p.row_corrugation_nm * lt.cos + p.dimer_corrugation_nm * ls.cos * envelope;
  const double w = p.electronic_dimer_share;
  const double e_lat = texture_norm_ * ((1.0 - w) * lt.cos + w * ls.cos * envelope);
  const double e_lat_ind = texture_norm_ * ((1.0 - w) * lt.sin + w * ls.sin * envelope);

  double e_phi = -lattice_weight_ * fade * e_lat;
  double e_ind = lattice_weight_ * fade * e_lat_ind;
  if (long_weight_ != 0.0) {
    e_phi -= long_weight_ * long_wave(long_wave_phi_, x_nm, y_nm);
    e_ind += long_weight_ * long_wave(long_wave_ind_, x_nm, y_nm);
  }
  const double e_sigma = p.phi_sigma_correlation * e_phi + independent_weight_ * e_ind;

  SurfaceSample out;
  out.height_nm = step_h_nm + fade * h_lat + p.db_height_nm * db_coverage + def.height_nm;
  out.barrier_eV = p.barrier_eV * (1.0 + p.barrier_rel_rms * e_phi) *
                   (1.0 - (1.0 - p.db_barrier_ratio) * db_coverage);
  out.conductance_S = p.conductance_S * (1.0 + p.conductance_rel_rms * e_sigma) *
                      (1.0 + (p.db_conductance_ratio - 1.0) * db_coverage) * def.conductance_factor;
  return out;
}

SurfaceSample Si100Surface::sample(double x_nm, double y_nm) const noexcept {
  if (!in_domain(x_nm, y_nm)) return {0.0, params_.barrier_eV, params_.conductance_S};
  const TerraceLocation loc = locate(x_nm, y_nm);
  const double d_min = std::min(loc.d_lo_nm, loc.d_hi_nm);
  double keep = 1.0;
  if (db_block_lambda_ == 0.0 && written_count_ == 0) {
    // no dangling bonds anywhere
  } else if (d_min > db_edge_margin_nm_) {
    accumulate_dbs(loc.n, x_nm, y_nm, false, keep);
  } else {
    // Near an edge DB bumps reach across it: look at both terraces and keep only the sites that
    // really lie on their terrace.
    accumulate_dbs(loc.n, x_nm, y_nm, true, keep);
    if (loc.d_lo_nm <= db_edge_margin_nm_) accumulate_dbs(loc.n - 1, x_nm, y_nm, true, keep);
    if (loc.d_hi_nm <= db_edge_margin_nm_) accumulate_dbs(loc.n + 1, x_nm, y_nm, true, keep);
  }
  DefectSum def;
  accumulate_defects(x_nm, y_nm, def);
  const double fade = smootherstep(d_min * inv_edge_width_);
  return compose(loc.n, step_height_nm(loc), fade, x_nm, y_nm, 1.0 - keep, def);
}

void Si100Surface::sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                               Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                               Eigen::ArrayXd& conductance_S) const noexcept {
  const Eigen::Index n = x_nm.size();
  for (Eigen::Index k = 0; k < n; ++k) {
    const SurfaceSample s = Si100Surface::sample(x_nm[k], y_nm[k]);
    height_nm[k] = s.height_nm;
    barrier_eV[k] = s.barrier_eV;
    conductance_S[k] = s.conductance_S;
  }
}

// --- sites ------------------------------------------------------------------------------------

Si100Surface::Point Si100Surface::site_position(const SiteId& id) const noexcept {
  const double hs = 0.5 * params_.h_pair_separation_nm;
  const double s = static_cast<double>(id.dimer) * params_.dimer_spacing_nm;
  const double t = static_cast<double>(id.row) * params_.row_spacing_nm + (id.side ? hs : -hs);
  return rows_along_x(id.terrace) ? Point{s, t} : Point{t, s};
}

bool Si100Surface::site_exists(const SiteId& id) const noexcept {
  if (id.side != 0 && id.side != 1) return false;
  const Point q = site_position(id);
  return terrace_at(q.x_nm, q.y_nm) == id.terrace;
}

SiteId Si100Surface::nearest_site(double x_nm, double y_nm) const noexcept {
  const std::int64_t n = terrace_at(x_nm, y_nm);
  const bool along_x = rows_along_x(n);
  const double s = along_x ? x_nm : y_nm;
  const double t = along_x ? y_nm : x_nm;
  const auto r = static_cast<std::int64_t>(std::llround(t / params_.row_spacing_nm));
  const auto j = static_cast<std::int64_t>(std::llround(s / params_.dimer_spacing_nm));
  return {n, r, j, t >= static_cast<double>(r) * params_.row_spacing_nm ? 1 : 0};
}

bool Si100Surface::is_natural_dangling_bond(const SiteId& id) const noexcept {
  return site_exists(id) && (natural_mask(block_of(id)) >> bit_of(id) & 1u) != 0;
}

bool Si100Surface::is_passivated(const SiteId& id) const noexcept {
  if (!site_exists(id)) return false;
  const SiteBlockKey key = block_of(id);
  return ((natural_mask(key) | written_.find(key)) >> bit_of(id) & 1u) == 0;
}

bool Si100Surface::depassivate(const SiteId& id) {
  if (!site_exists(id))
    throw std::invalid_argument(
        "Si100Surface::depassivate: site (terrace " + std::to_string(id.terrace) + ", row " +
        std::to_string(id.row) + ", dimer " + std::to_string(id.dimer) + ", side " +
        std::to_string(id.side) +
        ") does not exist (side must be 0 or 1 and the site must lie on its terrace); take ids "
        "from sites_near() or nearest_site() + site_exists()");
  const SiteBlockKey key = block_of(id);
  const int bit = bit_of(id);
  if ((natural_mask(key) >> bit & 1u) != 0) return false;
  if (!written_.set_bit(key, bit)) return false;
  ++written_count_;
  ++generation_;
  return true;
}

void Si100Surface::clear_lithography() {
  written_.clear();
  written_count_ = 0;
  ++generation_;
}

void Si100Surface::sites_near(double x_nm, double y_nm, double radius_nm,
                              std::vector<SiteId>& out) const {
  if (!(radius_nm >= 0 && radius_nm <= 50))
    throw std::invalid_argument("Si100Surface::sites_near: radius_nm must be in [0, 50], got " +
                                std::to_string(radius_nm));
  out.clear();
  const Params& p = params_;
  std::int64_t n_lo = 0, n_hi = 0;
  switch (p.steps) {
    case Steps::kNone:
      break;
    case Steps::kSingleStraight:
      n_lo = x_nm - radius_nm >= p.single_step_x_nm ? 1 : 0;
      n_hi = x_nm + radius_nm >= p.single_step_x_nm ? 1 : 0;
      break;
    case Steps::kVicinal: {
      const std::int64_t n0 = terrace_at(x_nm, y_nm);
      const double reach = radius_nm * (1.0 + meander_slope_max_);
      const auto k =
          static_cast<std::int64_t>(std::ceil(reach / (p.terrace_width_nm - 2 * meander_max_nm_))) +
          1;
      n_lo = n0 - k;
      n_hi = n0 + k;
      break;
    }
  }
  const double a = p.dimer_spacing_nm, b = p.row_spacing_nm, hs = 0.5 * p.h_pair_separation_nm;
  const double r2 = radius_nm * radius_nm;
  for (std::int64_t n = n_lo; n <= n_hi; ++n) {
    const bool along_x = rows_along_x(n);
    const double s = along_x ? x_nm : y_nm;
    const double t = along_x ? y_nm : x_nm;
    const auto r_lo = ceil_to_int64((t - radius_nm - hs) / b);
    const auto r_hi = floor_to_int64((t + radius_nm + hs) / b);
    const auto j_lo = ceil_to_int64((s - radius_nm) / a);
    const auto j_hi = floor_to_int64((s + radius_nm) / a);
    for (std::int64_t r = r_lo; r <= r_hi; ++r)
      for (std::int64_t j = j_lo; j <= j_hi; ++j)
        for (int side = 0; side < 2; ++side) {
          const double ds = s - static_cast<double>(j) * a;
          const double dt = t - (static_cast<double>(r) * b + (side ? hs : -hs));
          if (ds * ds + dt * dt > r2) continue;
          const SiteId id{n, r, j, side};
          if (p.steps == Steps::kNone || site_exists(id)) out.push_back(id);
        }
  }
}

std::vector<SiteId> Si100Surface::sites_near(double x_nm, double y_nm, double radius_nm) const {
  std::vector<SiteId> out;
  sites_near(x_nm, y_nm, radius_nm, out);
  return out;
}

// --- per-window caching -----------------------------------------------------------------------

void Si100Surface::build_neighbourhood(double x_nm, double y_nm, double half_width_nm,
                                       Neighbourhood& nb) const noexcept {
  const Params& p = params_;
  const double hw = std::clamp(half_width_nm, 1e-3, 3.0);
  nb.x_lo_nm = x_nm - hw;
  nb.x_hi_nm = x_nm + hw;
  nb.y_lo_nm = y_nm - hw;
  nb.y_hi_nm = y_nm + hw;
  nb.generation = generation_;
  nb.n_dbs = 0;
  nb.n_defects = 0;
  nb.usable = false;
  if (!in_domain(x_nm, y_nm)) return;

  const TerraceLocation loc = locate(x_nm, y_nm);
  nb.terrace = loc.n;
  // How far the distances to the edges can change inside the window: the u extent of the square
  // plus the edges' own wandering in v.
  const double u_extent = hw * (std::abs(cos_dir_) + std::abs(sin_dir_));
  const double spread =
      p.steps == Steps::kSingleStraight ? hw : u_extent * (1.0 + meander_slope_max_);
  const double need = spread + std::max(db_edge_margin_nm_, p.step_edge_width_nm);
  if (std::min(loc.d_lo_nm, loc.d_hi_nm) <= need) return;  // an edge is near: sample directly

  // Dangling bonds on this terrace that can reach the window, in the same block and bit order
  // as accumulate_dbs() so products come out bit-identical.
  const bool along_x = rows_along_x(loc.n);
  const double s_lo = (along_x ? nb.x_lo_nm : nb.y_lo_nm) - p.db_radius_nm;
  const double s_hi = (along_x ? nb.x_hi_nm : nb.y_hi_nm) + p.db_radius_nm;
  const double t_lo = (along_x ? nb.y_lo_nm : nb.x_lo_nm) - p.db_radius_nm;
  const double t_hi = (along_x ? nb.y_hi_nm : nb.x_hi_nm) + p.db_radius_nm;
  const double a = p.dimer_spacing_nm, b = p.row_spacing_nm, hs = 0.5 * p.h_pair_separation_nm;
  const auto r_lo = ceil_to_int64((t_lo - hs) * inv_row_);
  const auto r_hi = floor_to_int64((t_hi + hs) * inv_row_);
  const auto j_lo = ceil_to_int64(s_lo * inv_dimer_);
  const auto j_hi = floor_to_int64(s_hi * inv_dimer_);
  for (std::int64_t rb = floor_div(r_lo, kBlockRows); rb <= floor_div(r_hi, kBlockRows); ++rb) {
    for (std::int64_t jb = floor_div(j_lo, kBlockDimers); jb <= floor_div(j_hi, kBlockDimers);
         ++jb) {
      const SiteBlockKey key{loc.n, rb, jb};
      std::uint64_t mask = natural_mask(key) | written_.find(key);
      while (mask != 0) {
        const int bit = std::countr_zero(mask);
        mask &= mask - 1;
        const SiteId id = site_of(key, bit);
        const double ss = static_cast<double>(id.dimer) * a;
        const double ts = static_cast<double>(id.row) * b + (id.side ? hs : -hs);
        if (ss < s_lo || ss > s_hi || ts < t_lo || ts > t_hi) continue;
        if (nb.n_dbs == Neighbourhood::kMaxDbs) return;  // over capacity: sample directly
        nb.db_s_nm[static_cast<std::size_t>(nb.n_dbs)] = ss;
        nb.db_t_nm[static_cast<std::size_t>(nb.n_dbs)] = ts;
        ++nb.n_dbs;
      }
    }
  }

  if (defect_cell_lambda_ != 0.0) {
    const double r = defect_radius_max_nm_;
    const auto cx_lo = floor_to_int64((nb.x_lo_nm - r) / kDefectCell_nm);
    const auto cx_hi = floor_to_int64((nb.x_hi_nm + r) / kDefectCell_nm);
    const auto cy_lo = floor_to_int64((nb.y_lo_nm - r) / kDefectCell_nm);
    const auto cy_hi = floor_to_int64((nb.y_hi_nm + r) / kDefectCell_nm);
    for (std::int64_t cy = cy_lo; cy <= cy_hi; ++cy)
      for (std::int64_t cx = cx_lo; cx <= cx_hi; ++cx) {
        std::uint64_t h = 0;
        const int n = defect_count(cx, cy, h);
        for (int i = 0; i < n; ++i) {
          const PointDefect d = defect_at(cx, cy, h, i);
          const double rd = 1.0 / std::sqrt(d.inv_radius2_per_nm2);
          if (d.x_nm < nb.x_lo_nm - rd || d.x_nm > nb.x_hi_nm + rd || d.y_nm < nb.y_lo_nm - rd ||
              d.y_nm > nb.y_hi_nm + rd)
            continue;
          if (nb.n_defects == Neighbourhood::kMaxDefects) return;
          nb.defects[static_cast<std::size_t>(nb.n_defects++)] = d;
        }
      }
  }
  nb.usable = true;
}

SurfaceSample Si100Surface::sample_in(const Neighbourhood& nb, double x_nm,
                                      double y_nm) const noexcept {
  const bool along_x = rows_along_x(nb.terrace);
  const double s = along_x ? x_nm : y_nm;
  const double t = along_x ? y_nm : x_nm;
  double keep = 1.0;
  for (int i = 0; i < nb.n_dbs; ++i) {
    const double ds = s - nb.db_s_nm[static_cast<std::size_t>(i)];
    const double dt = t - nb.db_t_nm[static_cast<std::size_t>(i)];
    const double r2 = ds * ds + dt * dt;
    if (r2 < db_radius2_nm2_) keep *= 1.0 - bump(r2 * db_inv_radius2_);
  }
  DefectSum def;
  for (int i = 0; i < nb.n_defects; ++i)
    add_defect(nb.defects[static_cast<std::size_t>(i)], x_nm, y_nm, def.height_nm,
               def.conductance_factor);
  const double u = params_.steps == Steps::kVicinal ? x_nm * cos_dir_ + y_nm * sin_dir_ : x_nm;
  const TerraceLocation loc{nb.terrace, kFar_nm, kFar_nm, u};
  return compose(nb.terrace, step_height_nm(loc), 1.0, x_nm, y_nm, 1.0 - keep, def);
}

}  // namespace stmarray::sim
