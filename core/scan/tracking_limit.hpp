#pragma once
// How fast a scan may go before a tip's z loop lags the surface far enough to lose tracking.
//
// The loops are type 1 (PI on ln of the signal, a plant without integrator), so a disturbance
// that raises ln(signal) at a rate r (1/s) leaves a following error of about r / K_v, with the
// velocity constant K_v = k_i * 2 kappa0 * dz/du (= 2 pi f_x by the engine's gain design;
// f_x ~ 39 Hz for the di/dz loop at the paper's 8th-order 300 Hz lock-in LPF, 150 Hz for
// constant current). Scanning at v over a feature whose ln signal at fixed tip height rises by
// s per nm along the fast axis, the peak excursion of the tip's current above its operating
// point is
//
//   E = E_static + min(c * v * s / K_v, Delta)      (Delta: the feature's rise, below)
//
//   E_static  di/dz mode: ln(kappa0 / kappa_min), the DC current's rise where the barrier is
//             lower while the loop holds di/dz (0.35 on a dangling bond of half the barrier);
//             constant current: 0
//   c         1.22, the transient's overshoot over the ramp error [model: measured on the seed-7
//             Si(100)-2x1:H surface, 5-20 nm/s across a dangling bond, 1.15-1.22]
//
// The tip is lost when E exceeds the headroom H: the current ADC clips (a long-clipped channel
// blinds the lock-ins, and the loop withdraws every tip on it) or the signal passes the crash
// detector's margin, although the tip never comes near the surface:
//
//   H = min( ln((I_fs - sum of the other engaged tips' currents on the channel) / i_k),
//            crash_ln_margin + E_static (di/dz) or crash_ln_margin (constant current) )
//   I_fs = ADC full scale / DC preamp gain,  i_k = the tip's constant-current set-point
//
// so the tracking limit is v_max = (H - E_static) K_v / (c s). A lagging loop can fall behind a
// feature by no more than the feature's own rise Delta (the fixed-height signal's maximum over
// the next 0.5 nm above its mean over the last 0.5 nm, the level the loop held), so only
// features with E_static + Delta > H limit the speed: a dangling bond (Delta ~ 6) does; the
// lattice corrugation (~ 0.6) does not, nor, with one tip on a preamp, a step edge with the
// corrugation beside it (~ 3.0: a seed-7 8 nm tile with steps but no dangling bonds or defects
// is tracked at the paper's 100 nm/s); on a shared preamp (less headroom) a step can limit.
// On a simulated bank the check samples the bank's surface every 0.01 nm along every line of
// every tile at the tip's true positions (scale, rotation, offset and drift; creep is below 1 %
// of a move and ignored) with the gap fixed at the set-point's; elsewhere it uses
// ScanJobSpec::feature_ln_slope_per_nm (a feature assumed tall enough to lose the tip).
// Measured on seed-7 Si(100)-2x1:H (dangling bonds: s ~ 20-26 /nm), the prediction separated
// every scan that lost its tips from every one that kept them (1 and 4 tips per preamp,
// 8 and 16 nm tiles, 20 and 25 nm/s), within ~5 % of H.

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <string>
#include <vector>

#include "core/engine/array_engine.hpp"
#include "core/scan/chip_geometry.hpp"
#include "core/scan/raster_schedule.hpp"
#include "core/scan/scan_job.hpp"

namespace stmarray::scan {

inline constexpr double kTrackingTransientFactor = 1.22;  // c above [model, measured]
inline constexpr double kTrackingSampleStepNm = 0.01;     // surface sampling along a line
inline constexpr double kTrackingFeatureWindowNm = 0.5;   // extent of one feature's rise
// Above this share of the limit a job runs but its status says it is marginal.
inline constexpr double kTrackingMarginalFraction = 0.9;
// The check samples at most this many surface points per job (every n-th line beyond it).
inline constexpr std::int64_t kTrackingMaxSamples = 20'000'000;

struct TipTracking {
  int tip = -1;            // engine index
  bool assessed = false;   // false: not tracking at scan start (not in a feedback mode)
  bool didz = false;       // di/dz loop (else constant current)
  double velocity_constant_per_s = 0.0;  // K_v
  // s: the slope of the limiting feature (or the steepest on the path when nothing limits)
  double feature_ln_slope_per_nm = 0.0;
  Eigen::Vector2d feature_nm{std::numeric_limits<double>::quiet_NaN(),
                             std::numeric_limits<double>::quiet_NaN()};  // where (sample frame)
  double static_excess_ln = 0.0;  // E_static
  double headroom_ln = 0.0;       // H
  bool adc_limited = true;        // H set by the ADC (else by the crash margin)
  double full_scale_A = 0.0;      // I_fs
  double operating_current_A = 0.0;
  int tips_on_channel = 1;          // engaged tips sharing the preamp (this one included)
  double predicted_peak_ln = 0.0;  // E at the job's speed
  double max_speed_nm_per_s = std::numeric_limits<double>::infinity();
};

struct TrackingAssessment {
  double speed_nm_per_s = 0.0;
  double max_speed_nm_per_s = std::numeric_limits<double>::infinity();
  int limiting_tip = -1;  // engine index, -1 if nothing limits
  bool sampled = false;   // slopes from the simulated surface (else from the spec)
  int line_stride = 1;    // every n-th line sampled
  std::vector<TipTracking> tips;  // one per target tip, in spec.tips order

  bool exceeded() const noexcept { return speed_nm_per_s > max_speed_nm_per_s; }
  bool marginal() const noexcept {
    return speed_nm_per_s > kTrackingMarginalFraction * max_speed_nm_per_s;
  }
  // One sentence for the limiting tip: what limits it, the prediction and what to change.
  std::string describe() const;
};

// spec.tips must be filled (engine indices). first_tip_id: the chip id of engine tip 0. The
// schedule gives the effective speed and the tiles' timing (for drift).
TrackingAssessment assess_tracking(const ScanJobSpec& spec, const RasterSchedule& schedule,
                                   const engine::ArrayEngine& engine, const ChipGeometry& geometry,
                                   std::int32_t first_tip_id);

}  // namespace stmarray::scan
