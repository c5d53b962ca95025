#include "core/engine/version.hpp"

namespace stmarray {

const char* version() noexcept { return "0.1.0"; }

}  // namespace stmarray
