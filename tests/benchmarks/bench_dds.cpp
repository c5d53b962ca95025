// Benchmark: ScanLine and Telemetry throughput and latency between processes over loopback DDS
// (the loopback-only configuration of core/dds/loopback_config.hpp; nothing leaves the host).
//
//   synthetic   a child process publishes what a node hosting N tips (1024) publishes while it
//               scans in real time: ScanLines at the rate of the default raster (256 px, 24 nm
//               tiles, 100 nm/s, 5 ms line settle: 2 lines per tip every 0.485 s, ~4.2 k lines/s
//               at 1024 tips, 5 float channels each) and one batched Telemetry sample per 1 ms
//               (1024 tips x 4 floats + 2 bytes); then a burst of lines as fast as the reliable
//               writer goes. This process takes them (orchestrator side) and counts.
//   node        a child process runs a real Node (the stmarray-node code) hosting N tips of a
//               simulated array; this process is the Orchestrator: approach, switch-over and a
//               short scan; lines assembled into tiles exactly once, telemetry counted.
//
//   reports     samples/s and MB/s received, loss (lines: missing; telemetry: sequence gaps),
//               latency (writer's source timestamp to take, wall clock of the one host) p50, p90,
//               p99, max; node: engine real-time factor, lines/s and tiles complete.
//   asserts     (exit code 1 otherwise) zero lost lines, zero lost telemetry at the paced rates,
//               every tile complete with no duplicates.
//
// Usage: bench_dds [--smoke] [--json FILE]     (--smoke: 64 tips, ~1 s per part)
//
// Without the DDS layer (STMARRAY_WITH_DDS=OFF) this builds to a stub that says so and passes.

#ifndef STMARRAY_DDS_AVAILABLE
#include <cstdio>
int main() {
  std::puts("bench_dds: built without DDS (STMARRAY_WITH_DDS=OFF); nothing to measure");
  return 0;
}
#else

#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <mutex>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "core/dds/job_requests.hpp"
#include "core/dds/node_options.hpp"
#include "core/dds/orchestrator.hpp"
#include "core/scan/raster_schedule.hpp"
#include "tests/benchmarks/bench_args.hpp"
#include "tests/support/spawned_process.hpp"


namespace {

using namespace stmarray::dds;
constexpr const char* kChildFlag = "--bench-dds-child";

double wall_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
std::int64_t epoch_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

struct Percentiles {
  double p50 = 0, p90 = 0, p99 = 0, max = 0;
  std::size_t n = 0;
};

Percentiles percentiles(std::vector<double> v) {
  Percentiles p;
  p.n = v.size();
  if (v.empty()) return p;
  std::sort(v.begin(), v.end());
  auto at = [&](double q) {
    return v[std::min(v.size() - 1, static_cast<std::size_t>(q * v.size()))];
  };
  p.p50 = at(0.5);
  p.p90 = at(0.9);
  p.p99 = at(0.99);
  p.max = v.back();
  return p;
}

// --- child processes ---------------------------------------------------------------------------

// A re-execution of this benchmark (kChildFlag first), stdout on a pipe.
class Child : public stmarray::test::SpawnedProcess {
 public:
  explicit Child(const std::vector<std::string>& args)
      : SpawnedProcess("/proc/self/exe", argv(args)) {}

