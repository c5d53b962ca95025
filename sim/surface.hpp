#pragma once
// The surface a tip images, as three smooth fields of lateral position (x, y) in nm:
//
//   height_nm(x, y)      topographic height h
//   barrier_eV(x, y)     local barrier height phi
//   conductance_S(x, y)  junction prefactor sigma (i = sigma * V_b * exp(-2 kappa delta))
//
// Implementations are immutable while being sampled, except through explicit state changes
// (lithography changes H occupancy between, never during, engine runs: tips in different
// chunks of a time block are at different samples). The engine calls sample_range() per sample
// for each range of tips it steps; sample_many() is the same for all tips.

#include <Eigen/Core>

namespace stmarray::sim {

struct SurfaceSample {
  double height_nm = 0.0;
  double barrier_eV = 2.0;
  double conductance_S = 77.5e-6;
};

class Surface {
 public:
  virtual ~Surface() = default;
  virtual SurfaceSample sample(double x_nm, double y_nm) const = 0;
  // Batch form over tips; the default loops over sample().
  virtual void sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                           Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                           Eigen::ArrayXd& conductance_S) const noexcept;
  // Entries [begin, end) only; safe to call concurrently for disjoint ranges. The default
  // loops over sample().
  virtual void sample_range(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                            Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                            Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                            Eigen::Index end) const noexcept;
};

// A flat surface with sinusoidal corrugation along x and y and an optional straight step
// (height step_nm for x >= step_x_nm). Electronic fields vary in phase with the height
// corrugation with relative amplitudes barrier_rel and conductance_rel (signed), so a test
// can dial phi and sigma independently or anti-correlated.
class CorrugatedSurface final : public Surface {
 public:
  struct Params {
    double period_x_nm = 0.384;
    double period_y_nm = 0.768;
    double amplitude_x_nm = 0.02;
    double amplitude_y_nm = 0.03;
    double barrier_eV = 2.0;
    double conductance_S = 77.5e-6;
    double barrier_rel = 0.0;      // phi = phi0 * (1 + barrier_rel * c(x, y))
    double conductance_rel = 0.0;  // sigma = sigma0 * (1 + conductance_rel * c(x, y))
    double step_x_nm = 1e300;      // no step by default
    double step_nm = 0.0;
  };
  explicit CorrugatedSurface(const Params& params);
  SurfaceSample sample(double x_nm, double y_nm) const override;
  // The same fields as sample(), bit for bit, in SIMD lanes.
  void sample_many(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                   Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                   Eigen::ArrayXd& conductance_S) const noexcept override;
  void sample_range(const Eigen::ArrayXd& x_nm, const Eigen::ArrayXd& y_nm,
                    Eigen::ArrayXd& height_nm, Eigen::ArrayXd& barrier_eV,
                    Eigen::ArrayXd& conductance_S, Eigen::Index begin,
                    Eigen::Index end) const noexcept override;
  const Params& params() const { return params_; }
  // Mutable so a scenario (e.g. a crash test) can raise a step while the engine is paused.
  void set_params(const Params& params);

 private:
  Params params_;
};

}  // namespace stmarray::sim
