#pragma once
// The built-in simulator (docs/simulator.md): a scene (server/sim/scenarios.h)
// observed by simulated sensors, producing the same measurement structs as the
// real sources (server/measurements/measurements.h) plus GroundTruth.
//
// Sensors, each on its own schedule (sample k is captured at
// start + k / rate, exactly, in nanoseconds) and with its own random stream:
//   - UWB, simulator.uwb_rate_hz: one UwbRanging per cycle, one range per
//     configured anchor (in order): true 2-D anchor-tag distance, a systematic
//     distance-dependent offset, N(0, sigma_m) noise; an obstruction (a
//     bystander's body disc across the anchor-tag segment, or optionally the
//     operator's own body) adds a positive bias drawn per episode, more noise
//     and a first-path power gap of 10-15 dB. Available 5 ms after capture.
//   - Camera, simulator.camera_rate_hz: COCO-18 skeleton keypoints of everyone
//     in the field of view and not fully occluded, projected with the camera
//     model, with pixel and stereo-depth noise, outlier depths and missed
//     detections; face and body embeddings. Available camera_latency_s after
//     capture (perception latency).
//   - GroundTruth at the camera's capture times (or every UWB cycle), available
//     at capture.
//   - Odometry at 50 Hz, the true robot pose in O, only when the robot moves
//     ("moving_robot"), available at capture.
//
// Determinism: the same configuration, options, seed and start time give the
// same events, bit for bit, however Step is sliced: each sensor draws from its
// own seeded stream in capture order, the scene is a pure function of time, and
// each Step emits exactly the events whose available_time is in
// (previous until, until], sorted by (available_time, sensor rank, sample index).
//
// Thread-compatible: one thread steps a Simulator; const methods may be called
// concurrently with each other but not with Step.

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <variant>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Geometry"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/config/config.h"
#include "server/measurements/measurements.h"
#include "server/models/camera.h"
#include "server/models/uwb.h"
#include "server/sim/random.h"
#include "server/sim/scenarios.h"

namespace tether::sim {

// Length of the face and body identity embeddings.
inline constexpr int kEmbeddingDim = 512;
// Number of COCO-18 keypoints.
inline constexpr int kNumKeypoints = 18;
// Odometry rate in "moving_robot" [Hz].
inline constexpr double kOdometryRateHz = 50.0;

// One simulated event: a measurement (or ground truth) and when a consumer can
// have it (capture time + the sensor's latency).
struct SimEvent {
  absl::Time available_time;
  std::variant<UwbRanging, PersonDetections, Odometry, GroundTruth> payload;
};

// The capture time of an event's payload (GroundTruth::time for ground truth).
absl::Time CaptureTime(const SimEvent& event);

// Simulator parameters that the service configuration does not carry.
// The defaults are the documented models (docs/simulator.md).
struct SimulatorOptions {
  // ---- UWB ----  (the latency is the config's simulator.uwb_latency_s)
  // The sensor's true systematic offsets, one per anchor, as offset(measured) =
  // measured - true (the RangeOffsetModel convention). Empty: for each anchor,
  // the config anchor's offset model when it has one (so the service's
  // correction cancels it), else the built-in one: anchors[0] (generic)
  // +0.02 + 0.004 m, anchors[1] (master) -0.01 + 0.006 m, others 0.005 m,
  // each in m per measured metre.
  std::vector<models::RangeOffsetModel> true_range_offsets;
  // People are discs of this radius for UWB obstruction and camera occlusion [m].
  double body_radius_m = 0.25;
  // Obstruction: bias drawn uniformly per episode and anchor [m], noise sigma
  // multiplied by nlos_noise_factor.
  double nlos_bias_min_m = 0.1;
  double nlos_bias_max_m = 0.5;
  double nlos_noise_factor = 3.0;
  // The operator's own body blocks an anchor when the angle between the way the
  // operator faces and the direction to the anchor exceeds this (tag on the chest).
  bool body_shadowing = false;
  double body_shadowing_angle_deg = 110.0;
  // Diagnostics: RX power uniform in rx_power_dbm +/- rx_power_spread_db; first
  // path power = RX - gap, gap uniform in los_power_gap_db +/- 0.5 dB in line of
  // sight and in [nlos_power_gap_min_db, nlos_power_gap_max_db] when obstructed.
  double rx_power_dbm = -80.0;
  double rx_power_spread_db = 1.0;
  double los_power_gap_db = 2.0;
  double nlos_power_gap_min_db = 10.0;
  double nlos_power_gap_max_db = 15.0;

  // ---- Camera ----
  // Height of the floor in R [m]. The camera sits at X_RC (default: the origin
  // of R), so the default puts it 1 m above the floor.
  double floor_z_R_m = -1.0;
  double miss_probability = 0.05;           // per person and frame
  double depth_outlier_probability = 0.02;  // per keypoint; half 0 (no depth), half background
  int min_keypoints = 4;                    // fewer visible keypoints: no detection
  // Keypoint heat-map confidence, uniform in [min, 1].
  double keypoint_score_min = 0.5;
  // A face embedding comes only when the person faces the camera within this.
  double face_max_angle_deg = 60.0;
  // Embedding = L2-normalise(identity + n), n ~ N(0, (s / sqrt(512))^2 I) per
  // component with s drawn uniformly in [min, max] per detection; the cosine to
  // the identity is then about 1 / sqrt(1 + s^2).
  double face_noise_min = 0.75;
  double face_noise_max = 1.2;
  double body_noise_min = 0.9;
  double body_noise_max = 1.3;

