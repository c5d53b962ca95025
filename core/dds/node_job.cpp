#include "core/dds/node_job.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <set>

#include "core/dds/dds_util.hpp"
#include "core/scan/raster_schedule.hpp"

namespace stmarray::dds {
using detail::num;
namespace {

[[noreturn]] void reject(const std::string& why) { throw JobRejected(why); }

// The values of a command, checked off as the parser reads them; leftovers are unknown keys.
class Values {
 public:
  Values(const std::vector<KeyValue>& values, const char* kind, bool allow_repeated_tile)
      : kind_(kind) {
    for (const auto& kv : values) {
      if (kv.key.empty()) reject(std::string(kind) + ": a value has an empty key");
      if (!std::isfinite(kv.value))
        reject(std::string(kind) + ": " + kv.key + " = " + num(kv.value) + " is not finite");
      if (kv.key == "tile" && allow_repeated_tile) {
        tiles_.push_back(kv.value);
        continue;
      }
      if (!map_.emplace(kv.key, kv.value).second)
        reject(std::string(kind) + ": " + kv.key + " is given more than once");
    }
  }

  // Reads `key` if present and checks lo < v <= hi (open_lo) or lo <= v <= hi.
  double get(const std::string& key, double fallback, double lo, double hi, bool open_lo) {
    auto it = map_.find(key);
    if (it == map_.end()) return fallback;
    const double v = it->second;
    map_.erase(it);
    const bool ok = (open_lo ? v > lo : v >= lo) && v <= hi;
    if (!ok)
      reject(std::string(kind_) + ": " + key + " = " + num(v) + " is out of range, valid " +
             (open_lo ? "(" : "[") + num(lo) + ", " + num(hi) + "]");
    return v;
  }
  bool has(const std::string& key) const { return map_.count(key) != 0; }
  int get_int(const std::string& key, int fallback, int lo, int hi) {
    auto it = map_.find(key);
    if (it == map_.end()) return fallback;
    const double v = it->second;
    if (v != std::floor(v))
      reject(std::string(kind_) + ": " + key + " = " + num(v) + " must be a whole number");
    return static_cast<int>(get(key, fallback, lo, hi, false));
  }
  const std::vector<double>& tiles() const { return tiles_; }
  void finish() const {
    if (map_.empty()) return;
    std::string keys;
    for (const auto& [k, v] : map_) keys += (keys.empty() ? "'" : ", '") + k + "'";
    reject(std::string(kind_) + ": unknown parameter" + (map_.size() > 1 ? "s " : " ") + keys);
  }