 private:
  static std::vector<std::string> argv(const std::vector<std::string>& args) {
    std::vector<std::string> out = {"/proc/self/exe", kChildFlag};
    out.insert(out.end(), args.begin(), args.end());
    return out;
  }
};

struct SyntheticParams {
  int tips = 1024;
  int pixels = 256;
  double line_rate_hz = 0;  // lines per second, all tips together
  double telemetry_rate_hz = 1000;
  double seconds = 5;
  int burst_lines = 20000;
};

// Lines per second of a node whose tips all scan the default raster in real time.
double realtime_line_rate(int tips) {
  stmarray::scan::ScanJobSpec spec;  // 256 px, 24 nm, 100 nm/s, line settle 5 ms
  const stmarray::scan::RasterSchedule s(spec, 1e5, 0);
  return 2.0 * tips / (static_cast<double>(s.line_samples()) / 1e5);
}

int run_synthetic_child(const LoopbackOptions& lo, const SyntheticParams& p) {
  Domain d(lo);
  QosOptions q;
  Topic<ScanLineMsg> lt(d, q);
  Topic<TelemetryMsg> tt(d, q);
  Writer<ScanLineMsg> lw(lt);
  Writer<TelemetryMsg> tw(tt);
  if (!lw.wait_for_subscriptions(1, 20.0) || !tw.wait_for_subscriptions(1, 20.0)) return 3;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // let the reader side settle
  std::printf("ready\n");
  std::fflush(stdout);

  ScanLineMsg line;
  line.pixels = static_cast<std::uint32_t>(p.pixels);
  for (auto* ch : {&line.topography_nm, &line.current_A, &line.didz_raw_A, &line.didz_A_per_m,
                   &line.barrier_eV})
    ch->assign(static_cast<std::size_t>(p.pixels), 0.5f);
  TelemetryMsg tel;
  tel.node_id = "bench-node";
  const auto n = static_cast<std::size_t>(p.tips);
  tel.z_nm.assign(n, 1.f);
  tel.current_A.assign(n, 5e-10f);
  tel.didz_raw_A.assign(n, 1e-11f);
  tel.error.assign(n, 0.f);
  tel.mode.assign(n, 4);
  tel.status.assign(n, 1);

  auto fill = [&](const char* job, std::uint64_t k) {
    line.job_id = job;
    line.tip_id = static_cast<std::int32_t>(k % n);
    const std::uint64_t per_tip = k / n;
    line.line = static_cast<std::uint32_t>((per_tip / 2) % 256);
    line.direction = per_tip % 2 ? ScanDirection::backward : ScanDirection::forward;
    line.tile = static_cast<std::uint32_t>(per_tip / 512);
  };
  // Paced phase.
  std::uint64_t lines = 0, samples = 0, timeouts = 0;
  const double t0 = wall_s();
  for (;;) {
    const double t = wall_s() - t0;
    if (t >= p.seconds) break;
    const auto lines_due = static_cast<std::uint64_t>(t * p.line_rate_hz);
    const auto tel_due = static_cast<std::uint64_t>(t * p.telemetry_rate_hz) + 1;
    while (samples < tel_due) {
      tel.sequence_number = samples++;
      tel.time_s = t;
      (void)tw.write(tel);
    }
    while (lines < lines_due) {
      fill("paced", lines);
      while (lw.write(line) == WriteStatus::timeout) ++timeouts;
      ++lines;
    }
    std::this_thread::sleep_for(std::chrono::microseconds(200));
  }
  // Burst phase.
  const double b0 = wall_s();
  for (int k = 0; k < p.burst_lines; ++k) {
    fill("burst", static_cast<std::uint64_t>(k));
    while (lw.write(line) == WriteStatus::timeout) ++timeouts;
  }
  const bool acked = lw.wait_for_acks(30.0);
  const double burst_s = wall_s() - b0;
  std::printf("done %llu %llu %d %.6f %llu %d\n", static_cast<unsigned long long>(lines),
              static_cast<unsigned long long>(samples), p.burst_lines, burst_s,
              static_cast<unsigned long long>(timeouts), acked ? 1 : 0);
  std::fflush(stdout);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  return 0;
}

int run_child(int argc, char** argv) {
  prctl(PR_SET_PDEATHSIG, SIGKILL);
  const std::string role = argv[2];
  try {
    if (role == "synthetic" && argc >= 11) {
      LoopbackOptions lo;
      lo.domain_id = static_cast<std::uint32_t>(std::atoi(argv[3]));
      lo.discovery_tag = argv[4];
      SyntheticParams p;
      p.tips = std::atoi(argv[5]);
      p.pixels = std::atoi(argv[6]);
      p.line_rate_hz = std::atof(argv[7]);
      p.telemetry_rate_hz = std::atof(argv[8]);
      p.seconds = std::atof(argv[9]);
      p.burst_lines = std::atoi(argv[10]);
      return run_synthetic_child(lo, p);
    }
    if (role == "node") {
      const std::vector<std::string> args(argv + 3, argv + argc);
      return run_node_main(parse_node_options(args));
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_dds child %s: %s\n", role.c_str(), e.what());
    return 5;
  }
  std::fprintf(stderr, "bench_dds: bad child arguments\n");
  return 2;
}

// --- synthetic part ----------------------------------------------------------------------------

struct SyntheticResult {
  SyntheticParams params;
  std::uint64_t lines_sent = 0, lines_received = 0, burst_sent = 0, burst_received = 0;
  std::uint64_t telemetry_sent = 0, telemetry_received = 0, telemetry_gaps = 0;
  std::uint64_t write_timeouts = 0;
  double paced_s = 0, burst_s = 0;
  double line_bytes = 0, telemetry_bytes = 0;
  Percentiles line_ms, telemetry_ms, burst_ms;
  bool ok = false;
  bool telemetry_ok = false;
};

SyntheticResult run_synthetic(const SyntheticParams& p) {
  SyntheticResult r;
  r.params = p;
  const LoopbackOptions lo = LoopbackOptions::for_name("bench_dds.synthetic");
  Domain d(lo);
  QosOptions q;
  Topic<ScanLineMsg> lt(d, q);
  Topic<TelemetryMsg> tt(d, q);
  Reader<ScanLineMsg> lr(lt);
  Reader<TelemetryMsg> tr(tt);
  char rate[64], trate[64], secs[64];
  std::snprintf(rate, sizeof rate, "%.3f", p.line_rate_hz);
  std::snprintf(trate, sizeof trate, "%.3f", p.telemetry_rate_hz);
  std::snprintf(secs, sizeof secs, "%.3f", p.seconds);
  Child child({"synthetic", std::to_string(lo.domain_id), lo.discovery_tag, std::to_string(p.tips),
               std::to_string(p.pixels), rate, trate, secs, std::to_string(p.burst_lines)});

  std::atomic<bool> stop{false};
  std::mutex m;
  std::vector<double> line_lat, tel_lat, burst_lat;
  std::uint64_t paced = 0, burst = 0, tel = 0, gaps = 0;
  // One taker per topic, each woken by its own reader, so neither waits for the other.
  std::thread line_taker([&] {
    std::vector<Sample<ScanLineMsg> > ls;
    while (!stop.load()) {
      if (!lr.wait_for_data(0.01)) continue;
      ls.clear();
      lr.take_samples(ls);
      const std::int64_t now = epoch_ns();
      std::lock_guard<std::mutex> lock(m);
      for (const auto& s : ls) {
        if (!s.valid_data) continue;
        const double ms = 1e-6 * static_cast<double>(now - s.source_time_ns);
        if (s.data.job_id == "paced") {
          ++paced;
          line_lat.push_back(ms);
        } else {
          ++burst;
          burst_lat.push_back(ms);
        }
      }
    }
  });
  std::thread telemetry_taker([&] {
    std::vector<Sample<TelemetryMsg> > ts;
    std::int64_t last_seq = -1;
    while (!stop.load()) {
      if (!tr.wait_for_data(0.01)) continue;
      ts.clear();
      tr.take_samples(ts);
      const std::int64_t now = epoch_ns();
      std::lock_guard<std::mutex> lock(m);
      for (const auto& s : ts) {
        if (!s.valid_data) continue;
        ++tel;
        const auto seq = static_cast<std::int64_t>(s.data.sequence_number);
        if (last_seq >= 0 && seq > last_seq + 1)
          gaps += static_cast<std::uint64_t>(seq - last_seq - 1);
        last_seq = std::max(last_seq, seq);
        tel_lat.push_back(1e-6 * static_cast<double>(now - s.source_time_ns));
      }
    }
  });
  const bool ready = !child.wait_for_line("ready", 30.0).empty();
  const double t0 = wall_s();
  const std::string done = ready ? child.wait_for_line("done", p.seconds + 120.0) : std::string();
  r.paced_s = wall_s() - t0;
  unsigned long long ls = 0, ts = 0, to = 0;
  int bl = 0, acked = 0;
  double bs = 0;
  if (!done.empty())
    std::sscanf(done.c_str(), "done %llu %llu %d %lf %llu %d", &ls, &ts, &bl, &bs, &to, &acked);
  // Everything acknowledged is in our reader: let the collector drain it.
  const double drain_until = wall_s() + 5.0;
  while (wall_s() < drain_until) {
    {
      std::lock_guard<std::mutex> lock(m);
      if (paced >= ls && burst >= static_cast<std::uint64_t>(bl)) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(50));
  stop.store(true);
  line_taker.join();
  telemetry_taker.join();
  child.wait_exit(5.0);
  r.lines_sent = ls;
  r.telemetry_sent = ts;
  r.burst_sent = static_cast<std::uint64_t>(bl);
  r.burst_s = bs;
  r.write_timeouts = to;
  r.lines_received = paced;
  r.burst_received = burst;
  r.telemetry_received = tel;
  r.telemetry_gaps = gaps + (ts > tel + gaps ? ts - tel - gaps : 0);  // trailing losses too
  r.line_ms = percentiles(line_lat);
  r.telemetry_ms = percentiles(tel_lat);
  r.burst_ms = percentiles(burst_lat);
  r.line_bytes = 5.0 * 4.0 * p.pixels + 64.0;
  r.telemetry_bytes = p.tips * (4.0 * 4.0 + 2.0) + 48.0;
  r.ok = ready && !done.empty() && acked && r.lines_received == r.lines_sent &&
         r.burst_received == r.burst_sent && r.lines_sent > 0;
  // Telemetry is best-effort by design: zero loss is a benchmark claim for an unloaded machine
  // (the full run), not something the smoke run inside a parallel test suite can promise.
  r.telemetry_ok = r.telemetry_gaps == 0;
  return r;
}

// --- node part ---------------------------------------------------------------------------------

struct NodeResult {
  int tips = 0;
  bool ok = false;
  bool telemetry_ok = false;
  std::string failure;
  double approach_s = 0, switch_s = 0, scan_wall_s = 0, scan_engine_s = 0;
  std::uint64_t lines_expected = 0, lines_added = 0, duplicates = 0;
  int complete_tiles = 0, total_tiles = 0;
  std::uint64_t telemetry_received = 0, telemetry_gaps = 0;
  double telemetry_rate_hz = 0;
  Percentiles line_ms;
};

NodeResult run_node(int tips, int pixels, int threads) {
  NodeResult r;
  r.tips = tips;
  LoopbackOptions lo = LoopbackOptions::for_name("bench_dds.node");
  OrchestratorOptions oo;
  oo.loopback = lo;
  Orchestrator orc(oo);
  // A second participant in this process, for the lines' source timestamps.
  LoopbackOptions probe_lo = lo;
  probe_lo.local_domain_id = (lo.domain_id + 1) % (kMaxDomainId + 1);
  Domain probe(probe_lo);
  Topic<ScanLineMsg> lt(probe, QosOptions{});
  Reader<ScanLineMsg> lr(lt);

  Child child({"node", "--domain", std::to_string(lo.domain_id), "--tag", lo.discovery_tag,
               "--node-id", "bench-node", "--n-tips-total", std::to_string(tips), "--tips",
               std::to_string(tips), "--initial-gap-nm", "20", "--threads", std::to_string(threads),
               "--seed", "3"});
  if (child.wait_for_line("ready", 30.0).empty() || !orc.wait_for_nodes(1, 30.0)) {
    r.failure = "node did not start";
    return r;
  }
  double t = wall_s();
  const JobRecord a = orc.run(approach_request(0.5e-9, 0.0, 30.0), 600.0);
  r.approach_s = wall_s() - t;
  if (a.phase() != JobPhase::done) {
    r.failure = "approach: " + a.reason();
    return r;
  }
  t = wall_s();
  const JobRecord s = orc.run(switch_over_request(0.2, 0.1, 5.0), 600.0);
  r.switch_s = wall_s() - t;
  if (s.phase() != JobPhase::done) {
    r.failure = "switch-over: " + s.reason();
    return r;
  }
  stmarray::scan::ScanJobSpec spec;
  spec.tile_nm = 0.25 * pixels;
  spec.pixels = pixels;
  spec.lines = pixels;
  spec.speed_nm_per_s = 100.0;
  spec.overlap = 0.0;
  std::vector<double> lat;
  std::atomic<bool> stop{false};
  std::thread collector([&] {
    std::vector<Sample<ScanLineMsg> > ls;
    while (!stop.load()) {
      lr.wait_for_data(0.002);
      ls.clear();
      lr.take_samples(ls);
      const std::int64_t now = epoch_ns();
      for (const auto& x : ls)
        if (x.valid_data) lat.push_back(1e-6 * static_cast<double>(now - x.source_time_ns));
    }
  });
  const TelemetryStats tel0 = orc.telemetry_stats("bench-node");
  t = wall_s();
  const std::string id = orc.submit(scan_request(spec));
  const JobRecord sr = orc.wait(id, 1200.0);
  r.scan_wall_s = wall_s() - t;
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  stop.store(true);
  collector.join();
  const TelemetryStats tel1 = orc.telemetry_stats("bench-node");
  if (sr.phase() != JobPhase::done) r.failure = "scan: " + sr.reason();
  const AssemblyCounts c = orc.scan_counts(id);
  r.lines_expected = c.lines_expected;
  r.lines_added = c.added;
  r.duplicates = c.duplicates;
  r.complete_tiles = c.complete_tiles;
  r.total_tiles = c.total_tiles;
  const stmarray::scan::RasterSchedule sched(spec, 1e5, 0);
  r.scan_engine_s = static_cast<double>(sched.total_samples()) / 1e5;
  r.telemetry_received = tel1.received - tel0.received;
  r.telemetry_gaps = tel1.sequence_gaps - tel0.sequence_gaps;
  r.telemetry_rate_hz = static_cast<double>(r.telemetry_received) / r.scan_wall_s;
  r.line_ms = percentiles(lat);
  child.signal(SIGTERM);
  child.wait_exit(20.0);
  r.ok = r.failure.empty() && r.lines_added == r.lines_expected && r.duplicates == 0 &&
         r.complete_tiles == r.total_tiles;
  // Best-effort, as for the synthetic publisher: judged only in the full run.
  r.telemetry_ok = r.telemetry_gaps == 0;
  return r;
}

void print_p(const char* what, const Percentiles& p) {
  std::printf("  %-28s p50 %8.3f  p90 %8.3f  p99 %8.3f  max %8.3f ms  (n=%zu)\n", what, p.p50,
              p.p90, p.p99, p.max, p.n);
}

void json_p(std::FILE* f, const char* name, const Percentiles& p, bool comma) {
  std::fprintf(
      f,
      "    \"%s\": {\"p50_ms\": %.4f, \"p90_ms\": %.4f, \"p99_ms\": %.4f, \"max_ms\": %.4f, "
      "\"n\": %zu}%s\n",
      name, p.p50, p.p90, p.p99, p.max, p.n, comma ? "," : "");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc > 2 && std::strcmp(argv[1], kChildFlag) == 0) return run_child(argc, argv);
  bool smoke = false;
  std::string json;
  bool json_given = false;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--smoke") == 0) {
      smoke = true;
    } else if (std::strcmp(argv[i], "--json") == 0 && i + 1 < argc) {
      json = argv[++i];
      json_given = true;
    } else {
      std::fprintf(stderr, "usage: %s [--smoke] [--json FILE]\n", argv[0]);
      return 2;
    }
  }
  if (!stmarray::bench::check_json_path(argv[0], json, json_given)) return 2;
  SyntheticParams sp;
  sp.tips = smoke ? 64 : 1024;
  sp.line_rate_hz = realtime_line_rate(sp.tips);
  sp.seconds = smoke ? 1.0 : 5.0;
  sp.burst_lines = smoke ? 2000 : 20000;
  const SyntheticResult syn = run_synthetic(sp);
  const int node_tips = smoke ? 16 : 1024;
  const NodeResult node = run_node(node_tips, 8, smoke ? 1 : 2);

