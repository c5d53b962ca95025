#pragma once
// Depth-first search for tones on an integer frequency grid, the planner's workhorse.
//
// Grid: slot s is the frequency s * fs / m (m an integer). Every harmonic h s and two-tone
// product a s_i +- b s_j is then an integer too, and aliasing folds an integer g to
//   fold(g) = min(g mod m, m - g mod m)   in [0, m/2].
// The interferers are InterferenceModel's (DC, harmonics 1..H of every other tone and 2..H of
// the tone itself, products with 2 <= a + b <= intermod_order, the mixer image 2 s); a set of
// slots meets threshold t when every interferer reaches every tone's lock-in at least t slots
// away: min(|v - a|, v + a, m - v - a) >= t for tone v and folded interferer a.
//
// Two sieves over [0, m/2] keep a candidate check at O(products it creates): hit[v] counts
// interferers of the chosen tones within t of a tone at v, near[a] counts chosen tones within
// t of an interferer at a. Candidates are tried in the given order (first fit) with
// backtracking, up to a budget of candidate checks; the search is deterministic.

#include <utility>
#include <vector>

namespace stmarray::mux {

class ToneSlotSearch {
 public:
  static constexpr long kMinSlots = 4;  // slots per fs: below this no tone sits inside (0, fs/2)
                                        // with its own passband clear of DC and fs/2
  // candidates: slots in the order to try them (0 < s < m/2). Throws std::invalid_argument for
  // m < kMinSlots, harmonics < 1, intermod_order < 0 or a candidate outside (0, m/2).
  ToneSlotSearch(long m, std::vector<long> candidates, int harmonics, int intermod_order);

  // n slots meeting threshold t_steps (>= 1) within `budget` candidate checks; false if none was
  // found (exhausted() then says whether the budget ran out before the search space did).
  bool find(int n, long t_steps, long budget, std::vector<long>& out);
  bool exhausted() const noexcept { return budget_ < 0; }

 private:
  long fold(long g) const noexcept {
    g %= m_;
    if (g < 0) g += m_;
    return g < m_ - g ? g : m_ - g;
  }
  long offset(long g, long v) const noexcept;
  void mark(std::vector<int>& sieve, long a, int delta) const noexcept;
  bool valid(long x) const noexcept;
  void apply(long x, int delta) noexcept;
  bool dfs(std::size_t start, std::size_t n);

  long m_, half_, t_ = 1;
  std::vector<long> cands_;
  int harmonics_;
  std::vector<std::pair<int, int>> combos_;  // (a, b), a, b >= 1, a + b <= intermod_order
  std::vector<int> hit_, near_;
  std::vector<long> chosen_;
  long budget_ = 0;
};

}  // namespace stmarray::mux
