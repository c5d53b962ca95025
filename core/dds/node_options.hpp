#pragma once
// Command-line options of a node (stmarray-node and `python -m stmarray node`), parsed into a
// NodeConfig. One parser for both, so the two spell every option the same way.
//
//   --node-id ID            default node-<first-tip>
//   --domain N              DDS domain id, [0, 230] (required)
//   --tag TAG               discovery tag; participants with another tag ignore this node
//   --config FILE           a Cyclone XML configuration (one node per host) instead of loopback
//   --seed S --n-tips-total N --first-tip A --tips COUNT (>= 1; omitted: to the end)
//   --grid-cols C --pitch-nm P --field-nm F --calibration-errors
//   --channels dedicated|shared --tips-per-channel K
//   --surface corrugated|si100 --surface-seed S --actuator piezotube|mems
//   --initial-gap-nm G --bias-V V --no-noise --threads T
//   --telemetry-rate-hz R --lease-s L --participant-lease-s L
//   --die-with-parent       (Linux) exit when the process that started the node exits
//
// Errors throw std::invalid_argument with the option and what is valid; integers out of their
// field's range are refused, never truncated. node_usage() is the --help text: every option with
// its units, range and default (taken from a default NodeConfig).

#include <string>
#include <vector>

#include "core/dds/node.hpp"

namespace stmarray::dds {

struct NodeOptions {
  NodeConfig config;
  bool die_with_parent = false;
  bool help = false;
};

NodeOptions parse_node_options(const std::vector<std::string>& args);
std::string node_usage();

// Runs a node until SIGINT or SIGTERM (installs handlers), printing "ready <node_id>" on stdout
// once it listens. Returns the process exit code (0 on a clean stop).
int run_node_main(const NodeOptions& options);

}  // namespace stmarray::dds
