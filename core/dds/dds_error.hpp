#pragma once
// DDS return codes as C++ exceptions. Entity handles and return codes are int32 in the C API:
// negative values are errors. DdsError keeps the code so callers can tell a timeout apart.

#include <cstdint>
#include <stdexcept>
#include <string>

namespace stmarray::dds {

class DdsError : public std::runtime_error {
 public:
  DdsError(const std::string& operation, std::int32_t code);
  std::int32_t code() const noexcept { return code_; }

 private:
  std::int32_t code_;
};

// Returns value if it is >= 0, else throws DdsError("operation: <Cyclone's text>").
std::int32_t check_dds(std::int32_t value, const char* operation);

}  // namespace stmarray::dds
