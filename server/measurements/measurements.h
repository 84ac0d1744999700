#pragma once
// Measurements: plain, timestamped structs that sources (simulator, replay,
// serial drivers, perception) hand to the engine's ordered queue. No behaviour.
//
// Times are capture times (when the sensor sampled the world), on the host
// clock, as absl::Time. Positions are in the robot frame R unless named otherwise.

#include <cstdint>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "Eigen/Core"
#include "absl/time/time.h"
#include "server/models/camera.h"
#include "server/models/uwb.h"

namespace tether {

// One UWB ranging cycle: one range per configured anchor, in the order of
// UwbConfig::anchors (d1 = generic, d2 = master in the two-anchor layout).
struct UwbRanging {
  absl::Time capture_time;
  std::string sensor_id = "uwb";
  uint64_t sequence = 0;  // the device's cycle counter
  std::vector<models::UwbRange> ranges;
};

// COCO-18 keypoint order (OpenPose): 0 nose, 1 neck, 2 r-shoulder, 3 r-elbow,
// 4 r-wrist, 5 l-shoulder, 6 l-elbow, 7 l-wrist, 8 r-hip, 9 r-knee, 10 r-ankle,
// 11 l-hip, 12 l-knee, 13 l-ankle, 14 r-eye, 15 l-eye, 16 r-ear, 17 l-ear.
struct Keypoint {
  int part = 0;
  double score = 1.0;  // heat-map confidence in [0, 1]
  models::PixelMeasurement measurement;  // pixel, depth, pixel covariance
};

// One person seen in one camera frame.
struct PersonDetection {
  std::vector<Keypoint> keypoints;
  // Bounding box in pixels (left, top, width, height).
  Eigen::Vector4d box_px = Eigen::Vector4d::Zero();
  double score = 1.0;
  // Appearance embeddings (L2-normalised), when perception produced them.
  std::vector<float> face_embedding;  // empty when no face was seen
  // The face's quality, for enrollment: its box height and its sharpness
  // (variance of the Laplacian over the face at 112x112; perception's
  // Sharpness()). 0 / -1 = unknown.
  double face_height_px = 0.0;
  double face_sharpness = -1.0;
  std::vector<float> body_embedding;  // empty when not computed
};

// All people seen in one camera frame.
struct PersonDetections {
  absl::Time capture_time;
  std::string sensor_id = "camera";
  uint64_t frame = 0;
  std::vector<PersonDetection> people;
};

// The robot's pose in the odometry frame O, from the AGV controller.
struct Odometry {
  absl::Time capture_time;
  Eigen::Vector2d p_OR = Eigen::Vector2d::Zero();  // [m]
  double yaw_rad = 0.0;
  Eigen::Vector2d v_R = Eigen::Vector2d::Zero();   // linear velocity in R [m/s]
  double yaw_rate_radps = 0.0;
};

// Simulation only: where everyone really is (in R), for recordings and evaluation.
struct GroundTruth {
  absl::Time time;
  struct Person {
    std::string id;        // "operator" or "bystander-N"
    bool is_operator = false;
    Eigen::Vector2d p_R = Eigen::Vector2d::Zero();
    Eigen::Vector2d v_R = Eigen::Vector2d::Zero();
    double yaw_rad = 0.0;  // facing direction in R
  };
  std::vector<Person> people;
  Eigen::Vector2d p_OR = Eigen::Vector2d::Zero();  // robot pose in O
  double robot_yaw_rad = 0.0;
};

using Measurement = std::variant<UwbRanging, PersonDetections, Odometry>;

absl::Time CaptureTime(const Measurement& m);

// Whether a person is seen from one side only: some limb (shoulder, elbow,
// wrist, hip, knee, ankle) has exactly one of its left and right keypoints.
// The face and ears are left out (they come and go with the person's facing).
// Such a fix is off the body's centre across the line of sight
// (models::CameraConfig::partial_view_sigma_m).
bool IsPartialView(const std::vector<Keypoint>& keypoints);
// The same from the COCO-18 part indices alone (parts outside 0-17 ignored).
bool IsPartialView(const std::vector<int>& parts);

// The person's fix on the floor from its keypoints: models::PersonFromKeypoints
// with the partial-view term when IsPartialView.
absl::StatusOr<models::PersonFix> PersonFromDetection(const models::CameraConfig& camera,
                                                      const PersonDetection& person);

}  // namespace tether
