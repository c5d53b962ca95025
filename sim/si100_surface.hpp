#pragma once
// Si(100)-2x1:H as three smooth fields of lateral position, evaluable anywhere (procedural).
//
//   h(x,y)     = h_step(n, x, y) + F * h_lat(s,t) + h_db * c_db + sum_defects h_d * b_d
//   phi(x,y)   = phi0  * (1 + a_phi   * e_phi)   * (1 - (1 - r_phi)   * c_db)
//   sigma(x,y) = sigma0 * (1 + a_sigma * e_sigma) * (1 + (r_sigma - 1) * c_db) * prod (1 + g_d b_d)
//
//   n           terrace index at (x, y); height n * 0.136 nm (single-layer steps); rows along x on
//               even terraces, along y on odd ones (s = along rows, t = across rows)
//   h_lat       = A_row cos(2 pi t/0.768) + A_dimer cos(2 pi s/0.384) (1 + cos(2 pi t/0.768))/2
//               one bright maximum per dimer (on the row centre), troughs between rows
//   F           lattice fade, 0 on a step edge, 1 from step_edge_width_nm away (keeps h continuous)
//   e_phi       = -(sqrt(1-f) F E(s,t) + sqrt(f) G1(x,y))   unit-rms textures: E the lattice
//                 contrast (bright dimers have the lower barrier), G long-wave plane waves
//   e_sigma     = rho e_phi + sqrt(1 - rho^2) e_ind,   e_ind built like e_phi from independent
//                 (quadrature, other-seed) textures; rho = phi_sigma_correlation (-1 default)
//   c_db        = 1 - prod_i (1 - b(|r - r_i|))  over dangling bonds i (natural and lithographed):
//                 union coverage, so a written line saturates instead of summing
//   b(r)        = (1 - r^2/R^2)^4 for r < R, else 0: a compact, C^3, Gaussian-like bump
//                 (FWHM = 0.80 R; R = 0.53 nm gives FWHM 0.42 nm)
//
// Evaluation is stateless per point: sparse features live where a hash of (seed, cell) says so
// (sim/lattice_hash.hpp), dangling bonds on 64-site blocks of the H-site index
// (sim/si100_sites.hpp), defects on 8 nm cells; lithographed sites are the only stored state (a
// sparse block -> mask map). The same seed gives bit-identical fields; coordinates 1e5 nm from the
// origin work the same. Cost (bench_si100_surface, this 2-core machine): ~50 ns per tip sample
// for scanning tips, ~90 ns at random points; Si100SurfaceCache (sim/surface_cache.hpp) caches
// the sparse-feature lookups per tip: ~25 ns.
//
// Heights: with the default vicinal staircase and level_mean_plane, terraces tilt by
// step/terrace width (3.4 mrad); to measure a step height from terrace medians use
// Steps::kSingleStraight (or level_mean_plane = false).
//
// Thread safety: all const members are pure. depassivate() and clear_lithography() must not
// run while another thread samples (lithography changes occupancy between engine steps).
//
// Values: lattice [lit]; corrugation amplitudes, DB and defect shapes [model], see Params.

#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "sim/block_mask_map.hpp"
#include "sim/si100_sites.hpp"
#include "sim/surface.hpp"

namespace stmarray::sim {

class Si100Surface final : public Surface {
 public:
  enum class Steps {
    kNone,            // one terrace (n = 0, rows along x) everywhere
    kSingleStraight,  // terrace 0 for x < single_step_x_nm, terrace 1 (0.136 nm up) for x >= it
    kVicinal,         // seeded staircase: terrace index rises along staircase_direction_rad
  };

  struct Params {
    std::uint64_t seed = 1;

    // Lattice [lit].
    double dimer_spacing_nm = 0.384;     // along a row
    double row_spacing_nm = 0.768;       // across rows
    double h_pair_separation_nm = 0.23;  // the two H sites of one dimer, across the row
    // Topographic corrugation [model]: half peak-to-peak. 50 pm p-p across rows and 30 pm along
    // a row centre: "tens of pm", and one resolved maximum per dimer along the row.
    double row_corrugation_nm = 0.025;
    double dimer_corrugation_nm = 0.015;

    // Steps [lit: 0.136 nm = a0/4, rows turn 90 deg across a single-layer step].
    Steps steps = Steps::kVicinal;
    double step_height_nm = 0.136;
    double single_step_x_nm = 0.0;
    // Vicinal staircase [model]: 40 nm terraces (a 0.19 deg miscut), edges meandering by a few
    // seeded sinusoids per edge; S_B edges (rows on the upper terrace perpendicular to the edge)
    // rough, S_A edges (rows parallel) nearly straight, as on real Si(100).
    double terrace_width_nm = 40.0;
    double staircase_direction_rad = 0.0;  // uphill direction; 0 = edges run along y
    double sb_meander_nm = 2.5;            // peak amplitude of an S_B edge's meander
    double sa_meander_nm = 0.6;            // peak amplitude of an S_A edge's meander
    double meander_wavelength_nm = 80.0;   // longest of three components (80, 32, 13.6 nm)
    double step_edge_width_nm = 0.3;       // height blend and lattice fade at an edge
    // Subtract the staircase's mean slope (n*H - H*u/W): the scan plane parallel to the mean
    // surface, as when a chip's tips are levelled to the sample, so heights stay bounded
    // (|h| < H) across a 100 um chip. Terraces then tilt by the miscut. kVicinal only.
    bool level_mean_plane = true;

