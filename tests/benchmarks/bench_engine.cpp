// Benchmark: the optimised ArrayEngine against the frozen naive reference engine
// (tests/benchmarks/naive/naive_engine.hpp), side by side in one process, interleaved, on
// identical configuration and seeds.
//
//   cases      N in {1, 16, 64, 256, 1024, 4096} tips x {dedicated, shared: 4 tips per channel};
//              the optimised engine at 1 and 2 threads (the naive one is single-threaded)
//   state      steady di/dz tracking on every tip (tests/benchmarks/naive/paired_engines.hpp):
//              modulation, DAC, HV amp, piezo ZOH with thermal noise, junction, shot noise,
//              channel sums, preamp with noise, ADC, notch bank, lock-in, ln, PI all active.
//              Flat surface (constant fields): the surface has its own benchmark, and its cost
//              would be the same in both engines.
//   timing     per repetition, alternating: naive, optimised 1 thread, optimised 2 threads;
//              best of 5. Thread CPU time (CLOCK_THREAD_CPUTIME_ID) for single-threaded runs;
//              wall time (CLOCK_MONOTONIC) and process CPU time for 2-thread runs. Sample
//              counts are sized from a probe so each measurement takes ~0.4 s (naive ~0.4 s).
//              The optimised engine runs as users run it: time blocks (chunks of tips stepped
//              through up to a recorded block of samples each; bit-identical to stepping every
//              tip one sample at a time). A separate pass steps sample by sample, as a hardware
//              port must, and times every sample (wall) for the mean and worst per-sample time
//              (timed_threads: the threads that pass used; sample by sample, 2 threads need
//              EngineConfig::min_tips_per_thread_sample_by_sample tips each).
//   reports    tip_samples_per_s (N x samples / time), naive_tip_samples_per_s, ratio_vs_naive,
//              realtime_factor (simulated s per wall s at 100 kHz), per-sample mean/worst, table
//              on stdout and --json FILE. For threads = 2: tip_samples_per_s is from wall time
//              (two cores), per_core_tip_samples_per_s from process CPU time, and ratio_vs_naive
//              divides by the single-threaded naive throughput of the same case.
//
// Usage: bench_engine [--smoke] [--json FILE] [--n N]
//   --smoke   N in {1, 64}, short warm-up, fixed small sample counts, 1 repetition (seconds)
//   --n N     only this tip count (for quick looks)

#include <time.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "tests/benchmarks/bench_args.hpp"
#include "sim/surface.hpp"
#include "tests/benchmarks/naive/naive_engine.hpp"
#include "tests/benchmarks/naive/paired_engines.hpp"

