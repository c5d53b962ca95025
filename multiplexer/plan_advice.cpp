#include "multiplexer/plan_advice.hpp"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "multiplexer/plan_decision.hpp"

namespace stmarray::mux {

FrequencyPlanRequest PlanChange::applied_to(FrequencyPlanRequest r) const {
  auto whole = [&] {
    if (!(std::isfinite(value) && value == std::nearbyint(value) && std::abs(value) < 1e9)) {
      throw std::invalid_argument("PlanChange: " + field + " takes a whole number, got " +
                                  std::to_string(value));
    }
    return static_cast<int>(value);
  };
  if (field == "tips_per_channel") r.tips_per_channel = whole();
  else if (field == "band_lo_hz") r.band_lo_hz = value;
  else if (field == "band_hi_hz") r.band_hi_hz = value;
  else if (field == "lpf_order") r.lpf_order = whole();
  else if (field == "lpf_cutoff_hz") r.lpf_cutoff_hz = value;
  else if (field == "harmonics") r.harmonics = whole();
  else if (field == "sample_rate_hz") r.sample_rate_hz = value;
  else if (field == "actuator_resonance_hz") r.actuator_resonance_hz = value;
  else if (field == "resonance_guard_hz") r.resonance_guard_hz = value;
  else if (field == "resonance_guard_2f") r.resonance_guard_2f = whole() != 0;
  else if (field == "intermod_order") r.intermod_order = whole();
  else if (field == "min_rejection_db") r.min_rejection_db = value;
  else if (field == "periodic_comb") {
    r.periodic_comb = whole() != 0;
    if (!r.periodic_comb) r.comb_base_hz = 0.0;  // only a comb has a base (validate refuses one)
  } else if (field == "comb_base_hz") r.comb_base_hz = value;
  else if (field == "modulation_depth") r.modulation_depth = value;
  else if (field == "intermod_level") r.intermod_level = value;
  else {
    throw std::invalid_argument("PlanChange: '" + field +
                                "' is not a numeric field of FrequencyPlanRequest");
  }
  return r;
}

namespace {

// The message prints every value with 6 significant digits; a probe is that printed number read
// back, so the value a reader copies from the message is bit for bit the one that was accepted.
std::string shown(double v) {
  std::ostringstream s;
  s << std::setprecision(6) << v;
  return s.str();
}

// x to 3 significant digits, rounded up or down (away from the requested value, so that a probe
// never rounds back onto it), as printed.
double probe_value(double x, bool up) {
  if (!(x > 0.0)) return std::stod(shown(std::max(x, 0.0)));
  const double unit = std::pow(10.0, std::floor(std::log10(x)) - 2.0);
  const double k = x / unit;
  return std::stod(shown((up ? std::ceil(k - 1e-9) : std::floor(k + 1e-9)) * unit));
}

// One continuous knob, swept from the requested value towards `limit` (the farthest value worth
// offering), in steps of log(x) where the range spans decades (cutoff, low band edge), of x
// otherwise (high band edge, decibels).
struct Sweep {
  const char* field;
  double from, limit;
  bool geometric;
  double hint;  // first guess (NaN: none); used only if it lies strictly between from and limit
};

// The value nearest the request found accepted (see the header), NaN if none was.
double sweep(const FrequencyPlanRequest& r, const Sweep& s, const PlanVerdict& accepts,
             std::vector<double>& tried) {
  const bool up = s.limit > s.from;
  auto u = [&](double x) { return s.geometric ? std::log(x) : x; };
  auto x_of = [&](double v) { return s.geometric ? std::exp(v) : v; };
  auto beyond = [&](double a, double b) { return up ? a > b : a < b; };  // a farther than b
  auto at = [&](double v) {
    double x = probe_value(x_of(v), up);
    if (beyond(x, s.limit)) x = probe_value(x_of(v), !up);
    return x;
  };
  auto ok = [&](double x, PlanCheck check) { return accepts(PlanChange{s.field, x}.applied_to(r), check); };

  std::vector<double> probes;
  if (std::isfinite(s.hint) && beyond(s.hint, s.from) && beyond(s.limit, s.hint)) {
    probes.push_back(at(u(s.hint)));
  }
  // Small steps first (the nearest value is what the reader wants), then wider ones: a count
  // that is one tone too many usually needs a few percent, a spacing bound far more.
  for (double frac : {0.02, 0.06, 0.15, 0.3, 0.5, 0.75, 1.0}) {
    const double x = at(u(s.from) + frac * (u(s.limit) - u(s.from)));
    if (beyond(x, probes.empty() ? s.from : probes.back())) probes.push_back(x);
  }
  tried.clear();
  const double none = std::numeric_limits<double>::quiet_NaN();
  double refused = s.from, found = none;
  std::size_t next = 0;
  while (next < probes.size()) {
    const double x = probes[next++];
    tried.push_back(x);
    if (ok(x, PlanCheck::probe)) {
      found = x;
      break;
    }
    refused = x;
  }
  if (!std::isnan(found)) {
    // Back towards the request while the probes stay distinct at the printed precision.
    for (int i = 0; i < 5; ++i) {
      const double mid = at(0.5 * (u(refused) + u(found)));
      if (mid == refused || mid == found) break;
      tried.push_back(mid);
      (ok(mid, PlanCheck::probe) ? found : refused) = mid;
    }
    if (ok(found, PlanCheck::verdict)) return found;
    // Refused by the verdict although a probe accepted it (the searches differ in budget). The
    // farther probes.
    while (next < probes.size()) {
      const double x = probes[next++];
      tried.push_back(x);
      if (ok(x, PlanCheck::probe) && ok(x, PlanCheck::verdict)) return x;
    }
  }
  // Acceptance is not monotone in a knob and a probe may refuse what the verdict accepts, so
  // before the knob is said not to help, every value tried goes through the verdict, nearest
  // the request first: the message then names only values the planner itself refused.
  std::vector<double> order = tried;
  std::sort(order.begin(), order.end(), [&](double a, double b) { return beyond(b, a); });
  for (double x : order) {
    if (ok(x, PlanCheck::verdict)) return x;
  }
  std::sort(tried.begin(), tried.end(), [&](double a, double b) { return beyond(b, a); });
  tried.erase(std::unique(tried.begin(), tried.end()), tried.end());
  return none;
}

// "a, b, ..., z unit" for the values a knob was refused at.
std::string listed(const std::vector<double>& values, const std::string& unit) {
  std::string out;
  for (std::size_t i = 0; i < values.size(); ++i) out += (i ? ", " : "") + shown(values[i]);
  return out + unit;
}

// First value of an integer knob, in the order given, that the planner accepts; 0 if none (and
// then the verdict itself refused every value).
int first_accepted(const FrequencyPlanRequest& r, const char* field, const std::vector<int>& values,
                   const PlanVerdict& accepts) {
  std::vector<int> probe_refused;
  for (int v : values) {
    const FrequencyPlanRequest q = PlanChange{field, static_cast<double>(v)}.applied_to(r);
    if (!accepts(q, PlanCheck::probe)) {
      probe_refused.push_back(v);
    } else if (accepts(q, PlanCheck::verdict)) {
      return v;
    }
  }
  for (int v : probe_refused) {
    if (accepts(PlanChange{field, static_cast<double>(v)}.applied_to(r), PlanCheck::verdict)) return v;
  }
  return 0;
}

}  // namespace

PlanAdvice advise_plan_changes(const FrequencyPlanRequest& r, int largest, double cutoff_hint_hz,
                               double rejection_hint_db, const PlanVerdict& accepts) {
  PlanAdvice out;
  std::vector<std::string> offers, no_help;
  auto offer = [&](const char* field, double value, const std::string& phrase) {
    out.changes.push_back({field, value});
    offers.push_back(phrase);
  };
  // A narrower lock-in lets tones sit closer. Below a hundredth of the request the loop would
  // be too slow to be worth offering.
  std::vector<double> tried;
  const double fc = sweep(r, {"lpf_cutoff_hz", r.lpf_cutoff_hz, r.lpf_cutoff_hz / 100.0, true, cutoff_hint_hz},
                          accepts, tried);
  if (std::isfinite(fc)) {
    offer("lpf_cutoff_hz", fc, "lower lpf_cutoff_hz to " + shown(fc) + " Hz");
  } else {
    no_help.push_back("lowering lpf_cutoff_hz (refused at each value tried: " + listed(tried, " Hz") + ")");
  }

  // A steeper filter of the same cutoff.
  if (r.lpf_order >= 8) {
    no_help.push_back("raising lpf_order (" + std::to_string(r.lpf_order) + " is the highest)");
  } else {
    std::vector<int> orders;
    for (int k = r.lpf_order + 1; k <= 8; ++k) orders.push_back(k);
    if (const int k = first_accepted(r, "lpf_order", orders, accepts); k > 0) {
      offer("lpf_order", k, "raise lpf_order to " + std::to_string(k));
    } else {
      no_help.push_back("raising lpf_order (tried up to 8)");
    }
  }

  // A wider band, at either end (up to just below Nyquist, down to a twentieth of the low edge).
  const double hi_limit = 0.499 * r.sample_rate_hz, lo_limit = r.band_lo_hz / 20.0;
  const double none = std::numeric_limits<double>::quiet_NaN();
  std::vector<double> tried_hi, tried_lo;
  const double hi = r.band_hi_hz < hi_limit
                        ? sweep(r, {"band_hi_hz", r.band_hi_hz, hi_limit, false, none}, accepts, tried_hi)
                        : none;
  const double lo = sweep(r, {"band_lo_hz", r.band_lo_hz, lo_limit, true, none}, accepts, tried_lo);
  if (std::isfinite(hi)) offer("band_hi_hz", hi, "raise band_hi_hz to " + shown(hi) + " Hz");
  if (std::isfinite(lo)) offer("band_lo_hz", lo, "lower band_lo_hz to " + shown(lo) + " Hz");
  if (!std::isfinite(hi) && !std::isfinite(lo)) {
    no_help.push_back("widening the band (refused at each value tried: band_hi_hz " +
                      (tried_hi.empty() ? shown(r.band_hi_hz) + " Hz, the highest below Nyquist"
                                        : listed(tried_hi, " Hz")) +
                      "; band_lo_hz " + listed(tried_lo, " Hz") + ")");
  }

  // A looser requirement, down to half the request in dB (below that the lock-ins would read
  // their mates more than the request meant to allow).
  const double db_limit = 0.5 * r.min_rejection_db;
  std::vector<double> tried_db;
  const double db = r.min_rejection_db > 0.0
                        ? sweep(r, {"min_rejection_db", r.min_rejection_db, db_limit, false, rejection_hint_db},
                                accepts, tried_db)
                        : none;
  if (std::isfinite(db)) {
    offer("min_rejection_db", db, "lower min_rejection_db to " + shown(db) + " dB");
  } else if (r.min_rejection_db > 0.0) {
    no_help.push_back("lowering min_rejection_db (refused at each value tried: " + listed(tried_db, " dB") + ")");
  }

  // Fewer interferers kept clear: fewer harmonics, products of lower order (1 = none).
  if (r.harmonics > 1) {
    std::vector<int> hs;
    for (int h = r.harmonics - 1; h >= std::max(1, r.harmonics - 8); --h) hs.push_back(h);
    if (const int h = first_accepted(r, "harmonics", hs, accepts); h > 0) {
      offer("harmonics", h, "lower harmonics to " + std::to_string(h));
    } else {
      no_help.push_back("lowering harmonics (tried down to " + std::to_string(hs.back()) + ")");
    }
  }
  // More harmonics kept clear: the planner keeps a harmonic above `harmonics` clear once it breaks
  // a set of tones, but a search that starts from more may find tones it would not. Up to the
  // count beyond which every harmonic left out is weaker than the request (with the depth known).
  if (r.harmonics < 100) {
    const int top = std::min(100, std::max(r.harmonics + 3, r.modulation_depth > 0.0
                                                                ? harmonics_enough(r.modulation_depth,
                                                                                   r.min_rejection_db,
                                                                                   r.harmonics)
                                                                : 0));
    std::vector<int> hs;
    for (int h = r.harmonics + 1; h <= top; ++h) hs.push_back(h);
    if (const int h = first_accepted(r, "harmonics", hs, accepts); h > 0) {
      offer("harmonics", h, "raise harmonics to " + std::to_string(h));
    } else {
      no_help.push_back("raising harmonics (tried up to " + std::to_string(top) + ")");
    }
  }
  if (r.intermod_order > 1) {
    std::vector<int> ks;
    for (int k = r.intermod_order - 1; k >= 1; --k) ks.push_back(k);
    if (const int k = first_accepted(r, "intermod_order", ks, accepts); k > 0) {
      offer("intermod_order", k,
            "lower intermod_order to " + std::to_string(k) + (k < 2 ? " (no products)" : ""));
    } else {
      no_help.push_back("lowering intermod_order (tried down to 1, no products)");
    }
  }

  // A comb packs tones on multiples of one base; free placement can do what it cannot.
  auto accepted = [&](const PlanChange& c) {
    const FrequencyPlanRequest q = c.applied_to(r);
    return accepts(q, PlanCheck::probe) && accepts(q, PlanCheck::verdict);
  };
  if (r.periodic_comb && r.comb_base_hz > 0.0) {
    if (accepted({"comb_base_hz", 0.0})) {
      offer("comb_base_hz", 0.0, "set comb_base_hz to 0 (the planner chooses the base)");
    } else {
      no_help.push_back("letting the planner choose comb_base_hz");
    }
  }
  if (r.periodic_comb) {
    if (accepted({"periodic_comb", 0.0})) {
      offer("periodic_comb", 0.0, "drop periodic_comb (free placement)");
    } else {
      no_help.push_back("dropping periodic_comb");
    }
  }

  std::ostringstream t;
  // With tones_for_tips, the tips the channels hold (largest counts tips then).
  const std::size_t tips = r.tones_for_tips.size();
  const std::string wanted =
      tips == 0 ? std::to_string(r.tips_per_channel)
                : std::to_string(tips) + (tips == 1 ? " tip per channel" : " tips per channel");
  const std::string fewer =
      largest >= 1 ? "put fewer tips on each channel (at most " + std::to_string(largest) + ")"
                   : "no count of tips per channel fits as it is";
  if (offers.empty()) {
    t << "To fit " << wanted << ": no single change tried here is accepted by the planner; " << fewer << ".";
  } else {
    t << "To fit " << wanted << ", any one of these (each accepted by the planner with everything else "
      << "as requested): ";
    for (const std::string& o : offers) t << o << "; ";
    t << (largest >= 1 ? "or " : "") << fewer << ".";
  }
  if (!no_help.empty()) {
    t << " On its own none of these helps: ";
    for (std::size_t i = 0; i < no_help.size(); ++i) t << (i ? "; " : "") << no_help[i];
    t << ".";
  }
  out.text = t.str();
  return out;
}

}  // namespace stmarray::mux
