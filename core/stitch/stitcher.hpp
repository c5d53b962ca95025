// stitcher.hpp — tiles with nominal positions in, one mosaic with transforms and flags out.
//
// Pipeline (each step documented in its own header):
//  1. search radius R per axis: given (search_radius_nm); or, from the prior's uncertainty σ
//     (prior_uncertainty_nm, the standard deviation of each tile's nominal position error),
//     R = k·√2·σ + refine_margin_px (k = prior_uncertainty_k: the window covers the pair's
//     relative error, √2·σ, to k σ, plus room for the sub-pixel refinement); or, by default,
//     0.45 × the shortest lattice period found in sampled tiles (lattice_period.hpp), which
//     is right only if the nominal positions are good to ~0.1 period (σ ≈ 0.04 nm on Si(100)).
//     R < ½ period: the prior alone picks the period (one lattice-equivalent peak in ±R).
//     R ≥ ½ period: several are inside, and a pair is accepted only if its best peak clearly
//     beats every other one (registration.hpp step 2) — aperiodic features decide, else the
//     pair is flagged ambiguous. A wrong-period match is thus either outside the window (and
//     the prior says it cannot be) or inside and beaten. A window wider than the usable
//     overlap flags the pair low_overlap. Registration copies: plane removed, blurred
//     (registration_image.hpp);
//  2. candidate pairs: tiles whose nominal rectangles overlap (spatial hash, O(n));
//  3. pairwise registration (registration.hpp) of `windows_per_pair` windows along each overlap,
//     restricted to ±R around the prior, one ambiguity test per pair on the windows' summed
//     NCC map, on copies smoothed by registration_blur_px; in parallel over pairs. A pair whose
//     windows disagree (refined shifts, or where the sum is ambiguous their own unique peaks,
//     differing between windows by more than max(shear_floor_px, max_shear × their distance))
//     is flagged sheared: relative drift of the two tips during the scan bends the overlap,
//     and no single offset describes it (the solve has one translation per tile);
//  4. global weighted least squares (global_solve.hpp): per-tip scale/rotation, per-tile
//     translation, robust rejection of outlier pairs and re-solve;
//  5. pairs flagged ambiguous/no-match in step 3 are registered once more around the solved
//     geometry (a better prior, same ±R and the same ambiguity test) and the solve is repeated;
//  6. height levelling (levelling.hpp): offset + plane per tile over all accepted overlaps;
//  7. feather blending (blend.hpp).
// A pair is used only if flag == kOk; ambiguous pairs are flagged and never used.
// Units: nm and pixels as named. Threads: `threads` (0 = up to 2).
#pragma once

#include <functional>
#include <map>
#include <string>
#include <vector>

#include "core/stitch/blend.hpp"
#include "core/stitch/global_solve.hpp"
#include "core/stitch/levelling.hpp"
#include "core/stitch/registration.hpp"
#include "core/stitch/tile.hpp"

