// ZLoopBank's di/dz set-point glides (see z_loop_bank.hpp, glide_didz_setpoint).
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "core/loop/z_loop_bank.hpp"
#include "sim/units.hpp"

namespace stmarray::loop {

void ZLoopBank::glide_didz_setpoint(Eigen::Index k, std::vector<double> ln_path) {
  check(k);
  if (mode(k) != ZMode::constant_didz)
    throw std::logic_error("glide_didz_setpoint: tip " + std::to_string(k) + " is " +
                           to_string(mode(k)) + ", not constant_didz");
  if (ln_path.empty()) throw std::invalid_argument("glide_didz_setpoint: the path is empty");
  for (double v : ln_path)
    if (!(std::isfinite(v) && v < std::log(1e-6)))
      throw std::invalid_argument(
          "glide_didz_setpoint: ln set-points must be finite, below ln(1 uA), got " + num_text(v));
  const auto i = static_cast<std::size_t>(k);
  glide_path_[i] = std::move(ln_path);
  glide_next_[i] = 0;
  any_glide_ = true;
}

void ZLoopBank::step_glides(Eigen::Index begin, Eigen::Index end) noexcept {
  for (Eigen::Index k = begin; k < end; ++k) {
    auto& path = glide_path_[static_cast<std::size_t>(k)];
    if (path.empty()) continue;
    if (mode(k) != ZMode::constant_didz) {
      ln_dz_sp_[k] = path.back();  // where it was going
      path.clear();
      continue;
    }
    std::size_t& next = glide_next_[static_cast<std::size_t>(k)];
    ln_dz_sp_[k] = path[next++];
    if (next == path.size()) path.clear();
  }
}

void ZLoopBank::settle_glides() noexcept {
  if (!any_glide_) return;
  bool any = false;
  for (const auto& p : glide_path_) any = any || !p.empty();
  any_glide_ = any;
}

}  // namespace stmarray::loop
