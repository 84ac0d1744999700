// The RealSense driver in a build without librealsense2 (CMake did not find
// it, or TETHER_WITH_REALSENSE=OFF): a clear error instead of the camera.

#include "absl/status/status.h"
#include "server/camera_input/camera_factory.h"

namespace tether::camera_input {

bool RealSenseBuiltIn() { return false; }

absl::StatusOr<std::unique_ptr<CameraSourceInterface>> OpenRealSenseCamera(
    const RealSenseOptions& options, const ClockInterface* clock) {
  return absl::UnimplementedError(
      "camera kind realsense: this build of tether was built without librealsense2 (CMake did "
      "not find it, or TETHER_WITH_REALSENSE=OFF); install librealsense2-dev (Intel's apt "
      "repository; not in Debian 12) and reconfigure, or use a recorded sequence "
      "(docs/camera-input.md)");
}

}  // namespace tether::camera_input
