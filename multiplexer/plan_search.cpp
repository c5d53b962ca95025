#include "multiplexer/plan_search.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <tuple>
#include <utility>

#include "multiplexer/tone_slot_search.hpp"

namespace stmarray::mux {

double resonance_distance_hz(double x_hz, double resonance_hz, double sample_rate_hz) noexcept {
  return std::min(fold_hz(x_hz - resonance_hz, sample_rate_hz), fold_hz(x_hz + resonance_hz, sample_rate_hz));
}

std::vector<ToneInterval> allowed_intervals(const FrequencyPlanRequest& r) {
  std::vector<ToneInterval> out{{r.band_lo_hz, r.band_hi_hz}};
  if (r.actuator_resonance_hz <= 0.0 || r.resonance_guard_hz <= 0.0) return out;
  const double fr = r.actuator_resonance_hz, g = r.resonance_guard_hz, fs = r.sample_rate_hz;
  // Every k fs +- f_r near which f (tones lie in (0, fs/2)) or 2 f (in (0, fs))
  // can fall.
  std::vector<ToneInterval> cuts;
  const long k_max = static_cast<long>(std::ceil((fr + g) / fs)) + 2;
  for (long k = -k_max; k <= k_max; ++k) {
    for (double centre : {static_cast<double>(k) * fs + fr, static_cast<double>(k) * fs - fr}) {
      if (centre + g <= 0.0 || centre - g >= fs) continue;
      cuts.push_back({centre - g, centre + g});
      if (r.resonance_guard_2f) cuts.push_back({0.5 * (centre - g), 0.5 * (centre + g)});
    }
  }
  for (const ToneInterval cut : cuts) {
    std::vector<ToneInterval> next;
    for (const ToneInterval& iv : out) {
      if (cut.hi <= iv.lo || cut.lo >= iv.hi) {
        next.push_back(iv);
        continue;
      }
      if (cut.lo >= iv.lo) next.push_back({iv.lo, cut.lo});
      if (cut.hi <= iv.hi) next.push_back({cut.hi, iv.hi});
    }
    out = std::move(next);
  }
  return out;
}

SearchContext::SearchContext(const FrequencyPlanRequest& r)
    : req(r),
      model(r.sample_rate_hz, r.harmonics, r.intermod_order, r.lpf_kind, r.lpf_order, r.lpf_cutoff_hz),
      allowed(allowed_intervals(r)) {
  for (const ToneInterval& iv : allowed) allowed_length += iv.hi - iv.lo;
  d_req = model.offset_for_rejection_hz(r.min_rejection_db);
  d_search = d_req * (1.0 + 1e-9);
  grid_step = d_req > 0.0 ? d_req / 8.0 : (r.band_hi_hz - r.band_lo_hz) / 256.0;
}

long SearchContext::spacing_cap() const {
  if (d_req <= 0.0) return std::numeric_limits<long>::max();
  long cap = 0;
  for (const ToneInterval& iv : allowed) {
    cap += static_cast<long>(std::floor((iv.hi - iv.lo) / d_req)) + 1;
  }
  return cap;
}

const ToneInterval* SearchContext::interval_of(double x) const {
  for (const ToneInterval& iv : allowed) {
    if (x >= iv.lo && x <= iv.hi) return &iv;
  }
  return nullptr;
}

// fs / base as a ratio of integers: base = stride * fs / m. Throws if no small
// ratio exists.
std::pair<long, long> comb_grid(double fs, double base) {
  constexpr long kMaxM = 4'000'000;
  for (long m = 1; m <= kMaxM; ++m) {
    const double p = base * static_cast<double>(m) / fs;
    const double r = std::nearbyint(p);
    // Exact up to double rounding: a base that is only approximately
    // commensurate would put aliases off the comb.
    if (r >= 1.0 && std::abs(p - r) <= 1e-12 * r) return {m, static_cast<long>(r)};
  }
  std::ostringstream msg;
  msg << "FrequencyPlanRequest: comb_base_hz = " << base << " with sample_rate_hz = " << fs
      << " is invalid for a periodic comb: comb_base_hz / sample_rate_hz must "
         "be a ratio of "
         "integers p / m with m <= "
      << kMaxM << " (e.g. a divisor of the sample rate)";
  throw std::invalid_argument(msg.str());
}

namespace {

// (global min, the moved tone's own worst): maximised lexicographically.
struct Score {
  double global, own;
};

bool better(const Score& a, const Score& b) {
  constexpr double eps = 1e-7;
  if (a.global > b.global + eps) return true;
  if (a.global < b.global - eps) return false;
  return a.own > b.own + eps;
}

// Candidate checks allowed for the decision that settles feasibility, and for
// each probe of the maximisation (larger thresholds; failing there only costs
// optimality).
constexpr long kDecisionBudget = 1'000'000;
constexpr long kImproveBudget = 150'000;

long decision_budget(const SearchContext& c, long budget) {
  return std::max(1L, static_cast<long>(static_cast<double>(budget) * c.budget_scale));
}

// Grid slots s (tone s * fs / m) that lie in the allowed set and are multiples
// of stride.
std::vector<long> slots_in(const SearchContext& c, long m, long stride) {
  const double q = c.req.sample_rate_hz / static_cast<double>(m);
  std::vector<long> out;
  const auto first = static_cast<long>(std::ceil(c.req.band_lo_hz / q / stride - 1e-9));
  const auto last = static_cast<long>(std::floor(c.req.band_hi_hz / q / stride + 1e-9));
  for (long k = std::max(1L, first); k <= last; ++k) {
    const long s = k * stride;
    const double x = static_cast<double>(s) * q;
    if (2 * s < m && c.interval_of(x) != nullptr) out.push_back(s);
  }
  return out;
}

std::vector<double> to_hz(const std::vector<long>& slots, double q) {
  std::vector<double> f;
  for (long s : slots) f.push_back(static_cast<double>(s) * q);
  return f;
}

// Moves one tone at a time to the best point of a fine grid (then refined)
// while the smallest offset improves; polishes a discrete solution off the
// grid.
ToneSet polish(const SearchContext& c, std::vector<double> f, int passes) {
  const std::size_t n = f.size();
  double d = c.model.min_offset_hz(f);
  for (int pass = 0; pass < passes; ++pass) {
    bool moved = false;
    for (std::size_t t = 0; t < n; ++t) {
      std::vector<double> others;
      for (std::size_t j = 0; j < n; ++j) {
        if (j != t) others.push_back(f[j]);
      }
      const InterferenceModel::Probe p(c.model, std::move(others));
      const double fixed = p.fixed_min_offset_hz();
      auto score = [&](double x) {
        const double own = p.offset_involving_hz(x);
        return Score{std::min(fixed, own), own};
      };
      const Score current = score(f[t]);
      double bx = f[t];
      Score bs = current;
      // Local window of +-2 grid steps around the tone, then refinements.
      double step = c.grid_step;
      for (int level = 0; level < 3; ++level) {
        const ToneInterval* iv = c.interval_of(bx);
        if (iv == nullptr) break;
        const double centre = bx;
        for (int i = -32; i <= 32; ++i) {
          const double x = std::clamp(centre + i * step / 16.0, iv->lo, iv->hi);
          const Score s = score(x);
          if (better(s, bs)) {
            bs = s;
            bx = x;
          }
        }
        step /= 16.0;
      }
      if (better(bs, current)) {
        f[t] = bx;
        moved = true;
      }
    }
    const double nd = c.model.min_offset_hz(f);
    if (!moved || nd <= d) {
      d = std::max(d, nd);
      break;
    }
    d = nd;
  }
  const double final_d = c.model.min_offset_hz(f);
  return {std::move(f), final_d};
}

long need_steps(const SearchContext& c, double q) {
  return std::max(1L, static_cast<long>(std::ceil(c.d_search / q - 1e-12)));
}

// n multiples of base = stride * fs / m with every interferer on a tone's slot
// kept out. t_steps = 0: the threshold the request needs on that grid.
bool comb_attempt(const SearchContext& c, int n, long m, long stride, long budget, std::vector<long>& sol,
                  long t_steps = 0) {
  ToneSlotSearch s(m, slots_in(c, m, stride), c.req.harmonics, c.req.intermod_order);
  const double q = c.req.sample_rate_hz / static_cast<double>(m);
  const long t = t_steps > 0 ? t_steps : need_steps(c, q);
  return s.find(n, t, budget, sol);
}

// For the refusal message: the largest comb base (any size) on which n tones
// fit with no product on a tone, i.e. the best spacing this planner can offer n
// tones.
ToneSet best_effort(const SearchContext& c, int n) {
  ToneSet out;
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double b_max = n >= 2 ? band / (n - 1) : c.req.band_hi_hz;
  const long m_lo = std::max(ToneSlotSearch::kMinSlots, static_cast<long>(std::ceil(fs / b_max - 1e-9)));
  const long m_hi = std::min(4'000'000L, static_cast<long>(std::ceil(fs / (band / (16.0 * n)))));
  std::vector<long> sol;
  if (m_hi < m_lo || !comb_attempt(c, n, m_hi, 1, kImproveBudget, sol, 1)) return out;
  long good = m_hi, bad_m = m_lo - 1;
  while (good - bad_m > 1) {
    const long mid = bad_m + (good - bad_m) / 2;
    std::vector<long> trial;
    if (comb_attempt(c, n, mid, 1, kImproveBudget / 4, trial, 1)) {
      good = mid;
      sol = std::move(trial);
    } else {
      bad_m = mid;
    }
  }
  out.tones = to_hz(sol, fs / static_cast<double>(good));
  out.d = c.model.min_offset_hz(out.tones);
  return out;
}

// Largest base fs / m (m integer, base >= the required offset, so an interferer
// off a tone is far enough) that fits n tones. Feasibility is decided at the
// smallest such base; with `improve`, bisection on m finds the boundary (more
// slots fit more easily), and a short scan of larger bases picks up exceptions.
// Returns m (0 if none) and the slots.
long comb_auto(const SearchContext& c, int n, bool improve, std::vector<long>& sol) {
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double b_max = n >= 2 ? band / (n - 1) : c.req.band_hi_hz;
  const long m_lo = std::max(ToneSlotSearch::kMinSlots, static_cast<long>(std::ceil(fs / b_max - 1e-9)));
  long m_hi = c.d_search > 0.0 ? static_cast<long>(std::floor(fs / c.d_search)) : m_lo + 64L * n;
  m_hi = std::min(m_hi, 4'000'000L);
  if (m_hi < m_lo || !comb_attempt(c, n, m_hi, 1, decision_budget(c, kDecisionBudget), sol)) return 0;
  if (!improve) return m_hi;
  long good = m_hi, bad_m = m_lo - 1;
  while (good - bad_m > 1) {
    const long mid = bad_m + (good - bad_m) / 2;
    std::vector<long> trial;
    if (comb_attempt(c, n, mid, 1, kImproveBudget, trial)) {
      good = mid;
      sol = std::move(trial);
    } else {
      bad_m = mid;
    }
  }
  for (long mm = std::max(m_lo, good - 16); mm < good; ++mm) {
    std::vector<long> trial;
    if (comb_attempt(c, n, mm, 1, kImproveBudget / 4, trial)) {
      sol = std::move(trial);
      return mm;
    }
  }
  return good;
}

// Fine grid (about an eighth of the required offset): depth first at the
// required threshold, then the threshold raised while it still fits. Returns
// false if the threshold does not fit; `best_effort` then holds the best lower
// threshold found (for the refusal message).
bool fine_search(const SearchContext& c, int n, bool improve, long decision_budget, ToneSet& found,
                 ToneSet* best_effort) {
  const double fs = c.req.sample_rate_hz;
  const double band = c.req.band_hi_hz - c.req.band_lo_hz;
  const double q_target = c.d_req > 0.0 ? std::min(c.d_req / 8.0, band / 8.0) : band / (32.0 * n);
  const long m = std::clamp(static_cast<long>(std::ceil(fs / q_target)), 16L, 4'000'000L);
  const double q = fs / static_cast<double>(m);
  ToneSlotSearch s(m, slots_in(c, m, 1), c.req.harmonics, c.req.intermod_order);
  std::vector<long> sol;
  long t_ok = need_steps(c, q);
  if (!s.find(n, t_ok, decision_budget, sol)) {
    if (best_effort) {
      long lo = 0, hi = t_ok;
      std::vector<long> best;
      while (hi - lo > 1) {
        const long t_try = lo + (hi - lo) / 2;
        std::vector<long> trial;
        if (s.find(n, t_try, kImproveBudget, trial)) {
          lo = t_try;
          best = std::move(trial);
        } else {
          hi = t_try;
        }
      }
      if (!best.empty()) {
        best_effort->tones = to_hz(best, q);
        best_effort->d = c.model.min_offset_hz(best_effort->tones);
      }
    }
    return false;
  }
  if (improve) {
    long t_bad = -1;
    while (t_bad < 0) {
      const long t_try = t_ok + std::max(1L, t_ok / 2);
      std::vector<long> trial;
      if (2 * t_try > m || !s.find(n, t_try, kImproveBudget, trial)) {
        t_bad = t_try;
      } else {
        t_ok = t_try;
        sol = std::move(trial);
      }
    }
    while (t_bad - t_ok > std::max(1L, t_ok / 64)) {
      const long t_try = t_ok + (t_bad - t_ok) / 2;
      std::vector<long> trial;
      if (s.find(n, t_try, kImproveBudget, trial)) {
        t_ok = t_try;
        sol = std::move(trial);
      } else {
        t_bad = t_try;
      }
    }
  }
  found.tones = to_hz(sol, q);
  found.d = c.model.min_offset_hz(found.tones);
  return true;
}

}  // namespace

// One planning run for n tones. Feasibility is decided by budgeted depth-first
// searches at the required threshold, so the answer is a deterministic function
// of the request; `improve` then maximises the closest-interferer offset.
SearchOutcome search_tones(const SearchContext& c, int n, bool improve) {
  SearchOutcome out;
  if (c.allowed.empty() || static_cast<long>(n) > c.spacing_cap()) return out;
  const double fs = c.req.sample_rate_hz;

  if (c.req.periodic_comb) {
    std::vector<long> sol;
    long m = 0, stride = 1;
    if (c.req.comb_base_hz > 0.0) {
      std::tie(m, stride) = comb_grid(fs, c.req.comb_base_hz);
      if (!comb_attempt(c, n, m, stride, decision_budget(c, kDecisionBudget), sol)) return out;
    } else {
      m = comb_auto(c, n, improve, sol);
      if (m == 0) return out;
    }
    const double q = fs / static_cast<double>(m);
    out.found.tones = to_hz(sol, q);
    out.found.d = c.model.min_offset_hz(out.found.tones);
    out.comb_base = q * static_cast<double>(stride);
    out.feasible = c.feasible(out.found.d);
    return out;
  }

  // Free placement. Comb-structured sets are tried first because they are
  // dense: on a comb whose base divides fs, products pile onto the same few
  // comb points instead of each ruling out a window of its own. The fine grid
  // covers what a comb cannot; the better one is polished off the grid.
  ToneSet best;
  std::vector<long> comb_sol;
  if (const long m = comb_auto(c, n, improve, comb_sol); m > 0) {
    best.tones = to_hz(comb_sol, fs / static_cast<double>(m));
    best.d = c.model.min_offset_hz(best.tones);
    if (!improve && c.feasible(best.d)) {
      out.found = std::move(best);
      out.feasible = true;
      return out;
    }
  }
  // When the comb found nothing the fine grid rarely does: it gets a smaller
  // budget then, which keeps refusals (and the largest-count bisection) fast.
  ToneSet fine;
  const bool have_comb = !best.tones.empty();
  if (fine_search(c, n, improve, decision_budget(c, kImproveBudget * (have_comb ? 1 : 2)), fine, nullptr) &&
      fine.d > best.d) {
    best = std::move(fine);
  }
  if (best.tones.empty()) {
    if (improve) out.found = best_effort(c, n);  // infeasible; for the message
    return out;
  }
  if (improve) {
    ToneSet p = polish(c, best.tones, 3);
    if (p.d > best.d) best = std::move(p);
  }
  out.found = std::move(best);
  out.feasible = c.feasible(out.found.d);
  return out;
}

}  // namespace stmarray::mux
