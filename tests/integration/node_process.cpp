#include "tests/integration/node_process.hpp"

#include <poll.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <thread>

extern char** environ;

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

NodeProcess::NodeProcess(const std::vector<std::string>& args_in) {
  int fds[2];
  if (pipe(fds) != 0) throw std::runtime_error("pipe() failed");
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  posix_spawn_file_actions_addclose(&actions, fds[1]);
  std::vector<std::string> args = {STMARRAY_NODE_EXE};
  args.insert(args.end(), args_in.begin(), args_in.end());
  args.push_back("--die-with-parent");
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  argv.push_back(nullptr);
  const int rc = posix_spawn(&pid_, STMARRAY_NODE_EXE, &actions, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);
  if (rc != 0) {
    close(fds[0]);
    throw std::runtime_error(std::string("posix_spawn ") + STMARRAY_NODE_EXE + ": " +
                             std::strerror(rc));
  }
  stdout_fd_ = fds[0];
}

NodeProcess::~NodeProcess() {
  if (!reaped_ && pid_ > 0) {
    kill(pid_, SIGKILL);
    waitpid(pid_, nullptr, 0);
  }
  if (stdout_fd_ >= 0) close(stdout_fd_);
}

bool NodeProcess::wait_ready(double timeout_s) {
  std::string seen;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (seen.find("ready") == std::string::npos) {
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return false;
    pollfd p{stdout_fd_, POLLIN, 0};
    if (poll(&p, 1, static_cast<int>(left.count())) <= 0) return false;
    char buf[256];
    const ssize_t n = read(stdout_fd_, buf, sizeof buf);
    if (n <= 0) return false;
    seen.append(buf, static_cast<std::size_t>(n));
  }
  return true;
}

void NodeProcess::signal(int sig) {
  if (pid_ > 0 && !reaped_) kill(pid_, sig);
}

int NodeProcess::wait_exit(double timeout_s) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < deadline) {
    int status = 0;
    const pid_t r = waitpid(pid_, &status, WNOHANG);
    if (r == pid_) {
      reaped_ = true;
      return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  return -1;
}

}  // namespace stmarray::dds::test
