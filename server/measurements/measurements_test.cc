#include "server/measurements/measurements.h"

#include <vector>

#include "gtest/gtest.h"

namespace tether {
namespace {

// A frontal person at 3 m: keypoints of the given COCO-18 parts, projected by
// hand (lateral offset / depth at the paper's focal length) with depth 3 m.
std::vector<Keypoint> Person(const std::vector<int>& parts) {
  // Lateral position of each part on the body [m], + = the person's left =
  // image right for a person facing the camera.
  constexpr double kLateral[18] = {0.0,   0.0,  -0.20, -0.23, -0.24, 0.20, 0.23, 0.24, -0.10,
                                   -0.10, -0.10, 0.10, 0.10,  0.10,  -0.035, 0.035, -0.075, 0.075};
  constexpr double kHeight[18] = {1.60, 1.45, 1.40, 1.12, 0.85, 1.40, 1.12, 0.85, 0.90,
                                  0.50, 0.05, 0.90, 0.50, 0.05, 1.65, 1.65, 1.62, 1.62};
  const models::CameraConfig camera = models::CameraConfig::PaperDefault();
  const auto& k = camera.intrinsics;
  std::vector<Keypoint> out;
  for (int part : parts) {
    Keypoint kp;
    kp.part = part;
    const double z = 3.0;
    const double cam_height = camera.X_RC.translation().z();
    kp.measurement.pixel = {k.cx + k.fx * kLateral[part] / z,
                            k.cy - k.fy * (kHeight[part] - cam_height) / z};
    kp.measurement.depth_m = z;
    kp.measurement.pixel_cov = models::ConfiguredPixelCovariance(camera);
    out.push_back(kp);
  }
  return out;
}

TEST(IsPartialViewTest, LooksAtTheLimbPairsOnly) {
  const std::vector<int> all = {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17};
  EXPECT_FALSE(IsPartialView(Person(all)));
  // Face and ears come and go with the facing: not a partial view.
  EXPECT_FALSE(IsPartialView(Person({1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 16})));
  // The legs hidden on both sides (a low obstacle): symmetric, not partial.
  EXPECT_FALSE(IsPartialView(Person({0, 1, 2, 3, 4, 5, 6, 7, 8, 11})));
  // One wrist missing: partial.
  EXPECT_TRUE(IsPartialView(Person({0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11, 12, 13})));
  // The person's left side hidden behind someone.
  EXPECT_TRUE(IsPartialView(Person({0, 1, 2, 3, 4, 8, 9, 10, 14, 16})));
  EXPECT_FALSE(IsPartialView(std::vector<Keypoint>{}));
  // Parts outside COCO-18 are ignored.
  std::vector<Keypoint> odd = Person(all);
  odd.push_back(odd.front());
  odd.back().part = 42;
  EXPECT_FALSE(IsPartialView(odd));
}

// The person's left side hidden: the visible keypoints' mean is off the
// centre across the line of sight by about 0.1 m; the partial-view term
// covers it, the full-view covariance does not.
TEST(PersonFromDetectionTest, PartialViewWidensAcrossTheRayToCoverTheOffset) {
  models::CameraConfig camera = models::CameraConfig::PaperDefault();
  PersonDetection right_side_only;
  right_side_only.keypoints = Person({0, 1, 2, 3, 4, 8, 9, 10, 14, 16});
  auto fix = PersonFromDetection(camera, right_side_only);
  ASSERT_TRUE(fix.ok()) << fix.status();
  // Truth: the body's centre, 3 m straight ahead of the camera.
  const Eigen::Vector2d truth = camera.X_RC.translation().head<2>() + Eigen::Vector2d(3.0, 0.0);
  const double across = (fix->ground_R.mean - truth).y();
  EXPECT_GT(std::abs(across), 0.08);
  EXPECT_LT(across * across / fix->ground_R.cov(1, 1), 4.0);  // within 2 sigma

  camera.partial_view_sigma_m = 0.0;
  auto bare = PersonFromDetection(camera, right_side_only);
  ASSERT_TRUE(bare.ok());
  EXPECT_GT(across * across / bare->ground_R.cov(1, 1), 4.0);
  // Exactly the term, across the ray from the camera to the fix.
  const Eigen::Vector2d u =
      (fix->ground_R.mean - camera.X_RC.translation().head<2>()).normalized();
  const Eigen::Vector2d v(-u.y(), u.x());
  const Eigen::Matrix2d added = fix->ground_R.cov - bare->ground_R.cov;
  EXPECT_NEAR(v.dot(added * v), 0.1 * 0.1, 1e-12);
  EXPECT_NEAR(u.dot(added * u), 0.0, 1e-12);
  EXPECT_NEAR(u.dot(added * v), 0.0, 1e-12);
}

}  // namespace
}  // namespace tether
