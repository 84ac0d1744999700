// A missing, corrupt or wrong-role model is a clear error when perception is
// built, naming the configuration field and the path.

#include "server/perception/model_loading.h"

#include <cstdio>
#include <fstream>
#include <random>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/perception/body_embedder.h"
#include "server/perception/face_detector.h"
#include "server/perception/face_embedder.h"
#include "server/perception/pipeline.h"
#include "server/perception/pose_estimator.h"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

const std::string kYuNet = "face_detection_yunet_2026may.onnx";
const std::string kOsnet = "osnet_x0_25_msmt17.onnx";
const std::string kTfPose = "tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb";

// A file of random bytes with the given extension, removed at the end.
class GarbageFile {
 public:
  explicit GarbageFile(const std::string& extension) {
    path_ = ::testing::TempDir() + "/garbage_model" + extension;
    std::ofstream out(path_, std::ios::binary);
    std::mt19937 rng(7);
    for (int i = 0; i < 4096; ++i) out.put(static_cast<char>(rng() & 0xff));
  }
  ~GarbageFile() { std::remove(path_.c_str()); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

TEST(ResolveModelPathTest, RelativePathsAreUnderTheModelsDir) {
  EXPECT_EQ(ResolveModelPath("models", "", "a.onnx"), "models/a.onnx");
  EXPECT_EQ(ResolveModelPath("models/", "b.onnx", "a.onnx"), "models/b.onnx");
  EXPECT_EQ(ResolveModelPath("models", "/abs/c.onnx", "a.onnx"), "/abs/c.onnx");
  EXPECT_EQ(ResolveModelPath("", "d.onnx", "a.onnx"), "d.onnx");
}

TEST(ModelLoadingTest, MissingFileNamesFieldAndPath) {
  config::FaceDetectorConfig config;
  config.kind = config::FaceDetectorKind::kYuNet;
  config.path = "/nonexistent/dir/face.onnx";
  absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
  ASSERT_FALSE(d.ok());
  EXPECT_TRUE(absl::IsNotFound(d.status())) << d.status();
  EXPECT_THAT(std::string(d.status().message()), AllOf(HasSubstr("perception.face_detector.path"),
                                                       HasSubstr("/nonexistent/dir/face.onnx")));

  // A default file name resolved against models_dir.
  config::FaceEmbedderConfig embedder;
  embedder.kind = config::FaceEmbedderKind::kArcFace;
  absl::StatusOr<std::unique_ptr<FaceEmbedder>> e = CreateFaceEmbedder(embedder, "/nowhere");
  ASSERT_FALSE(e.ok());
  EXPECT_THAT(std::string(e.status().message()),
              AllOf(HasSubstr("perception.face_embedder.path"),
                    HasSubstr("/nowhere/fr_feature.onnx"), HasSubstr("fetch-models")));
}

TEST(ModelLoadingTest, GarbageFileIsNotANetwork) {
  for (const char* extension : {".onnx", ".pb"}) {
    GarbageFile garbage(extension);
    config::PoseEstimatorConfig pose;
    pose.kind = config::PoseEstimatorKind::kOpenPose;
    pose.path = garbage.path();
    absl::StatusOr<std::unique_ptr<PoseEstimator>> p = CreatePoseEstimator(pose, "");
    ASSERT_FALSE(p.ok()) << extension;
    EXPECT_TRUE(absl::IsInvalidArgument(p.status())) << p.status();
    EXPECT_THAT(std::string(p.status().message()),
                AllOf(HasSubstr("perception.pose.path"), HasSubstr(garbage.path())));
  }
  GarbageFile garbage(".onnx");
  config::BodyEmbedderConfig body;
  body.kind = config::BodyEmbedderKind::kOsnet;
  body.path = garbage.path();
  absl::StatusOr<std::unique_ptr<BodyEmbedder>> b = CreateBodyEmbedder(body, "");
  ASSERT_FALSE(b.ok());
  EXPECT_THAT(std::string(b.status().message()), HasSubstr("perception.body_embedder.path"));
}

TEST(ModelLoadingTest, OsnetIsNotAFaceDetector) {
  TETHER_SKIP_IF_MISSING(AssetModel(kOsnet));
  for (config::FaceDetectorKind kind :
       {config::FaceDetectorKind::kYuNet, config::FaceDetectorKind::kBlazeFace,
        config::FaceDetectorKind::kRfb320}) {
    config::FaceDetectorConfig config;
    config.kind = kind;
    config.path = AssetModel(kOsnet);
    absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
    ASSERT_FALSE(d.ok());
    EXPECT_TRUE(absl::IsInvalidArgument(d.status())) << d.status();
    EXPECT_THAT(std::string(d.status().message()),
                AllOf(HasSubstr("perception.face_detector.path"), HasSubstr(kOsnet),
                      HasSubstr("face detector")));
    std::cout << "osnet as face detector: " << d.status().message() << "\n";
  }
}

TEST(ModelLoadingTest, WrongRolesAreRefused) {
  TETHER_SKIP_IF_MISSING(AssetModel(kYuNet));
  TETHER_SKIP_IF_MISSING(AssetModel(kTfPose));
  // The face detector as body embedder and as pose network, the pose network
  // as face embedder.
  config::BodyEmbedderConfig body;
  body.kind = config::BodyEmbedderKind::kOsnet;
  body.path = AssetModel(kYuNet);
  absl::StatusOr<std::unique_ptr<BodyEmbedder>> b = CreateBodyEmbedder(body, "");
  ASSERT_FALSE(b.ok());
  EXPECT_THAT(std::string(b.status().message()),
              AllOf(HasSubstr("perception.body_embedder.path"), HasSubstr(kYuNet)));

  config::PoseEstimatorConfig pose;
  pose.kind = config::PoseEstimatorKind::kOpenPose;
  pose.path = AssetModel(kYuNet);
  absl::StatusOr<std::unique_ptr<PoseEstimator>> p = CreatePoseEstimator(pose, "");
  ASSERT_FALSE(p.ok());
  EXPECT_THAT(std::string(p.status().message()),
              AllOf(HasSubstr("perception.pose.path"), HasSubstr(kYuNet)));

  config::FaceEmbedderConfig face;
  face.kind = config::FaceEmbedderKind::kArcFace;
  face.path = AssetModel(kTfPose);
  absl::StatusOr<std::unique_ptr<FaceEmbedder>> f = CreateFaceEmbedder(face, "");
  ASSERT_FALSE(f.ok());
  EXPECT_THAT(std::string(f.status().message()),
              AllOf(HasSubstr("perception.face_embedder.path"), HasSubstr(kTfPose)));
}

TEST(ModelLoadingTest, BlazeFaceBackModelIsNotTheFrontContract) {
  // The 256x256 back-camera model is fetched too, but its grid differs at
  // 128x128: refused with the shapes it gave.
  const std::string back = FetchedModel("face_detection_back_256x256_barracuda.onnx");
  TETHER_SKIP_IF_MISSING(back);
  config::FaceDetectorConfig config;
  config.kind = config::FaceDetectorKind::kBlazeFace;
  config.path = back;
  absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
  ASSERT_FALSE(d.ok());
  EXPECT_THAT(std::string(d.status().message()),
              AllOf(HasSubstr("not a blazeface (front, 128x128) face detector"), HasSubstr(back)));
}

TEST(ModelLoadingTest, Rfb320NeedsItsLandmarkModel) {
  const std::string detect = FetchedModel("fr_detect.onnx");
  TETHER_SKIP_IF_MISSING(detect);
  config::FaceDetectorConfig config;
  config.kind = config::FaceDetectorKind::kRfb320;
  config.path = detect;
  config.landmark_path = "/nonexistent/fr_landmark.onnx";
  absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
  ASSERT_FALSE(d.ok());
  EXPECT_THAT(std::string(d.status().message()),
              AllOf(HasSubstr("perception.face_detector.landmark_path"),
                    HasSubstr("/nonexistent/fr_landmark.onnx")));
}

TEST(ModelLoadingTest, PipelineFailsAtCreationNotAtTheFirstFrame) {
  config::PerceptionConfig config;
  config.models_dir = "/nonexistent-models";
  config.face_detector.kind = config::FaceDetectorKind::kYuNet;
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> p =
      PerceptionPipeline::Create(config, models::CameraConfig::PaperDefault());
  ASSERT_FALSE(p.ok());
  EXPECT_THAT(std::string(p.status().message()),
              AllOf(HasSubstr("perception.face_detector.path"),
                    HasSubstr("/nonexistent-models/face_detection_yunet_2026may.onnx")));
  // Every stage off: nothing to load, and it runs.
  config.face_detector.kind = config::FaceDetectorKind::kNone;
  config.face_embedder.kind = config::FaceEmbedderKind::kNone;
  config.body_embedder.kind = config::BodyEmbedderKind::kNone;
  config.pose.kind = config::PoseEstimatorKind::kNone;
  p = PerceptionPipeline::Create(config, models::CameraConfig::PaperDefault());
  ASSERT_TRUE(p.ok()) << p.status();
  const cv::Mat frame(480, 848, CV_8UC3, cv::Scalar(0, 0, 0));
  absl::StatusOr<PerceptionResult> r = (*p)->Process(frame);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->people.empty());
}

TEST(ModelLoadingTest, YuNetInputMustTileIntoStride32) {
  config::FaceDetectorConfig config;
  config.kind = config::FaceDetectorKind::kYuNet;
  config.input_width = 100;
  absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
  ASSERT_FALSE(d.ok());
  EXPECT_THAT(std::string(d.status().message()), HasSubstr("multiples of 32"));
}

}  // namespace
}  // namespace tether::perception
