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
#include "server/models/gaussian.h"

namespace tether::models {

// Fuses two or more estimates. Errors: fewer than two inputs, non-finite mean,
// a covariance that is non-finite, asymmetric or not positive definite.
absl::StatusOr<Gaussian2> Fuse(absl::Span<const Gaussian2> estimates);

// Squared Mahalanobis distance between two independent estimates:
//   (p_a - p_b)^T (C_a + C_b)^-1 (p_a - p_b), chi-square with 2 dof if they agree.
absl::StatusOr<double> MahalanobisSquared(const Gaussian2& a, const Gaussian2& b);

// True when the two estimates agree at `probability` (default 99 %:
// MahalanobisSquared <= ChiSquare2Quantile(probability)).
absl::StatusOr<bool> Consistent(const Gaussian2& a, const Gaussian2& b, double probability = 0.99);

}  // namespace tether::models
