#include "server/camera_input/camera_factory.h"

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace tether::camera_input {

absl::StatusOr<CameraKind> ParseCameraKind(absl::string_view name) {
  if (name == "sequence") return CameraKind::kSequence;
  if (name == "realsense") return CameraKind::kRealSense;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown camera kind \"", name, "\" (known: sequence, realsense)"));
}

const char* CameraKindName(CameraKind kind) {
  switch (kind) {
    case CameraKind::kSequence: return "sequence";
    case CameraKind::kRealSense: return "realsense";
  }
  return "?";
}

absl::StatusOr<std::unique_ptr<CameraSourceInterface>> CreateCameraSource(
    const CameraInputConfig& config, const ClockInterface* clock) {
  switch (config.kind) {
    case CameraKind::kSequence: {
      if (config.sequence_dir.empty()) {
        return absl::InvalidArgumentError("camera kind sequence: no sequence directory given");
      }
      absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> r =
          RgbdSequenceReader::Open(config.sequence_dir, config.sequence);
      if (!r.ok()) return r.status();
      return std::unique_ptr<CameraSourceInterface>(*std::move(r));
    }
    case CameraKind::kRealSense:
      return OpenRealSenseCamera(config.realsense, clock);
  }
  return absl::InvalidArgumentError("unknown camera kind");
}

}  // namespace tether::camera_input
