#include "tips/tip_bank.hpp"

#include <stdexcept>
#include <string>

namespace stmarray::tips {

void TipBank::require_idle(const char* what) const {
  const std::thread::id owner = run_thread_.load(std::memory_order_acquire);
  if (owner != std::thread::id{} && owner != std::this_thread::get_id())
    throw std::logic_error(std::string(what) +
                           ": an engine is stepping this tip bank (a run in another thread); call it "
                           "from the run's progress callback or observer, or after the run returns");
}

}  // namespace stmarray::tips
