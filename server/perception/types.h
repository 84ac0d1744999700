#pragma once
// Plain results of the perception stages (docs/perception.md). Image
// coordinates are pixels of the colour image handed to the stage, with pixel
// centres at integer coordinates (OpenCV's convention); covariances are over
// (column, row) in px^2.

#include <array>
#include <vector>

#include "Eigen/Core"
#include "opencv2/core.hpp"

namespace tether::perception {

// Five facial landmarks in the order of the ArcFace template: the eye on the
// image's left (the subject's right eye), the other eye, the nose tip, the
// mouth corner on the image's left, the other mouth corner.
inline constexpr int kFaceLandmarks = 5;
using FaceLandmarks = std::array<cv::Point2f, kFaceLandmarks>;

struct Face {
  cv::Rect2f box;  // [px]
  FaceLandmarks landmarks{};
  float score = 0.0f;  // detector confidence in [0, 1]
};

// COCO-18 keypoints (OpenPose order, as in server/measurements/measurements.h):
// 0 nose, 1 neck, 2 r-shoulder, 3 r-elbow, 4 r-wrist, 5 l-shoulder, 6 l-elbow,
// 7 l-wrist, 8 r-hip, 9 r-knee, 10 r-ankle, 11 l-hip, 12 l-knee, 13 l-ankle,
// 14 r-eye, 15 l-eye, 16 r-ear, 17 l-ear ("r" is the subject's right).
inline constexpr int kCocoParts = 18;
enum CocoPart {
  kNose = 0,
  kNeck,
  kRShoulder,
  kRElbow,
  kRWrist,
  kLShoulder,
  kLElbow,
  kLWrist,
  kRHip,
  kRKnee,
  kRAnkle,
  kLHip,
  kLKnee,
  kLAnkle,
  kREye,
  kLEye,
  kREar,
  kLEar,
};
const char* CocoPartName(int part);

// One keypoint: where it is and how well it is known.
struct PoseKeypoint {
  int part = 0;
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();    // (c, r) [px]
  Eigen::Matrix2d cov = Eigen::Matrix2d::Identity();  // [px^2], positive definite
  double score = 0.0;  // heat-map peak (openpose) or detector confidence (hog)
};

// One person found by a pose estimator: the keypoints it found (each part at
// most once, sorted by part) and a bounding box.
struct PoseDetection {
  std::vector<PoseKeypoint> keypoints;
  cv::Rect2f box;  // [px]
  double score = 0.0;

  // The keypoint of `part`, or null.
  const PoseKeypoint* Find(int part) const;
};

}  // namespace tether::perception
