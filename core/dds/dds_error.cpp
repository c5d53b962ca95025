#include "core/dds/dds_error.hpp"

#include <dds/dds.h>

namespace stmarray::dds {

DdsError::DdsError(const std::string& operation, std::int32_t code)
    : std::runtime_error(operation + " failed: " + dds_strretcode(code) + " (" +
                         std::to_string(code) + ")"),
      code_(code) {}

std::int32_t check_dds(std::int32_t value, const char* operation) {
  if (value < 0) throw DdsError(operation, value);
  return value;
}

}  // namespace stmarray::dds
