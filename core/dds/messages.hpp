#pragma once
// Plain C++ messages exchanged between nodes and the orchestrator over DDS. These mirror the
// IDL in core/dds/idl/stmarray.idl field for field, with std::string / std::vector in place of
// the generated C strings and sequences, so nothing outside core/dds ever sees generated types.
//
//   topic        message            key fields                           published by
//   NodeInfo     NodeInfoMsg        node_id                              node (once, kept)
//   JobCommand   JobCommandMsg      job_id                               orchestrator
//   JobStatus    JobStatusMsg       job_id, node_id                      node
//   ScanLine     ScanLineMsg        job_id, tip_id, line, direction      node, one per tip-line
//   Telemetry    TelemetryMsg       node_id                              node, decimated ~1 kHz
//   LithoRecord  LithoRecordMsg     job_id, tip_id, segment              node, one per segment
//
// Units are in the names; *_time_ns are wall-clock ns since the Unix epoch, *_time_s and time_s
// are engine (simulated) seconds. validate(msg) checks what the wire format cannot express
// (non-empty keys, per-tip arrays of equal length, fractions in range) and throws
// std::invalid_argument naming the field; Writer<T>::write calls it before sending.

#include <cstdint>
#include <string>
#include <vector>

#include "core/scan/scan_records.hpp"

namespace stmarray::dds {

struct PointNm {
  double x_nm = 0.0;
  double y_nm = 0.0;
  bool operator==(const PointNm&) const = default;
};

struct KeyValue {
  std::string key;  // carries its unit, e.g. "bias_V"
  double value = 0.0;
  bool operator==(const KeyValue&) const = default;
};

enum class ActuatorKind : std::uint8_t { piezotube, mems };
enum class ChannelTopologyKind : std::uint8_t { dedicated, shared, custom };

struct NodeInfoMsg {
  std::string node_id;
  std::string hostname;
  std::vector<std::int32_t> tip_ids;  // global tip ids hosted by the node
  // Chip geometry.
  double pitch_nm = 0.0;
  std::uint32_t grid_rows = 0;
  std::uint32_t grid_cols = 0;
  std::vector<PointNm> tip_positions;  // empty, or one per tip_ids entry
  // Capabilities.
  ActuatorKind actuator_kind = ActuatorKind::mems;
  ChannelTopologyKind channel_topology = ChannelTopologyKind::dedicated;
  std::uint32_t n_channels = 0;
  std::vector<std::int32_t> channel_of_tip;  // empty, or one per tip_ids entry, < n_channels
  double sample_rate_hz = 0.0;
  std::string software_version;
  bool operator==(const NodeInfoMsg&) const = default;
};

enum class JobKind : std::uint8_t {
  approach,
  switch_over,
  scan,
  litho,
  withdraw,
  set_parameters,
  run
};

// Bits of ScanParameters::channels; 0 requests every channel.
enum ScanChannelBits : std::uint32_t {
  kScanTopography = 1u,
  kScanCurrent = 2u,
  kScanDidzRaw = 4u,
  kScanDidz = 8u,
  kScanBarrier = 16u,
};

struct ScanParameters {
  double tile_nm = 0.0;
  std::uint32_t pixels = 0;  // per line
  std::uint32_t lines = 0;   // per tile
  double speed_nm_per_s = 0.0;
  double overlap = 0.0;  // fraction of tile_nm shared with neighbours, [0, 1)
  std::uint32_t tiles_per_tip = 0;
  std::uint32_t channels = 0;  // ScanChannelBits
  bool operator==(const ScanParameters&) const = default;
};

struct JobCommandMsg {
  std::string job_id;
  JobKind kind = JobKind::run;
  std::string target_node_id;
  std::vector<std::int32_t> target_tips;  // empty = every tip of target_node_id
  ScanParameters scan;                    // read when kind == JobKind::scan
  std::vector<KeyValue> values;           // named numeric parameters, unit in the key
  std::string payload_json;               // anything else, e.g. a litho pattern
  std::int64_t issued_time_ns = 0;
  bool operator==(const JobCommandMsg&) const = default;
};

// The scan room's job states, carried as they are (the wire enum mirrors them, see
// wire_conversion.cpp).
using JobState = scan::JobState;

struct JobStatusMsg {
  std::string job_id;
  std::string node_id;
  JobState state = JobState::accepted;
  double progress = 0.0;  // [0, 1]
  std::string reason;
  std::int64_t accepted_time_ns = 0;
  std::int64_t update_time_ns = 0;
  double engine_time_s = 0.0;
  std::uint32_t items_done = 0;  // lines (scan) or segments (litho) finished
  std::uint32_t items_total = 0;
  std::uint32_t tips_failed = 0;
  bool operator==(const JobStatusMsg&) const = default;
};

enum class ScanDirection : std::uint8_t { forward, backward };

struct ScanLineMsg {
  std::string job_id;
  std::int32_t tip_id = 0;
  std::uint32_t line = 0;  // index within the tile
  ScanDirection direction = ScanDirection::forward;
  std::uint32_t tile = 0;  // index within this tip's tiles
  std::uint32_t pixels = 0;
  double x_start_nm = 0.0;
  double y_start_nm = 0.0;
  double start_time_s = 0.0;  // engine time of the first pixel
  // Each channel is empty (not recorded) or exactly `pixels` long.
  std::vector<float> topography_nm;
  std::vector<float> current_A;
  std::vector<float> didz_raw_A;
  std::vector<float> didz_A_per_m;
  std::vector<float> barrier_eV;
  bool operator==(const ScanLineMsg&) const = default;
};

struct TelemetryMsg {
  std::string node_id;
  std::uint64_t sequence_number = 0;
  double time_s = 0.0;  // engine time
  // One entry per tip of the node (all arrays the same length; empty = not reported).
  std::vector<float> z_nm;
  std::vector<float> current_A;
  std::vector<float> didz_raw_A;
  std::vector<float> error;
  std::vector<std::uint8_t> mode;
  std::vector<std::uint8_t> status;
  bool operator==(const TelemetryMsg&) const = default;
};

struct LithoRecordMsg {
  std::string job_id;
  std::int32_t tip_id = 0;
  std::uint32_t segment = 0;
  double dose_C = 0.0;
  double start_time_s = 0.0;
  double end_time_s = 0.0;
  std::vector<PointNm> path;  // written polyline, sample frame
  bool operator==(const LithoRecordMsg&) const = default;
};

// Throw std::invalid_argument if the message cannot be published as is.
void validate(const NodeInfoMsg& msg);
void validate(const JobCommandMsg& msg);
void validate(const JobStatusMsg& msg);
void validate(const ScanLineMsg& msg);
void validate(const TelemetryMsg& msg);
void validate(const LithoRecordMsg& msg);

}  // namespace stmarray::dds
