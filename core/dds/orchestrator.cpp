#include "core/dds/orchestrator.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <set>
#include <stdexcept>

#include "core/dds/node_job.hpp"
#include "core/dds/orchestrator_detail.hpp"

namespace stmarray::dds {
using namespace detail;

const char* to_string(NodeState s) noexcept {
  switch (s) {
    case NodeState::alive:
      return "alive";
    case NodeState::lost:
      return "lost";
    case NodeState::left:
      return "left";
    case NodeState::conflict:
      return "conflict";
  }
  return "unknown";
}

const char* to_string(JobPhase p) noexcept {
  switch (p) {
    case JobPhase::sent:
      return "sent";
    case JobPhase::accepted:
      return "accepted";
    case JobPhase::running:
      return "running";
    case JobPhase::done:
      return "done";
    case JobPhase::failed:
      return "failed";
    case JobPhase::rejected:
      return "rejected";
  }
  return "unknown";
}

void OrchestratorOptions::validate() const {
  loopback.validate();
  qos.validate();
  if (!(resend_s > 0.0 && resend_s <= 60.0))
    throw std::invalid_argument("OrchestratorOptions.resend_s = " + num(resend_s) +
                                " must be in (0, 60] s");
}

bool JobRecord::finished() const noexcept {
  for (const auto& n : nodes)
    if (!n.finished()) return false;
  return true;
}

JobPhase JobRecord::phase() const noexcept {
  if (nodes.empty()) return JobPhase::failed;
  if (!finished()) {
    JobPhase least = JobPhase::running;
    for (const auto& n : nodes)
      if (!n.finished() && phase_rank(n.phase) < phase_rank(least)) least = n.phase;
    return least;
  }
  bool all_done = true, rejected = false;
  for (const auto& n : nodes) {
    all_done &= n.phase == JobPhase::done;
    rejected |= n.phase == JobPhase::rejected;
  }
  if (all_done) return JobPhase::done;
  return rejected ? JobPhase::rejected : JobPhase::failed;
}

double JobRecord::progress() const noexcept {
  if (nodes.empty()) return 0.0;
  double s = 0.0;
  for (const auto& n : nodes) s += n.phase == JobPhase::done ? 1.0 : n.status.progress;
  return s / static_cast<double>(nodes.size());
}

std::string JobRecord::reason() const {
  std::string out;
  for (const auto& n : nodes) {
    if (n.reason.empty()) continue;
    out += (out.empty() ? "" : "; ") + n.node_id + ": " + n.reason;
  }
  return out;
}

// --- endpoints ---------------------------------------------------------------------------------


double Orchestrator::now_s() noexcept {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

namespace {
// A token for this orchestrator's job ids. Nodes answer a job id they have seen with its old
// status (a resend), so ids must not repeat across orchestrators: a second session's
// "job-1-withdraw" had been answered "done" by nodes that never ran it.
std::string session_token() {
  std::random_device rd;
  const auto t = static_cast<std::uint64_t>(std::chrono::steady_clock::now().time_since_epoch().count());
  const std::uint64_t r = (static_cast<std::uint64_t>(rd()) << 32) ^ rd() ^ (t * 0x9E3779B97F4A7C15ULL);
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (int i = 0; i < 12; ++i) out += hex[(r >> (4 * i)) & 0xF];
  return out;
}
}  // namespace

Orchestrator::Orchestrator(const OrchestratorOptions& options) : options_(options), session_(session_token()) {
  options_.validate();
  domain_ = options_.config_xml.empty()
                ? std::make_unique<Domain>(options_.loopback)
                : std::make_unique<Domain>(options_.loopback.domain_id, options_.config_xml);
  endpoints_ = std::make_unique<Endpoints>(*domain_, options_.qos);
  thread_ = std::thread([this] { loop(); });
}

Orchestrator::~Orchestrator() {
  stop_.store(true);
  if (thread_.joinable()) thread_.join();
  endpoints_.reset();
  domain_.reset();
}

// --- background thread -------------------------------------------------------------------------

void Orchestrator::dispatch(const std::string& job_id, const std::vector<JobCommandMsg>& commands,
                            std::unique_lock<std::mutex>& lock) {
  // Remembered for resending, then sent without the lock (a write may block on the network).
  const double t = now_s();
  for (const auto& c : commands) {
    commands_[command_key(job_id, c.target_node_id)] = c;
    last_send_s_[command_key(job_id, c.target_node_id)] = t;
  }
  ++version_;
  lock.unlock();
  for (const auto& c : commands) send(c);
}

void Orchestrator::send(const JobCommandMsg& command) {
  std::lock_guard<std::mutex> lock(send_mutex_);
  (void)endpoints_->command_writer.write(command);  // a timeout is covered by re-sending
}

// --- nodes -------------------------------------------------------------------------------------

bool Orchestrator::wait_for_nodes(std::size_t n, double timeout_s) const {
  std::unique_lock<std::mutex> lock(mutex_);
  return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
    std::size_t alive = 0;
    for (const auto& [id, r] : nodes_) alive += r.state == NodeState::alive ? 1 : 0;
    return alive >= n;
  });
}