namespace {

using namespace stmarray;
using engine::naive::NaiveArrayEngine;
using engine::naive::PairedEngines;
using engine::naive::PairedSetup;

constexpr std::uint64_t kSeed = 20240611;
constexpr int kTipsPerSharedChannel = 4;

double clock_s(clockid_t id) {
  timespec ts{};
  clock_gettime(id, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
double thread_cpu_s() { return clock_s(CLOCK_THREAD_CPUTIME_ID); }
double process_cpu_s() { return clock_s(CLOCK_PROCESS_CPUTIME_ID); }
double wall_s() { return clock_s(CLOCK_MONOTONIC); }

// Constant fields everywhere: what the engines do per sample, not what a surface model costs.
class FlatSurface final : public sim::Surface {
 public:
  sim::SurfaceSample sample(double, double) const override { return {}; }
  void sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd&, Eigen::ArrayXd& height_nm,
                   Eigen::ArrayXd& barrier_eV,
                   Eigen::ArrayXd& conductance_S) const noexcept override {
    const sim::SurfaceSample s;
    for (Eigen::Index k = 0; k < x_nm.size(); ++k) {
      height_nm[k] = s.height_nm;
      barrier_eV[k] = s.barrier_eV;
      conductance_S[k] = s.conductance_S;
    }
  }
  // The engine's path (per sample, per range of tips): constants, like every surface's batch
  // path is its own vectorised loop (the default falls back to a virtual sample() per tip).
  void sample_range(const Eigen::ArrayXd&, const Eigen::ArrayXd&, Eigen::ArrayXd& height_nm,
                    Eigen::ArrayXd& barrier_eV, Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                    Eigen::Index end) const noexcept override {
    const sim::SurfaceSample s;
    const Eigen::Index m = end - begin;
    height_nm.segment(begin, m).setConstant(s.height_nm);
    barrier_eV.segment(begin, m).setConstant(s.barrier_eV);
    conductance_S.segment(begin, m).setConstant(s.conductance_S);
  }
};

// The machine's double-precision arithmetic peak, measured: twelve independent chains of
// 8-wide multiplies (one AVX-512 register each where the build has AVX-512; the compiler splits
// them into narrower registers elsewhere), enough to cover the multiply's latency on every
// current x86 core. No memory traffic, no dependence between chains, so it runs at the FP
// ports' throughput. The chains' product is returned so none of it can be dropped. Reported as
// lane operations per second: the ceiling for any engine on this machine, whatever its code.
struct Peak {
  double lane_ops_per_s = 0.0;
  double checksum = 0.0;
};

Peak measure_peak(double seconds) {
  using Lanes = double __attribute__((vector_size(64)));
  constexpr int kChains = 12;
  constexpr int kLanes = 8;
  constexpr std::int64_t kInner = 1 << 20;
  Lanes a[kChains];
  for (int i = 0; i < kChains; ++i) a[i] = Lanes{} + (1.0 + 1e-3 * i);
  const Lanes m = Lanes{} + (1.0 - 1e-12);
  Peak best;
  const double t_end = thread_cpu_s() + seconds;
  while (thread_cpu_s() < t_end) {
    const double t0 = thread_cpu_s();
    for (std::int64_t n = 0; n < kInner; ++n)
      for (int i = 0; i < kChains; ++i) a[i] *= m;
    const double t = thread_cpu_s() - t0;
    best.lane_ops_per_s =
        std::max(best.lane_ops_per_s, static_cast<double>(kChains) * kLanes * kInner / t);
  }
  for (int i = 0; i < kChains; ++i)
    for (int l = 0; l < kLanes; ++l) best.checksum += a[i][l];
  return best;
}

struct Timing {
  double thread_cpu = 1e300, process_cpu = 1e300, wall = 1e300;
  void keep_best(double t, double p, double w) {
    thread_cpu = std::min(thread_cpu, t);
    process_cpu = std::min(process_cpu, p);
    wall = std::min(wall, w);
  }
};

struct PerSample {
  double mean_us = NAN, worst_us = NAN, p99_us = NAN;
};

PerSample summarise(std::vector<double>& us) {
  PerSample r;
  if (us.empty()) return r;
  double sum = 0, worst = 0;
  for (double u : us) {
    sum += u;
    worst = std::max(worst, u);
  }
  r.mean_us = sum / static_cast<double>(us.size());
  r.worst_us = worst;
  const std::size_t i99 = std::min(us.size() - 1, static_cast<std::size_t>(0.99 * us.size()));
  std::nth_element(us.begin(), us.begin() + static_cast<std::ptrdiff_t>(i99), us.end());
  r.p99_us = us[i99];
  return r;
}

// Times every sample of an optimised run: positions() is called once per sample (per thread's
// tip range) just before the sample's work, so the wall time between two calls for the range
// that starts at tip 0 is one sample. It writes the held lateral position (0, 0), as without it.
class SampleTimer final : public engine::LateralTrajectory {
 public:
  explicit SampleTimer(std::size_t expected) { us_.reserve(expected); }
  void positions(std::int64_t, Eigen::Index begin, Eigen::Index end, Eigen::ArrayXd& x_nm,
                 Eigen::ArrayXd& y_nm) noexcept override {
    for (Eigen::Index k = begin; k < end; ++k) x_nm[k] = y_nm[k] = 0.0;
    if (begin != 0) return;
    const double now = wall_s();
    if (have_prev_ && us_.size() < us_.capacity()) us_.push_back((now - prev_) * 1e6);
    prev_ = now;
    have_prev_ = true;
  }
  std::vector<double>& samples_us() { return us_; }

 private:
  std::vector<double> us_;
  double prev_ = 0.0;
  bool have_prev_ = false;
};

struct CaseResult {
  int n_tips = 0;
  bool shared = false;
  Eigen::Index n_channels = 0, tips_per_channel = 1;
  std::int64_t samples = 0, samples_2 = 0, naive_samples = 0;  // optimised 1 / 2 threads, naive
  Timing naive, opt1, opt2;
  int effective_threads_2 = 1;
  int per_sample_threads_2 = 1;  // threads of the sample-by-sample timing pass at threads = 2
  PerSample naive_ps, opt1_ps, opt2_ps;
  bool steady = true;  // every tip of both engines tracking in constant di/dz throughout
  std::string note;
};

std::int64_t round_blocks(double samples, std::int64_t lo, std::int64_t hi) {
  const auto s = static_cast<std::int64_t>(std::llround(samples / 100.0)) * 100;
  return std::clamp<std::int64_t>(s, lo, hi);
}

CaseResult run_case(int n, bool shared, bool smoke, int reps, double target_s) {
  PairedSetup setup;
  setup.n_tips = n;
  setup.tips_per_channel = shared ? kTipsPerSharedChannel : 1;
  setup.seed = kSeed;
  PairedEngines p = engine::naive::make_paired(setup, std::make_shared<FlatSurface>());
  CaseResult r;
  r.n_tips = n;
  r.shared = shared;
  r.n_channels = p.bank->n_channels();
  r.tips_per_channel = p.bank->topology().max_tips_per_channel();

  // Into the steady state (not timed): open loop while the lock-ins settle, then closed loops.
  const std::int64_t w_open = smoke ? 500 : 2000, w_closed = smoke ? 500 : 3000;
  engine::naive::engage_open_loop(p);
  p.optimised->set_threads(1);
  p.optimised->run(w_open);
  p.naive->run(w_open);
  engine::naive::close_loops(p);
  p.optimised->run(w_closed);
  p.naive->run(w_closed);
  auto check_steady = [&](const char* when) {
    const Eigen::Index a = engine::naive::optimised_tracking(p),
                       b = engine::naive::naive_tracking(p);
    if (a != n || b != n) {
      r.steady = false;
      r.note += std::string(when) + ": tracking optimised " + std::to_string(a) + "/" +
                std::to_string(n) + ", naive " + std::to_string(b) + "/" + std::to_string(n) + "; ";
    }
  };
  check_steady("after warm-up");

  // Sample counts: a probe of each engine, then ~target_s per measurement.
  if (smoke) {
    r.samples = r.samples_2 = 2000;
    r.naive_samples = 500;
  } else {
    const std::int64_t probe_n = round_blocks(std::max(200.0, 2e5 / n), 200, 20000);
    double t0 = thread_cpu_s();
    p.naive->run(probe_n);
    const double naive_per_sample = (thread_cpu_s() - t0) / static_cast<double>(probe_n);
    const std::int64_t probe_o = round_blocks(std::max(1000.0, 2e6 / n), 1000, 100000);
    t0 = thread_cpu_s();
    p.optimised->run(probe_o);
    const double opt_per_sample = (thread_cpu_s() - t0) / static_cast<double>(probe_o);
    r.naive_samples = round_blocks(target_s / naive_per_sample, 100, 400000);
    r.samples = round_blocks(target_s / opt_per_sample, 100, 2000000);
    p.optimised->set_threads(2);
    const std::int64_t probe_2 = round_blocks(0.02 / opt_per_sample, 100, 100000);
    t0 = wall_s();
    p.optimised->run(probe_2);
    const double opt2_per_sample = (wall_s() - t0) / static_cast<double>(probe_2);
    r.samples_2 = round_blocks(target_s / opt2_per_sample, 100, 2000000);
  }

  // Interleaved repetitions.
  for (int rep = 0; rep < reps; ++rep) {
    {
      const double t = thread_cpu_s(), pc = process_cpu_s(), w = wall_s();
      p.naive->run(r.naive_samples);
      r.naive.keep_best(thread_cpu_s() - t, process_cpu_s() - pc, wall_s() - w);
    }
    for (int threads : {1, 2}) {
      p.optimised->set_threads(threads);
      const double t = thread_cpu_s(), pc = process_cpu_s(), w = wall_s();
      p.optimised->run(threads == 1 ? r.samples : r.samples_2);
      (threads == 1 ? r.opt1 : r.opt2)
          .keep_best(thread_cpu_s() - t, process_cpu_s() - pc, wall_s() - w);
    }
  }
  p.optimised->set_threads(2);
  r.effective_threads_2 = p.optimised->effective_threads();
  r.per_sample_threads_2 = p.optimised->effective_threads(true);

  // Per-sample times (wall, one sample at a time).
  {
    const std::int64_t m = std::min<std::int64_t>(r.naive_samples, smoke ? 500 : 20000);
    std::vector<double> us;
    us.reserve(static_cast<std::size_t>(m));
    for (std::int64_t i = 0; i < m; ++i) {
      const double w = wall_s();
      p.naive->step();
      us.push_back((wall_s() - w) * 1e6);
    }
    r.naive_ps = summarise(us);
  }
  for (int threads : {1, 2}) {
    p.optimised->set_threads(threads);
    const std::int64_t m =
        std::min<std::int64_t>(threads == 1 ? r.samples : r.samples_2, smoke ? 2000 : 50000);
    SampleTimer timer(static_cast<std::size_t>(m));
    engine::RunControl ctl;
    ctl.trajectory = &timer;
    ctl.sample_by_sample = true;
    p.optimised->run(m, ctl);
    (threads == 1 ? r.opt1_ps : r.opt2_ps) = summarise(timer.samples_us());
  }
  p.optimised->set_threads(1);
  check_steady("after measurement");
  return r;
}

double tsps(int n, std::int64_t samples, double seconds) {
  return static_cast<double>(n) * static_cast<double>(samples) / seconds;
}

struct Entry {
  const CaseResult* c;
  int threads;
  std::int64_t samples;
  double tip_samples_per_s, naive_tip_samples_per_s, ratio, realtime, per_core, mean_us, cpu_s,
      wall_s, process_cpu_s;
  const PerSample* ps;
};

std::vector<Entry> entries(const std::vector<CaseResult>& cases, double fs) {
  std::vector<Entry> out;
  for (const CaseResult& c : cases) {
    const double naive = tsps(c.n_tips, c.naive_samples, c.naive.thread_cpu);
    for (int threads : {1, 2}) {
      const Timing& t = threads == 1 ? c.opt1 : c.opt2;
      const std::int64_t samples = threads == 1 ? c.samples : c.samples_2;
      Entry e{};
      e.c = &c;
      e.threads = threads;
      e.samples = samples;
      e.tip_samples_per_s = tsps(c.n_tips, samples, threads == 1 ? t.thread_cpu : t.wall);
      e.naive_tip_samples_per_s = naive;
      e.ratio = e.tip_samples_per_s / naive;
      e.realtime = static_cast<double>(samples) / fs / t.wall;
      e.per_core = tsps(c.n_tips, samples, threads == 1 ? t.thread_cpu : t.process_cpu);
      e.mean_us = (threads == 1 ? t.thread_cpu : t.wall) / static_cast<double>(samples) * 1e6;
      e.cpu_s = t.thread_cpu;
      e.wall_s = t.wall;
      e.process_cpu_s = t.process_cpu;
      e.ps = threads == 1 ? &c.opt1_ps : &c.opt2_ps;
      out.push_back(e);
    }
  }
  return out;
}

const Entry* find(const std::vector<Entry>& es, int n, bool shared, int threads) {
  for (const Entry& e : es)
    if (e.c->n_tips == n && e.c->shared == shared && e.threads == threads) return &e;
  return nullptr;
}

std::string num(double x, const char* fmt = "%.6g") {
  if (!std::isfinite(x)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, fmt, x);
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  bool smoke = false;
  std::string json;
  bool json_given = false;
  int only_n = 0;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--smoke") == 0) {
      smoke = true;
    } else if (std::strcmp(argv[i], "--json") == 0 && i + 1 < argc) {
      json = argv[++i];
      json_given = true;
    } else if (std::strcmp(argv[i], "--n") == 0 && i + 1 < argc) {
      const char* text = argv[++i];
      char* end = nullptr;
      errno = 0;
      const long n = std::strtol(text, &end, 10);
      if (!(*text >= '0' && *text <= '9') || *end != '\0' || errno != 0 || n < 1 || n > 65536) {
        std::fprintf(stderr, "%s: --n %s: the tip count must be a whole number in [1, 65536]\n", argv[0], text);
        return 2;
      }
      only_n = static_cast<int>(n);
    } else {
      std::fprintf(stderr, "usage: %s [--smoke] [--json FILE] [--n N]\n", argv[0]);
      return 2;
    }
  }
  if (!stmarray::bench::check_json_path(argv[0], json, json_given)) return 2;
  const std::vector<int> sizes =
      only_n > 0 ? std::vector<int>{only_n}
                 : (smoke ? std::vector<int>{1, 64} : std::vector<int>{1, 16, 64, 256, 1024, 4096});
  const int reps = smoke ? 1 : 5;
  const double target_s = 0.4;
  const double fs = tips::SimulatedTipBankConfig{}.sample_rate_hz;

