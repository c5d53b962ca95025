#pragma once
// A stmarray-node process for the integration tests: started with the node's command line (plus
// --die-with-parent, so no node outlives a crashed test), "ready" read from its stdout, stopped by
// a signal of the test's choice (SIGKILL for a crash, SIGTERM for a clean stop).

#include <sys/types.h>

#include <string>
#include <vector>

#include "core/dds/loopback_config.hpp"
#include "core/dds/simulated_chip.hpp"

namespace stmarray::dds::test {

// The command line of a node hosting tips [first, first + count) of `spec` on `loopback`.
std::vector<std::string> node_args(const LoopbackOptions& loopback, const std::string& node_id,
                                   const SimulatedChipSpec& spec, int first, int count);

class NodeProcess {
 public:
  explicit NodeProcess(const std::vector<std::string>& args);
  ~NodeProcess();  // SIGKILL if still running, then reap
  NodeProcess(const NodeProcess&) = delete;
  NodeProcess& operator=(const NodeProcess&) = delete;

  bool wait_ready(double timeout_s);  // true once the node printed "ready"
  void signal(int sig);
  int wait_exit(double timeout_s);  // exit code, 128 + signal, or -1 on timeout
  pid_t pid() const noexcept { return pid_; }

 private:
  pid_t pid_ = -1;
  int stdout_fd_ = -1;
  bool reaped_ = false;
};

}  // namespace stmarray::dds::test
