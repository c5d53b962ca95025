#pragma once
// Seeded, fully populated messages for the DDS tests: every field differs from its default,
// so a field lost or swapped in conversion shows up as an inequality.

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "core/dds/messages.hpp"

namespace stmarray::dds::test {

class MessageFactory {
 public:
  explicit MessageFactory(std::uint32_t seed) : rng_(seed) {}

  double real(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(rng_); }
  std::int32_t integer(std::int32_t lo, std::int32_t hi) {
    return std::uniform_int_distribution<std::int32_t>(lo, hi)(rng_);
  }
  std::vector<float> floats(std::size_t n, double lo, double hi) {
    std::vector<float> v(n);
    for (auto& x : v) x = static_cast<float>(real(lo, hi));
    return v;
  }

  NodeInfoMsg node_info(const std::string& node_id, int n_tips) {
    NodeInfoMsg m;
    m.node_id = node_id;
    m.hostname = "host-" + std::to_string(integer(1, 99));
    m.pitch_nm = real(1e3, 1e5);
    m.grid_rows = 2;
    m.grid_cols = static_cast<std::uint32_t>((n_tips + 1) / 2);
    m.actuator_kind = ActuatorKind::piezotube;
    m.channel_topology = ChannelTopologyKind::shared;
    m.n_channels = 2;
    for (int k = 0; k < n_tips; ++k) {
      m.tip_ids.push_back(100 + k);
      m.tip_positions.push_back(PointNm{real(-5e4, 5e4), real(-5e4, 5e4)});
      m.channel_of_tip.push_back(k % 2);
    }
    m.sample_rate_hz = real(5e4, 2e5);
    m.software_version = "0.1.0+test";
    return m;
  }

  JobCommandMsg job_command(const std::string& job_id) {
    JobCommandMsg m;
    m.job_id = job_id;
    m.kind = JobKind::scan;
    m.target_node_id = "node-" + std::to_string(integer(0, 9));
    m.target_tips = {integer(0, 7), integer(8, 15)};
    m.scan.tile_nm = real(10, 50);
    m.scan.pixels = static_cast<std::uint32_t>(integer(64, 512));
    m.scan.lines = static_cast<std::uint32_t>(integer(64, 512));
    m.scan.speed_nm_per_s = real(10, 500);
    m.scan.overlap = real(0.05, 0.3);
    m.scan.tiles_per_tip = static_cast<std::uint32_t>(integer(1, 9));
    m.scan.channels = kScanTopography | kScanDidz | kScanBarrier;
    m.values = {{"bias_V", real(-3, -1)}, {"setpoint_A", real(1e-10, 1e-9)}, {"lpf_order", 8}};
    m.payload_json = R"({"pattern": "spiral", "loops": 3, "center_nm": [60, 60]})";
    m.issued_time_ns = 1700000000000000000 + integer(0, 1 << 30);
    return m;
  }

  JobStatusMsg job_status(const std::string& job_id, const std::string& node_id) {
    JobStatusMsg m;
    m.job_id = job_id;
    m.node_id = node_id;
    m.state = JobState::progress;
    m.progress = real(0.01, 0.99);
    m.reason = "tip 3 drifting";
    m.accepted_time_ns = 1700000000000000000 + integer(0, 1 << 30);
    m.update_time_ns = m.accepted_time_ns + integer(1, 1 << 30);
    m.engine_time_s = real(0.1, 100);
    m.items_done = static_cast<std::uint32_t>(integer(1, 100));
    m.items_total = m.items_done + static_cast<std::uint32_t>(integer(1, 100));
    m.tips_failed = 1;
    return m;
  }

  ScanLineMsg scan_line(const std::string& job_id, std::int32_t tip, std::uint32_t tile,
                        std::uint32_t line, ScanDirection direction, std::uint32_t pixels) {
    ScanLineMsg m;
    m.job_id = job_id;
    m.tip_id = tip;
    m.tile = tile;
    m.line = line;
    m.direction = direction;
    m.pixels = pixels;
    m.x_start_nm = real(0, 100);
    m.y_start_nm = real(0, 100);
    m.start_time_s = real(0, 1000);
    m.topography_nm = floats(pixels, -0.5, 0.5);
    m.current_A = floats(pixels, 1e-10, 1e-9);
    m.didz_raw_A = floats(pixels, 1e-12, 1e-11);
    m.didz_A_per_m = floats(pixels, 1e-3, 1e-2);
    m.barrier_eV = floats(pixels, 3, 5);
    return m;
  }

  TelemetryMsg telemetry(const std::string& node_id, std::uint64_t sequence, int n_tips) {
    TelemetryMsg m;
    m.node_id = node_id;
    m.sequence_number = sequence;
    m.time_s = 1e-3 * static_cast<double>(sequence);
    m.z_nm = floats(n_tips, -100, 100);
    m.current_A = floats(n_tips, 1e-10, 1e-9);
    m.didz_raw_A = floats(n_tips, 1e-12, 1e-11);
    m.error = floats(n_tips, -0.1, 0.1);
    for (int k = 0; k < n_tips; ++k) {
      m.mode.push_back(static_cast<std::uint8_t>(integer(0, 3)));
      m.status.push_back(static_cast<std::uint8_t>(integer(0, 255)));
    }
    return m;
  }

  LithoRecordMsg litho_record(const std::string& job_id, std::int32_t tip, std::uint32_t segment) {
    LithoRecordMsg m;
    m.job_id = job_id;
    m.tip_id = tip;
    m.segment = segment;
    m.dose_C = real(1e-13, 1e-11);
    m.start_time_s = real(0, 10);
    m.end_time_s = m.start_time_s + real(0.1, 1);
    for (int k = 0; k < 17; ++k) m.path.push_back(PointNm{real(0, 120), real(0, 120)});
    return m;
  }

 private:
  std::mt19937 rng_;
};

}  // namespace stmarray::dds::test
