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

// Whether FILE can be written, checked before a run of minutes ends in "cannot write" (a file
// that did not exist is not left behind).
inline bool json_writable(const std::string& path) {
  std::FILE* existing = std::fopen(path.c_str(), "r");
  if (existing != nullptr) std::fclose(existing);
  std::FILE* f = std::fopen(path.c_str(), "a");
  if (f == nullptr) return false;
  std::fclose(f);
  if (existing == nullptr) std::remove(path.c_str());
  return true;
}

// False (after saying why) when --json (given) names no file or one that cannot be written.
inline bool check_json_path(const char* program, const std::string& path, bool given) {
  if (given && path.empty()) {
    std::fprintf(stderr, "%s: --json needs a file name\n", program);
    return false;
  }
  if (path.empty() || json_writable(path)) return true;
  std::fprintf(stderr, "%s: --json %s: cannot write this file (is the folder there and writable?)\n",
               program, path.c_str());
  return false;
}

// nullopt (after printing the usage line, or why the --json file cannot be written) on anything
// else.
inline std::optional<BenchArgs> parse_bench_args(int argc, char** argv) {
  BenchArgs a;
  bool json_given = false;
  for (int i = 1; i < argc; ++i) {
    if (std::strcmp(argv[i], "--smoke") == 0) {
      a.smoke = true;
    } else if (std::strcmp(argv[i], "--json") == 0 && i + 1 < argc) {
      a.json = argv[++i];
      json_given = true;
    } else {
      std::fprintf(stderr, "usage: %s [--smoke] [--json FILE]\n", argv[0]);
      return std::nullopt;
    }
  }
  if (!check_json_path(argv[0], a.json, json_given)) return std::nullopt;
  return a;
}

// Process CPU time, s.
inline double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

}  // namespace stmarray::bench
