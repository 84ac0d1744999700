#pragma once
// RGB-D camera measurement model (Luchetti et al. 2021, section 4.2, eq. 11-23).
//
// Frames: C is the camera optical frame (x right, y down, z forward = depth);
// R is the robot frame (x forward, y left, z up). The camera's pose in R,
// X_RC, is configuration (default: optical centre at the origin of R, optical
// axis along +x_R).
//
// Pixel (c, r) and depth z (distance along the optical axis, as stereo depth
// maps give it) map to p_C = (x_u z, y_u z, z), with (x_u, y_u) the
// undistorted normalised coordinates of the pixel (Brown-Conrady, solved
// iteratively). Covariance: C = J C_sigma J^T over (c, r, z), C_sigma =
// diag(sigma_c^2, sigma_r^2, sigma_z^2) (eq. 20-21), sigma_z = z^2 sigma_d / (b f_c)
// (eq. 13). The analytic J is derived in docs/models.md (the paper's eq. 16, 17
// and 22 have typos). At the image centre without distortion C reduces to
// diag(z^2 sigma_c^2 / f_c^2, sigma_z^2) (eq. 23).
//
// Pure functions: thread-compatible, no I/O, no clock.

#include <optional>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "server/models/gaussian.h"

namespace tether::models {

// Brown-Conrady distortion coefficients (OpenCV order k1, k2, p1, p2, k3).
struct Distortion {
  double k1 = 0.0, k2 = 0.0, k3 = 0.0;  // radial
  double p1 = 0.0, p2 = 0.0;            // tangential
  bool IsZero() const { return k1 == 0 && k2 == 0 && k3 == 0 && p1 == 0 && p2 == 0; }
};

struct Intrinsics {
  int width = 848;   // C [px]
  int height = 480;  // R [px]
  double fx = 0.0, fy = 0.0;  // focal lengths f_c, f_r [px]
  double cx = 0.0, cy = 0.0;  // principal point [px]
  Distortion distortion;
  // Eq. 14-15: f_c = 0.5 C / tan(HFOV/2), f_r = 0.5 R / tan(VFOV/2), principal
  // point at the image centre (C/2, R/2).
  static Intrinsics FromFov(int width, int height, double hfov_rad, double vfov_rad);
};

struct CameraConfig {
  Intrinsics intrinsics;
  double baseline_m = 0.095;       // stereo baseline b
  double sigma_disparity_px = 0.4; // sigma_d (the paper's calibrated value)
  double sigma_col_px = 3.0;       // sigma_c
  double sigma_row_px = 3.0;       // sigma_r
  // Standard deviation of the keypoint median as an estimate of the body's
  // centre on the floor (body extent, partial views); added isotropically to
  // a person fix's covariance. 0 = keypoint measurement noise only.
  double person_sigma_m = 0.03;
  // person_sigma_m is along the line of sight (radial): what puts a body's
  // keypoints before or behind its centre (the face and hands forward of the
  // torso, the visible surface nearer than the middle). Across it
  // (tangential) the left and right keypoints bracket the centre, so the
  // error is smaller (docs/decisions/0004, 2026-12-21). Unset = isotropic.
  // The default is what one frame's full view of a person is off across the
  // ray in the simulator (e^2/P about 1 for the camera alone, decisions/0020);
  // the tracker adds the part that persists between frames.
  std::optional<double> person_sigma_tangential_m = 0.015;
  // A person seen from one side only (a limb with its left or right keypoint
  // missing: hidden behind someone or something, or cut off by the image's
  // edge) has the visible keypoints' mean off the body's centre across the
  // line of sight by up to half a body width. PersonFromKeypoints adds this
  // tangential sigma when told the view is partial (decisions/0004,
  // 2026-12-21: in the simulator such fixes are 0.09-0.12 m off across the
  // ray against 0.02-0.04 m for full views). 0 = not modelled.
  double partial_view_sigma_m = 0.1;
  // Correlation of the keypoint errors within one person in one frame, in
  // [0, 1]: the share of each keypoint's pixel (sigma_c, sigma_r) and depth
  // (sigma_z) variance that is common to all the person's keypoints. Stereo
  // matching errors over one body are strongly correlated (the same
  // disparity bias over a patch), detector errors less so. A person fix's
  // covariance keeps the common part whole and shrinks the rest with the
  // number of keypoints; the simulator draws its noise the same way.
  double keypoint_pixel_correlation = 0.5;
  double keypoint_depth_correlation = 0.8;
  double min_depth_m = 0.3;        // valid depth range
  double max_depth_m = 10.0;
  // Pose of C in R: p_R = X_RC * p_C.
  Eigen::Isometry3d X_RC = DefaultCameraPose();
  // The D455 at 848x480, HFOV 87 deg, VFOV 58 deg, the paper's sigmas.
  static CameraConfig PaperDefault();
  // Optical centre at the origin of R, optical axis along +x_R, image x along -y_R.
  static Eigen::Isometry3d DefaultCameraPose();
};

// Forward distortion: undistorted normalised (x, y) -> distorted normalised.
Eigen::Vector2d Distort(const Distortion& d, const Eigen::Vector2d& xy_u);
// Jacobian of Distort with respect to (x, y).
Eigen::Matrix2d DistortJacobian(const Distortion& d, const Eigen::Vector2d& xy_u);
// Inverse of Distort by Newton iteration; error if it does not converge or the
// solution lies beyond the fold of the radial polynomial (not a lens any more).
absl::StatusOr<Eigen::Vector2d> Undistort(const Distortion& d, const Eigen::Vector2d& xy_d);

// Pixel (c, r) to distorted normalised coordinates and back.
Eigen::Vector2d PixelToNormalized(const Intrinsics& k, const Eigen::Vector2d& pixel);
Eigen::Vector2d NormalizedToPixel(const Intrinsics& k, const Eigen::Vector2d& xy_d);

// Projects a point in C to a pixel (with distortion); error if z <= 0.
absl::StatusOr<Eigen::Vector2d> ProjectToPixel(const Intrinsics& k, const Eigen::Vector3d& p_C);

// sigma_z = z^2 sigma_d / (b f_c) (eq. 13).
double DepthSigma(const CameraConfig& config, double depth_m);

// diag(sigma_c^2, sigma_r^2) from the configuration (eq. 21): what a producer
// of PixelMeasurement should use when it has no per-keypoint pixel covariance.
// BackProject itself uses the measurement's pixel_cov.
Eigen::Matrix2d ConfiguredPixelCovariance(const CameraConfig& config);

// One image measurement: pixel, depth and the pixel covariance (2x2 over (c, r),
// [px^2]); depth sigma comes from the stereo model.
struct PixelMeasurement {
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();  // (c, r) [px]
  double depth_m = 0.0;
  Eigen::Matrix2d pixel_cov = Eigen::Matrix2d::Identity() * 9.0;  // [px^2]
};

// 3-D point in C with its covariance, and its ground-plane projection in R.
struct CameraPoint {
  Eigen::Vector3d p_C = Eigen::Vector3d::Zero();
  Eigen::Matrix3d cov_C = Eigen::Matrix3d::Zero();
  Gaussian2 ground_R;  // (x, y) in R and its 2x2 covariance
};

// Jacobian of p_C with respect to (c, r, z) at a pixel and depth.
absl::StatusOr<Eigen::Matrix3d> CameraJacobian(const Intrinsics& k, const Eigen::Vector2d& pixel,
                                               double depth_m);

// Back-projects one measurement. Errors: non-finite input, depth outside
// [min_depth_m, max_depth_m], non-PSD pixel covariance, undistortion failure.
absl::StatusOr<CameraPoint> BackProject(const CameraConfig& config, const PixelMeasurement& m);

// Person position from skeleton keypoints: keypoints with invalid depth (0,
// NaN, outside the configured range) or that BackProject rejects for any other
// reason are ignored; of the rest, those within the body's extent (0.5 m plus
// three sigma) of the per-axis median are averaged (the median rejects outlier
// depths, the mean averages independent noise). Covariance: the mean of the
// keypoints' common-error covariances plus the sum of their independent-error
// covariances over n^2 (CameraConfig::keypoint_*_correlation). Rejected
// keypoints are counted. FAILED_PRECONDITION when fewer than `min_keypoints`
// (>= 1) remain. `partial_view` (the caller knows the keypoints' body parts:
// tether::IsPartialView) adds CameraConfig::partial_view_sigma_m across the
// line of sight.
struct PersonFix {
  Gaussian2 ground_R;
  int keypoints_used = 0;
  int keypoints_rejected = 0;
};
absl::StatusOr<PersonFix> PersonFromKeypoints(const CameraConfig& config,
                                              const std::vector<PixelMeasurement>& keypoints,
                                              int min_keypoints = 3, bool partial_view = false);

// Whether a point in R lies inside the field of view and depth range (used by
// the simulator and by the tracker to know when the camera should see someone).
bool InFieldOfView(const CameraConfig& config, const Eigen::Vector3d& p_R);

// The projector across the line of sight from the camera to the floor point
// p_R, I - u u^T with u the unit direction on the floor (along +x of R when
// p_R is under the camera): the tangential part of a fix's covariance.
Eigen::Matrix2d AcrossLineOfSight(const CameraConfig& config, const Eigen::Vector2d& p_R);

}  // namespace tether::models
