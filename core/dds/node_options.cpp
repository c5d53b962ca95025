#include "core/dds/node_options.hpp"

#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

namespace stmarray::dds {
namespace {

double to_double(const std::string& opt, const std::string& v) {
  char* end = nullptr;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || end == nullptr || *end != '\0')
    throw std::invalid_argument(opt + " expects a number, got '" + v + "'");
  return x;
}

long long to_int(const std::string& opt, const std::string& v) {
  char* end = nullptr;
  const long long x = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || end == nullptr || *end != '\0')
    throw std::invalid_argument(opt + " expects an integer, got '" + v + "'");
  return x;
}

std::atomic<Node*> g_node{nullptr};

extern "C" void on_stop_signal(int) {
  Node* n = g_node.load();
  if (n != nullptr) n->request_stop();
}

}  // namespace

std::string node_usage() {
  return "usage: stmarray-node --domain N [--tag TAG] [--node-id ID] [--seed S]\n"
         "         [--n-tips-total N] [--first-tip A] [--tips COUNT] [--grid-cols C]\n"
         "         [--pitch-nm P] [--field-nm F] [--calibration-errors]\n"
         "         [--channels dedicated|shared] [--tips-per-channel K]\n"
         "         [--surface corrugated|si100] [--surface-seed S] [--actuator piezotube|mems]\n"
         "         [--initial-gap-nm G] [--bias-V V] [--no-noise] [--threads T]\n"
         "         [--telemetry-rate-hz R] [--lease-s L] [--participant-lease-s L]\n"
         "         [--config CYCLONE_XML_FILE] [--die-with-parent]\n"
         "Hosts tips [A, A + COUNT) of a simulated array on a DDS domain (loopback only unless\n"
         "--config is given) until SIGINT or SIGTERM; then withdraws every tip and leaves.\n";
}

NodeOptions parse_node_options(const std::vector<std::string>& args) {
  NodeOptions o;
  NodeConfig& c = o.config;
  bool have_domain = false, have_id = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw std::invalid_argument(a + " needs a value");
      return args[++i];
    };
    if (a == "-h" || a == "--help") {
      o.help = true;
    } else if (a == "--node-id") {
      c.node_id = value();
      have_id = true;
    } else if (a == "--domain") {
      const long long d = to_int(a, value());
      if (d < 0 || d > kMaxDomainId)
        throw std::invalid_argument("--domain must be in [0, 230], got " + std::to_string(d));
      c.loopback.domain_id = static_cast<std::uint32_t>(d);
      have_domain = true;
    } else if (a == "--tag") {
      c.loopback.discovery_tag = value();
    } else if (a == "--config") {
      const std::string path = value();
      std::ifstream f(path);
      if (!f) throw std::invalid_argument("--config: cannot read '" + path + "'");
      std::stringstream ss;
      ss << f.rdbuf();
      c.config_xml = ss.str();
    } else if (a == "--seed") {
      const long long s = to_int(a, value());
      if (s < 0) throw std::invalid_argument("--seed must be >= 0");
      c.chip.seed = static_cast<std::uint64_t>(s);
    } else if (a == "--n-tips-total") {
      c.chip.n_tips_total = static_cast<int>(to_int(a, value()));
    } else if (a == "--first-tip") {
      c.first_tip = static_cast<int>(to_int(a, value()));
    } else if (a == "--tips") {
      c.n_tips = static_cast<int>(to_int(a, value()));
      if (c.n_tips < 0) throw std::invalid_argument("--tips must be >= 0 (0 = to the end)");
    } else if (a == "--grid-cols") {
      c.chip.grid_cols = static_cast<int>(to_int(a, value()));
    } else if (a == "--pitch-nm") {
      c.chip.pitch_nm = to_double(a, value());
    } else if (a == "--field-nm") {
      c.chip.field_nm = to_double(a, value());
    } else if (a == "--calibration-errors") {
      c.chip.calibration_errors = true;
    } else if (a == "--channels") {
      c.chip.channels = parse_channels(value());
    } else if (a == "--tips-per-channel") {
      c.chip.tips_per_channel = static_cast<int>(to_int(a, value()));
    } else if (a == "--surface") {
      c.chip.surface = parse_surface_kind(value());
    } else if (a == "--surface-seed") {
      c.chip.surface_seed = static_cast<std::uint64_t>(to_int(a, value()));
    } else if (a == "--actuator") {
      c.chip.actuator = parse_actuator(value());
    } else if (a == "--initial-gap-nm") {
      c.chip.initial_gap_nm = to_double(a, value());
    } else if (a == "--bias-V") {
      c.chip.bias_V = to_double(a, value());
    } else if (a == "--no-noise") {
      c.chip.noise = false;
    } else if (a == "--threads") {
      c.chip.threads = static_cast<int>(to_int(a, value()));
    } else if (a == "--telemetry-rate-hz") {
      c.telemetry_rate_hz = to_double(a, value());
    } else if (a == "--lease-s") {
      c.qos.liveliness_lease_s = to_double(a, value());
    } else if (a == "--participant-lease-s") {
      c.loopback.participant_lease_s = to_double(a, value());
    } else if (a == "--die-with-parent") {
      o.die_with_parent = true;
    } else {
      throw std::invalid_argument("unknown option '" + a + "'\n" + node_usage());
    }
  }
  if (o.help) return o;
  if (!have_domain) throw std::invalid_argument("--domain is required\n" + node_usage());
  if (!have_id) c.node_id = "node-" + std::to_string(c.first_tip);
  c.validate();
  return o;
}

int run_node_main(const NodeOptions& options) {
  if (options.die_with_parent) prctl(PR_SET_PDEATHSIG, SIGKILL);
  Node node(options.config);
  g_node.store(&node);
  struct sigaction sa = {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, nullptr);
  sigaction(SIGTERM, &sa, nullptr);
  node.start();
  std::printf("ready %s domain %u tips [%d, %d)\n", options.config.node_id.c_str(),
              options.config.loopback.domain_id, options.config.first_tip,
              options.config.first_tip + options.config.resolved_n_tips());
  std::fflush(stdout);
  while (!node.stop_requested()) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  node.stop();
  g_node.store(nullptr);
  const NodeCounters n = node.counters();
  std::fprintf(stderr,
               "node %s stopped: %llu jobs accepted, %llu rejected, %llu done, %llu failed, "
               "%llu lines, %llu telemetry samples\n",
               options.config.node_id.c_str(), (unsigned long long)n.jobs_accepted,
               (unsigned long long)n.jobs_rejected, (unsigned long long)n.jobs_done,
               (unsigned long long)n.jobs_failed, (unsigned long long)n.lines_published,
               (unsigned long long)n.telemetry_published);
  return 0;
}

}  // namespace stmarray::dds
