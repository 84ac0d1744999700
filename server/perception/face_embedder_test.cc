// Face alignment and embedding: the similarity transform on synthetic points,
// and same- versus different-person cosine similarity on the real photos.

#include "server/perception/face_embedder.h"

#include <cmath>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "server/models/similarity.h"
#include "server/perception/face_detector.h"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

using testing::LoadPhoto;

TEST(EstimateSimilarityTest, RecoversAKnownTransform) {
  // dst = s R(theta) src + t with s = 0.4, theta = 20 deg, t = (-30, 12).
  const double s = 0.4, theta = 20.0 * 3.14159265358979 / 180.0;
  const double a = s * std::cos(theta), b = s * std::sin(theta);
  FaceLandmarks src = {cv::Point2f(310, 200), cv::Point2f(400, 190), cv::Point2f(350, 260),
                       cv::Point2f(320, 310), cv::Point2f(395, 305)};
  FaceLandmarks dst;
  for (int i = 0; i < kFaceLandmarks; ++i) {
    dst[i] = cv::Point2f(static_cast<float>(a * src[i].x - b * src[i].y - 30),
                         static_cast<float>(b * src[i].x + a * src[i].y + 12));
  }
  const cv::Matx23d M = EstimateSimilarity(src, dst);
  EXPECT_NEAR(M(0, 0), a, 1e-6);
  EXPECT_NEAR(M(0, 1), -b, 1e-6);
  EXPECT_NEAR(M(1, 0), b, 1e-6);
  EXPECT_NEAR(M(1, 1), a, 1e-6);
  EXPECT_NEAR(M(0, 2), -30, 1e-3);
  EXPECT_NEAR(M(1, 2), 12, 1e-3);
}

TEST(EstimateSimilarityTest, IsTheLeastSquaresFitForNoisyPoints) {
  // Perturbing the fit in any parameter must not lower the squared error.
  const FaceLandmarks& to = ArcFaceTemplate();
  const FaceLandmarks from = {cv::Point2f(100, 100), cv::Point2f(190, 104), cv::Point2f(150, 150),
                              cv::Point2f(112, 198), cv::Point2f(180, 205)};
  const cv::Matx23d M = EstimateSimilarity(from, to);
  auto error = [&](double a, double b, double tx, double ty) {
    double e = 0.0;
    for (int i = 0; i < kFaceLandmarks; ++i) {
      const double x = a * from[i].x - b * from[i].y + tx - to[i].x;
      const double y = b * from[i].x + a * from[i].y + ty - to[i].y;
      e += x * x + y * y;
    }
    return e;
  };
  const double best = error(M(0, 0), M(1, 0), M(0, 2), M(1, 2));
  for (double d : {-1e-3, 1e-3}) {
    EXPECT_LE(best, error(M(0, 0) + d, M(1, 0), M(0, 2), M(1, 2)));
    EXPECT_LE(best, error(M(0, 0), M(1, 0) + d, M(0, 2), M(1, 2)));
    EXPECT_LE(best, error(M(0, 0), M(1, 0), M(0, 2) + d, M(1, 2)));
    EXPECT_LE(best, error(M(0, 0), M(1, 0), M(0, 2), M(1, 2) + d));
  }
}

TEST(AlignFaceTest, PutsTheLandmarksOnTheTemplate) {
  // A synthetic image with dots at the landmarks: after alignment the dots
  // are at the template's points.
  cv::Mat image(400, 400, CV_8UC3, cv::Scalar(0, 0, 0));
  const FaceLandmarks face = {cv::Point2f(150, 160), cv::Point2f(250, 150), cv::Point2f(205, 210),
                              cv::Point2f(165, 265), cv::Point2f(245, 258)};
  for (const cv::Point2f& p : face) cv::circle(image, p, 3, cv::Scalar(255, 255, 255), -1);
  const cv::Mat crop = AlignFace(image, face);
  ASSERT_EQ(crop.size(), cv::Size(kFaceCropSize, kFaceCropSize));
  const cv::Matx23d M = EstimateSimilarity(face, ArcFaceTemplate());
  for (int i = 0; i < kFaceLandmarks; ++i) {
    const cv::Point2f mapped(
        static_cast<float>(M(0, 0) * face[i].x + M(0, 1) * face[i].y + M(0, 2)),
        static_cast<float>(M(1, 0) * face[i].x + M(1, 1) * face[i].y + M(1, 2)));
    // The fit is not exact (the face is not a scaled template), but close.
    EXPECT_LT(cv::norm(mapped - ArcFaceTemplate()[i]), 4.0) << i;
    const cv::Point px(static_cast<int>(std::lround(mapped.x)),
                       static_cast<int>(std::lround(mapped.y)));
    EXPECT_GT(crop.at<cv::Vec3b>(px)[0], 100) << "no dot at landmark " << i;
  }
}

// Faces of the photos, detected (and landmarked) by each detector, embedded
// with fr_feature.onnx.
struct DetectorModel {
  config::FaceDetectorKind kind;
  const char* name;
  std::string path;
};

class FaceSimilarityTest : public ::testing::TestWithParam<DetectorModel> {
 protected:
  void SetUp() override { embedder_path_ = FetchedModel("fr_feature.onnx"); }

