#pragma once
// A 2-D Gaussian estimate on the ground plane of the robot frame R
// (x forward, y left, metres) and its confidence ellipse.
// Pure value types and functions: thread-compatible, no I/O.

#include "Eigen/Core"
#include "absl/status/status.h"

namespace tether::models {

struct Gaussian2 {
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();  // [m]
  Eigen::Matrix2d cov = Eigen::Matrix2d::Identity();  // [m^2], symmetric PSD
};

// Confidence ellipse of a 2-D Gaussian: the region (p - mean)^T cov^-1 (p - mean) <= k^2
// with k^2 the chi-square quantile for 2 degrees of freedom at `probability`
// (k = 2.4477 at 95 %, the paper's figure 12).
struct Ellipse {
  double semi_major = 0.0;  // [m]
  double semi_minor = 0.0;  // [m]
  double angle_rad = 0.0;   // angle of the major axis from +x towards +y, in (-pi/2, pi/2]
};

// k^2 = -2 ln(1 - probability): the exact chi-square(2) quantile.
double ChiSquare2Quantile(double probability);

// Ellipse of `cov` at `probability` (default 95 %). Requires a finite symmetric PSD cov.
Ellipse ConfidenceEllipse(const Eigen::Matrix2d& cov, double probability = 0.95);

// The symmetric part of a square matrix, (m + m^T) / 2, as a new matrix, so
// that `P = SymmetricPart(P)` is exactly symmetric. Written in place as
// `P = 0.5 * (P + P.transpose())`, Eigen evaluates coefficient by coefficient
// into P and reads P(j, i) after it has overwritten it: the result stays
// asymmetric (decisions/0026).
template <typename Derived>
typename Derived::PlainObject SymmetricPart(const Eigen::MatrixBase<Derived>& m) {
  typename Derived::PlainObject out = 0.5 * (m + m.transpose());
  return out;
}

// OK when `cov` is finite, symmetric (to a relative tolerance) and positive
// semi-definite (strictly positive definite when `require_pd`); an error naming `what` otherwise.
absl::Status ValidateCovariance(const Eigen::Matrix2d& cov, bool require_pd,
                                const char* what = "covariance");

}  // namespace tether::models