    // Electronic fields [paper: phi and sigma anti-correlated on Si(100)-2x1:H; model values].
    double barrier_eV = 2.0;
    double conductance_S = 77.5e-6;
    double barrier_rel_rms = 0.02;        // a_phi: rms of phi/phi0 - 1 away from features
    double conductance_rel_rms = 0.02;    // a_sigma
    double phi_sigma_correlation = -1.0;  // rho in [-1, 1]
    // Share of the lattice texture E carried by the along-row (dimer) term, the rest by the
    // across-row term; the default matches the topography's 15:25 split.
    double electronic_dimer_share = 0.375;
    // Share of the electronic variance carried by long-wave (seeded plane wave) textures.
    double long_wave_fraction = 0.0;
    double long_wave_min_nm = 5.0;
    double long_wave_max_nm = 40.0;

    // Dangling bonds [paper: bright, LBH about half, conductivity higher; heights model/lit:
    // isolated DBs image ~0.1-0.2 nm high at a few V].
    double natural_db_fraction = 0.002;  // H sites missing on the as-prepared surface
    double db_height_nm = 0.12;
    double db_radius_nm = 0.53;         // support of b(r); FWHM 0.42 nm
    double db_barrier_ratio = 0.5;      // phi at a DB centre / phi around it
    double db_conductance_ratio = 2.0;  // sigma at a DB centre / sigma around it

    // Random defects [model]: missing-dimer vacancies (dark) and adsorbates (bright).
    double defect_density_per_nm2 = 0.004;  // ~2 per 24 nm x 24 nm tile
    double vacancy_share = 0.7;
    double vacancy_depth_nm = 0.08;
    double vacancy_radius_nm = 0.7;
    double vacancy_conductance_ratio = 0.7;
    double adsorbate_height_nm = 0.2;
    double adsorbate_radius_nm = 0.9;
  };

  struct Point {
    double x_nm = 0.0;
    double y_nm = 0.0;
  };

  struct PointDefect {
    double x_nm = 0.0;
    double y_nm = 0.0;
    double inv_radius2_per_nm2 = 0.0;
    double height_nm = 0.0;
    double conductance_rel = 0.0;  // sigma *= 1 + conductance_rel * b
  };

  // Sparse features around a window, for per-tip caching (Si100SurfaceCache). Valid only where
  // no step edge is near, so the terrace is fixed and the step blend and fade are saturated.
  struct Neighbourhood {
    static constexpr int kMaxDbs = 192;
    static constexpr int kMaxDefects = 32;
    double x_lo_nm = 0.0, x_hi_nm = -1.0, y_lo_nm = 0.0, y_hi_nm = -1.0;
    std::uint64_t generation = 0;
    std::int64_t terrace = 0;
    bool usable = false;  // false: the window is near an edge or over capacity; sample directly
    int n_dbs = 0;
    int n_defects = 0;
    std::array<double, kMaxDbs> db_s_nm{};  // DB site positions in the terrace's (s, t)
    std::array<double, kMaxDbs> db_t_nm{};
    std::array<PointDefect, kMaxDefects> defects{};
    bool contains(double x_nm, double y_nm) const noexcept {
      return x_nm >= x_lo_nm && x_nm <= x_hi_nm && y_nm >= y_lo_nm && y_nm <= y_hi_nm;
    }
  };

  explicit Si100Surface(const Params& params);

  SurfaceSample sample(double x_nm, double y_nm) const noexcept override;
  void sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                   Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                   Eigen::ArrayXd& conductance_S) const noexcept override;
  const Params& params() const noexcept { return params_; }

  // --- terraces
  std::int64_t terrace_at(double x_nm, double y_nm) const noexcept;
  static bool rows_along_x(std::int64_t terrace) noexcept { return (terrace & 1) == 0; }

