#pragma once
// Tracking over time: one constant-velocity Kalman filter per person in the
// odometry frame O, camera detections associated by an assignment over
// Mahalanobis plus appearance cost, the UWB tag associated with the track that
// agrees with it (the operator's), and the followed operator's state machine.
//
// Every measurement is fused at its capture time: a measurement older than the
// newest one processed (camera frames arrive ~100 ms after capture) rolls the
// tracker back to the state before it and re-runs the later measurements
// (buffer and re-run, over TrackingConfig::history).
//
// The tracker never silently switches the followed track to someone else: the
// operator's track changes only when UWB agrees with another track for
// kSwitchCycles consecutive cycles (the tag moved with that person) or that
// track's face or body matches the operator's templates.
//
// Deterministic (a pure function of its inputs and their order). Not
// thread-safe: the engine thread owns it. No gRPC, no OpenCV.

#include <deque>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/time/time.h"
#include "server/config/config.h"
#include "server/identity/identity_scorer.h"
#include "server/tracking/imm_filter.h"
#include "server/measurements/estimates.h"
#include "server/measurements/measurements.h"
#include "server/tracking/cv_filter.h"

namespace tether::tracking {

// A planar pose of R in O.
struct RobotPose {
  Eigen::Vector2d p_OR = Eigen::Vector2d::Zero();
  double yaw_rad = 0.0;
  Eigen::Vector2d ToO(const Eigen::Vector2d& p_R) const;
  Eigen::Vector2d ToR(const Eigen::Vector2d& p_O) const;
  Eigen::Matrix2d R_OR() const;
};

struct TrackerCounters {
  uint64_t uwb_updates = 0;
  uint64_t camera_updates = 0;
  uint64_t gated_uwb = 0;      // UWB cycles (or their flagged ranges) rejected by the chi-square gate
  uint64_t gated_camera = 0;   // detections that matched no track and started one
  uint64_t late = 0;           // measurements fused by re-running history
  uint64_t too_late = 0;       // older than the history: dropped
  // The sensors' time base stepped back past the history (a wall clock set
  // back): every track was dropped and tracking restarted on the new times.
  uint64_t clock_resets = 0;
  uint64_t uwb_errors = 0;     // invalid ranges
  uint64_t obstructed = 0;     // ranges flagged by the obstruction rule
  uint64_t operator_switches = 0;
  uint64_t mirror_splits = 0;  // the operator's track took on its mirror hypothesis
  uint64_t mirror_swaps = 0;   // the mirror became the likelier and was published
};

struct TrackerOutput {
  std::optional<TargetEstimate> target;
  std::vector<TrackEstimate> track_changes;
  // When a late measurement re-ran the history: the estimates of the UWB
  // cycles after it, recomputed with it (oldest first; sequence 0). Not for
  // live subscribers (they want the newest estimate, which `target` is), but
  // for evaluation: the filter's estimate at t with every measurement
  // captured up to t, as the per-frame pipeline's reorder window also waits.
  std::vector<TargetEstimate> revised;
};

class Tracker {
 public:
  // UWB must agree with another track this many consecutive cycles to move
  // the operator to it.
  static constexpr int kSwitchCycles = 10;
  // This many UWB cycles in a row older than the whole history mean the
  // sensors' time base stepped back (a late camera frame is only dropped):
  // the tracker drops its tracks and restarts on the new times.
  static constexpr int kClockStepBackCycles = 10;

  explicit Tracker(const config::TetherConfig& config);

  // The operator to follow ("" = none) and their identity templates
  // (L2-normalised face and body embeddings; may be empty).
  void SetTarget(const std::string& operator_name, std::vector<std::vector<float>> face_templates,
                 std::vector<std::vector<float>> body_templates);
  const std::string& target() const { return target_; }
  // Every enrolled operator's templates: each track's identity (name and
  // confidence in Tracks()) is scored against them (identity/identity_scorer.h).
  void SetGallery(identity::Gallery gallery) { gallery_ = std::move(gallery); }

  TrackerOutput Process(const Measurement& m);
  // When the sensors fall silent (nothing processed for 100 ms before `t`):
  // the followed operator's estimate predicted to `t`, in the state that
  // silence gives (coasting, then lost), at most every 100 ms. Changes no
  // track: a measurement that arrives later is applied as if Idle had not run.
  std::optional<TargetEstimate> Idle(absl::Time t);

  // Live tracks in R at the newest processed time.
  std::vector<TrackEstimate> Tracks() const;
  const TrackerCounters& counters() const { return state_.counters; }
  static constexpr absl::Duration kIdlePeriod = absl::Milliseconds(100);

