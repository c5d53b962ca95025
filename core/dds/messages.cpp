#include "core/dds/messages.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace stmarray::dds {
namespace {

void require_key(const std::string& value, const char* message, const char* field) {
  if (value.empty()) {
    throw std::invalid_argument(std::string(message) + "." + field +
                                " is a key and must not be empty");
  }
}

void require_empty_or_size(std::size_t size, std::size_t expected, const char* message,
                           const char* field, const char* expected_name) {
  if (size != 0 && size != expected) {
    throw std::invalid_argument(std::string(message) + "." + field + " has " +
                                std::to_string(size) + " entries; it must be empty or have " +
                                expected_name + " = " + std::to_string(expected));
  }
}

void require_finite(double value, const char* message, const char* field) {
  if (!std::isfinite(value)) {
    throw std::invalid_argument(std::string(message) + "." + field + " must be finite, got " +
                                std::to_string(value));
  }
}

}  // namespace

void validate(const NodeInfoMsg& msg) {
  require_key(msg.node_id, "NodeInfo", "node_id");
  const std::size_t n = msg.tip_ids.size();
  require_empty_or_size(msg.tip_positions.size(), n, "NodeInfo", "tip_positions", "tip_ids.size()");
  require_empty_or_size(msg.channel_of_tip.size(), n, "NodeInfo", "channel_of_tip",
                        "tip_ids.size()");
  for (std::size_t k = 0; k < msg.channel_of_tip.size(); ++k) {
    const auto c = msg.channel_of_tip[k];
    if (c < 0 || static_cast<std::uint32_t>(c) >= msg.n_channels) {
      throw std::invalid_argument(
          "NodeInfo.channel_of_tip[" + std::to_string(k) + "] = " + std::to_string(c) +
          " is outside [0, n_channels = " + std::to_string(msg.n_channels) + ")");
    }
  }
  require_finite(msg.pitch_nm, "NodeInfo", "pitch_nm");
  require_finite(msg.sample_rate_hz, "NodeInfo", "sample_rate_hz");
}

void validate(const JobCommandMsg& msg) {
  require_key(msg.job_id, "JobCommand", "job_id");
  if (msg.scan.overlap < 0.0 || msg.scan.overlap >= 1.0) {
    throw std::invalid_argument("JobCommand.scan.overlap = " + std::to_string(msg.scan.overlap) +
                                " must be in [0, 1)");
  }
  for (const auto& kv : msg.values) {
    if (kv.key.empty()) {
      throw std::invalid_argument("JobCommand.values has an entry with an empty key");
    }
  }
}

void validate(const JobStatusMsg& msg) {
  require_key(msg.job_id, "JobStatus", "job_id");
  require_key(msg.node_id, "JobStatus", "node_id");
  if (!(msg.progress >= 0.0 && msg.progress <= 1.0)) {
    throw std::invalid_argument("JobStatus.progress = " + std::to_string(msg.progress) +
                                " must be in [0, 1]");
  }
}

void validate(const ScanLineMsg& msg) {
  require_key(msg.job_id, "ScanLine", "job_id");
  const std::size_t n = msg.pixels;
  require_empty_or_size(msg.topography_nm.size(), n, "ScanLine", "topography_nm", "pixels");
  require_empty_or_size(msg.current_A.size(), n, "ScanLine", "current_A", "pixels");
  require_empty_or_size(msg.didz_raw_A.size(), n, "ScanLine", "didz_raw_A", "pixels");
  require_empty_or_size(msg.didz_A_per_m.size(), n, "ScanLine", "didz_A_per_m", "pixels");
  require_empty_or_size(msg.barrier_eV.size(), n, "ScanLine", "barrier_eV", "pixels");
}

void validate(const TelemetryMsg& msg) {
  require_key(msg.node_id, "Telemetry", "node_id");
  // The longest array defines the tip count; every other array is empty or that long.
  std::size_t n = msg.z_nm.size();
  for (std::size_t s : {msg.current_A.size(), msg.didz_raw_A.size(), msg.error.size(),
                        msg.mode.size(), msg.status.size()}) {
    n = s > n ? s : n;
  }
  require_empty_or_size(msg.z_nm.size(), n, "Telemetry", "z_nm", "n_tips");
  require_empty_or_size(msg.current_A.size(), n, "Telemetry", "current_A", "n_tips");
  require_empty_or_size(msg.didz_raw_A.size(), n, "Telemetry", "didz_raw_A", "n_tips");
  require_empty_or_size(msg.error.size(), n, "Telemetry", "error", "n_tips");
  require_empty_or_size(msg.mode.size(), n, "Telemetry", "mode", "n_tips");
  require_empty_or_size(msg.status.size(), n, "Telemetry", "status", "n_tips");
}

void validate(const LithoRecordMsg& msg) {
  require_key(msg.job_id, "LithoRecord", "job_id");
  if (!(msg.dose_C >= 0.0) || !std::isfinite(msg.dose_C)) {
    throw std::invalid_argument("LithoRecord.dose_C = " + std::to_string(msg.dose_C) +
                                " must be finite and >= 0");
  }
  if (msg.end_time_s < msg.start_time_s) {
    throw std::invalid_argument("LithoRecord.end_time_s = " + std::to_string(msg.end_time_s) +
                                " is before start_time_s = " + std::to_string(msg.start_time_s));
  }
}

}  // namespace stmarray::dds
