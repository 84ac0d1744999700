// The Intel RealSense driver (compiled only when CMake finds librealsense2;
// docs/camera-input.md#realsense). rs2::pipeline streams colour (BGR8) and
// depth (Z16); rs2::align resamples depth onto the colour image, so the
// colour stream's intrinsics are the frame's; the depth is converted from the
// device's depth units to millimetres; each frame is stamped receipt -
// latency on the host's monotonic wall clock.
//
// librealsense2 reports errors by throwing rs2::error; the throws are caught
// here and never leave this file.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <type_traits>
#include <utility>

#include <librealsense2/rs.hpp>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "opencv2/core.hpp"
#include "server/camera_input/camera_factory.h"
#include "server/camera_input/capture_time.h"
#include "server/camera_input/rgbd_sequence.h"

namespace tether::camera_input {
namespace {

// pipeline::try_wait_for_frames arrived in a later 2.x release than the
// oldest headers the build checks against (2.13, docs/camera-input.md); there,
// wait_for_frames(timeout) throws on timeout instead, and any error is read as
// "no frames in time".
template <typename Pipeline, typename = void>
struct HasTryWaitForFrames : std::false_type {};
template <typename Pipeline>
struct HasTryWaitForFrames<Pipeline, std::void_t<decltype(std::declval<Pipeline&>().try_wait_for_frames(
                                         std::declval<rs2::frameset*>(), 1u))>> : std::true_type {};

template <typename Pipeline>
bool WaitForFrames(Pipeline& pipe, rs2::frameset* frames, unsigned int timeout_ms) {
  if constexpr (HasTryWaitForFrames<Pipeline>::value) {
    return pipe.try_wait_for_frames(frames, timeout_ms);
  } else {
    try {
      *frames = pipe.wait_for_frames(timeout_ms);
      return true;
    } catch (const rs2::error&) {
      return false;
    }
  }
}

absl::Status FromRs2(const std::string& who, const rs2::error& e) {
  return absl::UnavailableError(absl::StrCat(who, ": librealsense2 ", e.get_failed_function(), "(",
                                             e.get_failed_args(), "): ", e.what()));
}

class RealSenseCamera final : public CameraSourceInterface {
 public:
  RealSenseCamera(const RealSenseOptions& options, const ClockInterface* clock)
      : options_(options), stamper_(clock, options.latency), align_(RS2_STREAM_COLOR) {}

  ~RealSenseCamera() override {
    try {
      pipe_.stop();
    } catch (const rs2::error&) {
      // Not started or already gone: nothing to stop.
    }
  }

  absl::Status Start() {
    const std::string who = options_.serial.empty() ? std::string("realsense")
                                                    : absl::StrCat("realsense ", options_.serial);
    try {
      rs2::config cfg;
      if (!options_.serial.empty()) cfg.enable_device(options_.serial);
      cfg.enable_stream(RS2_STREAM_COLOR, options_.width, options_.height, RS2_FORMAT_BGR8,
                        options_.fps);
      cfg.enable_stream(RS2_STREAM_DEPTH,
                        options_.depth_width > 0 ? options_.depth_width : options_.width,
                        options_.depth_height > 0 ? options_.depth_height : options_.height,
                        RS2_FORMAT_Z16, options_.fps);
      rs2::pipeline_profile profile = pipe_.start(cfg);
      rs2::device device = profile.get_device();
      const float metres_per_unit = device.first<rs2::depth_sensor>().get_depth_scale();
      if (!(metres_per_unit > 0.0f)) {
        return absl::FailedPreconditionError(
            absl::StrCat(who, ": the device reports a depth scale of ", metres_per_unit));
      }
      units_per_metre_ = 1.0 / metres_per_unit;
      // 0.001 m in float is not exactly 1/1000: keep the exact integer scale.
      if (std::abs(units_per_metre_ - std::round(units_per_metre_)) < 1e-3) {
        units_per_metre_ = std::round(units_per_metre_);
      }

      const rs2_intrinsics k = profile.get_stream(RS2_STREAM_COLOR)
                                   .as<rs2::video_stream_profile>()
                                   .get_intrinsics();
      info_.intrinsics.width = k.width;
      info_.intrinsics.height = k.height;
      info_.intrinsics.fx = k.fx;
      info_.intrinsics.fy = k.fy;
      info_.intrinsics.cx = k.ppx;
      info_.intrinsics.cy = k.ppy;
      // librealsense's coefficients are in OpenCV's order (k1, k2, p1, p2, k3).
      if (k.model == RS2_DISTORTION_BROWN_CONRADY) {
        info_.intrinsics.distortion.k1 = k.coeffs[0];
        info_.intrinsics.distortion.k2 = k.coeffs[1];
        info_.intrinsics.distortion.p1 = k.coeffs[2];
        info_.intrinsics.distortion.p2 = k.coeffs[3];
        info_.intrinsics.distortion.k3 = k.coeffs[4];
      } else if (k.model != RS2_DISTORTION_NONE) {
        bool any = false;
        for (float c : k.coeffs) any = any || c != 0.0f;
        if (any) {
          info_.notes = absl::StrCat("colour distortion model ", rs2_distortion_to_string(k.model),
                                     " ignored (the camera model takes Brown-Conrady only)");
        }
      }
      const char* serial = device.supports(RS2_CAMERA_INFO_SERIAL_NUMBER)
                               ? device.get_info(RS2_CAMERA_INFO_SERIAL_NUMBER)
                               : "?";
      const char* name =
          device.supports(RS2_CAMERA_INFO_NAME) ? device.get_info(RS2_CAMERA_INFO_NAME) : "RealSense";
      info_.name = absl::StrCat("realsense ", name, " ", serial, " ", k.width, "x", k.height, "@",
                                options_.fps);
      info_.depth_scale = units_per_metre_;
      info_.live = true;
    } catch (const rs2::error& e) {
      return FromRs2(who, e);
    }
    return absl::OkStatus();
  }