 private:
  const char* kind_;
  std::map<std::string, double> map_;
  std::vector<double> tiles_;
};

std::int64_t as_signed(std::uint32_t v) {
  return v > static_cast<std::uint32_t>(std::numeric_limits<std::int32_t>::max())
             ? static_cast<std::int64_t>(v) - (std::int64_t{1} << 32)
             : static_cast<std::int64_t>(v);
}

ScanJob parse_scan(const JobCommandMsg& cmd, const NodeLimits& limits, std::vector<int> tips) {
  ScanJob job;
  const ScanParameters& p = cmd.scan;
  scan::ScanJobSpec& s = job.spec;
  s.job_id = cmd.job_id;
  const std::int64_t pixels = as_signed(p.pixels), lines = as_signed(p.lines);
  if (pixels < 2 || pixels > 16384)
    reject("scan: pixels = " + std::to_string(pixels) + " is out of range, valid [2, 16384]");
  if (lines < 0 || lines > 16384)
    reject("scan: lines = " + std::to_string(lines) +
           " is out of range, valid [0, 16384] (0 = as many lines as pixels)");
  if (!(std::isfinite(p.speed_nm_per_s) && p.speed_nm_per_s > 0.0 && p.speed_nm_per_s <= 1e5))
    reject("scan: speed_nm_per_s = " + num(p.speed_nm_per_s) +
           " is out of range, valid (0, 1e5] nm/s");
  if (p.channels > 31u)
    reject("scan: channels = " + std::to_string(p.channels) +
           " has unknown bits; valid bits are SCAN_CHANNEL_* (1, 2, 4, 8, 16), 0 = all");
  s.tile_nm = p.tile_nm;
  s.pixels = static_cast<int>(pixels);
  s.lines = static_cast<int>(lines);
  s.speed_nm_per_s = p.speed_nm_per_s;
  s.overlap = p.overlap;
  job.channels = p.channels;

  Values v(cmd.values, "scan", true);
  const std::int64_t per_tip = std::max<std::int64_t>(1, as_signed(p.tiles_per_tip));
  if (as_signed(p.tiles_per_tip) < 0 || per_tip > 65536)
    reject("scan: tiles_per_tip = " + std::to_string(as_signed(p.tiles_per_tip)) +
           " is out of range, valid [0, 65536] (0 = 1)");
  int tx = 0, ty = 0;
  if (v.has("tiles_x") || v.has("tiles_y")) {
    tx = v.get_int("tiles_x", 0, 1, 65536);
    ty = v.get_int("tiles_y", 0, 1, 65536);
    if (tx == 0) tx = static_cast<int>(per_tip / ty);
    if (ty == 0) ty = static_cast<int>(per_tip / tx);
    if (static_cast<std::int64_t>(tx) * ty != per_tip)
      reject("scan: tiles_x x tiles_y = " + std::to_string(tx) + " x " + std::to_string(ty) +
             " does not equal tiles_per_tip = " + std::to_string(per_tip));
  } else {
    const int r = static_cast<int>(std::llround(std::sqrt(static_cast<double>(per_tip))));
    if (static_cast<std::int64_t>(r) * r == per_tip) {
      tx = ty = r;
    } else {
      tx = static_cast<int>(per_tip);
      ty = 1;
    }
  }
  s.tiles_x = tx;
  s.tiles_y = ty;
  s.line_settle_s = v.get("line_settle_s", s.line_settle_s, 0.0, 60.0, false);
  s.tile_move_speed_nm_per_s =
      v.get("tile_move_speed_nm_per_s", s.tile_move_speed_nm_per_s, 0.0, 1e6, true);
  s.tile_settle_s = v.get("tile_settle_s", s.tile_settle_s, 0.0, 600.0, false);
  job.blocks_per_pixel = v.get_int("blocks_per_pixel", 1, 1, 1 << 20);
  std::set<int> tiles;
  for (double t : v.tiles()) {
    if (t != std::floor(t) || t < 0 || t >= static_cast<double>(per_tip))
      reject("scan: tile = " + num(t) + " is not a tile index in [0, " + std::to_string(per_tip) +
             ")");
    if (!tiles.insert(static_cast<int>(t)).second)
      reject("scan: tile " + num(t) + " is listed twice");
  }
  job.tiles.assign(tiles.begin(), tiles.end());
  v.finish();
  s.tips = std::move(tips);
  try {
    s.validate(limits.field_nm, limits.sample_rate_hz);
  } catch (const std::invalid_argument& e) {
    reject(e.what());
  }
  const scan::RasterSchedule schedule(s, limits.sample_rate_hz, 0);
  if (schedule.samples_per_pixel() % job.blocks_per_pixel != 0)
    reject("scan: blocks_per_pixel = " + std::to_string(job.blocks_per_pixel) +
           " does not divide the " + std::to_string(schedule.samples_per_pixel()) +
           " samples per pixel");
  return job;
}

}  // namespace

const char* to_string(JobKind kind) noexcept {
  switch (kind) {
    case JobKind::approach:
      return "approach";
    case JobKind::switch_over:
      return "switch_over";
    case JobKind::scan:
      return "scan";
    case JobKind::litho:
      return "litho";
    case JobKind::withdraw:
      return "withdraw";
    case JobKind::set_parameters:
      return "set_parameters";
    case JobKind::run:
      return "run";
  }
  return "unknown";
}

NodeJob parse_node_job(const JobCommandMsg& cmd, const NodeLimits& limits) {
  NodeJob job;
  job.job_id = cmd.job_id;
  job.kind = cmd.kind;
  if (cmd.job_id.empty()) reject("job_id must not be empty");

  // Target tips: global ids -> engine indices.
  const int lo = limits.first_tip, hi = limits.first_tip + limits.n_tips;
  std::set<int> seen;
  for (std::int32_t g : cmd.target_tips) {
    if (g < lo || g >= hi)
      reject("tip " + std::to_string(g) + " does not exist on node '" + limits.node_id +
             "' (it hosts tips [" + std::to_string(lo) + ", " + std::to_string(hi) + "))");
    if (!seen.insert(g).second) reject("tip " + std::to_string(g) + " is targeted twice");
    job.tips.push_back(g - lo);
  }
  if (job.tips.empty())
    for (int k = 0; k < limits.n_tips; ++k) job.tips.push_back(k);

  switch (cmd.kind) {
    case JobKind::approach: {
      Values v(cmd.values, "approach", false);
      ApproachJob a;
      a.setpoint_A = v.get("setpoint_A", a.setpoint_A, 0.0, 1e-6, true);
      // Absent = the chip's bias (the job carries 0); given, it must tunnel, as the engine asks.
      if (v.has("bias_V")) {
        const double b = v.get("bias_V", 0.0, -20.0, 20.0, false);
        if (!(std::abs(b) >= 1e-3))
          reject("approach: |bias_V| must be at least 0.001 V (no tunnelling current to detect below it), got " +
                 num(b) + " (leave it out for the chip's bias)");
        a.bias_V = b;
      }
      a.timeout_s = v.get("timeout_s", a.timeout_s, 0.0, 3600.0, true);
      a.duration_s = v.get("duration_s", a.duration_s, 0.0, 3600.0, false);
      a.speed_nm_per_s = v.get("speed_nm_per_s", a.speed_nm_per_s, 0.0, 1e5, true);
      a.detect_fraction = v.get("detect_fraction", a.detect_fraction, 0.0, 0.999, true);
      a.coarse_step_nm = v.get("coarse_step_nm", a.coarse_step_nm, 0.0, 1e4, true);
      a.max_coarse_steps = v.get_int("max_coarse_steps", a.max_coarse_steps, 0, 10000);
      v.finish();
      job.params = a;
      break;
    }
    case JobKind::switch_over: {
      Values v(cmd.values, "switch_over", false);
      SwitchOverJob s;
      s.settle_s = v.get("settle_s", s.settle_s, 0.0, 60.0, false);
      s.average_s = v.get("average_s", s.average_s, 0.0, 60.0, true);
      s.timeout_s = v.get("timeout_s", s.timeout_s, 0.0, 3600.0, true);
      v.finish();
      job.params = s;
      break;
    }
    case JobKind::scan:
      job.params = parse_scan(cmd, limits, job.tips);
      break;
    case JobKind::withdraw: {
      Values v(cmd.values, "withdraw", false);
      WithdrawJob w;
      w.retract_s = v.get("retract_s", w.retract_s, 0.0, 1.0, false);
      v.finish();
      job.params = w;
      break;
    }
    case JobKind::set_parameters: {
      Values v(cmd.values, "set_parameters", false);
      SetParametersJob s;
      const double check = v.get("check_only", 0.0, 0.0, 1.0, false);
      if (check != 0.0 && check != 1.0) reject("set_parameters: check_only must be 0 or 1");
      s.check_only = check == 1.0;
      const double nyquist = 0.5 * limits.sample_rate_hz;
      struct Range {
        const char* key;
        double lo, hi;
        bool open_lo;
      };
      const Range ranges[] = {
          {"bias_V", -20.0, 20.0, false},  // the simulated bank's range
          {"cc_setpoint_A", 0.0, 1e-6, true},
          {"didz_setpoint_A", 0.0, 1e-3, true},
          {"cc_ki_V_per_s", 0.0, 1e6, true},
          {"didz_ki_V_per_s", 0.0, 1e6, true},
          {"omega_c_rad_s", 0.0, 1e7, true},
          {"modulation_frequency_hz", 0.0, nyquist * 0.999, true},
          {"modulation_V", 0.0, 0.1, false},
          {"modulation_nm", 0.0, 0.2, false},
      };
      for (const auto& kv : cmd.values) {
        for (const Range& r : ranges) {
          if (kv.key != r.key) continue;
          const double x = v.get(r.key, 0.0, r.lo, r.hi, r.open_lo);
          if (kv.key == "bias_V" && x == 0.0) reject("set_parameters: bias_V must not be 0");
          s.values.push_back({kv.key, x});
        }
      }
      v.finish();
      if (s.values.empty()) reject("set_parameters: no parameters given");
      job.params = s;
      break;
    }
    case JobKind::run: {
      Values v(cmd.values, "run", false);
      RunJob r;
      const bool has_d = v.has("duration_s"), has_u = v.has("until_sample");
      if (has_d == has_u) reject("run: give exactly one of duration_s or until_sample");
      if (has_d) r.duration_s = v.get("duration_s", 0.0, 0.0, 3600.0, false);
      if (has_u) {
        const double u = v.get("until_sample", 0.0, 0.0, 9e15, false);
        if (u != std::floor(u)) reject("run: until_sample = " + num(u) + " must be whole");
        r.until_sample = static_cast<std::int64_t>(u);
      }
      v.finish();
      job.params = r;
      break;
    }
    case JobKind::litho:
      reject(
          "job kind litho is not supported by this node (it runs approach, switch_over, "
          "scan, withdraw, set_parameters and run)");
    default:
      reject("unknown job kind " + std::to_string(static_cast<int>(cmd.kind)) +
             " (valid: approach, switch_over, scan, withdraw, set_parameters, run)");
  }
  return job;
}

}  // namespace stmarray::dds
