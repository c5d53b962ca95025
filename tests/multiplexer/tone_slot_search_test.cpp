// The grid search is sound (every set it returns meets the threshold under InterferenceModel)
// and, given the budget, complete: it returns exactly the lexicographically first valid set,
// which an exhaustive enumeration confirms.
#include "multiplexer/tone_slot_search.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <functional>

#include "multiplexer/interference_model.hpp"

namespace stmarray::mux {
namespace {

constexpr double kFs = 1e5;

TEST(ToneSlotSearch, ReturnsExactlyTheFirstValidSetOfAnExhaustiveEnumeration) {
  const long m = 200;  // 500 Hz slots
  const double q = kFs / m;
  std::vector<long> cands;
  for (long s = 4; s <= 28; ++s) cands.push_back(s);  // 2 .. 14 kHz
  long checked_sets = 0;
  int cases = 0, found_cases = 0;
  for (int harmonics : {1, 3, 5}) {
    for (int im : {0, 2, 3}) {
      const InterferenceModel model(kFs, harmonics, im, LowpassKind::butterworth, 4, 100.0);
      ToneSlotSearch search(m, cands, harmonics, im);
      for (int n : {2, 3, 4, 5}) {
        for (long t : {1L, 2L, 4L, 6L}) {
          std::vector<long> got;
          const bool ok = search.find(n, t, 100'000'000, got);
          ASSERT_FALSE(search.exhausted());
          // Exhaustive, in lexicographic order: the first subset meeting the threshold.
          std::vector<long> first, pick;
          std::function<bool(std::size_t)> rec = [&](std::size_t start) {
            if (static_cast<int>(pick.size()) == n) {
              std::vector<double> f;
              for (long s : pick) f.push_back(s * q);
              ++checked_sets;
              if (model.min_offset_hz(f) >= t * q - 1e-6) {
                first = pick;
                return true;
              }
              return false;
            }
            for (std::size_t i = start; i < cands.size(); ++i) {
              pick.push_back(cands[i]);
              if (rec(i + 1)) return true;
              pick.pop_back();
            }
            return false;
          };
          const bool exists = rec(0);
          ++cases;
          EXPECT_EQ(ok, exists) << "H " << harmonics << " im " << im << " n " << n << " t " << t;
          if (ok && exists) {
            ++found_cases;
            EXPECT_EQ(got, first) << "H " << harmonics << " im " << im << " n " << n << " t " << t;
          }
        }
      }
    }
  }
  std::printf("[measured] %d cases (%d with a solution), %ld subsets enumerated: search == "
              "exhaustive first valid set in every case\n",
              cases, found_cases, checked_sets);
}

TEST(ToneSlotSearch, FoldsAliasesOntoTheGrid) {
  // m = 100 slots of 1 kHz: a tone at 19 kHz has its 5th harmonic at 95 kHz -> 5 kHz.
  ToneSlotSearch s(100, {5, 19}, 5, 0);
  std::vector<long> got;
  EXPECT_FALSE(s.find(2, 1, 1000, got));  // 5 * 19 = 95 -> 5 lands on the 5 kHz tone
  ToneSlotSearch s4(100, {5, 19}, 4, 0);
  EXPECT_TRUE(s4.find(2, 1, 1000, got));
  EXPECT_EQ(got, (std::vector<long>{5, 19}));
}

TEST(ToneSlotSearch, BudgetAndValidation) {
  std::vector<long> cands;
  for (long s = 20; s < 90; ++s) cands.push_back(s);
  ToneSlotSearch s(1000, cands, 5, 3);
  std::vector<long> got;
  EXPECT_FALSE(s.find(30, 3, 50, got));
  EXPECT_TRUE(s.exhausted());
  EXPECT_TRUE(s.find(0, 3, 50, got));
  EXPECT_TRUE(got.empty());
  EXPECT_THROW(ToneSlotSearch(3, {1}, 5, 3), std::invalid_argument);
  EXPECT_THROW(ToneSlotSearch(100, {50}, 5, 3), std::invalid_argument);
  EXPECT_THROW(ToneSlotSearch(100, {0}, 5, 3), std::invalid_argument);
  EXPECT_THROW(ToneSlotSearch(100, {10}, 0, 3), std::invalid_argument);
}

}  // namespace
}  // namespace stmarray::mux