  const CameraInfo& info() const override { return info_; }

  absl::StatusOr<std::optional<perception::Frame>> Next() override {
    try {
      while (true) {
        rs2::frameset frames;
        const auto timeout_ms = static_cast<unsigned int>(
            std::max<int64_t>(1, absl::ToInt64Milliseconds(options_.timeout)));
        if (!WaitForFrames(pipe_, &frames, timeout_ms)) {
          return absl::DeadlineExceededError(absl::StrCat(
              info_.name, ": no frames within ", absl::FormatDuration(options_.timeout)));
        }
        // The rule: host clock at receipt minus the sensor's latency.
        const absl::Time capture = stamper_.Stamp();
        frames = align_.process(frames);
        rs2::video_frame colour = frames.get_color_frame();
        rs2::depth_frame depth = frames.get_depth_frame();
        if (!colour) continue;
        // A set whose colour frame did not change (only depth did): wait for the next.
        const unsigned long long number = colour.get_frame_number();
        if (last_colour_number_ && *last_colour_number_ == number) continue;
        last_colour_number_ = number;

        perception::Frame frame;
        frame.frame = count_++;
        frame.capture_time = capture;
        frame.colour = cv::Mat(colour.get_height(), colour.get_width(), CV_8UC3,
                               const_cast<void*>(colour.get_data()),
                               static_cast<size_t>(colour.get_stride_in_bytes()))
                           .clone();
        if (depth) {
          const cv::Mat raw(depth.get_height(), depth.get_width(), CV_16UC1,
                            const_cast<void*>(depth.get_data()),
                            static_cast<size_t>(depth.get_stride_in_bytes()));
          absl::StatusOr<cv::Mat> mm = DepthToMillimetres(raw, units_per_metre_);
          if (!mm.ok()) return mm.status();
          // The librealsense buffer is recycled: keep our own copy.
          frame.depth = mm->data == raw.data ? mm->clone() : *std::move(mm);
        }
        return std::optional<perception::Frame>(std::move(frame));
      }
    } catch (const rs2::error& e) {
      return FromRs2(info_.name, e);
    }
  }

 private:
  RealSenseOptions options_;
  LiveFrameStamper stamper_;
  rs2::pipeline pipe_;
  rs2::align align_;
  double units_per_metre_ = 1000.0;
  CameraInfo info_;
  std::optional<unsigned long long> last_colour_number_;
  uint64_t count_ = 0;
};

}  // namespace

bool RealSenseBuiltIn() { return true; }

absl::StatusOr<std::unique_ptr<CameraSourceInterface>> OpenRealSenseCamera(
    const RealSenseOptions& options, const ClockInterface* clock) {
  if (options.width <= 0 || options.height <= 0 || options.fps <= 0) {
    return absl::InvalidArgumentError(absl::StrCat("realsense: mode ", options.width, "x",
                                                   options.height, "@", options.fps,
                                                   " must be positive"));
  }
  std::unique_ptr<RealSenseCamera> camera;
  try {
    camera = std::make_unique<RealSenseCamera>(options, clock);
  } catch (const rs2::error& e) {
    return FromRs2("realsense", e);
  }
  absl::Status s = camera->Start();
  if (!s.ok()) return s;
  return std::unique_ptr<CameraSourceInterface>(std::move(camera));
}

}  // namespace tether::camera_input