bool Orchestrator::wait_for_node(const std::string& node_id, NodeState state,
                                 double timeout_s) const {
  std::unique_lock<std::mutex> lock(mutex_);
  return changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
    auto it = nodes_.find(node_id);
    return it != nodes_.end() && it->second.state == state;
  });
}

std::vector<NodeRecord> Orchestrator::nodes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<NodeRecord> out;
  for (const auto& [id, r] : nodes_) out.push_back(r);
  return out;
}

std::optional<NodeRecord> Orchestrator::node(const std::string& node_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = nodes_.find(node_id);
  if (it == nodes_.end()) return std::nullopt;
  return it->second;
}

std::optional<std::string> Orchestrator::node_of_tip(std::int32_t tip_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& [id, r] : nodes_) {
    if (r.state != NodeState::alive) continue;
    for (auto g : r.info.tip_ids)
      if (g == tip_id) return id;
  }
  return std::nullopt;
}

// --- jobs --------------------------------------------------------------------------------------

std::string Orchestrator::submit(const JobRequest& request) {
  std::unique_lock<std::mutex> lock(mutex_);
  return submit_locked(request, lock, {});
}

std::string Orchestrator::submit_locked(const JobRequest& request,
                                        std::unique_lock<std::mutex>& lock,
                                        const std::string& scan_job) {
  std::string job_id = request.job_id;
  if (job_id.empty())
    job_id = "job-" + session_ + "-" + std::to_string(++job_counter_) + "-" + to_string(request.kind);
  if (jobs_.count(job_id))
    throw std::invalid_argument("submit: job_id '" + job_id + "' was already used");

  // Route: node -> tips. A withdrawal also goes to an id in conflict: every node under it
  // takes it, which is what a withdrawal wants (it had been sent nowhere, tips kept scanning).
  const bool withdrawal = request.kind == JobKind::withdraw;
  const auto reachable = [&](const NodeRecord& r) {
    return r.state == NodeState::alive || (withdrawal && r.state == NodeState::conflict);
  };
  std::map<std::string, std::vector<std::int32_t>> route;
  if (!request.nodes.empty()) {
    for (const auto& id : request.nodes) {
      auto it = nodes_.find(id);
      if (it == nodes_.end() || !reachable(it->second))
        throw std::invalid_argument(
            "submit: node '" + id + "' is not alive" +
            (it == nodes_.end() ? " (never seen)" : ": " + it->second.reason));
      route[id] = request.tips;
    }
  } else if (request.tips.empty()) {
    for (const auto& [id, r] : nodes_)
      if (reachable(r)) route[id] = {};
  } else {
    for (std::int32_t g : request.tips) {
      std::string host;
      for (const auto& [id, r] : nodes_)
        if (reachable(r) &&
            std::find(r.info.tip_ids.begin(), r.info.tip_ids.end(), g) != r.info.tip_ids.end())
          host = id;
      if (host.empty())
        throw std::invalid_argument("submit: tip " + std::to_string(g) +
                                    " is not hosted by any alive node");
      route[host].push_back(g);
    }
  }
  if (route.empty()) throw std::invalid_argument("submit: no alive node to send the job to");

  JobRecord rec;
  rec.job_id = job_id;
  rec.kind = request.kind;
  std::vector<JobCommandMsg> commands;
  for (const auto& [node_id, tips] : route) {
    JobCommandMsg c;
    c.job_id = job_id;
    c.kind = request.kind;
    c.target_node_id = node_id;
    c.target_tips = tips;
    c.scan = request.scan;
    c.values = request.values;
    c.issued_time_ns = wall_ns();
    // What the wire refuses is refused here, before the job is recorded: a job kept after its
    // first write threw was re-sent (and refused, on stderr) on every later loop.
    validate(c);
    NodeJobRecord n;
    n.node_id = node_id;
    n.tips = tips;
    n.sends = 1;
    rec.nodes.push_back(n);
    commands.push_back(c);
  }

  if (request.kind == JobKind::scan) {
    if (scan_job.empty()) {
      // A new scan: its tiles are every target tip's tiles. A scan of every tip also lays out
      // the tiles of the tips of lost nodes, as missing from the start (rescan_missing once the
      // node is back), and fails their part: it had covered the alive tips only and said
      // nothing of the others. A node that left (a clean shutdown) was taken out on purpose.
      ScanLayout layout;
      layout.job_id = job_id;
      if (request.tips.empty() && request.nodes.empty()) {
        for (const auto& [id, r] : nodes_) {
          if (r.state != NodeState::lost && r.state != NodeState::conflict) continue;
          layout.tip_ids.insert(layout.tip_ids.end(), r.info.tip_ids.begin(), r.info.tip_ids.end());
          NodeJobRecord n;
          n.node_id = id;
          n.phase = JobPhase::failed;
          n.reason = "not sent: " + r.reason;
          rec.nodes.push_back(n);
        }
      }
      for (const auto& [node_id, tips] : route) {
        if (!tips.empty()) {
          layout.tip_ids.insert(layout.tip_ids.end(), tips.begin(), tips.end());
        } else {
          const auto& ids = nodes_.at(node_id).info.tip_ids;
          layout.tip_ids.insert(layout.tip_ids.end(), ids.begin(), ids.end());
        }
      }
      std::sort(layout.tip_ids.begin(), layout.tip_ids.end());
      layout.tip_ids.erase(std::unique(layout.tip_ids.begin(), layout.tip_ids.end()),
                           layout.tip_ids.end());
      layout.n_tiles = static_cast<int>(std::max<std::uint32_t>(1, request.scan.tiles_per_tip));
      for (const auto& kv : request.values)
        if (kv.key == "tiles_x" && kv.value >= 1) layout.tiles_x = static_cast<int>(kv.value);
      if (layout.tiles_x == 0) {  // the node's rule: a square grid when n_tiles is a square
        const int r =
            static_cast<int>(std::llround(std::sqrt(static_cast<double>(layout.n_tiles))));
        layout.tiles_x = r * r == layout.n_tiles ? r : layout.n_tiles;
      }
      layout.pixels = static_cast<int>(request.scan.pixels);
      layout.lines =
          static_cast<int>(request.scan.lines ? request.scan.lines : request.scan.pixels);
      layout.pixel_nm = request.scan.pixels ? request.scan.tile_nm / request.scan.pixels : 0.0;
      ScanState st;
      try {
        st.assembler = std::make_unique<TileAssembler>(layout);
      } catch (const std::invalid_argument&) {
        // A malformed scan: the nodes will reject it; no tiles to assemble.
      }
      st.scan = request.scan;
      st.values = request.values;
      scans_[job_id] = std::move(st);
      rec.scan_job = job_id;
    } else {
      rec.scan_job = scan_job;
    }
    scan_of_job_[job_id] = rec.scan_job;
  }
  if (withdrawal)
    for (const auto& n : rec.nodes)
      if (nodes_.at(n.node_id).state == NodeState::conflict) rec.resend_until_s = now_s() + 2.0;
  jobs_[job_id] = rec;
  dispatch(job_id, commands, lock);
  lock.lock();
  return job_id;
}

