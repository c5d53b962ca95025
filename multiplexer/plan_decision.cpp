#include "multiplexer/plan_decision.hpp"

#include <algorithm>
#include <cstddef>

namespace stmarray::mux {

int harmonics_enough(double depth, double min_db, int from) {
  int h = from;
  while (h < 100 && harmonic_level_db(h + 1, depth) < min_db) ++h;
  return h;
}

Unkept unkept_harmonics(const InterferenceModel& model, const std::vector<double>& tones, int harmonics,
                        double depth) {
  Unkept u;
  if (!(depth > 0.0)) return u;
  for (int h = harmonics + 1; h <= harmonics + 400; ++h) {
    const double level = harmonic_level_db(h, depth);
    if (!(level < u.db)) break;
    for (std::size_t j = 0; j < tones.size(); ++j) {
      for (std::size_t k = 0; k < tones.size(); ++k) {
        const double off = std::min(model.fold(h * tones[j] - tones[k]), model.fold(h * tones[j] + tones[k]));
        const double db = level + model.rejection_db(off);
        if (db < u.db) u = {db, h, static_cast<int>(j), static_cast<int>(k), off};
      }
    }
  }
  return u;
}

PlanDecision decide_plan(const FrequencyPlanRequest& r, int n, double budget_scale) {
  PlanDecision d;
  FrequencyPlanRequest kept = r;
  kept.tips_per_channel = n;
  // Harmonics left out can break a plan only if the first of them is strong
  // enough: levels grow weaker with the harmonic, and the LPF only adds
  // rejection.
  const bool unkept_matters =
      r.modulation_depth > 0.0 &&
      !(harmonic_level_db(r.harmonics + 1, r.modulation_depth) > r.min_rejection_db + 1e-6);
  while (true) {
    SearchContext c(kept);
    c.budget_scale = budget_scale;
    d.kept_harmonics = kept.harmonics;
    d.outcome = search_tones(c, n, false);
    if (!d.outcome.feasible) return d;
    if (!unkept_matters) break;
    const Unkept u = unkept_harmonics(c.model, d.outcome.found.tones, r.harmonics, r.modulation_depth);
    if (u.db >= r.min_rejection_db) break;
    d.broke = u;
    // u.h > kept.harmonics: those up to it sit >= the required offset away, so
    // clear of it.
    if (u.h > 100 || u.h <= kept.harmonics) {
      d.outcome.feasible = false;
      return d;
    }
    kept.harmonics = u.h;
  }
  d.accepted = true;
  return d;
}

}  // namespace stmarray::mux
