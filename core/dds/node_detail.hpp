#pragma once
// What the node's source files share (node.cpp, node_jobs.cpp): its DDS endpoints, the
// telemetry observer, small helpers. Internal.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>

#include "core/dds/dds_util.hpp"
#include "core/dds/endpoints.hpp"
#include "core/dds/node.hpp"

namespace stmarray::dds {

namespace detail {
// A tip whose z loop holds it on the surface (constant current or constant di/dz).
inline bool engaged(loop::ZMode m) {
  return m == loop::ZMode::constant_current || m == loop::ZMode::constant_didz;
}
}  // namespace detail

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

}  // namespace stmarray::dds
