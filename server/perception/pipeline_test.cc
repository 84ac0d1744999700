// The pipeline on the Apollo 11 crew photo: three people, each with their
// face, embeddings, and with a depth image a 3-D position through the camera
// model; association and depth sampling on synthetic input.

#include "server/perception/pipeline.h"

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include "Eigen/Eigenvalues"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "server/models/similarity.h"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

using testing::LoadPhoto;

constexpr double kPi = 3.14159265358979323846;

PoseKeypoint Kp(int part, double x, double y) {
  PoseKeypoint kp;
  kp.part = part;
  kp.pixel = Eigen::Vector2d(x, y);
  kp.cov = Eigen::Matrix2d::Identity() * 9.0;
  kp.score = 0.8;
  return kp;
}

Face FaceAt(float cx, float cy, float size) {
  Face f;
  f.box = cv::Rect2f(cx - size / 2, cy - size / 2, size, size);
  f.score = 0.9f;
  return f;
}

TEST(AssociateFacesTest, FaceGoesToThePersonWhoseHeadHoldsIt) {
  PoseDetection a, b;
  a.keypoints = {Kp(kNose, 100, 100), Kp(kNeck, 100, 140), Kp(kRShoulder, 70, 145),
                 Kp(kLShoulder, 130, 145)};
  b.keypoints = {Kp(kNose, 300, 110), Kp(kNeck, 300, 150), Kp(kRShoulder, 270, 155),
                 Kp(kLShoulder, 330, 155)};
  const std::vector<Face> faces = {FaceAt(302, 105, 40), FaceAt(98, 96, 40),
                                   FaceAt(200, 300, 40)};  // the last on nobody
  EXPECT_THAT(AssociateFaces(faces, {a, b}), ::testing::ElementsAre(1, 0, -1));
}

TEST(AssociateFacesTest, OneFacePerPersonTheNearestWins) {
  PoseDetection a;
  a.keypoints = {Kp(kNose, 100, 100), Kp(kREye, 92, 92), Kp(kLEye, 108, 92),
                 Kp(kRShoulder, 60, 150), Kp(kLShoulder, 140, 150)};
  const std::vector<Face> faces = {FaceAt(110, 95, 30), FaceAt(100, 96, 30)};
  EXPECT_THAT(AssociateFaces(faces, {a}), ::testing::ElementsAre(-1, 0));
}

TEST(AssociateFacesTest, WithoutHeadKeypointsTheTopOfTheBoxIsTheHead) {
  PoseDetection a;
  a.keypoints = {Kp(kRHip, 90, 300), Kp(kLHip, 110, 300)};
  a.box = cv::Rect2f(50, 50, 100, 400);
  EXPECT_THAT(AssociateFaces({FaceAt(100, 90, 40), FaceAt(100, 250, 40)}, {a}),
              ::testing::ElementsAre(0, -1));
}

TEST(SampleDepthTest, MedianOfValidDepthsInTheWindow) {
  cv::Mat mm(20, 20, CV_16UC1, cv::Scalar(0));
  mm.at<uint16_t>(10, 10) = 2000;
  mm.at<uint16_t>(10, 11) = 2100;
  mm.at<uint16_t>(11, 10) = 9000;  // background at the silhouette
  mm.at<uint16_t>(9, 9) = 2050;
  EXPECT_FLOAT_EQ(SampleDepth(mm, {10, 10}, 5), 2.1f);  // median of 2.0, 2.05, 2.1, 9.0 (upper)
  EXPECT_FLOAT_EQ(SampleDepth(mm, {10, 10}, 1), 2.0f);
  EXPECT_FLOAT_EQ(SampleDepth(mm, {2, 2}, 3), 0.0f);  // nothing valid
  cv::Mat m(20, 20, CV_32FC1, cv::Scalar(std::nanf("")));
  m.at<float>(5, 5) = 1.5f;
  EXPECT_FLOAT_EQ(SampleDepth(m, {5.3, 4.8}, 3), 1.5f);
  EXPECT_FLOAT_EQ(SampleDepth(m, {-50, -50}, 3), 0.0f);
}

