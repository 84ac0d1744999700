#pragma once
// Bayesian fusion of Gaussian position estimates (Luchetti et al. 2021, eq. 24-25),
// in information form:
//   C_fused = (sum_i C_i^-1)^-1,   p_fused = C_fused sum_i C_i^-1 p_i.
// Each C_i^-1 p_i and C_i^-1 are formed by Cholesky solves (no explicit inverse
// of an input); the result is symmetrised.
// Pure functions: thread-compatible.

#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "Eigen/Core"
#include "server/models/gaussian.h"

namespace tether::models {

// Fuses two or more estimates. Errors: fewer than two inputs, non-finite mean,
// a covariance that is non-finite, asymmetric or not positive definite.
absl::StatusOr<Gaussian2> Fuse(absl::Span<const Gaussian2> estimates);

// One UWB range as a measurement of the tag position p: |p - anchor| = range_m.
struct RangeObservation {
  Eigen::Vector2d anchor = Eigen::Vector2d::Zero();  // [m] in R
  double range_m = 0.0;
  double sigma_m = 0.0;
};

// Fuses a position estimate (the camera's) with UWB ranges, each range
// linearised at the fused position: the Gauss-Newton maximum of
//   -(p - p_prior)^T C_prior^-1 (p - p_prior) - (d - h(p))^T R^-1 (d - h(p)),
// h_i(p) = |p - a_i| (an iterated EKF range update of the prior), with
// covariance (C_prior^-1 + H^T R^-1 H)^-1 at the optimum. R = diag(sigma_i^2),
// plus, with exactly two ranges and baseline_sigma_m > 0, the anchor spacing's
// uncertainty (the anchors move apart symmetrically about their midpoint).
// The same Bayesian fusion as Fuse() of the closed-form fix, except that
// Fuse() takes the fix's covariance linearised at the fix itself: off the
// true bearing by the fix's lateral error, which tilts its precise (range)
// axis and drags the fused lateral position (decisions/0012).
// Errors: no ranges, a non-finite input, a non-positive sigma, a prior
// covariance that is not positive definite, an iterate on an anchor.
absl::StatusOr<Gaussian2> FuseRanges(const Gaussian2& prior,
                                     absl::Span<const RangeObservation> ranges,
                                     double baseline_sigma_m = 0.0);

// Squared Mahalanobis distance between two independent estimates:
//   (p_a - p_b)^T (C_a + C_b)^-1 (p_a - p_b), chi-square with 2 dof if they agree.
absl::StatusOr<double> MahalanobisSquared(const Gaussian2& a, const Gaussian2& b);

// True when the two estimates agree at `probability` (default 99 %:
// MahalanobisSquared <= ChiSquare2Quantile(probability)).
absl::StatusOr<bool> Consistent(const Gaussian2& a, const Gaussian2& b, double probability = 0.99);

}  // namespace tether::models
