// Benchmark: the per-sample demodulation chain of the multiplexer, SoA banks vs one single-lane
// object per tip (the reference), side by side in one run at several tip counts; plus the
// frequency planner's run time.
//
//   chain      per tip: OscillatorBank step + LockInBank step (HPF, mix, Butterworth 8 LPF on X
//              and Y) + amplitude; per channel (4 tips each): NotchBank step (5 notches per tone)
//   input      fixed-seed noise plus each tip's tone
//   reports    mean ns per tip sample (process CPU time), worst step (wall, us), ratio
//              reference / bank; planner: mean and worst wall time for 4, 8, 16 tones
//
// Usage: bench_multiplexer [--smoke] [--json FILE]

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <random>
#include <string>
#include <vector>

#include "tests/benchmarks/bench_args.hpp"
#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/lock_in_bank.hpp"
#include "multiplexer/notch_bank.hpp"
#include "multiplexer/oscillator_bank.hpp"

namespace {

using namespace stmarray::mux;

constexpr double kFs = 1e5;
constexpr int kTipsPerChannel = 4;

using stmarray::bench::cpu_seconds;
double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct ChainResult {
  int tips = 0;
  double bank_ns = 0, ref_ns = 0, bank_worst_us = 0, ref_worst_us = 0;
};

double tone_hz(int k) { return 2000.0 + 1000.0 * (k % kTipsPerChannel) + 0.37 * k; }

ChainResult run_chain(int tips, int steps) {
  const int channels = (tips + kTipsPerChannel - 1) / kTipsPerChannel;
  std::mt19937_64 rng(20240611);
  std::normal_distribution<double> noise(0.0, 0.1);
  std::vector<double> input(static_cast<std::size_t>(steps) * tips);
  for (double& v : input) v = noise(rng);

  ChainResult r;
  r.tips = tips;
  double sink = 0.0;

  // Bank: one object per stage for all tips.
  {
    OscillatorBank osc(tips, kFs);
    LockInBank li(tips, kFs);
    NotchBank notch(channels, kFs, kTipsPerChannel);
    for (int k = 0; k < tips; ++k) {
      osc.set_frequency(k, tone_hz(k));
      LockInParams p;
      p.frequency_hz = tone_hz(k);
      li.configure(k, p);
    }
    for (int c = 0; c < channels; ++c) {
      std::vector<double> tones;
      for (int k = c * kTipsPerChannel; k < std::min(tips, (c + 1) * kTipsPerChannel); ++k) {
        tones.push_back(tone_hz(k));
      }
      notch.set_tones(c, tones);
    }
    Eigen::ArrayXd x(tips), amp(tips), ch(channels);
    double worst = 0.0;
    const double c0 = cpu_seconds();
    for (int n = 0; n < steps; ++n) {
      const double w0 = wall_seconds();
      for (int k = 0; k < tips; ++k) {
        x(k) = input[static_cast<std::size_t>(n) * tips + k] + osc.sin()(k);
      }
      li.step(x, osc.sin(), osc.cos());
      li.amplitude(amp);
      for (int c = 0; c < channels; ++c) ch(c) = x(c * kTipsPerChannel);
      notch.step(ch);
      osc.step();
      worst = std::max(worst, wall_seconds() - w0);
      sink += amp(n % tips) + ch(0);
    }
    r.bank_ns = (cpu_seconds() - c0) * 1e9 / (double(tips) * steps);
    r.bank_worst_us = worst * 1e6;
  }
  // Reference: one single-lane object per tip and per channel.
  {
    std::vector<OscillatorBank> osc;
    std::vector<LockInBank> li;
    std::vector<NotchBank> notch;
    for (int k = 0; k < tips; ++k) {
      LockInParams p;
      p.frequency_hz = tone_hz(k);
      osc.emplace_back(1, kFs);
      osc.back().set_frequency(0, tone_hz(k));
      li.emplace_back(1, kFs, p);
    }
    for (int c = 0; c < channels; ++c) {
      notch.emplace_back(1, kFs, kTipsPerChannel);
      std::vector<double> tones;
      for (int k = c * kTipsPerChannel; k < std::min(tips, (c + 1) * kTipsPerChannel); ++k) {
        tones.push_back(tone_hz(k));
      }
      notch.back().set_tones(0, tones);
    }
    Eigen::ArrayXd one(1), amp(1);
    double worst = 0.0;
    const double c0 = cpu_seconds();
    for (int n = 0; n < steps; ++n) {
      const double w0 = wall_seconds();
      for (int k = 0; k < tips; ++k) {
        one(0) = input[static_cast<std::size_t>(n) * tips + k] + osc[k].sin()(0);
        li[k].step(one, osc[k].sin(), osc[k].cos());
        li[k].amplitude(amp);
        osc[k].step();
        if (k == n % tips) sink += amp(0);
        if (k % kTipsPerChannel == 0) {
          notch[k / kTipsPerChannel].step(one);
          if (k == 0) sink += one(0);
        }
      }
      worst = std::max(worst, wall_seconds() - w0);
    }
    r.ref_ns = (cpu_seconds() - c0) * 1e9 / (double(tips) * steps);
    r.ref_worst_us = worst * 1e6;
  }
  if (sink == 12345.678) std::printf(" ");  // keep the work observable
  return r;
}

struct PlanResult {
  int tones = 0;
  double cutoff_hz = 0, mean_ms = 0, worst_ms = 0, rejection_db = 0;
};

PlanResult run_plan(int tones, double cutoff_hz, int repeats) {
  FrequencyPlanRequest q;
  q.tips_per_channel = tones;
  q.lpf_cutoff_hz = cutoff_hz;
  PlanResult r;
  r.tones = tones;
  r.cutoff_hz = cutoff_hz;
  double total = 0.0;
  for (int i = 0; i < repeats; ++i) {
    const double w0 = wall_seconds();
    const FrequencyPlan p = plan_frequencies(q);
    const double dt = wall_seconds() - w0;
    total += dt;
    r.worst_ms = std::max(r.worst_ms, dt * 1e3);
    r.rejection_db = p.guaranteed_rejection_db;
  }
  r.mean_ms = total / repeats * 1e3;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  const auto args = stmarray::bench::parse_bench_args(argc, argv);
  if (!args) return 2;
  const bool smoke = args->smoke;
  const std::string json = args->json;
  const int steps = smoke ? 200 : 20000;
  std::vector<ChainResult> chain;
  for (const int tips : {16, 256, 4096}) {
    // Fewer samples at 4096 tips keep the run short; the per-tip-sample figure is unaffected.
    chain.push_back(run_chain(tips, tips >= 4096 ? steps / 8 : steps));
  }
  std::vector<PlanResult> plans;
  const int repeats = smoke ? 1 : 5;
  plans.push_back(run_plan(4, 300.0, repeats));
  plans.push_back(run_plan(8, 100.0, repeats));
  plans.push_back(run_plan(16, 30.0, repeats));

  std::printf("demodulation chain (osc + lock-in BW8 + amplitude + notch x5 per tone)\n");
  std::printf("%6s %12s %12s %8s %15s %15s\n", "tips", "bank ns", "ref ns", "ref/bank",
              "bank worst us", "ref worst us");
  for (const ChainResult& r : chain) {
    std::printf("%6d %12.1f %12.1f %8.2f %15.1f %15.1f\n", r.tips, r.bank_ns, r.ref_ns,
                r.ref_ns / r.bank_ns, r.bank_worst_us, r.ref_worst_us);
  }
  std::printf("frequency planner (2-9 kHz, Butterworth 8, 60 dB)\n");
  std::printf("%6s %10s %10s %10s %14s\n", "tones", "cutoff Hz", "mean ms", "worst ms",
              "rejection dB");
  for (const PlanResult& r : plans) {
    std::printf("%6d %10.0f %10.2f %10.2f %14.2f\n", r.tones, r.cutoff_hz, r.mean_ms, r.worst_ms,
                r.rejection_db);
  }

  if (!json.empty()) {
    std::FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
      return 1;
    }
    std::fprintf(f, "{\n  \"benchmark\": \"multiplexer\",\n  \"smoke\": %s,\n",
                 smoke ? "true" : "false");
    std::fprintf(f, "  \"seed\": 20240611,\n");
    std::fprintf(f, "  \"chain\": [\n");
    for (std::size_t i = 0; i < chain.size(); ++i) {
      const ChainResult& r = chain[i];
      std::fprintf(f,
                   "    {\"tips\": %d, \"bank_ns_per_tip_sample\": %.2f, \"reference_ns_per_tip_"
                   "sample\": %.2f, \"speedup\": %.3f, \"bank_worst_step_us\": %.2f, "
                   "\"reference_worst_step_us\": %.2f}%s\n",
                   r.tips, r.bank_ns, r.ref_ns, r.ref_ns / r.bank_ns, r.bank_worst_us,
                   r.ref_worst_us, i + 1 < chain.size() ? "," : "");
    }
    std::fprintf(f, "  ],\n  \"planner\": [\n");
    for (std::size_t i = 0; i < plans.size(); ++i) {
      const PlanResult& r = plans[i];
      std::fprintf(f,
                   "    {\"tones\": %d, \"lpf_cutoff_hz\": %.1f, \"mean_ms\": %.3f, \"worst_ms\": "
                   "%.3f, \"rejection_db\": %.2f}%s\n",
                   r.tones, r.cutoff_hz, r.mean_ms, r.worst_ms, r.rejection_db,
                   i + 1 < plans.size() ? "," : "");
    }
    std::fprintf(f, "  ]\n}\n");
    std::fclose(f);
  }
  return 0;
}
