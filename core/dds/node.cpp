#include "core/dds/node.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "core/dds/dds_util.hpp"
#include "core/dds/node_detail.hpp"
#include "core/engine/version.hpp"
#include "core/scan/scan_runner.hpp"

namespace stmarray::dds {
using detail::num;
using detail::wall_ns;
namespace {

std::string host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

}  // namespace

void NodeConfig::validate() const {
  if (node_id.empty()) throw std::invalid_argument("NodeConfig.node_id must not be empty");
  chip.validate_range(first_tip, resolved_n_tips());
  loopback.validate();
  qos.validate();
  if (!(telemetry_rate_hz > 0.0 && telemetry_rate_hz <= 1000.0))
    throw std::invalid_argument("NodeConfig.telemetry_rate_hz = " + num(telemetry_rate_hz) +
                                " must be in (0, 1000]");
  if (!(poll_s > 0.0 && poll_s <= 1.0))
    throw std::invalid_argument("NodeConfig.poll_s = " + num(poll_s) + " must be in (0, 1] s");
}

// --- construction ------------------------------------------------------------------------------

Node::Node(const NodeConfig& config) : config_(config) {
  config_.validate();
  const int count = config_.resolved_n_tips();
  chip_ = std::make_unique<SimulatedChip>(config_.chip, config_.first_tip, count);
  limits_.node_id = config_.node_id;
  limits_.first_tip = config_.first_tip;
  limits_.n_tips = count;
  limits_.sample_rate_hz = config_.chip.sample_rate_hz;
  limits_.field_nm = config_.chip.field_nm;

  const auto& geo = chip_->geometry();
  const auto& topo = chip_->bank().topology();
  info_.node_id = config_.node_id;
  info_.hostname = host_name();
  info_.pitch_nm = geo.pitch_nm();
  info_.grid_rows = static_cast<std::uint32_t>(geo.rows());
  info_.grid_cols = static_cast<std::uint32_t>(geo.cols());
  info_.actuator_kind =
      config_.chip.actuator == ChipActuator::mems ? ActuatorKind::mems : ActuatorKind::piezotube;
  info_.channel_topology = config_.chip.channels == ChipChannels::shared
                               ? ChannelTopologyKind::shared
                               : ChannelTopologyKind::dedicated;
  info_.n_channels = static_cast<std::uint32_t>(topo.n_channels());
  for (int k = 0; k < count; ++k) {
    const int g = config_.first_tip + k;
    info_.tip_ids.push_back(g);
    const Eigen::Vector2d p = geo.tip_position_nm(g);
    info_.tip_positions.push_back({p.x(), p.y()});
    info_.channel_of_tip.push_back(topo.channel_of_tip()[static_cast<std::size_t>(k)]);
  }
  info_.sample_rate_hz = config_.chip.sample_rate_hz;
  // The incarnation rides in the version string (the wire type is fixed): a node restarted under
  // the same node_id is told apart from the one it replaces.
  info_.software_version = std::string("stmarray ") + stmarray::version() + " pid " +
                           std::to_string(getpid()) + " started " + std::to_string(wall_ns());

  domain_ = config_.config_xml.empty()
                ? std::make_unique<Domain>(config_.loopback)
                : std::make_unique<Domain>(config_.loopback.domain_id, config_.config_xml);
  endpoints_ = std::make_unique<Endpoints>(*domain_, config_.qos);
  telemetry_ = std::make_unique<TelemetryPublisher>(*this, config_.telemetry_rate_hz,
                                                    config_.chip.sample_rate_hz);
  announced_at_ = std::chrono::steady_clock::now();  // before: a freeze after it is a gap
  if (endpoints_->node_writer.write(info_) != WriteStatus::ok)
    throw std::runtime_error("node " + config_.node_id + ": could not publish NodeInfo");
}

Node::~Node() {
  try {
    stop();
  } catch (...) {
    // Destructors must not throw; the process is going away anyway.
  }
}

void Node::start() {
  if (started_) return;
  started_ = true;
  command_thread_ = std::thread([this] { command_loop(); });
  engine_thread_ = std::thread([this] { engine_loop(); });
}

void Node::request_stop() noexcept {
  stop_.store(true);
  cancel_.store(true);
}

NodeCounters Node::counters() const {
  std::lock_guard<std::mutex> lock(counters_mutex_);
  return counters_;
}

void Node::inspect(const std::function<void(const SimulatedChip&)>& f) const {
  std::lock_guard<std::mutex> lock(engine_mutex_);
  f(*chip_);
}

std::string Node::cancel_reason() const {
  std::lock_guard<std::mutex> lock(queue_mutex_);
  return cancel_reason_.empty() ? std::string("cancelled: node shutting down") : cancel_reason_;
}

// --- status and lines --------------------------------------------------------------------------

void Node::publish_status(JobStatusMsg& s, JobState state, const std::string& reason) {
  // A job's end on the engine thread: first the telemetry of the state it leaves, so whoever
  // acts on the status sees that state (telemetry is otherwise rate-limited).
  if ((state == JobState::done || state == JobState::failed) &&
      std::this_thread::get_id() == engine_thread_id_.load() && chip_->engine().sample() > 0)
    telemetry_->flush(chip_->engine());
  s.state = state;
  s.reason = reason;
  s.update_time_ns = wall_ns();
  s.engine_time_s = static_cast<double>(engine_sample_.load()) / config_.chip.sample_rate_hz;
  s.progress = std::clamp(s.progress, 0.0, 1.0);
  std::lock_guard<std::mutex> lock(status_mutex_);
  statuses_[s.job_id] = s;
  // Reliable: a timeout means the orchestrator's cache stayed full for max_blocking_time_s;
  // retry a few times, the latest status is also re-sent on a duplicate command.
  for (int attempt = 0; attempt < 5; ++attempt)
    if (endpoints_->status_writer.write(s) == WriteStatus::ok) break;
}

void Node::publish_line(const scan::ScanLineRecord& r, std::uint32_t channels) {
  ScanLineMsg& m = endpoints_->line;
  m.job_id = r.job_id;
  m.tip_id = r.tip_id;
  m.line = r.line;
  m.direction =
      r.direction == scan::Direction::forward ? ScanDirection::forward : ScanDirection::backward;
  m.tile = r.tile;
  m.pixels = r.pixels;
  m.x_start_nm = r.x_start_nm;
  m.y_start_nm = r.y_start_nm;
  m.start_time_s = r.start_time_s;
  const bool all = channels == 0;
  auto copy = [&](std::vector<float>& dst, const std::vector<float>& src, std::uint32_t bit) {
    if (all || (channels & bit)) {
      dst.assign(src.begin(), src.end());
    } else {
      dst.clear();
    }
  };
  copy(m.topography_nm, r.topography_nm, kScanTopography);
  copy(m.current_A, r.current_A, kScanCurrent);
  copy(m.didz_raw_A, r.didz_raw_A, kScanDidzRaw);
  copy(m.didz_A_per_m, r.didz_A_per_m, kScanDidz);
  copy(m.barrier_eV, r.barrier_eV, kScanBarrier);
  std::uint64_t timeouts = 0;
  // Zero loss: a full reader cache blocks the writer; keep trying (unless shutting down).
  while (endpoints_->line_writer.write(m) == WriteStatus::timeout && !stop_.load()) ++timeouts;
  std::lock_guard<std::mutex> lock(counters_mutex_);
  ++counters_.lines_published;
  counters_.line_write_timeouts += timeouts;
}

// --- command thread ----------------------------------------------------------------------------

void Node::command_loop() {
  std::vector<JobCommandMsg> commands;
  using clock = std::chrono::steady_clock;
  // The first gap counts from the announcement: a node frozen between it and this loop's first
  // turn (a thread not yet scheduled on a loaded host) had stayed lost.
  auto last = announced_at_;
  while (!stop_.load()) {
    // A node frozen past its liveliness lease (SIGSTOP, a VM pause, an overloaded host) is
    // reported lost, and regaining liveliness brings no sample: it stayed lost after it ran on.
    // A gap that long between two turns of this loop announces the node again; a write that
    // fails is tried again on the next turn.
    const auto now = clock::now();
    const bool gap =
        std::chrono::duration<double>(now - last).count() > config_.qos.liveliness_lease_s;
    if (!gap || endpoints_->node_writer.write(info_) == WriteStatus::ok) last = now;
    if (!endpoints_->command_reader.wait_for_data(config_.poll_s)) continue;
    commands.clear();
    endpoints_->command_reader.take_all(commands);
    for (auto& c : commands) {
      if (!c.target_node_id.empty() && c.target_node_id != config_.node_id) continue;
      if (c.target_node_id.empty() && !c.target_tips.empty()) {
        // Broadcast: take the tips this node hosts, ignore the command if it hosts none.
        std::vector<std::int32_t> mine;
        for (auto g : c.target_tips)
          if (g >= limits_.first_tip && g < limits_.first_tip + limits_.n_tips) mine.push_back(g);
        if (mine.empty()) continue;
        c.target_tips = std::move(mine);
      }
      handle_command(c);
    }
  }
}

void Node::handle_command(const JobCommandMsg& command) {
  {
    std::lock_guard<std::mutex> lock(counters_mutex_);
    ++counters_.commands_seen;
  }
  {
    std::lock_guard<std::mutex> lock(status_mutex_);
    auto it = statuses_.find(command.job_id);
    if (it != statuses_.end() && !command.job_id.empty()) {
      // A duplicate: answer with what we know, do not run it again.
      for (int attempt = 0; attempt < 5; ++attempt)
        if (endpoints_->status_writer.write(it->second) == WriteStatus::ok) break;
      return;
    }
  }
  JobStatusMsg status;
  status.job_id = command.job_id.empty() ? std::string("(empty job_id)") : command.job_id;
  status.node_id = config_.node_id;
  status.accepted_time_ns = wall_ns();
  NodeJob job;
  try {
    job = parse_node_job(command, limits_);
  } catch (const JobRejected& e) {
    {
      // Counted before the answer goes out: whoever has the answer sees the count.
      std::lock_guard<std::mutex> lock(counters_mutex_);
      ++counters_.jobs_rejected;
    }
    publish_status(status, JobState::rejected, e.what());
    return;
  }
  if (job.kind == JobKind::scan) {
    const auto& p = std::get<ScanJob>(job.params);
    const std::size_t tiles =
        p.tiles.empty() ? static_cast<std::size_t>(p.spec.n_tiles()) : p.tiles.size();
    status.items_total = static_cast<std::uint32_t>(
        job.tips.size() * tiles * static_cast<std::size_t>(p.spec.lines_per_tile()) * 2);
  }
  {
    std::lock_guard<std::mutex> lock(counters_mutex_);
    ++counters_.jobs_accepted;
  }
  publish_status(status, JobState::accepted);
  std::deque<Queued> dropped;
  {
    std::lock_guard<std::mutex> lock(queue_mutex_);
    if (job.kind == JobKind::withdraw) {
      // Withdraw jumps the queue: cancel what runs, fail what waits.
      dropped.swap(queue_);
      if (!running_job_.empty()) {
        cancel_reason_ = "cancelled by withdraw job " + job.job_id;
        cancel_.store(true);
      }
      queue_.push_front({std::move(job), status});
    } else {
      queue_.push_back({std::move(job), status});
    }
  }
  for (auto& q : dropped) {
    q.status.progress = 0.0;
    {
      std::lock_guard<std::mutex> lock(counters_mutex_);
      ++counters_.jobs_failed;
    }
    publish_status(q.status, JobState::failed, "cancelled by withdraw job " + command.job_id);
  }
  queue_cv_.notify_one();
}

// --- engine thread -----------------------------------------------------------------------------

void Node::engine_loop() {
  engine_thread_id_.store(std::this_thread::get_id());
  const auto poll = std::chrono::duration<double>(config_.poll_s);
  for (;;) {
    Queued q;
    {
      std::unique_lock<std::mutex> lock(queue_mutex_);
      queue_cv_.wait_for(lock, poll, [&] { return stop_.load() || !queue_.empty(); });
      if (stop_.load()) return;
      if (queue_.empty()) continue;
      q = std::move(queue_.front());
      queue_.pop_front();
      running_job_ = q.job.job_id;
      cancel_reason_.clear();
      cancel_.store(false);
      if (stop_.load()) cancel_.store(true);  // a stop that raced with the pop still cancels
    }
    {
      std::lock_guard<std::mutex> lock(engine_mutex_);
      try {
        execute(q.job, q.status);
      } catch (const std::exception& e) {
        publish_status(q.status, JobState::failed, std::string("node error: ") + e.what());
      }
      engine_sample_.store(chip_->engine().sample());
    }
    {
      std::lock_guard<std::mutex> lock(counters_mutex_);
      if (q.status.state == JobState::done) ++counters_.jobs_done;
      if (q.status.state == JobState::failed) ++counters_.jobs_failed;
    }
    std::lock_guard<std::mutex> lock(queue_mutex_);
    running_job_.clear();
  }
}

void Node::stop() {
  if (stopped_) return;
  stopped_ = true;
  request_stop();
  queue_cv_.notify_all();
  if (command_thread_.joinable()) command_thread_.join();
  if (engine_thread_.joinable()) engine_thread_.join();
  finish_shutdown();
}

void Node::finish_shutdown() {
  std::deque<Queued> left;
  {
    std::lock_guard<std::mutex> lock(queue_mutex_);
    left.swap(queue_);
  }
  for (auto& q : left) publish_status(q.status, JobState::failed, "cancelled: node shutting down");
  // Withdraw every tip and let the actuators retract before leaving.
  auto& eng = chip_->engine();
  {
    std::lock_guard<std::mutex> lock(engine_mutex_);
    for (Eigen::Index k = 0; k < eng.n_tips(); ++k) eng.withdraw(k);
    engine::RunControl ctl;
    ctl.decimation =
        std::max<std::int64_t>(1, std::llround(eng.sample_rate_hz() * kProcedureBlockSeconds));
    ctl.observer = telemetry_.get();
    eng.run_seconds(0.005, ctl);
    engine_sample_.store(eng.sample());
    telemetry_->flush(eng);  // the last telemetry shows every tip withdrawn
  }
  JobStatusMsg bye;
  bye.job_id = kShutdownJobId;
  bye.node_id = config_.node_id;
  bye.accepted_time_ns = wall_ns();
  bye.progress = 1.0;
  bye.items_total = bye.items_done = static_cast<std::uint32_t>(eng.n_tips());
  publish_status(bye, JobState::done, "node shutting down: every tip withdrawn");
  (void)endpoints_->status_writer.wait_for_acks(1.0);
  (void)endpoints_->line_writer.wait_for_acks(1.0);
  endpoints_->node_writer.dispose(info_);
  (void)endpoints_->node_writer.wait_for_acks(1.0);
  // Gone from the readers' matched writers at once: when another node announced the same id
  // and disposed the instance first, this dispose changes nothing they could see.
  endpoints_->node_writer.close();
}

}  // namespace stmarray::dds
