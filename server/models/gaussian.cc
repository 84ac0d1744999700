// 2-D Gaussians on the ground plane: chi-square(2) quantile, confidence
// ellipse and covariance validation.
//
// For 2 degrees of freedom the chi-square CDF is F(k^2) = 1 - exp(-k^2 / 2), so
// the quantile is exact: k^2 = -2 ln(1 - p). The ellipse semi-axes are
// k sqrt(lambda_i) along the eigenvectors of the covariance.

#include "server/models/gaussian.h"

#include <algorithm>
#include <cmath>

#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"

namespace tether::models {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Symmetry tolerance: relative to the largest element, plus an absolute floor
// far below any physically meaningful variance (1e-15 m^2 = (32 nm)^2).
constexpr double kSymmetryRelTol = 1e-9;
constexpr double kSymmetryAbsTol = 1e-15;
// Round-off allowance for PSD: eigenvalues down to -kPsdRelTol * |lambda_max|.
constexpr double kPsdRelTol = 1e-12;

}  // namespace

double ChiSquare2Quantile(double probability) {
  // log1p keeps precision for small probabilities; p = 1 gives +inf, p outside
  // [0, 1] gives NaN (callers validate).
  return -2.0 * std::log1p(-probability);
}

Ellipse ConfidenceEllipse(const Eigen::Matrix2d& cov, double probability) {
  const Eigen::Matrix2d sym = 0.5 * (cov + cov.transpose());
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(sym);
  // Eigenvalues come sorted ascending: index 1 is the major axis.
  const Eigen::Vector2d lambda = eig.eigenvalues().cwiseMax(0.0);
  const double k = std::sqrt(ChiSquare2Quantile(probability));
  Ellipse e;
  e.semi_major = k * std::sqrt(lambda(1));
  e.semi_minor = k * std::sqrt(lambda(0));
  if (lambda(1) - lambda(0) <= 1e-12 * lambda(1)) {
    // A circle: every direction is a principal one; report 0 rather than
    // whatever the solver happened to pick.
    e.angle_rad = 0.0;
    return e;
  }
  const Eigen::Vector2d major = eig.eigenvectors().col(1);
  double angle = std::atan2(major.y(), major.x());
  // An axis is a line, not a direction: fold into (-pi/2, pi/2].
  if (angle <= -kPi / 2) angle += kPi;
  if (angle > kPi / 2) angle -= kPi;
  e.angle_rad = angle;
  return e;
}

absl::Status ValidateCovariance(const Eigen::Matrix2d& cov, bool require_pd, const char* what) {
  if (!cov.allFinite()) {
    return absl::InvalidArgumentError(absl::StrCat(what, " is not finite"));
  }
  const double scale = cov.cwiseAbs().maxCoeff();
  const double asym = std::abs(cov(0, 1) - cov(1, 0));
  if (asym > kSymmetryRelTol * scale + kSymmetryAbsTol) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is not symmetric (xy = ", cov(0, 1), ", yx = ", cov(1, 0), ")"));
  }
  // Eigenvalues of the symmetric part in closed form (this runs on every fused
  // input, so no iterative solver): mean +/- hypot(half difference, xy).
  const double mid = 0.5 * (cov(0, 0) + cov(1, 1));
  const double radius = std::hypot(0.5 * (cov(0, 0) - cov(1, 1)), 0.5 * (cov(0, 1) + cov(1, 0)));
  const Eigen::Vector2d lambda(mid - radius, mid + radius);
  if (require_pd) {
    // Strictly positive, and not so small relative to the largest that a
    // Cholesky factorisation would be meaningless.
    if (!(lambda(0) > kPsdRelTol * std::max(lambda(1), 0.0)) || !(lambda(0) > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          what, " is not positive definite (eigenvalues ", lambda(0), ", ", lambda(1), ")"));
    }
  } else if (lambda(0) < -kPsdRelTol * std::abs(lambda(1))) {
    return absl::InvalidArgumentError(absl::StrCat(
        what, " is not positive semi-definite (eigenvalues ", lambda(0), ", ", lambda(1), ")"));
  }
  return absl::OkStatus();
}

}  // namespace tether::models
