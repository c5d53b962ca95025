#pragma once
// Typed builders for the orchestrator's JobRequests, so callers spell parameters with their units
// once (the keys parse_node_job reads, node_job.hpp) instead of assembling KeyValue lists.
//
//   approach_request(setpoint_A, bias_V, timeout_s)        JOB_APPROACH (until no tip is busy)
//   switch_over_request(settle_s, average_s, timeout_s)    JOB_SWITCH_OVER
//   scan_request(ScanJobSpec)                              JOB_SCAN: tile_nm, pixels, lines,
//        speed_nm_per_s, overlap, tiles_per_tip = tiles_x * tiles_y in ScanParameters; tiles_x,
//        tiles_y, line_settle_s, tile_move_speed_nm_per_s, tile_settle_s as values. The spec's
//        tips are engine indices and are not carried: set JobRequest::tips (global ids).
//   withdraw_request(), run_request(duration_s), set_parameters_request({key, value}...)

#include <vector>

#include "core/dds/messages.hpp"
#include "core/dds/orchestrator.hpp"
#include "core/scan/scan_job.hpp"

namespace stmarray::dds {

JobRequest approach_request(double setpoint_A = 0.5e-9, double bias_V = 0.0,
                            double timeout_s = 60.0);
JobRequest switch_over_request(double settle_s = 0.4, double average_s = 0.2,
                               double timeout_s = 10.0);
JobRequest scan_request(const scan::ScanJobSpec& spec, std::uint32_t channels = 0);
JobRequest withdraw_request();
JobRequest run_request(double duration_s);
JobRequest set_parameters_request(std::vector<KeyValue> values);

}  // namespace stmarray::dds
