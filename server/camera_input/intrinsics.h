#pragma once
// The intrinsics file of a recorded RGB-D sequence (docs/camera-input.md):
// YAML, or JSON (a JSON object is YAML too), one mapping with
//
//   width: 640          # colour image size [px]; the depth image is aligned to it
//   height: 480
//   fx: 525.0           # focal lengths [px]
//   fy: 525.0
//   cx: 319.5           # principal point [px]
//   cy: 239.5
//   depth_scale: 5000   # depth-image units per metre (1000: millimetres, RealSense; 5000: TUM)
//   distortion: {k1: 0.26, k2: -0.95, p1: -0.005, p2: 0.003, k3: 1.16}   # optional
//
// `distortion` (optional, Brown-Conrady in OpenCV's order; also a list
// [k1, k2, p1, p2, k3]) is carried into models::Intrinsics, which the camera
// model undistorts pixels with; leave it out (or all zeros) for rectified
// images. Unknown keys are errors. Every problem is reported at once, one per
// line, as "FILE:LINE:COL: KEY: MESSAGE".
//
// Pure parsing: thread-compatible.

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "server/models/camera.h"

namespace tether::camera_input {

struct SequenceIntrinsics {
  models::Intrinsics intrinsics;  // of the colour image (depth aligned to it)
  double depth_scale = 1000.0;    // depth-image units per metre
  std::string file;               // where it came from ("" = not from a file)
};

// Parses the text of an intrinsics file. `file_name` prefixes every message.
// InvalidArgument listing every problem (missing or invalid field, unknown
// key, syntax error).
// Without `require_depth_scale` the file may leave depth_scale out (the
// caller has it from elsewhere; 1000 then).
absl::StatusOr<SequenceIntrinsics> ParseIntrinsics(const std::string& text,
                                                   const std::string& file_name,
                                                   bool require_depth_scale = true);
// Reads and parses `path`. NotFound when it cannot be opened.
absl::StatusOr<SequenceIntrinsics> LoadIntrinsicsFile(const std::string& path,
                                                      bool require_depth_scale = true);

// Writes `k` as an intrinsics file that ParseIntrinsics reads back exactly
// (for tools and tests).
std::string FormatIntrinsics(const SequenceIntrinsics& k);

// Overwrites the intrinsics (size, focal lengths, principal point,
// distortion) of `camera` with `k`, keeping the rest of the camera
// configuration (baseline, sigmas, depth range, mounting pose): the camera
// model then back-projects with the intrinsics of the images it is given.
// InvalidArgument when `k` is not usable (non-positive size or focal length,
// non-finite values).
absl::Status ApplyIntrinsics(const models::Intrinsics& k, models::CameraConfig* camera);

}  // namespace tether::camera_input
