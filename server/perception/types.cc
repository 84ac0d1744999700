#include "server/perception/types.h"

namespace tether::perception {

const char* CocoPartName(int part) {
  static const char* const kNames[kCocoParts] = {
      "nose",    "neck",    "r_shoulder", "r_elbow", "r_wrist", "l_shoulder",
      "l_elbow", "l_wrist", "r_hip",      "r_knee",  "r_ankle", "l_hip",
      "l_knee",  "l_ankle", "r_eye",      "l_eye",   "r_ear",   "l_ear"};
  return part >= 0 && part < kCocoParts ? kNames[part] : "unknown";
}

const PoseKeypoint* PoseDetection::Find(int part) const {
  for (const PoseKeypoint& kp : keypoints) {
    if (kp.part == part) return &kp;
  }
  return nullptr;
}

}  // namespace tether::perception