// The crew photo with every role filled by its best model.
class ApolloPipelineTest : public ::testing::Test {
 protected:
  static config::PerceptionConfig FullConfig() {
    config::PerceptionConfig c;
    c.models_dir = "";
    c.face_detector.kind = config::FaceDetectorKind::kYuNet;
    c.face_detector.path = AssetModel("face_detection_yunet_2026may.onnx");
    c.face_embedder.kind = config::FaceEmbedderKind::kArcFace;
    c.face_embedder.path = FetchedModel("fr_feature.onnx");
    c.body_embedder.kind = config::BodyEmbedderKind::kOsnet;
    c.body_embedder.path = AssetModel("osnet_x0_25_msmt17.onnx");
    c.pose.kind = config::PoseEstimatorKind::kOpenPose;
    c.pose.path = AssetModel("tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb");
    return c;
  }
  // A camera whose intrinsics match the photo (600x471, the D455's field of view).
  static models::CameraConfig Camera(const cv::Mat& image) {
    models::CameraConfig camera = models::CameraConfig::PaperDefault();
    camera.intrinsics =
        models::Intrinsics::FromFov(image.cols, image.rows, 87.0 * kPi / 180, 58.0 * kPi / 180);
    return camera;
  }
  bool Present() {
    const config::PerceptionConfig c = FullConfig();
    for (const std::string& p : {c.face_detector.path, c.face_embedder.path, c.body_embedder.path,
                                 c.pose.path, AssetImage("tfpose_p3_apollo11_crew.jpg")}) {
      if (!FileExists(p)) {
        missing_ = p;
        return false;
      }
    }
    return true;
  }
  std::string missing_;
};

TEST_F(ApolloPipelineTest, PeopleWithFacesEmbeddingsAndPositions) {
  if (!Present()) GTEST_SKIP() << "missing " << missing_;
  const cv::Mat image = LoadPhoto("tfpose_p3_apollo11_crew.jpg");
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> pipeline =
      PerceptionPipeline::Create(FullConfig(), Camera(image));
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  EXPECT_EQ((*pipeline)->Describe(),
            "face_detector=yunet face_embedder=arcface pose=openpose body_embedder=osnet");

  // Depth: the three astronauts at 2.0, 3.0 and 2.5 m (vertical strips), the
  // strip edges between them.
  cv::Mat depth(image.size(), CV_16UC1, cv::Scalar(0));
  depth(cv::Rect(0, 0, 220, image.rows)).setTo(2000);
  depth(cv::Rect(220, 0, 160, image.rows)).setTo(3000);
  depth(cv::Rect(380, 0, image.cols - 380, image.rows)).setTo(2500);
  absl::StatusOr<PerceptionResult> r = (*pipeline)->Process(image, depth);
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_EQ(r->people.size(), 3u);
  ASSERT_EQ(r->faces.size(), 3u);

  const struct {
    double nose_x;
    double depth_m;
  } crew[] = {{150, 2.0}, {290, 3.0}, {440, 2.5}};
  for (const auto& who : crew) {
    const PersonObservation* person = nullptr;
    for (const PersonObservation& p : r->people) {
      const PoseKeypoint* nose = p.pose.Find(kNose);
      if (nose && std::abs(nose->pixel.x() - who.nose_x) < 40) person = &p;
    }
    ASSERT_NE(person, nullptr) << who.nose_x;
    // Its face, embedded.
    ASSERT_GE(person->face, 0) << who.nose_x;
    const FaceObservation& face = r->faces[person->face];
    EXPECT_EQ(&r->people[face.person], person);
    EXPECT_NEAR(face.face.box.x + face.face.box.width / 2, who.nose_x, 30);
    EXPECT_EQ(face.embedding.size(), 512u);
    EXPECT_EQ(person->body_embedding.size(), 512u);
    // 3-D: at its depth, on its side of the optical axis (x right in C).
    ASSERT_TRUE(person->position_C.has_value());
    EXPECT_NEAR(person->position_C->z(), who.depth_m, 1e-6);
    const double expected_x =
        (who.nose_x - image.cols / 2.0) * who.depth_m / Camera(image).intrinsics.fx;
    EXPECT_NEAR(person->position_C->x(), expected_x, 0.2);
    const Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig(person->cov_C);
    EXPECT_GT(eig.eigenvalues().minCoeff(), 0.0);
    ASSERT_TRUE(person->fix_R.has_value());
    EXPECT_NEAR(person->fix_R->ground_R.mean.x(), who.depth_m, 1e-6);  // R: x forward
    EXPECT_EQ(person->depth_m.size(), person->pose.keypoints.size());
  }
  // The three faces are three different people.
  for (size_t i = 0; i < r->faces.size(); ++i) {
    for (size_t j = i + 1; j < r->faces.size(); ++j) {
      const double dot = models::CosineSimilarity(r->faces[i].embedding, r->faces[j].embedding);
      std::cout << "apollo face cosine " << i << " vs " << j << ": " << dot << "\n";
      EXPECT_LT(dot, 0.4);
    }
  }
  const StageLatency& l = r->latency;
  std::cout << "apollo latency ms: face detect " << l.face_detect_ms << ", face embed "
            << l.face_embed_ms << ", pose " << l.pose_ms << ", body embed " << l.body_embed_ms
            << ", total " << l.total_ms << "\n";
  EXPECT_GT(l.face_detect_ms, 0.0);
  EXPECT_GT(l.pose_ms, 0.0);
  EXPECT_GE(l.total_ms, l.face_detect_ms + l.face_embed_ms + l.pose_ms + l.body_embed_ms - 1e-6);

  // As the engine's measurement.
  const PersonDetections d = ToPersonDetections(*r, absl::UnixEpoch(), 7);
  ASSERT_EQ(d.people.size(), 3u);
  EXPECT_EQ(d.frame, 7u);
  for (const PersonDetection& p : d.people) {
    EXPECT_EQ(p.face_embedding.size(), 512u);
    EXPECT_FALSE(p.keypoints.empty());
    for (const Keypoint& k : p.keypoints) EXPECT_GT(k.measurement.pixel_cov.determinant(), 0.0);
  }
}