  std::printf(
      "synthetic node of %d tips, paced %.1f s (real-time scan: %.0f lines/s, telemetry "
      "%.0f Hz):\n",
      syn.params.tips, syn.params.seconds, syn.params.line_rate_hz, syn.params.telemetry_rate_hz);
  std::printf("  scan lines   %llu / %llu received  %.0f lines/s  %.2f MB/s\n",
              (unsigned long long)syn.lines_received, (unsigned long long)syn.lines_sent,
              syn.lines_received / syn.params.seconds,
              syn.lines_received * syn.line_bytes / syn.params.seconds / 1e6);
  std::printf("  telemetry    %llu / %llu received, %llu lost  %.0f samples/s  %.2f MB/s\n",
              (unsigned long long)syn.telemetry_received, (unsigned long long)syn.telemetry_sent,
              (unsigned long long)syn.telemetry_gaps, syn.telemetry_received / syn.params.seconds,
              syn.telemetry_received * syn.telemetry_bytes / syn.params.seconds / 1e6);
  print_p("scan-line latency", syn.line_ms);
  print_p("telemetry latency", syn.telemetry_ms);
  std::printf(
      "  burst        %llu / %llu lines in %.3f s: %.0f lines/s  %.1f MB/s (writer blocked "
      "%llu times)\n",
      (unsigned long long)syn.burst_received, (unsigned long long)syn.burst_sent, syn.burst_s,
      syn.burst_sent / std::max(1e-9, syn.burst_s),
      syn.burst_sent * syn.line_bytes / std::max(1e-9, syn.burst_s) / 1e6,
      (unsigned long long)syn.write_timeouts);
  print_p("burst line latency", syn.burst_ms);
  std::printf("real node of %d tips (8 px x 8 line tiles at 100 nm/s): %s\n", node.tips,
              node.ok ? "ok" : ("FAILED " + node.failure).c_str());
  std::printf(
      "  approach %.2f s, switch-over %.2f s wall; scan %.3f s engine in %.2f s wall "
      "(real-time factor %.3f)\n",
      node.approach_s, node.switch_s, node.scan_engine_s, node.scan_wall_s,
      node.scan_engine_s / std::max(1e-9, node.scan_wall_s));
  std::printf("  lines %llu / %llu, duplicates %llu, tiles %d / %d complete, %.0f lines/s\n",
              (unsigned long long)node.lines_added, (unsigned long long)node.lines_expected,
              (unsigned long long)node.duplicates, node.complete_tiles, node.total_tiles,
              node.lines_added / std::max(1e-9, node.scan_wall_s));
  std::printf(
      "  telemetry %llu samples (%.0f Hz wall, capped at 1 kHz of engine time), %llu lost\n",
      (unsigned long long)node.telemetry_received, node.telemetry_rate_hz,
      (unsigned long long)node.telemetry_gaps);
  print_p("scan-line latency", node.line_ms);

