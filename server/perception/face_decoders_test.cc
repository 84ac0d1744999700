// Face detector decoders on synthetic network outputs: anchors and priors,
// box and landmark decoding, non-maximum suppression, landmark reductions.

#include <cmath>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/perception/face_detector.h"
#include "server/perception/image_util.h"

namespace tether::perception {
namespace {

TEST(SuppressOverlapsTest, KeepsTheBestOfOverlappingBoxes) {
  Face a, b, c;
  a.box = {0, 0, 10, 10};
  a.score = 0.7f;
  b.box = {1, 1, 10, 10};  // IoU with a: 81 / 119 = 0.68
  b.score = 0.9f;
  c.box = {30, 30, 10, 10};
  c.score = 0.5f;
  EXPECT_NEAR(IntersectionOverUnion(a.box, b.box), 81.0f / 119.0f, 1e-6);
  const std::vector<Face> kept = SuppressOverlaps({a, b, c}, 0.3f);
  ASSERT_EQ(kept.size(), 2u);
  EXPECT_FLOAT_EQ(kept[0].score, 0.9f);
  EXPECT_FLOAT_EQ(kept[1].score, 0.5f);
  EXPECT_EQ(SuppressOverlaps({a, b, c}, 0.7f).size(), 3u);
}

TEST(YuNetDecodeTest, DecodesOneCell) {
  const cv::Size input(64, 32);
  std::vector<std::string> names = YuNetOutputNames();
  ASSERT_EQ(names.size(), 12u);
  EXPECT_EQ(names[0], "cls_8");
  EXPECT_EQ(names[11], "kps_32");
  // Zeros everywhere except stride 8, cell (row 1, col 3).
  std::vector<cv::Mat> out;
  const int channels[4] = {1, 1, 4, 10};
  for (int kind = 0; kind < 4; ++kind) {
    for (int s : {8, 16, 32}) {
      const int dims[3] = {1, (input.width / s) * (input.height / s), channels[kind]};
      out.emplace_back(3, dims, CV_32F, cv::Scalar(0));
    }
  }
  const int idx = 1 * (64 / 8) + 3;
  out[0].ptr<float>()[idx] = 0.81f;  // cls
  out[3].ptr<float>()[idx] = 1.0f;   // obj -> score sqrt(0.81) = 0.9
  float* bbox = out[6].ptr<float>() + 4 * idx;
  bbox[0] = 0.5f;
  bbox[1] = 0.25f;
  bbox[2] = std::log(2.0f);  // w = 2 strides
  bbox[3] = std::log(3.0f);
  float* kps = out[9].ptr<float>() + 10 * idx;
  for (int k = 0; k < 5; ++k) {
    kps[2 * k] = 0.1f * k;
    kps[2 * k + 1] = -0.1f * k;
  }
  const std::vector<Face> faces = DecodeYuNet(out, input, 0.5f);
  ASSERT_EQ(faces.size(), 1u);
  const Face& f = faces[0];
  EXPECT_NEAR(f.score, 0.9f, 1e-6);
  // Centre ((3 + 0.5) 8, (1 + 0.25) 8) = (28, 10), size 16 x 24.
  EXPECT_NEAR(f.box.x, 28 - 8, 1e-4);
  EXPECT_NEAR(f.box.y, 10 - 12, 1e-4);
  EXPECT_NEAR(f.box.width, 16, 1e-4);
  EXPECT_NEAR(f.box.height, 24, 1e-4);
  EXPECT_NEAR(f.landmarks[2].x, (3 + 0.2f) * 8, 1e-4);
  EXPECT_NEAR(f.landmarks[2].y, (1 - 0.2f) * 8, 1e-4);
  EXPECT_TRUE(DecodeYuNet(out, input, 0.95f).empty());
}

TEST(BlazeFaceTest, AnchorsFollowTheTwoLayers) {
  const std::vector<cv::Point2f> anchors = BlazeFaceAnchors();
  ASSERT_EQ(anchors.size(), 896u);
  // Layer 1: 16 x 16 cells, 2 anchors each, row-major.
  EXPECT_FLOAT_EQ(anchors[0].x, 0.5f / 16);
  EXPECT_FLOAT_EQ(anchors[1].x, 0.5f / 16);
  EXPECT_FLOAT_EQ(anchors[2].x, 1.5f / 16);
  EXPECT_FLOAT_EQ(anchors[32].y, 1.5f / 16);
  // Layer 2: 8 x 8 cells, 6 anchors each.
  EXPECT_FLOAT_EQ(anchors[512].x, 0.5f / 8);
  EXPECT_FLOAT_EQ(anchors[517].x, 0.5f / 8);
  EXPECT_FLOAT_EQ(anchors[518].x, 1.5f / 8);
  EXPECT_FLOAT_EQ(anchors[895].x, 7.5f / 8);
  EXPECT_FLOAT_EQ(anchors[895].y, 7.5f / 8);
}

TEST(BlazeFaceTest, DecodesBoxAndKeypointsRelativeToTheAnchor) {
  cv::Mat logits(896, 1, CV_32F, cv::Scalar(-10));
  cv::Mat reg(896, 16, CV_32F, cv::Scalar(0));
  const int i = 600;           // layer 2
  logits.at<float>(i) = 3.0f;  // sigmoid 0.9526
  const cv::Point2f anchor = BlazeFaceAnchors()[i] * 128.0f;
  float* r = reg.ptr<float>(i);
  r[0] = 2;  // centre offset
  r[1] = -1;
  r[2] = 40;  // w, h
  r[3] = 44;
  const float kp[12] = {-10, -8, 10, -8, 0, 2, 0, 12, -18, -4, 18, -4};
  std::copy(kp, kp + 12, r + 4);
  const std::vector<Face> faces = DecodeBlazeFace(logits, reg, 128, 0.75f);
  ASSERT_EQ(faces.size(), 1u);
  EXPECT_NEAR(faces[0].score, 1.0 / (1.0 + std::exp(-3.0)), 1e-6);
  EXPECT_NEAR(faces[0].box.x + faces[0].box.width / 2, anchor.x + 2, 1e-4);
  EXPECT_NEAR(faces[0].box.y + faces[0].box.height / 2, anchor.y - 1, 1e-4);
  EXPECT_NEAR(faces[0].box.width, 40, 1e-4);
  EXPECT_NEAR(faces[0].landmarks[0].x, anchor.x - 10, 1e-4);  // right eye, image left
  EXPECT_NEAR(faces[0].landmarks[2].y, anchor.y + 2, 1e-4);   // nose
}

TEST(BlazeFaceTest, MouthCentreSplitsAlongTheEyeLine) {
  // Eyes 20 px apart, tilted 90 degrees (face on its side): the mouth corners
  // lie along the same direction, 29.18 / 35.24 x 20 px apart.
  const std::array<cv::Point2f, 6> kp = {cv::Point2f(50, 40), cv::Point2f(50, 60),
                                         cv::Point2f(40, 50), cv::Point2f(30, 50),
                                         cv::Point2f(45, 30), cv::Point2f(45, 70)};
  const FaceLandmarks l = BlazeFaceToFiveLandmarks(kp);
  EXPECT_EQ(l[0], kp[0]);
  EXPECT_EQ(l[1], kp[1]);
  EXPECT_EQ(l[2], kp[2]);
  const float half = 0.5f * 20.0f * 29.18f / 35.24f;
  EXPECT_NEAR(l[3].x, 30, 1e-4);
  EXPECT_NEAR(l[3].y, 50 - half, 1e-4);
  EXPECT_NEAR(l[4].y, 50 + half, 1e-4);
}

TEST(Rfb320Test, PriorsMatchTheNetwork) {
  const std::vector<cv::Rect2f> priors = Rfb320Priors();
  ASSERT_EQ(priors.size(), 4420u);  // = the network's score rows
  // First: stride 8, cell (0, 0), size 10 px.
  EXPECT_FLOAT_EQ(priors[0].x, 4.0f / 320);
  EXPECT_FLOAT_EQ(priors[0].y, 4.0f / 240);
  EXPECT_FLOAT_EQ(priors[0].width, 10.0f / 320);
  EXPECT_FLOAT_EQ(priors[2].width, 24.0f / 320);
  // Stride 16 starts after 40 x 30 x 3.
  EXPECT_FLOAT_EQ(priors[3600].x, 8.0f / 320);
  EXPECT_FLOAT_EQ(priors[3600].width, 32.0f / 320);
  // Last: stride 64, cell (row 3, col 4) of 5 x 4, size 256.
  EXPECT_FLOAT_EQ(priors[4419].x, 4.5f * 64 / 320);
  EXPECT_FLOAT_EQ(priors[4419].y, 3.5f * 64 / 240);
  EXPECT_FLOAT_EQ(priors[4419].width, 256.0f / 320);
}

TEST(Rfb320Test, DecodesScoresAndCorners) {
  cv::Mat scores(4420, 2, CV_32F, cv::Scalar(0));
  cv::Mat boxes(4420, 4, CV_32F, cv::Scalar(0));
  scores.at<float>(10, 1) = 0.95f;
  boxes.at<float>(10, 0) = 0.1f;
  boxes.at<float>(10, 1) = 0.2f;
  boxes.at<float>(10, 2) = 0.3f;
  boxes.at<float>(10, 3) = 0.5f;
  scores.at<float>(11, 1) = 0.99f;  // degenerate box: dropped
  const std::vector<Face> faces = DecodeRfb320(scores, boxes, 0.6f);
  ASSERT_EQ(faces.size(), 1u);
  EXPECT_NEAR(faces[0].box.width, 0.2f, 1e-6);
  EXPECT_NEAR(faces[0].box.height, 0.3f, 1e-6);
}

TEST(SixtyEightPointsTest, ReducesToEyeCentresNoseAndMouthCorners) {
  std::vector<cv::Point2f> p(68, cv::Point2f(0, 0));
  for (int i : {37, 38, 40, 41}) p[i] = cv::Point2f(30 + (i % 2), 40);
  for (int i : {43, 44, 46, 47}) p[i] = cv::Point2f(70, 41);
  p[30] = {50, 60};
  p[48] = {34, 80};
  p[60] = {36, 80};
  p[54] = {66, 82};
  p[64] = {64, 82};
  const FaceLandmarks l = SixtyEightToFiveLandmarks(p);
  EXPECT_NEAR(l[0].x, 30.5f, 1e-5);
  EXPECT_NEAR(l[1].y, 41.0f, 1e-5);
  EXPECT_EQ(l[2], cv::Point2f(50, 60));
  EXPECT_NEAR(l[3].x, 35.0f, 1e-5);
  EXPECT_NEAR(l[4].x, 65.0f, 1e-5);
}

TEST(LetterboxTest, MapsBackToTheImage) {
  const cv::Mat image(480, 848, CV_8UC3, cv::Scalar(10, 20, 30));
  Letterbox box;
  const cv::Mat out = LetterboxInto(image, cv::Size(128, 128), /*centre=*/true, &box);
  ASSERT_EQ(out.size(), cv::Size(128, 128));
  EXPECT_NEAR(box.scale, 128.0 / 848, 1e-9);
  // 848x480 -> 128x72, centred: 28 px of padding above.
  EXPECT_FLOAT_EQ(box.offset.y, 28.0f);
  EXPECT_EQ(out.at<cv::Vec3b>(0, 64), cv::Vec3b(0, 0, 0));
  EXPECT_EQ(out.at<cv::Vec3b>(64, 64), cv::Vec3b(10, 20, 30));
  const cv::Point2f p = box.ToImage(cv::Point2f(64, 64));
  EXPECT_NEAR(p.x, 424.0, 1e-3);
  EXPECT_NEAR(p.y, 36.0 / box.scale, 1e-3);
}

}  // namespace
}  // namespace tether::perception
