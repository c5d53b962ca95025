#include "core/scan/tracking_limit.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <deque>
#include <string>
#include <vector>

#include "sim/junction.hpp"
#include "sim/units.hpp"
#include "tips/simulated_tip_bank.hpp"

namespace stmarray::scan {

namespace {

std::string num(double v, const char* fmt = "%.3g") {
  char buf[64];
  std::snprintf(buf, sizeof buf, fmt, v);
  return buf;
}

bool engaged(loop::ZMode m) noexcept {
  return m == loop::ZMode::constant_current || m == loop::ZMode::constant_didz ||
         m == loop::ZMode::switching_over;
}

double median_of(std::vector<double> v) {
  if (v.empty()) return std::nan("");
  const auto mid = v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2);
  std::nth_element(v.begin(), mid, v.end());
  return *mid;
}

// Sliding extrema of a over [i - w, i + w] (clamped to the ends), O(n) with monotonic queues.
void window_extrema(const std::vector<double>& a, int w, std::vector<double>& mx,
                    std::vector<double>& mn) {
  const int n = static_cast<int>(a.size());
  mx.assign(n, 0.0);
  mn.assign(n, 0.0);
  std::deque<int> qmax, qmin;
  int next = 0;  // next index to enter the window
  for (int i = 0; i < n; ++i) {
    const int hi = std::min(n - 1, i + w), lo = i - w;
    for (; next <= hi; ++next) {
      while (!qmax.empty() && a[qmax.back()] <= a[next]) qmax.pop_back();
      qmax.push_back(next);
      while (!qmin.empty() && a[qmin.back()] >= a[next]) qmin.pop_back();
      qmin.push_back(next);
    }
    while (qmax.front() < lo) qmax.pop_front();
    while (qmin.front() < lo) qmin.pop_front();
    mx[i] = a[qmax.front()];
    mn[i] = a[qmin.front()];
  }
}

struct PathInputs {
  bool didz = true;
  double bias_V = -2.5, current_A = 0.5e-9;
  double h_adc = 0.0;         // ln headroom of the ADC
  double crash_margin = 3.4;  // ln margin of the crash detector on the loop's own signal
  double kv = 1.0;            // velocity constant (1/s)
  double speed = 1.0;         // nm/s
  int stride = 1;
};

// Walks every line of every tile at the tip's true positions with the gap fixed at d0 below the
// line's mean height: the loop's signal at fixed tip height is
//   di/dz  ln(2 kappa sigma) - 2 kappa (d0 - (h - <h>)),  constant current without ln(2 kappa).
// At every point: the slope s (1/nm); the feature's rise Delta, the most a lagging loop can fall
// behind: the signal's maximum over the next kTrackingFeatureWindowNm above its mean over the
// last (the level the loop held), in either scan direction; and the local E_static.
// A point limits the speed only if a loop that did not follow it at all would be lost.
void sample_path(const sim::Surface& surface, const ScanJobSpec& spec,
                 const RasterSchedule& schedule, const ChipGeometry& geometry, Eigen::Index chip_tip,
                 const PathInputs& in, TipTracking& out) {
  const double D = spec.pixel_nm();
  const double length = spec.pixels * D;
  const int n_x = std::max(2, static_cast<int>(std::ceil(length / kTrackingSampleStepNm)) + 1);
  const double dx = length / (n_x - 1);
  // One-sided feature windows of kTrackingFeatureWindowNm = 2 hw points.
  const int hw = std::max(1, static_cast<int>(std::lround(0.5 * kTrackingFeatureWindowNm / dx)));
  const int L = spec.lines_per_tile();
  const double fs = schedule.sample_rate_hz();
  const double c = kTrackingTransientFactor;
  std::vector<double> h(n_x), two_k(n_x), sig(n_x), px(n_x), py(n_x), v(n_x), neg_k(n_x);
  std::vector<double> v_max, v_min, k_negmax, k_unused, csum(n_x + 1);

  // The operating gap: the junction's at the set-point on the surface's typical barrier and
  // conductance (medians along the first line of the first tile).
  std::vector<double> bs, ss;
  const Eigen::Vector2d o0 = spec.tile_origin_nm(0);
  for (int j = 0; j < n_x; ++j) {
    const Eigen::Vector2d p =
        geometry.true_position_nm(chip_tip, o0 + Eigen::Vector2d(j * dx, 0.5 * D), 0.0);
    const sim::SurfaceSample s = surface.sample(p.x(), p.y());
    bs.push_back(std::max(s.barrier_eV, 1e-6));
    ss.push_back(s.conductance_S);
  }
  const double b_ref = median_of(bs), s_ref = median_of(ss);
  const double k_ref = sim::Junction::two_kappa_per_nm(b_ref);
  const double d0 = sim::Junction::gap_for_current_nm(in.current_A, b_ref, s_ref, in.bias_V);

  out.feature_ln_slope_per_nm = 0.0;
  out.static_excess_ln = 0.0;
  out.predicted_peak_ln = 0.0;
  out.max_speed_nm_per_s = std::numeric_limits<double>::infinity();
  double steepest = 0.0;  // over all points, for reporting when nothing limits
  Eigen::Vector2d steepest_at(std::nan(""), std::nan(""));
  for (int m = 0; m < spec.n_tiles(); ++m) {
    const Eigen::Vector2d o = spec.tile_origin_nm(m);
    for (int r = 0; r < L; r += in.stride) {
      const double t_s =
          static_cast<double>(schedule.line_first_sample(m, r, Direction::forward)) / fs;
      double h_sum = 0.0;
      for (int j = 0; j < n_x; ++j) {
        const Eigen::Vector2d p =
            geometry.true_position_nm(chip_tip, o + Eigen::Vector2d(j * dx, (r + 0.5) * D), t_s);
        const sim::SurfaceSample s = surface.sample(p.x(), p.y());
        h[j] = s.height_nm;
        two_k[j] = sim::Junction::two_kappa_per_nm(std::max(s.barrier_eV, 1e-6));
        neg_k[j] = -two_k[j];
        sig[j] = std::max(s.conductance_S, 1e-30);
        px[j] = p.x();
        py[j] = p.y();
        h_sum += h[j];
      }
      const double h_mean = h_sum / n_x;
      for (int j = 0; j < n_x; ++j) {
        v[j] = std::log(sig[j]) - two_k[j] * (d0 - (h[j] - h_mean));
        if (in.didz) v[j] += std::log(two_k[j]);
      }
      window_extrema(v, hw, v_max, v_min);
      window_extrema(neg_k, hw, k_negmax, k_unused);  // -max(-2 kappa) = the window's smallest
      csum[0] = 0.0;
      for (int j = 0; j < n_x; ++j) csum[j + 1] = csum[j] + v[j];
      auto mean = [&](int lo, int hi) {  // over [lo, hi], clamped
        lo = std::max(lo, 0);
        hi = std::min(hi, n_x - 1);
        return (csum[hi + 1] - csum[lo]) / (hi - lo + 1);
      };
      auto peak = [&](int lo) {  // max over [lo, lo + 2 hw], clamped
        return v_max[std::min(std::max(lo + hw, 0), n_x - 1)];
      };
      for (int j = 1; j < n_x; ++j) {
        const double s = std::abs(v[j] - v[j - 1]) / dx;
        if (s > steepest) {
          steepest = s;
          steepest_at = {0.5 * (px[j] + px[j - 1]), 0.5 * (py[j] + py[j - 1])};
        }
        // The rise above the level the loop held before the feature, met moving +x (trace) or
        // -x (retrace).
        const double span = std::max(peak(j - 1) - mean(j - 1 - 2 * hw, j - 1),
                                     peak(j - 2 * hw) - mean(j, j + 2 * hw));
        const int jc = std::min(std::max(j - 1 + hw, 0), n_x - 1), jd = std::max(j - hw, 0);
        const double stat =
            in.didz ? std::max(0.0, std::log(k_ref / -std::max(k_negmax[jc], k_negmax[jd]))) : 0.0;
        const double h_dyn = std::min(in.h_adc - stat, in.crash_margin);  // room for the lag
        const double e_dyn = std::min(c * in.speed * s / in.kv, span);
        out.predicted_peak_ln = std::max(out.predicted_peak_ln, stat + e_dyn);
        if (span <= h_dyn) continue;  // even a loop that did not follow it at all keeps the tip
        const double vm = std::max(0.0, h_dyn) * in.kv / (c * s);
        if (vm < out.max_speed_nm_per_s) {
          out.max_speed_nm_per_s = vm;
          out.feature_ln_slope_per_nm = s;
          out.static_excess_ln = stat;
          out.feature_nm = {0.5 * (px[j] + px[j - 1]), 0.5 * (py[j] + py[j - 1])};
        }
      }
    }
  }
  if (!std::isfinite(out.max_speed_nm_per_s)) {
    out.feature_ln_slope_per_nm = steepest;
    out.feature_nm = steepest_at;
  }
}

}  // namespace

