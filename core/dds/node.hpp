#pragma once
// A node: one chip of simulated tips with its engine, driven by JobCommands over DDS.
//
//   JobCommand ──► command thread ──parse_node_job──► rejected (reason) ──────────────► JobStatus
//                                  └─ accepted ──► job queue ──► engine thread ─┬─ running,
//                                  progress,
//                                                                               │  done / failed
//                                                           ScanRunner lines ───┴─► ScanLine
//                                   every block (1 ms of engine time) ─decimated──► Telemetry
//   NodeInfo (transient-local) published at construction, disposed at stop().
//
// Threads: the command thread validates every command as it arrives (so a malformed command is
// answered at once, even while a scan runs, and changes nothing); the engine thread runs accepted
// jobs one at a time, in order. A withdraw job jumps the queue: it cancels the running job (which
// ends failed, "cancelled by withdraw job ..."), fails the queued ones, then withdraws. A
// duplicate command (same job_id, e.g. the orchestrator re-sending until it hears back) is
// answered with the job's latest status and not run again.
//
// Time: the engine only advances inside jobs, so a node whose jobs match another's, sample for
// sample, stays bit-identical to it (SimulatedChip). Approach and switch-over run with blocks of
// kProcedureBlockSeconds of engine time and stop at the first block where no tip is busy, like
// ArrayEngine::run(until_idle) with the same decimation.
//
// Telemetry: one batched sample (z, current, di/dz, error, mode, status for every tip of the
// node) per 1 / telemetry_rate_hz of engine time, at most telemetry_rate_hz per wall-clock second;
// only while a job advances the engine.
//
// Stop (request_stop() from a signal handler, then stop(); or stop() directly): the running job
// is cancelled at its next block and ends failed ("cancelled: node shutting down"), queued jobs
// fail, every tip is withdrawn and retracted, the final statuses are acknowledged, and NodeInfo is
// disposed so the orchestrator knows the node left (rather than died).

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "core/dds/messages.hpp"
#include "core/dds/node_job.hpp"
#include "core/dds/qos_profiles.hpp"
#include "core/dds/simulated_chip.hpp"
#include "core/scan/scan_records.hpp"

namespace stmarray::dds {

inline constexpr double kProcedureBlockSeconds = 1e-3;
// The job_id of the goodbye status a node publishes (done, every tip withdrawn) before it
// disposes its NodeInfo on a clean stop.
inline constexpr const char* kShutdownJobId = "shutdown";

struct NodeConfig {
  std::string node_id = "node-0";
  SimulatedChipSpec chip;
  int first_tip = 0;
  int n_tips = 0;            // 0 = from first_tip to the end of the array
  LoopbackOptions loopback;  // the domain, loopback-only (unless config_xml is given)
  std::string config_xml;    // non-empty: this Cyclone configuration, on loopback.domain_id
  QosOptions qos;
  double telemetry_rate_hz = 1000.0;  // (0, 1000]
  double poll_s = 0.02;               // command and queue poll period, (0, 1]

  int resolved_n_tips() const noexcept {
    return n_tips > 0 ? n_tips : chip.n_tips_total - first_tip;
  }
  // Throws std::invalid_argument naming the field and its valid range.
  void validate() const;
};

struct NodeCounters {
  std::uint64_t commands_seen = 0;  // addressed to this node, duplicates included
  std::uint64_t jobs_accepted = 0;
  std::uint64_t jobs_rejected = 0;
  std::uint64_t jobs_done = 0;
  std::uint64_t jobs_failed = 0;
  std::uint64_t lines_published = 0;
  std::uint64_t line_write_timeouts = 0;  // retried until delivered
  std::uint64_t telemetry_published = 0;
};

class Node {
 public:
  explicit Node(const NodeConfig& config);  // builds the chip and endpoints, publishes NodeInfo
  ~Node();                                  // stop()
  Node(const Node&) = delete;
  Node& operator=(const Node&) = delete;

  void start();                  // launches the command and engine threads
  void request_stop() noexcept;  // async-signal-safe: only sets atomics
  bool stop_requested() const noexcept { return stop_.load(); }
  void stop();  // see the header; idempotent; joins the threads

  const NodeConfig& config() const noexcept { return config_; }
  const NodeInfoMsg& info() const noexcept { return info_; }
  NodeCounters counters() const;
  std::int64_t engine_sample() const noexcept { return engine_sample_.load(); }
  // Runs f on the chip while no job runs (in-process inspection, tests).
  void inspect(const std::function<void(const SimulatedChip&)>& f) const;

 private:
  struct Endpoints;
  class TelemetryPublisher;

  void command_loop();
  void engine_loop();
  void handle_command(const JobCommandMsg& command);
  void execute(const NodeJob& job, JobStatusMsg& status);
  void run_approach(const NodeJob& job, const ApproachJob& p, JobStatusMsg& status);
  void run_switch_over(const NodeJob& job, const SwitchOverJob& p, JobStatusMsg& status);
  void run_scan(const NodeJob& job, const ScanJob& p, JobStatusMsg& status);
  void run_set_parameters(const NodeJob& job, const SetParametersJob& p, JobStatusMsg& status);
  void publish_status(JobStatusMsg& status, JobState state, const std::string& reason = {});
  void publish_line(const scan::ScanLineRecord& record, std::uint32_t channels);
  void finish_shutdown();
  std::string cancel_reason() const;

  NodeConfig config_;
  NodeLimits limits_;
  std::unique_ptr<SimulatedChip> chip_;
  NodeInfoMsg info_;
  // When info_ last went out: the command loop measures its first gap from here, so a node
  // frozen before that loop's first turn is announced again too.
  std::chrono::steady_clock::time_point announced_at_;
  std::unique_ptr<Domain> domain_;
  std::unique_ptr<Endpoints> endpoints_;
  std::unique_ptr<TelemetryPublisher> telemetry_;

  std::atomic<bool> stop_{false};
  std::atomic<bool> cancel_{false};
  std::atomic<std::int64_t> engine_sample_{0};
  bool started_ = false;
  bool stopped_ = false;

  mutable std::mutex queue_mutex_;
  std::condition_variable queue_cv_;
  struct Queued {
    NodeJob job;
    JobStatusMsg status;
  };
  std::deque<Queued> queue_;
  std::string running_job_;
  std::string cancel_reason_;

  mutable std::mutex engine_mutex_;  // held while a job runs on the chip
  mutable std::mutex status_mutex_;  // the status writer and the status table
  std::map<std::string, JobStatusMsg> statuses_;
  mutable std::mutex counters_mutex_;
  NodeCounters counters_;

  std::thread command_thread_, engine_thread_;
  std::atomic<std::thread::id> engine_thread_id_{};
};

}  // namespace stmarray::dds
