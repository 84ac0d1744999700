#pragma once
// Accuracy evaluation against the simulator's ground truth (docs/accuracy.md):
// runs one seeded scenario, or a tetherd recording, as fast as possible (no
// threads, no wall clock) and measures, against the operator's true position
// in the robot frame R at each estimate's measurement time,
//   - each sensor alone: the closed-form two-anchor UWB fix (eq. 4-7, on the
//     corrected ranges, with the mirror solution nearest the truth: an oracle
//     front/back) and the camera person fix (eq. 11-23) of the detection
//     nearest the truth (within 1 m: an oracle association);
//   - the paper's per-frame pipeline (server/engine/pipeline.h), fed through
//     the engine's reorder queue, on its fused (TRACKING) outputs and, on the
//     same instants, its UWB and camera sources;
//   - the tracker (server/tracking/tracker.h), fed in arrival order, for both
//     UWB update variants (ranges and closed form): RMSE, NEES and 95 %
//     ellipse coverage, identity switches onto bystanders, re-acquisition
//     time after the operator re-enters the camera's view, time in state;
//   - pass/fail against the project's accuracy targets.
//
// Errors e = estimate - truth [m]; RMSE per axis (x forward, y left) and total
// sqrt(mean(|e|^2)). NEES = e^T P^-1 e with P the estimate's 2x2 position
// covariance: chi-square with 2 degrees of freedom for a consistent
// estimator (mean 2, 95 % of samples <= 5.991).
//
// The accumulators are small value classes (thread-compatible). RunScenario
// is a pure function of its arguments (deterministic, bit for bit for one
// build); it reads no files and no clock. RunRecording reads its file.

#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/config/config.h"
#include "server/measurements/estimates.h"
#include "server/measurements/measurements.h"

namespace tether::evaluation {

// chi-square(2) quantile at 95 %: -2 ln(0.05).
inline constexpr double kChiSquare2At95 = 5.991464547107979;
// Number of TargetState values (kTracking .. kSearching).
inline constexpr int kNumTargetStates = 8;

// ---------------------------------------------------------------------------
// Metric accumulators.

// Root-mean-square of 2-D errors, per axis and total.
class RmseAccumulator {
 public:
  void Add(const Eigen::Vector2d& error);
  int64_t count() const { return count_; }
  // NaN when empty.
  double x() const;
  double y() const;
  double total() const;  // sqrt(mean(ex^2 + ey^2))

 private:
  int64_t count_ = 0;
  double sum_xx_ = 0.0;
  double sum_yy_ = 0.0;
};

// NEES and 95 % ellipse coverage of 2-D Gaussian estimates.
class ConsistencyAccumulator {
 public:
  // A covariance that is not finite and positive definite is not scored
  // (counted in invalid()).
  void Add(const Eigen::Vector2d& error, const Eigen::Matrix2d& cov);
  int64_t count() const { return count_; }
  int64_t invalid() const { return invalid_; }
  double mean_nees() const;   // NaN when empty; 2 for a consistent estimator
  double coverage95() const;  // fraction with NEES <= kChiSquare2At95; NaN when empty

 private:
  int64_t count_ = 0;
  int64_t invalid_ = 0;
  int64_t inside_ = 0;
  double sum_nees_ = 0.0;
};

// Whom an estimate sits on, from the ground truth at its time.
enum class Identity { kNobody, kOperator, kBystander };

// The person nearest `p_R` within `radius_m` (inclusive): kOperator or
// kBystander; kNobody when nobody is that close.
Identity ClassifyEstimate(const Eigen::Vector2d& p_R, const GroundTruth& truth,
                          double radius_m = 0.7);

// Counts moves of an estimate from the operator onto a bystander, the way
// the CLEAR MOT metrics count identity switches (Bernardin and Stiefelhagen,
// 2008): the person an estimate is matched to keeps the match while the
// estimate stays within the radius of them; only then does the person nearest
// it within the radius take over (nobody: no match). A switch is a match on a
// bystander whose previous match (skipping outputs matched to nobody) was the
// operator, so operator -> nobody -> bystander counts once and bystander ->
// bystander does not count again.
//
// For reference it also counts the same transitions of the nearest-person
// label (ClassifyEstimate, no persistence): where a bystander passes within
// the radius of the operator an accurate estimate can be nearer the bystander
// for a moment and that label flickers, each flicker counting.
class SwitchCounter {
 public:
  void Add(const Eigen::Vector2d& p_R, const GroundTruth& truth, double radius_m = 0.7);
  int64_t switches() const { return persistent_.switches; }
  int64_t nearest_label_switches() const { return nearest_.switches; }
  // Outputs by their (persistent) match.
  int64_t labelled() const { return operator_ + bystander_; }  // matched to somebody
  int64_t on_operator() const { return operator_; }
  int64_t on_bystander() const { return bystander_; }
  int64_t total() const { return total_; }

