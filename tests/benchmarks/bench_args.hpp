#pragma once
// What every benchmark executable shares: its command line (--smoke, --json FILE) and the
// process CPU clock.
#include <cstdio>
#include <cstring>
#include <ctime>
#include <optional>
#include <string>

namespace stmarray::bench {

struct BenchArgs {
  bool smoke = false;  // short fixed run for `make test`
  std::string json;    // write machine-readable results here (empty: none)
};

// nullopt (after printing the usage line) on anything else.
inline std::optional<BenchArgs> parse_bench_args(int argc, char** argv) {
  BenchArgs a;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--smoke") == 0) {
      a.smoke = true;
    } else if (std::strcmp(argv[i], "--json") == 0 && i + 1 < argc) {
      a.json = argv[++i];
    } else {
      std::fprintf(stderr, "usage: %s [--smoke] [--json FILE]\n", argv[0]);
      return std::nullopt;
    }
  }
  return a;
}

// Process CPU time, s.
inline double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

}  // namespace stmarray::bench
