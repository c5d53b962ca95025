#pragma once
// Small helpers the DDS room's source files share (internal: not part of the API).
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <string>

namespace stmarray::dds::detail {

// Wall-clock time, ns since the Unix epoch (message timestamps).
inline std::int64_t wall_ns() {
  using namespace std::chrono;
  return duration_cast<nanoseconds>(system_clock::now().time_since_epoch()).count();
}

// A number for a message or a reason: 6 significant digits.
inline std::string num(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.6g", v);
  return buf;
}

}  // namespace stmarray::dds::detail
