#pragma once
// The per-frame pipeline (the paper's, section 5): every UWB cycle gives a fix
// (both mirror solutions); the camera frame nearest in time gives person fixes;
// the person fix that agrees with the UWB fix (Mahalanobis gate) picks the
// front/back solution and is fused with it (eq. 24-25). No filtering over time:
// that is the tracker's job (server/tracking).
//
// Deterministic: the outputs are a pure function of the inputs and their
// order, so a recording replays exactly. Not thread-safe: the engine thread
// owns it.

#include <deque>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/time/time.h"
#include "server/config/config.h"
#include "server/measurements/estimates.h"
#include "server/measurements/measurements.h"
#include "server/models/camera.h"

namespace tether {

// Counters a status page shows, per sensor.
struct SensorCounters {
  uint64_t measurements = 0;
  uint64_t errors = 0;    // invalid measurements (model errors)
  uint64_t rejected = 0;  // obstructed-and-dropped ranges, gated camera fixes
  uint64_t obstructed = 0;
  std::optional<absl::Time> last_capture_time;
};

struct PipelineOutput {
  std::optional<TargetEstimate> target;   // a new estimate of the followed operator
  std::vector<TrackEstimate> track_changes;  // tracks created, moved or deleted
};

class Pipeline {
 public:
  explicit Pipeline(const config::TetherConfig& config);

  // The operator to follow ("operators/{id}"), or "" for none. The UWB tag is
  // worn by the followed operator. With templates (L2-normalised body
  // embeddings), a camera person whose body embedding does not match them is
  // not paired with the UWB fix (the paper picks the operator by identity).
  void SetTarget(const std::string& operator_name,
                 std::vector<std::vector<float>> body_templates = {});
  const std::string& target() const { return target_; }

  PipelineOutput Process(const Measurement& m);

  const SensorCounters& uwb_counters() const { return uwb_counters_; }
  const SensorCounters& camera_counters() const { return camera_counters_; }
  uint64_t fusion_rejections() const { return fusion_rejections_; }
  // Live tracks (not deleted), by id.
  std::vector<TrackEstimate> Tracks() const;

 private:
  struct CameraFrame {
    absl::Time capture_time;
    std::vector<models::Gaussian2> people;  // ground-plane fixes in R
    std::vector<uint64_t> track_ids;        // the track each person fed
    std::vector<bool> may_be_operator;      // not ruled out by identity
    bool fused = false;                     // already fused with a UWB cycle
  };
  struct HeldRange {
    double range_m = 0.0;
    double sigma_m = 0.0;
    absl::Time time;
  };
  // A UWB cycle's corrected ranges (after the drop policy's hold).
  struct UwbCycle {
    absl::Time time;
    std::vector<models::CorrectedRange> ranges;
  };
  struct Track {
    TrackEstimate estimate;
    int hits = 0;
    absl::Time last_seen;
  };

  PipelineOutput ProcessUwb(const UwbRanging& r);
  // Both mirror candidates (two anchors) or the unique least-squares fix;
  // empty when the ranges give none (counted as a UWB error if
  // `count_errors`: not for the interpolated ranges, which are not a cycle).
  std::vector<models::Gaussian2> SolveCandidates(const std::vector<models::CorrectedRange>& ranges,
                                                 bool count_errors = true);
  // `ranges` (captured at `now`) and the previous cycle's, interpolated
  // linearly to `at` in [previous, now); nullopt when off
  // (fusion.interpolate_ranges), either cycle lacks a range, or the cycles
  // are more than 2 x max_pairing_gap apart.
  std::optional<std::vector<models::CorrectedRange>> InterpolatedRanges(
      const std::optional<UwbCycle>& previous, absl::Time at, absl::Time now,
      const std::vector<models::CorrectedRange>& ranges) const;
  PipelineOutput ProcessCamera(const PersonDetections& d);
  TargetEstimate NewEstimate(absl::Time t, TargetState state);
  // Assigns person fixes to tracks (greedy nearest neighbour inside the gate);
  // returns the track id of each fix and appends changes.
  std::vector<uint64_t> UpdateTracks(absl::Time t, const std::vector<models::Gaussian2>& fixes,
                                     std::vector<TrackEstimate>* changes);
  void MarkUwbTrack(uint64_t track_id, std::vector<TrackEstimate>* changes);

  config::TetherConfig config_;
  std::string target_;
  std::vector<std::vector<float>> body_templates_;
  uint64_t sequence_ = 0;

  std::optional<CameraFrame> last_frame_;
  std::vector<std::optional<HeldRange>> held_ranges_;  // per anchor, for the drop policy
  std::optional<models::Gaussian2> last_target_;      // last published position
  std::optional<absl::Time> last_target_time_;
  std::optional<absl::Time> last_uwb_fix_time_;
  std::optional<UwbCycle> last_cycle_;  // for interpolating to a frame's time

  std::map<uint64_t, Track> tracks_;
  uint64_t next_track_id_ = 1;
  uint64_t uwb_track_ = 0;  // the track the tag is associated with (0 = none)

  SensorCounters uwb_counters_;
  SensorCounters camera_counters_;
  uint64_t fusion_rejections_ = 0;
};

}  // namespace tether
