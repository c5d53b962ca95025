#include "core/dds/wire_conversion.hpp"

#include <limits>
#include <stdexcept>
#include <string>

namespace stmarray::dds::wire {
namespace {

// The C enums are declared in the same order as the C++ ones; pin that here.
static_assert(static_cast<int>(ActuatorKind::mems) == stmarray_dds_ACTUATOR_MEMS);
static_assert(static_cast<int>(ChannelTopologyKind::custom) == stmarray_dds_CHANNELS_CUSTOM);
static_assert(static_cast<int>(JobKind::run) == stmarray_dds_JOB_RUN);
static_assert(static_cast<int>(JobKind::set_parameters) == stmarray_dds_JOB_SET_PARAMETERS);
static_assert(static_cast<int>(JobState::failed) == stmarray_dds_JOB_STATE_FAILED);
static_assert(static_cast<int>(JobState::progress) == stmarray_dds_JOB_STATE_PROGRESS);
static_assert(static_cast<int>(ScanDirection::backward) == stmarray_dds_SCAN_BACKWARD);
static_assert(kScanBarrier == stmarray_dds_SCAN_CHANNEL_BARRIER);
static_assert(kScanTopography == stmarray_dds_SCAN_CHANNEL_TOPOGRAPHY);

// DDS never writes through these pointers during dds_write; the casts only satisfy the C
// struct's non-const members.
char* borrow(const std::string& s) noexcept { return const_cast<char*>(s.c_str()); }

uint32_t length_of(std::size_t n, const char* field) {
  if (n > std::numeric_limits<uint32_t>::max()) {
    throw std::invalid_argument(std::string(field) + " has " + std::to_string(n) +
                                " entries; a DDS sequence holds at most 2^32 - 1");
  }
  return static_cast<uint32_t>(n);
}

template <class Seq, class T>
void borrow(const std::vector<T>& v, Seq& seq, const char* field) {
  seq._length = seq._maximum = length_of(v.size(), field);
  seq._buffer = v.empty() ? nullptr : const_cast<T*>(v.data());
  seq._release = false;
}

template <class Seq, class T>
void copy_sequence(const Seq& seq, std::vector<T>& out) {
  if (seq._length == 0 || seq._buffer == nullptr) {
    out.clear();
    return;
  }
  out.assign(seq._buffer, seq._buffer + seq._length);
}

void copy_string(const char* s, std::string& out) {
  if (s == nullptr) {
    out.clear();
  } else {
    out.assign(s);
  }
}

template <class Seq>
void borrow_points(const std::vector<PointNm>& points, std::vector<stmarray_dds_Point2>& scratch,
                   Seq& seq, const char* field) {
  scratch.resize(points.size());
  for (std::size_t k = 0; k < points.size(); ++k) {
    scratch[k].x_nm = points[k].x_nm;
    scratch[k].y_nm = points[k].y_nm;
  }
  borrow(scratch, seq, field);
}

template <class Seq>
void copy_points(const Seq& seq, std::vector<PointNm>& out) {
  out.resize(seq._buffer == nullptr ? 0 : seq._length);
  for (std::size_t k = 0; k < out.size(); ++k) {
    out[k] = PointNm{seq._buffer[k].x_nm, seq._buffer[k].y_nm};
  }
}

}  // namespace

// --- NodeInfo --------------------------------------------------------------------------------

void to_wire(const NodeInfoMsg& msg, stmarray_dds_NodeInfo& out, NodeInfoScratch& scratch) {
  out.node_id = borrow(msg.node_id);
  out.hostname = borrow(msg.hostname);
  borrow(msg.tip_ids, out.tip_ids, "NodeInfo.tip_ids");
  out.pitch_nm = msg.pitch_nm;
  out.grid_rows = msg.grid_rows;
  out.grid_cols = msg.grid_cols;
  borrow_points(msg.tip_positions, scratch.tip_positions, out.tip_positions,
                "NodeInfo.tip_positions");
  out.actuator_kind = static_cast<stmarray_dds_ActuatorKind>(msg.actuator_kind);
  out.channel_topology = static_cast<stmarray_dds_ChannelTopologyKind>(msg.channel_topology);
  out.n_channels = msg.n_channels;
  borrow(msg.channel_of_tip, out.channel_of_tip, "NodeInfo.channel_of_tip");
  out.sample_rate_hz = msg.sample_rate_hz;
  out.software_version = borrow(msg.software_version);
}

void from_wire(const stmarray_dds_NodeInfo& in, NodeInfoMsg& out) {
  copy_string(in.node_id, out.node_id);
  copy_string(in.hostname, out.hostname);
  copy_sequence(in.tip_ids, out.tip_ids);
  out.pitch_nm = in.pitch_nm;
  out.grid_rows = in.grid_rows;
  out.grid_cols = in.grid_cols;
  copy_points(in.tip_positions, out.tip_positions);
  out.actuator_kind = static_cast<ActuatorKind>(in.actuator_kind);
  out.channel_topology = static_cast<ChannelTopologyKind>(in.channel_topology);
  out.n_channels = in.n_channels;
  copy_sequence(in.channel_of_tip, out.channel_of_tip);
  out.sample_rate_hz = in.sample_rate_hz;
  copy_string(in.software_version, out.software_version);
}

// --- JobCommand ------------------------------------------------------------------------------

void to_wire(const JobCommandMsg& msg, stmarray_dds_JobCommand& out, JobCommandScratch& scratch) {
  out.job_id = borrow(msg.job_id);
  out.kind = static_cast<stmarray_dds_JobKind>(msg.kind);
  out.target_node_id = borrow(msg.target_node_id);
  borrow(msg.target_tips, out.target_tips, "JobCommand.target_tips");
  out.scan.tile_nm = msg.scan.tile_nm;
  out.scan.pixels = msg.scan.pixels;
  out.scan.lines = msg.scan.lines;
  out.scan.speed_nm_per_s = msg.scan.speed_nm_per_s;
  out.scan.overlap = msg.scan.overlap;
  out.scan.tiles_per_tip = msg.scan.tiles_per_tip;
  out.scan.channels = msg.scan.channels;
  scratch.values.resize(msg.values.size());
  for (std::size_t k = 0; k < msg.values.size(); ++k) {
    scratch.values[k].key = borrow(msg.values[k].key);
    scratch.values[k].value = msg.values[k].value;
  }
  borrow(scratch.values, out.values, "JobCommand.values");
  out.payload_json = borrow(msg.payload_json);
  out.issued_time_ns = msg.issued_time_ns;
}

void from_wire(const stmarray_dds_JobCommand& in, JobCommandMsg& out) {
  copy_string(in.job_id, out.job_id);
  out.kind = static_cast<JobKind>(in.kind);
  copy_string(in.target_node_id, out.target_node_id);
  copy_sequence(in.target_tips, out.target_tips);
  out.scan.tile_nm = in.scan.tile_nm;
  out.scan.pixels = in.scan.pixels;
  out.scan.lines = in.scan.lines;
  out.scan.speed_nm_per_s = in.scan.speed_nm_per_s;
  out.scan.overlap = in.scan.overlap;
  out.scan.tiles_per_tip = in.scan.tiles_per_tip;
  out.scan.channels = in.scan.channels;
  out.values.resize(in.values._buffer == nullptr ? 0 : in.values._length);
  for (std::size_t k = 0; k < out.values.size(); ++k) {
    copy_string(in.values._buffer[k].key, out.values[k].key);
    out.values[k].value = in.values._buffer[k].value;
  }
  copy_string(in.payload_json, out.payload_json);
  out.issued_time_ns = in.issued_time_ns;
}

// --- JobStatus -------------------------------------------------------------------------------

void to_wire(const JobStatusMsg& msg, stmarray_dds_JobStatus& out, NoScratch&) {
  out.job_id = borrow(msg.job_id);
  out.node_id = borrow(msg.node_id);
  out.state = static_cast<stmarray_dds_JobState>(msg.state);
  out.progress = msg.progress;
  out.reason = borrow(msg.reason);
  out.accepted_time_ns = msg.accepted_time_ns;
  out.update_time_ns = msg.update_time_ns;
  out.engine_time_s = msg.engine_time_s;
  out.items_done = msg.items_done;
  out.items_total = msg.items_total;
  out.tips_failed = msg.tips_failed;
}

void from_wire(const stmarray_dds_JobStatus& in, JobStatusMsg& out) {
  copy_string(in.job_id, out.job_id);
  copy_string(in.node_id, out.node_id);
  out.state = static_cast<JobState>(in.state);
  out.progress = in.progress;
  copy_string(in.reason, out.reason);
  out.accepted_time_ns = in.accepted_time_ns;
  out.update_time_ns = in.update_time_ns;
  out.engine_time_s = in.engine_time_s;
  out.items_done = in.items_done;
  out.items_total = in.items_total;
  out.tips_failed = in.tips_failed;
}

// --- ScanLine --------------------------------------------------------------------------------

void to_wire(const ScanLineMsg& msg, stmarray_dds_ScanLine& out, NoScratch&) {
  out.job_id = borrow(msg.job_id);
  out.tip_id = msg.tip_id;
  out.line = msg.line;
  out.direction = static_cast<stmarray_dds_ScanDirection>(msg.direction);
  out.tile = msg.tile;
  out.pixels = msg.pixels;
  out.x_start_nm = msg.x_start_nm;
  out.y_start_nm = msg.y_start_nm;
  out.start_time_s = msg.start_time_s;
  borrow(msg.topography_nm, out.topography_nm, "ScanLine.topography_nm");
  borrow(msg.current_A, out.current_A, "ScanLine.current_A");
  borrow(msg.didz_raw_A, out.didz_raw_A, "ScanLine.didz_raw_A");
  borrow(msg.didz_A_per_m, out.didz_A_per_m, "ScanLine.didz_A_per_m");
  borrow(msg.barrier_eV, out.barrier_eV, "ScanLine.barrier_eV");
}

void from_wire(const stmarray_dds_ScanLine& in, ScanLineMsg& out) {
  copy_string(in.job_id, out.job_id);
  out.tip_id = in.tip_id;
  out.line = in.line;
  out.direction = static_cast<ScanDirection>(in.direction);
  out.tile = in.tile;
  out.pixels = in.pixels;
  out.x_start_nm = in.x_start_nm;
  out.y_start_nm = in.y_start_nm;
  out.start_time_s = in.start_time_s;
  copy_sequence(in.topography_nm, out.topography_nm);
  copy_sequence(in.current_A, out.current_A);
  copy_sequence(in.didz_raw_A, out.didz_raw_A);
  copy_sequence(in.didz_A_per_m, out.didz_A_per_m);
  copy_sequence(in.barrier_eV, out.barrier_eV);
}

// --- Telemetry -------------------------------------------------------------------------------

void to_wire(const TelemetryMsg& msg, stmarray_dds_Telemetry& out, NoScratch&) {
  out.node_id = borrow(msg.node_id);
  out.sequence_number = msg.sequence_number;
  out.time_s = msg.time_s;
  borrow(msg.z_nm, out.z_nm, "Telemetry.z_nm");
  borrow(msg.current_A, out.current_A, "Telemetry.current_A");
  borrow(msg.didz_raw_A, out.didz_raw_A, "Telemetry.didz_raw_A");
  borrow(msg.error, out.error, "Telemetry.error");
  borrow(msg.mode, out.mode, "Telemetry.mode");
  borrow(msg.status, out.status, "Telemetry.status");
}

void from_wire(const stmarray_dds_Telemetry& in, TelemetryMsg& out) {
  copy_string(in.node_id, out.node_id);
  out.sequence_number = in.sequence_number;
  out.time_s = in.time_s;
  copy_sequence(in.z_nm, out.z_nm);
  copy_sequence(in.current_A, out.current_A);
  copy_sequence(in.didz_raw_A, out.didz_raw_A);
  copy_sequence(in.error, out.error);
  copy_sequence(in.mode, out.mode);
  copy_sequence(in.status, out.status);
}

// --- LithoRecord -----------------------------------------------------------------------------

void to_wire(const LithoRecordMsg& msg, stmarray_dds_LithoRecord& out,
             LithoRecordScratch& scratch) {
  out.job_id = borrow(msg.job_id);
  out.tip_id = msg.tip_id;
  out.segment = msg.segment;
  out.dose_C = msg.dose_C;
  out.start_time_s = msg.start_time_s;
  out.end_time_s = msg.end_time_s;
  borrow_points(msg.path, scratch.path, out.path, "LithoRecord.path");
}

void from_wire(const stmarray_dds_LithoRecord& in, LithoRecordMsg& out) {
  copy_string(in.job_id, out.job_id);
  out.tip_id = in.tip_id;
  out.segment = in.segment;
  out.dose_C = in.dose_C;
  out.start_time_s = in.start_time_s;
  out.end_time_s = in.end_time_s;
  copy_points(in.path, out.path);
}

}  // namespace stmarray::dds::wire
