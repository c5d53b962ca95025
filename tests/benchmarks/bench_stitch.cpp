// bench_stitch — throughput of the stitcher on synthetic Si(100)-2x1:H tiles.
//
// Measures, with fixed seeds, at several sizes, median and worst of `repeats` runs:
//   registration  Mpx of tile data per second (smoothing + NCC + LK over all pairs), target ≥ 10
//   global solve  seconds for 10^4 tiles (100x100, 3 windows per pair, 2500 tips), target ≤ 1
//   end-to-end    Mpx of mosaic per second (period estimate … blending), target ≥ 5
// Threads: 2 (the project's machines). Usage: bench_stitch [--smoke] [--json FILE]
// Full run: exits 1 if a target is missed. --smoke: tiny sizes, no targets, a few seconds.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <string>
#include <vector>

#include "tests/benchmarks/bench_args.hpp"
#include "core/io/atomic_file.hpp"
#include "core/io/json.hpp"
#include "core/stitch/global_solve.hpp"
#include "core/stitch/stitcher.hpp"
#include "core/stitch/synthetic_lattice.hpp"

using namespace stmarray;
using namespace stmarray::stitch;

namespace {

double seconds(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Stats {
  double median = 0, worst = 0;
};

// For rates "worst" is the lowest, for times the highest.
Stats stats(std::vector<double> v, bool higher_is_better) {
  std::sort(v.begin(), v.end());
  return Stats{v[v.size() / 2], higher_is_better ? v.front() : v.back()};
}

// 10^4-tile solve problem: exact correspondences plus 0.02 px noise (as the tests do).
void make_solve_problem(int nx, int ny, std::vector<SolveTile>& tiles,
                        std::vector<SolvePair>& pairs, int& n_tips) {
  std::mt19937_64 rng(4);
  std::uniform_real_distribution<double> u(-1, 1);
  std::normal_distribution<double> n(0, 0.02);
  const double px = 0.1, step = 160 * px;
  const int tips_x = (nx + 1) / 2;
  n_tips = tips_x * ((ny + 1) / 2);
  std::vector<TileTransform> truth;
  std::vector<double> s(n_tips), th(n_tips);
  for (int t = 0; t < n_tips; ++t) {
    s[t] = 1 + 0.003 * u(rng);
    th[t] = 0.0035 * u(rng);
  }
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      const int tip = (x / 2) + tips_x * (y / 2);
      tiles.push_back(SolveTile{Eigen::Vector2d(x * step, y * step), px, tip});
      TileTransform tr;
      tr.scale = s[tip];
      tr.rotation_rad = th[tip];
      tr.translation_nm = tiles.back().nominal_nm + Eigen::Vector2d(0.05 * u(rng), 0.05 * u(rng));
      truth.push_back(tr);
    }
  auto add = [&](int i, int j, bool horizontal) {
    SolvePair p{i, j, {}, true};
    for (int w = 0; w < 3; ++w) {
      const Eigen::Vector2d ui =
          horizontal ? Eigen::Vector2d(180, 33 + 66 * w) : Eigen::Vector2d(33 + 66 * w, 180);
      Eigen::Vector2d uj = truth[j].to_tile(truth[i].to_mosaic(ui, px), px);
      uj += Eigen::Vector2d(n(rng), n(rng));
      p.windows.push_back(SolveWindow{ui, uj, Eigen::Matrix2d::Identity() * 2500.0});
    }
    pairs.push_back(std::move(p));
  };
  for (int y = 0; y < ny; ++y)
    for (int x = 0; x < nx; ++x) {
      if (x + 1 < nx) add(y * nx + x, y * nx + x + 1, true);
      if (y + 1 < ny) add(y * nx + x, (y + 1) * nx + x, false);
    }
}

}  // namespace