 private:
  struct Transitions {
    Identity last = Identity::kNobody;
    int64_t switches = 0;
    void Add(Identity label);
  };
  std::string matched_;  // the id of the person matched last; empty: nobody
  Transitions persistent_, nearest_;
  int64_t operator_ = 0;
  int64_t bystander_ = 0;
  int64_t total_ = 0;
};

// Time from each return of the operator into the camera's view until an
// estimator publishes the TRACKING state.
//
// A return is the first in-view visibility sample after at least
// `min_absence` of out-of-view samples (measured from the first out-of-view
// one; a run that starts out of view counts from its first sample). The
// return is reacquired by the first output (smallest available time) in
// TRACKING whose measurement time is in [return, end of that in-view
// interval); the reacquisition time is that output's available time (when a
// consumer has it) minus the return. A return with no such output is missed,
// unless its in-view interval runs to the last sample and lasts less than
// `censor_window`: the run ended too soon to tell (censored, not counted).
// Feed samples and outputs in any order; Compute() sorts.
class ReacquisitionTimer {
 public:
  explicit ReacquisitionTimer(absl::Duration min_absence = absl::Seconds(1),
                              absl::Duration censor_window = absl::Seconds(1))
      : min_absence_(min_absence), censor_window_(censor_window) {}
  void AddVisibility(absl::Time t, bool in_view);
  void AddOutput(absl::Time measurement_time, absl::Time available_time, TargetState state);

  struct Result {
    int64_t returns = 0;  // re-entries after >= min_absence out of view
    int64_t reacquired = 0;
    int64_t missed = 0;    // returns - reacquired
    int64_t censored = 0;  // returns too close to the end of the run (not in `returns`)
    double mean_s = std::numeric_limits<double>::quiet_NaN();  // over the reacquired
    double max_s = std::numeric_limits<double>::quiet_NaN();
    std::vector<double> times_s;  // per reacquired return, in time order
  };
  Result Compute() const;

 private:
  struct Sample {
    absl::Time t;
    bool in_view;
  };
  struct Output {
    absl::Time measurement_time;
    absl::Time available_time;
  };
  absl::Duration min_absence_;
  absl::Duration censor_window_;
  std::vector<Sample> samples_;
  std::vector<Output> tracking_;  // outputs in TRACKING only
};

// Fraction of outputs in each TargetState.
class StateCounter {
 public:
  void Add(TargetState s);
  int64_t total() const { return total_; }
  // NaN when empty.
  double fraction(TargetState s) const;