 private:
  struct Track {
    uint64_t id = 0;
    ImmFilter filter;  // one mode for motion_model cv
    // The mirror hypothesis: the filter reflected across the anchors' line,
    // kept while the ranges cannot tell the side (TrackingConfig's
    // mirror_hypothesis), with its probability (< 0.5: `filter` is the
    // likelier one and is what is published).
    std::optional<ImmFilter> mirror;
    double mirror_weight = 0.0;
    absl::Time time;  // the filter's time
    TrackEstimate::Status status = TrackEstimate::Status::kTentative;
    int hits = 0;
    std::optional<absl::Time> last_camera;
    std::optional<absl::Time> last_uwb;
    std::vector<float> appearance;  // running mean of body embeddings (normalised)
    double face_score = -1.0;       // best recent face cosine to the operator's templates
    double body_score = -1.0;       // running body cosine to the operator's templates
    identity::TrackIdentity identity;  // against every enrolled operator
    // The newest sensor fixes behind the track, for display (robot frame).
    std::optional<SourceFix> uwb_fix, camera_fix;
  };
  // Everything re-run rolls back.
  struct State {
    std::map<uint64_t, Track> tracks;
    uint64_t next_id = 1;
    uint64_t operator_track = 0;
    uint64_t switch_candidate = 0;
    int switch_count = 0;
    TargetState follower = TargetState::kNoTarget;
    std::string follower_reason;
    std::string pending_reason;  // an operator-track change, for the next reason

    bool reacquiring = false;
    int reacquire_confirmations = 0;
    std::optional<absl::Time> newest;
    TrackerCounters counters;
  };
  struct HistoryEntry {
    absl::Time capture;
    Measurement m;
    State before;
  };

  // Applies one measurement to state_ at its capture time.
  // emit: publish a target estimate; revise: make one for `revised` (no
  // sequence number, no state-change bookkeeping).
  TrackerOutput Apply(const Measurement& m, bool emit, bool revise = false);
  void ApplyCamera(const PersonDetections& d, std::vector<TrackEstimate>* changes);
  // A camera fix's covariance (in R) as the tracker uses it: plus the
  // frame-to-frame persistent error across the line of sight
  // (TrackingConfig::camera_persistent_sigma_tangential_m).
  Eigen::Matrix2d WithPersistentError(const models::Gaussian2& fix_R) const;
  // Ends the range bias states of every track's filters whose anchor's range
  // is no longer flagged, and starts one for a newly flagged anchor on each
  // track the camera saw within camera_fresh of t (decisions/0016).
  void SyncRangeBiases(const std::vector<models::CorrectedRange>& corrected, absl::Time t);
  void ApplyUwb(const UwbRanging& r, std::vector<TrackEstimate>* changes);
  void PredictAll(absl::Time t);
  // The operator's track had a UWB update within TrackingConfig::uwb_fresh of t.
  bool UwbFresh(absl::Time t) const;
  // The camera saw `track` within TrackingConfig::camera_fresh of t.
  bool CameraFresh(const Track& track, absl::Time t) const;
  // How long ago either sensor last updated the track.
  static absl::Duration Unseen(const Track& track, absl::Time t);
  // Deletes (and announces) the tracks unseen for longer than their limit at
  // t: tentative ones after kTentativeTimeout, the operator's after
  // lost_after, the others after delete_after.
  void ExpireUnseen(absl::Time t, std::vector<TrackEstimate>* changes);
  // ExpireUnseen, then confirmed tracks unseen for coast_after coast.
  void Lifecycle(absl::Time t, std::vector<TrackEstimate>* changes);
  void UpdateFollower(absl::Time t);
  TargetEstimate MakeTarget(absl::Time t, bool revision = false);
  // Drops every track and the history (after a step back of the time base);
  // appends the deletions to `changes`.
  void RestartOnNewTimeBase(std::vector<TrackEstimate>* changes);
  TrackEstimate ToEstimate(const Track& track, const RobotPose& pose) const;
  // The track's position covariance in O as published: with a mirror
  // hypothesis, the second moment about the likelier mean.
  static Eigen::Matrix2d PublishedPositionCov(const Track& track);
  // The two anchors' line in O (a point on it, its unit normal).
  struct AnchorLine {
    Eigen::Vector2d point, normal;
  };
  // The mirror hypothesis (TrackingConfig::mirror_hypothesis): take it on when
  // enough of the track's position lies beyond the line; after a range update
  // of both, reweigh them by their log-likelihoods, publish the likelier, and
  // drop the mirror when it is unlikely or both are on one side.
  void MaybeSplitMirror(const AnchorLine& line, Track* track);
  void WeighMirror(const AnchorLine& line, double log_l, double mirror_log_l, Track* track);
  RobotPose PoseAt(absl::Time t) const;
  double OperatorSimilarity(const std::vector<float>& e,
                            const std::vector<std::vector<float>>& templates) const;
  void SetOperatorTrack(uint64_t id, const std::string& reason);
  Track& NewTrack(absl::Time t, const Eigen::Vector2d& p_O, const Eigen::Matrix2d& cov_O);

  config::TetherConfig config_;
  std::string target_;
  std::vector<std::vector<float>> face_templates_, body_templates_;
  identity::Gallery gallery_;
  double gate1_, gate2_;  // chi-square gates for 1 and 2 degrees of freedom
  State state_;
  std::deque<HistoryEntry> history_;
  // What was published: never rolled back by a re-run.
  uint64_t sequence_ = 0;
  std::optional<absl::Time> last_idle_;  // Idle()'s newest estimate
  TargetState emitted_ = TargetState::kNoTarget;
  bool emitted_any_ = false;
  std::map<absl::Time, Odometry> odometry_;  // robot poses by capture time
  int too_late_run_ = 0;  // consecutive UWB cycles older than the history
};

}  // namespace tether::tracking
