#pragma once
// Frames from some RGB-D camera (docs/camera-input.md): a recorded sequence
// (RgbdSequenceReader) or a live device (the RealSense driver, built when
// librealsense2 is found). Every frame is what perception::PerceptionPipeline
// takes: colour BGR CV_8UC3, depth CV_16UC1 in millimetres (0 = no depth)
// aligned to the colour image and of its size (or empty when the source has
// none), and the capture time on the host clock.
//
// A source is used by one thread at a time (thread-compatible).

#include <memory>
#include <optional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/models/camera.h"
#include "server/perception/pipeline.h"

namespace tether::camera_input {

struct CameraInfo {
  std::string name;               // "rgbd-sequence DIR (tum)", "realsense SERIAL", ...
  models::Intrinsics intrinsics;  // of the colour image; the depth is aligned to it
  double depth_scale = 1000.0;    // the source's native depth units per metre (frames are in mm)
  bool live = false;              // a device (capture = receipt - latency), not a recording
  std::string notes;              // remarks for the log ("" = none), e.g. an ignored distortion model
};

class CameraSourceInterface {
 public:
  virtual ~CameraSourceInterface() = default;

  virtual const CameraInfo& info() const = 0;

  // The next frame (frame = the source's running frame counter). std::nullopt
  // once the source has ended (the end of a recording). Errors name what
  // failed (the file, the device call); a recording can be read on after a
  // bad frame, a device may need reopening.
  virtual absl::StatusOr<std::optional<perception::Frame>> Next() = 0;
};

}  // namespace tether::camera_input