TrackingAssessment assess_tracking(const ScanJobSpec& spec, const RasterSchedule& schedule,
                                   const engine::ArrayEngine& engine, const ChipGeometry& geometry,
                                   std::int32_t first_tip_id) {
  TrackingAssessment a;
  a.speed_nm_per_s = schedule.effective_speed_nm_per_s();
  const auto* sim_bank = dynamic_cast<const tips::SimulatedTipBank*>(&engine.bank());
  const tips::TipBank& bank = engine.bank();
  const mux::ChannelTopology& topo = bank.topology();
  const loop::ZLoopBank& loops = engine.loops();
  a.sampled = sim_bank != nullptr && !(spec.feature_ln_slope_per_nm > 0.0);
  if (a.sampled) {
    const double per_line = std::ceil(spec.tile_nm / kTrackingSampleStepNm) + 1.0;
    const double total = per_line * spec.lines_per_tile() * spec.n_tiles() *
                         static_cast<double>(std::max<std::size_t>(1, spec.tips.size()));
    a.line_stride = std::max(1, static_cast<int>(std::ceil(total / kTrackingMaxSamples)));
  }
  const double two_kappa0 = sim::Junction::two_kappa_per_nm(engine.config().nominal_barrier_eV);
  for (int k : spec.tips) {
    TipTracking t;
    t.tip = k;
    const double crash_margin = loops.safety(k).crash_ln_margin;
    const loop::ZMode mode = loops.mode(k);
    if (!engaged(mode) || mode == loop::ZMode::switching_over) {
      a.tips.push_back(t);
      continue;
    }
    t.assessed = true;
    t.didz = mode == loop::ZMode::constant_didz;
    const loop::LoopGains& g = loops.gains(k);
    const double ki = t.didz ? g.didz_ki_V_per_s : g.cc_ki_V_per_s;
    t.velocity_constant_per_s = ki * two_kappa0 * engine.z_gain_nm_per_V(k);
    t.operating_current_A = loops.cc_setpoint_A(k);

    // Headroom: the channel's ADC, shared with the other engaged tips on it.
    const int c = topo.channel_of(k);
    const double gain = std::abs(bank.current_response_V_per_A(c, 0.0));
    t.full_scale_A = gain > 0.0 ? bank.adc_full_scale_V() / gain : 0.0;
    double others = 0.0;
    t.tips_on_channel = 0;
    for (int j : topo.tips_on(c)) {
      if (!engaged(loops.mode(j))) continue;
      ++t.tips_on_channel;
      if (j != k) others += loops.cc_setpoint_A(j);
    }
    const double room = t.full_scale_A - others;

    const double h_adc = room > t.operating_current_A * 1e-6
                             ? std::log(room / t.operating_current_A)
                             : -std::numeric_limits<double>::infinity();
    const double kv = t.velocity_constant_per_s;
    if (a.sampled) {
      PathInputs in;
      in.didz = t.didz;
      in.bias_V = bank.bias_V(k);
      in.current_A = t.operating_current_A;
      in.h_adc = h_adc;
      in.crash_margin = crash_margin;
      in.kv = kv;
      in.speed = a.speed_nm_per_s;
      in.stride = a.line_stride;
      sample_path(sim_bank->surface(), spec, schedule, geometry, first_tip_id + k, in, t);
    } else {
      // A feature of unknown extent: assume it is tall enough to lose the tip.
      const double s = spec.feature_ln_slope_per_nm;
      t.feature_ln_slope_per_nm = s;
      t.predicted_peak_ln = kTrackingTransientFactor * a.speed_nm_per_s * s / kv;
      if (s > 0.0)
        t.max_speed_nm_per_s =
            std::max(0.0, std::min(h_adc, crash_margin)) * kv / (kTrackingTransientFactor * s);
    }
    const double h_crash = crash_margin + (t.didz ? t.static_excess_ln : 0.0);
    t.adc_limited = h_adc <= h_crash;
    t.headroom_ln = std::min(h_adc, h_crash);
    if (t.max_speed_nm_per_s < a.max_speed_nm_per_s) {
      a.max_speed_nm_per_s = t.max_speed_nm_per_s;
      a.limiting_tip = k;
    }
    a.tips.push_back(t);
  }
  return a;
}

