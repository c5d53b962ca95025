#pragma once
// The jobs a node runs, parsed and validated from a JobCommand before anything changes.
//
//   JobCommandMsg ──parse_node_job(cmd, limits)──► NodeJob (typed parameters, engine tip indices)
//                                               └► JobRejected(reason)   nothing was touched
//
// Parameters travel as JobCommand.values (key with its unit, value) and, for scans, in
// JobCommand.scan. Every key has a default and a valid range; unknown keys, repeated keys (except
// "tile"), out-of-range or non-finite values, target tips the node does not host, and kinds the
// node does not run are rejected with a reason that names the field, the value and what is valid.
//
//   kind            values (default)                                    runs
//   approach        setpoint_A (0.5e-9, (0, 1e-6]), bias_V (chip bias,  begin_approach on the
//                   0 < |V| <= 20), timeout_s (60, (0, 3600]),           target tips, then until
//                   duration_s (0 = until idle, else exactly this long),  no tip is busy
//                   speed_nm_per_s (engine's, (0, 1e5]), detect_fraction
//                   (0.25, (0, 1)), coarse_step_nm (engine's, (0, 1e4]),
//                   max_coarse_steps (40, [0, 10000])
//   switch_over     settle_s (0.4, [0, 60]), average_s (0.2, (0, 60]),    begin_switch_over, until
//                   timeout_s (10, (0, 3600])                             idle
//   scan            JobCommand.scan: tile_nm, pixels, lines, speed_nm_per_s, overlap,
//   tiles_per_tip,
//                   channels (bits <= 31); values: tiles_x, tiles_y (shape of tiles_per_tip),
//                   line_settle_s, tile_move_speed_nm_per_s, tile_settle_s, blocks_per_pixel (1),
//                   tile (repeatable: scan only these tile indices, e.g. a re-run)
//   withdraw        retract_s (0.005, [0, 1]): run this long after withdrawing
//   set_parameters  any of bias_V, cc_setpoint_A, didz_setpoint_A, cc_ki_V_per_s,
//                   didz_ki_V_per_s, omega_c_rad_s, modulation_frequency_hz, modulation_V,
//                   modulation_nm (at the tip; after modulation_V when both are given)
//   run             exactly one of duration_s ([0, 3600]) or until_sample (engine sample >= 0)
//   litho           rejected: simulated nodes do not write patterns (yet)
//
// Scan pixels arrive as uint32; a value >= 2^31 is reported as the negative int32 it was meant
// to be (a client that wrote -5).

#include <cstdint>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include "core/dds/messages.hpp"
#include "core/scan/scan_job.hpp"

namespace stmarray::dds {

// What a node hosts, for validation.
struct NodeLimits {
  std::string node_id;
  int first_tip = 0;  // global id of engine tip 0
  int n_tips = 0;     // hosts global tips [first_tip, first_tip + n_tips)
  double sample_rate_hz = 1e5;
  double field_nm = 100.0;
};

class JobRejected : public std::invalid_argument {
 public:
  using std::invalid_argument::invalid_argument;
};

struct ApproachJob {
  double setpoint_A = 0.5e-9;
  double bias_V = 0.0;  // 0 = the chip's bias
  double timeout_s = 60.0;
  double duration_s = 0.0;      // 0 = until no target tip is busy
  double speed_nm_per_s = 0.0;  // 0 = the engine's choice
  double detect_fraction = 0.25;
  double coarse_step_nm = 0.0;  // 0 = the engine's choice
  int max_coarse_steps = 40;
};

struct SwitchOverJob {
  double settle_s = 0.4;
  double average_s = 0.2;
  double timeout_s = 10.0;
};

struct ScanJob {
  scan::ScanJobSpec spec;      // spec.tips: engine indices; validated against field and rate
  std::vector<int> tiles;      // empty = every tile of the grid; else ascending, unique
  std::uint32_t channels = 0;  // ScanChannelBits; 0 = all
  int blocks_per_pixel = 1;
};

struct WithdrawJob {
  double retract_s = 0.005;
};

struct SetParametersJob {
  std::vector<KeyValue> values;  // validated keys and values, in command order
  // Apply everything and put it back (the first phase of a change across nodes: the client
  // applies it only once every node has accepted it). Key "check_only" = 1.
  bool check_only = false;
};

struct RunJob {
  double duration_s = -1.0;        // >= 0 when given
  std::int64_t until_sample = -1;  // >= 0 when given
};

struct NodeJob {
  std::string job_id;
  JobKind kind = JobKind::run;
  std::vector<int> tips;  // engine indices of the target tips (all hosted tips if none named)
  std::variant<ApproachJob, SwitchOverJob, ScanJob, WithdrawJob, SetParametersJob, RunJob> params;
};

// Throws JobRejected with the reason; never touches an engine.
NodeJob parse_node_job(const JobCommandMsg& command, const NodeLimits& limits);

const char* to_string(JobKind kind) noexcept;

}  // namespace stmarray::dds