  const Peak peak = measure_peak(smoke ? 0.05 : 0.5);
  const double t_start = wall_s();
  std::vector<CaseResult> cases;
  cases.reserve(2 * sizes.size());
  for (int n : sizes) {
    for (bool shared : {false, true}) {
      cases.push_back(run_case(n, shared, smoke, reps, target_s));
      const CaseResult& c = cases.back();
      std::fprintf(stderr, "  done N=%d %s (%.0f s elapsed)%s%s\n", n,
                   shared ? "shared" : "dedicated", wall_s() - t_start,
                   c.steady ? "" : " NOT STEADY: ", c.note.c_str());
    }
  }
  const double elapsed = wall_s() - t_start;
  const std::vector<Entry> es = entries(cases, fs);

  std::printf(
      "bench_engine: optimised ArrayEngine vs frozen naive reference, fs %.0f kHz, seed %llu, "
      "best of %d%s, %u hardware threads\n",
      fs / 1e3, static_cast<unsigned long long>(kSeed), reps, smoke ? " (smoke)" : "",
      std::thread::hardware_concurrency());
  std::printf("%5s %-9s %3s %4s %8s %8s %11s %11s %8s %8s %9s %9s %9s %9s\n", "N", "channels",
              "thr", "eff", "samples", "naive_s", "opt tsps", "naive tsps", "ratio", "RT x",
              "mean us", "worst us", "naive us", "nv worst");
  for (const Entry& e : es) {
    const CaseResult& c = *e.c;
    std::printf("%5d %-9s %3d %4d %8lld %8lld %11.4g %11.4g %8.2f %8.3f %9.3f %9.2f %9.3f %9.2f\n",
                c.n_tips, c.shared ? "shared" : "dedicated", e.threads,
                e.threads == 1 ? 1 : c.effective_threads_2, static_cast<long long>(e.samples),
                static_cast<long long>(c.naive_samples), e.tip_samples_per_s,
                e.naive_tip_samples_per_s, e.ratio, e.realtime, e.mean_us, e.ps->worst_us,
                c.naive.thread_cpu / static_cast<double>(c.naive_samples) * 1e6,
                c.naive_ps.worst_us);
  }
  std::printf(
      "(tsps = tip-samples/s: thread CPU for 1 thread, wall for 2; RT x = simulated s per wall s;\n"
      " mean us = per sample from the best repetition; worst us = slowest single sample, wall)\n");

