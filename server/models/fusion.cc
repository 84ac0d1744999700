// Bayesian fusion of independent Gaussian position estimates (Luchetti et al.
// 2021, eq. 24-25) in information form:
//   Lambda = sum_i C_i^-1,   eta = sum_i C_i^-1 p_i,
//   C_fused = Lambda^-1,     p_fused = Lambda^-1 eta.
// C_i^-1 and C_i^-1 p_i come from each input's Cholesky factor; Lambda is
// factored once more (LLT) for the fused moments.

#include "server/models/fusion.h"

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"

namespace tether::models {

absl::StatusOr<Gaussian2> Fuse(absl::Span<const Gaussian2> estimates) {
  if (estimates.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("fusion needs at least two estimates, got ", estimates.size()));
  }
  Eigen::Matrix2d information = Eigen::Matrix2d::Zero();
  Eigen::Vector2d information_mean = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < estimates.size(); ++i) {
    const Gaussian2& e = estimates[i];
    if (!e.mean.allFinite()) {
      return absl::InvalidArgumentError(absl::StrCat("estimate ", i, ": mean is not finite"));
    }
    if (absl::Status s = ValidateCovariance(e.cov, /*require_pd=*/true); !s.ok()) {
      return absl::InvalidArgumentError(absl::StrCat("estimate ", i, ": ", s.message()));
    }
    const Eigen::LLT<Eigen::Matrix2d> llt(0.5 * (e.cov + e.cov.transpose()));
    if (llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError(
          absl::StrCat("estimate ", i, ": covariance has no Cholesky factor"));
    }
    information += llt.solve(Eigen::Matrix2d::Identity());
    information_mean += llt.solve(e.mean);
  }
  information = 0.5 * (information + information.transpose());
  const Eigen::LLT<Eigen::Matrix2d> llt(information);
  if (llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("fused information matrix is not positive definite");
  }
  Gaussian2 fused;
  fused.mean = llt.solve(information_mean);
  const Eigen::Matrix2d cov = llt.solve(Eigen::Matrix2d::Identity());
  fused.cov = 0.5 * (cov + cov.transpose());
  if (!fused.mean.allFinite() || !fused.cov.allFinite()) {
    return absl::InvalidArgumentError("fused estimate is not finite");
  }
  return fused;
}

absl::StatusOr<double> MahalanobisSquared(const Gaussian2& a, const Gaussian2& b) {
  if (!a.mean.allFinite() || !b.mean.allFinite()) {
    return absl::InvalidArgumentError("mean is not finite");
  }
  // Each may be singular (e.g. a degenerate direction) as long as the sum is not.
  if (absl::Status s = ValidateCovariance(a.cov, /*require_pd=*/false, "first covariance");
      !s.ok()) {
    return s;
  }
  if (absl::Status s = ValidateCovariance(b.cov, /*require_pd=*/false, "second covariance");
      !s.ok()) {
    return s;
  }
  const Eigen::Matrix2d S = 0.5 * (a.cov + a.cov.transpose() + b.cov + b.cov.transpose());
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(S);
  const Eigen::Vector2d D = ldlt.vectorD();
  if (ldlt.info() != Eigen::Success || !(D.minCoeff() > 1e-12 * D.cwiseAbs().maxCoeff())) {
    return absl::InvalidArgumentError("sum of covariances is not positive definite");
  }
  const Eigen::Vector2d delta = a.mean - b.mean;
  return delta.dot(ldlt.solve(delta));
}

absl::StatusOr<bool> Consistent(const Gaussian2& a, const Gaussian2& b, double probability) {
  if (!(probability > 0.0 && probability < 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("probability must be in (0, 1), got ", probability));
  }
  const absl::StatusOr<double> m2 = MahalanobisSquared(a, b);
  if (!m2.ok()) return m2.status();
  return *m2 <= ChiSquare2Quantile(probability);
}

}  // namespace tether::models
