#pragma once
// What the engine produces: the followed operator's estimate and the people
// around the robot. Plain values, converted to tether.v1 messages by
// server/protoconv. Positions in the robot frame R.

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "absl/time/time.h"
#include "server/models/gaussian.h"

namespace tether {

enum class TargetState {
  kTracking,    // both sensors fused
  kUwbOnly,
  kCameraOnly,
  kCoasting,
  kReacquiring,
  kLost,
  kNoTarget,
  kSearching,  // an operator is selected, no track of them yet
};
const char* TargetStateName(TargetState s);

// One per-sensor estimate behind a fused pose.
struct SourceFix {
  enum class Sensor { kUwb, kCamera } sensor = Sensor::kUwb;
  absl::Time measurement_time;
  models::Gaussian2 estimate;
  bool obstructed = false;
  bool used = false;
  std::optional<double> mahalanobis_squared;
};

struct TargetEstimate {
  uint64_t sequence = 0;  // +1 per estimate the engine produces
  absl::Time measurement_time;
  TargetState state = TargetState::kNoTarget;
  std::optional<models::Gaussian2> position;  // absent when lost / no target
  std::optional<models::Gaussian2> velocity;
  std::string operator_name;  // "operators/{id}" or ""
  double identity_confidence = 0.0;
  std::vector<SourceFix> sources;
  std::string state_reason;    // why the state is what it is
  bool state_changed = false;  // first estimate in this state
  // The same estimate in the odometry frame O (equal to R without odometry).
  std::optional<models::Gaussian2> odom_position;
  std::optional<Eigen::Vector2d> odom_velocity;
  uint64_t track_id = 0;  // 0 = none
};

struct TrackEstimate {
  uint64_t id = 0;  // "tracks/{id}"
  enum class Status { kTentative, kConfirmed, kCoasting, kDeleted } status = Status::kTentative;
  absl::Time measurement_time;
  models::Gaussian2 position;
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  std::string operator_name;
  double identity_confidence = 0.0;
  bool has_uwb = false;
};

}  // namespace tether
