#include "server/camera_input/intrinsics.h"

#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/camera_input/sequence_test_util.h"

namespace tether::camera_input {
namespace {

using ::testing::HasSubstr;

constexpr char kTum[] = R"(# TUM fr1 (Freiburg 1), their calibration
width: 640
height: 480
fx: 517.3
fy: 516.5
cx: 318.6
cy: 255.3
depth_scale: 5000
distortion: {k1: 0.2624, k2: -0.9531, p1: -0.0054, p2: 0.0026, k3: 1.1633}
)";

TEST(IntrinsicsTest, ReadsYaml) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(kTum, "fr1.yaml");
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_EQ(k->intrinsics.width, 640);
  EXPECT_EQ(k->intrinsics.height, 480);
  EXPECT_DOUBLE_EQ(k->intrinsics.fx, 517.3);
  EXPECT_DOUBLE_EQ(k->intrinsics.fy, 516.5);
  EXPECT_DOUBLE_EQ(k->intrinsics.cx, 318.6);
  EXPECT_DOUBLE_EQ(k->intrinsics.cy, 255.3);
  EXPECT_DOUBLE_EQ(k->depth_scale, 5000.0);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.k1, 0.2624);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.k2, -0.9531);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.p1, -0.0054);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.p2, 0.0026);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.k3, 1.1633);
  EXPECT_EQ(k->file, "fr1.yaml");
}

TEST(IntrinsicsTest, ReadsJsonAndADistortionList) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(
      R"({"width": 848, "height": 480, "fx": 425.1, "fy": 424.9, "cx": 421.0, "cy": 239.5,
          "depth_scale": 1000, "distortion": [0.1, -0.2, 0.001, 0.002]})",
      "d455.json");
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_EQ(k->intrinsics.width, 848);
  EXPECT_DOUBLE_EQ(k->intrinsics.cx, 421.0);
  EXPECT_DOUBLE_EQ(k->depth_scale, 1000.0);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.k1, 0.1);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.p2, 0.002);
  EXPECT_DOUBLE_EQ(k->intrinsics.distortion.k3, 0.0);
}

TEST(IntrinsicsTest, WithoutDistortionThereIsNone) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(
      "width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 320\ncy: 240\ndepth_scale: 1000\n", "k");
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_TRUE(k->intrinsics.distortion.IsZero());
}

TEST(IntrinsicsTest, FormatReadsBackExactly) {
  SequenceIntrinsics k;
  k.intrinsics.width = 1126;
  k.intrinsics.height = 661;
  k.intrinsics.fx = 900.8 / 3.0;
  k.intrinsics.fy = 901.1 / 3.0;
  k.intrinsics.cx = 529.22;
  k.intrinsics.cy = 343.72;
  k.intrinsics.distortion.k1 = 0.01 / 7.0;
  k.depth_scale = 5000;
  absl::StatusOr<SequenceIntrinsics> back = ParseIntrinsics(FormatIntrinsics(k), "x");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(back->intrinsics.width, k.intrinsics.width);
  EXPECT_EQ(back->intrinsics.fx, k.intrinsics.fx);
  EXPECT_EQ(back->intrinsics.fy, k.intrinsics.fy);
  EXPECT_EQ(back->intrinsics.cx, k.intrinsics.cx);
  EXPECT_EQ(back->intrinsics.distortion.k1, k.intrinsics.distortion.k1);
  EXPECT_EQ(back->depth_scale, 5000);
}

TEST(IntrinsicsTest, EveryMissingFieldIsNamed) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics("width: 640\nfx: 500\n", "cam.yaml");
  ASSERT_FALSE(k.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(k.status()));
  const std::string m(k.status().message());
  for (const char* key : {"height", "fy", "cx", "cy", "depth_scale"}) {
    EXPECT_THAT(m, HasSubstr(absl::StrCat("cam.yaml: ", key, ": missing"))) << m;
  }
  EXPECT_THAT(m, ::testing::Not(HasSubstr("width: missing")));
  EXPECT_THAT(m, ::testing::Not(HasSubstr("fx: missing")));
}

TEST(IntrinsicsTest, InvalidValuesAreReportedWithTheirLine) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(
      "width: 640.5\nheight: 480\nfx: -500\nfy: \"500\"\ncx: 900\ncy: 240\ndepth_scale: 0\n"
      "focal: 3\ndistortion: {k1: abc, k9: 1}\n",
      "cam.yaml");
  ASSERT_FALSE(k.ok());
  const std::string m(k.status().message());
  EXPECT_THAT(m, HasSubstr("cam.yaml:1:8: width: must be a positive integer [px], got 640.5"));
  EXPECT_THAT(m, HasSubstr("cam.yaml:3:5: fx: must be > 0, got -500"));
  EXPECT_THAT(m, HasSubstr("cam.yaml:4:5: fy: expected a number, got \"500\""));
  EXPECT_THAT(m, HasSubstr("cam.yaml:7:14: depth_scale: must be > 0, got 0"));
  EXPECT_THAT(m, HasSubstr("cam.yaml:8:1: focal: unknown key"));
  EXPECT_THAT(m, HasSubstr("cam.yaml:9:18: distortion.k1: expected a number, got \"abc\""));
  EXPECT_THAT(m, HasSubstr("distortion.k9: unknown key"));
  // cx is only checked against a valid width.
  EXPECT_THAT(m, ::testing::Not(HasSubstr("cx:")));
}

