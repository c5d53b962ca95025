// parse_node_job: every kind's defaults and ranges, target tips, and the reasons given.

#include "core/dds/node_job.hpp"

#include <gtest/gtest.h>

#include <string>

namespace stmarray::dds {
namespace {

NodeLimits limits() {
  NodeLimits l;
  l.node_id = "n1";
  l.first_tip = 4;
  l.n_tips = 3;
  l.sample_rate_hz = 1e5;
  l.field_nm = 30.0;
  return l;
}

JobCommandMsg cmd(JobKind kind) {
  JobCommandMsg c;
  c.job_id = std::string("j");  // (a literal here trips GCC 12's -Wrestrict false positive)
  c.kind = kind;
  c.target_node_id = limits().node_id;
  return c;
}

std::string reason(const JobCommandMsg& c) {
  try {
    parse_node_job(c, limits());
  } catch (const JobRejected& e) {
    return e.what();
  }
  return "(accepted)";
}

TEST(NodeJob, DefaultsAndGlobalToEngineTips) {
  JobCommandMsg c = cmd(JobKind::approach);
  NodeJob j = parse_node_job(c, limits());
  EXPECT_EQ(j.tips, (std::vector<int>{0, 1, 2}));
  const auto& a = std::get<ApproachJob>(j.params);
  EXPECT_DOUBLE_EQ(a.setpoint_A, 0.5e-9);
  EXPECT_DOUBLE_EQ(a.timeout_s, 60.0);
  EXPECT_DOUBLE_EQ(a.duration_s, 0.0);
  c.target_tips = {6, 4};
  c.values = {{"setpoint_A", 1e-9}, {"bias_V", -1.5}, {"max_coarse_steps", 7}};
  j = parse_node_job(c, limits());
  EXPECT_EQ(j.tips, (std::vector<int>{2, 0}));
  EXPECT_DOUBLE_EQ(std::get<ApproachJob>(j.params).bias_V, -1.5);
  EXPECT_EQ(std::get<ApproachJob>(j.params).max_coarse_steps, 7);
}

TEST(NodeJob, RejectionsNameTheFieldTheValueAndTheRange) {
  auto c = cmd(JobKind::approach);
  c.target_tips = {7};
  EXPECT_EQ(reason(c), "tip 7 does not exist on node 'n1' (it hosts tips [4, 7))");
  c.target_tips = {4, 4};
  EXPECT_EQ(reason(c), "tip 4 is targeted twice");
  c = cmd(JobKind::approach);
  c.values = {{"setpoint_A", -1e-9}};
  EXPECT_EQ(reason(c), "approach: setpoint_A = -1e-09 is out of range, valid (0, 1e-06]");
  c.values = {{"setpoint_A", 1e-9}, {"setpoint_A", 2e-9}};
  EXPECT_EQ(reason(c), "approach: setpoint_A is given more than once");
  c.values = {{"max_coarse_steps", 2.5}};
  EXPECT_EQ(reason(c), "approach: max_coarse_steps = 2.5 must be a whole number");
  c.values = {{"timeout_s", std::nan("")}};
  EXPECT_EQ(reason(c), "approach: timeout_s = nan is not finite");
  c.values = {{"speed", 1.0}, {"zz", 2.0}};
  EXPECT_EQ(reason(c), "approach: unknown parameters 'speed', 'zz'");
  // Absent means the chip's bias; a bias given must tunnel (0 had silently meant the chip's).
  c.values = {{"bias_V", 0.0}};
  EXPECT_EQ(reason(c), "approach: |bias_V| must be at least 0.001 V (no tunnelling current to detect below it), "
                       "got 0 (leave it out for the chip's bias)");
  c = cmd(JobKind::switch_over);
  c.values = {{"average_s", 0.0}};
  EXPECT_EQ(reason(c), "switch_over: average_s = 0 is out of range, valid (0, 60]");
  c = cmd(JobKind::set_parameters);
  EXPECT_EQ(reason(c), "set_parameters: no parameters given");
  c.values = {{"modulation_frequency_hz", 6e4}};
  EXPECT_NE(reason(c).find("modulation_frequency_hz = 60000 is out of range"), std::string::npos);
  c = cmd(JobKind::run);
  EXPECT_EQ(reason(c), "run: give exactly one of duration_s or until_sample");
  c.values = {{"until_sample", 10.5}};
  EXPECT_EQ(reason(c), "run: until_sample = 10.5 must be whole");
  c = cmd(JobKind::litho);
  EXPECT_NE(reason(c).find("litho is not supported"), std::string::npos);
  c = cmd(static_cast<JobKind>(42));
  EXPECT_NE(reason(c).find("unknown job kind 42"), std::string::npos);
  c = cmd(JobKind::run);
  c.job_id.clear();
  EXPECT_EQ(reason(c), "job_id must not be empty");
}

TEST(NodeJob, ScanParametersAndTileSubsets) {
  auto c = cmd(JobKind::scan);
  c.scan = ScanParameters{8.0, 32, 0, 100.0, 0.25, 4, 0};
  NodeJob j = parse_node_job(c, limits());
  auto s = std::get<ScanJob>(j.params);
  EXPECT_EQ(s.spec.tiles_x, 2);  // 4 tiles per tip: square 2 x 2
  EXPECT_EQ(s.spec.tiles_y, 2);
  EXPECT_EQ(s.spec.lines_per_tile(), 32);
  EXPECT_EQ(s.spec.job_id, "j");
  EXPECT_EQ(s.spec.tips, (std::vector<int>{0, 1, 2}));
  EXPECT_TRUE(s.tiles.empty());
  c.values = {{"tiles_x", 4}, {"tile", 3}, {"tile", 1}, {"line_settle_s", 0.01}};
  s = std::get<ScanJob>(parse_node_job(c, limits()).params);
  EXPECT_EQ(s.spec.tiles_x, 4);
  EXPECT_EQ(s.spec.tiles_y, 1);
  EXPECT_EQ(s.tiles, (std::vector<int>{1, 3}));
  EXPECT_DOUBLE_EQ(s.spec.line_settle_s, 0.01);
  c.values = {{"tile", 4}};
  EXPECT_EQ(reason(c), "scan: tile = 4 is not a tile index in [0, 4)");
  c.values = {{"tiles_x", 3}};
  EXPECT_EQ(reason(c), "scan: tiles_x x tiles_y = 3 x 1 does not equal tiles_per_tip = 4");
  c.values = {{"blocks_per_pixel", 7}};  // 250 samples per pixel
  EXPECT_EQ(reason(c), "scan: blocks_per_pixel = 7 does not divide the 250 samples per pixel");
  c.values.clear();
  c.scan.pixels = static_cast<std::uint32_t>(-5);
  EXPECT_EQ(reason(c), "scan: pixels = -5 is out of range, valid [2, 16384]");
  c.scan.pixels = 32;
  c.scan.speed_nm_per_s = 0.0;
  EXPECT_EQ(reason(c), "scan: speed_nm_per_s = 0 is out of range, valid (0, 1e5] nm/s");
  c.scan.speed_nm_per_s = 100.0;
  c.scan.channels = 64;
  EXPECT_NE(reason(c).find("channels = 64 has unknown bits"), std::string::npos);
  c.scan.channels = 0;
  c.scan.tile_nm = 40.0;  // 2 tiles of 40 nm (25 % overlap) span 70 nm > the 30 nm field
  EXPECT_NE(reason(c).find("each tip reaches a field of 30 nm"), std::string::npos);
}

}  // namespace
}  // namespace stmarray::dds
