#include "core/dds/node_options.hpp"

#include <signal.h>
#include <sys/prctl.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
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

// An integer in [lo, hi]: out-of-range values are refused rather than cast into the field (a
// --tips of 2^32 + 2 would otherwise host 2 tips).
long long to_int(const std::string& opt, const std::string& v, long long lo, long long hi) {
  char* end = nullptr;
  errno = 0;
  const long long x = std::strtoll(v.c_str(), &end, 10);
  if (v.empty() || end == nullptr || *end != '\0')
    throw std::invalid_argument(opt + " expects an integer, got '" + v + "'");
  if (errno == ERANGE || x < lo || x > hi)
    throw std::invalid_argument(opt + " must be an integer in [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "], got " + v);
  return x;
}

// Seeds span the whole uint64 range; strtoull alone would read "-1" as 2^64 - 1.
std::uint64_t to_seed(const std::string& opt, const std::string& v) {
  const bool digits = !v.empty() && v.find_first_not_of("0123456789") == std::string::npos;
  const bool negative =
      v.size() > 1 && v[0] == '-' && v.find_first_not_of("0123456789", 1) == std::string::npos;
  errno = 0;
  const unsigned long long x = digits ? std::strtoull(v.c_str(), nullptr, 10) : 0;
  if (negative || (digits && errno == ERANGE))
    throw std::invalid_argument(opt + " must be an integer in [0, 2^64 - 1], got " + v);
  if (!digits) throw std::invalid_argument(opt + " expects an integer, got '" + v + "'");
  return static_cast<std::uint64_t>(x);
}

std::string synopsis() {
  return "usage: stmarray-node --domain N [--tag TAG] [--node-id ID] [--seed S]\n"
         "         [--n-tips-total N] [--first-tip A] [--tips COUNT] [--grid-cols C]\n"
         "         [--pitch-nm P] [--field-nm F] [--calibration-errors]\n"
         "         [--channels dedicated|shared] [--tips-per-channel K]\n"
         "         [--surface corrugated|si100] [--surface-seed S]\n"
         "         [--actuator piezotube|mems] [--initial-gap-nm G] [--bias-V V]\n"
         "         [--no-noise] [--threads T] [--telemetry-rate-hz R] [--lease-s L]\n"
         "         [--participant-lease-s L] [--config CYCLONE_XML_FILE]\n"
         "         [--die-with-parent]\n";
}

constexpr const char* kSeeHelp = "--help describes every option";
constexpr long long kMaxTips = 65536;  // SimulatedChipSpec::n_tips_total's bound

std::string g(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", v);
  return buf;
}

std::atomic<Node*> g_node{nullptr};

extern "C" void on_stop_signal(int) {
  Node* n = g_node.load();
  if (n != nullptr) n->request_stop();
}

}  // namespace

