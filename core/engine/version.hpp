#pragma once

namespace stmarray {

// Library version, "major.minor.patch".
const char* version() noexcept;

}  // namespace stmarray
