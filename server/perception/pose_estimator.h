#pragma once
// Pose estimation (perception.pose): people with COCO-18 keypoints, each with a
// pixel covariance, and a body box.
//
//   openpose   tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb
//              (tf-pose-estimation MobileNetV2 small). Input "image", given as
//              blobFromImage(bgr, 1.0, {432, 368}, 0, swapRB=false): raw BGR
//              0-255, the image stretched to 432x368 (OpenCV's TensorFlow
//              importer takes the NCHW blob for the graph's NHWC input).
//              Output "Openpose/concat_stage7" [1,57,46,54]: channels 0-17
//              COCO-18 heat-maps, 18 background, 19-56 the 38 PAF channels
//              (the layout of the paper's human-pose-estimation-0001).
//              Decoded by openpose_decoder.h; the keypoint covariance is the
//              cluster's, scaled to image pixels.
//   hog        no model: cv::HOGDescriptor's default people detector on the
//              image resized by hog_image_scale, with a 15 % replicated border
//              (so that someone filling the frame's height still fits a window
//              with its margins) and a pyramid step of 1.1. Keypoints are not measured
//              but placed in the box at anthropometric fractions of the
//              stature (nose, neck, shoulders, hips; a frontal view assumed,
//              so the subject's right is on the image's left), each with a
//              standard deviation of kHogKeypointSigmaFraction of the box
//              height, far larger than a heat-map keypoint's.
//
// Body box (openpose): the keypoints' extent, widened by half a body scale s
// (the shoulder width, else twice the nose-neck distance) on each side and
// above, and reaching at least 3.2 s below the neck (the rest of the body at
// human proportions) when the legs were not found; clipped to the image.
//
// Not thread-safe.

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "server/config/config.h"
#include "server/perception/types.h"

namespace tether::perception {

inline constexpr int kOpenPoseInputWidth = 432;
inline constexpr int kOpenPoseInputHeight = 368;
inline constexpr double kHogKeypointSigmaFraction = 0.05;

class PoseEstimator {
 public:
  virtual ~PoseEstimator() = default;
  // People in a BGR image (CV_8UC3), best first.
  virtual absl::StatusOr<std::vector<PoseDetection>> Estimate(const cv::Mat& bgr) = 0;
  virtual std::string Name() const = 0;
};

// Loads and checks the configured estimator. Null (and OK) for kind none.
absl::StatusOr<std::unique_ptr<PoseEstimator>> CreatePoseEstimator(
    const config::PoseEstimatorConfig& config, const std::string& models_dir);

// The body box of a person from its keypoints (rule above).
cv::Rect2f BodyBoxFromKeypoints(const std::vector<PoseKeypoint>& keypoints, cv::Size image_size);

// The hog keypoint approximation for a detected person box.
std::vector<PoseKeypoint> KeypointsFromPersonBox(const cv::Rect2f& box, double score);

}  // namespace tether::perception
