#include "server/models/camera.h"

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/models/test_util.h"

namespace tether::models {
namespace {

using testing::CovarianceAgrees;
using ::testing::HasSubstr;
using testing::IsSymmetricPsd;
using testing::kSeed;
using testing::NumericJacobian;
using testing::SampleCovariance;

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

// Coefficients of the order a D455 colour sensor reports (OpenCV order).
Distortion D455Like() {
  Distortion d;
  d.k1 = -0.0553;
  d.k2 = 0.0654;
  d.p1 = -0.00072;
  d.p2 = 0.00061;
  d.k3 = -0.0207;
  return d;
}

// A strongly distorting lens, to exercise the Jacobians away from identity.
Distortion Strong() {
  Distortion d;
  d.k1 = -0.28;
  d.k2 = 0.09;
  d.p1 = 0.004;
  d.p2 = -0.003;
  d.k3 = -0.01;
  return d;
}

CameraConfig DistortedConfig() {
  CameraConfig config = CameraConfig::PaperDefault();
  config.intrinsics.distortion = D455Like();
  return config;
}

// Exact back-projection of (c, r, z) to p_C, independent of the Jacobian code.
Eigen::Vector3d BackProjectExact(const Intrinsics& k, const Eigen::Vector3d& crz) {
  const auto xy_u = Undistort(k.distortion, PixelToNormalized(k, crz.head<2>()));
  EXPECT_TRUE(xy_u.ok()) << xy_u.status();
  return {xy_u->x() * crz.z(), xy_u->y() * crz.z(), crz.z()};
}

// ---------------------------------------------------------------- intrinsics

TEST(IntrinsicsTest, FromFovMatchesEq14And15) {
  const Intrinsics k = Intrinsics::FromFov(848, 480, 87.0 * kDeg, 58.0 * kDeg);
  EXPECT_EQ(k.width, 848);
  EXPECT_EQ(k.height, 480);
  EXPECT_NEAR(k.fx, 424.0 / std::tan(43.5 * kDeg), 1e-12);
  EXPECT_NEAR(k.fy, 240.0 / std::tan(29.0 * kDeg), 1e-12);
  EXPECT_NEAR(k.fx, 446.80, 0.01);
  EXPECT_NEAR(k.fy, 432.97, 0.01);
  EXPECT_EQ(k.cx, 424.0);
  EXPECT_EQ(k.cy, 240.0);
  EXPECT_TRUE(k.distortion.IsZero());
}

TEST(CameraConfigTest, PaperDefault) {
  const CameraConfig config = CameraConfig::PaperDefault();
  EXPECT_NEAR(config.intrinsics.fx, 424.0 / std::tan(43.5 * kDeg), 1e-12);
  EXPECT_EQ(config.baseline_m, 0.095);
  EXPECT_EQ(config.sigma_disparity_px, 0.4);
  EXPECT_EQ(config.sigma_col_px, 3.0);
  EXPECT_EQ(config.sigma_row_px, 3.0);
  EXPECT_EQ(config.min_depth_m, 0.3);
  EXPECT_EQ(config.max_depth_m, 10.0);
  EXPECT_TRUE(config.X_RC.isApprox(CameraConfig::DefaultCameraPose()));
  // Eq. 13 at 4 m: 16 * 0.4 / (0.095 * 446.80) = 0.1508 m.
  EXPECT_NEAR(DepthSigma(config, 4.0), 16.0 * 0.4 / (0.095 * config.intrinsics.fx), 1e-15);
  EXPECT_NEAR(DepthSigma(config, 4.0), 0.1508, 1e-4);
  EXPECT_EQ(ConfiguredPixelCovariance(config),
            Eigen::Matrix2d(Eigen::Vector2d(9.0, 9.0).asDiagonal()));
}

TEST(CameraConfigTest, DefaultPoseMapsOpticalAxesToRobotAxes) {
  const Eigen::Isometry3d X_RC = CameraConfig::DefaultCameraPose();
  EXPECT_TRUE((X_RC * Eigen::Vector3d::UnitX()).isApprox(-Eigen::Vector3d::UnitY()));
  EXPECT_TRUE((X_RC * Eigen::Vector3d::UnitY()).isApprox(-Eigen::Vector3d::UnitZ()));
  EXPECT_TRUE((X_RC * Eigen::Vector3d::UnitZ()).isApprox(Eigen::Vector3d::UnitX()));
  EXPECT_NEAR(X_RC.linear().determinant(), 1.0, 1e-15);
  EXPECT_EQ(X_RC.translation(), Eigen::Vector3d::Zero());
}

// ---------------------------------------------------------------- distortion

TEST(DistortionTest, MatchesOpenCvFormula) {
  const Distortion d = D455Like();
  const double x = 0.31, y = -0.22, r2 = x * x + y * y;
  const double radial = 1 + d.k1 * r2 + d.k2 * r2 * r2 + d.k3 * r2 * r2 * r2;
  const Eigen::Vector2d expected(x * radial + 2 * d.p1 * x * y + d.p2 * (r2 + 2 * x * x),
                                 y * radial + d.p1 * (r2 + 2 * y * y) + 2 * d.p2 * x * y);
  EXPECT_NEAR((Distort(d, {x, y}) - expected).norm(), 0.0, 1e-16);
  EXPECT_EQ(Distort(Distortion{}, {x, y}), Eigen::Vector2d(x, y));
}

TEST(DistortionTest, UndistortRoundTripsOverTheImage) {
  for (const Distortion& d : {D455Like(), Strong()}) {
    Intrinsics k = Intrinsics::FromFov(848, 480, 87.0 * kDeg, 58.0 * kDeg);
    k.distortion = d;
    for (double c = 0.0; c <= 848.0; c += 53.0) {
      for (double r = 0.0; r <= 480.0; r += 40.0) {
        const Eigen::Vector2d xy_d = PixelToNormalized(k, {c, r});
        const auto xy_u = Undistort(d, xy_d);
        ASSERT_TRUE(xy_u.ok()) << xy_u.status() << " at " << c << ", " << r;
        EXPECT_LT((Distort(d, *xy_u) - xy_d).norm(), 1e-12);
        // And the other way round.
        const auto back = Undistort(d, Distort(d, *xy_u));
        ASSERT_TRUE(back.ok());
        EXPECT_LT((*back - *xy_u).norm(), 1e-11);
        // Pixel <-> normalised are inverses.
        EXPECT_LT((NormalizedToPixel(k, xy_d) - Eigen::Vector2d(c, r)).norm(), 1e-10);
      }
    }
  }
}

TEST(DistortionTest, UndistortFailsWhereTheModelFolds) {
  Distortion barrel;
  barrel.k1 = -0.5;  // r_d = r (1 - r^2/2) peaks at r_d = 0.544
  auto beyond = Undistort(barrel, {0.7, 0.0});
  ASSERT_FALSE(beyond.ok());
  EXPECT_THAT(beyond.status().message(), HasSubstr("did not converge"));
  EXPECT_TRUE(Undistort(barrel, {0.4, 0.1}).ok());
  EXPECT_FALSE(Undistort(barrel, {std::numeric_limits<double>::quiet_NaN(), 0.0}).ok());
}

TEST(DistortionTest, JacobianMatchesCentralFiniteDifferences) {
  std::mt19937_64 rng(kSeed);
  std::uniform_real_distribution<double> u(-0.9, 0.9);
  for (const Distortion& d : {D455Like(), Strong()}) {
    for (int i = 0; i < 200; ++i) {
      const Eigen::Vector2d x(u(rng), 0.6 * u(rng));
      const auto f = [&d](const Eigen::Vector2d& p) { return Distort(d, p); };
      const Eigen::Matrix2d numeric = NumericJacobian<2, 2>(f, x, 1e-6);
      EXPECT_LT((DistortJacobian(d, x) - numeric).cwiseAbs().maxCoeff(), 1e-8) << x.transpose();
    }
  }
}

// ---------------------------------------------------------------- Jacobian

TEST(CameraJacobianTest, MatchesCentralFiniteDifferences) {
  std::mt19937_64 rng(kSeed + 1);
  std::uniform_real_distribution<double> col(0.0, 848.0), row(0.0, 480.0), depth(0.5, 9.0);
  for (const Distortion& d : {Distortion{}, D455Like(), Strong()}) {
    Intrinsics k = Intrinsics::FromFov(848, 480, 87.0 * kDeg, 58.0 * kDeg);
    k.distortion = d;
    for (int i = 0; i < 100; ++i) {
      const Eigen::Vector3d crz(col(rng), row(rng), depth(rng));
      const auto f = [&k](const Eigen::Vector3d& x) { return BackProjectExact(k, x); };
      const Eigen::Matrix3d numeric = NumericJacobian<3, 3>(f, crz, 1e-4);
      const auto analytic = CameraJacobian(k, crz.head<2>(), crz.z());
      ASSERT_TRUE(analytic.ok()) << analytic.status();
      EXPECT_LT((*analytic - numeric).cwiseAbs().maxCoeff(), 1e-8) << crz.transpose() << "\n"
                                                                   << *analytic << "\n"
                                                                   << numeric;
    }
  }
}

TEST(CameraJacobianTest, WithoutDistortionIsThePinhole) {
  const Intrinsics k = Intrinsics::FromFov(848, 480, 87.0 * kDeg, 58.0 * kDeg);
  const double c = 700.0, r = 100.0, z = 3.0;
  const auto J = CameraJacobian(k, {c, r}, z);
  ASSERT_TRUE(J.ok());
  Eigen::Matrix3d expected;
  expected << z / k.fx, 0, (c - k.cx) / k.fx,  //
      0, z / k.fy, (r - k.cy) / k.fy,          //
      0, 0, 1;
  EXPECT_TRUE(J->isApprox(expected, 1e-14));
}

// ---------------------------------------------------------------- covariance

TEST(BackProjectTest, Eq23AtTheImageCentreExactly) {
  // Also with distortion: its Jacobian is the identity at the principal point.
  for (const CameraConfig& config : {CameraConfig::PaperDefault(), DistortedConfig()}) {
    const Intrinsics& k = config.intrinsics;
    for (double z : {0.5, 2.0, 5.0, 10.0}) {
      PixelMeasurement m;
      m.pixel = {k.cx, k.cy};
      m.depth_m = z;
      m.pixel_cov = ConfiguredPixelCovariance(config);  // sigma_c = sigma_r = 3 px
      auto point = BackProject(config, m);
      ASSERT_TRUE(point.ok()) << point.status();
      const double sigma_z = z * z * 0.4 / (0.095 * k.fx);
      // In C: lateral x_C and depth z_C.
      EXPECT_NEAR(point->cov_C(0, 0), z * z * 9.0 / (k.fx * k.fx), 1e-15 * z * z);
      EXPECT_NEAR(point->cov_C(2, 2), sigma_z * sigma_z, 1e-15);
      EXPECT_EQ(point->cov_C(0, 2), 0.0);
      // On the ground in R: x_R is the depth, y_R the lateral axis.
      EXPECT_NEAR(point->ground_R.cov(0, 0), sigma_z * sigma_z, 1e-15);
      EXPECT_NEAR(point->ground_R.cov(1, 1), z * z * 9.0 / (k.fx * k.fx), 1e-15 * z * z);
      EXPECT_EQ(point->ground_R.cov(0, 1), 0.0);
      EXPECT_TRUE(point->ground_R.mean.isApprox(Eigen::Vector2d(z, 0.0)));
    }
  }
}

TEST(BackProjectTest, OffCentreHasCorrelatedDepthAndLateralErrors) {
  const CameraConfig config = DistortedConfig();
  PixelMeasurement m;
  m.pixel = {700.0, 300.0};  // right of centre: x_C > 0, y_R < 0
  m.depth_m = 4.0;
  auto point = BackProject(config, m);
  ASSERT_TRUE(point.ok());
  EXPECT_TRUE(IsSymmetricPsd<3>(point->cov_C));
  EXPECT_TRUE(IsSymmetricPsd<2>(point->ground_R.cov));
  // x_C = x_u z: a depth error moves x_C with slope x_u > 0.
  EXPECT_GT(point->cov_C(0, 2), 0.0);
  // In R: x_R = z_C, y_R = -x_C, so the ground covariance is negative.
  EXPECT_LT(point->ground_R.cov(0, 1), 0.0);
  EXPECT_LT(point->ground_R.mean.y(), 0.0);
  // The ground ellipse is rotated towards the viewing ray (bearing atan(y/x)).
  const Ellipse e = ConfidenceEllipse(point->ground_R.cov);
  const double bearing = std::atan2(point->ground_R.mean.y(), point->ground_R.mean.x());
  EXPECT_NEAR(e.angle_rad, bearing, 0.05);
}

TEST(BackProjectTest, CovarianceMatchesMonteCarlo) {
  const CameraConfig config = DistortedConfig();
  std::mt19937_64 rng(kSeed + 2);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (const Eigen::Vector3d& crz :
       {Eigen::Vector3d(424.0, 240.0, 3.0), Eigen::Vector3d(700.0, 120.0, 4.0),
        Eigen::Vector3d(60.0, 400.0, 2.0), Eigen::Vector3d(200.0, 200.0, 7.0)}) {
    PixelMeasurement m;
    m.pixel = crz.head<2>();
    m.depth_m = crz.z();
    m.pixel_cov << 9.0, 2.0, 2.0, 4.0;  // correlated pixel noise
    auto nominal = BackProject(config, m);
    ASSERT_TRUE(nominal.ok());
    const Eigen::Matrix2d L = m.pixel_cov.llt().matrixL();
    const double sigma_z = DepthSigma(config, m.depth_m);
    std::vector<Eigen::Vector3d> points;
    std::vector<Eigen::Vector2d> ground;
    for (int i = 0; i < 20000; ++i) {
      const Eigen::Vector2d pixel = m.pixel + L * Eigen::Vector2d(n01(rng), n01(rng));
      const Eigen::Vector3d p_C = BackProjectExact(
          config.intrinsics, {pixel.x(), pixel.y(), m.depth_m + sigma_z * n01(rng)});
      points.push_back(p_C);
      ground.push_back((config.X_RC * p_C).head<2>());
    }
    const Eigen::Matrix3d sample = SampleCovariance<3>(points);
    for (int i = 0; i < 3; ++i) {
      EXPECT_NEAR(sample(i, i) / nominal->cov_C(i, i), 1.0, 0.10) << crz.transpose();
    }
    EXPECT_TRUE(CovarianceAgrees(SampleCovariance<2>(ground), nominal->ground_R.cov, 0.10))
        << crz.transpose();
  }
}

TEST(BackProjectTest, GroundPositionIsInTheRobotFrame) {
  CameraConfig config = CameraConfig::PaperDefault();
  const Intrinsics& k = config.intrinsics;
  PixelMeasurement m;
  m.pixel = {k.cx - 100.0, k.cy + 50.0};  // left of centre, below it
  m.depth_m = 3.0;
  auto point = BackProject(config, m);
  ASSERT_TRUE(point.ok());
  EXPECT_NEAR(point->ground_R.mean.x(), 3.0, 1e-12);
  EXPECT_NEAR(point->ground_R.mean.y(), 100.0 / k.fx * 3.0, 1e-12);  // left: y > 0
  EXPECT_GT(point->ground_R.mean.y(), 0.0);

  // A camera mounted 0.2 m forward, 0.5 m up, yawed 10 deg to the left.
  Eigen::Isometry3d X_RC = Eigen::Isometry3d::Identity();
  X_RC.linear() = Eigen::AngleAxisd(10.0 * kDeg, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                  CameraConfig::DefaultCameraPose().linear();
  X_RC.translation() = Eigen::Vector3d(0.2, 0.0, 0.5);
  config.X_RC = X_RC;
  auto moved = BackProject(config, m);
  ASSERT_TRUE(moved.ok());
  EXPECT_TRUE(moved->ground_R.mean.isApprox((X_RC * moved->p_C).head<2>(), 1e-12));
  const Eigen::Matrix3d cov_R = X_RC.linear() * moved->cov_C * X_RC.linear().transpose();
  EXPECT_TRUE(moved->ground_R.cov.isApprox(cov_R.topLeftCorner<2, 2>(), 1e-12));
}

TEST(BackProjectTest, RoundTripsWithProjectToPixel) {
  const CameraConfig config = DistortedConfig();
  const Eigen::Vector3d p_C(0.8, -0.4, 3.5);
  auto pixel = ProjectToPixel(config.intrinsics, p_C);
  ASSERT_TRUE(pixel.ok());
  PixelMeasurement m;
  m.pixel = *pixel;
  m.depth_m = p_C.z();
  auto point = BackProject(config, m);
  ASSERT_TRUE(point.ok());
  EXPECT_LT((point->p_C - p_C).norm(), 1e-10);
  EXPECT_FALSE(ProjectToPixel(config.intrinsics, {0.1, 0.0, 0.0}).ok());
  EXPECT_FALSE(ProjectToPixel(config.intrinsics, {0.1, 0.0, -1.0}).ok());
}

TEST(BackProjectTest, InvalidInputsAreErrors) {
  const CameraConfig config = CameraConfig::PaperDefault();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  PixelMeasurement m;
  m.pixel = {400.0, 200.0};
  m.depth_m = 3.0;
  ASSERT_TRUE(BackProject(config, m).ok());
  for (double depth : {0.0, 0.2, 10.5, nan, std::numeric_limits<double>::infinity()}) {
    PixelMeasurement bad = m;
    bad.depth_m = depth;
    EXPECT_FALSE(BackProject(config, bad).ok()) << depth;
  }
  PixelMeasurement bad_pixel = m;
  bad_pixel.pixel.x() = nan;
  EXPECT_FALSE(BackProject(config, bad_pixel).ok());
  PixelMeasurement bad_cov = m;
  bad_cov.pixel_cov << 1.0, 2.0, 2.0, 1.0;  // indefinite
  auto indefinite = BackProject(config, bad_cov);
  ASSERT_FALSE(indefinite.ok());
  EXPECT_THAT(indefinite.status().message(), HasSubstr("pixel covariance"));
  CameraConfig no_intrinsics = config;
  no_intrinsics.intrinsics = Intrinsics{};  // fx = fy = 0
  EXPECT_FALSE(BackProject(no_intrinsics, m).ok());
  EXPECT_FALSE(CameraJacobian(Intrinsics{}, m.pixel, m.depth_m).ok());
  CameraConfig no_baseline = config;
  no_baseline.baseline_m = 0.0;
  EXPECT_FALSE(BackProject(no_baseline, m).ok());
  CameraConfig folded = config;
  folded.intrinsics.distortion.k1 = -2.0;  // corners lie beyond the fold
  PixelMeasurement corner = m;
  corner.pixel = {0.0, 0.0};
  EXPECT_FALSE(BackProject(folded, corner).ok());
}

// ---------------------------------------------------------------- person

PixelMeasurement Keypoint(double c, double r, double z) {
  PixelMeasurement m;
  m.pixel = {c, r};
  m.depth_m = z;
  return m;
}

TEST(PersonFromKeypointsTest, MedianIsRobustToAnOutlierDepth) {
  // The body term isotropic here (BodyExtentIsRadialAndTangential splits it).
  CameraConfig config = CameraConfig::PaperDefault();
  config.person_sigma_tangential_m.reset();
  std::vector<PixelMeasurement> keypoints = {
      Keypoint(400, 100, 3.02), Keypoint(410, 150, 2.98), Keypoint(390, 150, 3.05),
      Keypoint(405, 250, 3.00), Keypoint(395, 250, 2.97), Keypoint(402, 350, 3.01),
      Keypoint(398, 350, 8.50)};  // a foot seen through to the wall behind
  // Fully correlated errors: the covariance is the keypoints' mean one.
  CameraConfig correlated = config;
  correlated.keypoint_pixel_correlation = 1.0;
  correlated.keypoint_depth_correlation = 1.0;
  auto person = PersonFromKeypoints(correlated, keypoints);
  ASSERT_TRUE(person.ok()) << person.status();
  EXPECT_EQ(person->keypoints_used, 6);
  EXPECT_EQ(person->keypoints_rejected, 1);  // the foot, 5.5 m behind the median
  // The mean of the six that agree with the median (3.01 m).
  EXPECT_NEAR(person->ground_R.mean.x(), (3.02 + 2.98 + 3.05 + 3.00 + 2.97 + 3.01) / 6.0, 1e-12);
  double y_sum = 0.0;
  Eigen::Matrix2d cov_sum = Eigen::Matrix2d::Zero();
  for (size_t i = 0; i + 1 < keypoints.size(); ++i) {
    auto p = BackProject(config, keypoints[i]);
    ASSERT_TRUE(p.ok());
    y_sum += p->ground_R.mean.y();
    cov_sum += p->ground_R.cov;
  }
  EXPECT_NEAR(person->ground_R.mean.y(), y_sum / 6.0, 1e-12);
  const double body = config.person_sigma_m * config.person_sigma_m;
  EXPECT_TRUE(person->ground_R.cov.isApprox(cov_sum / 6.0 + Eigen::Matrix2d::Identity() * body,
                                            1e-12));
  // Independent errors: the mean one over n.
  CameraConfig independent = config;
  independent.keypoint_pixel_correlation = 0.0;
  independent.keypoint_depth_correlation = 0.0;
  person = PersonFromKeypoints(independent, keypoints);
  ASSERT_TRUE(person.ok()) << person.status();
  EXPECT_TRUE(person->ground_R.cov.isApprox(
      cov_sum / 36.0 + Eigen::Matrix2d::Identity() * body, 1e-12));
}

// The body-extent term: person_sigma_m along the line of sight from the
// camera, person_sigma_tangential_m across it.
TEST(PersonFromKeypointsTest, BodyExtentIsRadialAndTangential) {
  CameraConfig config = CameraConfig::PaperDefault();
  const std::vector<PixelMeasurement> keypoints = {
      Keypoint(600, 100, 3.02), Keypoint(610, 150, 2.98), Keypoint(590, 150, 3.05),
      Keypoint(605, 250, 3.00), Keypoint(595, 250, 2.97), Keypoint(602, 350, 3.01)};
  config.person_sigma_m = 0.0;
  config.person_sigma_tangential_m.reset();
  auto bare = PersonFromKeypoints(config, keypoints);
  ASSERT_TRUE(bare.ok()) << bare.status();
  config.person_sigma_m = 0.05;
  config.person_sigma_tangential_m = 0.01;
  auto person = PersonFromKeypoints(config, keypoints);
  ASSERT_TRUE(person.ok()) << person.status();
  EXPECT_TRUE(person->ground_R.mean.isApprox(bare->ground_R.mean, 1e-12));
  // The person is off the optical axis (column 600 of 848): the ray is oblique in R.
  const Eigen::Vector2d u =
      (person->ground_R.mean - config.X_RC.translation().head<2>()).normalized();
  ASSERT_GT(std::abs(u.y()), 0.05);
  const Eigen::Vector2d v(-u.y(), u.x());
  const Eigen::Matrix2d added = person->ground_R.cov - bare->ground_R.cov;
  EXPECT_NEAR(u.dot(added * u), 0.05 * 0.05, 1e-12);
  EXPECT_NEAR(v.dot(added * v), 0.01 * 0.01, 1e-12);
  EXPECT_NEAR(u.dot(added * v), 0.0, 1e-12);
  // Unset, the tangential term is the radial one: isotropic.
  config.person_sigma_tangential_m.reset();
  person = PersonFromKeypoints(config, keypoints);
  ASSERT_TRUE(person.ok());
  EXPECT_TRUE((person->ground_R.cov - bare->ground_R.cov)
                  .isApprox(Eigen::Matrix2d::Identity() * 0.0025, 1e-12));
}

// Monte Carlo: keypoints spread over a body, noise drawn with a common and an
// independent share as the simulator does; the fix's covariance matches the
// spread of its mean (without the body term), within 10 %.
TEST(PersonFromKeypointsTest, CovarianceMatchesCorrelatedNoiseByMonteCarlo) {
  CameraConfig config = CameraConfig::PaperDefault();
  config.person_sigma_m = 0.0;
  config.person_sigma_tangential_m = 0.0;
  config.keypoint_pixel_correlation = 0.5;
  config.keypoint_depth_correlation = 0.8;
  const double z0 = 3.5;
  const std::vector<Eigen::Vector2d> pixels = {
      {560, 120}, {540, 160}, {580, 160}, {530, 220}, {590, 220}, {545, 300}, {575, 300},
      {548, 380}, {572, 380}, {560, 110}, {555, 115}, {565, 115}};
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  const int kTrials = 20000;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  Eigen::Matrix2d second = Eigen::Matrix2d::Zero();
  Eigen::Matrix2d predicted = Eigen::Matrix2d::Zero();
  for (int t = 0; t < kTrials; ++t) {
    const Eigen::Vector2d common_px(n01(rng), n01(rng));
    const double common_z = n01(rng);
    std::vector<PixelMeasurement> keypoints;
    for (size_t k = 0; k < pixels.size(); ++k) {
      const double z = z0 + 0.02 * static_cast<double>(k % 3);
      const Eigen::Vector2d unit = std::sqrt(0.5) * common_px +
                                   std::sqrt(0.5) * Eigen::Vector2d(n01(rng), n01(rng));
      PixelMeasurement m;
      m.pixel = pixels[k] + 3.0 * unit;
      m.depth_m = z + DepthSigma(config, z) *
                          (std::sqrt(0.8) * common_z + std::sqrt(0.2) * n01(rng));
      m.pixel_cov = Eigen::Matrix2d::Identity() * 9.0;
      keypoints.push_back(m);
    }
    auto person = PersonFromKeypoints(config, keypoints);
    ASSERT_TRUE(person.ok()) << person.status();
    mean += person->ground_R.mean;
    second += person->ground_R.mean * person->ground_R.mean.transpose();
    predicted += person->ground_R.cov;
  }
  mean /= kTrials;
  const Eigen::Matrix2d empirical = second / kTrials - mean * mean.transpose();
  predicted /= kTrials;
  EXPECT_NEAR(empirical(0, 0), predicted(0, 0), 0.1 * predicted(0, 0));
  EXPECT_NEAR(empirical(1, 1), predicted(1, 1), 0.1 * predicted(1, 1));
  EXPECT_NEAR(empirical(0, 1), predicted(0, 1),
              0.1 * std::sqrt(predicted(0, 0) * predicted(1, 1)));
}

TEST(PersonFromKeypointsTest, InvalidDepthsAreIgnoredAndEvenCountsAverage) {
  const CameraConfig config = CameraConfig::PaperDefault();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  std::vector<PixelMeasurement> keypoints = {Keypoint(424, 240, 3.0), Keypoint(424, 200, 0.0),
                                             Keypoint(424, 240, 3.2), Keypoint(424, 150, nan),
                                             Keypoint(424, 240, 3.1), Keypoint(424, 240, 12.0),
                                             Keypoint(424, 240, 0.1), Keypoint(424, 240, 3.5)};
  auto person = PersonFromKeypoints(config, keypoints);
  ASSERT_TRUE(person.ok()) << person.status();
  EXPECT_EQ(person->keypoints_used, 4);
  EXPECT_EQ(person->keypoints_rejected, 4);
  EXPECT_NEAR(person->ground_R.mean.x(), (3.0 + 3.1 + 3.2 + 3.5) / 4.0, 1e-12);
}

TEST(PersonFromKeypointsTest, TooFewValidKeypointsIsAnError) {
  const CameraConfig config = CameraConfig::PaperDefault();
  std::vector<PixelMeasurement> keypoints = {Keypoint(424, 240, 2.0), Keypoint(424, 200, 0.0),
                                             Keypoint(430, 240, 2.1)};
  auto person = PersonFromKeypoints(config, keypoints);
  ASSERT_FALSE(person.ok());
  EXPECT_EQ(person.status().code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(person.status().message(), HasSubstr("got 2"));
  EXPECT_TRUE(PersonFromKeypoints(config, keypoints, 2).ok());
  EXPECT_FALSE(PersonFromKeypoints(config, {}, 1).ok());
  EXPECT_FALSE(PersonFromKeypoints(config, keypoints, 0).ok());
}

// ---------------------------------------------------------------- field of view

TEST(InFieldOfViewTest, DepthRangeAndImageBounds) {
  const CameraConfig config = CameraConfig::PaperDefault();
  auto at = [](double range, double azimuth_deg, double height) {
    return Eigen::Vector3d(range * std::cos(azimuth_deg * kDeg),
                           range * std::sin(azimuth_deg * kDeg), height);
  };
  EXPECT_TRUE(InFieldOfView(config, at(3.0, 0.0, 0.0)));
  EXPECT_TRUE(InFieldOfView(config, at(3.0, 40.0, 0.0)));  // inside HFOV/2 = 43.5 deg
  EXPECT_TRUE(InFieldOfView(config, at(3.0, -40.0, 0.0)));
  EXPECT_FALSE(InFieldOfView(config, at(3.0, 46.0, 0.0)));               // outside
  EXPECT_FALSE(InFieldOfView(config, at(3.0, 180.0, 0.0)));              // behind
  EXPECT_FALSE(InFieldOfView(config, Eigen::Vector3d(0.2, 0.0, 0.0)));   // too close
  EXPECT_FALSE(InFieldOfView(config, Eigen::Vector3d(10.5, 0.0, 0.0)));  // too far
  // Vertical: VFOV/2 = 29 deg.
  EXPECT_TRUE(InFieldOfView(config, Eigen::Vector3d(2.0, 0.0, 2.0 * std::tan(27.0 * kDeg))));
  EXPECT_FALSE(InFieldOfView(config, Eigen::Vector3d(2.0, 0.0, 2.0 * std::tan(31.0 * kDeg))));
  EXPECT_FALSE(InFieldOfView(config, Eigen::Vector3d(2.0, 0.0, -2.0 * std::tan(31.0 * kDeg))));
  EXPECT_FALSE(
      InFieldOfView(config, Eigen::Vector3d(std::numeric_limits<double>::quiet_NaN(), 0.0, 0.0)));
  // A camera mounted 1 m up: the ground right below its axis is out of view
  // close in, and in view further out.
  CameraConfig raised = config;
  raised.X_RC.translation() = Eigen::Vector3d(0.0, 0.0, 1.0);
  EXPECT_FALSE(InFieldOfView(raised, Eigen::Vector3d(1.0, 0.0, 0.0)));  // 45 deg down
  EXPECT_TRUE(InFieldOfView(raised, Eigen::Vector3d(3.0, 0.0, 0.0)));   // 18 deg down
}

TEST(InFieldOfViewTest, AgreesWithProjectionOnTheImageBorder) {
  // Points on rays through pixels just inside and just outside the border.
  const CameraConfig config = DistortedConfig();
  const Intrinsics& k = config.intrinsics;
  for (const auto& [pixel, inside] :
       std::vector<std::pair<Eigen::Vector2d, bool>>{{{1.0, 240.0}, true},
                                                     {{-1.0, 240.0}, false},
                                                     {{847.0, 10.0}, true},
                                                     {{849.0, 10.0}, false},
                                                     {{424.0, 481.0}, false},
                                                     {{424.0, 479.0}, true}}) {
    const auto xy_u = Undistort(k.distortion, PixelToNormalized(k, pixel));
    ASSERT_TRUE(xy_u.ok());
    const Eigen::Vector3d p_C(xy_u->x() * 4.0, xy_u->y() * 4.0, 4.0);
    EXPECT_EQ(InFieldOfView(config, config.X_RC * p_C), inside) << pixel.transpose();
  }
}

}  // namespace
}  // namespace tether::models
