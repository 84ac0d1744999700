#include "server/measurements/measurements.h"

#include "server/measurements/estimates.h"

namespace tether {

absl::Time CaptureTime(const Measurement& m) {
  return std::visit([](const auto& x) { return x.capture_time; }, m);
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
