// A refusal's advice is true: every value it offers, applied alone with everything else as
// requested, gives a plan the planner accepts; it points the right way (a cutoff below the
// refused one, a wider band, ...); the message prints exactly the value that was checked; and
// the refusal stays fast. The requests include those QA found advised wrongly (e.g. 9 comb tones
// at 300 Hz were told "lower lpf_cutoff_hz to <= 316.3 Hz", above the request, and 300 and 200 Hz
// were still refused).
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include "multiplexer/frequency_planner.hpp"
#include "multiplexer/plan_advice.hpp"

namespace stmarray::mux {
namespace {

double cpu_seconds() { return static_cast<double>(std::clock()) / CLOCKS_PER_SEC; }

// What ArrayEngine::frequency_plan_request asks for on a simulated piezotube array (Python
// Array.simulated(actuator="piezotube", noise=False)): resonance 4 kHz, 2f guarded too, the
// junction's modulation depth known (so the unmodelled harmonics are checked too).
FrequencyPlanRequest piezotube(int n) {
  FrequencyPlanRequest r;
  r.tips_per_channel = n;
  r.actuator_resonance_hz = 4000.0;
  r.resonance_guard_hz = 500.0;
  r.resonance_guard_2f = true;
  r.modulation_depth = 0.7262;
  r.intermod_level = 0.0;
  return r;
}

struct Case {
  const char* name;
  FrequencyPlanRequest r;
};

std::vector<Case> refused_requests() {
  std::vector<Case> cases;
  FrequencyPlanRequest r = piezotube(9);
  r.periodic_comb = true;
  cases.push_back({"9 comb tones at 300 Hz", r});
  r = piezotube(12);
  r.lpf_cutoff_hz = 230.0;
  cases.push_back({"12 tones at 230 Hz", r});
  r = piezotube(8);
  r.lpf_order = 2;
  r.lpf_cutoff_hz = 27.0;
  cases.push_back({"8 tones, order 2 at 27 Hz", r});
  r = piezotube(8);
  r.min_rejection_db = 90.0;
  cases.push_back({"8 tones at 90 dB", r});
  r = piezotube(3);
  r.band_lo_hz = 3000.0;
  r.band_hi_hz = 3200.0;
  cases.push_back({"3 tones in 3-3.2 kHz", r});
  r = piezotube(5);
  r.harmonics = 10;
  cases.push_back({"5 tones, harmonics 10", r});
  r = piezotube(8);
  r.lpf_kind = LowpassKind::rc_cascade;
  r.lpf_order = 4;
  r.lpf_cutoff_hz = 50.0;
  cases.push_back({"8 tones, RC cascade 4 at 50 Hz", r});
  r = piezotube(8);
  r.periodic_comb = true;
  r.comb_base_hz = 400.0;
  cases.push_back({"8 comb tones on a given 400 Hz base", r});
  FrequencyPlanRequest mems;  // electrostatic: resonance 25 kHz, 2f guarded
  mems.tips_per_channel = 10;
  mems.band_lo_hz = 1000.0;
  mems.band_hi_hz = 12000.0;
  mems.actuator_resonance_hz = 25000.0;
  mems.modulation_depth = 0.7248;
  cases.push_back({"MEMS, 10 tones in 1-12 kHz", mems});
  return cases;
}

// The number the message prints after "<field> to ", or NaN if it prints none.
double printed_value(const std::string& message, const std::string& field) {
  const std::size_t at = message.find(field + " to ");
  if (at == std::string::npos) return std::nan("");
  return std::strtod(message.c_str() + at + field.size() + 4, nullptr);
}

TEST(PlanAdvice, EveryOfferedValueIsAcceptedWhenApplied) {
  int offered = 0;
  for (const Case& c : refused_requests()) {
    const double c0 = cpu_seconds();
    try {
      plan_frequencies(c.r);
      ADD_FAILURE() << c.name << ": expected a refusal";
      continue;
    } catch (const InfeasiblePlan& e) {
      const double cpu = cpu_seconds() - c0;
      const std::string m = e.what();
      std::printf("[measured] %s: refused in %.3f s CPU\n  %s\n", c.name, cpu, m.c_str());
      EXPECT_LT(cpu, 1.5) << c.name;
      // No bound-style offers ("<= x Hz (at best)") that nobody checked.
      EXPECT_EQ(m.find("<="), std::string::npos) << m;
      EXPECT_NE(m.find("fewer tips"), std::string::npos) << m;
      EXPECT_FALSE(e.suggested_changes().empty()) << c.name;
      for (const PlanChange& ch : e.suggested_changes()) {
        ++offered;
        SCOPED_TRACE(std::string(c.name) + ": " + ch.field + " = " + std::to_string(ch.value));
        const FrequencyPlanRequest q = ch.applied_to(c.r);
        // The right direction, and a value the request did not already have.
        if (ch.field == "lpf_cutoff_hz") { EXPECT_LT(q.lpf_cutoff_hz, c.r.lpf_cutoff_hz); }
        if (ch.field == "lpf_order") { EXPECT_GT(q.lpf_order, c.r.lpf_order); }
        if (ch.field == "band_hi_hz") { EXPECT_GT(q.band_hi_hz, c.r.band_hi_hz); }
        if (ch.field == "band_lo_hz") { EXPECT_LT(q.band_lo_hz, c.r.band_lo_hz); }
        if (ch.field == "min_rejection_db") { EXPECT_LT(q.min_rejection_db, c.r.min_rejection_db); }
        if (ch.field == "harmonics") { EXPECT_LT(q.harmonics, c.r.harmonics); }
        if (ch.field == "intermod_order") { EXPECT_LT(q.intermod_order, c.r.intermod_order); }
        if (ch.field == "periodic_comb") { EXPECT_FALSE(q.periodic_comb); }
        // What the message prints is exactly what was checked.
        if (ch.field != "periodic_comb") { EXPECT_EQ(printed_value(m, ch.field), ch.value) << m; }
        // And the planner accepts it, meeting the (possibly lowered) requirement.
        FrequencyPlan p;
        ASSERT_NO_THROW(p = plan_frequencies(q));
        EXPECT_EQ(p.frequencies_hz.size(), static_cast<std::size_t>(q.tips_per_channel));
        EXPECT_GE(p.guaranteed_rejection_db, q.min_rejection_db);
        EXPECT_EQ(plan_violations(p.frequencies_hz, q), "");
      }
    }
  }
  std::printf("[measured] %d offered changes, each accepted when applied\n", offered);
  EXPECT_GT(offered, 10);
}

// QA's case: the cutoff offered is below the refused 300 Hz and plans (300 and 200 Hz do not,
// 100 Hz does).
TEST(PlanAdvice, CombOfNineTonesIsOfferedACutoffBelowTheRequestThatPlans) {
  FrequencyPlanRequest r = piezotube(9);
  r.periodic_comb = true;
  try {
    plan_frequencies(r);
    FAIL() << "9 comb tones at 300 Hz were expected not to fit";
  } catch (const InfeasiblePlan& e) {
    EXPECT_EQ(e.largest_feasible_count(), 4);
    const PlanChange* cutoff = nullptr;
    for (const PlanChange& ch : e.suggested_changes()) {
      if (ch.field == "lpf_cutoff_hz") cutoff = &ch;
    }
    ASSERT_NE(cutoff, nullptr) << e.what();
    EXPECT_LT(cutoff->value, 200.0);
    EXPECT_GT(cutoff->value, 20.0);  // not needlessly low: 100 Hz plans
    EXPECT_NO_THROW(plan_frequencies(cutoff->applied_to(r)));
  }
}

// A knob that cannot help is named as such instead of being given a value.
TEST(PlanAdvice, AKnobThatDoesNotHelpIsSaidNotTo) {
  FrequencyPlanRequest r;  // 64 tones in 2-3 kHz: nothing but fewer tips (or a wide band) fits
  r.tips_per_channel = 64;
  r.band_lo_hz = 2000.0;
  r.band_hi_hz = 3000.0;
  try {
    plan_frequencies(r);
    FAIL() << "64 tones in 2-3 kHz were expected not to fit";
  } catch (const InfeasiblePlan& e) {
    const std::string m = e.what();
    std::printf("[measured] %s\n", m.c_str());
    EXPECT_NE(m.find("raising lpf_order (8 is the highest)"), std::string::npos) << m;
    for (const PlanChange& ch : e.suggested_changes()) {
      EXPECT_NE(ch.field, "lpf_order");
      EXPECT_NO_THROW(plan_frequencies(ch.applied_to(r))) << ch.field << " = " << ch.value;
    }
  }
  PlanChange unknown{"lpf_kind", 1.0};
  EXPECT_THROW(unknown.applied_to(r), std::invalid_argument);
  PlanChange fractional{"lpf_order", 2.5};
  EXPECT_THROW(fractional.applied_to(r), std::invalid_argument);
  // Dropping the comb also drops its base, which validate would refuse without a comb.
  r.periodic_comb = true;
  r.comb_base_hz = 125.0;
  const FrequencyPlanRequest free = PlanChange{"periodic_comb", 0.0}.applied_to(r);
  EXPECT_FALSE(free.periodic_comb);
  EXPECT_EQ(free.comb_base_hz, 0.0);
  EXPECT_NO_THROW(free.validate());
}

// The advice claims a knob does not help only for values the verdict itself refused: a verdict
// that accepts what the cheap probe refuses (acceptance is not monotone, and the probe has less
// budget) still gets its value offered. And raising `harmonics` is offered when that is what
// the planner accepts.
TEST(PlanAdvice, AValueTheVerdictAcceptsIsOfferedEvenWhenTheProbeRefusedIt) {
  FrequencyPlanRequest r = piezotube(12);
  std::vector<double> verdict_refused;
  const PlanVerdict fake = [&](const FrequencyPlanRequest& q, PlanCheck check) {
    if (check == PlanCheck::probe) return false;  // the probe refuses everything
    const bool ok = q.lpf_cutoff_hz < 0.9 * r.lpf_cutoff_hz || q.harmonics == r.harmonics + 2;
    if (!ok && q.lpf_cutoff_hz != r.lpf_cutoff_hz) verdict_refused.push_back(q.lpf_cutoff_hz);
    return ok;
  };
  const PlanAdvice a = advise_plan_changes(r, 11, std::nan(""), std::nan(""), fake);
  bool cutoff = false, harmonics = false;
  for (const PlanChange& ch : a.changes) {
    EXPECT_TRUE(fake(ch.applied_to(r), PlanCheck::verdict)) << ch.field << " = " << ch.value;
    cutoff |= ch.field == "lpf_cutoff_hz";
    if (ch.field == "harmonics") {
      harmonics = true;
      EXPECT_EQ(ch.value, r.harmonics + 2);
    }
  }
  EXPECT_TRUE(cutoff) << a.text;
  EXPECT_TRUE(harmonics) << a.text;
  EXPECT_EQ(a.text.find("lowering lpf_cutoff_hz"), std::string::npos) << a.text;
  EXPECT_NE(a.text.find("raise harmonics to " + std::to_string(r.harmonics + 2)), std::string::npos) << a.text;
}

}  // namespace
}  // namespace stmarray::mux
