#pragma once
// Tests only: synthetic camera detections of a person, without the simulator.

#include "Eigen/Geometry"
#include "server/measurements/measurements.h"
#include "server/models/camera.h"

namespace tether::synthetic {

// A person at p_R (on the floor, in the robot frame) as `camera` sees them: a
// column of keypoints 0.6-1.6 m high above a floor 1 m below the camera,
// exact pixels and depths with a 3 px sigma, labelled as a full view (nose,
// neck, both shoulders, both hips: no limb seen on one side only). Points
// outside the image are skipped (a caller may check keypoints.size() == 6).
inline PersonDetection PersonSeenAt(const models::CameraConfig& camera,
                                    const Eigen::Vector2d& p_R) {
  PersonDetection d;
  const Eigen::Isometry3d X_CR = camera.X_RC.inverse();
  constexpr int kParts[6] = {0, 1, 2, 5, 8, 11};
  for (int i = 0; i < 6; ++i) {
    const Eigen::Vector3d p_C = X_CR * Eigen::Vector3d(p_R.x(), p_R.y(), -0.4 + 0.2 * i);
    auto pixel = models::ProjectToPixel(camera.intrinsics, p_C);
    if (!pixel.ok()) continue;
    Keypoint k;
    k.part = kParts[i];
    k.measurement.pixel = *pixel;
    k.measurement.depth_m = p_C.z();
    k.measurement.pixel_cov = Eigen::Matrix2d::Identity() * 9.0;
    d.keypoints.push_back(k);
  }
  return d;
}

}  // namespace tether::synthetic