TEST_F(ApolloPipelineTest, DepthInMetresGivesTheSamePositions) {
  if (!Present()) GTEST_SKIP() << "missing " << missing_;
  const cv::Mat image = LoadPhoto("tfpose_p3_apollo11_crew.jpg");
  config::PerceptionConfig c = FullConfig();
  c.face_detector.kind = config::FaceDetectorKind::kNone;
  c.face_embedder.kind = config::FaceEmbedderKind::kNone;
  c.body_embedder.kind = config::BodyEmbedderKind::kNone;
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> pipeline =
      PerceptionPipeline::Create(c, Camera(image));
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  const cv::Mat mm(image.size(), CV_16UC1, cv::Scalar(2750));
  const cv::Mat m(image.size(), CV_32FC1, cv::Scalar(2.75));
  absl::StatusOr<PerceptionResult> a = (*pipeline)->Process(image, mm);
  absl::StatusOr<PerceptionResult> b = (*pipeline)->Process(image, m);
  ASSERT_TRUE(a.ok() && b.ok());
  ASSERT_EQ(a->people.size(), b->people.size());
  for (size_t i = 0; i < a->people.size(); ++i) {
    ASSERT_TRUE(a->people[i].position_C && b->people[i].position_C);
    EXPECT_LT((*a->people[i].position_C - *b->people[i].position_C).norm(), 1e-5);
  }
  // Without depth: people, but no 3-D.
  absl::StatusOr<PerceptionResult> none = (*pipeline)->Process(image);
  ASSERT_TRUE(none.ok());
  ASSERT_FALSE(none->people.empty());
  EXPECT_FALSE(none->people[0].position_C.has_value());
  EXPECT_FALSE(none->people[0].fix_R.has_value());
}