  // --- H sites and occupancy
  Point site_position(const SiteId& id) const noexcept;
  bool site_exists(const SiteId& id) const noexcept;  // side in {0,1} and on its terrace
  // The site whose position is nearest to (x, y) on the terrace there (it may not exist within
  // ~0.4 nm of a step edge: check site_exists()).
  SiteId nearest_site(double x_nm, double y_nm) const noexcept;
  bool is_natural_dangling_bond(const SiteId& id) const noexcept;
  // True if the site exists and still carries its H (not naturally missing, not written).
  bool is_passivated(const SiteId& id) const noexcept;
  // Remove the H of a site; returns true if that changed the surface. Throws
  // std::invalid_argument for a site that does not exist.
  bool depassivate(const SiteId& id);
  // Every existing site within radius_nm (<= 50 nm) of (x, y), ordered by (terrace, row, dimer,
  // side). The output-vector form reuses its capacity.
  void sites_near(double x_nm, double y_nm, double radius_nm, std::vector<SiteId>& out) const;
  std::vector<SiteId> sites_near(double x_nm, double y_nm, double radius_nm) const;
  std::size_t depassivated_blocks() const noexcept { return written_.blocks(); }
  std::size_t depassivated_count() const noexcept { return written_count_; }
  void clear_lithography();
  // Increments on every occupancy change; caches compare it to know they are stale.
  std::uint64_t occupancy_generation() const noexcept { return generation_; }

  // --- per-window caching support
  // Fills nb for the square window centred on (x, y) with half-width half_width_nm (0 < hw <= 3).
  void build_neighbourhood(double x_nm, double y_nm, double half_width_nm,
                           Neighbourhood& nb) const noexcept;
  // Same result as sample(x, y), bit for bit, for a point inside a usable neighbourhood.
  SurfaceSample sample_in(const Neighbourhood& nb, double x_nm, double y_nm) const noexcept;

 private:
  struct TerraceLocation {
    std::int64_t n = 0;
    double d_lo_nm = 0.0;  // distance (along the staircase) past the terrace's lower edge
    double d_hi_nm = 0.0;  // distance before its upper edge
    double u_nm = 0.0;     // coordinate along the staircase direction
  };
  struct DefectSum {
    double height_nm = 0.0;
    double conductance_factor = 1.0;
  };
  struct LongWave {
    double kx_turns_per_nm = 0.0, ky_turns_per_nm = 0.0, phase_turns = 0.0;
  };

  TerraceLocation locate(double x_nm, double y_nm) const noexcept;
  double meander_nm(std::int64_t edge, double v_nm) const noexcept;
  double meander_amplitude_nm(std::int64_t edge) const noexcept {
    return (edge & 1) == sb_parity_ ? params_.sb_meander_nm : params_.sa_meander_nm;
  }
  double step_height_nm(const TerraceLocation& loc) const noexcept;
  std::uint64_t natural_mask(const SiteBlockKey& key) const noexcept;
  void accumulate_dbs(std::int64_t terrace, double x_nm, double y_nm, bool check_existence,
                      double& keep) const noexcept;
  // Defects of the 8 nm cell (cx, cy): their count (and the cell hash h), then each one.
  int defect_count(std::int64_t cx, std::int64_t cy, std::uint64_t& h) const noexcept;
  PointDefect defect_at(std::int64_t cx, std::int64_t cy, std::uint64_t h, int i) const noexcept;
  void accumulate_defects(double x_nm, double y_nm, DefectSum& sum) const noexcept;
  SurfaceSample compose(std::int64_t terrace, double step_h_nm, double fade, double x_nm,
                        double y_nm, double db_coverage, const DefectSum& def) const noexcept;
  double long_wave(const std::array<LongWave, 3>& waves, double x_nm, double y_nm) const noexcept;

  Params params_;
  // Coordinates inside +-1e12 nm; outside (or NaN) sample() returns the flat base values.
  static bool in_domain(double x_nm, double y_nm) noexcept {
    return std::abs(x_nm) < 1e12 && std::abs(y_nm) < 1e12;
  }

  // Derived at construction.
  double inv_dimer_ = 1.0, inv_row_ = 1.0, inv_terrace_width_ = 1.0, inv_edge_width_ = 1.0;
  double cos_dir_ = 1.0, sin_dir_ = 0.0;
  int sb_parity_ = 0;
  double meander_max_nm_ = 0.0;
  double meander_slope_max_ = 0.0;
  std::array<double, 3> meander_weight_{};
  std::array<double, 3> meander_inv_wavelength_per_nm_{};
  std::array<double, 3> meander_phase_turns_{};
  double db_radius2_nm2_ = 0.0, db_inv_radius2_ = 0.0;
  double db_edge_margin_nm_ = 0.0;  // farther from an edge than this, DBs need no terrace check
  double saturation_nm_ = 0.0;      // distances to edges beyond this change nothing
  LatticeHasher db_hasher_, defect_hasher_;
  double db_block_lambda_ = 0.0, db_block_p0_ = 1.0;
  double defect_cell_lambda_ = 0.0, defect_cell_p0_ = 1.0;
  double defect_radius_max_nm_ = 0.0;
  double texture_norm_ = 1.0;
  double lattice_weight_ = 1.0, long_weight_ = 0.0, independent_weight_ = 0.0;
  std::array<LongWave, 3> long_wave_phi_{}, long_wave_ind_{};

  BlockMaskMap written_;
  std::size_t written_count_ = 0;
  std::uint64_t generation_ = 0;
};

}  // namespace stmarray::sim