  if (!json.empty()) {
    std::FILE* f = std::fopen(json.c_str(), "w");
    if (!f) {
      std::fprintf(stderr, "cannot write %s\n", json.c_str());
      return 1;
    }
    std::fprintf(f,
                 "{\n  \"benchmark\": \"dds\",\n  \"smoke\": %s,\n  \"transport\": \"loopback\",\n",
                 smoke ? "true" : "false");
    std::fprintf(f, "  \"synthetic\": {\n    \"tips\": %d, \"pixels\": %d, \"seconds\": %.3f,\n",
                 syn.params.tips, syn.params.pixels, syn.params.seconds);
    std::fprintf(f,
                 "    \"line_rate_hz\": %.2f, \"lines_sent\": %llu, \"lines_received\": %llu,\n"
                 "    \"telemetry_rate_hz\": %.1f, \"telemetry_sent\": %llu, "
                 "\"telemetry_received\": %llu, \"telemetry_lost\": %llu,\n"
                 "    \"line_mb_per_s\": %.3f, \"telemetry_mb_per_s\": %.3f,\n"
                 "    \"burst_lines\": %llu, \"burst_received\": %llu, \"burst_s\": %.4f, "
                 "\"burst_lines_per_s\": %.1f, \"burst_mb_per_s\": %.2f, \"ok\": %s,\n",
                 syn.params.line_rate_hz, (unsigned long long)syn.lines_sent,
                 (unsigned long long)syn.lines_received, syn.params.telemetry_rate_hz,
                 (unsigned long long)syn.telemetry_sent, (unsigned long long)syn.telemetry_received,
                 (unsigned long long)syn.telemetry_gaps,
                 syn.lines_received * syn.line_bytes / syn.params.seconds / 1e6,
                 syn.telemetry_received * syn.telemetry_bytes / syn.params.seconds / 1e6,
                 (unsigned long long)syn.burst_sent, (unsigned long long)syn.burst_received,
                 syn.burst_s, syn.burst_sent / std::max(1e-9, syn.burst_s),
                 syn.burst_sent * syn.line_bytes / std::max(1e-9, syn.burst_s) / 1e6,
                 syn.ok ? "true" : "false");
    json_p(f, "line_latency", syn.line_ms, true);
    json_p(f, "telemetry_latency", syn.telemetry_ms, true);
    json_p(f, "burst_latency", syn.burst_ms, false);
    std::fprintf(f,
                 "  },\n  \"node\": {\n    \"tips\": %d, \"ok\": %s, \"scan_engine_s\": %.4f, "
                 "\"scan_wall_s\": %.4f,\n    \"lines_expected\": %llu, \"lines_received\": "
                 "%llu, \"duplicates\": %llu, \"tiles_complete\": %d, \"tiles\": %d,\n"
                 "    \"telemetry_received\": %llu, \"telemetry_lost\": %llu, "
                 "\"telemetry_rate_hz\": %.1f,\n",
                 node.tips, node.ok ? "true" : "false", node.scan_engine_s, node.scan_wall_s,
                 (unsigned long long)node.lines_expected, (unsigned long long)node.lines_added,
                 (unsigned long long)node.duplicates, node.complete_tiles, node.total_tiles,
                 (unsigned long long)node.telemetry_received,
                 (unsigned long long)node.telemetry_gaps, node.telemetry_rate_hz);
    json_p(f, "line_latency", node.line_ms, false);
    std::fprintf(f, "  }\n}\n");
    std::fclose(f);
  }
  const bool telemetry_ok = syn.telemetry_ok && node.telemetry_ok;
  if (!telemetry_ok)
    std::printf("note: best-effort telemetry lost samples%s\n",
                smoke ? " (smoke run: reported, not failed)" : " (full run: fails)");
  return syn.ok && node.ok && (smoke || telemetry_ok) ? 0 : 1;
}

#endif  // STMARRAY_DDS_AVAILABLE
