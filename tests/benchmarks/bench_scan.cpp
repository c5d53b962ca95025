// Benchmark: what a tile scan costs on top of the engine, side by side in one run at several
// tip counts, fixed seeds.
//
//   baseline   ArrayEngine::run for the scan's sample count, decimation = samples per pixel,
//              no trajectory, no observer (tips held where they are)
//   scan       ScanRunner::run of the same job without ground truth: RasterTrajectory (with
//              creep) + PixelBinner + line records
//   truth      the same with ground truth (true pixel positions and mean heights at them)
//   reports    ns per tip sample (process CPU time) of each, scan/baseline and truth/baseline
//
// Scenario: dedicated channels, piezotube, noise on, default Si(100)-2x1:H, tips 1 um apart with
// calibration errors, every tip approached to constant current; one tile of 16 x L pixels of
// 0.1 nm at 20 nm/s (500 samples per pixel).
//
// Usage: bench_scan [--smoke] [--json FILE]

#include <cstdio>
#include <cstring>
#include <ctime>
#include <memory>
#include <string>
#include <vector>

#include "tests/benchmarks/bench_args.hpp"
#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/raster_schedule.hpp"
#include "core/scan/scan_runner.hpp"
#include "sim/si100_surface.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace {

using namespace stmarray;

using stmarray::bench::cpu_seconds;

struct Result {
  int tips = 0;
  std::int64_t samples = 0;
  double baseline_ns = 0, scan_ns = 0, truth_ns = 0;
};

struct Rig {
  std::unique_ptr<scan::ChipGeometry> geometry;
  std::shared_ptr<tips::SimulatedTipBank> bank;
  std::unique_ptr<engine::ArrayEngine> engine;
};

Rig make(int tips, std::shared_ptr<const sim::Surface> surface) {
  Rig r;
  scan::ChipGeometryParams gp;
  gp.cols = 8;
  gp.rows = (tips + 7) / 8;
  gp.pitch_nm = 1000.0;
  gp.field_nm = 100.0;
  gp.seed = 3;
  gp.errors = scan::CalibrationErrorSpread{};
  r.geometry = std::make_unique<scan::ChipGeometry>(gp);
  tips::SimulatedTipBankConfig cfg;
  cfg.n_tips = tips;
  cfg.seed = 11;
  cfg.initial_gap_nm = 20.0;
  r.geometry->apply_to(cfg);
  r.bank = std::make_shared<tips::SimulatedTipBank>(cfg, surface);
  r.engine = std::make_unique<engine::ArrayEngine>(r.bank);
  for (int k = 0; k < tips; ++k) r.engine->begin_approach(k, 0.5e-9, -2.5);
  engine::RunControl ctl;
  ctl.until_idle = true;
  r.engine->run_seconds(5.0, ctl);
  return r;
}

Result run(int tips, int lines, std::shared_ptr<const sim::Surface> surface) {
  scan::ScanJobSpec job;
  job.tile_nm = 1.6;
  job.pixels = 16;
  job.lines = lines;
  job.speed_nm_per_s = 20.0;
  Result res;
  res.tips = tips;
  for (int pass = 0; pass < 3; ++pass) {
    Rig r = make(tips, surface);
    const scan::RasterSchedule sch(job, r.engine->sample_rate_hz(), r.engine->sample());
    res.samples = sch.total_samples();
    const double c0 = cpu_seconds();
    if (pass == 0) {
      engine::RunControl ctl;
      ctl.decimation = sch.samples_per_pixel();
      r.engine->run(sch.total_samples(), ctl);
    } else {
      scan::ScanRunOptions opt;
      opt.truth = pass == 2;
      scan::ScanRunner runner(*r.engine, *r.geometry);
      const scan::ScanResult out = runner.run(job, opt);
      if (out.status.state != scan::JobState::done)
        std::fprintf(stderr, "scan of %d tips: %s\n", tips, out.status.reason.c_str());
    }
    const double ns = (cpu_seconds() - c0) * 1e9 / (static_cast<double>(tips) * res.samples);
    (pass == 0 ? res.baseline_ns : pass == 1 ? res.scan_ns : res.truth_ns) = ns;
  }
  return res;
}

}  // namespace

int main(int argc, char** argv) {
  const auto args = stmarray::bench::parse_bench_args(argc, argv);
  if (!args) return 2;
  const bool smoke = args->smoke;
  const std::string json = args->json;
  sim::Si100Surface::Params sp;
  sp.seed = 7;
  auto surface = std::make_shared<sim::Si100Surface>(sp);
  const int lines = smoke ? 1 : 8;
  std::vector<Result> results;
  for (const int tips : smoke ? std::vector<int>{4} : std::vector<int>{4, 16, 64})
    results.push_back(run(tips, lines, surface));

  std::printf("%6s %10s %14s %12s %12s %12s %12s\n", "tips", "samples", "baseline ns", "scan ns",
              "truth ns", "scan/base", "truth/base");
  for (const Result& r : results)
    std::printf("%6d %10lld %14.1f %12.1f %12.1f %12.3f %12.3f\n", r.tips,
                static_cast<long long>(r.samples), r.baseline_ns, r.scan_ns, r.truth_ns,
                r.scan_ns / r.baseline_ns, r.truth_ns / r.baseline_ns);
  if (!json.empty()) {
    std::FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
      return 1;
    }
    std::fprintf(f,
                 "{\n  \"benchmark\": \"scan\",\n  \"smoke\": %s,\n  \"seeds\": {\"surface\": 7, "
                 "\"bank\": 11, \"chip\": 3},\n  \"lines\": %d,\n  \"results\": [\n",
                 smoke ? "true" : "false", lines);
    for (std::size_t i = 0; i < results.size(); ++i) {
      const Result& r = results[i];
      std::fprintf(f,
                   "    {\"tips\": %d, \"samples\": %lld, \"baseline_ns_per_tip_sample\": %.2f, "
                   "\"scan_ns_per_tip_sample\": %.2f, \"truth_ns_per_tip_sample\": %.2f, "
                   "\"scan_over_baseline\": %.4f, \"truth_over_baseline\": %.4f}%s\n",
                   r.tips, static_cast<long long>(r.samples), r.baseline_ns, r.scan_ns, r.truth_ns,
                   r.scan_ns / r.baseline_ns, r.truth_ns / r.baseline_ns,
                   i + 1 < results.size() ? "," : "");
    }
    std::fprintf(f, "  ]\n}\n");
    std::fclose(f);
  }
  return 0;
}
