// RGB-D camera measurement model (Luchetti et al. 2021, section 4.2,
// eq. 11-23). Derivations: docs/models.md.
//
// Pixel (c, r) -> distorted normalised x_d = ((c - cx) / fx, (r - cy) / fy);
// undistorted x_u solves Distort(x_u) = x_d (OpenCV Brown-Conrady maps
// undistorted -> distorted, so a pixel needs the inverse); then
//   p_C = (x_u z, y_u z, z).
// Jacobian over (c, r, z), by the implicit function theorem on Distort:
//   d x_u / d(c, r) = D(x_u)^-1 diag(1/fx, 1/fy),  D = dDistort/dx_u
//   J_p_crz = [ z dx_u/dc  z dx_u/dr  x_u ]
//             [ z dy_u/dc  z dy_u/dr  y_u ]
//             [ 0          0          1   ]
// cov_C = J_p_crz blkdiag(C_pixel, sigma_z^2) J_p_crz^T       (eq. 20-21)
// sigma_z = z^2 sigma_d / (b fx)                                (eq. 13)

#include "server/models/camera.h"

#include <algorithm>
#include <cmath>

#include "Eigen/LU"
#include "absl/strings/str_cat.h"

namespace tether::models {
namespace {

// Newton on Distort(x) = x_d: the residual tolerance is in normalised units
// (1e-13 * fx ~ 5e-11 px), far below pixel noise.
constexpr int kUndistortMaxIterations = 30;
constexpr double kUndistortTol = 1e-13;

// The Jacobian of Distort must stay invertible (and orientation-preserving);
// beyond the fold of the radial polynomial the model is not a lens any more.
constexpr double kMinDistortDet = 1e-9;

// True when xy_u lies on the lens's valid branch: the radial map
// r -> r (1 + k1 r^2 + k2 r^4 + k3 r^6) increases all the way from the centre
// to |xy_u| (checked at four radii; realistic lenses have at most one fold)
// and the full Jacobian is orientation-preserving there. Rejects, e.g., the
// point-reflected solution that a strongly barrel-distorted model admits
// beyond its fold.
bool OnValidBranch(const Distortion& d, const Eigen::Vector2d& xy_u) {
  const double r2 = xy_u.squaredNorm();
  for (int i = 1; i <= 4; ++i) {
    const double rho2 = r2 * (i * i) / 16.0;
    const double slope = 1.0 + rho2 * (3.0 * d.k1 + rho2 * (5.0 * d.k2 + rho2 * 7.0 * d.k3));
    if (!(slope > 0.0)) return false;
  }
  return DistortJacobian(d, xy_u).determinant() > kMinDistortDet;
}

absl::Status CheckIntrinsics(const Intrinsics& k) {
  if (!(std::isfinite(k.fx) && k.fx > 0.0 && std::isfinite(k.fy) && k.fy > 0.0) ||
      !std::isfinite(k.cx) || !std::isfinite(k.cy)) {
    return absl::InvalidArgumentError(
        absl::StrCat("intrinsics need finite positive fx, fy (got ", k.fx, ", ", k.fy, ")"));
  }
  return absl::OkStatus();
}

// Solves the 2x2 system A x = b; false when A is (numerically) singular.
bool Solve2(const Eigen::Matrix2d& A, const Eigen::Vector2d& b, Eigen::Vector2d* x) {
  const double det = A.determinant();
  if (!(std::abs(det) > 1e-14 * A.squaredNorm())) return false;
  *x = A.partialPivLu().solve(b);
  return x->allFinite();
}

// J_p_crz at an already undistorted point (shared by CameraJacobian and
// BackProject so the Newton solve runs once per measurement).
absl::StatusOr<Eigen::Matrix3d> JacobianAtUndistorted(const Intrinsics& k,
                                                      const Eigen::Vector2d& xy_u, double depth_m) {
  // Implicit function theorem on Distort(x_u) = x_d(c, r):
  //   D dx_u = dx_d = diag(1/fx, 1/fy) d(c, r).
  const Eigen::Matrix2d D = DistortJacobian(k.distortion, xy_u);
  Eigen::Vector2d col_c;
  Eigen::Vector2d col_r;
  if (!Solve2(D, Eigen::Vector2d(1.0 / k.fx, 0.0), &col_c) ||
      !Solve2(D, Eigen::Vector2d(0.0, 1.0 / k.fy), &col_r)) {
    return absl::OutOfRangeError("distortion Jacobian is singular at this pixel");
  }
  Eigen::Matrix3d J_p_crz = Eigen::Matrix3d::Zero();
  J_p_crz.block<2, 1>(0, 0) = depth_m * col_c;
  J_p_crz.block<2, 1>(0, 1) = depth_m * col_r;
  J_p_crz.block<2, 1>(0, 2) = xy_u;
  J_p_crz(2, 2) = 1.0;
  return J_p_crz;
}

}  // namespace

Intrinsics Intrinsics::FromFov(int width, int height, double hfov_rad, double vfov_rad) {
  Intrinsics k;
  k.width = width;
  k.height = height;
  k.fx = 0.5 * width / std::tan(0.5 * hfov_rad);   // eq. 14
  k.fy = 0.5 * height / std::tan(0.5 * vfov_rad);  // eq. 15
  k.cx = 0.5 * width;
  k.cy = 0.5 * height;
  return k;
}

CameraConfig CameraConfig::PaperDefault() {
  constexpr double kDegToRad = 3.14159265358979323846 / 180.0;
  CameraConfig config;
  config.intrinsics = Intrinsics::FromFov(848, 480, 87.0 * kDegToRad, 58.0 * kDegToRad);
  config.baseline_m = 0.095;
  config.sigma_disparity_px = 0.4;
  config.sigma_col_px = 3.0;
  config.sigma_row_px = 3.0;
  config.min_depth_m = 0.3;
  config.max_depth_m = 10.0;
  config.X_RC = DefaultCameraPose();
  return config;
}

Eigen::Isometry3d CameraConfig::DefaultCameraPose() {
  // Columns are the camera axes expressed in R: x_C = -y_R, y_C = -z_R, z_C = +x_R.
  Eigen::Matrix3d R_RC;
  R_RC << 0.0, 0.0, 1.0,  //
      -1.0, 0.0, 0.0,     //
      0.0, -1.0, 0.0;
  Eigen::Isometry3d X_RC = Eigen::Isometry3d::Identity();
  X_RC.linear() = R_RC;
  return X_RC;
}

Eigen::Vector2d Distort(const Distortion& d, const Eigen::Vector2d& xy_u) {
  const double x = xy_u.x();
  const double y = xy_u.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  return {x * radial + 2.0 * d.p1 * x * y + d.p2 * (r2 + 2.0 * x * x),
          y * radial + d.p1 * (r2 + 2.0 * y * y) + 2.0 * d.p2 * x * y};
}

Eigen::Matrix2d DistortJacobian(const Distortion& d, const Eigen::Vector2d& xy_u) {
  const double x = xy_u.x();
  const double y = xy_u.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (d.k1 + r2 * (d.k2 + r2 * d.k3));
  const double dradial_dr2 = d.k1 + r2 * (2.0 * d.k2 + 3.0 * r2 * d.k3);
  // d r2 / dx = 2x, d r2 / dy = 2y.
  Eigen::Matrix2d J_d_u;
  J_d_u(0, 0) = radial + 2.0 * x * x * dradial_dr2 + 2.0 * d.p1 * y + 6.0 * d.p2 * x;
  J_d_u(0, 1) = 2.0 * x * y * dradial_dr2 + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
  J_d_u(1, 0) = 2.0 * x * y * dradial_dr2 + 2.0 * d.p1 * x + 2.0 * d.p2 * y;
  J_d_u(1, 1) = radial + 2.0 * y * y * dradial_dr2 + 6.0 * d.p1 * y + 2.0 * d.p2 * x;
  return J_d_u;
}

absl::StatusOr<Eigen::Vector2d> Undistort(const Distortion& d, const Eigen::Vector2d& xy_d) {
  if (!xy_d.allFinite()) return absl::InvalidArgumentError("distorted point is not finite");
  if (d.IsZero()) return xy_d;
  Eigen::Vector2d xy_u = xy_d;  // distortion is small near the centre: a good start
  Eigen::Vector2d residual = Distort(d, xy_u) - xy_d;
  for (int iter = 0; iter < kUndistortMaxIterations; ++iter) {
    if (residual.norm() <= kUndistortTol * (1.0 + xy_d.norm())) {
      if (!OnValidBranch(d, xy_u)) break;  // a solution beyond the fold
      return xy_u;
    }
    Eigen::Vector2d step;
    if (!Solve2(DistortJacobian(d, xy_u), residual, &step)) break;
    // Halve the step while it does not reduce the residual (keeps Newton
    // from jumping across the fold of a strongly distorting model).
    double scale = 1.0;
    Eigen::Vector2d candidate = xy_u - step;
    Eigen::Vector2d candidate_residual = Distort(d, candidate) - xy_d;
    while (!(candidate_residual.norm() < residual.norm()) && scale > 1e-6) {
      scale *= 0.5;
      candidate = xy_u - scale * step;
      candidate_residual = Distort(d, candidate) - xy_d;
    }
    if (!(candidate_residual.norm() < residual.norm())) {
      // No progress possible: either converged to round-off or stuck.
      if (residual.norm() <= 1e3 * kUndistortTol * (1.0 + xy_d.norm()) && OnValidBranch(d, xy_u)) {
        return xy_u;
      }
      break;
    }
    xy_u = candidate;
    residual = candidate_residual;
  }
  return absl::OutOfRangeError(
      absl::StrCat("undistortion did not converge at normalised (", xy_d.x(), ", ", xy_d.y(), ")"));
}

Eigen::Vector2d PixelToNormalized(const Intrinsics& k, const Eigen::Vector2d& pixel) {
  return {(pixel.x() - k.cx) / k.fx, (pixel.y() - k.cy) / k.fy};
}

Eigen::Vector2d NormalizedToPixel(const Intrinsics& k, const Eigen::Vector2d& xy_d) {
  return {k.fx * xy_d.x() + k.cx, k.fy * xy_d.y() + k.cy};
}

absl::StatusOr<Eigen::Vector2d> ProjectToPixel(const Intrinsics& k, const Eigen::Vector3d& p_C) {
  if (!p_C.allFinite()) return absl::InvalidArgumentError("point is not finite");
  if (!(p_C.z() > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("point is not in front of the camera (z = ", p_C.z(), " m)"));
  }
  const Eigen::Vector2d xy_u = p_C.head<2>() / p_C.z();
  return NormalizedToPixel(k, Distort(k.distortion, xy_u));
}

double DepthSigma(const CameraConfig& config, double depth_m) {
  return depth_m * depth_m * config.sigma_disparity_px / (config.baseline_m * config.intrinsics.fx);
}

Eigen::Matrix2d ConfiguredPixelCovariance(const CameraConfig& config) {
  return Eigen::Vector2d(config.sigma_col_px * config.sigma_col_px,
                         config.sigma_row_px * config.sigma_row_px)
      .asDiagonal();
}

absl::StatusOr<Eigen::Matrix3d> CameraJacobian(const Intrinsics& k, const Eigen::Vector2d& pixel,
                                               double depth_m) {
  if (!pixel.allFinite() || !std::isfinite(depth_m)) {
    return absl::InvalidArgumentError("pixel or depth is not finite");
  }
  if (absl::Status s = CheckIntrinsics(k); !s.ok()) return s;
  const absl::StatusOr<Eigen::Vector2d> xy_u = Undistort(k.distortion, PixelToNormalized(k, pixel));
  if (!xy_u.ok()) return xy_u.status();
  return JacobianAtUndistorted(k, *xy_u, depth_m);
}

absl::StatusOr<CameraPoint> BackProject(const CameraConfig& config, const PixelMeasurement& m) {
  if (!m.pixel.allFinite() || !std::isfinite(m.depth_m)) {
    return absl::InvalidArgumentError("pixel or depth is not finite");
  }
  if (m.depth_m < config.min_depth_m || m.depth_m > config.max_depth_m) {
    return absl::OutOfRangeError(absl::StrCat("depth ", m.depth_m, " m outside [",
                                              config.min_depth_m, ", ", config.max_depth_m, "] m"));
  }
  if (absl::Status s = ValidateCovariance(m.pixel_cov, /*require_pd=*/false, "pixel covariance");
      !s.ok()) {
    return s;
  }
  const Intrinsics& k = config.intrinsics;
  if (absl::Status s = CheckIntrinsics(k); !s.ok()) return s;
  if (!(std::isfinite(config.baseline_m) && config.baseline_m > 0.0) ||
      !(std::isfinite(config.sigma_disparity_px) && config.sigma_disparity_px >= 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("stereo model needs baseline_m > 0 and sigma_disparity_px >= 0 (got ",
                     config.baseline_m, ", ", config.sigma_disparity_px, ")"));
  }
  const absl::StatusOr<Eigen::Vector2d> xy_u =
      Undistort(k.distortion, PixelToNormalized(k, m.pixel));
  if (!xy_u.ok()) return xy_u.status();
  const absl::StatusOr<Eigen::Matrix3d> J_p_crz = JacobianAtUndistorted(k, *xy_u, m.depth_m);
  if (!J_p_crz.ok()) return J_p_crz.status();

  const double sigma_z = DepthSigma(config, m.depth_m);
  Eigen::Matrix3d C_crz = Eigen::Matrix3d::Zero();
  C_crz.topLeftCorner<2, 2>() = 0.5 * (m.pixel_cov + m.pixel_cov.transpose());
  C_crz(2, 2) = sigma_z * sigma_z;

  CameraPoint out;
  out.p_C << xy_u->x() * m.depth_m, xy_u->y() * m.depth_m, m.depth_m;
  const Eigen::Matrix3d cov_C = *J_p_crz * C_crz * J_p_crz->transpose();
  out.cov_C = 0.5 * (cov_C + cov_C.transpose());
  const Eigen::Matrix3d& R_RC = config.X_RC.linear();
  const Eigen::Matrix3d cov_R = R_RC * out.cov_C * R_RC.transpose();
  out.ground_R.mean = (config.X_RC * out.p_C).head<2>();
  out.ground_R.cov = 0.5 * (cov_R.topLeftCorner<2, 2>() + cov_R.topLeftCorner<2, 2>().transpose());
  return out;
}

// How far a keypoint can be from the body's median and still be the same
// body (half a shoulder width plus an arm).
constexpr double kBodyExtentM = 0.5;

absl::StatusOr<PersonFix> PersonFromKeypoints(const CameraConfig& config,
                                              const std::vector<PixelMeasurement>& keypoints,
                                              int min_keypoints, bool partial_view) {
  if (min_keypoints < 1) {
    return absl::InvalidArgumentError(
        absl::StrCat("min_keypoints must be at least 1, got ", min_keypoints));
  }
  const double rho_px = config.keypoint_pixel_correlation;
  const double rho_z = config.keypoint_depth_correlation;
  if (!(rho_px >= 0.0 && rho_px <= 1.0 && rho_z >= 0.0 && rho_z <= 1.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat("keypoint correlations must be in [0, 1], got pixel ", rho_px, ", depth ",
                     rho_z));
  }
  // The common and the independent part of each keypoint's error, each
  // propagated through that keypoint's own Jacobian (BackProject with scaled
  // sigmas: the map from (c, r, z) to the floor is linear in C_sigma).
  CameraConfig common_config = config;
  common_config.sigma_disparity_px = config.sigma_disparity_px * std::sqrt(rho_z);
  CameraConfig independent_config = config;
  independent_config.sigma_disparity_px = config.sigma_disparity_px * std::sqrt(1.0 - rho_z);
  struct Part {
    Eigen::Vector2d p;
    Eigen::Matrix2d common_cov;
    Eigen::Matrix2d independent_cov;
  };
  std::vector<Part> parts;
  parts.reserve(keypoints.size());
  PersonFix fix;
  absl::Status last_rejection;
  for (const PixelMeasurement& kp : keypoints) {
    // Zero, NaN or out-of-range depth (and any other unusable keypoint) is
    // rejected by BackProject; a body usually has enough keypoints left.
    PixelMeasurement part = kp;
    part.pixel_cov = kp.pixel_cov * rho_px;
    absl::StatusOr<CameraPoint> point = BackProject(common_config, part);
    if (!point.ok()) {
      ++fix.keypoints_rejected;
      last_rejection = point.status();
      continue;
    }
    part.pixel_cov = kp.pixel_cov * (1.0 - rho_px);
    absl::StatusOr<CameraPoint> independent = BackProject(independent_config, part);
    if (!independent.ok()) {
      ++fix.keypoints_rejected;
      last_rejection = independent.status();
      continue;
    }
    parts.push_back({point->ground_R.mean, point->ground_R.cov, independent->ground_R.cov});
  }
  auto too_few = [&](int used) {
    return absl::FailedPreconditionError(absl::StrCat(
        "person needs ", min_keypoints, " valid keypoints, got ", used, " (",
        fix.keypoints_rejected, " rejected",
        last_rejection.ok() ? "" : absl::StrCat(", last: ", last_rejection.message()), ")"));
  };
  if (static_cast<int>(parts.size()) < min_keypoints) return too_few(static_cast<int>(parts.size()));

  // Per-axis median (the paper's), robust to a wrong depth such as a foot
  // "seen through" to the wall ...
  auto median = [](std::vector<double> v) {
    const size_t mid = v.size() / 2;
    std::nth_element(v.begin(), v.begin() + mid, v.end());
    if (v.size() % 2 == 1) return v[mid];
    const double upper = v[mid];
    const double lower = *std::max_element(v.begin(), v.begin() + mid);
    return 0.5 * (lower + upper);
  };
  std::vector<double> xs, ys;
  for (const Part& part : parts) {
    xs.push_back(part.p.x());
    ys.push_back(part.p.y());
  }
  const Eigen::Vector2d med(median(xs), median(ys));
  // ... then the mean of the keypoints that agree with it: within the body's
  // extent plus three sigma of their own noise. Unlike the median of points
  // spread over a body, the mean averages the independent errors.
  Eigen::Vector2d sum = Eigen::Vector2d::Zero();
  Eigen::Matrix2d common_sum = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d independent_sum = Eigen::Matrix2d::Zero();
  int used = 0;
  for (const Part& part : parts) {
    const double sigma = std::sqrt((part.common_cov + part.independent_cov).trace());
    if ((part.p - med).norm() > kBodyExtentM + 3.0 * sigma) {
      ++fix.keypoints_rejected;
      last_rejection = absl::OutOfRangeError(
          absl::StrCat("keypoint ", (part.p - med).norm(), " m from the body's median"));
      continue;
    }
    sum += part.p;
    common_sum += part.common_cov;
    independent_sum += part.independent_cov;
    ++used;
  }
  if (used < min_keypoints) return too_few(used);
  const double n = static_cast<double>(used);
  fix.ground_R.mean = sum / n;
  // The common error moves every keypoint, and so the mean, as much as any
  // one of them: its (average) covariance stays whole. The independent
  // errors average as 1/n.
  fix.ground_R.cov = common_sum / n + independent_sum / (n * n);
  // The median of the visible keypoints is a proxy for the body's centre (the
  // point the tag and the tracker follow): the body's extent (shoulders
  // +/- 0.2 m, the face 0.1 m forward, whichever parts are in view) adds an
  // isotropic error on the floor.
  {
    const double radial = config.person_sigma_m;
    const double body = config.person_sigma_tangential_m.value_or(radial);
    const double one_sided = partial_view ? config.partial_view_sigma_m : 0.0;
    const double tangential = std::sqrt(body * body + one_sided * one_sided);
    const Eigen::Matrix2d across = AcrossLineOfSight(config, fix.ground_R.mean);
    fix.ground_R.cov += radial * radial * (Eigen::Matrix2d::Identity() - across) +
                        tangential * tangential * across;
  }
  fix.keypoints_used = used;
  return fix;
}

Eigen::Matrix2d AcrossLineOfSight(const CameraConfig& config, const Eigen::Vector2d& p_R) {
  Eigen::Vector2d u = p_R - config.X_RC.translation().head<2>();
  u = u.norm() > 1e-9 ? Eigen::Vector2d(u.normalized()) : Eigen::Vector2d::UnitX();
  return Eigen::Matrix2d::Identity() - u * u.transpose();
}

bool InFieldOfView(const CameraConfig& config, const Eigen::Vector3d& p_R) {
  if (!p_R.allFinite()) return false;
  const Eigen::Vector3d p_C = config.X_RC.inverse() * p_R;
  if (p_C.z() < config.min_depth_m || p_C.z() > config.max_depth_m) return false;
  const Intrinsics& k = config.intrinsics;
  const Eigen::Vector2d xy_u = p_C.head<2>() / p_C.z();
  // Past the fold of the radial polynomial a point would wrap back into the
  // image: such points are outside the lens's field of view.
  if (!k.distortion.IsZero() && !OnValidBranch(k.distortion, xy_u)) return false;
  const Eigen::Vector2d pixel = NormalizedToPixel(k, Distort(k.distortion, xy_u));
  return pixel.x() >= 0.0 && pixel.x() <= k.width && pixel.y() >= 0.0 && pixel.y() <= k.height;
}

}  // namespace tether::models
