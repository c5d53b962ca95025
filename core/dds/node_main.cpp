// stmarray-node: hosts one chip of a simulated array on a DDS domain (see node_options.hpp).

#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "core/dds/node_options.hpp"

int main(int argc, char** argv) {
  try {
    const std::vector<std::string> args(argv + 1, argv + argc);
    const stmarray::dds::NodeOptions options = stmarray::dds::parse_node_options(args);
    if (options.help) {
      std::fputs(stmarray::dds::node_usage().c_str(), stdout);
      return 0;
    }
    return stmarray::dds::run_node_main(options);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "stmarray-node: %s\n", e.what());
    return 2;
  }
}
