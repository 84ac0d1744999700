// Face detectors on the real photos: each detector finds the faces where they
// are. Expected boxes were read off the photos by hand (face centre and
// roughly the face's size); detectors differ in how much forehead and chin
// they include, so the checks allow a third of the face size.

#include "server/perception/face_detector.h"

#include <cmath>
#include <iostream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/dnn.hpp"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

using testing::LoadPhoto;

struct ExpectedFace {
  cv::Point2f centre;  // [px]
  float size;          // face width [px], roughly
};

struct DetectorCase {
  config::FaceDetectorKind kind;
  std::string name;
  std::string path;  // the model file
  bool finds_small_faces = true;
};

std::vector<DetectorCase> Detectors() {
  return {
      {config::FaceDetectorKind::kYuNet, "yunet", AssetModel("face_detection_yunet_2026may.onnx")},
      {config::FaceDetectorKind::kBlazeFace, "blazeface",
       FetchedModel("face_detection_front_128x128_barracuda.onnx"), /*finds_small_faces=*/false},
      {config::FaceDetectorKind::kRfb320, "rfb320", FetchedModel("fr_detect.onnx")},
  };
}

class FaceDetectorPhotoTest : public ::testing::TestWithParam<DetectorCase> {
 protected:
  // Builds the detector or skips when its model is absent.
  std::unique_ptr<FaceDetector> Make() {
    const DetectorCase& c = GetParam();
    if (!FileExists(c.path)) return nullptr;
    config::FaceDetectorConfig config;
    config.kind = c.kind;
    config.path = c.path;
    config.landmark_path = FetchedModel("fr_landmark.onnx");
    absl::StatusOr<std::unique_ptr<FaceDetector>> d = CreateFaceDetector(config, "");
    EXPECT_TRUE(d.ok()) << d.status();
    return d.ok() ? *std::move(d) : nullptr;
  }

  // Detects in the photo and checks one face per expected face, matched by
  // centre; prints what was found.
  void ExpectFaces(const std::string& photo, const std::vector<ExpectedFace>& expected) {
    const cv::Mat image = LoadPhoto(photo);
    ASSERT_FALSE(image.empty()) << photo;
    std::unique_ptr<FaceDetector> detector = Make();
    ASSERT_NE(detector, nullptr);
    absl::StatusOr<std::vector<Face>> faces = detector->Detect(image);
    ASSERT_TRUE(faces.ok()) << faces.status();
    for (const Face& f : *faces) {
      std::cout << GetParam().name << " " << photo << ": box (" << f.box.x << ", " << f.box.y
                << ", " << f.box.width << " x " << f.box.height << ") score " << f.score
                << " eyes (" << f.landmarks[0] << ", " << f.landmarks[1] << ") nose "
                << f.landmarks[2] << " mouth (" << f.landmarks[3] << ", " << f.landmarks[4]
                << ")\n";
    }
    // Every face found is a real one.
    for (const Face& f : *faces) {
      const cv::Point2f c(f.box.x + 0.5f * f.box.width, f.box.y + 0.5f * f.box.height);
      bool real = false;
      for (const ExpectedFace& e : expected) {
        real = real || std::hypot(c.x - e.centre.x, c.y - e.centre.y) < e.size / 3;
      }
      EXPECT_TRUE(real) << photo << ": a face where there is none: " << f.box;
    }
    if (faces->size() < expected.size() && !GetParam().finds_small_faces) {
      // blazeface (front) is a short-range model: the image is letterboxed
      // to 128x128, so a face under about a tenth of the photo's long side
      // is a few pixels to it (docs/perception.md).
      std::cout << GetParam().name << " " << photo << ": " << faces->size() << " of "
                << expected.size() << " faces (short-range model)\n";
      return;
    }
    ASSERT_EQ(faces->size(), expected.size()) << photo;
    for (const ExpectedFace& e : expected) {
      const Face* match = nullptr;
      for (const Face& f : *faces) {
        const cv::Point2f c(f.box.x + 0.5f * f.box.width, f.box.y + 0.5f * f.box.height);
        if (std::hypot(c.x - e.centre.x, c.y - e.centre.y) < e.size / 3) match = &f;
      }
      ASSERT_NE(match, nullptr) << photo << ": no face near " << e.centre;
      EXPECT_NEAR(match->box.width, e.size, e.size / 2) << photo;
      EXPECT_GT(match->score, 0.6f);
      // Landmarks in anatomical order inside the box: eyes above the nose
      // above the mouth, the image-left ones left.
      const FaceLandmarks& l = match->landmarks;
      EXPECT_LT(l[0].x, l[1].x);
      EXPECT_LT(l[3].x, l[4].x);
      EXPECT_LT(std::max(l[0].y, l[1].y), l[2].y);
      EXPECT_LT(l[2].y, std::min(l[3].y, l[4].y));
      for (const cv::Point2f& p : l) {
        EXPECT_TRUE(match->box.contains(p) ||
                    std::hypot(p.x - e.centre.x, p.y - e.centre.y) < e.size * 0.6)
            << p;
      }
    }
  }
};

