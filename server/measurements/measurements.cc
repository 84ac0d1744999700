#include "server/measurements/measurements.h"

#include <array>

#include "server/measurements/estimates.h"

namespace tether {

absl::Time CaptureTime(const Measurement& m) {
  return std::visit([](const auto& x) { return x.capture_time; }, m);
}

bool IsPartialView(const std::vector<Keypoint>& keypoints) {
  std::vector<int> parts;
  parts.reserve(keypoints.size());
  for (const Keypoint& k : keypoints) parts.push_back(k.part);
  return IsPartialView(parts);
}

bool IsPartialView(const std::vector<int>& parts) {
  // COCO-18 (above): right and left shoulder, elbow, wrist, hip, knee, ankle.
  constexpr int kRight[] = {2, 3, 4, 8, 9, 10};
  constexpr int kLeft[] = {5, 6, 7, 11, 12, 13};
  constexpr int kParts = 18;
  std::array<bool, kParts> seen{};
  for (int part : parts) {
    if (part >= 0 && part < kParts) seen[part] = true;
  }
  for (int i = 0; i < 6; ++i) {
    if (seen[kRight[i]] != seen[kLeft[i]]) return true;
  }
  return false;
}

absl::StatusOr<models::PersonFix> PersonFromDetection(const models::CameraConfig& camera,
                                                      const PersonDetection& person) {
  std::vector<models::PixelMeasurement> keypoints;
  keypoints.reserve(person.keypoints.size());
  for (const Keypoint& k : person.keypoints) keypoints.push_back(k.measurement);
  return models::PersonFromKeypoints(camera, keypoints, /*min_keypoints=*/3,
                                     IsPartialView(person.keypoints));
}

const char* TargetStateName(TargetState s) {
  switch (s) {
    case TargetState::kTracking: return "tracking";
    case TargetState::kUwbOnly: return "uwb_only";
    case TargetState::kCameraOnly: return "camera_only";
    case TargetState::kCoasting: return "coasting";
    case TargetState::kReacquiring: return "reacquiring";
    case TargetState::kLost: return "lost";
    case TargetState::kNoTarget: return "no_target";
    case TargetState::kSearching: return "searching";
  }
  return "unknown";
}

}  // namespace tether
