#pragma once
// The orchestrator: discovers nodes, sends them jobs, tracks every job per node, assembles scan
// tiles from ScanLines as they arrive, and notices when a node is gone.
//
//   NodeInfo ──► nodes: alive / lost (liveliness lease expired: no_writers) / left (disposed)
//   submit(JobRequest) ──► one JobCommand per target node (same job_id), re-sent every resend_s
//                          until that node answers (commands are volatile; the node ignores
//                          duplicates and re-sends its latest status)
//   JobStatus ──► JobRecord per job: per node accepted / running / progress / done / failed /
//                 rejected, progress, reason, engine time
//   ScanLine  ──► TileAssembler per scan job (dedupe by job, tip, tile, line, direction)
//   Telemetry ──► latest sample per node, counts and sequence gaps
//
// A node whose NodeInfo instance stops being alive (the node's liveliness lease, QosOptions::
// liveliness_lease_s, default 1 s, ran out: killed, hung or cut off) is `lost`: its unfinished
// jobs fail with the reason at once, its scan tiles stay missing, waiters wake; nothing waits for
// it. A node that said goodbye first (status of job kShutdownJobId, done) and then disposed its
// NodeInfo has `left`, same consequences. (Cyclone reports both as a disposed instance.) A node
// that comes back (same node_id; NodeInfo.software_version carries the incarnation "pid P started
// T") is alive again; rescan_missing() then re-runs only the tiles still missing, on the nodes that
// host their tips, and those tiles are filled from the re-run alone.
//
// Lock-step time (bit-identical results across groupings): synchronise() runs every alive node
// up to the latest engine sample among them (JOB_RUN until_sample). After approach and
// switch-over (which end when each node's tips are idle) this puts every node where one engine
// over the whole array would be.
//
// Threads: one background thread takes every sample; the public methods are thread-safe and may
// be called from any thread. Waits take a timeout (seconds) and never block past it.

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "core/dds/domain.hpp"
#include "core/dds/endpoints.hpp"
#include "core/dds/messages.hpp"
#include "core/dds/qos_profiles.hpp"
#include "core/dds/tile_assembler.hpp"
#include "core/stitch/tile.hpp"

namespace stmarray::dds {

struct OrchestratorOptions {
  LoopbackOptions loopback;  // the domain, loopback-only (unless config_xml is given)
  std::string config_xml;    // non-empty: this Cyclone configuration, on loopback.domain_id
  QosOptions qos;            // liveliness_lease_s: how fast a dead node is noticed
  double resend_s = 0.5;     // re-send an unanswered command this often, (0, 60]
  void validate() const;
};

// conflict: more than one live node announces the same node_id. Commands go out by node id,
// so every one of them would take every job; no job is sent to the id until one is left.
enum class NodeState : std::uint8_t { alive, lost, left, conflict };
const char* to_string(NodeState state) noexcept;

struct NodeRecord {
  NodeInfoMsg info;
  NodeState state = NodeState::alive;
  std::string reason;              // why lost / left / in conflict
  // The matched NodeInfo writers that announced this id, by writer instance handle: one for
  // a healthy node, none once it left, more than one in conflict.
  std::map<std::uint64_t, NodeInfoMsg> announcers;
  double changed_at_s = 0;         // steady clock (seconds) of the last state change
  int incarnations = 1;            // times this node_id came (back) alive
  std::int64_t engine_sample = 0;  // latest reported by a status
  bool said_goodbye = false;       // the node's kShutdownJobId status arrived
};

enum class JobPhase : std::uint8_t { sent, accepted, running, done, failed, rejected };
const char* to_string(JobPhase phase) noexcept;

struct NodeJobRecord {
  std::string node_id;
  std::vector<std::int32_t> tips;  // as sent (empty = all tips of the node)
  JobPhase phase = JobPhase::sent;
  JobStatusMsg status;  // latest from the node
  std::string reason;   // node's reason, or the orchestrator's (node lost)
  int sends = 0;
  std::uint64_t lines_received = 0;  // scans: lines of this job from this node's tips
  // Scans: a final status is held back until all the lines it counts (items_done) arrived, as
  // statuses and lines travel on different topics with no order between them.
  bool holding_final = false;
  JobStatusMsg held_final;
  double held_since_s = 0.0;
  bool finished() const noexcept {
    return phase == JobPhase::done || phase == JobPhase::failed || phase == JobPhase::rejected;
  }
};

struct JobRecord {
  std::string job_id;
  JobKind kind = JobKind::run;
  std::string scan_job;  // for scans and re-runs: the scan whose tiles these lines fill
  std::vector<NodeJobRecord> nodes;
  // Sent again until then (steady clock, s) even once answered: a withdrawal to an id in
  // conflict, whose first answer may come from one node while another has not heard it yet.
  double resend_until_s = 0.0;
  bool finished() const noexcept;
  // done if every node is done; rejected if any rejected; failed if any failed; else the least
  // advanced node's phase.
  JobPhase phase() const noexcept;
  double progress() const noexcept;  // mean over nodes
  std::string reason() const;        // "node-a: ...; node-b: ..." for nodes with a reason
};

struct JobRequest {
  JobKind kind = JobKind::run;
  std::vector<KeyValue> values;
  ScanParameters scan;             // for kind == scan
  std::vector<std::int32_t> tips;  // global tip ids; empty = every tip of the target nodes
  std::vector<std::string> nodes;  // explicit targets (tips sent as given, the node checks
                                   // them); empty = the alive nodes hosting `tips` (or all)
  std::string job_id;              // empty = generated
};

struct TelemetryStats {
  std::uint64_t received = 0;
  std::uint64_t sequence_gaps = 0;  // samples the node published that never arrived
  double latency_sum_s = 0.0;       // source timestamp to take, summed
  double latency_max_s = 0.0;
};

class Orchestrator {
 public:
  explicit Orchestrator(const OrchestratorOptions& options);
  ~Orchestrator();
  Orchestrator(const Orchestrator&) = delete;
  Orchestrator& operator=(const Orchestrator&) = delete;