TEST_P(FaceDetectorPhotoTest, TwoPeople) {
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(AssetImage("facerec_two_people.jpg"));
  // Obama on the left, Biden on the right.
  ExpectFaces("facerec_two_people.jpg", {{{310, 130}, 155}, {{860, 130}, 180}});
}

TEST_P(FaceDetectorPhotoTest, Obama) {
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(AssetImage("facerec_obama.jpg"));
  ExpectFaces("facerec_obama.jpg", {{{490, 255}, 280}});
}

TEST_P(FaceDetectorPhotoTest, ApolloCrew) {
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(AssetImage("tfpose_p3_apollo11_crew.jpg"));
  ExpectFaces("tfpose_p3_apollo11_crew.jpg",
              {{{145, 185}, 55}, {{290, 105}, 50}, {{440, 190}, 55}});
}

TEST_P(FaceDetectorPhotoTest, TurnedFaces) {
  // Faces turned about 45 degrees (a man in a beanie) and nearly in profile
  // (a woman lifting a dumbbell); rfb320 also scores the dumbbell 0.64, below
  // its default threshold.
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(AssetImage("pexels-barbara-olsen-7869592.jpg"));
  TETHER_SKIP_IF_MISSING(AssetImage("pexels-the-lazy-artist-gallery-2247179.jpg"));
  ExpectFaces("pexels-barbara-olsen-7869592.jpg", {{{565, 193}, 140}});
  ExpectFaces("pexels-the-lazy-artist-gallery-2247179.jpg", {{{828, 400}, 270}});
}

TEST_P(FaceDetectorPhotoTest, ApolloCrewCloseUps) {
  TETHER_SKIP_IF_MISSING(GetParam().path);
  TETHER_SKIP_IF_MISSING(AssetImage("tfpose_p3_apollo11_crew.jpg"));
  // Each astronaut's head in a 160x160 crop: in range for every detector.
  const cv::Mat image = LoadPhoto("tfpose_p3_apollo11_crew.jpg");
  std::unique_ptr<FaceDetector> detector = Make();
  ASSERT_NE(detector, nullptr);
  for (const cv::Point2f centre :
       {cv::Point2f(150, 195), cv::Point2f(290, 108), cv::Point2f(440, 203)}) {
    const cv::Rect roi(static_cast<int>(centre.x) - 80, static_cast<int>(centre.y) - 80, 160, 160);
    absl::StatusOr<std::vector<Face>> faces = detector->Detect(image(roi).clone());
    ASSERT_TRUE(faces.ok()) << faces.status();
    ASSERT_EQ(faces->size(), 1u) << "crop at " << centre;
    const cv::Rect2f& b = faces->front().box;
    EXPECT_NEAR(b.x + b.width / 2, 80, 20) << centre;
    EXPECT_NEAR(b.y + b.height / 2, 80, 20) << centre;
  }
}

TEST(Rfb320LayoutTest, DetectionsLieOnTheirPriors) {
  // The export decodes its boxes in the graph; its rows must still follow the
  // prior layout: a confident face's box holds its own prior's centre.
  const std::string model = FetchedModel("fr_detect.onnx");
  TETHER_SKIP_IF_MISSING(model);
  TETHER_SKIP_IF_MISSING(AssetImage("facerec_two_people.jpg"));
  cv::dnn::Net net = cv::dnn::readNet(model);
  net.setInput(cv::dnn::blobFromImage(LoadPhoto("facerec_two_people.jpg"), 1.0 / 128,
                                      cv::Size(320, 240), cv::Scalar(127, 127, 127), true));
  std::vector<cv::Mat> out;
  net.forward(out, std::vector<cv::String>{"scores", "boxes"});
  const cv::Mat scores = out[0].reshape(1, 4420);
  const cv::Mat boxes = out[1].reshape(1, 4420);
  const std::vector<cv::Rect2f> priors = Rfb320Priors();
  int confident = 0;
  for (int i = 0; i < 4420; ++i) {
    if (scores.at<float>(i, 1) < 0.9f) continue;
    ++confident;
    const float* b = boxes.ptr<float>(i);
    EXPECT_TRUE(priors[i].x > b[0] && priors[i].x < b[2] && priors[i].y > b[1] &&
                priors[i].y < b[3])
        << "row " << i << ": prior (" << priors[i].x << ", " << priors[i].y << ") box [" << b[0]
        << ", " << b[1] << ", " << b[2] << ", " << b[3] << "]";
  }
  EXPECT_GT(confident, 2);
}

INSTANTIATE_TEST_SUITE_P(AllDetectors, FaceDetectorPhotoTest, ::testing::ValuesIn(Detectors()),
                         [](const ::testing::TestParamInfo<DetectorCase>& test_info) {
                           return test_info.param.name;
                         });

}  // namespace
}  // namespace tether::perception
