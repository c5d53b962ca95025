#pragma once
// A stmarray-node process for the integration tests: started with the node's command line (plus
// --die-with-parent, so no node outlives a crashed test), "ready" read from its stdout, stopped by
// a signal of the test's choice (SIGKILL for a crash, SIGTERM for a clean stop).

#include <sys/types.h>

#include <string>
#include <vector>

#include "core/dds/loopback_config.hpp"
#include "core/dds/simulated_chip.hpp"
#include "tests/support/spawned_process.hpp"

namespace stmarray::dds::test {

// The command line of a node hosting tips [first, first + count) of `spec` on `loopback`.
std::vector<std::string> node_args(const LoopbackOptions& loopback, const std::string& node_id,
                                   const SimulatedChipSpec& spec, int first, int count);

class NodeProcess {
 public:
  explicit NodeProcess(const std::vector<std::string>& args);  // SIGKILL and reap at the end

  // true once the node printed "ready"
  bool wait_ready(double timeout_s) { return !process_.wait_for_line("ready", timeout_s).empty(); }
  void signal(int sig) { process_.signal(sig); }
  int wait_exit(double timeout_s) { return process_.wait_exit(timeout_s); }  // or -1: timeout
  pid_t pid() const noexcept { return process_.pid(); }

 private:
  stmarray::test::SpawnedProcess process_;
};

}  // namespace stmarray::dds::test