  // --- nodes ---
  bool wait_for_nodes(std::size_t alive_at_least, double timeout_s) const;
  bool wait_for_node(const std::string& node_id, NodeState state, double timeout_s) const;
  std::vector<NodeRecord> nodes() const;
  std::optional<NodeRecord> node(const std::string& node_id) const;
  // The alive node hosting a global tip id, if any.
  std::optional<std::string> node_of_tip(std::int32_t tip_id) const;

  // --- jobs ---
  // Throws std::invalid_argument when there is no alive target or a tip is hosted by no alive
  // node (with automatic routing) and when the job_id is already used.
  std::string submit(const JobRequest& request);
  // Waits until the job finished on every target node (or timeout_s passed; then the returned
  // record is not finished). on_update runs (on this thread) after every change.
  JobRecord wait(const std::string& job_id, double timeout_s,
                 const std::function<void(const JobRecord&)>& on_update = {}) const;
  JobRecord job(const std::string& job_id) const;              // throws std::out_of_range
  JobRecord run(const JobRequest& request, double timeout_s);  // submit + wait
  // Every alive node up to the latest engine sample among them; returns that sample.
  // Throws std::runtime_error if a node does not answer within timeout_s.
  std::int64_t synchronise(double timeout_s);
  // Latest status of any (job, node), also of commands this orchestrator did not send.
  std::optional<JobStatusMsg> status(const std::string& job_id, const std::string& node_id) const;
  // Waits for a (job, node) status in a terminal state (done, failed, rejected).
  std::optional<JobStatusMsg> wait_status(const std::string& job_id, const std::string& node_id,
                                          double timeout_s) const;
  // Publish a raw command as is (tests, tools). No routing, no re-sending.
  void publish_raw(const JobCommandMsg& command);

  // --- scans ---
  AssemblyCounts scan_counts(const std::string& scan_job) const;
  std::vector<TileKey> missing_tiles(const std::string& scan_job) const;
  // A new scan job re-running only the missing tiles of scan_job, one command per alive node
  // hosting their tips; "" when nothing is missing. Throws std::runtime_error if a missing tile's
  // tip has no alive node.
  std::string rescan_missing(const std::string& scan_job);
  std::vector<stitch::Tile> stitch_tiles(const std::string& scan_job) const;
  std::optional<AssembledTile> tile(const std::string& scan_job, std::int32_t tip_id, int m) const;
  // Lines received for jobs this orchestrator does not know.
  std::uint64_t unexpected_lines() const;

  // --- telemetry ---
  std::optional<TelemetryMsg> telemetry(const std::string& node_id) const;
  TelemetryStats telemetry_stats(const std::string& node_id) const;

  const OrchestratorOptions& options() const noexcept { return options_; }
  static double now_s() noexcept;

 private:
  struct Endpoints;
  struct ScanState {
    std::unique_ptr<TileAssembler> assembler;
    ScanParameters scan;
    std::vector<KeyValue> values;
    int reruns = 0;
  };

  void loop();
  void take_node_info();
  std::string conflict_reason(const std::string& node_id, const NodeRecord& record) const;
  void mark_gone(const std::string& node_id, NodeRecord& record, double now);
  void settle_announcers(const std::string& node_id, NodeRecord& record,
                         const std::vector<std::uint64_t>& matched, double now);
  void take_status();
  void take_lines();
  void take_telemetry();
  void resend_unanswered();
  void apply_status(NodeJobRecord& n, const JobStatusMsg& s);
  void release_held_finals(bool force_old);
  void fail_jobs_of(const std::string& node_id, const std::string& reason);
  void send(const JobCommandMsg& command);
  // Records a new job's commands (for resending) and sends them; returns with `lock` released.
  void dispatch(const std::string& job_id, const std::vector<JobCommandMsg>& commands,
                std::unique_lock<std::mutex>& lock);
  std::string submit_locked(const JobRequest& request, std::unique_lock<std::mutex>& lock,
                            const std::string& scan_job);

  OrchestratorOptions options_;
  std::unique_ptr<Domain> domain_;
  std::unique_ptr<Endpoints> endpoints_;

  mutable std::mutex mutex_;
  mutable std::condition_variable changed_;
  std::mutex send_mutex_;
  std::map<std::string, NodeRecord> nodes_;
  std::map<std::string, JobRecord> jobs_;
  std::map<std::string, JobCommandMsg> commands_;  // "job_id\nnode_id" -> command (re-sends)
  std::map<std::string, double> last_send_s_;
  std::map<std::pair<std::string, std::string>, JobStatusMsg> statuses_;
  std::map<std::string, ScanState> scans_;
  std::map<std::string, std::string> scan_of_job_;  // scan or re-run job -> scan job
  std::map<std::string, TelemetryMsg> telemetry_;
  std::map<std::string, TelemetryStats> telemetry_stats_;
  std::uint64_t unexpected_lines_ = 0;
  std::uint64_t job_counter_ = 0;
  std::string session_;  // in every job id this orchestrator makes up (session_token)
  std::uint64_t version_ = 0;  // bumped on every change (waiters)

  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace stmarray::dds
