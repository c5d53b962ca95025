#pragma once
// Whether the frequency planner accepts a request, and the tones it accepts it
// with.
//
// The search (plan_search.hpp) keeps the harmonics up to `harmonics` clear at
// the required offset. The junction's exponential makes higher ones too, the
// h-th 20 log10(I_1(x) / I_h(x)) dB below the di/dz signal at modulation depth
// x; they are not kept clear, but one landing near a passband can still break
// min_rejection_db (Unkept). The decision then searches again keeping clear the
// harmonics up to that one as well (a stricter search, so the tones it finds
// are ones the request admits), until the tones found leave no harmonic that
// breaks the request, or the search fails:
//   H_0 = harmonics,   H_{i+1} = the harmonic that broke the tones found with
//   H_i  (> H_i).
// It ends within harmonics_enough() - harmonics steps: past that, no harmonic
// left out is strong enough to matter wherever it lands. plan_frequencies, the
// largest count a refusal states and every check of the advice go through this
// one decision, so they cannot disagree.

#include <limits>
#include <vector>

#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/interference_model.hpp"
#include "multiplexer/plan_search.hpp"

namespace stmarray::mux {

// The harmonics above `harmonics` where the tones put them: for h = H+1, H+2,
// ... (each weaker than the last) while a harmonic's own level is below the
// worst found, its level plus the LPF's rejection at its offset from every
// tone's passband; the worst (h of tone j vs tone k).
struct Unkept {
  double db = std::numeric_limits<double>::infinity();  // +inf when the depth is unknown (0)
  int h = 0, j = -1, k = -1;
  double offset_hz = 0.0;
};
Unkept unkept_harmonics(const InterferenceModel& model, const std::vector<double>& tones, int harmonics,
                        double depth);

// The fewest harmonics to keep clear (at least `from`, at most 100) so that
// every one left out is weaker than min_db below the signal, wherever it lands.
int harmonics_enough(double depth, double min_db, int from);

struct PlanDecision {
  bool accepted = false;
  int kept_harmonics = 0;  // harmonics the last search kept clear (>= the request's)
  SearchOutcome outcome;   // accepted: tones meeting the request (first fit, not maximised)
  Unkept broke;            // the last harmonic above the request's that broke a set (h = 0: none)
};

// The decision for n tones under request r (r.tips_per_channel is ignored);
// budget_scale < 1 for the advice's cheap probes. r must be valid.
PlanDecision decide_plan(const FrequencyPlanRequest& r, int n, double budget_scale = 1.0);

}  // namespace stmarray::mux