std::string node_usage() {
  const NodeConfig d;  // the defaults, so the help cannot drift from them
  const SimulatedChipSpec& chip = d.chip;
  std::string u =
      synopsis() +
      "Hosts tips [A, A + COUNT) of a simulated array on a DDS domain (loopback only\n"
      "unless --config is given) until SIGINT or SIGTERM; then withdraws every tip and\n"
      "leaves.\n";
  auto dv = [](const std::string& v) { return "(default " + v + ")"; };
  auto section = [&u](const char* title) { u += std::string("\n") + title + ":\n"; };
  // One option: its name, then its help wrapped to 80 columns from column 30. A bracketed
  // group ("(default 10)", "[0, 2^64 - 1]") is never broken across lines.
  auto opt = [&u](const std::string& name, std::string text, const std::string& tail = "") {
    constexpr std::size_t kColumn = 30, kWidth = 80;
    if (!tail.empty()) text += " " + tail;
    std::vector<std::string> words(1);
    int depth = 0;
    for (char ch : text) {
      if (ch == '(' || ch == '[') ++depth;
      if (ch == ')' || ch == ']') --depth;
      if (ch == ' ' && depth == 0) {
        words.emplace_back();
      } else {
        words.back() += ch;
      }
    }
    std::string line = "  " + name;
    if (line.size() + 1 >= kColumn) {
      u += line + "\n";
      line.clear();
    }
    line.resize(kColumn, ' ');
    bool first = true;
    for (const std::string& w : words) {
      if (!first && line.size() + 1 + w.size() > kWidth) {
        u += line + "\n";
        line = std::string(kColumn, ' ');
        first = true;
      }
      line += (first ? "" : " ") + w;
      first = false;
    }
    u += line + "\n";
  };
  section("DDS");
  opt("--domain N", "DDS domain id, integer in [0, " + std::to_string(kMaxDomainId) + "]",
      "(required)");
  opt("--tag TAG", "discovery tag: only participants with the same tag see this node",
      "(default: none)");
  opt("--node-id ID", "the id the orchestrator addresses this node by",
      "(default: node-A, A the first tip)");
  opt("--config FILE", "a Cyclone DDS XML configuration (e.g. one node per host)",
      "(default: loopback only)");
  opt("--lease-s L", "liveliness lease, s, in (0, 3600]: a node silent this long counts as lost",
      dv(g(d.qos.liveliness_lease_s)));
  opt("--participant-lease-s L", "DDS participant lease, s, in (0, 3600]",
      dv(g(d.loopback.participant_lease_s)));
  opt("--telemetry-rate-hz R", "telemetry samples per second, Hz, in (0, 1000]",
      dv(g(d.telemetry_rate_hz)));
  opt("--die-with-parent", "(Linux) exit when the process that started the node exits");
  section("The array (every node of one array gives the same values)");
  opt("--n-tips-total N", "tips in the whole array, integer in [1, 65536]",
      dv(std::to_string(chip.n_tips_total)));
  opt("--seed S", "the array's seed (noise, calibration errors), integer in [0, 2^64 - 1]",
      dv(std::to_string(chip.seed)));
  opt("--grid-cols C", "tips per row of the chip's grid, integer >= 0; 0 = ceil(sqrt(N))",
      dv(std::to_string(chip.grid_cols)));
  opt("--pitch-nm P", "tip spacing on the chip, nm, >= 0; 0 = every tip over the same spot",
      dv(g(chip.pitch_nm)));
  opt("--field-nm F", "side of the square field each scanner reaches, nm, positive",
      dv(g(chip.field_nm)));
  opt("--calibration-errors", "draw per-tip lateral calibration errors from the seed",
      "(default: none)");
  opt("--channels dedicated|shared", "one preamp per tip, or tips sharing a preamp",
      dv(to_string(chip.channels)));
  opt("--tips-per-channel K", "tips per shared preamp, integer >= 1, shared only",
      dv(std::to_string(chip.tips_per_channel)));
  opt("--surface corrugated|si100", "the simulated sample", dv(to_string(chip.surface)));
  opt("--surface-seed S", "the Si(100) surface's seed, integer in [0, 2^64 - 1], si100 only",
      dv(std::to_string(chip.surface_seed)));
  opt("--actuator piezotube|mems", "the z actuator", dv(to_string(chip.actuator)));
  opt("--initial-gap-nm G", "gap at full retraction before the approach, nm, positive",
      dv(g(chip.initial_gap_nm)));
  opt("--bias-V V", "sample bias, V, non-zero in [-20, 20]", dv(g(chip.bias_V)));
  opt("--no-noise", "switch off shot, preamp and thermal noise", "(default: noise on)");
  section("This node");
  opt("--first-tip A", "the first tip it hosts, integer in [0, N)",
      dv(std::to_string(d.first_tip)));
  opt("--tips COUNT", "how many tips from A it hosts, integer >= 1",
      "(default: A to the end of the array)");
  opt("--threads T", "engine threads, integer in [1, 256]", dv(std::to_string(chip.threads)));
  opt("-h, --help", "print this help and exit");
  return u;
}

