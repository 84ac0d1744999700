#pragma once
// The camera step (docs/camera-input.md): camera frames -> perception
// (perception::PerceptionPipeline, docs/perception.md) -> the engine's
// tether::PersonDetections, stamped at the frame's capture time.
//
// The camera model must back-project with the intrinsics of the images it
// gets, so CameraPerception builds its pipeline with the configured camera
// (config.camera: baseline, disparity sigma, depth range, mounting pose X_RC)
// whose intrinsics are replaced by the source's (CameraInfo::intrinsics, from
// the sequence's intrinsics file or the device). Whoever consumes the
// detections downstream with the camera model (the tracker, the per-frame
// pipeline) needs the same: CameraConfigForSource() gives that configuration.
//
// CameraPerception is not thread-safe (one pipeline per thread). CameraFeed
// runs a source on its own thread into a PerceptionWorker (latest-frame slot,
// at most rate_hz frames a second), the detections going to a callback on
// the worker's thread (read errors on the reader's: the callback must be
// thread-safe).

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/camera_input/camera_source.h"
#include "server/common/clock.h"
#include "server/config/config.h"
#include "server/measurements/measurements.h"
#include "server/models/camera.h"
#include "server/perception/pipeline.h"
#include "server/perception/worker.h"

namespace tether::camera_input {

// `base` (config.camera) with the intrinsics of `source` (size, focal
// lengths, principal point, distortion). InvalidArgument when those are not
// usable.
absl::StatusOr<models::CameraConfig> CameraConfigForSource(const models::CameraConfig& base,
                                                           const CameraInfo& source);

// One processed frame.
struct CameraDetections {
  PersonDetections detections;          // capture_time = the frame's, frame = its number
  perception::PerceptionResult result;  // per person position_C + cov_C (C), fix_R (R); faces
};

class CameraPerception {
 public:
  // Loads and checks the perception models (errors as PerceptionPipeline::Create).
  // `camera` is used as given: pass CameraConfigForSource(config.camera, source->info()).
  static absl::StatusOr<std::unique_ptr<CameraPerception>> Create(
      const config::PerceptionConfig& perception, const models::CameraConfig& camera,
      std::string sensor_id = "camera");

  // Perception on one frame, the result as the engine's measurement.
  // Errors: the frame does not fit the intrinsics or a stage failed.
  absl::StatusOr<CameraDetections> Process(const perception::Frame& frame);

  // A pipeline result (of `frame`) as the measurement.
  CameraDetections ToDetections(const perception::Frame& frame,
                                perception::PerceptionResult result) const;

  const models::CameraConfig& camera() const { return camera_; }
  const std::string& sensor_id() const { return sensor_id_; }
  perception::PerceptionPipeline& pipeline() { return *pipeline_; }

 private:
  CameraPerception() = default;
  models::CameraConfig camera_;
  std::string sensor_id_;
  std::unique_ptr<perception::PerceptionPipeline> pipeline_;
};

// Runs a camera: a reader thread takes frames from the source (a recording
// paced at its own timestamps times realtime_factor; a live camera as it
// delivers) and submits them to a PerceptionWorker, whose results become
// CameraDetections for the callback (on the worker thread). A frame that
// cannot be read is reported to the callback and skipped; the end of the
// source ends the feed. The callback runs on the worker thread for results
// and on the reader thread for read errors, so it may be called from both at
// once. Start/Stop/stats from any one controlling thread.
class CameraFeed {
 public:
  struct Options {
    // Recordings only: 1 = real time, 2 = twice as fast, 0 = as fast as they
    // are read (the worker then drops what it cannot keep up with).
    double realtime_factor = 1.0;
    // The worker's cap (perception.rate_hz); 0 = as fast as frames come.
    double rate_hz = 15.0;
    // Recordings only: stamp each frame with the time it is shown (on
    // `clock`: first frame when reading starts, the rest at their recorded
    // spacing over realtime_factor), as a live camera's frame would be, so
    // that it lines up with live sensors however long start-up took.
    bool play_as_live = false;
    // Paces recordings and stamps them (play_as_live); nullptr = the
    // monotonic wall clock.
    const ClockInterface* clock = nullptr;
  };
  struct Stats {
    uint64_t frames_read = 0;
    uint64_t read_errors = 0;
    bool source_ended = false;
    perception::PerceptionWorker::Stats worker;
  };
  using Callback = std::function<void(const absl::StatusOr<CameraDetections>&)>;

  CameraFeed(std::unique_ptr<CameraSourceInterface> source,
             std::unique_ptr<CameraPerception> perception, Callback callback, Options options);
  ~CameraFeed();  // Stop()s
  CameraFeed(const CameraFeed&) = delete;
  CameraFeed& operator=(const CameraFeed&) = delete;

  void Start();
  // Stops reading, finishes the frame being processed, joins both threads.
  void Stop();
  // Waits until the source has ended and every submitted frame has been
  // processed or dropped; false on timeout.
  bool WaitUntilDone(absl::Duration timeout);
  Stats stats() const;

 private:
  void ReadLoop();

  std::unique_ptr<CameraSourceInterface> source_;
  std::unique_ptr<CameraPerception> perception_;
  Callback callback_;
  Options options_;
  std::unique_ptr<perception::PerceptionWorker> worker_;  // destroyed before perception_

  mutable absl::Mutex mu_;
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  bool started_ ABSL_GUARDED_BY(mu_) = false;
  uint64_t frames_read_ ABSL_GUARDED_BY(mu_) = 0;
  uint64_t read_errors_ ABSL_GUARDED_BY(mu_) = 0;
  bool source_ended_ ABSL_GUARDED_BY(mu_) = false;
  std::thread reader_;
};

}  // namespace tether::camera_input