  // Embedding of the face nearest `near` (or the best face) in the photo.
  std::vector<float> Embed(const std::string& photo, cv::Point2f near = {-1, -1}) {
    const cv::Mat image = LoadPhoto(photo);
    EXPECT_FALSE(image.empty()) << photo;
    if (image.empty()) return {};
    absl::StatusOr<std::vector<Face>> faces = detector_->Detect(image);
    EXPECT_TRUE(faces.ok()) << faces.status();
    if (!faces.ok() || faces->empty()) {
      ADD_FAILURE() << "no face in " << photo;
      return {};
    }
    const Face* best = &faces->front();
    double best_d = 1e300;
    for (const Face& f : *faces) {
      const double d =
          cv::norm(cv::Point2f(f.box.x + f.box.width / 2, f.box.y + f.box.height / 2) - near);
      if (near.x >= 0 && d < best_d) {
        best_d = d;
        best = &f;
      }
    }
    absl::StatusOr<std::vector<float>> e = embedder_->Embed(image, best->landmarks);
    EXPECT_TRUE(e.ok()) << e.status();
    return e.ok() ? *e : std::vector<float>();
  }

  void Load() {
    config::FaceDetectorConfig d;
    d.kind = GetParam().kind;
    d.path = GetParam().path;
    d.landmark_path = FetchedModel("fr_landmark.onnx");
    absl::StatusOr<std::unique_ptr<FaceDetector>> detector = CreateFaceDetector(d, "");
    ASSERT_TRUE(detector.ok()) << detector.status();
    detector_ = *std::move(detector);
    config::FaceEmbedderConfig e;
    e.kind = config::FaceEmbedderKind::kArcFace;
    e.path = embedder_path_;
    absl::StatusOr<std::unique_ptr<FaceEmbedder>> embedder = CreateFaceEmbedder(e, "");
    ASSERT_TRUE(embedder.ok()) << embedder.status();
    embedder_ = *std::move(embedder);
  }

  std::string embedder_path_;
  std::unique_ptr<FaceDetector> detector_;
  std::unique_ptr<FaceEmbedder> embedder_;
};

TEST_P(FaceSimilarityTest, SamePersonHighDifferentPersonLow) {
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(embedder_path_);
  for (const char* photo :
       {"facerec_obama.jpg", "facerec_obama3.jpg", "facerec_biden.jpg", "facerec_two_people.jpg"}) {
    TETHER_SKIP_IF_MISSING(AssetImage(photo));
  }
  ASSERT_NO_FATAL_FAILURE(Load());
  std::map<std::string, std::vector<float>> e;
  e["obama"] = Embed("facerec_obama.jpg");
  e["obama3"] = Embed("facerec_obama3.jpg");
  e["biden"] = Embed("facerec_biden.jpg");
  e["two_people_obama"] = Embed("facerec_two_people.jpg", {310, 130});
  e["two_people_biden"] = Embed("facerec_two_people.jpg", {860, 130});
  for (const auto& [name, v] : e) {
    ASSERT_EQ(v.size(), static_cast<size_t>(kFaceEmbeddingSize)) << name;
    double norm = 0.0;
    for (float x : v) norm += x * x;
    EXPECT_NEAR(norm, 1.0, 1e-5) << name << " is not L2-normalised";
  }
  auto sim = [&](const char* a, const char* b) {
    const double s = models::CosineSimilarity(e[a], e[b]);
    std::cout << GetParam().name << " landmarks, face cosine " << a << " vs " << b << ": " << s
              << "\n";
    return s;
  };
  // facerec_two_people.jpg is a collage of crops of facerec_obama3.jpg and
  // facerec_biden.jpg (normalised cross-correlation 0.97 at scale 0.55), so
  // those pairs are the same pixels rescaled: a check of the alignment, not of
  // recognition. The independent same-person pairs are obama vs the others.
  const double rescaled[] = {sim("obama3", "two_people_obama"), sim("biden", "two_people_biden")};
  const double same[] = {sim("obama", "obama3"), sim("obama", "two_people_obama")};
  const double different[] = {sim("obama", "biden"),
                              sim("obama3", "biden"),
                              sim("two_people_obama", "two_people_biden"),
                              sim("obama", "two_people_biden"),
                              sim("obama3", "two_people_biden"),
                              sim("biden", "two_people_obama")};
  for (double s : rescaled) EXPECT_GT(s, 0.85);
  double min_same = 1.0, max_different = -1.0;
  for (double s : same) min_same = std::min(min_same, s);
  for (double s : different) max_different = std::max(max_different, s);
  // Clearly separated, with room for a threshold between them.
  EXPECT_GT(min_same, 0.5);
  EXPECT_LT(max_different, 0.3);
  EXPECT_GT(min_same - max_different, 0.3);
}

INSTANTIATE_TEST_SUITE_P(
    AllDetectors, FaceSimilarityTest,
    ::testing::Values(DetectorModel{config::FaceDetectorKind::kYuNet, "yunet",
                                    AssetModel("face_detection_yunet_2026may.onnx")},
                      DetectorModel{config::FaceDetectorKind::kRfb320, "rfb320",
                                    FetchedModel("fr_detect.onnx")},
                      DetectorModel{config::FaceDetectorKind::kBlazeFace, "blazeface",
                                    FetchedModel("face_detection_front_128x128_barracuda.onnx")}),
    [](const ::testing::TestParamInfo<DetectorModel>& test_info) {
      return std::string(test_info.param.name);
    });

}  // namespace
}  // namespace tether::perception