NodeOptions parse_node_options(const std::vector<std::string>& args) {
  NodeOptions o;
  NodeConfig& c = o.config;
  bool have_domain = false, have_id = false, have_tips = false;
  for (std::size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    auto value = [&]() -> const std::string& {
      if (i + 1 >= args.size()) throw std::invalid_argument(a + " needs a value");
      return args[++i];
    };
    if (a == "-h" || a == "--help") {
      o.help = true;
      return o;
    } else if (a == "--node-id") {
      c.node_id = value();
      have_id = true;
    } else if (a == "--domain") {
      c.loopback.domain_id = static_cast<std::uint32_t>(to_int(a, value(), 0, kMaxDomainId));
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
      c.chip.seed = to_seed(a, value());
    } else if (a == "--n-tips-total") {
      c.chip.n_tips_total = static_cast<int>(to_int(a, value(), 1, kMaxTips));
    } else if (a == "--first-tip") {
      c.first_tip = static_cast<int>(to_int(a, value(), 0, kMaxTips - 1));
    } else if (a == "--tips") {
      // NodeConfig's n_tips = 0 ("to the end") is spelt by leaving --tips out: a count of 0
      // hosting every tip would contradict the range check's "count >= 1".
      c.n_tips = static_cast<int>(to_int(a, value(), 1, kMaxTips));
      have_tips = true;
    } else if (a == "--grid-cols") {
      c.chip.grid_cols = static_cast<int>(to_int(a, value(), 0, kMaxTips));
    } else if (a == "--pitch-nm") {
      c.chip.pitch_nm = to_double(a, value());
    } else if (a == "--field-nm") {
      c.chip.field_nm = to_double(a, value());
    } else if (a == "--calibration-errors") {
      c.chip.calibration_errors = true;
    } else if (a == "--channels") {
      c.chip.channels = parse_channels(value());
    } else if (a == "--tips-per-channel") {
      c.chip.tips_per_channel = static_cast<int>(to_int(a, value(), 1, kMaxTips));
    } else if (a == "--surface") {
      c.chip.surface = parse_surface_kind(value());
    } else if (a == "--surface-seed") {
      c.chip.surface_seed = to_seed(a, value());
    } else if (a == "--actuator") {
      c.chip.actuator = parse_actuator(value());
    } else if (a == "--initial-gap-nm") {
      c.chip.initial_gap_nm = to_double(a, value());
    } else if (a == "--bias-V") {
      c.chip.bias_V = to_double(a, value());
    } else if (a == "--no-noise") {
      c.chip.noise = false;
    } else if (a == "--threads") {
      c.chip.threads = static_cast<int>(to_int(a, value(), 1, 256));
    } else if (a == "--telemetry-rate-hz") {
      c.telemetry_rate_hz = to_double(a, value());
    } else if (a == "--lease-s") {
      c.qos.liveliness_lease_s = to_double(a, value());
    } else if (a == "--participant-lease-s") {
      c.loopback.participant_lease_s = to_double(a, value());
    } else if (a == "--die-with-parent") {
      o.die_with_parent = true;
    } else {
      throw std::invalid_argument("unknown option '" + a + "'\n" + synopsis() + kSeeHelp);
    }
  }
  if (!have_domain) throw std::invalid_argument("--domain is required\n" + synopsis() + kSeeHelp);
  // The range in the options' own names (NodeConfig::validate would name the fields).
  const int n = c.chip.n_tips_total;
  if (c.first_tip >= n)
    throw std::invalid_argument("--first-tip " + std::to_string(c.first_tip) +
                                " is not a tip of the array: --n-tips-total " + std::to_string(n) +
                                " gives tips [0, " + std::to_string(n) + ")");
  if (have_tips && c.first_tip + static_cast<long long>(c.n_tips) > n)
    throw std::invalid_argument("--first-tip " + std::to_string(c.first_tip) + " --tips " +
                                std::to_string(c.n_tips) + " reaches past the array's " +
                                std::to_string(n) + " tips (--n-tips-total); leave --tips out " +
                                "to host tips " + std::to_string(c.first_tip) + " to " +
                                std::to_string(n - 1));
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