 private:
  std::array<int64_t, kNumTargetStates> counts_{};
  int64_t total_ = 0;
};

// ---------------------------------------------------------------------------
// Results.

struct Rmse {
  int64_t n = 0;
  double x_m = std::numeric_limits<double>::quiet_NaN();
  double y_m = std::numeric_limits<double>::quiet_NaN();
  double total_m = std::numeric_limits<double>::quiet_NaN();
};
Rmse ToRmse(const RmseAccumulator& a);

struct Consistency {
  int64_t n = 0;
  int64_t invalid = 0;
  double mean_nees = std::numeric_limits<double>::quiet_NaN();
  double coverage95 = std::numeric_limits<double>::quiet_NaN();
};
Consistency ToConsistency(const ConsistencyAccumulator& a);

struct Switches {
  int64_t switches = 0;                // SwitchCounter: matches kept while within 0.7 m
  int64_t nearest_label_switches = 0;  // the same, by the nearest person's label
  int64_t labelled = 0;                // outputs matched to somebody
  int64_t on_bystander = 0;            // of those, to a bystander
};

// Consistency of the outputs in one TargetState, with the per-axis ratios
// mean(e_x^2 / P_xx) and mean(e_y^2 / P_yy) (1 for an honest variance on that
// axis, below 1 too wide, above 1 too narrow).
struct StateConsistency {
  Consistency consistency;
  double x_ratio = std::numeric_limits<double>::quiet_NaN();
  double y_ratio = std::numeric_limits<double>::quiet_NaN();
};

// What any estimator (per-frame pipeline or tracker) scores.
struct EstimatorResult {
  int64_t outputs = 0;  // every published estimate
  int64_t with_position = 0;
  Rmse all;                 // every output with a position
  Consistency consistency;  // the same outputs
  Switches identity;
  ReacquisitionTimer::Result reacquisition;
  std::array<double, kNumTargetStates> time_in_state{};  // fractions, by TargetState
  std::array<StateConsistency, kNumTargetStates> consistency_by_state{};  // by TargetState
};

struct PerFrameResult {
  EstimatorResult estimator;
  // The paired instants: TRACKING outputs (a UWB fix fused with a camera fix).
  Rmse fused;
  Rmse uwb_source;     // the UWB fix of the pair (mirror chosen by the pairing)
  Rmse camera_source;  // the camera fix of the pair, at its own capture time
  // The same pipeline fusing the camera fix with the UWB ranges linearised at
  // the fused position (fusion.ranges_at_fused), on its own paired instants.
  Rmse fused_ranges_at_fused;
  double mean_pairing_gap_s = std::numeric_limits<double>::quiet_NaN();  // |t_uwb - t_camera|
  uint64_t late_measurements = 0;  // the reorder queue's late count
};

struct TrackerResult {
  std::string variant;  // "ranges" or "closed_form"
  EstimatorResult estimator;
  // At the per-frame pipeline's paired instants: the tracker output nearest
  // in measurement time (within 10 ms; of several at that time, the last
  // published, i.e. the one revised with the late camera frame).
  Rmse at_paired;
  int64_t paired_unmatched = 0;  // paired instants with no tracker output within 10 ms
  // The same with the tracker's revisions (TrackerOutput::revised): its
  // estimate at the instant once every measurement captured by then has
  // arrived, as the per-frame pipeline's reorder window waits for the camera.
  // The tracker / fused target compares this one, like with like.
  Rmse at_paired_revised;
  uint64_t late = 0;  // counters(): fused by re-running history
  uint64_t too_late = 0;
  uint64_t operator_switches = 0;  // the tracker's own count of operator-track changes
  uint64_t mirror_splits = 0;      // counters(): mirror hypotheses taken on, and published
  uint64_t mirror_swaps = 0;
};

// A target: pass (absent when it does not apply to the scenario).
struct Targets {
  // Per-frame fusion RMSE < UWB-source RMSE and < camera-source RMSE, on x and
  // on y, at the paired instants.
  std::optional<bool> fusion_beats_sensors;
  // Tracker RMSE at the paired instants (total) <= 0.7 x per-frame fused RMSE
  // (total); per tracker variant, in TrackerResult order.
  std::array<std::optional<bool>, 2> tracker_vs_fusion;
  std::array<double, 2> tracker_vs_fusion_ratio{};  // tracker / fused
  // Tracker 95 % coverage in [0.93, 0.97].
  std::array<std::optional<bool>, 2> coverage;
  // No tracker switch onto a bystander ("crossing" and "default" only).
  std::array<std::optional<bool>, 2> no_bystander_switch;
  // Every return of the operator reacquired within 1 s (scenarios with returns).
  std::array<std::optional<bool>, 2> reacquisition;
};

struct ScenarioResult {
  std::string scenario;   // the scenario's name, or the recording's file name
  std::string recording;  // the recording's path (RunRecording); empty for a scenario
  bool ground_truth = true;  // false: a recording without it (errors not scored)
  uint64_t seed = 0;
  double duration_s = 0.0;
  int bystanders = 0;
  int64_t uwb_cycles = 0;
  int64_t camera_frames = 0;
  int64_t operator_in_view_frames = 0;  // camera frames with the operator in the view (truth)

