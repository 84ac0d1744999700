#pragma once
// UWB tag position from two-way ranges to anchors on the robot
// (Luchetti et al. 2021, section 4.1, eq. 2-10), plus:
//   - per-anchor, distance-dependent systematic offset correction,
//   - a range-quality (obstruction) rule with drop / inflate policies,
//   - a weighted Gauss-Newton fix for three or more anchors.
//
// Frames: anchor and tag positions are in the robot frame R on the ground
// plane (x forward, y left, metres). The paper's camera-frame layout (lateral X,
// depth Z, generic anchor at X = +d3/2, master at X = -d3/2) is the default
// layout here: generic anchor at y = -d3/2, master at y = +d3/2, both at x = 0.
//
// Two-anchor closed form, in the baseline frame (s along the baseline from the
// master towards the generic anchor, t perpendicular, +t = "front"):
//   s = (d2^2 - d1^2) / (2 d3)                                     (eq. 4)
//   t = +/- 1/2 sqrt(Q),  Q = 2(d1^2 + d2^2) - d3^2 - (d1^2 - d2^2)^2 / d3^2   (eq. 5)
// Covariance C = J C_d J^T with C_d = diag(s1^2, s2^2, s3^2) (eq. 6-7) and the
// analytic Jacobian J of (s, t) with respect to (d1, d2, d3), derived in
// docs/models.md (the paper's eq. 8-9 have typos).
//
// Pure functions: thread-compatible, no I/O, no clock.

#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "server/models/gaussian.h"

