#pragma once
// Which camera to open, and the factory (docs/camera-input.md). The
// configuration schema (YAML keys) belongs to server/config; this struct is
// what it fills.

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "server/camera_input/camera_source.h"
#include "server/camera_input/rgbd_sequence.h"
#include "server/common/clock.h"

namespace tether::camera_input {

enum class CameraKind {
  kSequence,   // a recorded RGB-D sequence (RgbdSequenceReader)
  kRealSense,  // an Intel RealSense camera (needs a build with librealsense2)
};
// "sequence" / "realsense"; InvalidArgument naming the accepted values.
absl::StatusOr<CameraKind> ParseCameraKind(absl::string_view name);
const char* CameraKindName(CameraKind kind);

struct RealSenseOptions {
  std::string serial;  // "" = the first device found
  // Colour (BGR8) and depth (Z16) mode; depth is aligned to colour.
  int width = 848;
  int height = 480;
  int fps = 30;
  // The depth stream's own mode when the colour mode has no depth twin
  // (0 = as the colour); aligned to colour anyway.
  int depth_width = 0;
  int depth_height = 0;
  // Capture to receipt (exposure, read-out, USB, driver): frames are stamped
  // receipt - latency (capture_time.h). Measure it per camera model and mode
  // (docs/camera-input.md#measuring-the-latency); 0 stamps at receipt.
  absl::Duration latency = absl::ZeroDuration();
  // How long Next() waits for a frame before DEADLINE_EXCEEDED.
  absl::Duration timeout = absl::Seconds(1);
};

struct CameraInputConfig {
  CameraKind kind = CameraKind::kSequence;
  std::string sequence_dir;      // kSequence
  RgbdSequenceOptions sequence;  // kSequence
  RealSenseOptions realsense;    // kRealSense
};

// Whether this build has the RealSense driver (CMake found librealsense2).
bool RealSenseBuiltIn();

// Opens the configured camera. kRealSense in a build without librealsense2:
// UNIMPLEMENTED, "... built without librealsense2 ...". `clock` (live cameras'
// receipt clock; null = MonotonicWallClock::Get()) must outlive the source.
absl::StatusOr<std::unique_ptr<CameraSourceInterface>> CreateCameraSource(
    const CameraInputConfig& config, const ClockInterface* clock = nullptr);

// The RealSense driver itself (realsense_camera.cc, or the stub without
// librealsense2): rs2::pipeline with colour and depth at options' mode,
// depth aligned to colour (rs2::align), intrinsics from the colour stream
// profile, depth converted from the device's depth units to millimetres.
absl::StatusOr<std::unique_ptr<CameraSourceInterface>> OpenRealSenseCamera(
    const RealSenseOptions& options, const ClockInterface* clock);

}  // namespace tether::camera_input
