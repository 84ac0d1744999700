#pragma once
// The engine: one thread that polls the source, orders measurements by
// capture time, runs the pipeline, records, and hands every output to the
// observers (the service's publication slots). Nothing else mutates pipeline
// state: gRPC threads talk to it through thread-safe calls that queue work.
//
//   source --> OrderedQueue --> Pipeline --> observers (publication)
//                   |               |
//                   +--> recording <+
//
// Thread-safe unless noted.

#include <atomic>
#include <deque>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "server/common/clock.h"
#include "server/config/config.h"
#include "server/engine/ordered_queue.h"
#include "server/engine/pipeline.h"
#include "server/engine/source.h"
#include "server/identity/identity_scorer.h"
#include "server/recording/recording.h"
#include "server/tracking/tracker.h"

namespace tether {

// Receives the engine's outputs on the engine thread; must return quickly
// (copy into a slot, never block on a client).
class EngineObserver {
 public:
  virtual ~EngineObserver() = default;
  virtual void OnTarget(const TargetEstimate& estimate) = 0;
  virtual void OnTrackChanges(const std::vector<TrackEstimate>& changes) = 0;
  // Called about every 10 ms of engine time (heartbeats, rate limits).
  virtual void OnTick(absl::Time now) {}
  // Every camera frame's detections, as dispatched (enrollment watches them).
  virtual void OnDetections(const PersonDetections& detections) {}
};

struct SensorStatusSnapshot {
  std::string id;
  SensorCounters counters;
  double rate_hz = 0.0;
  // The driver's own view (live sources): its state wins over the one
  // inferred from measurement times, and its errors add to the counters'.
  std::optional<SourceSensorHealth> driver;
};

struct EngineStatus {
  std::string source;
  std::string estimator;  // "tracker" or "per_frame"
  absl::Time start_time;
  std::vector<SensorStatusSnapshot> sensors;
  uint64_t estimates = 0;
  uint64_t fusion_rejections = 0;  // per-frame: camera fixes failing the pairing gate
  uint64_t gated_uwb = 0;          // tracker: UWB cycles outside every track's gate
  uint64_t gated_camera = 0;       // tracker: detections that started a new track
  uint64_t late_measurements = 0;  // fused at capture time after later ones
  uint64_t clock_resets = 0;       // tracker: restarts after the sensor clock stepped back
  uint64_t odometry_samples = 0;
  int tracks = 0;
  bool finished = false;
};

struct EngineOptions {
  std::string record_path;  // "" = no recording
  std::string config_yaml;  // written into the recording's header
  // Source time per wall-clock second; 0 = as fast as possible.
  double speed = 1.0;
  // The source's clock is the wall clock (a live simulator started "now"):
  // its events are due at their own timestamps, not relative to Start().
  bool source_is_wall_clock = false;
  // Live sensors: when they fall silent, publish the predicted target (its
  // state coasting, then lost) every 100 ms instead of nothing.
  bool idle_updates = false;
};

class Engine {
 public:
  static absl::StatusOr<std::unique_ptr<Engine>> Create(const config::TetherConfig& config,
                                                        std::unique_ptr<SourceInterface> source,
                                                        EngineOptions options,
                                                        ClockInterface* clock = RealClock::Get());
  ~Engine();

  // Before Start(). Not owned.
  void AddObserver(EngineObserver* observer);
  void Start();
  // Stops the thread and flushes the recording. Idempotent.
  void Stop();
  // Blocks until the source has ended and everything was dispatched.
  void WaitUntilFinished();
  bool finished() const { return finished_.HasBeenNotified(); }

  // Queued for the engine thread; applied in order with measurements.
  // Templates are the operator's identity embeddings (may be empty).
  void SetTarget(const std::string& operator_name,
                 std::vector<std::vector<float>> face_templates = {},
                 std::vector<std::vector<float>> body_templates = {});
  void PushOdometry(const Odometry& odometry);
  // Every enrolled operator's templates, for the tracks' identities. Applied
  // on the engine thread before the next measurement.
  void SetGallery(identity::Gallery gallery);

  std::string target() const;
  std::optional<TargetEstimate> last_target() const;
  std::vector<TrackEstimate> Tracks() const;
  // The last loop's snapshot, with the drivers' health asked now.
  EngineStatus Status() const;
  // Engine time now (source clock).
  absl::Time Now() const;

 private:
  Engine(const config::TetherConfig& config, std::unique_ptr<SourceInterface> source,
         EngineOptions options, ClockInterface* clock);
  void Run();
  // How long the loop sleeps before its next poll (engine thread).
  absl::Duration SleepBeforeNextPoll() const;
  // Runs the pipeline on one measurement (or applies a target change).
  void Dispatch(const std::variant<Measurement, TargetChange>& input, absl::Time now);
  // Records and hands an output to the observers.
  void Publish(PipelineOutput out);
  void Record(const v1::LogRecord& record);
  void PublishSnapshot();

  const config::TetherConfig config_;
  std::unique_ptr<SourceInterface> source_;
  const EngineOptions options_;
  ClockInterface* clock_;
  std::vector<EngineObserver*> observers_;
  std::unique_ptr<recording::RecordingWriter> writer_;

  // Engine thread only. One estimator runs: the tracker (default) or the
  // paper's per-frame pipeline (which needs capture-ordered input).
  std::unique_ptr<tracking::Tracker> tracker_;
  Pipeline pipeline_;
  OrderedQueue queue_;
  SensorCounters uwb_counters_, camera_counters_;  // arrivals at the engine
  absl::Time wall_start_;
  absl::Time source_start_;
  absl::Time source_now_;
  std::deque<absl::Time> uwb_times_, camera_times_;  // for rates (last 2 s)
  uint64_t estimates_ = 0;

  mutable absl::Mutex mu_;
  std::vector<std::variant<Measurement, TargetChange>> inbox_ ABSL_GUARDED_BY(mu_);
  std::string target_ ABSL_GUARDED_BY(mu_);
  std::optional<identity::Gallery> pending_gallery_ ABSL_GUARDED_BY(mu_);
  std::optional<TargetEstimate> last_target_ ABSL_GUARDED_BY(mu_);
  std::vector<TrackEstimate> tracks_ ABSL_GUARDED_BY(mu_);
  EngineStatus status_ ABSL_GUARDED_BY(mu_);
  absl::Time now_ ABSL_GUARDED_BY(mu_);

  std::atomic<bool> stop_{false};
  absl::Notification finished_;
  std::thread thread_;
};

}  // namespace tether
