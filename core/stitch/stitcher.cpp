#include "core/stitch/stitcher.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>
#include <unordered_map>

#include "core/stitch/lattice_period.hpp"
#include "core/stitch/overlap.hpp"
#include "core/stitch/registration_image.hpp"

namespace stmarray::stitch {

const char* to_string(PairFlag f) noexcept {
  switch (f) {
    case PairFlag::kOk:
      return "ok";
    case PairFlag::kAmbiguous:
      return "ambiguous";
    case PairFlag::kNoMatch:
      return "no_match";
    case PairFlag::kLowOverlap:
      return "low_overlap";
    case PairFlag::kOutlier:
      return "outlier";
    case PairFlag::kSheared:
      return "sheared";
  }
  return "?";
}

namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

int thread_count(int requested) {
  if (requested > 0) return requested;
  return static_cast<int>(std::min(2u, std::max(1u, std::thread::hardware_concurrency())));
}

template <typename F>
void parallel_for(std::size_t n, int threads, F&& body) {
  // An exception in a worker is carried to the caller (a thrown-through std::thread would
  // terminate the process); the remaining work is abandoned.
  std::atomic<std::size_t> next{0};
  std::exception_ptr error;
  std::mutex error_mutex;
  auto worker = [&] {
    try {
      for (std::size_t k = next++; k < n; k = next++) body(k);
    } catch (...) {
      std::lock_guard<std::mutex> lock(error_mutex);
      if (!error) error = std::current_exception();
      next = n;
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads && static_cast<std::size_t>(t) < n; ++t) pool.emplace_back(worker);
  worker();
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

// Pairs of tiles whose nominal rectangles overlap, via a hash grid of cell = largest tile side.
std::vector<std::pair<int, int>> candidate_pairs(const std::vector<Tile>& tiles) {
  double cell = 0;
  for (const Tile& t : tiles)
    cell = std::max(cell, std::max(t.height_nm.cols(), t.height_nm.rows()) * t.pixel_nm);
  auto key = [](long x, long y) { return (static_cast<long long>(x) << 32) ^ (y & 0xffffffffLL); };
  std::unordered_map<long long, std::vector<int>> grid;
  for (int k = 0; k < static_cast<int>(tiles.size()); ++k) {
    const Eigen::Vector2d o = tiles[k].nominal_origin_nm / cell;
    grid[key(static_cast<long>(std::floor(o.x())), static_cast<long>(std::floor(o.y())))].push_back(
        k);
  }
  std::vector<std::pair<int, int>> out;
  for (int k = 0; k < static_cast<int>(tiles.size()); ++k) {
    const Tile& a = tiles[k];
    const Eigen::Vector2d o = a.nominal_origin_nm / cell;
    const long gx = static_cast<long>(std::floor(o.x())), gy = static_cast<long>(std::floor(o.y()));
    for (long dy = -1; dy <= 1; ++dy)
      for (long dx = -1; dx <= 1; ++dx) {
        const auto it = grid.find(key(gx + dx, gy + dy));
        if (it == grid.end()) continue;
        for (int j : it->second) {
          if (j <= k) continue;
          const Tile& b = tiles[j];
          const double ax1 = a.nominal_origin_nm.x() + (a.height_nm.cols() - 1) * a.pixel_nm;
          const double ay1 = a.nominal_origin_nm.y() + (a.height_nm.rows() - 1) * a.pixel_nm;
          const double bx1 = b.nominal_origin_nm.x() + (b.height_nm.cols() - 1) * b.pixel_nm;
          const double by1 = b.nominal_origin_nm.y() + (b.height_nm.rows() - 1) * b.pixel_nm;
          const double ox =
              std::min(ax1, bx1) - std::max(a.nominal_origin_nm.x(), b.nominal_origin_nm.x());
          const double oy =
              std::min(ay1, by1) - std::max(a.nominal_origin_nm.y(), b.nominal_origin_nm.y());
          if (ox > 0 && oy > 0) out.emplace_back(k, j);
        }
      }
  }
  std::sort(out.begin(), out.end());
  return out;
}

void register_pair(const std::vector<Tile>& tiles, const std::vector<const Image*>& images,
                   const std::vector<TileTransform>& tr, const RegistrationOptions& ropt,
                   const StitchOptions& opt, PairResult& pr) {
  const Tile& a = tiles[pr.i];
  const Tile& b = tiles[pr.j];
  pr.windows.clear();
  pr.peak_ncc = -1;
  pr.peak_ratio = 0;
  pr.measured_offset_nm.setZero();
  const Eigen::Vector2i M = registration_margin_px(ropt.search_radius_px, ropt.guard_px);
  const Eigen::Vector2d inset_b(M.x() + 3.0, M.y() + 3.0);
  const auto rect = overlap_in_a(a, tr[pr.i], b, tr[pr.j], 1.0, inset_b);
  if (!rect || std::min(rect->cols, rect->rows) < opt.min_overlap_px ||
      std::max(rect->cols, rect->rows) < opt.min_window_px ||
      static_cast<long>(rect->cols) * rect->rows < opt.min_overlap_area_px) {
    pr.flag = PairFlag::kLowOverlap;
    return;
  }
  const bool along_x = rect->cols >= rect->rows;
  const int length = along_x ? rect->cols : rect->rows;
  const int n_win = std::max(1, std::min(opt.windows_per_pair, length / opt.min_window_px));
  std::vector<PixelRect> wins;
  std::vector<Eigen::Vector2d> preds, ub_pred;
  for (int w = 0; w < n_win; ++w) {
    const int begin = length * w / n_win, end = length * (w + 1) / n_win;
    PixelRect win = *rect;
    if (along_x) {
      win.c0 = rect->c0 + begin;
      win.cols = end - begin;
    } else {
      win.r0 = rect->r0 + begin;
      win.rows = end - begin;
    }
    const Eigen::Vector2d ua(win.c0 + 0.5 * (win.cols - 1), win.r0 + 0.5 * (win.rows - 1));
    const Eigen::Vector2d ub = tr[pr.j].to_tile(tr[pr.i].to_mosaic(ua, a.pixel_nm), b.pixel_nm);
    wins.push_back(win);
    preds.push_back(ub - ua);
    ub_pred.push_back(ub);
  }
  pr.windows = register_windows(*images[pr.i], *images[pr.j], wins, preds, ropt);
  int n_ok = 0;
  bool any_ambiguous = false, sheared = false;
  for (std::size_t w = 0; w < pr.windows.size(); ++w) {
    const WindowMatch& m = pr.windows[w];
    any_ambiguous = any_ambiguous || m.status == WindowStatus::kAmbiguous;
    // Windows against each other: their deviations from the prediction (which carries the
    // current scale/rotation) may differ by what the similarity can explain, not more. Refined
    // shifts where both windows refined; else their own integer peaks where both are unique
    // (± ½ px rounding each) — also when the summed map was ambiguous, as a shear makes it.
    for (std::size_t v = 0; v < w; ++v) {
      const WindowMatch& o = pr.windows[v];
      const double allowed = std::max(opt.shear_floor_px, opt.max_shear * (m.u_a - o.u_a).norm());
      if (m.status == WindowStatus::kOk && o.status == WindowStatus::kOk)
        sheared = sheared || ((m.u_b - ub_pred[w]) - (o.u_b - ub_pred[v])).norm() > allowed;
      else if (m.own_unique && o.own_unique)
        sheared = sheared || ((m.u_a + m.own_shift_px - ub_pred[w]) -
                              (o.u_a + o.own_shift_px - ub_pred[v]))
                                     .norm() > allowed + 1.0;
    }
    pr.peak_ncc = std::max(pr.peak_ncc, m.peak_ncc);
    pr.peak_ratio = std::max(pr.peak_ratio, m.peak_ratio);
    if (m.status == WindowStatus::kOk) {
      pr.measured_offset_nm += (m.u_b - ub_pred[w]) * b.pixel_nm;
      ++n_ok;
    }
  }
  if (n_ok > 0) pr.measured_offset_nm /= static_cast<double>(n_ok);
  pr.flag = sheared         ? PairFlag::kSheared
             : any_ambiguous ? PairFlag::kAmbiguous
             : n_ok > 0      ? PairFlag::kOk
                             : PairFlag::kNoMatch;
}

}  // namespace

StitchResult stitch(const std::vector<Tile>& tiles, const StitchOptions& opt,
                    const StitchProgress& progress) {
  const auto t_start = Clock::now();
  std::mutex progress_mutex;
  auto report = [&](double fraction, const char* stage) {
    if (!progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    progress(fraction, stage);
  };
  // Shares of the run: registration is most of it; the rest are single steps.
  constexpr double kRegistrationEnd = 0.7, kReregistrationEnd = 0.8, kSolveEnd = 0.85,
                   kLevelEnd = 0.95;
  // Counted under the lock, so fractions reach the callback in increasing order.
  std::size_t pairs_done = 0;
  auto pair_done = [&](double from, double to, std::size_t total, const char* stage) {
    if (!progress) return;
    std::lock_guard<std::mutex> lock(progress_mutex);
    progress(from + (to - from) * static_cast<double>(++pairs_done) / total, stage);
  };
  validate_tiles(tiles);
  if (opt.windows_per_pair < 1 || opt.min_window_px < 4 || opt.min_overlap_px < 4)
    throw std::invalid_argument(
        "stitch: windows_per_pair ≥ 1, min_window_px ≥ 4, min_overlap_px ≥ 4");
  if (!(opt.radius_fraction_of_period > 0 && opt.radius_fraction_of_period < 0.5))
    throw std::invalid_argument(
        "stitch: radius_fraction_of_period must be in (0, 0.5): a wider "
        "window would contain the next lattice-equivalent match");
  if (!(opt.ambiguity_ratio >= 1.0))
    throw std::invalid_argument("stitch: ambiguity_ratio must be ≥ 1 (1 = flag only exact ties)");
  if (!(opt.min_peak_margin >= 0.0))
    throw std::invalid_argument("stitch: min_peak_margin must be ≥ 0 (NCC units; 0 = ratio only)");
  if (!(opt.search_radius_nm.allFinite() && opt.search_radius_nm.minCoeff() >= 0))
    throw std::invalid_argument("stitch: search_radius_nm must be ≥ 0 per axis (0 = automatic)");
  if (!(opt.prior_uncertainty_nm.allFinite() && opt.prior_uncertainty_nm.minCoeff() >= 0))
    throw std::invalid_argument(
        "stitch: prior_uncertainty_nm must be ≥ 0 nm per axis (σ of each tile's nominal "
        "position error; 0 = unknown)");
  if (!(opt.prior_uncertainty_k > 0) || !(opt.refine_margin_px >= 0))
    throw std::invalid_argument(
        "stitch: prior_uncertainty_k must be > 0 (e.g. 3) and refine_margin_px ≥ 0");
  if (!(opt.max_shear > 0) || !(opt.shear_floor_px > 0))
    throw std::invalid_argument(
        "stitch: max_shear (e.g. 0.02) and shear_floor_px (e.g. 0.5) must be > 0");
  if (!(opt.min_peak_ncc >= -1.0 && opt.min_peak_ncc <= 1.0))
    throw std::invalid_argument("stitch: min_peak_ncc must be in [-1, 1] (an NCC; default 0.3), got " +
                                std::to_string(opt.min_peak_ncc));
  if (!(opt.min_outlier_px >= 0 && std::isfinite(opt.min_outlier_px)))
    throw std::invalid_argument("stitch: min_outlier_px must be finite and ≥ 0 px (default 0.25)");
  if (opt.min_overlap_area_px < 0)
    throw std::invalid_argument("stitch: min_overlap_area_px must be ≥ 0 px (default 256)");
  if (opt.threads < 0 || opt.blend.threads < 0 || opt.levelling.threads < 0)
    throw std::invalid_argument("stitch: threads must be ≥ 0 (0 = automatic, up to 2)");
  if (!(opt.fallback_radius_px > 0) || !(opt.registration_blur_px >= 0) ||
      !(opt.prior_sigma_nm >= 0) || !(opt.scale_prior_sigma > 0) || !(opt.outlier_k > 0))
    throw std::invalid_argument(
        "stitch: fallback_radius_px, scale_prior_sigma and outlier_k must be "
        "> 0; registration_blur_px and prior_sigma_nm ≥ 0");
  StitchResult res;
  const int n = static_cast<int>(tiles.size());
  if (n == 0) return res;
  double px_mean = 0;
  int k_min = 0, k_max = 0;
  for (int k = 0; k < n; ++k) {
    px_mean += tiles[k].pixel_nm;
    if (tiles[k].pixel_nm < tiles[k_min].pixel_nm) k_min = k;
    if (tiles[k].pixel_nm > tiles[k_max].pixel_nm) k_max = k;
  }
  px_mean /= n;
  // between any two tiles, i.e. largest against smallest (against the mean, two tiles 1 %
  // apart would each be within 0.5 %); 0.5 % itself, up to rounding, is within
  const double spread = tiles[k_max].pixel_nm / tiles[k_min].pixel_nm - 1;
  if (spread > 0.005 + 1e-12) {
    auto who = [&](int k) {
      char buf[96];
      std::snprintf(buf, sizeof buf, "tile %d (id %d) has pixel_nm %.6g", k, tiles[k].id,
                    tiles[k].pixel_nm);
      return std::string(buf);
    };
    char pct[32];
    std::snprintf(pct, sizeof pct, "%.2f %%", 100 * spread);
    throw std::invalid_argument("stitch: pixel sizes differ by " + std::string(pct) + " (" +
                                who(k_max) + ", " + who(k_min) +
                                "); resample tiles to one pixel size (within 0.5 %) first");
  }
  const int threads = thread_count(opt.threads);

  // tips → compact indices
  std::map<int, int> tip_index;
  for (const Tile& t : tiles) tip_index.emplace(t.tip, 0);
  {
    int k = 0;
    for (auto& kv : tip_index) kv.second = k++;
  }

  // 1. search radius. The period is estimated on plane-removed copies of up to
  // kPeriodSampleTiles tiles spread over the list. Across a single-layer step of Si(100) the rows
  // turn by 90°, so the along-x period on one terrace is the across-x one on the next, and a
  // sampled tile may show either: the radius of both axes comes from the shortest period seen
  // on any axis (a wrong-period match is then out of reach on every terrace).
  constexpr int kPeriodSampleTiles = 8;
  Eigen::Vector2d radius_nm = opt.search_radius_nm;
  double shortest_period_nm = 0;
  {
    std::vector<double> px_, py_;
    const int m = std::min(n, kPeriodSampleTiles);
    for (int k = 0; k < m; ++k) {
      const Tile& t = tiles[static_cast<std::size_t>(k) * (n - 1) / std::max(1, m - 1)];
      const Image plane_removed = registration_image(t.height_nm, 0.0);
      // pixels without data as the removed plane (0): the autocorrelation has no NaN to skip
      const Eigen::Vector2d p = estimate_lattice_period_px(
          plane_removed.isFinite().select(plane_removed, Image::Zero(t.height_nm.rows(),
                                                                     t.height_nm.cols())));
      if (p.x() > 0) px_.push_back(p.x() * px_mean);
      if (p.y() > 0) py_.push_back(p.y() * px_mean);
    }
    auto med = [](std::vector<double> v) {
      if (v.empty()) return 0.0;
      std::sort(v.begin(), v.end());
      return v[v.size() / 2];
    };
    res.summary.lattice_period_nm = Eigen::Vector2d(med(px_), med(py_));
    for (const std::vector<double>* v : {&px_, &py_})
      for (double x : *v) shortest_period_nm = shortest_period_nm > 0 ? std::min(shortest_period_nm, x) : x;
  }
  for (int ax = 0; ax < 2; ++ax) {
    if (radius_nm(ax) > 0) continue;
    if (opt.prior_uncertainty_nm(ax) > 0) {
      // the pair's offset error is the difference of two tiles' errors: σ_pair = √2·σ
      radius_nm(ax) = opt.prior_uncertainty_k * std::sqrt(2.0) * opt.prior_uncertainty_nm(ax) +
                      opt.refine_margin_px * px_mean;
      continue;
    }
    radius_nm(ax) = shortest_period_nm > 0 ? opt.radius_fraction_of_period * shortest_period_nm
                                           : opt.fallback_radius_px * px_mean;
  }
  res.summary.search_radius_nm = radius_nm;
  res.summary.prior_uncertainty_nm = opt.prior_uncertainty_nm;
  res.summary.window_holds_several_periods =
      shortest_period_nm > 0 && radius_nm.maxCoeff() >= 0.5 * shortest_period_nm;
  RegistrationOptions ropt;
  ropt.search_radius_px = radius_nm / px_mean;
  // Guard band beyond the window: R/2, but at most a period (+1 px) — that already puts every
  // lattice-equivalent of a peak at the window's edge on the map, and a wider band would only
  // eat overlap (the map's margin is taken from the overlap on both sides).
  for (int ax = 0; ax < 2; ++ax)
    ropt.guard_px(ax) =
        shortest_period_nm > 0
            ? std::min(0.5 * ropt.search_radius_px(ax), shortest_period_nm / px_mean + 1.0)
            : 0.5 * ropt.search_radius_px(ax);
  ropt.ambiguity_ratio = opt.ambiguity_ratio;
  ropt.min_peak_margin = opt.min_peak_margin;
  ropt.min_peak_ncc = opt.min_peak_ncc;

  // 2.–3. pairs and registration around the nominal positions
  std::vector<TileTransform> tr(tiles.size());
  for (int k = 0; k < n; ++k) {
    tr[k].id = tiles[k].id;
    tr[k].tip = tiles[k].tip;
    tr[k].translation_nm = tiles[k].nominal_origin_nm;
  }
  const auto t_reg = Clock::now();
  // Registration correlates plane-removed, lightly smoothed copies (registration_image.hpp).
  // The blur is capped at a fifth of the shortest lattice period (which it then attenuates to
  // 45 %): at 0.125 nm pixels the 0.384 nm dimer period spans 3 px, and σ = 1 px would leave 12 %.
  const double blur_px = shortest_period_nm > 0
                             ? std::min(opt.registration_blur_px, 0.2 * shortest_period_nm / px_mean)
                             : opt.registration_blur_px;
  res.summary.registration_blur_px = blur_px;
  std::vector<Image> reg_images(tiles.size());
  parallel_for(tiles.size(), threads, [&](std::size_t k) {
    reg_images[k] = registration_image(tiles[k].height_nm, blur_px);
  });
  std::vector<const Image*> images(tiles.size());
  for (std::size_t k = 0; k < tiles.size(); ++k) images[k] = &reg_images[k];
  const auto cand = candidate_pairs(tiles);
  res.pairs.resize(cand.size());
  for (std::size_t q = 0; q < cand.size(); ++q) {
    res.pairs[q].i = cand[q].first;
    res.pairs[q].j = cand[q].second;
    res.pairs[q].id_i = tiles[cand[q].first].id;
    res.pairs[q].id_j = tiles[cand[q].second].id;
  }
  report(0.0, "registration");
  parallel_for(res.pairs.size(), threads, [&](std::size_t q) {
    register_pair(tiles, images, tr, ropt, opt, res.pairs[q]);
    pair_done(0.0, kRegistrationEnd, res.pairs.size(), "registration");
  });
  res.summary.registration_s = seconds_since(t_reg);
  report(kRegistrationEnd, "solve");

  // 4. global solve
  std::vector<SolveTile> stiles(tiles.size());
  for (int k = 0; k < n; ++k)
    stiles[k] =
        SolveTile{tiles[k].nominal_origin_nm, tiles[k].pixel_nm, tip_index.at(tiles[k].tip)};
  SolveOptions sopt;
  sopt.prior_sigma_nm = opt.prior_sigma_nm > 0                   ? opt.prior_sigma_nm
                        : opt.prior_uncertainty_nm.maxCoeff() > 0 ? opt.prior_uncertainty_nm.maxCoeff()
                                                                  : radius_nm.maxCoeff();
  sopt.scale_prior_sigma = opt.scale_prior_sigma;
  sopt.estimate_similarity = opt.estimate_similarity;
  sopt.outlier_k = opt.outlier_k;
  sopt.min_outlier_px = opt.min_outlier_px;
  auto to_solve_pairs = [&] {
    std::vector<SolvePair> sp(res.pairs.size());
    for (std::size_t q = 0; q < res.pairs.size(); ++q) {
      const PairResult& p = res.pairs[q];
      sp[q].i = p.i;
      sp[q].j = p.j;
      sp[q].active = p.flag == PairFlag::kOk;
      if (!sp[q].active) continue;
      for (const WindowMatch& w : p.windows)
        if (w.status == WindowStatus::kOk)
          sp[q].windows.push_back(SolveWindow{w.u_a, w.u_b, w.information});
    }
    return sp;
  };
  const int n_tips = static_cast<int>(tip_index.size());
  auto t_solve = Clock::now();
  SolveResult sol = solve_global(stiles, n_tips, to_solve_pairs(), sopt);
  res.summary.solve_s = seconds_since(t_solve);
  auto apply = [&](const SolveResult& s) {
    for (int k = 0; k < n; ++k) {
      const int t = stiles[k].tip_index;
      tr[k].translation_nm = s.translation_nm[k];
      tr[k].scale = s.scale[t];
      tr[k].rotation_rad = s.rotation_rad[t];
      tr[k].connected = s.tile_connected[k];
    }
  };
  apply(sol);

  // 5. re-register flagged pairs around the solved geometry
  if (opt.reregister_flagged) {
    std::vector<std::size_t> redo;
    for (std::size_t q = 0; q < res.pairs.size(); ++q)
      if (res.pairs[q].flag == PairFlag::kAmbiguous || res.pairs[q].flag == PairFlag::kNoMatch)
        redo.push_back(q);
    if (!redo.empty()) {
      const auto t2 = Clock::now();
      pairs_done = 0;
      parallel_for(redo.size(), threads, [&](std::size_t k) {
        register_pair(tiles, images, tr, ropt, opt, res.pairs[redo[k]]);
        res.pairs[redo[k]].registrations = 2;
        pair_done(kRegistrationEnd, kReregistrationEnd, redo.size(), "reregistration");
      });
      res.summary.registration_s += seconds_since(t2);
      for (std::size_t q : redo) res.summary.reregistered_ok += res.pairs[q].flag == PairFlag::kOk;
      if (res.summary.reregistered_ok > 0) {
        t_solve = Clock::now();
        sol = solve_global(stiles, n_tips, to_solve_pairs(), sopt);
        res.summary.solve_s += seconds_since(t_solve);
        apply(sol);
      }
    }
  }
  for (std::size_t q = 0; q < res.pairs.size(); ++q) {
    res.pairs[q].residual_px = sol.pair_residual_px[q];
    if (res.pairs[q].flag == PairFlag::kOk && sol.pair_outlier[q])
      res.pairs[q].flag = PairFlag::kOutlier;
  }

  report(kSolveEnd, "levelling");
  // 6. levelling
  std::vector<std::pair<int, int>> accepted;
  for (const PairResult& p : res.pairs)
    if (p.flag == PairFlag::kOk) accepted.emplace_back(p.i, p.j);
  if (opt.level) {
    const auto t_level = Clock::now();
    LevelOptions lopt = opt.levelling;
    if (lopt.threads <= 0) lopt.threads = threads;
    const LevelResult lr = level_tiles(tiles, tr, accepted, lopt);
    res.summary.overlap_height_rms_nm = lr.overlap_rms_nm;
    res.summary.level_s = seconds_since(t_level);
  }

  report(kLevelEnd, "blending");
  // 7. blending
  if (opt.make_mosaic) {
    const auto t_blend = Clock::now();
    BlendOptions bopt = opt.blend;
    if (bopt.threads <= 0) bopt.threads = threads;
    Mosaic m = blend_mosaic(tiles, tr, bopt);
    res.mosaic_height_nm = std::move(m.height_nm);
    res.weight = std::move(m.weight);
    res.mosaic_channels = std::move(m.channels);
    res.pixel_nm = m.pixel_nm;
    res.origin_nm = m.origin_nm;
    res.summary.blend_s = seconds_since(t_blend);
  }
  res.transforms = std::move(tr);

  // summary
  StitchSummary& s = res.summary;
  s.pairs = static_cast<int>(res.pairs.size());
  for (const PairResult& p : res.pairs) {
    switch (p.flag) {
      case PairFlag::kOk:
        ++s.ok;
        s.residual_max_px = std::max(s.residual_max_px, p.residual_px);
        break;
      case PairFlag::kAmbiguous:
        ++s.ambiguous;
        break;
      case PairFlag::kNoMatch:
        ++s.no_match;
        break;
      case PairFlag::kLowOverlap:
        ++s.low_overlap;
        break;
      case PairFlag::kOutlier:
        ++s.outlier;
        break;
      case PairFlag::kSheared:
        ++s.sheared;
        break;
    }
  }
  s.residual_rms_px = sol.residual_rms_px;
  for (const TileTransform& t : res.transforms) s.disconnected_tiles += !t.connected;
  for (const Tile& t : tiles) s.tile_pixels += static_cast<long long>(t.height_nm.size());
  s.mosaic_pixels = static_cast<long long>(res.mosaic_height_nm.size());
  s.total_s = seconds_since(t_start);
  report(1.0, "done");
  return res;
}

}  // namespace stmarray::stitch