JobRecord Orchestrator::wait(const std::string& job_id, double timeout_s,
                             const std::function<void(const JobRecord&)>& on_update) const {
  const auto deadline = std::chrono::steady_clock::now() +
                        std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                            std::chrono::duration<double>(timeout_s));
  std::unique_lock<std::mutex> lock(mutex_);
  std::uint64_t seen = 0;
  for (;;) {
    auto it = jobs_.find(job_id);
    if (it == jobs_.end()) throw std::out_of_range("wait: unknown job '" + job_id + "'");
    JobRecord rec = it->second;
    if (on_update && version_ != seen) {
      seen = version_;
      lock.unlock();
      on_update(rec);
      lock.lock();
    }
    if (rec.finished()) return rec;
    if (changed_.wait_until(lock, deadline) == std::cv_status::timeout) {
      return jobs_.at(job_id);
    }
  }
}

JobRecord Orchestrator::job(const std::string& job_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = jobs_.find(job_id);
  if (it == jobs_.end()) throw std::out_of_range("job: unknown job '" + job_id + "'");
  return it->second;
}

JobRecord Orchestrator::run(const JobRequest& request, double timeout_s) {
  return wait(submit(request), timeout_s);
}

std::int64_t Orchestrator::synchronise(double timeout_s) {
  const double t0 = now_s();
  JobRequest probe;
  probe.kind = JobKind::run;
  probe.values = {{"duration_s", 0.0}};
  const JobRecord p = run(probe, timeout_s);
  if (p.phase() != JobPhase::done)
    throw std::runtime_error("synchronise: nodes did not report their engine time: " + p.reason());
  std::int64_t latest = 0;
  std::vector<std::string> behind;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& n : p.nodes) latest = std::max(latest, nodes_.at(n.node_id).engine_sample);
    for (const auto& n : p.nodes)
      if (nodes_.at(n.node_id).engine_sample < latest) behind.push_back(n.node_id);
  }
  if (behind.empty()) return latest;
  JobRequest run_to;
  run_to.kind = JobKind::run;
  run_to.values = {{"until_sample", static_cast<double>(latest)}};
  run_to.nodes = behind;
  const JobRecord r = run(run_to, std::max(0.1, timeout_s - (now_s() - t0)));
  if (r.phase() != JobPhase::done)
    throw std::runtime_error("synchronise: nodes did not reach sample " + std::to_string(latest) +
                             ": " + (r.finished() ? r.reason() : std::string("timeout")));
  return latest;
}

