#include "multiplexer/tone_slot_search.hpp"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace stmarray::mux {

ToneSlotSearch::ToneSlotSearch(long m, std::vector<long> candidates, int harmonics,
                               int intermod_order)
    : m_(m), half_(m / 2), cands_(std::move(candidates)), harmonics_(harmonics) {
  std::ostringstream msg;
  if (m < kMinSlots) {
    msg << "ToneSlotSearch: m = " << m << " is invalid; the grid needs m >= 4 slots per fs";
  } else if (harmonics < 1) {
    msg << "ToneSlotSearch: harmonics = " << harmonics << " is invalid; it must be >= 1";
  } else if (intermod_order < 0) {
    msg << "ToneSlotSearch: intermod_order = " << intermod_order << " must be >= 0";
  } else {
    for (long s : cands_) {
      if (s <= 0 || 2 * s >= m) {
        msg << "ToneSlotSearch: candidate slot " << s << " is outside (0, m/2) = (0, "
            << 0.5 * static_cast<double>(m) << ")";
        break;
      }
    }
  }
  if (!msg.str().empty()) throw std::invalid_argument(msg.str());
  for (int a = 1; a < intermod_order; ++a) {
    for (int b = 1; a + b <= intermod_order; ++b) combos_.emplace_back(a, b);
  }
}

bool ToneSlotSearch::find(int n, long t_steps, long budget, std::vector<long>& out) {
  t_ = std::max(1L, t_steps);
  hit_.assign(static_cast<std::size_t>(half_) + 1, 0);
  near_.assign(static_cast<std::size_t>(half_) + 1, 0);
  chosen_.clear();
  budget_ = budget;
  if (n <= 0) {
    out.clear();
    return true;
  }
  mark(hit_, 0, 1);  // DC
  const bool ok = dfs(0, static_cast<std::size_t>(n));
  if (ok) out = chosen_;
  return ok;
}

long ToneSlotSearch::offset(long g, long v) const noexcept {
  return std::min(fold(g - v), fold(g + v));
}

// Adds delta at every v in [0, m/2] with min(|v - a|, v + a, m - v - a) < t.
void ToneSlotSearch::mark(std::vector<int>& sieve, long a, int delta) const noexcept {
  for (long v = std::max(0L, a - t_ + 1); v <= std::min(half_, a + t_ - 1); ++v) sieve[v] += delta;
  for (long v = 0; v <= std::min(half_, t_ - 1 - a); ++v) sieve[v] += delta;
  for (long v = std::max(0L, m_ - a - t_ + 1); v <= half_; ++v) sieve[v] += delta;
}

bool ToneSlotSearch::valid(long x) const noexcept {
  if (hit_[x] != 0) return false;       // an interferer of the chosen tones lands next to x
  if (fold(2 * x) < t_) return false;   // mixer image
  for (int h = 1; h <= harmonics_; ++h) {
    const long g = h * x;
    if (near_[fold(g)] != 0) return false;           // x's harmonic next to a chosen tone
    if (h >= 2 && offset(g, x) < t_) return false;   // x's own harmonic
  }
  for (const long f : chosen_) {
    for (const auto& [a, b] : combos_) {
      for (const long g : {a * x + b * f, a * x - b * f}) {
        if (near_[fold(g)] != 0 || offset(g, x) < t_) return false;
      }
    }
  }
  return true;
}

// The interferers x brings (its harmonics, its products with the chosen tones) and x itself
// as a victim; delta -1 undoes delta +1 exactly (chosen_ must be the same set both times).
void ToneSlotSearch::apply(long x, int delta) noexcept {
  for (int h = 1; h <= harmonics_; ++h) mark(hit_, fold(h * x), delta);
  for (const long f : chosen_) {
    for (const auto& [a, b] : combos_) {
      mark(hit_, fold(a * x + b * f), delta);
      mark(hit_, fold(a * x - b * f), delta);
    }
  }
  mark(near_, x, delta);
}

bool ToneSlotSearch::dfs(std::size_t start, std::size_t n) {
  if (chosen_.size() == n) return true;
  for (std::size_t i = start; i + (n - chosen_.size()) <= cands_.size(); ++i) {
    if (--budget_ < 0) return false;
    const long x = cands_[i];
    if (!valid(x)) continue;
    apply(x, +1);
    chosen_.push_back(x);
    if (dfs(i + 1, n)) return true;
    chosen_.pop_back();
    apply(x, -1);
    if (budget_ < 0) return false;
  }
  return false;
}

}  // namespace stmarray::mux
