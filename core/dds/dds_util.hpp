#pragma once
// Small helpers the DDS room's source files share (internal: not part of the API).
#include <chrono>
#include <concepts>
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
// Counts, ids and indices in full (6 significant digits would print 2147483647 as 2.14748e+09).
template <std::integral T>
std::string num(T v) {
  return std::to_string(v);
}

}  // namespace stmarray::dds::detail