std::string TrackingAssessment::describe() const {
  const TipTracking* t = nullptr;
  for (const TipTracking& x : tips)
    if (x.tip == limiting_tip) t = &x;
  if (!t) return "no target tip limits the scan speed";
  std::string where;
  if (std::isfinite(t->feature_nm.x()))
    where = " at (" + num(t->feature_nm.x(), "%.2f") + ", " + num(t->feature_nm.y(), "%.2f") +
            ") nm";
  const double fx = t->velocity_constant_per_s / (2.0 * kPi);
  std::string s = "at " + num(speed_nm_per_s) + " nm/s tip " + std::to_string(t->tip) + "'s " +
                  (t->didz ? "di/dz" : "constant-current") + " loop (velocity constant " +
                  num(t->velocity_constant_per_s) + "/s, crossover " + num(fx) +
                  " Hz) lags the steepest feature on its path (ln signal changing by " +
                  num(t->feature_ln_slope_per_nm) + " per nm" + where +
                  (sampled ? ", e.g. a dangling bond" : ", from feature_ln_slope_per_nm") +
                  "): predicted current excursion ln " + num(t->predicted_peak_ln) +
                  " against a headroom of ln " + num(t->headroom_ln) + " (";
  if (t->adc_limited)
    s += "ADC full scale " + num(t->full_scale_A * 1e9) + " nA shared by " +
         std::to_string(t->tips_on_channel) + " tip" + (t->tips_on_channel == 1 ? "" : "s") +
         " of " + num(t->operating_current_A * 1e9) + " nA";
  else
    s += "the crash detector's margin";
  s += "); the tracking limit is " + num(max_speed_nm_per_s) +
       " nm/s: scan slower, raise the loop bandwidth (a higher lock-in LPF cutoff), give the "
       "preamp more range, or put fewer tips on one preamp";
  return s;
}

}  // namespace stmarray::scan
