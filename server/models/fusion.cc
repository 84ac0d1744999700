// Bayesian fusion of independent Gaussian position estimates (Luchetti et al.
// 2021, eq. 24-25) in information form:
//   Lambda = sum_i C_i^-1,   eta = sum_i C_i^-1 p_i,
//   C_fused = Lambda^-1,     p_fused = Lambda^-1 eta.
// C_i^-1 and C_i^-1 p_i come from each input's Cholesky factor; Lambda is
// factored once more (LLT) for the fused moments.

#include "server/models/fusion.h"

#include <cmath>

#include "Eigen/Cholesky"
#include "Eigen/Dense"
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
  information = SymmetricPart(information);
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

absl::StatusOr<Gaussian2> FuseRanges(const Gaussian2& prior,
                                     absl::Span<const RangeObservation> ranges,
                                     double baseline_sigma_m) {
  if (ranges.empty()) return absl::InvalidArgumentError("range fusion needs at least one range");
  if (!prior.mean.allFinite()) return absl::InvalidArgumentError("prior: mean is not finite");
  if (absl::Status s = ValidateCovariance(prior.cov, /*require_pd=*/true); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat("prior: ", s.message()));
  }
  const Eigen::LLT<Eigen::Matrix2d> prior_llt(0.5 * (prior.cov + prior.cov.transpose()));
  if (prior_llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("prior: covariance has no Cholesky factor");
  }
  const Eigen::Matrix2d prior_information = prior_llt.solve(Eigen::Matrix2d::Identity());
  const int n = static_cast<int>(ranges.size());
  for (int i = 0; i < n; ++i) {
    const RangeObservation& r = ranges[i];
    if (!r.anchor.allFinite() || !std::isfinite(r.range_m) || !std::isfinite(r.sigma_m)) {
      return absl::InvalidArgumentError(absl::StrCat("range ", i, ": not finite"));
    }
    if (!(r.sigma_m > 0.0)) {
      return absl::InvalidArgumentError(
          absl::StrCat("range ", i, ": sigma must be positive, got ", r.sigma_m));
    }
  }
  if (!std::isfinite(baseline_sigma_m) || baseline_sigma_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("baseline sigma must be finite and >= 0, got ", baseline_sigma_m));
  }
  const bool with_baseline = n == 2 && baseline_sigma_m > 0.0 &&
                             (ranges[1].anchor - ranges[0].anchor).norm() > 0.0;

  // Gauss-Newton from the prior's mean: its bearing is the one the ranges
  // should be linearised at when the prior is the camera's.
  Eigen::Vector2d p = prior.mean;
  Eigen::Matrix2d information = prior_information;
  constexpr int kMaxIterations = 10;
  constexpr double kStepTolerance = 1e-7;  // [m]
  for (int iteration = 0; iteration < kMaxIterations; ++iteration) {
    Eigen::MatrixXd H(n, 2);
    Eigen::VectorXd residual(n);
    Eigen::VectorXd baseline_row = Eigen::VectorXd::Zero(n);
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d delta = p - ranges[i].anchor;
      const double distance = delta.norm();
      if (!(distance > 1e-9)) {
        return absl::InvalidArgumentError(
            absl::StrCat("range fusion: iterate on anchor ", i, ", range undefined"));
      }
      H.row(i) = (delta / distance).transpose();
      residual(i) = ranges[i].range_m - distance;
    }
    Eigen::MatrixXd R = Eigen::MatrixXd::Zero(n, n);
    for (int i = 0; i < n; ++i) R(i, i) = ranges[i].sigma_m * ranges[i].sigma_m;
    if (with_baseline) {
      // Spacing d3 + e: anchor 0 moves by -u e/2, anchor 1 by +u e/2, so the
      // ranges change by +H_0 u e/2 and -H_1 u e/2.
      const Eigen::Vector2d u = (ranges[1].anchor - ranges[0].anchor).normalized();
      baseline_row(0) = 0.5 * H.row(0).dot(u);
      baseline_row(1) = -0.5 * H.row(1).dot(u);
      R += baseline_sigma_m * baseline_sigma_m * baseline_row * baseline_row.transpose();
    }
    const Eigen::LLT<Eigen::MatrixXd> r_llt(R);
    if (r_llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError("range noise covariance is not positive definite");
    }
    const Eigen::MatrixXd Rinv_H = r_llt.solve(H);
    information = prior_information + H.transpose() * Rinv_H;
    information = SymmetricPart(information);
    // Normal equations of the linearised cost about p.
    const Eigen::Vector2d gradient =
        prior_information * (prior.mean - p) + Rinv_H.transpose() * residual;
    const Eigen::LLT<Eigen::Matrix2d> llt(information);
    if (llt.info() != Eigen::Success) {
      return absl::InvalidArgumentError("fused information matrix is not positive definite");
    }
    const Eigen::Vector2d step = llt.solve(gradient);
    p += step;
    if (!p.allFinite()) return absl::InvalidArgumentError("range fusion diverged");
    if (step.norm() < kStepTolerance) break;
  }
  const Eigen::LLT<Eigen::Matrix2d> llt(information);
  if (llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("fused information matrix is not positive definite");
  }
  Gaussian2 fused;
  fused.mean = p;
  const Eigen::Matrix2d cov = llt.solve(Eigen::Matrix2d::Identity());
  fused.cov = 0.5 * (cov + cov.transpose());
  if (!fused.cov.allFinite()) return absl::InvalidArgumentError("fused estimate is not finite");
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