  // Targets the lead engineer reports against (informational; the benchmark does not fail on them).
  const Entry* s1024 = find(es, 1024, true, 1);
  const Entry* s1024_2 = find(es, 1024, true, 2);
  const Entry* d1024_2 = find(es, 1024, false, 2);
  const Entry* s4096 = find(es, 4096, true, 1);
  const Entry* s256 = find(es, 256, true, 1);
  const Entry* d4096 = find(es, 4096, false, 1);
  const Entry* d256 = find(es, 256, false, 1);
  const double t_ratio = s1024 ? s1024->ratio : NAN;
  const double t_rt_s = s1024_2 ? s1024_2->realtime : NAN;
  const double t_rt_d = d1024_2 ? d1024_2->realtime : NAN;
  const double t_scale_s = s4096 && s256 ? s4096->per_core / s256->per_core : NAN;
  const double t_scale_d = d4096 && d256 ? d4096->per_core / d256->per_core : NAN;
  auto met = [](double v, double lo) {
    return std::isfinite(v) ? (v >= lo ? "met" : "NOT met") : "n/a";
  };
  std::printf(
      "targets: N=1024 shared 1 thread ratio_vs_naive %.2f (>= 25: %s); N=1024 2 threads "
      "realtime shared %.3f, dedicated %.3f (>= 3: %s / %s);\n         per-core tsps "
      "N=4096/N=256 shared %.3f, dedicated %.3f (>= 0.8: %s / %s)\n",
      t_ratio, met(t_ratio, 25), t_rt_s, t_rt_d, met(t_rt_s, 3), met(t_rt_d, 3), t_scale_s,
      t_scale_d, met(t_scale_s, 0.8), met(t_scale_d, 0.8));
  // What the targets leave per tip-sample at the machine's arithmetic peak, against what the
  // engine spends now (both in peak-rate double lane operations; tests/benchmarks/README.md
  // counts the ~300 that each tip-sample's arithmetic needs).
  const double naive1024 = s1024 ? s1024->naive_tip_samples_per_s : NAN;
  const double budget_25x = peak.lane_ops_per_s / (25.0 * naive1024);
  const double budget_rt3 = peak.lane_ops_per_s / (3.0 * 1024.0 * fs / 2.0);
  const double spent_1024 = s1024 ? peak.lane_ops_per_s / s1024->tip_samples_per_s : NAN;
  std::printf(
      "machine: double-precision peak %.3g lane ops/s (checksum %.3g); per tip-sample at N=1024 "
      "shared the engine spends %.0f peak-rate lane ops; 25x naive leaves %.0f, 3x real time on 2 "
      "cores %.0f\n",
      peak.lane_ops_per_s, peak.checksum, spent_1024, budget_25x, budget_rt3);
  bool all_steady = true;
  for (const CaseResult& c : cases) all_steady = all_steady && c.steady;
  std::printf("steady state held in every case: %s; total %.0f s\n", all_steady ? "yes" : "NO",
              elapsed);