  // Sensors alone.
  Rmse uwb_only;
  Rmse uwb_only_los;         // the cycles where the obstruction rule flags no range
  int64_t uwb_unsolved = 0;  // cycles without a fix (dropped range, no intersection)
  Rmse camera_only;          // n = frames where the operator was detected (within 1 m)
  // The sensors' covariance models on the same instants.
  Consistency uwb_only_nees;
  Consistency uwb_only_los_nees;
  Consistency camera_only_nees;

  PerFrameResult per_frame;
  std::array<TrackerResult, 2> trackers;  // ranges, closed_form
  Targets targets;
};

// ---------------------------------------------------------------------------
// Running.

struct EvaluationOptions {
  std::string scenario = "default";
  uint64_t seed = 1;
  double duration_s = 60.0;  // > 0
  // When set, one CSV row (TraceHeader()) per scored output with a position,
  // for every estimator: the per-output errors and covariances behind the
  // RMSE, NEES and coverage figures, to find where a covariance is too wide
  // or too narrow (by state, by time).
  std::ostream* trace = nullptr;
};

// The header line of the trace (with its newline): scenario, estimator
// (per_frame, tracker_ranges, tracker_closed_form), measurement time [s since
// the scenario start], the estimate's TargetState name, the operator's true
// position in R, the error (estimate - truth) and the 2x2 position
// covariance in R [m, m^2], its NEES.
std::string TraceHeader();

// The configuration an evaluation runs with: `base` with simulator.scenario,
// seed and duration_s from `options` (realtime_factor 0), calibrated for the
// simulator (sim::CalibrateForSimulator: every UWB anchor without an offset
// model gets the simulated sensor's built-in one, sim::BuiltInRangeOffset), so
// that the service's range correction cancels the simulated systematic error:
// a calibrated robot. RunScenario also tells the simulator to take exactly
// these models as its truth.
config::TetherConfig EvaluationConfig(const config::TetherConfig& base,
                                      const EvaluationOptions& options);

// Runs one scenario (see the file comment). `base` is DefaultConfig() or a
// loaded file; EvaluationConfig is applied here. Errors: the simulator's
// (unknown scenario, bad configuration, InvalidArgument), fewer than two UWB
// anchors, a duration that is not positive and finite.
absl::StatusOr<ScenarioResult> RunScenario(const config::TetherConfig& base,
                                           const EvaluationOptions& options);

// Evaluates a tetherd recording (server/recording) as RunScenario evaluates a
// scenario: its inputs in their recorded arrival order (the replay's, through
// MakeReplaySource), its target changes where they were recorded (the
// operator and the templates the tracker matched against), scored against
// its ground-truth records (interpolated between samples up to 250 ms apart;
// outputs outside them are not scored; without any, only the time in each
// state and the counters are measured). `config`: the configuration to run
// with; nullopt = the recording's own (its header; empty = the built-in
// defaults). The reorder window is the largest recorded capture-to-arrival
// delay plus 20 ms. Errors: unreadable or malformed recordings (naming the
// record), fewer than two UWB anchors.
absl::StatusOr<ScenarioResult> RunRecording(const std::string& path,
                                            const std::optional<config::TetherConfig>& config,
                                            std::ostream* trace = nullptr);

// ---------------------------------------------------------------------------
// Writers.

// One JSON object on one line (no trailing newline). NaN becomes null, a
// target that does not apply becomes null.
std::string ScenarioJson(const ScenarioResult& result);

// The whole report as Markdown: the command that produced it, the tables
// (every scenario, both tracker variants), the targets, and what each metric
// means. `command` is the command line to state at the top.
std::string MarkdownReport(const std::vector<ScenarioResult>& results, const std::string& command);

}  // namespace tether::evaluation