namespace tether::models {

// Distance-dependent systematic offset of one anchor's ranges:
// offset(d) = measured - true. Either a polynomial in the measured distance
// (coefficients c0 + c1 d + c2 d^2 ...) or a piecewise-linear table over
// measured distance (clamped at the ends). Empty = no correction. When both
// are set the polynomial is used.
struct RangeOffsetModel {
  std::vector<double> polynomial;                     // [m], [m/m], [m/m^2] ...
  std::vector<std::pair<double, double>> table;       // (measured distance [m], offset [m]), sorted
  double Offset(double measured_m) const;
  bool empty() const { return polynomial.empty() && table.empty(); }
};

// Optional DW1000 diagnostics that travel with a range.
struct RangeDiagnostics {
  std::optional<double> first_path_power_dbm;  // FP_POWER (user manual 4.7.1)
  std::optional<double> rx_power_dbm;          // RX_POWER (user manual 4.7.2)
  // Channel-impulse-response features when available.
  std::optional<double> cir_rise_time_ns;      // first path to peak
  std::optional<double> cir_kurtosis;
};

// What to do with a range that the obstruction rule flags.
enum class ObstructionPolicy {
  kDrop,     // discard it (the caller holds the last good value, as in the paper)
  kInflate,  // keep it, less `nlos_bias_m`, with sigma multiplied by `inflate_factor`
};

// Flags a range as obstructed (non-line-of-sight). A test that lacks its
// diagnostic is not applied. Defaults follow the DW1000 user manual's rule of
// thumb: RX_POWER - FP_POWER above about 6 dB suggests NLOS.
struct ObstructionRule {
  std::optional<double> max_power_gap_db = 6.0;       // flag if rx - fp > this
  std::optional<double> min_first_path_power_dbm;     // flag if fp < this
  std::optional<double> max_cir_rise_time_ns;         // flag if rise time > this
  ObstructionPolicy policy = ObstructionPolicy::kInflate;
  // 3: the built-in simulator's flagged range noise, 0.153 m = 3.05 x the fitted 0.050 m,
  // as `tether calibrate uwb --recording` measures it (decisions/0017).
  double inflate_factor = 3.0;
  // Under kInflate, the mean excess subtracted from a flagged range [m]: with
  // the direct path weakened or lost an obstructed range is long, never short,
  // so the inflated sigma alone leaves it biased (decisions/0015).
  double nlos_bias_m = 0.3;
  // The standard deviation of one obstruction episode's excess about
  // nlos_bias_m [m]: the prior of the tracker's range bias state
  // (decisions/0016).
  double nlos_bias_sigma_m = 0.15;
};

// One anchor: its position in R, its nominal range sigma and offset model.
struct UwbAnchor {
  std::string id;
  Eigen::Vector2d p_RA = Eigen::Vector2d::Zero();  // [m] in R
  double sigma_m = 0.05;                           // range standard deviation [m]
  RangeOffsetModel offset;
};

struct UwbConfig {
  // At least two anchors. With exactly two, anchors[0] is the paper's generic
  // anchor (range d1) and anchors[1] the master (range d2).
  std::vector<UwbAnchor> anchors;
  double baseline_sigma_m = 0.01;  // sigma3: uncertainty of the anchor spacing d3 [m]
  ObstructionRule obstruction;
  // Q < 0 (circles that do not quite meet, near the baseline) is accepted and
  // clamped to t = 0 when it is within this many standard deviations of Q.
  double infeasibility_tolerance_sigma = 3.0;
  // Adds the second-order term of the fix's bend along its range circle to
  // the covariance (SolveTwoAnchors): the linearised ellipse is a straight
  // sliver along the tangent, while a bearing error d moves the fix along the
  // circle, r (1 - cos d) off that tangent. Off, the covariance is the paper's
  // first-order one (eq. 10).
  bool range_circle_curvature = true;
  // The paper's layout: generic anchor at y = -d3/2, master at y = +d3/2, both at x = 0.
  static UwbConfig PaperDefault(double d3_m = 0.6);
};

// Longest range a board reports (DW1000 boards reach a few hundred metres);
// anything beyond is a corrupted number. The serial parsers and the model
// both refuse it.
inline constexpr double kMaxUwbRangeM = 1000.0;

// One measured range to one anchor.
struct UwbRange {
  double range_m = 0.0;
  RangeDiagnostics diagnostics;
};

// A range after correction and quality check.
struct CorrectedRange {
  double range_m = 0.0;   // offset removed
  double sigma_m = 0.0;   // possibly inflated
  bool obstructed = false;
  bool dropped = false;   // obstructed under the kDrop policy: not usable
};

// Applies the anchor's offset model and the obstruction rule. Errors on a
// negative, NaN or infinite range.
absl::StatusOr<CorrectedRange> CorrectRange(const UwbAnchor& anchor, const ObstructionRule& rule,
                                            const UwbRange& range);

// Jacobian of (s, t) with respect to (d1, d2, d3) at the front solution (t >= 0),
// exact first derivatives of eq. 4-5; requires Q > 0 (the t-row is NaN otherwise).
// Not regularised: SolveTwoAnchors regularises near the baseline.
Eigen::Matrix<double, 2, 3> BaselineJacobian(double d1, double d2, double d3);

struct TwoAnchorFix {
  Gaussian2 front;  // +t side of the baseline (in front of the robot, default layout)
  Gaussian2 back;   // the mirror solution
  bool near_baseline = false;  // linearisation weak: t below its regularisation scale
};

// Closed-form fix from two corrected ranges d1 (anchors[0]) and d2 (anchors[1]),
// both mirror solutions with their covariances in R. Errors: fewer than two
// anchors, zero baseline, non-finite/negative/zero ranges, |d1 - d2| > d3 or
// d1 + d2 < d3 beyond the tolerance. Near the baseline the t-row of the Jacobian
// is regularised (see docs/models.md) so the covariance grows but stays finite;
// inside that zone (near_baseline) the s-t covariance is also blended towards
// its exact value on the baseline, so that the ellipse is not a sliver.
// With config.range_circle_curvature, each fix's covariance also holds the
// radial second moment of the bend along the range circle (see uwb.cc).
absl::StatusOr<TwoAnchorFix> SolveTwoAnchors(const UwbConfig& config, double d1_m, double d2_m,
                                             double sigma1_m, double sigma2_m);

// Weighted Gauss-Newton least squares over three or more anchors:
// minimises sum ((|p - a_i| - d_i) / sigma_i)^2, covariance (J^T R^-1 J)^-1.
// `initial` seeds the iteration (e.g. the two-anchor front fix); without it the
// linearised (difference-of-squares) solution is used. Dropped ranges are
// skipped; at least three usable ranges are required (with or without a seed).
// Errors when the anchors are collinear without a seed, when the problem is
// singular, or it does not converge.
absl::StatusOr<Gaussian2> SolveMultiAnchor(const std::vector<UwbAnchor>& anchors,
                                           const std::vector<CorrectedRange>& ranges,
                                           const std::optional<Eigen::Vector2d>& initial = {});

}  // namespace tether::models