int main(int argc, char** argv) {
  const auto args = stmarray::bench::parse_bench_args(argc, argv);
  if (!args) return 2;
  const bool smoke = args->smoke;
  const std::string json_path = args->json;
  const int repeats = smoke ? 1 : 5;
  io::Json out = io::Json::object();
  out["benchmark"] = "stitch";
  out["mode"] = smoke ? "smoke" : "full";
  out["threads"] = 2;
  out["repeats"] = repeats;
  bool ok = true;

  // --- registration and end-to-end at several mosaic sizes ----------------------------------
  struct Size {
    int tips, tiles_per_tip, px;
    double overlap;
  };
  const std::vector<Size> sizes =
      smoke ? std::vector<Size>{{2, 1, 160, 0.2}}
            : std::vector<Size>{{2, 2, 256, 0.15}, {4, 2, 256, 0.15}, {4, 2, 384, 0.15}};
  io::Json& runs = out["stitch_runs"] = io::Json::array();
  double reg_worst_all = 1e300, e2e_worst_all = 1e300;
  for (const Size& sz : sizes) {
    SyntheticLatticeParams p;
    p.tips_x = p.tips_y = sz.tips;
    p.tiles_per_tip_x = p.tiles_per_tip_y = sz.tiles_per_tip;
    p.tile_cols = p.tile_rows = sz.px;
    p.overlap_fraction = sz.overlap;
    p.tip_scale_error = 0.003;
    p.tip_rotation_error_rad = 0.0035;
    p.drift_px = 1.0;
    p.z_offset_range_nm = 0.5;
    p.slope_range = 2e-3;
    p.seed = 17;
    const SyntheticTiles syn = make_synthetic_tiles(p);
    StitchOptions o;
    o.threads = 2;
    o.blend.threads = 2;
    std::vector<double> reg_rate, e2e_rate, total_s;
    StitchResult last;
    for (int r = 0; r < repeats; ++r) {
      last = stmarray::stitch::stitch(syn.tiles, o);
      reg_rate.push_back(last.summary.tile_pixels / last.summary.registration_s / 1e6);
      e2e_rate.push_back(last.summary.mosaic_pixels / last.summary.total_s / 1e6);
      total_s.push_back(last.summary.total_s);
    }
    const Stats reg = stats(reg_rate, true), e2e = stats(e2e_rate, true),
                tot = stats(total_s, false);
    reg_worst_all = std::min(reg_worst_all, reg.worst);
    e2e_worst_all = std::min(e2e_worst_all, e2e.worst);
    const int n_tiles = static_cast<int>(syn.tiles.size());
    std::printf(
        "tiles %3d x %dpx, overlap %.2f: tile data %.2f Mpx, mosaic %.2f Mpx, pairs ok %d/%d | "
        "registration "
        "%.1f Mpx/s (worst %.1f) | end-to-end %.1f Mpx/s (worst %.1f), %.3f s (worst %.3f) | "
        "stages reg %.3f solve %.4f level %.3f blend %.3f s\n",
        n_tiles, sz.px, sz.overlap, last.summary.tile_pixels / 1e6,
        last.summary.mosaic_pixels / 1e6, last.summary.ok, last.summary.pairs, reg.median,
        reg.worst, e2e.median, e2e.worst, tot.median, tot.worst, last.summary.registration_s,
        last.summary.solve_s, last.summary.level_s, last.summary.blend_s);
    io::Json run = io::Json::object();
    run["tiles"] = n_tiles;
    run["tile_px"] = sz.px;
    run["tile_mpx"] = last.summary.tile_pixels / 1e6;
    run["mosaic_mpx"] = last.summary.mosaic_pixels / 1e6;
    run["pairs_ok"] = last.summary.ok;
    run["pairs"] = last.summary.pairs;
    run["registration_mpx_per_s_median"] = reg.median;
    run["registration_mpx_per_s_worst"] = reg.worst;
    run["end_to_end_mpx_per_s_median"] = e2e.median;
    run["end_to_end_mpx_per_s_worst"] = e2e.worst;
    run["total_s_median"] = tot.median;
    run["total_s_worst"] = tot.worst;
    runs.push_back(std::move(run));
  }

  // --- global solve ----------------------------------------------------------------------------
  const int side = smoke ? 20 : 100;
  std::vector<SolveTile> tiles;
  std::vector<SolvePair> pairs;
  int n_tips = 0;
  make_solve_problem(side, side, tiles, pairs, n_tips);
  std::vector<double> solve_s;
  SolveResult sr;
  for (int r = 0; r < repeats; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    sr = solve_global(tiles, n_tips, pairs, SolveOptions{});
    solve_s.push_back(seconds(t0));
  }
  const Stats solve = stats(solve_s, false);
  std::printf("global solve: %d tiles, %zu pairs, %d tips: %.3f s (worst %.3f), residual %.4f px\n",
              side * side, pairs.size(), n_tips, solve.median, solve.worst, sr.residual_rms_px);
  io::Json& js = out["global_solve"] = io::Json::object();
  js["tiles"] = side * side;
  js["pairs"] = static_cast<long long>(pairs.size());
  js["tips"] = n_tips;
  js["seconds_median"] = solve.median;
  js["seconds_worst"] = solve.worst;

  io::Json& tg = out["targets"] = io::Json::object();
  tg["registration_mpx_per_s_min"] = 10.0;
  tg["solve_1e4_tiles_s_max"] = 1.0;
  tg["end_to_end_mpx_per_s_min"] = 5.0;
  if (!smoke) {
    // judged on medians: the machine is shared, worst cases are reported alongside
    for (const io::Json& run : runs.as_array()) {
      ok = ok && run.at("registration_mpx_per_s_median").as_double() >= 10.0;
      ok = ok && run.at("end_to_end_mpx_per_s_median").as_double() >= 5.0;
    }
    ok = ok && solve.median <= 1.0;
  }
  out["targets_met"] = smoke ? io::Json(nullptr) : io::Json(ok);
  out["worst_registration_mpx_per_s"] = reg_worst_all;
  out["worst_end_to_end_mpx_per_s"] = e2e_worst_all;
  if (!json_path.empty()) io::write_file_atomic(json_path, out.dump(2) + "\n");
  if (!smoke) std::printf("targets %s\n", ok ? "met" : "MISSED");
  return ok ? 0 : 1;
}
