// Benchmark: Si100Surface evaluation per tip per engine sample, direct vs Si100SurfaceCache,
// side by side in one run at several tip counts, fixed seed.
//
//   scenario   tips on a 100 um grid, each scanning along x at 100 nm/s sampled at 100 kHz
//              (1 pm per sample), default surface (vicinal steps, DBs, defects)
//   reports    mean ns per tip sample (process CPU time), worst sample_many() call (wall, us),
//              speed-up cache/direct; plus sample() at random points (no coherence)
//
// Usage: bench_si100_surface [--smoke] [--json FILE]

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <string>
#include <vector>

#include "tests/benchmarks/bench_args.hpp"
#include "sim/lattice_hash.hpp"
#include "sim/si100_surface.hpp"
#include "sim/surface_cache.hpp"

namespace {

using stmarray::sim::Si100Surface;
using stmarray::sim::Si100SurfaceCache;
using stmarray::sim::Surface;

using stmarray::bench::cpu_seconds;

struct Result {
  int tips = 0;
  double direct_ns = 0, cache_ns = 0, direct_worst_us = 0, cache_worst_us = 0;
};

Result run(const Si100Surface& surface, int tips, int steps) {
  Eigen::ArrayXd x(tips), y(tips), h(tips), phi(tips), sig(tips);
  Si100SurfaceCache cache(surface, {1.0, tips});
  Result r;
  r.tips = tips;
  double sink = 0;
  for (int pass = 0; pass < 2; ++pass) {
    const Surface& s = pass == 0 ? static_cast<const Surface&>(surface) : cache;
    double worst_s = 0;
    const double c0 = cpu_seconds();
    for (int step = 0; step < steps; ++step) {
      for (int k = 0; k < tips; ++k) {
        x[k] = (k % 32) * 1.0e5 + 5.0 + 1e-3 * step;
        y[k] = (k / 32) * 1.0e5 + 5.0 + 0.01 * (k % 7);
      }
      const auto w0 = std::chrono::steady_clock::now();
      s.sample_many(x, y, h, phi, sig);
      const auto w1 = std::chrono::steady_clock::now();
      worst_s = std::max(worst_s, std::chrono::duration<double>(w1 - w0).count());
      sink += h[step % tips];
    }
    const double ns = (cpu_seconds() - c0) * 1e9 / (double(tips) * steps);
    (pass == 0 ? r.direct_ns : r.cache_ns) = ns;
    (pass == 0 ? r.direct_worst_us : r.cache_worst_us) = worst_s * 1e6;
  }
  if (sink == 12345.678) std::printf(" ");  // keep the work observable
  return r;
}

double random_point_ns(const Si100Surface& s, int n) {
  std::vector<double> xs(static_cast<std::size_t>(n)), ys(static_cast<std::size_t>(n));
  for (int i = 0; i < n; ++i) {
    xs[static_cast<std::size_t>(i)] =
        -1e5 + 2e5 * stmarray::sim::unit_from_hash(stmarray::sim::mix64(2 * i));
    ys[static_cast<std::size_t>(i)] =
        -1e5 + 2e5 * stmarray::sim::unit_from_hash(stmarray::sim::mix64(2 * i + 1));
  }
  double sink = 0;
  const double c0 = cpu_seconds();
  for (int i = 0; i < n; ++i)
    sink += s.sample(xs[static_cast<std::size_t>(i)], ys[static_cast<std::size_t>(i)]).height_nm;
  const double ns = (cpu_seconds() - c0) * 1e9 / n;
  if (sink == 12345.678) std::printf(" ");
  return ns;
}

}  // namespace

int main(int argc, char** argv) {
  const auto args = stmarray::bench::parse_bench_args(argc, argv);
  if (!args) return 2;
  const bool smoke = args->smoke;
  const std::string json = args->json;
  Si100Surface::Params p;
  p.seed = 7;
  const Si100Surface surface(p);
  const int steps = smoke ? 100 : 3000;
  const double random_ns = random_point_ns(surface, smoke ? 50000 : 1000000);
  std::vector<Result> results;
  for (const int tips : {16, 256, 1024}) results.push_back(run(surface, tips, steps));

  std::printf("Si100Surface::sample() at random points: %.1f ns\n", random_ns);
  std::printf("%6s %14s %14s %9s %16s %16s\n", "tips", "direct ns", "cache ns", "speed-up",
              "direct worst us", "cache worst us");
  for (const Result& r : results)
    std::printf("%6d %14.1f %14.1f %9.2f %16.1f %16.1f\n", r.tips, r.direct_ns, r.cache_ns,
                r.direct_ns / r.cache_ns, r.direct_worst_us, r.cache_worst_us);

  if (!json.empty()) {
    std::FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
      return 1;
    }
    std::fprintf(f, "{\n  \"benchmark\": \"si100_surface\",\n  \"smoke\": %s,\n  \"seed\": 7,\n",
                 smoke ? "true" : "false");
    std::fprintf(f, "  \"steps\": %d,\n  \"random_point_ns\": %.2f,\n  \"results\": [\n", steps,
                 random_ns);
    for (std::size_t i = 0; i < results.size(); ++i) {
      const Result& r = results[i];
      std::fprintf(f,
                   "    {\"tips\": %d, \"direct_ns_per_sample\": %.2f, \"cache_ns_per_sample\": "
                   "%.2f, \"speedup\": %.3f, \"direct_worst_call_us\": %.2f, "
                   "\"cache_worst_call_us\": %.2f}%s\n",
                   r.tips, r.direct_ns, r.cache_ns, r.direct_ns / r.cache_ns, r.direct_worst_us,
                   r.cache_worst_us, i + 1 < results.size() ? "," : "");
    }
    std::fprintf(f, "  ]\n}\n");
    std::fclose(f);
  }
  return 0;
}
