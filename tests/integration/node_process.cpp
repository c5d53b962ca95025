#include "tests/integration/node_process.hpp"

#include <cstdio>

namespace stmarray::dds::test {

std::vector<std::string> node_args(const LoopbackOptions& loopback, const std::string& node_id,
                                   const SimulatedChipSpec& s, int first, int count) {
  auto d = [](double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.17g", v);
    return std::string(buf);
  };
  std::vector<std::string> a = {"--domain",
                                std::to_string(loopback.domain_id),
                                "--node-id",
                                node_id,
                                "--seed",
                                std::to_string(s.seed),
                                "--n-tips-total",
                                std::to_string(s.n_tips_total),
                                "--first-tip",
                                std::to_string(first),
                                "--tips",
                                std::to_string(count),
                                "--grid-cols",
                                std::to_string(s.grid_cols),
                                "--pitch-nm",
                                d(s.pitch_nm),
                                "--field-nm",
                                d(s.field_nm),
                                "--initial-gap-nm",
                                d(s.initial_gap_nm),
                                "--bias-V",
                                d(s.bias_V),
                                "--surface",
                                to_string(s.surface),
                                "--surface-seed",
                                std::to_string(s.surface_seed),
                                "--actuator",
                                to_string(s.actuator),
                                "--channels",
                                to_string(s.channels),
                                "--tips-per-channel",
                                std::to_string(s.tips_per_channel),
                                "--participant-lease-s",
                                d(loopback.participant_lease_s)};
  if (!loopback.discovery_tag.empty()) {
    a.push_back("--tag");
    a.push_back(loopback.discovery_tag);
  }
  if (!s.noise) a.push_back("--no-noise");
  if (s.calibration_errors) a.push_back("--calibration-errors");
  return a;
}

namespace {
std::vector<std::string> with_exe(const std::vector<std::string>& args) {
  std::vector<std::string> out = {STMARRAY_NODE_EXE};
  out.insert(out.end(), args.begin(), args.end());
  out.push_back("--die-with-parent");
  return out;
}
}  // namespace

NodeProcess::NodeProcess(const std::vector<std::string>& args)
    : process_(STMARRAY_NODE_EXE, with_exe(args)) {}

}  // namespace stmarray::dds::test
