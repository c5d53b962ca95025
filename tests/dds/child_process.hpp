#pragma once
// Child processes for the DDS tests: test_dds re-executes itself (/proc/self/exe) with
//   --stmarray-dds-child ROLE DOMAIN_ID DISCOVERY_TAG [SECONDS]
// and the child plays ROLE on that loopback domain (see child_process_test.cpp, which also
// holds test_dds's main()). Each child prints "ready" on its stdout pipe once its endpoints
// exist, dies with its parent (PR_SET_PDEATHSIG) and exits by itself after SECONDS.
//
// Roles:
//   node_info_writer   one NodeInfo writer (node_id "child-node"), one sample, then idle
//   demo_publisher     every topic, one sample of each per 100 ms (for external DDS tools)
//   print_config       prints the loopback XML for DOMAIN_ID and TAG (for CYCLONEDDS_URI)

#include <sys/types.h>

#include <string>

#include "core/dds/loopback_config.hpp"
#include "tests/support/spawned_process.hpp"

namespace stmarray::dds::test {

class ChildProcess {
 public:
  // SIGKILL if still running, then reap, on destruction.
  ChildProcess(const std::string& role, const LoopbackOptions& options, double lifetime_s);

  // True once the child printed "ready" within timeout_s.
  bool wait_ready(double timeout_s) { return !process_.wait_for_line("ready", timeout_s).empty(); }
  void kill_now() { process_.signal(SIGKILL); }  // no goodbye messages
  // Waits for exit; returns the exit status (or -1 if it did not exit within timeout_s).
  int wait_exit(double timeout_s) { return process_.wait_exit(timeout_s); }
  pid_t pid() const noexcept { return process_.pid(); }

 private:
  stmarray::test::SpawnedProcess process_;
};

}  // namespace stmarray::dds::test
