// Orchestrator: the receive loop on its own thread: node discovery and loss, job statuses,
// scan lines into the tile assemblers, telemetry, and resending unanswered commands. Job
// submission and queries are in orchestrator.cpp, collected results in orchestrator_results.cpp.
#include "core/dds/orchestrator.hpp"

#include <dds/dds.h>

#include <algorithm>
#include <cmath>
#include <iterator>
#include <set>
#include <stdexcept>

#include "core/dds/node.hpp"
#include "core/dds/node_job.hpp"
#include "core/dds/orchestrator_detail.hpp"

namespace stmarray::dds {

using namespace detail;

void Orchestrator::loop() {
  const dds_entity_t ws = dds_create_waitset(domain_->participant());
  std::vector<dds_entity_t> conditions;
  for (EntityHandle r : {endpoints_->node_reader.handle(), endpoints_->status_reader.handle(),
                         endpoints_->line_reader.handle(), endpoints_->telemetry_reader.handle()}) {
    const dds_entity_t c = dds_create_readcondition(r, DDS_ANY_STATE);
    if (ws > 0 && c > 0) dds_waitset_attach(ws, c, c);
    conditions.push_back(c);
  }
  while (!stop_.load()) {
    if (ws > 0) {
      dds_waitset_wait(ws, nullptr, 0, DDS_MSECS(20));
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    try {
      // NodeInfo last: whatever a node sent before it left (its goodbye status, its last lines
      // and telemetry) is recorded before anyone is told it left.
      take_status();
      take_lines();
      take_telemetry();
      take_node_info();
      resend_unanswered();
      {
        std::lock_guard<std::mutex> lock(mutex_);
        release_held_finals(true);
        changed_.notify_all();
      }
    } catch (const std::exception& e) {
      std::fprintf(stderr, "orchestrator: %s\n", e.what());
    }
  }
  for (dds_entity_t c : conditions)
    if (c > 0) dds_delete(c);
  if (ws > 0) dds_delete(ws);
}

void Orchestrator::fail_jobs_of(const std::string& node_id, const std::string& reason) {
  for (auto& [id, job] : jobs_)
    for (auto& n : job.nodes)
      if (n.node_id == node_id && !n.finished()) {
        n.phase = JobPhase::failed;
        n.reason = reason;
      }
}

namespace {

// "pid 123 started 456 on host-a": who announced, for a conflict's reason.
std::string announcer_name(const NodeInfoMsg& info) {
  std::string v = info.software_version;
  const auto p = v.find(" pid ");
  if (p != std::string::npos) v = v.substr(p + 1);
  return v + " on " + (info.hostname.empty() ? std::string("?") : info.hostname);
}

}  // namespace

std::string Orchestrator::conflict_reason(const std::string& id, const NodeRecord& r) const {
  std::string who;
  for (const auto& [pub, info] : r.announcers) who += (who.empty() ? "" : "; ") + announcer_name(info);
  return "node_id '" + id + "' is announced by " + std::to_string(r.announcers.size()) +
         " nodes at once (" + who +
         "): commands go out by node id, so every one of them would take every job. Give each "
         "node its own --node-id. A node killed and restarted at once shows here until DDS drops "
         "its old incarnation (the participant lease: Cyclone's default is 10 s)";
}

// A node whose last announcer went: left if it said goodbye, else lost; its jobs fail.
void Orchestrator::mark_gone(const std::string& id, NodeRecord& r, double t) {
  // Cyclone reports a writer lost through its lease as disposed too (auto-dispose on
  // unregister), so a clean stop is told apart by the node's goodbye status.
  if (r.said_goodbye) {
    r.state = NodeState::left;
    r.reason = "node " + id + " left (clean shutdown, tips withdrawn)";
  } else {
    r.state = NodeState::lost;
    r.reason = "node " + id + " lost: no sign of life within its liveliness lease (" +
               num(options_.qos.liveliness_lease_s) + " s)";
  }
  r.changed_at_s = t;
  fail_jobs_of(id, r.reason);
}

// Forgets announcers whose writers are no longer matched. A conflict with one announcer left
// ends, and that node is the id's new incarnation (the id's jobs failed when the conflict
// began); a node with none left is gone. The instance's dispose usually tells first, but not
// always: once one of two announcers disposed the instance, the other's end changes nothing
// in it.
void Orchestrator::settle_announcers(const std::string& id, NodeRecord& r,
                                     const std::vector<std::uint64_t>& matched, double t) {
  const bool had = !r.announcers.empty();
  for (auto a = r.announcers.begin(); a != r.announcers.end();)
    a = std::find(matched.begin(), matched.end(), a->first) == matched.end() ? r.announcers.erase(a)
                                                                            : std::next(a);
  if (r.state == NodeState::alive) {
    if (had && r.announcers.empty()) mark_gone(id, r, t);
    return;
  }
  if (r.state != NodeState::conflict) return;
  if (r.announcers.size() > 1) {
    r.reason = conflict_reason(id, r);
  } else if (r.announcers.empty()) {
    mark_gone(id, r, t);
  } else {
    r.info = r.announcers.begin()->second;
    r.state = NodeState::alive;
    r.reason.clear();
    ++r.incarnations;
    r.engine_sample = 0;
    r.said_goodbye = false;
    r.changed_at_s = t;
  }
}

void Orchestrator::take_node_info() {
  auto& samples = endpoints_->node_samples;
  samples.clear();
  endpoints_->node_reader.take_samples(samples);
  // Asked after the take: a writer whose sample was taken had been matched before it, so it is
  // listed unless it is gone already.
  const std::vector<std::uint64_t> matched = endpoints_->node_reader.matched_publication_handles();
  std::lock_guard<std::mutex> lock(mutex_);
  const double t = now_s();
  for (const auto& s : samples) {
    const std::string& id = s.data.node_id;
    auto it = nodes_.find(id);
    if (s.valid_data) {
      if (it == nodes_.end()) {
        NodeRecord r;
        r.info = s.data;
        r.changed_at_s = t;
        r.announcers[s.publication] = s.data;
        nodes_.emplace(id, std::move(r));
        continue;
      }
      NodeRecord& r = it->second;
      r.announcers[s.publication] = s.data;
      settle_announcers(id, r, matched, t);
      if (r.announcers.size() > 1) {
        if (r.state == NodeState::alive) fail_jobs_of(id, conflict_reason(id, r));
        if (r.state != NodeState::conflict) {
          r.state = NodeState::conflict;
          r.changed_at_s = t;
        }
        r.reason = conflict_reason(id, r);
        continue;
      }
      const bool new_incarnation = r.info.software_version != s.data.software_version;
      if (new_incarnation) {
        if (r.state == NodeState::alive)
          fail_jobs_of(id, "node " + id + " restarted (a new incarnation replaced it)");
        ++r.incarnations;
        r.engine_sample = 0;
        r.said_goodbye = false;
      }
      if (new_incarnation || r.state != NodeState::alive) {
        r.state = NodeState::alive;
        r.reason.clear();
        r.changed_at_s = t;
      }
      r.info = s.data;
      continue;
    }
    if (it == nodes_.end() || s.instance_state == InstanceState::alive) continue;
    NodeRecord& r = it->second;
    if (r.state != NodeState::alive && r.state != NodeState::conflict) continue;
    // The end of a writer that no longer speaks for the id (an old incarnation's late
    // unregister) says nothing about the node that does.
    if (s.publication != 0 && !r.announcers.empty() && r.announcers.count(s.publication) == 0)
      continue;
    if (r.state == NodeState::conflict) {
      r.announcers.erase(s.publication);  // one of them went; whoever is left decides
      settle_announcers(id, r, matched, t);
      continue;
    }
    r.announcers.erase(s.publication);
    mark_gone(id, r, t);
  }
  // Writers no longer matched end conflicts and nodes without a sample.
  for (auto& [id, r] : nodes_) settle_announcers(id, r, matched, t);
  if (!samples.empty()) {
    ++version_;
    changed_.notify_all();
  }
}

void Orchestrator::take_status() {
  auto& v = endpoints_->statuses;
  v.clear();
  if (endpoints_->status_reader.take_all(v) == 0) return;
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& s : v) {
    statuses_[{s.job_id, s.node_id}] = s;
    auto nit = nodes_.find(s.node_id);
    if (nit != nodes_.end() && s.job_id == kShutdownJobId && s.state == JobState::done)
      nit->second.said_goodbye = true;
    if (nit != nodes_.end() && nit->second.info.sample_rate_hz > 0.0)
      nit->second.engine_sample = std::llround(s.engine_time_s * nit->second.info.sample_rate_hz);
    auto jit = jobs_.find(s.job_id);
    if (jit == jobs_.end()) continue;
    for (auto& n : jit->second.nodes) {
      if (n.node_id != s.node_id || n.finished()) continue;
      const bool final = s.state == JobState::done || s.state == JobState::failed;
      if (jit->second.kind == JobKind::scan && final && n.lines_received < s.items_done) {
        n.holding_final = true;
        n.held_final = s;
        n.held_since_s = now_s();
        continue;
      }
      apply_status(n, s);
    }
  }
  ++version_;
  changed_.notify_all();
}

void Orchestrator::apply_status(NodeJobRecord& n, const JobStatusMsg& s) {
  const JobPhase p = phase_of(s.state);
  if (phase_rank(p) < phase_rank(n.phase)) return;  // never step back
  n.phase = p;
  n.status = s;
  n.reason = s.reason;
}

void Orchestrator::release_held_finals(bool force_old) {
  const double t = now_s();
  for (auto& [id, job] : jobs_)
    for (auto& n : job.nodes) {
      if (!n.holding_final || n.finished()) continue;
      // Lines are reliable, so the count always catches up; the age limit only guards against
      // a node that miscounted.
      if (n.lines_received >= n.held_final.items_done || (force_old && t - n.held_since_s > 5.0)) {
        n.holding_final = false;
        apply_status(n, n.held_final);
        ++version_;
      }
    }
}

void Orchestrator::take_lines() {
  auto& v = endpoints_->lines;
  v.clear();
  if (endpoints_->line_reader.take_all(v) == 0) return;
  std::lock_guard<std::mutex> lock(mutex_);
  for (const auto& line : v) {
    auto sj = scan_of_job_.find(line.job_id);
    if (sj == scan_of_job_.end()) {
      ++unexpected_lines_;
      continue;
    }
    auto jit = jobs_.find(line.job_id);
    if (jit != jobs_.end()) {
      for (auto& n : jit->second.nodes) {
        const auto& tips = n.tips.empty() ? nodes_[n.node_id].info.tip_ids : n.tips;
        if (std::find(tips.begin(), tips.end(), line.tip_id) != tips.end()) ++n.lines_received;
      }
    }
    auto st = scans_.find(sj->second);
    if (st == scans_.end() || !st->second.assembler) {
      ++unexpected_lines_;
      continue;
    }
    st->second.assembler->add(line);
  }
  release_held_finals(false);
  ++version_;
  changed_.notify_all();
}

void Orchestrator::take_telemetry() {
  auto& v = endpoints_->telemetry;
  v.clear();
  if (endpoints_->telemetry_reader.take_samples(v) == 0) return;
  const std::int64_t now = wall_ns();
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto& s : v) {
    if (!s.valid_data) continue;
    TelemetryStats& st = telemetry_stats_[s.data.node_id];
    auto prev = telemetry_.find(s.data.node_id);
    if (prev != telemetry_.end() && s.data.sequence_number > prev->second.sequence_number + 1)
      st.sequence_gaps += s.data.sequence_number - prev->second.sequence_number - 1;
    ++st.received;
    const double lat = 1e-9 * static_cast<double>(now - s.source_time_ns);
    st.latency_sum_s += lat;
    st.latency_max_s = std::max(st.latency_max_s, lat);
    telemetry_[s.data.node_id] = std::move(s.data);
  }
}

void Orchestrator::resend_unanswered() {
  std::vector<JobCommandMsg> again;
  {
    std::lock_guard<std::mutex> lock(mutex_);
    const double t = now_s();
    for (auto& [id, job] : jobs_) {
      for (auto& n : job.nodes) {
        if (n.phase != JobPhase::sent && !(t < job.resend_until_s)) continue;
        const std::string key = command_key(id, n.node_id);
        if (t - last_send_s_[key] < options_.resend_s) continue;
        auto c = commands_.find(key);
        if (c == commands_.end()) continue;
        again.push_back(c->second);
        last_send_s_[key] = t;
        ++n.sends;
      }
    }
  }
  for (const auto& c : again) send(c);
}

}  // namespace stmarray::dds
