#pragma once
// The refusal of a frequency plan: InfeasiblePlan with the largest count that
// fits, what stood in the way, and the advice (plan_advice.hpp).
//
// The largest count is found by bisection on the planner's own decision
// (decide_plan) between a count it accepts (lo, 0 at first) and one it refuses
// (hi, the request's), so the decision accepts the count stated and refuses one
// more; plan_frequencies goes through the same decision, so it accepts that
// count too. The decision is not proven monotone in the count (the search is
// heuristic), so a smaller count than the one stated may, rarely, be refused.
//
// With tones_for_tips (a channel needs more tones than it has tips) the message counts tips: the
// most tips per channel whose tones are at most that count and which the decision accepts
// (tones do not grow evenly with tips: a smaller tip count may need more tones, and the message
// names those). largest_feasible_count still counts tones.

#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/plan_decision.hpp"

namespace stmarray::mux {

// Throws the InfeasiblePlan for a request the decision refused (decision:
// decide_plan's result for request.tips_per_channel).
[[noreturn]] void refuse_plan(const FrequencyPlanRequest& request, const PlanDecision& decision);

}  // namespace stmarray::mux
