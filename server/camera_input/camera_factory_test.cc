#include "server/camera_input/camera_factory.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/camera_input/sequence_test_util.h"

namespace tether::camera_input {
namespace {

using ::testing::HasSubstr;

TEST(CameraFactoryTest, ParsesKinds) {
  EXPECT_EQ(*ParseCameraKind("sequence"), CameraKind::kSequence);
  EXPECT_EQ(*ParseCameraKind("realsense"), CameraKind::kRealSense);
  absl::Status s = ParseCameraKind("kinect").status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("unknown camera kind \"kinect\" (known: sequence, realsense)"));
  EXPECT_STREQ(CameraKindName(CameraKind::kRealSense), "realsense");
}

TEST(CameraFactoryTest, RealSenseWithoutTheLibraryIsAClearError) {
  if (RealSenseBuiltIn()) GTEST_SKIP() << "built with librealsense2: the driver is there";
  CameraInputConfig config;
  config.kind = CameraKind::kRealSense;
  absl::StatusOr<std::unique_ptr<CameraSourceInterface>> camera = CreateCameraSource(config);
  ASSERT_FALSE(camera.ok());
  EXPECT_TRUE(absl::IsUnimplemented(camera.status()));
  EXPECT_THAT(camera.status().message(), HasSubstr("built without librealsense2"));
}

// With the library and no camera attached (every machine this runs on here):
// the driver's first librealsense call fails, and the error names it.
TEST(CameraFactoryTest, RealSenseWithoutADeviceIsUnavailable) {
  if (!RealSenseBuiltIn()) GTEST_SKIP() << "built without librealsense2";
  CameraInputConfig config;
  config.kind = CameraKind::kRealSense;
  absl::StatusOr<std::unique_ptr<CameraSourceInterface>> camera = CreateCameraSource(config);
  if (camera.ok()) GTEST_SKIP() << "a RealSense camera is attached: " << (*camera)->info().name;
  EXPECT_TRUE(absl::IsUnavailable(camera.status())) << camera.status();
  EXPECT_THAT(camera.status().message(), HasSubstr("librealsense2 rs2_"));

  config.realsense.fps = 0;
  camera = CreateCameraSource(config);
  ASSERT_FALSE(camera.ok());
  EXPECT_TRUE(absl::IsInvalidArgument(camera.status())) << camera.status();
}

TEST(CameraFactoryTest, OpensASequence) {
  testing::ScopedTempDir dir("factory");
  SequenceIntrinsics k;
  k.intrinsics.width = 8;
  k.intrinsics.height = 6;
  k.intrinsics.fx = k.intrinsics.fy = 10;
  k.intrinsics.cx = 4;
  k.intrinsics.cy = 3;
  testing::TestFrame f;
  f.colour = cv::Mat(6, 8, CV_8UC3, cv::Scalar(1, 2, 3));
  f.depth_m = cv::Mat(6, 8, CV_32F, cv::Scalar(2.0));
  f.time = absl::FromUnixSeconds(100);
  testing::WriteFolderSequence(dir.path(), {f}, k, true);

  CameraInputConfig config;
  EXPECT_THAT(CreateCameraSource(config).status().message(), HasSubstr("no sequence directory"));
  config.sequence_dir = dir.path();
  absl::StatusOr<std::unique_ptr<CameraSourceInterface>> camera = CreateCameraSource(config);
  ASSERT_TRUE(camera.ok()) << camera.status();
  EXPECT_EQ((*camera)->info().intrinsics.width, 8);
  absl::StatusOr<std::optional<perception::Frame>> frame = (*camera)->Next();
  ASSERT_TRUE(frame.ok() && frame->has_value());
  EXPECT_EQ((*frame)->capture_time, absl::FromUnixSeconds(100));
  EXPECT_EQ((*frame)->depth.at<uint16_t>(2, 2), 2000);
}

}  // namespace
}  // namespace tether::camera_input
