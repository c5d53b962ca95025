#include "core/dds/job_requests.hpp"

#include <utility>

namespace stmarray::dds {

JobRequest approach_request(double setpoint_A, double bias_V, double timeout_s) {
  JobRequest r;
  r.kind = JobKind::approach;
  r.values = {{"setpoint_A", setpoint_A}, {"timeout_s", timeout_s}};
  if (bias_V != 0.0) r.values.push_back({"bias_V", bias_V});
  return r;
}

JobRequest switch_over_request(double settle_s, double average_s, double timeout_s) {
  JobRequest r;
  r.kind = JobKind::switch_over;
  r.values = {{"settle_s", settle_s}, {"average_s", average_s}, {"timeout_s", timeout_s}};
  return r;
}

JobRequest scan_request(const scan::ScanJobSpec& s, std::uint32_t channels) {
  JobRequest r;
  r.kind = JobKind::scan;
  r.scan.tile_nm = s.tile_nm;
  r.scan.pixels = static_cast<std::uint32_t>(s.pixels);
  r.scan.lines = static_cast<std::uint32_t>(s.lines);
  r.scan.speed_nm_per_s = s.speed_nm_per_s;
  r.scan.overlap = s.overlap;
  r.scan.tiles_per_tip = static_cast<std::uint32_t>(s.n_tiles());
  r.scan.channels = channels;
  r.values = {{"tiles_x", static_cast<double>(s.tiles_x)},
              {"tiles_y", static_cast<double>(s.tiles_y)},
              {"line_settle_s", s.line_settle_s},
              {"tile_move_speed_nm_per_s", s.tile_move_speed_nm_per_s},
              {"tile_settle_s", s.tile_settle_s}};
  return r;
}

JobRequest withdraw_request() {
  JobRequest r;
  r.kind = JobKind::withdraw;
  return r;
}

JobRequest run_request(double duration_s) {
  JobRequest r;
  r.kind = JobKind::run;
  r.values = {{"duration_s", duration_s}};
  return r;
}

JobRequest set_parameters_request(std::vector<KeyValue> values) {
  JobRequest r;
  r.kind = JobKind::set_parameters;
  r.values = std::move(values);
  return r;
}

}  // namespace stmarray::dds
