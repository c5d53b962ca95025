#pragma once
// Shared by the integration tests: the simulated array they split across node processes, the
// orchestrator's job sequence (approach, switch-over, each followed by synchronise), and the
// in-process reference as stitcher tiles.

#include <gtest/gtest.h>

#include <memory>
#include <string>
#include <vector>

#include "core/dds/job_requests.hpp"
#include "core/dds/orchestrator.hpp"
#include "core/stitch/stitcher.hpp"
#include "tests/dds/dds_test_support.hpp"
#include "tests/dds/reference_run.hpp"
#include "tests/integration/node_process.hpp"

namespace stmarray::dds::test {

struct NodeSlice {
  std::string node_id;
  int first = 0;
  int count = 0;
};

// Starts one node process per slice and waits until the orchestrator sees them all.
inline std::vector<std::unique_ptr<NodeProcess>> start_nodes(const LoopbackOptions& loopback,
                                                             const SimulatedChipSpec& spec,
                                                             const std::vector<NodeSlice>& slices) {
  std::vector<std::unique_ptr<NodeProcess>> nodes;
  for (const auto& s : slices)
    nodes.push_back(
        std::make_unique<NodeProcess>(node_args(loopback, s.node_id, spec, s.first, s.count)));
  for (auto& n : nodes) EXPECT_TRUE(n->wait_ready(20.0)) << "a node process did not start";
  return nodes;
}

// Approach and switch-over on `nodes` (empty = all), each followed by synchronise().
inline void approach_and_switch(Orchestrator& orc, const ReferenceSteps& steps,
                                const std::vector<std::string>& nodes = {}) {
  JobRequest a = approach_request(steps.setpoint_A, 0.0, steps.approach_timeout_s);
  a.nodes = nodes;
  const JobRecord ar = orc.run(a, 60.0);
  ASSERT_EQ(ar.phase(), JobPhase::done) << ar.reason();
  orc.synchronise(30.0);
  JobRequest s = switch_over_request(steps.settle_s, steps.average_s, steps.switch_timeout_s);
  s.nodes = nodes;
  const JobRecord sr = orc.run(s, 60.0);
  ASSERT_EQ(sr.phase(), JobPhase::done) << sr.reason();
  orc.synchronise(30.0);
}

// The reference ScanResult's tiles as stitcher input, labelled like TileAssembler's.
inline std::vector<stitch::Tile> reference_tiles(const scan::ScanResult& r) {
  std::vector<stitch::Tile> out;
  const int T = r.spec.n_tiles();
  for (const auto& t : r.tiles) {
    stitch::Tile s;
    s.height_nm = t.forward.topography_nm;
    s.pixel_nm = t.pixel_nm;
    s.nominal_origin_nm = t.nominal_origin_nm;
    s.tip = t.tip_id;
    s.id = t.tip_id * T + t.tile;
    s.channels["current_A"] = t.forward.current_A;
    s.channels["didz_A_per_m"] = t.forward.didz_A_per_m;
    out.push_back(std::move(s));
  }
  return out;
}

inline stitch::StitchOptions small_tile_stitch_options() {
  stitch::StitchOptions o;
  o.min_overlap_area_px = 64;
  o.min_window_px = 8;
  o.min_overlap_px = 4;
  o.windows_per_pair = 1;
  o.threads = 1;
  return o;
}

inline bool same_bits(const io::Image& a, const io::Image& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         std::memcmp(a.data(), b.data(), sizeof(float) * static_cast<std::size_t>(a.size())) == 0;
}

}  // namespace stmarray::dds::test
