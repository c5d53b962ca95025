#include "core/dds/node.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <stdexcept>

#include "core/dds/tile_subset_scan.hpp"
#include "core/engine/version.hpp"
#include "core/scan/scan_runner.hpp"

namespace stmarray::dds {
namespace {

std::int64_t wall_ns() {
  using namespace std::chrono;
  return duration_cast<nanoseconds>(system_clock::now().time_since_epoch()).count();
}

std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

std::string host_name() {
  char buf[256] = {};
  if (gethostname(buf, sizeof buf - 1) != 0) return "unknown";
  return buf;
}

bool engaged(loop::ZMode m) {
  return m == loop::ZMode::constant_current || m == loop::ZMode::constant_didz;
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

// --- endpoints ---------------------------------------------------------------------------------

struct Node::Endpoints {
  explicit Endpoints(const Domain& d, const QosOptions& q)
      : node_topic(d, q),
        command_topic(d, q),
        status_topic(d, q),
        line_topic(d, q),
        telemetry_topic(d, q),
        node_writer(node_topic),
        command_reader(command_topic),
        status_writer(status_topic),
        line_writer(line_topic),
        telemetry_writer(telemetry_topic) {}
  Topic<NodeInfoMsg> node_topic;
  Topic<JobCommandMsg> command_topic;
  Topic<JobStatusMsg> status_topic;
  Topic<ScanLineMsg> line_topic;
  Topic<TelemetryMsg> telemetry_topic;
  Writer<NodeInfoMsg> node_writer;
  Reader<JobCommandMsg> command_reader;
  Writer<JobStatusMsg> status_writer;
  Writer<ScanLineMsg> line_writer;
  Writer<TelemetryMsg> telemetry_writer;
  ScanLineMsg line;  // reused for every line (steady state allocates nothing)
};

// --- telemetry ---------------------------------------------------------------------------------

class Node::TelemetryPublisher final : public engine::Observer {
 public:
  TelemetryPublisher(Node& node, double rate_hz, double fs)
      : node_(node),
        interval_samples_(std::max<std::int64_t>(1, std::llround(fs / rate_hz))),
        min_wall_(std::chrono::duration_cast<std::chrono::steady_clock::duration>(
            std::chrono::duration<double>(1.0 / rate_hz))) {
    msg_.node_id = node.config_.node_id;
  }

  void on_block(const engine::ArrayEngine& e, std::int64_t sample) override {
    node_.engine_sample_.store(sample, std::memory_order_relaxed);
    if (sample - last_sample_ < interval_samples_) return;
    const auto now = std::chrono::steady_clock::now();
    if (now - last_wall_ < min_wall_) return;
    publish(e, sample, now);
  }

  // After a job: the state it left (the block means of its last block), whatever the rate.
  void flush(const engine::ArrayEngine& e) {
    if (e.sample() == last_sample_) return;
    publish(e, e.sample(), std::chrono::steady_clock::now());
  }

 private:
  void publish(const engine::ArrayEngine& e, std::int64_t sample,
               std::chrono::steady_clock::time_point now) {
    last_sample_ = sample;
    last_wall_ = now;
    const Eigen::Index n = e.n_tips();
    msg_.sequence_number = sequence_++;
    msg_.time_s = e.time_s();
    msg_.z_nm.resize(static_cast<std::size_t>(n));
    msg_.current_A.resize(static_cast<std::size_t>(n));
    msg_.didz_raw_A.resize(static_cast<std::size_t>(n));
    msg_.error.resize(static_cast<std::size_t>(n));
    msg_.mode.resize(static_cast<std::size_t>(n));
    msg_.status.resize(static_cast<std::size_t>(n));
    for (Eigen::Index k = 0; k < n; ++k) {
      const auto i = static_cast<std::size_t>(k);
      msg_.z_nm[i] = static_cast<float>(e.topography_nm(k, e.block_u_V()[k]));
      msg_.current_A[i] = static_cast<float>(e.block_current_A()[k]);
      msg_.didz_raw_A[i] = static_cast<float>(e.block_didz_raw_A()[k]);
      msg_.error[i] = static_cast<float>(e.block_error()[k]);
      msg_.mode[i] = e.loops().modes()[k];
      msg_.status[i] = e.loops().statuses()[k];
    }
    (void)node_.endpoints_->telemetry_writer.write(msg_);  // best effort: never blocks
    std::lock_guard<std::mutex> lock(node_.counters_mutex_);
    ++node_.counters_.telemetry_published;
  }

  Node& node_;
  std::int64_t interval_samples_;
  std::chrono::steady_clock::duration min_wall_;
  std::int64_t last_sample_ = std::numeric_limits<std::int64_t>::min() / 2;
  std::chrono::steady_clock::time_point last_wall_{};
  std::uint64_t sequence_ = 0;
  TelemetryMsg msg_;
};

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
  while (!stop_.load()) {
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
    publish_status(status, JobState::rejected, e.what());
    std::lock_guard<std::mutex> lock(counters_mutex_);
    ++counters_.jobs_rejected;
    return;
  }
  if (job.kind == JobKind::scan) {
    const auto& p = std::get<ScanJob>(job.params);
    const std::size_t tiles =
        p.tiles.empty() ? static_cast<std::size_t>(p.spec.n_tiles()) : p.tiles.size();
    status.items_total = static_cast<std::uint32_t>(
        job.tips.size() * tiles * static_cast<std::size_t>(p.spec.lines_per_tile()) * 2);
  }
  publish_status(status, JobState::accepted);
  {
    std::lock_guard<std::mutex> lock(counters_mutex_);
    ++counters_.jobs_accepted;
  }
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
    publish_status(q.status, JobState::failed, "cancelled by withdraw job " + command.job_id);
    std::lock_guard<std::mutex> lock(counters_mutex_);
    ++counters_.jobs_failed;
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

void Node::execute(const NodeJob& job, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  status.progress = 0.0;
  publish_status(status, JobState::running);
  switch (job.kind) {
    case JobKind::approach:
      run_approach(job, std::get<ApproachJob>(job.params), status);
      return;
    case JobKind::switch_over:
      run_switch_over(job, std::get<SwitchOverJob>(job.params), status);
      return;
    case JobKind::scan:
      run_scan(job, std::get<ScanJob>(job.params), status);
      return;
    case JobKind::set_parameters:
      run_set_parameters(job, std::get<SetParametersJob>(job.params), status);
      return;
    case JobKind::withdraw: {
      for (int k : job.tips) eng.withdraw(k);
      engine::RunControl ctl;
      ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
      ctl.observer = telemetry_.get();
      eng.run_seconds(std::get<WithdrawJob>(job.params).retract_s, ctl);
      status.progress = 1.0;
      publish_status(status, JobState::done);
      return;
    }
    case JobKind::run: {
      const auto& p = std::get<RunJob>(job.params);
      std::int64_t samples = 0;
      if (p.until_sample >= 0) {
        if (p.until_sample < eng.sample()) {
          publish_status(status, JobState::failed,
                         "run: the engine is already at sample " + std::to_string(eng.sample()) +
                             ", past until_sample " + std::to_string(p.until_sample));
          return;
        }
        samples = p.until_sample - eng.sample();
      } else {
        samples = std::llround(p.duration_s * fs);
      }
      engine::RunControl ctl;
      ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
      ctl.observer = telemetry_.get();
      ctl.cancel = &cancel_;
      ctl.progress = [&](double f) {
        status.progress = f;
        publish_status(status, JobState::progress);
      };
      const auto rr = eng.run(samples, ctl);
      engine_sample_.store(eng.sample());
      if (rr.cancelled) {
        publish_status(status, JobState::failed, cancel_reason());
      } else {
        status.progress = 1.0;
        publish_status(status, JobState::done);
      }
      return;
    }
    case JobKind::litho:
      break;
  }
  publish_status(status, JobState::failed,
                 std::string("job kind ") + to_string(job.kind) + " cannot run on this node");
}

void Node::run_approach(const NodeJob& job, const ApproachJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  const double bias = p.bias_V != 0.0 ? p.bias_V : config_.chip.bias_V;
  // Ranges were checked by parse_node_job; the engine fills in its own speed and coarse step.
  // Should it still refuse a tip, the tips already started are withdrawn again.
  std::vector<int> started;
  for (int k : job.tips) {
    loop::ApproachParams a;
    a.setpoint_A = p.setpoint_A;
    if (p.speed_nm_per_s > 0.0) a.speed_V_per_s = p.speed_nm_per_s / eng.z_gain_nm_per_V(k);
    a.detect_fraction = p.detect_fraction;
    a.coarse_step_nm = p.coarse_step_nm;
    a.max_coarse_steps = p.max_coarse_steps;
    try {
      eng.begin_approach(k, p.setpoint_A, bias, a);
      started.push_back(k);
    } catch (const std::invalid_argument& e) {
      for (int j : started) eng.withdraw(j);
      publish_status(status, JobState::failed,
                     "approach: tip " + std::to_string(limits_.first_tip + k) + ": " + e.what());
      return;
    }
  }

  status.items_total = static_cast<std::uint32_t>(job.tips.size());
  engine::RunControl ctl;
  ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
  ctl.observer = telemetry_.get();
  ctl.cancel = &cancel_;
  ctl.until_idle = p.duration_s == 0.0;
  auto count_done = [&] {
    std::uint32_t n = 0;
    for (int k : job.tips) n += eng.loops().busy(k) ? 0 : 1;
    return n;
  };
  ctl.progress = [&](double) {
    status.items_done = count_done();
    status.progress = status.items_total ? double(status.items_done) / status.items_total : 1.0;
    publish_status(status, JobState::progress);
  };
  const double seconds = p.duration_s > 0.0 ? p.duration_s : p.timeout_s;
  const auto rr = eng.run(std::llround(seconds * fs), ctl);
  engine_sample_.store(eng.sample());
  status.items_done = count_done();
  if (rr.cancelled) {
    status.progress = status.items_total ? double(status.items_done) / status.items_total : 1.0;
    publish_status(status, JobState::failed, cancel_reason());
    return;
  }
  std::string bad;
  std::uint32_t failed = 0;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (engaged(m)) continue;
    ++failed;
    bad += (bad.empty() ? "" : "; ") + std::string("tip ") + std::to_string(limits_.first_tip + k) +
           " " + loop::to_string(m) + "/" + loop::to_string(eng.loops().status(k));
  }
  status.tips_failed = failed;
  status.progress = 1.0;
  if (failed == 0) {
    publish_status(status, JobState::done);
  } else {
    publish_status(status, JobState::failed,
                   "approach: " + std::to_string(failed) + " of " +
                       std::to_string(job.tips.size()) + " tips did not engage after " +
                       num(static_cast<double>(rr.samples) / fs) + " s (" + bad + ")");
  }
}

void Node::run_switch_over(const NodeJob& job, const SwitchOverJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  std::vector<int> todo;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (m == loop::ZMode::constant_didz) continue;
    if (m != loop::ZMode::constant_current) {
      publish_status(status, JobState::failed,
                     "switch_over: tip " + std::to_string(limits_.first_tip + k) + " is " +
                         loop::to_string(m) +
                         ": switch-over needs constant current (approach first)");
      return;
    }
    todo.push_back(k);
  }
  loop::SwitchOverParams sp;
  sp.settle_s = p.settle_s;
  sp.average_s = p.average_s;
  try {
    sp.validate();
  } catch (const std::invalid_argument& e) {
    publish_status(status, JobState::failed, e.what());
    return;
  }
  for (int k : todo) eng.begin_switch_over(k, sp);
  status.items_total = static_cast<std::uint32_t>(job.tips.size());
  engine::RunControl ctl;
  ctl.decimation = std::max<std::int64_t>(1, std::llround(fs * kProcedureBlockSeconds));
  ctl.observer = telemetry_.get();
  ctl.cancel = &cancel_;
  ctl.until_idle = true;
  ctl.progress = [&](double f) {
    status.progress = std::min(1.0, f * p.timeout_s / std::max(1e-9, p.settle_s + p.average_s));
    publish_status(status, JobState::progress);
  };
  const auto rr = eng.run(std::llround(p.timeout_s * fs), ctl);
  engine_sample_.store(eng.sample());
  if (rr.cancelled) {
    publish_status(status, JobState::failed, cancel_reason());
    return;
  }
  std::uint32_t failed = 0;
  std::string bad;
  for (int k : job.tips) {
    const auto m = eng.loops().mode(k);
    if (m == loop::ZMode::constant_didz) continue;
    ++failed;
    bad += (bad.empty() ? "" : "; ") + std::string("tip ") + std::to_string(limits_.first_tip + k) +
           " " + loop::to_string(m) + "/" + loop::to_string(eng.loops().status(k));
  }
  status.items_done = status.items_total - failed;
  status.tips_failed = failed;
  status.progress = 1.0;
  if (failed == 0) {
    publish_status(status, JobState::done);
  } else {
    publish_status(
        status, JobState::failed,
        "switch_over: " + std::to_string(failed) + " tips not in constant di/dz (" + bad + ")");
  }
}

void Node::run_scan(const NodeJob& job, const ScanJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  // Lines are volatile: make sure a reader (the orchestrator) is matched before the first one.
  if (!endpoints_->line_writer.wait_for_subscriptions(1, 5.0)) {
    publish_status(status, JobState::failed, "scan: no ScanLine reader matched within 5 s");
    return;
  }
  const auto on_line = [&](const scan::ScanLineRecord& r) { publish_line(r, p.channels); };
  const bool full = p.tiles.empty() || static_cast<int>(p.tiles.size()) == p.spec.n_tiles();
  if (full) {
    scan::ScanRunOptions opt;
    opt.on_line = on_line;
    opt.on_status = [&](const scan::ScanStatus& s) {
      status.items_done = s.items_done;
      status.items_total = s.items_total;
      status.tips_failed = s.tips_failed;
      status.progress = s.progress;
      engine_sample_.store(eng.sample());
      switch (s.state) {
        case scan::JobState::progress:
          publish_status(status, JobState::progress);
          break;
        case scan::JobState::done:
          publish_status(status, JobState::done, s.reason);
          break;
        case scan::JobState::failed:
        case scan::JobState::rejected:
          publish_status(status, JobState::failed,
                         s.reason == "cancelled" ? cancel_reason() : "scan: " + s.reason);
          break;
        case scan::JobState::accepted:
        case scan::JobState::running:
          break;  // already said
      }
    };
    opt.cancel = &cancel_;
    opt.blocks_per_pixel = p.blocks_per_pixel;
    opt.truth = false;
    opt.truth_heights = false;
    opt.first_tip_id = limits_.first_tip;
    opt.observer = telemetry_.get();
    scan::ScanRunner runner(eng, chip_->geometry());
    try {
      runner.run(p.spec, opt);
    } catch (const std::invalid_argument&) {
      // Already reported through on_status (rejected -> failed with the reason).
    }
    return;
  }
  TileSubsetScanOptions opt;
  opt.on_line = on_line;
  opt.on_progress = [&](double f, std::uint32_t lines) {
    status.progress = f;
    status.items_done = lines;
    engine_sample_.store(eng.sample());
    publish_status(status, JobState::progress);
  };
  opt.cancel = &cancel_;
  opt.observer = telemetry_.get();
  opt.blocks_per_pixel = p.blocks_per_pixel;
  opt.first_tip_id = limits_.first_tip;
  const TileSubsetScanResult r = run_tile_subset(eng, chip_->geometry(), p.spec, p.tiles, opt);
  engine_sample_.store(eng.sample());
  status.items_done = r.lines;
  status.items_total = r.items_total;
  status.tips_failed = r.tips_failed;
  if (r.cancelled) {
    publish_status(status, JobState::failed, cancel_reason());
  } else if (r.tips_failed >= job.tips.size()) {
    publish_status(status, JobState::failed,
                   "scan: no target tip delivered a fully valid scan (" +
                       std::to_string(r.tips_failed) + " tips not tracking)");
  } else {
    status.progress = 1.0;
    publish_status(status, JobState::done,
                   r.tips_failed ? std::to_string(r.tips_failed) + " tips not tracking" : "");
  }
}

void Node::run_set_parameters(const NodeJob& job, const SetParametersJob& p, JobStatusMsg& status) {
  auto& eng = chip_->engine();
  const double fs = eng.sample_rate_hz();
  // Compute and check every tip's new settings first; apply only if all are valid.
  std::vector<loop::LoopGains> gains;
  std::vector<mux::LockInParams> lock_ins;
  for (int k : job.tips) {
    loop::LoopGains g = eng.loops().gains(k);
    mux::LockInParams li = eng.lock_ins().params(k);
    for (const auto& kv : p.values) {
      if (kv.key == "cc_ki_V_per_s") g.cc_ki_V_per_s = kv.value;
      if (kv.key == "didz_ki_V_per_s") g.didz_ki_V_per_s = kv.value;
      if (kv.key == "omega_c_rad_s") g.omega_c_rad_s = kv.value;
      if (kv.key == "modulation_frequency_hz") li.frequency_hz = kv.value;
    }
    try {
      g.validate();
      li.validate(fs);
    } catch (const std::invalid_argument& e) {
      publish_status(status, JobState::failed,
                     "set_parameters: tip " + std::to_string(limits_.first_tip + k) + ": " +
                         e.what() + " (nothing changed)");
      return;
    }
    gains.push_back(g);
    lock_ins.push_back(li);
  }
  for (std::size_t i = 0; i < job.tips.size(); ++i) {
    const int k = job.tips[i];
    bool gains_changed = false;
    for (const auto& kv : p.values) {
      if (kv.key == "bias_V") eng.bank().set_bias_V(k, kv.value);
      if (kv.key == "cc_setpoint_A") eng.loops().set_cc_setpoint_A(k, kv.value);
      if (kv.key == "didz_setpoint_A") eng.loops().set_didz_setpoint_A(k, kv.value);
      if (kv.key == "cc_ki_V_per_s" || kv.key == "didz_ki_V_per_s" || kv.key == "omega_c_rad_s")
        gains_changed = true;
      if (kv.key == "modulation_frequency_hz") eng.set_modulation(k, kv.value);
      if (kv.key == "modulation_V") eng.set_modulation(k, eng.modulation_frequency_hz(k), kv.value);
    }
    if (gains_changed) eng.set_gains(k, gains[i]);
  }
  status.progress = 1.0;
  status.items_done = status.items_total = static_cast<std::uint32_t>(job.tips.size());
  publish_status(status, JobState::done);
}

// --- stop --------------------------------------------------------------------------------------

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
}

}  // namespace stmarray::dds