namespace stmarray::stitch {

struct StitchOptions {
  Eigen::Vector2d search_radius_nm{0, 0};  // per axis; 0 = from prior_uncertainty_nm or period
  // σ per axis of each tile's nominal position error, nm (instrument spec: offsets, drift,
  // scale × field). 0 = unknown: the period-based radius (step 1), i.e. σ ≈ 0.1 period.
  Eigen::Vector2d prior_uncertainty_nm{0, 0};
  double prior_uncertainty_k = 3.0;  // σ of the pair's relative error the window covers
  double refine_margin_px = 1.0;     // added to k·√2·σ: the refined peak may sit ~1 px beyond
  double radius_fraction_of_period = 0.45;
  double fallback_radius_px = 6.0;  // automatic radius where no period is found
  double ambiguity_ratio = 1.5;   // registration.hpp, step 2
  double min_peak_margin = 0.05;  // registration.hpp, step 2
  double min_peak_ncc = 0.3;
  double registration_blur_px = 1.0;  // Gaussian σ applied before registration; 0 = none
  int windows_per_pair = 3;
  int min_window_px = 16;  // window length along the overlap
  int min_overlap_px = 8;  // window width across the overlap
  // Pairs whose usable overlap (inside the search margin) has fewer pixels are flagged
  // low_overlap: too few samples for a significant NCC peak. 256 px: lattice-equivalent shifts
  // are excluded by the prior (registration.hpp), so the patch need only hold a few lattice
  // cells; 1024 px flagged every pair of the demo's 64 px tiles at 60 % overlap.
  int min_overlap_area_px = 256;
  // Windows of a pair must agree (step 3) within max(shear_floor_px, max_shear·distance):
  // 2 % is ~1.5× the largest scale + rotation difference of two tips of the PHYSICS.md spread
  // (0.6 % + 0.7 %), which the solve models; drift of 0.05 nm/s shears a 52 s tile by 20 %.
  double max_shear = 0.02;
  double shear_floor_px = 0.5;
  double prior_sigma_nm = 0;  // solve's prior on T; 0 = prior_uncertainty_nm, else the radius
  double scale_prior_sigma = 0.01;
  bool estimate_similarity = true;
  double outlier_k = 5.0;
  double min_outlier_px = 0.25;
  bool reregister_flagged = true;
  bool level = true;
  LevelOptions levelling;
  bool make_mosaic = true;
  BlendOptions blend;
  int threads = 0;
};

enum class PairFlag { kOk, kAmbiguous, kNoMatch, kLowOverlap, kOutlier, kSheared };
const char* to_string(PairFlag f) noexcept;

struct PairResult {
  int i = 0, j = 0;        // indices into the tiles vector
  int id_i = 0, id_j = 0;  // the tiles' ids
  PairFlag flag = PairFlag::kNoMatch;
  Eigen::Vector2d measured_offset_nm{0, 0};  // mean measured correction to the prior offset
  double residual_px = 0;                    // RMS misfit of its windows after the global solve
  double peak_ncc = -1;                      // peak of the pair's combined NCC map
  double peak_ratio = 0;  // (1−second)/(1−best) of that map; 0 = no second peak
  int registrations = 1;  // 2 if it was re-registered around the solved geometry
  std::vector<WindowMatch> windows;
};

struct StitchSummary {
  int pairs = 0, ok = 0, ambiguous = 0, no_match = 0, low_overlap = 0, outlier = 0, sheared = 0;
  int reregistered_ok = 0;  // pairs rescued by step 5
  int disconnected_tiles = 0;
  double residual_rms_px = 0;        // accepted windows
  double residual_max_px = 0;        // accepted pairs
  double overlap_height_rms_nm = 0;  // after levelling
  Eigen::Vector2d search_radius_nm{0, 0};
  Eigen::Vector2d prior_uncertainty_nm{0, 0};  // as given (0 = unknown)
  Eigen::Vector2d lattice_period_nm{0, 0};  // median over sampled tiles; 0 where none was found
  // R ≥ ½ the shortest period on some axis: lattice-equivalent peaks were inside the window
  // and only pairs whose best peak clearly beat them all were accepted
  bool window_holds_several_periods = false;
  double registration_blur_px = 0;          // σ actually used (capped by the lattice period)
  double registration_s = 0, solve_s = 0, level_s = 0, blend_s = 0, total_s = 0;
  long long tile_pixels = 0, mosaic_pixels = 0;
};

struct StitchResult {
  Image mosaic_height_nm;
  Image weight;  // coverage: 0 where no tile contributes
  std::map<std::string, Image> mosaic_channels;
  double pixel_nm = 0;
  Eigen::Vector2d origin_nm{0, 0};        // mosaic position of mosaic pixel (0, 0) centre
  std::vector<TileTransform> transforms;  // one per input tile, same order
  std::vector<PairResult> pairs;
  StitchSummary summary;
};

// Progress of one stitch: fraction done in [0, 1] and the stage ("registration",
// "reregistration", "solve", "levelling", "blending", "done"). Called once per registered pair
// and at every stage boundary, never concurrently (calls from worker threads are serialised);
// an exception it throws abandons the stitch and reaches the caller.
using StitchProgress = std::function<void(double fraction, const char* stage)>;

// Throws std::invalid_argument for invalid tiles (validate_tiles), pixel sizes that differ by
// more than 0.5 % between tiles, or invalid options (out of range or NaN, e.g. min_peak_ncc
// outside [−1, 1] or negative threads), the message naming the option.
StitchResult stitch(const std::vector<Tile>& tiles, const StitchOptions& opt = {},
                    const StitchProgress& progress = {});

}  // namespace stmarray::stitch