TEST(IntrinsicsTest, PrincipalPointMustBeInTheImage) {
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(
      "width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 900\ncy: -3\ndepth_scale: 1000\n", "c.yaml");
  ASSERT_FALSE(k.ok());
  EXPECT_THAT(k.status().message(),
              HasSubstr("c.yaml:5:5: cx: must be inside the image, in [0, width = 640], got 900"));
  EXPECT_THAT(k.status().message(), HasSubstr("c.yaml:6:5: cy: must be inside the image"));
}

TEST(IntrinsicsTest, SyntaxErrorsAndNonMappings) {
  absl::StatusOr<SequenceIntrinsics> bad = ParseIntrinsics("width: [640\n", "a.yaml");
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("a.yaml:"));
  EXPECT_THAT(bad.status().message(), HasSubstr("not valid YAML or JSON"));
  absl::StatusOr<SequenceIntrinsics> list = ParseIntrinsics("- 1\n- 2\n", "b.yaml");
  ASSERT_FALSE(list.ok());
  EXPECT_THAT(list.status().message(), HasSubstr("b.yaml:1:1: expected a mapping"));
  absl::StatusOr<SequenceIntrinsics> empty = ParseIntrinsics("", "c.yaml");
  ASSERT_FALSE(empty.ok());
  EXPECT_THAT(empty.status().message(), HasSubstr("expected a mapping"));
  absl::StatusOr<SequenceIntrinsics> dist = ParseIntrinsics(
      "width: 640\nheight: 480\nfx: 500\nfy: 500\ncx: 320\ncy: 240\ndepth_scale: 1000\n"
      "distortion: [1, 2]\n",
      "d.yaml");
  ASSERT_FALSE(dist.ok());
  EXPECT_THAT(dist.status().message(),
              HasSubstr("d.yaml:8:13: distortion: expected [k1, k2, p1, p2, k3] (4 or 5 numbers), got 2"));
}

TEST(IntrinsicsTest, MissingFileIsNotFoundAndNamed) {
  absl::StatusOr<SequenceIntrinsics> k = LoadIntrinsicsFile("/nonexistent/intrinsics.yaml");
  ASSERT_FALSE(k.ok());
  EXPECT_TRUE(absl::IsNotFound(k.status()));
  EXPECT_THAT(k.status().message(), HasSubstr("/nonexistent/intrinsics.yaml: cannot open"));
}

TEST(IntrinsicsTest, LoadsAFile) {
  testing::ScopedTempDir dir("k");
  testing::WriteText(dir / "k.yaml", kTum);
  absl::StatusOr<SequenceIntrinsics> k = LoadIntrinsicsFile(dir / "k.yaml");
  ASSERT_TRUE(k.ok()) << k.status();
  EXPECT_EQ(k->file, dir / "k.yaml");
  EXPECT_DOUBLE_EQ(k->intrinsics.fx, 517.3);
}

TEST(ApplyIntrinsicsTest, ReplacesTheIntrinsicsAndKeepsTheRest) {
  models::CameraConfig camera = models::CameraConfig::PaperDefault();
  camera.baseline_m = 0.05;
  camera.X_RC.translation() = Eigen::Vector3d(0.2, 0.0, 1.1);
  absl::StatusOr<SequenceIntrinsics> k = ParseIntrinsics(kTum, "fr1.yaml");
  ASSERT_TRUE(k.ok());
  ASSERT_TRUE(ApplyIntrinsics(k->intrinsics, &camera).ok());
  EXPECT_EQ(camera.intrinsics.width, 640);
  EXPECT_DOUBLE_EQ(camera.intrinsics.fx, 517.3);
  EXPECT_DOUBLE_EQ(camera.intrinsics.distortion.k3, 1.1633);
  EXPECT_DOUBLE_EQ(camera.baseline_m, 0.05);
  EXPECT_DOUBLE_EQ(camera.sigma_disparity_px, models::CameraConfig::PaperDefault().sigma_disparity_px);
  EXPECT_EQ(camera.X_RC.translation(), Eigen::Vector3d(0.2, 0.0, 1.1));
}

TEST(ApplyIntrinsicsTest, RefusesUnusableIntrinsics) {
  models::CameraConfig camera = models::CameraConfig::PaperDefault();
  models::Intrinsics k = camera.intrinsics;
  k.fx = 0.0;
  absl::Status s = ApplyIntrinsics(k, &camera);
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("not usable"));
  EXPECT_EQ(camera.intrinsics.fx, models::CameraConfig::PaperDefault().intrinsics.fx);
}

}  // namespace
}  // namespace tether::camera_input
