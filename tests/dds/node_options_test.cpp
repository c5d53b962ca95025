// parse_node_options (stmarray-node's and `python -m stmarray node`'s command line): --help
// documents every option with its default, integers outside their field are refused rather
// than truncated, and --tips takes a count of at least one, as the tip-range check says.

#include "core/dds/node_options.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

namespace stmarray::dds {
namespace {

NodeOptions parse(std::vector<std::string> args) {
  args.insert(args.begin(), {"--domain", "190"});
  return parse_node_options(args);
}

std::string error_of(const std::vector<std::string>& args) {
  try {
    parse(args);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "(accepted)";
}

// The help text of one option, its wrapped lines joined by single spaces.
std::string help_of(const std::string& usage, const std::string& option) {
  const std::size_t at = usage.find("\n  " + option);
  if (at == std::string::npos) return "(no such option)";
  std::size_t end = usage.find("\n  -", at + 1);
  end = std::min(end, usage.find("\n\n", at + 1));
  std::string text;
  bool blank = false;
  for (char c : usage.substr(at + 3 + option.size(), end - at - 3 - option.size())) {
    const bool b = c == ' ' || c == '\n';
    if (!b && blank && !text.empty()) text += ' ';
    if (!b) text += c;
    blank = b;
  }
  return text;
}

TEST(NodeOptions, HelpDocumentsEveryOptionWithItsDefault) {
  const NodeOptions o = parse_node_options({"--help", "--no-such-option"});
  EXPECT_TRUE(o.help);  // --help ends parsing, as in argparse
  const std::string u = node_usage();
  for (const char* option : {"--domain N",
                             "--tag TAG",
                             "--node-id ID",
                             "--config FILE",
                             "--lease-s L",
                             "--participant-lease-s L",
                             "--telemetry-rate-hz R",
                             "--die-with-parent",
                             "--n-tips-total N",
                             "--seed S",
                             "--grid-cols C",
                             "--pitch-nm P",
                             "--field-nm F",
                             "--calibration-errors",
                             "--channels dedicated|shared",
                             "--tips-per-channel K",
                             "--surface corrugated|si100",
                             "--surface-seed S",
                             "--actuator piezotube|mems",
                             "--initial-gap-nm G",
                             "--bias-V V",
                             "--no-noise",
                             "--first-tip A",
                             "--tips COUNT",
                             "--threads T"}) {
    const std::size_t at = u.find("\n  " + std::string(option));
    ASSERT_NE(at, std::string::npos) << option;
    const char after = u[at + 3 + std::string(option).size()];
    EXPECT_TRUE(after == ' ' || after == '\n') << option;
  }
  // Defaults as a default NodeConfig has them, with units.
  EXPECT_EQ(help_of(u, "--initial-gap-nm G"),
            "gap at full retraction before the approach, nm, positive (default 600)");
  EXPECT_EQ(help_of(u, "--bias-V V"), "sample bias, V, non-zero in [-20, 20] (default -2.5)");
  EXPECT_EQ(help_of(u, "--actuator piezotube|mems"), "the z actuator (default piezotube)");
  EXPECT_EQ(help_of(u, "--tips COUNT"),
            "how many tips from A it hosts, integer >= 1 (default: A to the end of the array)");
  EXPECT_NE(help_of(u, "--telemetry-rate-hz R").find("Hz, in (0, 1000] (default 1000)"),
            std::string::npos);
  for (std::size_t start = 0, end; start < u.size(); start = end + 1) {
    end = u.find('\n', start);
    EXPECT_LE(end - start, 80u) << u.substr(start, end - start);
  }
}

TEST(NodeOptions, TipsIsACountOfAtLeastOneAndLeftOutMeansToTheEnd) {
  EXPECT_NE(error_of({"--tips", "0"}).find("--tips must be an integer in [1, 65536], got 0"),
            std::string::npos);
  const NodeOptions rest = parse({"--n-tips-total", "6", "--first-tip", "2"});
  EXPECT_EQ(rest.config.resolved_n_tips(), 4);
  EXPECT_EQ(rest.config.node_id, "node-2");
  EXPECT_EQ(parse({"--n-tips-total", "6", "--first-tip", "2", "--tips", "3"}).config.n_tips, 3);
  EXPECT_NE(
      error_of({"--n-tips-total", "4", "--first-tip", "4"})
          .find("--first-tip 4 is not a tip of the array: --n-tips-total 4 gives tips [0, 4)"),
      std::string::npos);
  EXPECT_NE(error_of({"--n-tips-total", "4", "--first-tip", "2", "--tips", "3"})
                .find("leave --tips out to host tips 2 to 3"),
            std::string::npos);
}

TEST(NodeOptions, IntegersOutsideTheirFieldAreRefusedNotTruncated) {
  // 2^32 + 2 cast to int is 2.
  EXPECT_NE(error_of({"--tips", "4294967298"}).find("--tips must be an integer in [1, 65536]"),
            std::string::npos);
  EXPECT_NE(error_of({"--n-tips-total", "4294967297"}).find("--n-tips-total must be"),
            std::string::npos);
  EXPECT_NE(error_of({"--threads", "4294967297"}).find("--threads must be an integer in [1, 256]"),
            std::string::npos);
  EXPECT_NE(error_of({"--grid-cols", "-1"}).find("--grid-cols must be"), std::string::npos);
  EXPECT_NE(error_of({"--tips-per-channel", "0"}).find("--tips-per-channel must be"),
            std::string::npos);
  EXPECT_NE(error_of({"--seed", "99999999999999999999"})
                .find("--seed must be an integer in [0, 2^64 - 1], got 99999999999999999999"),
            std::string::npos);
  // strtoull alone reads "-1" as 2^64 - 1.
  EXPECT_NE(error_of({"--surface-seed", "-1"}).find("--surface-seed must be an integer in [0,"),
            std::string::npos);
  EXPECT_NE(error_of({"--seed", "1.5"}).find("--seed expects an integer, got '1.5'"),
            std::string::npos);
  EXPECT_NE(error_of({"--domain", "231"}).find("--domain must be an integer in [0, 230], got 231"),
            std::string::npos);
  EXPECT_EQ(parse({"--seed", "18446744073709551615"}).config.chip.seed, 18446744073709551615ull);
}

TEST(NodeOptions, UsageErrorsShowTheSynopsisNotTheWholeHelp) {
  const std::string e = error_of({"--bogus"});
  EXPECT_NE(e.find("unknown option '--bogus'"), std::string::npos);
  EXPECT_NE(e.find("usage: stmarray-node --domain N"), std::string::npos);
  EXPECT_EQ(e.find("--tips COUNT "), std::string::npos);  // no per-option help lines
}

}  // namespace
}  // namespace stmarray::dds