std::optional<JobStatusMsg> Orchestrator::status(const std::string& job_id,
                                                 const std::string& node_id) const {
  std::lock_guard<std::mutex> lock(mutex_);
  auto it = statuses_.find({job_id, node_id});
  if (it == statuses_.end()) return std::nullopt;
  return it->second;
}

std::optional<JobStatusMsg> Orchestrator::wait_status(const std::string& job_id,
                                                      const std::string& node_id,
                                                      double timeout_s) const {
  std::unique_lock<std::mutex> lock(mutex_);
  std::optional<JobStatusMsg> out;
  changed_.wait_for(lock, std::chrono::duration<double>(timeout_s), [&] {
    auto it = statuses_.find({job_id, node_id});
    if (it == statuses_.end()) return false;
    const JobState s = it->second.state;
    if (s == JobState::done || s == JobState::failed || s == JobState::rejected) {
      out = it->second;
      return true;
    }
    return false;
  });
  return out;
}

void Orchestrator::publish_raw(const JobCommandMsg& command) { send(command); }

// --- scans -------------------------------------------------------------------------------------

std::string Orchestrator::rescan_missing(const std::string& scan_job) {
  std::unique_lock<std::mutex> lock(mutex_);
  auto it = scans_.find(scan_job);
  if (it == scans_.end() || !it->second.assembler)
    throw std::out_of_range("rescan_missing: no tiles for job '" + scan_job + "'");
  ScanState& st = it->second;
  const std::vector<TileKey> missing = st.assembler->missing();
  if (missing.empty()) return {};
  // Group by the alive node hosting each tip.
  std::map<std::string, std::pair<std::set<std::int32_t>, std::set<int>>> per_node;
  for (const TileKey& k : missing) {
    std::string host;
    for (const auto& [id, r] : nodes_)
      if (r.state == NodeState::alive &&
          std::find(r.info.tip_ids.begin(), r.info.tip_ids.end(), k.tip_id) != r.info.tip_ids.end())
        host = id;
    if (host.empty())
      throw std::runtime_error("rescan_missing: tip " + std::to_string(k.tip_id) + " (tile " +
                               std::to_string(k.tile) +
                               " missing) is not hosted by any alive node; restart its node first");
    per_node[host].first.insert(k.tip_id);
    per_node[host].second.insert(k.tile);
  }
  std::string job_id = scan_job + "-rerun-" + std::to_string(++st.reruns);
  while (jobs_.count(job_id)) job_id = scan_job + "-rerun-" + std::to_string(++st.reruns);  // a user's id
  std::vector<KeyValue> base;
  for (const auto& kv : st.values)
    if (kv.key != "tile") base.push_back(kv);
  JobRecord rec;
  rec.job_id = job_id;
  rec.kind = JobKind::scan;
  rec.scan_job = scan_job;
  std::vector<JobCommandMsg> commands;
  for (const auto& [node_id, sets] : per_node) {
    JobCommandMsg c;
    c.job_id = job_id;
    c.kind = JobKind::scan;
    c.target_node_id = node_id;
    c.target_tips.assign(sets.first.begin(), sets.first.end());
    c.scan = st.scan;
    c.values = base;
    for (int m : sets.second) c.values.push_back({"tile", static_cast<double>(m)});
    c.issued_time_ns = wall_ns();
    NodeJobRecord n;
    n.node_id = node_id;
    n.tips = c.target_tips;
    n.sends = 1;
    rec.nodes.push_back(n);
    commands.push_back(c);
  }
  st.assembler->reopen(missing, job_id);
  scan_of_job_[job_id] = scan_job;
  jobs_[job_id] = rec;
  dispatch(job_id, commands, lock);
  return job_id;
}

}  // namespace stmarray::dds