TEST(PipelineInputTest, BadImagesAreInvalidArgument) {
  config::PerceptionConfig c;
  c.face_detector.kind = config::FaceDetectorKind::kNone;
  c.face_embedder.kind = config::FaceEmbedderKind::kNone;
  c.body_embedder.kind = config::BodyEmbedderKind::kHistogram;
  c.pose.kind = config::PoseEstimatorKind::kHog;
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> p =
      PerceptionPipeline::Create(c, models::CameraConfig::PaperDefault());
  ASSERT_TRUE(p.ok()) << p.status();
  const cv::Mat colour(480, 848, CV_8UC3, cv::Scalar(0, 0, 0));
  EXPECT_TRUE((*p)->Process(colour).ok());
  EXPECT_TRUE(absl::IsInvalidArgument((*p)->Process(cv::Mat()).status()));
  EXPECT_TRUE(absl::IsInvalidArgument((*p)->Process(cv::Mat(480, 848, CV_8UC1)).status()));
  // Depth of the wrong type or size; an image the intrinsics do not describe.
  EXPECT_TRUE(absl::IsInvalidArgument(
      (*p)->Process(colour, cv::Mat(480, 848, CV_8UC1, cv::Scalar(1))).status()));
  EXPECT_TRUE(absl::IsInvalidArgument(
      (*p)->Process(colour, cv::Mat(240, 424, CV_16UC1, cv::Scalar(1))).status()));
  const cv::Mat small(240, 424, CV_8UC3, cv::Scalar(0, 0, 0));
  const absl::Status s = (*p)->Process(small, cv::Mat(240, 424, CV_16UC1, cv::Scalar(1))).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(std::string(s.message()), ::testing::HasSubstr("intrinsics"));
}

TEST(HogPipelineTest, FallbacksFindAPedestrian) {
  TETHER_SKIP_IF_MISSING(AssetImage("reid_epfl_campus_001_00.jpg"));
  // The EPFL pedestrian (the HOG detector's own domain: an upright walker),
  // pasted into an 848x480 frame at two sizes: 256 px tall, and 410 px (most
  // of the frame's height, as the operator at about 2 m).
  const cv::Mat pedestrian = LoadPhoto("reid_epfl_campus_001_00.jpg");
  config::PerceptionConfig c;
  c.face_detector.kind = config::FaceDetectorKind::kNone;
  c.face_embedder.kind = config::FaceEmbedderKind::kNone;
  c.body_embedder.kind = config::BodyEmbedderKind::kHistogram;
  c.pose.kind = config::PoseEstimatorKind::kHog;
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> p =
      PerceptionPipeline::Create(c, models::CameraConfig::PaperDefault());
  ASSERT_TRUE(p.ok()) << p.status();
  for (double scale : {1.0, 1.6}) {
    cv::Mat crop;
    cv::resize(pedestrian, crop, cv::Size(), scale, scale, cv::INTER_LINEAR);
    cv::Mat frame(480, 848, CV_8UC3, cv::Scalar(120, 120, 120));
    const cv::Point origin(300, (480 - crop.rows) / 2);
    crop.copyTo(frame(cv::Rect(origin, crop.size())));
    absl::StatusOr<PerceptionResult> r = (*p)->Process(frame);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ(r->people.size(), 1u) << scale;
    const PersonObservation& person = r->people[0];
    // Head (read off the crop at (60, 38)) near the approximated nose, within
    // three of its (large) sigmas; the shoulders below it.
    const cv::Point2f head(static_cast<float>(origin.x + 60 * scale),
                           static_cast<float>(origin.y + 38 * scale));
    EXPECT_TRUE(person.pose.box.contains(head));
    const PoseKeypoint* nose = person.pose.Find(kNose);
    ASSERT_NE(nose, nullptr);
    const double sigma = std::sqrt(nose->cov(0, 0));
    std::cout << "hog x" << scale << ": box " << person.pose.box << " score " << person.pose.score
              << ", nose " << nose->pixel.transpose() << " sigma " << sigma << " px, head " << head
              << "\n";
    EXPECT_LT(std::hypot(nose->pixel.x() - head.x, nose->pixel.y() - head.y), 3 * sigma);
    EXPECT_GT(person.pose.Find(kRShoulder)->pixel.y(), nose->pixel.y());
    EXPECT_LT(person.pose.Find(kRShoulder)->pixel.x(), person.pose.Find(kLShoulder)->pixel.x());
    EXPECT_EQ(person.body_embedding.size(),
              static_cast<size_t>(kHistogramStripes * kHistogramBinsPerStripe));
  }
}

}  // namespace
}  // namespace tether::perception