  // ---- Ground truth ----
  bool ground_truth_every_uwb_cycle = false;  // default: at the camera's capture times
};

// The simulated UWB sensor's systematic offset of anchor `anchor` when the
// configuration gives none (anchors[0] generic +0.02 + 0.004 d, anchors[1]
// master -0.01 + 0.006 d, others 0.005 d, metres).
models::RangeOffsetModel BuiltInRangeOffset(size_t anchor);

// Gives every anchor without an offset model the built-in one: the
// configuration of a robot calibrated against the simulated sensor (what
// `tether calibrate uwb` would write). The simulator then uses the same
// models as its truth, and the service's correction cancels them.
void CalibrateForSimulator(config::TetherConfig* config);

// COCO-18 keypoints (measurements.h order) of a person standing at `p_R` on a
// floor at height `floor_z_R_m`, facing `yaw_rad`, in R [m].
std::array<Eigen::Vector3d, kNumKeypoints> SkeletonKeypoints(const Eigen::Vector2d& p_R,
                                                             double yaw_rad, double floor_z_R_m);

// See the file comment. Not thread-safe for Step (thread-compatible).
class Simulator {
 public:
  // Uses config.simulator, config.uwb and config.camera. Errors
  // (InvalidArgument, naming the field): unknown scenario, rates outside
  // (0, 1000] Hz, negative latency or duration, bystanders outside [0, 16],
  // no anchors, bad sigmas, a camera without positive focal lengths, image size
  // or baseline, inconsistent options.
  static absl::StatusOr<std::unique_ptr<Simulator>> Create(const config::TetherConfig& config,
                                                           absl::Time start_time);
  static absl::StatusOr<std::unique_ptr<Simulator>> Create(const config::TetherConfig& config,
                                                           absl::Time start_time,
                                                           const SimulatorOptions& options);

  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  // Appends every event whose available_time is <= until (and not after the end
  // of the run) that an earlier Step has not emitted, in available_time order;
  // ties by sensor (ground truth, odometry, UWB, camera), then sample index.
  // An `until` before now() adds nothing. With simulator.duration_s = 0 the run
  // is endless and `until` must be finite (an infinite one adds nothing).
  void Step(absl::Time until, std::vector<SimEvent>* out);

  // The latest `until` stepped to (start_time before the first Step).
  absl::Time now() const { return now_; }
  absl::Time start_time() const { return start_; }
  // start_time + duration_s, or absl::InfiniteFuture() for an endless run.
  absl::Time end_time() const { return end_; }
  // True once a bounded run has been stepped to its end: no more events.
  bool finished() const { return now_ >= end_; }
  // When the next event Step has not emitted becomes available (so a caller
  // pacing the run in real time can wake for it); InfiniteFuture when none.
  absl::Time NextAvailableTime() const;

  // Unit-norm kEmbeddingDim identity embeddings of a simulated person, to enroll
  // the simulated operator; empty for an unknown id.
  const std::vector<float>& FaceIdentity(const std::string& person_id) const;
  const std::vector<float>& BodyIdentity(const std::string& person_id) const;
  // "operator", "bystander-1", ... ("operator" first).
  std::vector<std::string> PersonIds() const;

  // Ground truth at any time (no side effects; does not advance the run).
  GroundTruth TruthAt(absl::Time t) const;
  // The true (noise-free) range the UWB sensor would report for `true_range_m`
  // from anchor `anchor`, before obstruction bias: true + systematic offset.
  double TrueMeasuredRange(int anchor, double true_range_m) const;

  const Scene& scene() const { return *scene_; }
  const SimulatorOptions& options() const { return options_; }

 private:
  // Sensor streams, in tie-break order.
  enum StreamId { kTruthStream = 0, kOdometryStream, kUwbStream, kCameraStream, kNumStreams };
  struct Stream {
    bool enabled = false;
    double rate_hz = 1.0;
    absl::Duration latency;
    int64_t next = 0;  // index of the next sample to generate
  };
  // Per-anchor obstruction state (UWB stream).
  struct AnchorChannel {
    bool obstructed = false;
    double bias_m = 0.0;
  };
  struct Identity {
    std::vector<float> face;
    std::vector<float> body;
  };

  Simulator() = default;
  double SceneTime(absl::Time t) const { return absl::ToDoubleSeconds(t - start_); }
  absl::Time SampleTime(const Stream& s, int64_t k) const;
  GroundTruth MakeTruth(absl::Time t) const;
  UwbRanging MakeUwb(absl::Time t, int64_t k);
  PersonDetections MakeDetections(absl::Time t, int64_t k);
  Odometry MakeOdometry(absl::Time t) const;
  std::vector<float> NoisyEmbedding(const std::vector<float>& identity, double noise_min,
                                    double noise_max);

  config::SimulatorConfig sim_config_;
  models::UwbConfig uwb_;
  models::CameraConfig camera_;
  SimulatorOptions options_;
  Eigen::Isometry3d X_CR_ = Eigen::Isometry3d::Identity();
  std::vector<models::RangeOffsetModel> true_offsets_;
  absl::Time start_;
  absl::Time end_;
  absl::Time now_;
  std::unique_ptr<Scene> scene_;
  std::array<Stream, kNumStreams> streams_;
  std::vector<AnchorChannel> channels_;
  std::vector<Identity> identities_;
  std::unordered_map<std::string, int> person_index_;
  Rng uwb_rng_{0};
  Rng camera_rng_{0};
};

}  // namespace tether::sim