  if (!json.empty()) {
    std::FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
      return 1;
    }
    std::fprintf(f, "{\n  \"benchmark\": \"engine\",\n  \"smoke\": %s,\n  \"seed\": %llu,\n",
                 smoke ? "true" : "false", static_cast<unsigned long long>(kSeed));
    std::fprintf(f,
                 "  \"sample_rate_hz\": %s,\n  \"repetitions\": %d,\n  \"hardware_threads\": %u,\n",
                 num(fs).c_str(), reps, std::thread::hardware_concurrency());
    std::fprintf(f, "  \"surface\": \"flat\",\n  \"state\": \"constant di/dz on every tip\",\n");
    {
      const engine::EngineConfig ec;
      std::fprintf(f,
                   "  \"stepping\": \"time blocks\",\n  \"chunk_tips\": %d,\n  "
                   "\"max_block_samples\": %d,\n  \"decimation\": %lld,\n  "
                   "\"per_sample_timing\": \"sample by sample\",\n",
                   ec.chunk_tips, ec.max_block_samples,
                   static_cast<long long>(engine::RunControl{}.decimation));
    }
    std::fprintf(f, "  \"elapsed_s\": %s,\n  \"all_steady\": %s,\n", num(elapsed).c_str(),
                 all_steady ? "true" : "false");
    std::fprintf(f,
                 "  \"machine\": {\"peak_double_lane_ops_per_s\": %s, "
                 "\"lane_ops_per_tip_sample_n1024_shared\": %s, "
                 "\"lane_op_budget_25x_naive\": %s, \"lane_op_budget_3x_realtime_2_cores\": %s},\n",
                 num(peak.lane_ops_per_s).c_str(), num(spent_1024).c_str(),
                 num(budget_25x).c_str(), num(budget_rt3).c_str());
    std::fprintf(f, "  \"cases\": [\n");
    for (std::size_t i = 0; i < es.size(); ++i) {
      const Entry& e = es[i];
      const CaseResult& c = *e.c;
      std::fprintf(
          f,
          "    {\"n_tips\": %d, \"channels\": \"%s\", \"n_channels\": %lld, \"tips_per_channel\": "
          "%lld, "
          "\"threads\": %d, \"effective_threads\": %d, \"samples\": %lld, \"naive_samples\": %lld, "
          "\"tip_samples_per_s\": %s, \"naive_tip_samples_per_s\": %s, \"ratio_vs_naive\": %s, "
          "\"realtime_factor\": %s, \"naive_realtime_factor\": %s, \"per_core_tip_samples_per_s\": "
          "%s, "
          "\"best_thread_cpu_s\": %s, \"best_wall_s\": %s, \"best_process_cpu_s\": %s, "
          "\"mean_sample_us\": %s, \"worst_sample_us\": %s, \"p99_sample_us\": %s, "
          "\"timed_mean_sample_us\": %s, \"naive_mean_sample_us\": %s, \"naive_worst_sample_us\": "
          "%s, "
          "\"naive_p99_sample_us\": %s, \"timed_threads\": %d, \"steady\": %s}%s\n",
          c.n_tips, c.shared ? "shared" : "dedicated", static_cast<long long>(c.n_channels),
          static_cast<long long>(c.tips_per_channel), e.threads,
          e.threads == 1 ? 1 : c.effective_threads_2, static_cast<long long>(e.samples),
          static_cast<long long>(c.naive_samples), num(e.tip_samples_per_s).c_str(),
          num(e.naive_tip_samples_per_s).c_str(), num(e.ratio).c_str(), num(e.realtime).c_str(),
          num(static_cast<double>(c.naive_samples) / fs / c.naive.wall).c_str(),
          num(e.per_core).c_str(), num(e.cpu_s).c_str(), num(e.wall_s).c_str(),
          num(e.process_cpu_s).c_str(), num(e.mean_us).c_str(), num(e.ps->worst_us).c_str(),
          num(e.ps->p99_us).c_str(), num(e.ps->mean_us).c_str(),
          num(c.naive.thread_cpu / static_cast<double>(c.naive_samples) * 1e6).c_str(),
          num(c.naive_ps.worst_us).c_str(), num(c.naive_ps.p99_us).c_str(),
          e.threads == 1 ? 1 : c.per_sample_threads_2, c.steady ? "true" : "false",
          i + 1 < es.size() ? "," : "");
    }
    std::fprintf(
        f,
        "  ],\n  \"targets\": {\"ratio_vs_naive_n1024_shared_1thread\": %s, "
        "\"realtime_factor_n1024_shared_2threads\": %s, "
        "\"realtime_factor_n1024_dedicated_2threads\": %s, "
        "\"per_core_n4096_over_n256_shared\": %s, \"per_core_n4096_over_n256_dedicated\": %s}\n}\n",
        num(t_ratio).c_str(), num(t_rt_s).c_str(), num(t_rt_d).c_str(), num(t_scale_s).c_str(),
        num(t_scale_d).c_str());
    std::fclose(f);
  }
  // A run that lost its steady state measured something else: fail it.
  return all_steady ? 0 : 1;
}
