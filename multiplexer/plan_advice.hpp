#pragma once
// What a refused frequency plan could change to fit (InfeasiblePlan's advice).
//
// An estimate of the cutoff a count needs (from the best spacing found, or the spacing bound)
// can be wrong both ways: the planner's search is heuristic, so a spacing reached by one search
// is not always found at the threshold a lower cutoff sets, and the bound ignores products
// altogether (it once advised a cutoff above the refused one). So every value offered here is
// one the planner itself accepted: each knob is swept away from the requested value (one field
// changed, everything else as requested), first at growing distances, then by bisection back
// towards the request between the last refused and the first accepted probe, and the value
// kept has passed plan_frequencies' whole verdict. The search is not monotone in every knob, so
// the value is the nearest found, not necessarily the nearest there is. A knob for which nothing
// in a sane range was accepted is reported as not helping on its own.

#include <functional>
#include <string>
#include <vector>

#include "multiplexer/frequency_planner.hpp"

namespace stmarray::mux {

// probe: feasibility with a sixteenth of the search budgets, cheap, used while sweeping; it may
//   refuse what the planner accepts, never the reverse.
// verdict: plan_frequencies' own acceptance (feasibility at the full budgets, and the harmonics
//   it leaves out, where they can matter); every offered value has passed it.
enum class PlanCheck { probe, verdict };
// The planner's answer for a request (must not throw).
using PlanVerdict = std::function<bool(const FrequencyPlanRequest& request, PlanCheck check)>;

struct PlanAdvice {
  std::vector<PlanChange> changes;  // each accepted when applied alone, in the text's order
  std::string text;                 // "To fit N, any one of: ... ." and what does not help
};

// Advice for a request the planner refused. largest: the largest count that fits (0 if none), in
// tips per channel for a request with tones_for_tips (whose text then counts tips), else tones;
// cutoff_hint_hz / rejection_hint_db: a first guess for the cutoff and the rejection the count
// needs, or NaN (tried first when it lies on the right side of the request; never offered
// without being accepted).
PlanAdvice advise_plan_changes(const FrequencyPlanRequest& request, int largest, double cutoff_hint_hz,
                               double rejection_hint_db, const PlanVerdict& accepts);

}  // namespace stmarray::mux
