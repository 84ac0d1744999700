#include "server/evaluation/evaluation.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <memory>
#include <utility>

#include "Eigen/Cholesky"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "server/common/status_macros.h"
#include "server/engine/ordered_queue.h"
#include "server/engine/pipeline.h"
#include "server/engine/source.h"
#include "server/recording/recording.h"
#include "server/models/camera.h"
#include "server/models/uwb.h"
#include "server/sim/scenarios.h"
#include "server/sim/simulator.h"
#include "server/tools/json_writer.h"
#include "server/tracking/tracker.h"

namespace tether::evaluation {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
// The followed operator's resource name and the simulator's id for them.
constexpr char kOperatorName[] = "operators/sim-operator";
constexpr char kOperatorId[] = "operator";
// Camera-only oracle association radius [m].
constexpr double kCameraOracleRadiusM = 1.0;
// Identity classification radius [m].
constexpr double kIdentityRadiusM = 0.7;
// Tracker outputs farther than this in time from a paired instant do not match it.
constexpr absl::Duration kPairingTolerance = absl::Milliseconds(10);
// The first tracker output after a paired instant matches it if this close
// (one UWB period at 50 Hz).
constexpr absl::Duration kAfterTolerance = absl::Milliseconds(20);
// Margin of the per-frame pipeline's reorder window over the camera latency
// (as server/engine/simulator_source.cc).
constexpr absl::Duration kReorderMargin = absl::Milliseconds(20);
// Simulation slice per Step.
constexpr absl::Duration kStepSlice = absl::Seconds(1);
// Targets.
constexpr double kTrackerVsFusionRatio = 0.7;
constexpr double kCoverageMin = 0.93;
constexpr double kCoverageMax = 0.97;
constexpr double kReacquireMaxS = 1.0;

// Every TargetState, in enum order (a new state must be added here and to
// kNumTargetStates, or it is counted in the total but in no fraction).
constexpr std::array<TargetState, kNumTargetStates> kAllStates = {
    TargetState::kTracking, TargetState::kUwbOnly,     TargetState::kCameraOnly,
    TargetState::kCoasting, TargetState::kReacquiring, TargetState::kLost,
    TargetState::kNoTarget, TargetState::kSearching};

int StateIndex(TargetState s) {
  for (int i = 0; i < kNumTargetStates; ++i) {
    if (kAllStates[i] == s) return i;
  }
  return -1;
}

const char* kVariantNames[2] = {"ranges", "closed_form"};

}  // namespace

// ---------------------------------------------------------------------------
// Accumulators.

void RmseAccumulator::Add(const Eigen::Vector2d& error) {
  ++count_;
  sum_xx_ += error.x() * error.x();
  sum_yy_ += error.y() * error.y();
}

double RmseAccumulator::x() const {
  return count_ > 0 ? std::sqrt(sum_xx_ / static_cast<double>(count_)) : kNaN;
}
double RmseAccumulator::y() const {
  return count_ > 0 ? std::sqrt(sum_yy_ / static_cast<double>(count_)) : kNaN;
}
double RmseAccumulator::total() const {
  return count_ > 0 ? std::sqrt((sum_xx_ + sum_yy_) / static_cast<double>(count_)) : kNaN;
}

void ConsistencyAccumulator::Add(const Eigen::Vector2d& error, const Eigen::Matrix2d& cov) {
  if (!error.allFinite() || !cov.allFinite()) {
    ++invalid_;
    return;
  }
  const Eigen::Matrix2d sym = 0.5 * (cov + cov.transpose());
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(sym);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive() || !(ldlt.vectorD().minCoeff() > 0.0)) {
    ++invalid_;
    return;
  }
  const double nees = error.dot(ldlt.solve(error));
  if (!std::isfinite(nees)) {
    ++invalid_;
    return;
  }
  ++count_;
  sum_nees_ += nees;
  if (nees <= kChiSquare2At95) ++inside_;
}

double ConsistencyAccumulator::mean_nees() const {
  return count_ > 0 ? sum_nees_ / static_cast<double>(count_) : kNaN;
}
double ConsistencyAccumulator::coverage95() const {
  return count_ > 0 ? static_cast<double>(inside_) / static_cast<double>(count_) : kNaN;
}

std::string TraceHeader() {
  return "scenario,estimator,t_s,state,truth_x_m,truth_y_m,error_x_m,error_y_m,p_xx,p_xy,p_yy,"
         "nees\n";
}

namespace {

// The person nearest p_R within radius_m (inclusive), or nullptr. Strictly
// nearer wins; on an exact tie the operator keeps it.
const GroundTruth::Person* NearestPerson(const Eigen::Vector2d& p_R, const GroundTruth& truth,
                                         double radius_m) {
  const GroundTruth::Person* nearest = nullptr;
  double best = radius_m;
  for (const GroundTruth::Person& person : truth.people) {
    const double d = (person.p_R - p_R).norm();
    if (d < best || (d == best && (nearest == nullptr || person.is_operator))) {
      nearest = &person;
      best = d;
    }
  }
  return nearest;
}

Identity IdentityOf(const GroundTruth::Person* person) {
  if (person == nullptr) return Identity::kNobody;
  return person->is_operator ? Identity::kOperator : Identity::kBystander;
}

}  // namespace

Identity ClassifyEstimate(const Eigen::Vector2d& p_R, const GroundTruth& truth, double radius_m) {
  return IdentityOf(NearestPerson(p_R, truth, radius_m));
}

void SwitchCounter::Transitions::Add(Identity label) {
  if (label == Identity::kNobody) return;
  if (label == Identity::kBystander && last == Identity::kOperator) ++switches;
  last = label;
}

void SwitchCounter::Add(const Eigen::Vector2d& p_R, const GroundTruth& truth, double radius_m) {
  ++total_;
  nearest_.Add(ClassifyEstimate(p_R, truth, radius_m));

  const GroundTruth::Person* match = nullptr;
  for (const GroundTruth::Person& person : truth.people) {
    if (!matched_.empty() && person.id == matched_ && (person.p_R - p_R).norm() <= radius_m) {
      match = &person;  // the previous match still holds
      break;
    }
  }
  if (match == nullptr) match = NearestPerson(p_R, truth, radius_m);
  matched_ = match != nullptr ? match->id : std::string();
  const Identity label = IdentityOf(match);
  if (label == Identity::kOperator) ++operator_;
  if (label == Identity::kBystander) ++bystander_;
  persistent_.Add(label);
}

void ReacquisitionTimer::AddVisibility(absl::Time t, bool in_view) {
  samples_.push_back({t, in_view});
}

void ReacquisitionTimer::AddOutput(absl::Time measurement_time, absl::Time available_time,
                                   TargetState state) {
  if (state == TargetState::kTracking) tracking_.push_back({measurement_time, available_time});
}

ReacquisitionTimer::Result ReacquisitionTimer::Compute() const {
  Result result;
  std::vector<Sample> samples = samples_;
  std::stable_sort(samples.begin(), samples.end(),
                   [](const Sample& a, const Sample& b) { return a.t < b.t; });
  if (samples.empty()) return result;
  const absl::Time last_sample = samples.back().t;

  // Each return: its time and the end of its in-view interval (the first
  // out-of-view sample after it, or infinite future).
  struct Return {
    absl::Time t;
    absl::Time end;
  };
  std::vector<Return> returns;
  std::optional<absl::Time> out_since;  // first out-of-view sample of the current absence
  bool in_view = false;
  for (size_t i = 0; i < samples.size(); ++i) {
    const Sample& s = samples[i];
    if (!s.in_view) {
      if (in_view || i == 0) out_since = s.t;
      in_view = false;
      continue;
    }
    if (!in_view && out_since && s.t - *out_since >= min_absence_) {
      Return r{s.t, absl::InfiniteFuture()};
      for (size_t j = i + 1; j < samples.size(); ++j) {
        if (!samples[j].in_view) {
          r.end = samples[j].t;
          break;
        }
      }
      returns.push_back(r);
    }
    in_view = true;
    out_since.reset();
  }

  for (const Return& r : returns) {
    std::optional<absl::Time> first;
    for (const Output& o : tracking_) {
      if (o.measurement_time < r.t || o.measurement_time >= r.end) continue;
      if (!first || o.available_time < *first) first = o.available_time;
    }
    if (first) {
      ++result.returns;
      ++result.reacquired;
      result.times_s.push_back(absl::ToDoubleSeconds(*first - r.t));
    } else if (r.end == absl::InfiniteFuture() && last_sample - r.t < censor_window_) {
      ++result.censored;
    } else {
      ++result.returns;
      ++result.missed;
    }
  }
  if (!result.times_s.empty()) {
    double sum = 0.0, max = 0.0;
    for (double t : result.times_s) {
      sum += t;
      max = std::max(max, t);
    }
    result.mean_s = sum / static_cast<double>(result.times_s.size());
    result.max_s = max;
  }
  return result;
}

void StateCounter::Add(TargetState s) {
  const int i = StateIndex(s);
  if (i >= 0) ++counts_[i];
  ++total_;
}

double StateCounter::fraction(TargetState s) const {
  const int i = StateIndex(s);
  if (total_ == 0 || i < 0) return kNaN;
  return static_cast<double>(counts_[i]) / static_cast<double>(total_);
}

Rmse ToRmse(const RmseAccumulator& a) {
  Rmse r;
  r.n = a.count();
  r.x_m = a.x();
  r.y_m = a.y();
  r.total_m = a.total();
  return r;
}

Consistency ToConsistency(const ConsistencyAccumulator& a) {
  Consistency c;
  c.n = a.count();
  c.invalid = a.invalid();
  c.mean_nees = a.mean_nees();
  c.coverage95 = a.coverage95();
  return c;
}

// ---------------------------------------------------------------------------
// Configuration.

config::TetherConfig EvaluationConfig(const config::TetherConfig& base,
                                      const EvaluationOptions& options) {
  config::TetherConfig config = base;
  config.source = config::SourceKind::kSimulator;
  config.simulator.scenario = options.scenario;
  config.simulator.seed = options.seed;
  config.simulator.duration_s = options.duration_s;
  config.simulator.realtime_factor = 0.0;
  sim::CalibrateForSimulator(&config);
  return config;
}

// ---------------------------------------------------------------------------
// Running.

namespace {

// One published estimate and when a consumer had it.
struct Output {
  absl::Time available_time;
  TargetEstimate estimate;
};

const GroundTruth::Person* FindOperator(const GroundTruth& truth) {
  for (const GroundTruth::Person& p : truth.people) {
    if (p.is_operator) return &p;
  }
  return nullptr;
}

// Where the people truly were: the simulator's exact paths, or a recording's
// ground-truth samples.
class Truth {
 public:
  virtual ~Truth() = default;
  // Everyone at t (no people: t is outside what the source knows).
  virtual GroundTruth At(absl::Time t) const = 0;
  virtual absl::Time start() const = 0;
};

class SimulatorTruth final : public Truth {
 public:
  explicit SimulatorTruth(const sim::Simulator& sim) : sim_(sim) {}
  GroundTruth At(absl::Time t) const override { return sim_.TruthAt(t); }
  absl::Time start() const override { return sim_.start_time(); }

 private:
  const sim::Simulator& sim_;
};

// A recording's ground truth: each person's position between the samples
// around t, cubic Hermite with the recorded velocities (as the UWB
// calibration reads it); nobody where the samples are more than kMaxGap
// apart or t is outside them.
class RecordedTruth final : public Truth {
 public:
  static constexpr absl::Duration kMaxGap = absl::Milliseconds(250);

  RecordedTruth(absl::Time start, std::vector<GroundTruth> samples)
      : start_(start), samples_(std::move(samples)) {
    std::stable_sort(samples_.begin(), samples_.end(),
                     [](const GroundTruth& a, const GroundTruth& b) { return a.time < b.time; });
  }
  bool empty() const { return samples_.empty(); }
  absl::Time start() const override { return start_; }

  GroundTruth At(absl::Time t) const override {
    GroundTruth out;
    out.time = t;
    const auto hi = std::lower_bound(
        samples_.begin(), samples_.end(), t,
        [](const GroundTruth& g, absl::Time x) { return g.time < x; });
    if (hi != samples_.end() && hi->time == t) return *hi;
    if (hi == samples_.end() || hi == samples_.begin()) return out;
    const GroundTruth& a = *(hi - 1);
    const GroundTruth& b = *hi;
    if (b.time - a.time > kMaxGap) return out;
    const double dt = absl::ToDoubleSeconds(b.time - a.time);
    const double u = absl::ToDoubleSeconds(t - a.time) / dt;
    const double h00 = 2 * u * u * u - 3 * u * u + 1, h10 = u * u * u - 2 * u * u + u;
    const double h01 = -2 * u * u * u + 3 * u * u, h11 = u * u * u - u * u;
    for (const GroundTruth::Person& pa : a.people) {
      for (const GroundTruth::Person& pb : b.people) {
        if (pb.id != pa.id) continue;
        GroundTruth::Person p = pa;
        p.p_R = h00 * pa.p_R + h10 * dt * pa.v_R + h01 * pb.p_R + h11 * dt * pb.v_R;
        p.v_R = (1.0 - u) * pa.v_R + u * pb.v_R;
        out.people.push_back(std::move(p));
      }
    }
    out.p_OR = (1.0 - u) * a.p_OR + u * b.p_OR;
    out.robot_yaw_rad = a.robot_yaw_rad + u * std::remainder(b.robot_yaw_rad - a.robot_yaw_rad,
                                                             2.0 * 3.14159265358979323846);
    return out;
  }

 private:
  absl::Time start_;
  std::vector<GroundTruth> samples_;
};

// The operator's true position at t, in R (NaN when unknown).
Eigen::Vector2d OperatorAt(const Truth& truth, absl::Time t) {
  const GroundTruth g = truth.At(t);
  const GroundTruth::Person* op = FindOperator(g);
  return op != nullptr ? op->p_R : Eigen::Vector2d(kNaN, kNaN);
}

// Where the simulator looks to decide whether a person is in view: the point on
// the person's vertical axis at the camera's height (server/sim/simulator.cc).
bool OperatorInView(const config::TetherConfig& config, const Eigen::Vector2d& p_R) {
  const double camera_z = config.camera.X_RC.translation().z();
  return models::InFieldOfView(config.camera, Eigen::Vector3d(p_R.x(), p_R.y(), camera_z));
}

// UWB alone: the closed-form fix of anchors[0] and anchors[1] on the corrected
// ranges; of the mirror solutions the one nearest the truth (oracle side).
// `los` also gets the cycles where no range is flagged obstructed.
struct SensorAccumulator {
  RmseAccumulator rmse;
  ConsistencyAccumulator consistency;
  void Add(const models::Gaussian2& fix, const Eigen::Vector2d& truth) {
    rmse.Add(fix.mean - truth);
    consistency.Add(fix.mean - truth, fix.cov);
  }
};

void ScoreUwbAlone(const config::TetherConfig& config, const UwbRanging& r,
                   const Eigen::Vector2d& truth, SensorAccumulator* acc, SensorAccumulator* los,
                   int64_t* unsolved) {
  const auto& anchors = config.uwb.anchors;
  if (r.ranges.size() != anchors.size()) {
    ++*unsolved;
    return;
  }
  models::CorrectedRange c[2];
  for (int i = 0; i < 2; ++i) {
    auto corrected = models::CorrectRange(anchors[i], config.uwb.obstruction, r.ranges[i]);
    if (!corrected.ok() || corrected->dropped) {
      ++*unsolved;
      return;
    }
    c[i] = *corrected;
  }
  auto fix =
      models::SolveTwoAnchors(config.uwb, c[0].range_m, c[1].range_m, c[0].sigma_m, c[1].sigma_m);
  if (!fix.ok()) {
    ++*unsolved;
    return;
  }
  const bool front = (fix->front.mean - truth).norm() <= (fix->back.mean - truth).norm();
  const models::Gaussian2& chosen = front ? fix->front : fix->back;
  acc->Add(chosen, truth);
  if (!c[0].obstructed && !c[1].obstructed) los->Add(chosen, truth);
}

// Camera alone: the person fix nearest the truth, when within the oracle radius.
void ScoreCameraAlone(const config::TetherConfig& config, const PersonDetections& d,
                      const Eigen::Vector2d& truth, SensorAccumulator* acc) {
  std::optional<models::Gaussian2> best;
  double best_d = kCameraOracleRadiusM;
  for (const PersonDetection& person : d.people) {
    auto fix = PersonFromDetection(config.camera, person);
    if (!fix.ok()) continue;
    const double dist = (fix->ground_R.mean - truth).norm();
    if (dist <= best_d) {
      best_d = dist;
      best = fix->ground_R;
    }
  }
  if (best) acc->Add(*best, truth);
}

struct VisibilitySample {
  absl::Time t;
  bool in_view;
};

// One trace row (TraceHeader()).
void WriteTraceRow(std::ostream* trace, const std::string& scenario, const char* estimator,
                   absl::Time start, const TargetEstimate& e, const Eigen::Vector2d& truth,
                   const Eigen::Vector2d& error) {
  const Eigen::Matrix2d& P = e.position->cov;
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(P);
  const double nees = ldlt.info() == Eigen::Success ? error.dot(ldlt.solve(error)) : kNaN;
  *trace << absl::StrFormat("%s,%s,%.6f,%s,%.6f,%.6f,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g\n", scenario,
                            estimator, absl::ToDoubleSeconds(e.measurement_time - start),
                            TargetStateName(e.state), truth.x(), truth.y(), error.x(), error.y(),
                            P(0, 0), P(0, 1), P(1, 1), nees);
}

EstimatorResult ScoreEstimator(const Truth& truth_source, const std::vector<Output>& outputs,
                               const std::vector<VisibilitySample>& visibility,
                               std::ostream* trace = nullptr, const std::string& scenario = "",
                               const char* estimator = "") {
  EstimatorResult result;
  RmseAccumulator rmse;
  ConsistencyAccumulator consistency;
  SwitchCounter switches;
  ReacquisitionTimer reacquisition;
  StateCounter states;
  std::array<ConsistencyAccumulator, kNumTargetStates> by_state;
  std::array<double, kNumTargetStates> x_ratio_sum{}, y_ratio_sum{};
  std::array<int64_t, kNumTargetStates> ratio_n{};
  for (const VisibilitySample& v : visibility) reacquisition.AddVisibility(v.t, v.in_view);
  for (const Output& o : outputs) {
    const TargetEstimate& e = o.estimate;
    states.Add(e.state);
    reacquisition.AddOutput(e.measurement_time, o.available_time, e.state);
    if (!e.position) continue;
    const GroundTruth truth = truth_source.At(e.measurement_time);
    const GroundTruth::Person* op = FindOperator(truth);
    if (op == nullptr) continue;
    const Eigen::Vector2d error = e.position->mean - op->p_R;
    if (trace != nullptr) {
      WriteTraceRow(trace, scenario, estimator, truth_source.start(), e, op->p_R, error);
    }
    rmse.Add(error);
    consistency.Add(error, e.position->cov);
    const int state = StateIndex(e.state);
    if (state >= 0 && state < kNumTargetStates) {
      by_state[state].Add(error, e.position->cov);
      const Eigen::Matrix2d& P = e.position->cov;
      if (P(0, 0) > 0.0 && P(1, 1) > 0.0 && std::isfinite(P(0, 0)) && std::isfinite(P(1, 1))) {
        x_ratio_sum[state] += error.x() * error.x() / P(0, 0);
        y_ratio_sum[state] += error.y() * error.y() / P(1, 1);
        ++ratio_n[state];
      }
    }
    switches.Add(e.position->mean, truth, kIdentityRadiusM);
  }
  result.outputs = static_cast<int64_t>(outputs.size());
  result.with_position = rmse.count();
  result.all = ToRmse(rmse);
  result.consistency = ToConsistency(consistency);
  result.identity.switches = switches.switches();
  result.identity.nearest_label_switches = switches.nearest_label_switches();
  result.identity.labelled = switches.labelled();
  result.identity.on_bystander = switches.on_bystander();
  result.reacquisition = reacquisition.Compute();
  for (int i = 0; i < kNumTargetStates; ++i)
    result.time_in_state[i] = states.fraction(kAllStates[i]);
  for (int i = 0; i < kNumTargetStates; ++i) {
    StateConsistency& c = result.consistency_by_state[i];
    c.consistency = ToConsistency(by_state[i]);
    if (ratio_n[i] > 0) {
      c.x_ratio = x_ratio_sum[i] / static_cast<double>(ratio_n[i]);
      c.y_ratio = y_ratio_sum[i] / static_cast<double>(ratio_n[i]);
    }
  }
  return result;
}

const SourceFix* FindSource(const TargetEstimate& e, SourceFix::Sensor sensor) {
  for (const SourceFix& s : e.sources) {
    if (s.sensor == sensor && s.used) return &s;
  }
  return nullptr;
}

// The per-frame pipeline's paired instants: TRACKING outputs with a position
// and both sources used.
std::vector<absl::Time> ScorePaired(const Truth& truth, const std::vector<Output>& outputs,
                                    PerFrameResult* result) {
  std::vector<absl::Time> instants;
  RmseAccumulator fused, uwb, camera;
  double gap_sum = 0.0;
  for (const Output& o : outputs) {
    const TargetEstimate& e = o.estimate;
    if (e.state != TargetState::kTracking || !e.position) continue;
    const SourceFix* u = FindSource(e, SourceFix::Sensor::kUwb);
    const SourceFix* c = FindSource(e, SourceFix::Sensor::kCamera);
    if (u == nullptr || c == nullptr) continue;
    const Eigen::Vector2d truth_f = OperatorAt(truth, e.measurement_time);
    const Eigen::Vector2d truth_u = OperatorAt(truth, u->measurement_time);
    const Eigen::Vector2d truth_c = OperatorAt(truth, c->measurement_time);
    if (!truth_f.allFinite() || !truth_u.allFinite() || !truth_c.allFinite()) continue;
    instants.push_back(e.measurement_time);
    fused.Add(e.position->mean - truth_f);
    uwb.Add(u->estimate.mean - truth_u);
    camera.Add(c->estimate.mean - truth_c);
    gap_sum += absl::ToDoubleSeconds(absl::AbsDuration(u->measurement_time - c->measurement_time));
  }
  result->fused = ToRmse(fused);
  result->uwb_source = ToRmse(uwb);
  result->camera_source = ToRmse(camera);
  result->mean_pairing_gap_s =
      instants.empty() ? kNaN : gap_sum / static_cast<double>(instants.size());
  return instants;
}

// Tracker RMSE at the paired instants.
void ScoreAtPaired(const Truth& truth, const std::vector<Output>& outputs,
                   const std::vector<absl::Time>& instants, TrackerResult* result) {
  // Outputs by measurement time; publication order kept among equal times.
  std::vector<const Output*> sorted;
  sorted.reserve(outputs.size());
  for (const Output& o : outputs) sorted.push_back(&o);
  std::stable_sort(sorted.begin(), sorted.end(), [](const Output* a, const Output* b) {
    return a->estimate.measurement_time < b->estimate.measurement_time;
  });
  auto time_of = [&](size_t i) { return sorted[i]->estimate.measurement_time; };
  RmseAccumulator acc;
  for (const absl::Time t : instants) {
    std::optional<size_t> pick;
    absl::Duration pick_dt = absl::InfiniteDuration();
    // The last published of the outputs sharing the time of sorted[i].
    auto last_at = [&](size_t i) {
      while (i + 1 < sorted.size() && time_of(i + 1) == time_of(i)) ++i;
      return i;
    };
    // The first output after t has seen what the fused estimate at t used:
    // the frame, and the UWB cycle after it that the ranges were
    // interpolated from (when the frame and a cycle coincide, the fused
    // estimate took that cycle's ranges and the output is one cycle later).
    const auto after = std::upper_bound(
        sorted.begin(), sorted.end(), t,
        [](absl::Time x, const Output* o) { return x < o->estimate.measurement_time; });
    if (after != sorted.end() && time_of(after - sorted.begin()) - t <= kAfterTolerance) {
      pick = last_at(static_cast<size_t>(after - sorted.begin()));
      pick_dt = absl::ZeroDuration();
    } else {
      // Otherwise the nearest, within kPairingTolerance.
      const auto at_or_after = std::lower_bound(
          sorted.begin(), sorted.end(), t,
          [](const Output* o, absl::Time x) { return o->estimate.measurement_time < x; });
      if (at_or_after != sorted.end()) {
        const size_t first = static_cast<size_t>(at_or_after - sorted.begin());
        pick = last_at(first);
        pick_dt = time_of(first) - t;
      }
      if (at_or_after != sorted.begin()) {
        const size_t before = static_cast<size_t>(at_or_after - sorted.begin()) - 1;
        if (t - time_of(before) < pick_dt) {
          pick = before;
          pick_dt = t - time_of(before);
        }
      }
    }
    if (!pick || pick_dt > kPairingTolerance || !sorted[*pick]->estimate.position) {
      ++result->paired_unmatched;
      continue;
    }
    const TargetEstimate& e = sorted[*pick]->estimate;
    const Eigen::Vector2d p = OperatorAt(truth, e.measurement_time);
    if (!p.allFinite()) {
      ++result->paired_unmatched;  // no truth there (a recording's gap)
      continue;
    }
    acc.Add(e.position->mean - p);
  }
  result->at_paired = ToRmse(acc);
}

Targets ScoreTargets(const ScenarioResult& r) {
  Targets t;
  const PerFrameResult& pf = r.per_frame;
  if (pf.fused.n > 0) {
    t.fusion_beats_sensors =
        pf.fused.x_m < pf.uwb_source.x_m && pf.fused.x_m < pf.camera_source.x_m &&
        pf.fused.y_m < pf.uwb_source.y_m && pf.fused.y_m < pf.camera_source.y_m;
  }
  // A recording is held to "no switch" whenever its truth has bystanders.
  const bool switch_scenario = r.recording.empty()
                                   ? r.scenario == "crossing" || r.scenario == "default"
                                   : r.bystanders > 0;
  for (int v = 0; v < 2; ++v) {
    const TrackerResult& tr = r.trackers[v];
    t.tracker_vs_fusion_ratio[v] = kNaN;
    if (tr.at_paired_revised.n > 0 && pf.fused.n > 0 && pf.fused.total_m > 0.0) {
      t.tracker_vs_fusion_ratio[v] = tr.at_paired_revised.total_m / pf.fused.total_m;
      t.tracker_vs_fusion[v] = t.tracker_vs_fusion_ratio[v] <= kTrackerVsFusionRatio;
    }
    const Consistency& c = tr.estimator.consistency;
    if (c.n > 0) t.coverage[v] = c.coverage95 >= kCoverageMin && c.coverage95 <= kCoverageMax;
    if (switch_scenario) t.no_bystander_switch[v] = tr.estimator.identity.switches == 0;
    const ReacquisitionTimer::Result& re = tr.estimator.reacquisition;
    if (re.returns > 0) t.reacquisition[v] = re.missed == 0 && re.max_s <= kReacquireMaxS;
  }
  return t;
}

}  // namespace

namespace {

// The evaluation proper, on inputs in arrival order: the sensors alone, the
// per-frame pipeline through a reorder queue of `reorder_window`, and both
// trackers, scored against `truth`. Target changes in `events` go to the
// pipelines and trackers in order; ground-truth events are skipped (`truth`
// has them).
ScenarioResult EvaluateInputs(const config::TetherConfig& config, const Truth& truth,
                              std::vector<SourceEvent> events, absl::Time end,
                              absl::Duration reorder_window, const EvaluationOptions& options,
                              ScenarioResult result) {
  // The paper's per-frame fusion (eq. 24-25) is the reference the targets are
  // defined against; the same pipeline with the ranges linearised at the
  // fused position is scored beside it (decisions/0012).
  config::TetherConfig paper_config = config;
  paper_config.fusion.ranges_at_fused = false;
  config::TetherConfig ranges_config = config;
  ranges_config.fusion.ranges_at_fused = true;
  Pipeline pipeline(paper_config);
  Pipeline pipeline_ranges(ranges_config);
  OrderedQueue queue(reorder_window);

  std::array<config::TetherConfig, 2> tracker_configs = {config, config};
  tracker_configs[0].tracking.uwb_update = config::UwbUpdate::kRanges;
  tracker_configs[1].tracking.uwb_update = config::UwbUpdate::kClosedForm;
  std::array<std::unique_ptr<tracking::Tracker>, 2> trackers;
  for (int v = 0; v < 2; ++v) {
    trackers[v] = std::make_unique<tracking::Tracker>(tracker_configs[v]);
  }

  SensorAccumulator uwb_alone, uwb_alone_los, camera_alone;
  std::vector<VisibilitySample> visibility;
  std::vector<Output> pipeline_outputs;
  std::vector<Output> pipeline_ranges_outputs;
  std::array<std::vector<Output>, 2> tracker_outputs;
  std::array<std::vector<Output>, 2> tracker_revised;  // fixed-lag revisions

  auto run_pipeline = [&](std::vector<Measurement>* ready, absl::Time now) {
    for (const Measurement& m : *ready) {
      PipelineOutput out = pipeline.Process(m);
      if (out.target) pipeline_outputs.push_back({now, std::move(*out.target)});
      PipelineOutput out_ranges = pipeline_ranges.Process(m);
      if (out_ranges.target)
        pipeline_ranges_outputs.push_back({now, std::move(*out_ranges.target)});
    }
    ready->clear();
  };

  std::vector<Measurement> ready;
  for (SourceEvent& event : events) {
    if (auto* change = std::get_if<TargetChange>(&event.payload)) {
      for (Pipeline* p : {&pipeline, &pipeline_ranges}) {
        p->SetTarget(change->operator_name, change->body_templates);
      }
      for (auto& tracker : trackers) {
        tracker->SetTarget(change->operator_name, change->face_templates, change->body_templates);
      }
      continue;
    }
    Measurement* mp = std::get_if<Measurement>(&event.payload);
    if (mp == nullptr) continue;  // ground truth: `truth` has it
    Measurement m = std::move(*mp);

    // Sensors alone.
    if (const auto* r = std::get_if<UwbRanging>(&m)) {
      ++result.uwb_cycles;
      const Eigen::Vector2d p = OperatorAt(truth, r->capture_time);
      if (p.allFinite()) {
        ScoreUwbAlone(config, *r, p, &uwb_alone, &uwb_alone_los, &result.uwb_unsolved);
      }
    } else if (const auto* d = std::get_if<PersonDetections>(&m)) {
      ++result.camera_frames;
      const Eigen::Vector2d p = OperatorAt(truth, d->capture_time);
      if (p.allFinite()) {
        const bool in_view = OperatorInView(config, p);
        if (in_view) ++result.operator_in_view_frames;
        visibility.push_back({d->capture_time, in_view});
        ScoreCameraAlone(config, *d, p, &camera_alone);
      }
    }

    // The trackers, in arrival order.
    for (int v = 0; v < 2; ++v) {
      tracking::TrackerOutput out = trackers[v]->Process(m);
      for (TargetEstimate& e : out.revised) {
        tracker_revised[v].push_back({event.available_time, std::move(e)});
      }
      if (out.target) tracker_outputs[v].push_back({event.available_time, std::move(*out.target)});
    }

    // The per-frame pipeline, through the engine's reorder queue.
    queue.Push(std::move(m));
    queue.Release(event.available_time, &ready);
    run_pipeline(&ready, event.available_time);
  }
  queue.Drain(&ready);
  run_pipeline(&ready, end);

  result.uwb_only = ToRmse(uwb_alone.rmse);
  result.uwb_only_los = ToRmse(uwb_alone_los.rmse);
  result.camera_only = ToRmse(camera_alone.rmse);
  result.uwb_only_nees = ToConsistency(uwb_alone.consistency);
  result.uwb_only_los_nees = ToConsistency(uwb_alone_los.consistency);
  result.camera_only_nees = ToConsistency(camera_alone.consistency);

  result.per_frame.estimator = ScoreEstimator(truth, pipeline_outputs, visibility, options.trace,
                                              result.scenario, "per_frame");
  const std::vector<absl::Time> paired = ScorePaired(truth, pipeline_outputs, &result.per_frame);
  result.per_frame.late_measurements = queue.late();
  {
    PerFrameResult ranges_at_fused;
    ScorePaired(truth, pipeline_ranges_outputs, &ranges_at_fused);
    result.per_frame.fused_ranges_at_fused = ranges_at_fused.fused;
  }

  for (int v = 0; v < 2; ++v) {
    TrackerResult& tr = result.trackers[v];
    tr.variant = kVariantNames[v];
    tr.estimator =
        ScoreEstimator(truth, tracker_outputs[v], visibility, options.trace, result.scenario,
                       v == 0 ? "tracker_ranges" : "tracker_closed_form");
    ScoreAtPaired(truth, tracker_outputs[v], paired, &tr);
    {
      // Revisions come after the live outputs of the same instant, so the
      // "last published" pick takes them.
      std::vector<Output> with_revisions = tracker_outputs[v];
      for (const Output& o : tracker_revised[v]) with_revisions.push_back(o);
      std::stable_sort(
          with_revisions.begin(), with_revisions.end(),
          [](const Output& a, const Output& b) { return a.available_time < b.available_time; });
      TrackerResult revised;
      ScoreAtPaired(truth, with_revisions, paired, &revised);
      tr.at_paired_revised = revised.at_paired;
    }
    const tracking::TrackerCounters& counters = trackers[v]->counters();
    tr.late = counters.late;
    tr.too_late = counters.too_late;
    tr.operator_switches = counters.operator_switches;
    tr.mirror_splits = counters.mirror_splits;
    tr.mirror_swaps = counters.mirror_swaps;
  }
  result.targets = ScoreTargets(result);
  return result;
}

}  // namespace

absl::StatusOr<ScenarioResult> RunScenario(const config::TetherConfig& base,
                                           const EvaluationOptions& options) {
  if (!(options.duration_s > 0.0) || !std::isfinite(options.duration_s)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "duration: must be a positive, finite number of seconds, got ", options.duration_s));
  }
  const config::TetherConfig config = EvaluationConfig(base, options);
  if (config.uwb.anchors.size() < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "uwb.anchors: the evaluation needs at least two anchors, got ", config.uwb.anchors.size()));
  }
  // The simulated offsets are the ones the configuration corrects for.
  sim::SimulatorOptions sim_options;
  for (const models::UwbAnchor& a : config.uwb.anchors) {
    sim_options.true_range_offsets.push_back(a.offset);
  }
  const absl::Time start = absl::FromUnixSeconds(1'700'000'000);
  ASSIGN_OR_RETURN(std::unique_ptr<sim::Simulator> sim,
                   sim::Simulator::Create(config, start, sim_options));

  // The operator is followed from the start, with the simulator's identities.
  std::vector<SourceEvent> events;
  TargetChange target;
  target.operator_name = kOperatorName;
  target.face_templates = {sim->FaceIdentity(kOperatorId)};
  target.body_templates = {sim->BodyIdentity(kOperatorId)};
  events.push_back({start, std::move(target)});
  std::vector<sim::SimEvent> step;
  absl::Time until = start;
  while (!sim->finished()) {
    until = std::min(until + kStepSlice, sim->end_time());
    step.clear();
    sim->Step(until, &step);
    for (sim::SimEvent& event : step) {
      if (std::holds_alternative<GroundTruth>(event.payload)) continue;  // TruthAt instead
      Measurement m = std::visit(
          [](auto& payload) -> Measurement {
            using T = std::decay_t<decltype(payload)>;
            if constexpr (std::is_same_v<T, GroundTruth>) {
              return Odometry();  // unreachable: filtered above
            } else {
              return Measurement(std::move(payload));
            }
          },
          event.payload);
      events.push_back({event.available_time, std::move(m)});
    }
  }

  ScenarioResult result;
  result.scenario = options.scenario;
  result.seed = options.seed;
  result.duration_s = options.duration_s;
  result.bystanders = config.simulator.bystanders;
  const SimulatorTruth truth(*sim);
  return EvaluateInputs(config, truth, std::move(events), sim->end_time(),
                        absl::Seconds(config.simulator.camera_latency_s) + kReorderMargin, options,
                        std::move(result));
}

absl::StatusOr<ScenarioResult> RunRecording(const std::string& path,
                                            const std::optional<config::TetherConfig>& config_in,
                                            std::ostream* trace) {
  ASSIGN_OR_RETURN(const std::vector<v1::LogRecord> records, recording::ReadAll(path));
  if (records.empty() || !records.front().has_header()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": not a recording (the first record is not a header)"));
  }
  const v1::RecordingHeader& header = records.front().header();
  config::TetherConfig config = config::DefaultConfig();
  if (config_in) {
    config = *config_in;
  } else if (!header.config_yaml().empty()) {
    ASSIGN_OR_RETURN(config, config::ParseConfig(header.config_yaml(),
                                                 absl::StrCat(path, " (header config)")));
  }
  // A simulator recording runs with the calibration it ran with (as tetherd
  // replays it): anchors without an offset model get the simulated sensor's.
  if (header.source() == "simulator") sim::CalibrateForSimulator(&config);
  if (config.uwb.anchors.size() < 2) {
    return absl::InvalidArgumentError(absl::StrCat(
        "uwb.anchors: the evaluation needs at least two anchors, got ", config.uwb.anchors.size()));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<SourceInterface> source, MakeReplaySource(records, path));
  std::vector<SourceEvent> events;
  source->Poll(absl::InfiniteFuture(), &events);

  std::vector<GroundTruth> truth_samples;
  absl::Duration max_delay = absl::ZeroDuration();
  int bystanders = 0;
  for (const SourceEvent& e : events) {
    if (const auto* g = std::get_if<GroundTruth>(&e.payload)) {
      int others = 0;
      for (const GroundTruth::Person& p : g->people) others += p.is_operator ? 0 : 1;
      bystanders = std::max(bystanders, others);
      truth_samples.push_back(*g);
    } else if (const auto* m = std::get_if<Measurement>(&e.payload)) {
      max_delay = std::max(max_delay, e.available_time - CaptureTime(*m));
    }
  }
  // Without ground truth (a hardware recording) only what needs none is
  // measured: the time in each state and the counters; every error is empty.
  const RecordedTruth truth(source->start_time(), std::move(truth_samples));

  ScenarioResult result;
  result.ground_truth = !truth.empty();
  const size_t slash = path.find_last_of('/');
  result.scenario = slash == std::string::npos ? path : path.substr(slash + 1);
  result.recording = path;
  result.seed = header.source() == "simulator" ? config.simulator.seed : 0;
  const absl::Time end = events.empty() ? source->start_time() : events.back().available_time;
  result.duration_s = absl::ToDoubleSeconds(end - source->start_time());
  result.bystanders = bystanders;
  EvaluationOptions options;
  options.trace = trace;
  return EvaluateInputs(config, truth, std::move(events), end, max_delay + kReorderMargin,
                        options, std::move(result));
}

// ---------------------------------------------------------------------------
// JSON.

namespace {

void WriteRmse(tools::JsonWriter& w, const Rmse& r) {
  w.BeginObject();
  w.Key("n").Int(r.n);
  w.Key("x_m").Number(r.x_m);
  w.Key("y_m").Number(r.y_m);
  w.Key("total_m").Number(r.total_m);
  w.EndObject();
}

void WriteConsistency(tools::JsonWriter& w, const Consistency& c) {
  w.BeginObject();
  w.Key("n").Int(c.n);
  w.Key("invalid").Int(c.invalid);
  w.Key("mean").Number(c.mean_nees);
  w.Key("coverage95").Number(c.coverage95);
  w.EndObject();
}

void WriteOptionalBool(tools::JsonWriter& w, const std::optional<bool>& b) {
  if (b) {
    w.Bool(*b);
  } else {
    w.Null();
  }
}

void WriteEstimator(tools::JsonWriter& w, const EstimatorResult& e) {
  w.Key("outputs").Int(e.outputs);
  w.Key("with_position").Int(e.with_position);
  w.Key("all");
  WriteRmse(w, e.all);
  w.Key("nees");
  WriteConsistency(w, e.consistency);
  w.Key("identity").BeginObject();
  w.Key("switches").Int(e.identity.switches);
  w.Key("nearest_label_switches").Int(e.identity.nearest_label_switches);
  w.Key("labelled").Int(e.identity.labelled);
  w.Key("on_bystander").Int(e.identity.on_bystander);
  w.EndObject();
  const ReacquisitionTimer::Result& r = e.reacquisition;
  w.Key("reacquisition").BeginObject();
  w.Key("returns").Int(r.returns);
  w.Key("reacquired").Int(r.reacquired);
  w.Key("missed").Int(r.missed);
  w.Key("censored").Int(r.censored);
  w.Key("mean_s").Number(r.mean_s);
  w.Key("max_s").Number(r.max_s);
  w.Key("times_s").BeginArray();
  for (double t : r.times_s) w.Number(t);
  w.EndArray();
  w.EndObject();
  w.Key("time_in_state").BeginObject();
  for (int i = 0; i < kNumTargetStates; ++i) {
    w.Key(TargetStateName(kAllStates[i])).Number(e.time_in_state[i]);
  }
  w.EndObject();
}

}  // namespace

std::string ScenarioJson(const ScenarioResult& r) {
  tools::JsonWriter w;
  w.BeginObject();
  w.Key("scenario").String(r.scenario);
  if (!r.recording.empty()) {
    w.Key("recording").String(r.recording);
    w.Key("ground_truth").Bool(r.ground_truth);
  }
  w.Key("seed").Int(static_cast<int64_t>(r.seed));
  w.Key("duration_s").Number(r.duration_s);
  w.Key("bystanders").Int(r.bystanders);
  w.Key("uwb_cycles").Int(r.uwb_cycles);
  w.Key("camera_frames").Int(r.camera_frames);
  w.Key("operator_in_view_frames").Int(r.operator_in_view_frames);

  w.Key("uwb_only");
  WriteRmse(w, r.uwb_only);
  w.Key("uwb_only_nees");
  WriteConsistency(w, r.uwb_only_nees);
  w.Key("uwb_only_los");
  WriteRmse(w, r.uwb_only_los);
  w.Key("uwb_only_los_nees");
  WriteConsistency(w, r.uwb_only_los_nees);
  w.Key("uwb_unsolved").Int(r.uwb_unsolved);
  w.Key("camera_only");
  WriteRmse(w, r.camera_only);
  w.Key("camera_only_nees");
  WriteConsistency(w, r.camera_only_nees);

  const PerFrameResult& pf = r.per_frame;
  w.Key("per_frame").BeginObject();
  WriteEstimator(w, pf.estimator);
  w.Key("paired").BeginObject();
  w.Key("fused");
  WriteRmse(w, pf.fused);
  w.Key("uwb");
  WriteRmse(w, pf.uwb_source);
  w.Key("camera");
  WriteRmse(w, pf.camera_source);
  w.Key("fused_ranges_at_fused");
  WriteRmse(w, pf.fused_ranges_at_fused);
  w.Key("mean_pairing_gap_s").Number(pf.mean_pairing_gap_s);
  w.EndObject();
  w.Key("late_measurements").Int(static_cast<int64_t>(pf.late_measurements));
  w.EndObject();

  w.Key("tracker").BeginObject();
  for (const TrackerResult& tr : r.trackers) {
    w.Key(tr.variant).BeginObject();
    WriteEstimator(w, tr.estimator);
    w.Key("at_paired");
    WriteRmse(w, tr.at_paired);
    w.Key("at_paired_revised");
    WriteRmse(w, tr.at_paired_revised);
    w.Key("paired_unmatched").Int(tr.paired_unmatched);
    w.Key("late").Int(static_cast<int64_t>(tr.late));
    w.Key("too_late").Int(static_cast<int64_t>(tr.too_late));
    w.Key("operator_switches").Int(static_cast<int64_t>(tr.operator_switches));
    w.Key("mirror_splits").Int(static_cast<int64_t>(tr.mirror_splits));
    w.Key("mirror_swaps").Int(static_cast<int64_t>(tr.mirror_swaps));
    w.EndObject();
  }
  w.EndObject();

  const Targets& t = r.targets;
  w.Key("targets").BeginObject();
  w.Key("fusion_beats_sensors");
  WriteOptionalBool(w, t.fusion_beats_sensors);
  w.Key("tracker_vs_fusion").BeginObject();
  for (int v = 0; v < 2; ++v) {
    w.Key(r.trackers[v].variant).BeginObject();
    w.Key("pass");
    WriteOptionalBool(w, t.tracker_vs_fusion[v]);
    w.Key("ratio").Number(t.tracker_vs_fusion_ratio[v]);
    w.EndObject();
  }
  w.EndObject();
  auto per_variant = [&](const char* key, const std::array<std::optional<bool>, 2>& values) {
    w.Key(key).BeginObject();
    for (int v = 0; v < 2; ++v) {
      w.Key(r.trackers[v].variant);
      WriteOptionalBool(w, values[v]);
    }
    w.EndObject();
  };
  per_variant("coverage95", t.coverage);
  per_variant("no_bystander_switch", t.no_bystander_switch);
  per_variant("reacquisition_within_1s", t.reacquisition);
  w.EndObject();

  w.EndObject();
  return w.str();
}

// ---------------------------------------------------------------------------
// Markdown.

namespace {

std::string Fixed(double v, int decimals) {
  if (!std::isfinite(v)) return "-";
  return absl::StrFormat("%.*f", decimals, v);
}

// "x / y / total" in metres.
std::string RmseCell(const Rmse& r) {
  if (r.n == 0) return "-";
  return absl::StrCat(Fixed(r.x_m, 3), " / ", Fixed(r.y_m, 3), " / ", Fixed(r.total_m, 3));
}

std::string Verdict(const std::optional<bool>& b) {
  if (!b) return "n/a";
  return *b ? "pass" : "**FAIL**";
}

std::string ReacqCell(const ReacquisitionTimer::Result& r) {
  if (r.returns == 0) return r.censored > 0 ? absl::StrCat("0 (", r.censored, " censored)") : "0";
  std::string s = absl::StrCat(r.reacquired, "/", r.returns);
  if (r.reacquired > 0)
    absl::StrAppend(&s, ", ", Fixed(r.mean_s, 2), " / ", Fixed(r.max_s, 2), " s");
  return s;
}

std::string SwitchCell(const Switches& s) {
  const double fraction =
      s.labelled > 0 ? static_cast<double>(s.on_bystander) / static_cast<double>(s.labelled) : kNaN;
  return absl::StrCat(s.switches, " / ", s.nearest_label_switches, " (", Fixed(100.0 * fraction, 1),
                      " %)");
}

}  // namespace

std::string MarkdownReport(const std::vector<ScenarioResult>& results, const std::string& command) {
  std::string md;
  const bool recordings = !results.empty() && !results[0].recording.empty();
  absl::StrAppend(&md, recordings ? "# Accuracy against the recordings' ground truth\n\n"
                                  : "# Accuracy against the simulator's ground truth\n\n");
  absl::StrAppend(&md, "Generated by `", command,
                  "`; do not edit by hand, re-run the command (it is deterministic: the same "
                  "build gives the same file). Method and metrics: [below](#what-is-measured); "
                  "code: `server/evaluation/`.\n\n");
  if (recordings) {
    std::vector<std::string> names;
    for (const ScenarioResult& r : results) {
      names.push_back(absl::StrCat("`", r.recording, "` (", tools::FormatNumber(r.duration_s, 6),
                                   " s, ", r.bystanders, " bystanders)"));
    }
    std::vector<std::string> without;
    for (const ScenarioResult& r : results) {
      if (!r.ground_truth) without.push_back(absl::StrCat("`", r.scenario, "`"));
    }
    absl::StrAppend(&md, "Recordings ", absl::StrJoin(names, ", "),
                    ", each scored against its own ground-truth records",
                    without.empty() ? ""
                                    : absl::StrCat(" (", absl::StrJoin(without, ", "),
                                                   ": none, so only the time in each state and "
                                                   "the counters)"),
                    ". RMSE in metres as x (forward) / y (left) / total, in the robot frame R; "
                    "n = number of instants scored.\n\n");
  } else if (!results.empty()) {
    std::vector<std::string> names;
    for (const ScenarioResult& r : results) names.push_back(absl::StrCat("`", r.scenario, "`"));
    absl::StrAppend(&md, "Scenarios ", absl::StrJoin(names, ", "), "; seed ", results[0].seed, ", ",
                    tools::FormatNumber(results[0].duration_s, 6), " s each, ",
                    results[0].bystanders,
                    " bystanders. RMSE in metres as x (forward) / y (left) / total, in the "
                    "robot frame R; n = number of instants scored.\n\n");
  }

  // ---- Sensors and the per-frame pipeline.
  absl::StrAppend(&md, "## Sensors alone and the paper's per-frame fusion\n\n");
  absl::StrAppend(&md,
                  "| Scenario | UWB only (oracle side) | n | UWB only, line of sight | n | "
                  "Camera only (oracle association) | n | "
                  "Per-frame fused | UWB at the pairs | Camera at the pairs | pairs | "
                  "fusion beats both sensors | Per-frame fused, ranges at the fused point |\n");
  absl::StrAppend(&md, "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const ScenarioResult& r : results) {
    const PerFrameResult& pf = r.per_frame;
    absl::StrAppend(&md, "| `", r.scenario, "` | ", RmseCell(r.uwb_only), " | ", r.uwb_only.n,
                    " | ", RmseCell(r.uwb_only_los), " | ", r.uwb_only_los.n, " | ",
                    RmseCell(r.camera_only), " | ", r.camera_only.n, " | ", RmseCell(pf.fused),
                    " | ", RmseCell(pf.uwb_source), " | ", RmseCell(pf.camera_source), " | ",
                    pf.fused.n, " | ", Verdict(r.targets.fusion_beats_sensors), " | ",
                    RmseCell(pf.fused_ranges_at_fused), " |\n");
  }

  // ---- Sensor models' consistency.
  absl::StrAppend(&md,
                  "\nThe sensors' own covariance models on the same instants (NEES, expected 2; "
                  "95 % coverage, expected 0.95):\n\n"
                  "| Scenario | UWB only | UWB only, line of sight | Camera only |\n"
                  "|---|---|---|---|\n");
  auto nees_cell = [](const Consistency& c) {
    return absl::StrCat(Fixed(c.mean_nees, 2), " / ", Fixed(c.coverage95, 3));
  };
  for (const ScenarioResult& r : results) {
    absl::StrAppend(&md, "| `", r.scenario, "` | ", nees_cell(r.uwb_only_nees), " | ",
                    nees_cell(r.uwb_only_los_nees), " | ", nees_cell(r.camera_only_nees), " |\n");
  }

  // ---- Trackers.
  absl::StrAppend(&md, "\n## The tracker, both UWB update variants\n\n");
  absl::StrAppend(&md,
                  "| Scenario | UWB update | RMSE, all outputs | n | RMSE at the pairs, live | "
                  "RMSE at the pairs, revised | tracker (revised) / fused | NEES (2) | 95 % "
                  "coverage | switches / nearest-label switches (outputs on a "
                  "bystander) | returns: reacquired, mean / max |\n");
  absl::StrAppend(&md, "|---|---|---|---|---|---|---|---|---|---|---|\n");
  for (const ScenarioResult& r : results) {
    for (int v = 0; v < 2; ++v) {
      const TrackerResult& tr = r.trackers[v];
      const EstimatorResult& e = tr.estimator;
      std::string at_paired = RmseCell(tr.at_paired);
      if (tr.paired_unmatched > 0) {
        absl::StrAppend(&at_paired, " (", tr.paired_unmatched, " unmatched)");
      }
      absl::StrAppend(&md, "| `", r.scenario, "` | ", tr.variant, " | ", RmseCell(e.all), " | ",
                      e.all.n, " | ", at_paired, " | ", RmseCell(tr.at_paired_revised), " | ",
                      Fixed(r.targets.tracker_vs_fusion_ratio[v], 2), " | ",
                      Fixed(e.consistency.mean_nees, 2), " | ", Fixed(e.consistency.coverage95, 3),
                      " | ", SwitchCell(e.identity), " | ", ReacqCell(e.reacquisition), " |\n");
    }
  }

  // ---- Per-frame pipeline over the whole run.
  absl::StrAppend(&md, "\n## The per-frame pipeline over the whole run\n\n");
  absl::StrAppend(
      &md,
      "| Scenario | RMSE, all outputs | n | NEES (2) | 95 % coverage | switches / nearest-label "
      "switches (outputs on a bystander) | returns: reacquired, mean / max |\n");
  absl::StrAppend(&md, "|---|---|---|---|---|---|---|\n");
  for (const ScenarioResult& r : results) {
    const EstimatorResult& e = r.per_frame.estimator;
    absl::StrAppend(&md, "| `", r.scenario, "` | ", RmseCell(e.all), " | ", e.all.n, " | ",
                    Fixed(e.consistency.mean_nees, 2), " | ", Fixed(e.consistency.coverage95, 3),
                    " | ", SwitchCell(e.identity), " | ", ReacqCell(e.reacquisition), " |\n");
  }

  // ---- Time in state.
  absl::StrAppend(
      &md, "\n## Time in state (fraction of the tracker's outputs)\n\n| Scenario | UWB update |");
  for (TargetState s : kAllStates) absl::StrAppend(&md, " ", TargetStateName(s), " |");
  absl::StrAppend(&md, "\n|---|---|");
  for (int i = 0; i < kNumTargetStates; ++i) absl::StrAppend(&md, "---|");
  absl::StrAppend(&md, "\n");
  for (const ScenarioResult& r : results) {
    for (const TrackerResult& tr : r.trackers) {
      absl::StrAppend(&md, "| `", r.scenario, "` | ", tr.variant, " |");
      for (int i = 0; i < kNumTargetStates; ++i) {
        absl::StrAppend(&md, " ", Fixed(tr.estimator.time_in_state[i], 3), " |");
      }
      absl::StrAppend(&md, "\n");
    }
  }

  // ---- Consistency by state.
  absl::StrAppend(&md,
                  "\n## Covariance honesty by state (the tracker, range update)\n\n"
                  "NEES and 95 % coverage of the outputs in each state, and per axis the mean "
                  "of e^2 / variance (1 when that axis's variance is honest, below 1 too wide, "
                  "above 1 too narrow). States without outputs are left out.\n\n"
                  "| Scenario | state | n | NEES (2) | 95 % coverage | x: e^2 / P_xx | y: e^2 / "
                  "P_yy |\n|---|---|---|---|---|---|---|\n");
  for (const ScenarioResult& r : results) {
    const EstimatorResult& e = r.trackers[0].estimator;
    for (int i = 0; i < kNumTargetStates; ++i) {
      const StateConsistency& c = e.consistency_by_state[i];
      if (c.consistency.n == 0) continue;
      absl::StrAppend(&md, "| `", r.scenario, "` | ", TargetStateName(kAllStates[i]), " | ",
                      c.consistency.n, " | ", Fixed(c.consistency.mean_nees, 2), " | ",
                      Fixed(c.consistency.coverage95, 3), " | ", Fixed(c.x_ratio, 2), " | ",
                      Fixed(c.y_ratio, 2), " |\n");
    }
  }

  // ---- Targets.
  absl::StrAppend(&md, "\n## Targets\n\n");
  absl::StrAppend(&md,
                  "| Scenario | per-frame fusion < each sensor, x and y | tracker <= 0.7 x fused "
                  "(ranges / closed form) | 95 % coverage in [0.93, 0.97] | no switch to a "
                  "bystander | reacquisition within 1 s |\n");
  absl::StrAppend(&md, "|---|---|---|---|---|---|\n");
  // Tallied apart: the targets are the default tracker's (range update) and
  // the per-frame fusion's; the closed-form variant is there for the
  // comparison the issue asks for.
  std::array<int, 2> pass = {0, 0}, fail = {0, 0};
  auto tally = [&](int v, const std::optional<bool>& b) {
    if (b) (*b ? pass[v] : fail[v]) += 1;
  };
  for (const ScenarioResult& r : results) {
    const Targets& t = r.targets;
    tally(0, t.fusion_beats_sensors);
    for (int v = 0; v < 2; ++v) {
      tally(v, t.tracker_vs_fusion[v]);
      tally(v, t.coverage[v]);
      tally(v, t.no_bystander_switch[v]);
      tally(v, t.reacquisition[v]);
    }
    auto both = [](const std::array<std::optional<bool>, 2>& b) {
      return absl::StrCat(Verdict(b[0]), " / ", Verdict(b[1]));
    };
    absl::StrAppend(&md, "| `", r.scenario, "` | ", Verdict(t.fusion_beats_sensors), " | ",
                    both(t.tracker_vs_fusion), " | ", both(t.coverage), " | ",
                    both(t.no_bystander_switch), " | ", both(t.reacquisition), " |\n");
  }
  absl::StrAppend(&md, "\nThe per-frame fusion and the tracker with the range update (the default): ",
                  pass[0], " of ", pass[0] + fail[0],
                  " applicable checks pass. The closed-form variant, kept for the comparison: ",
                  pass[1], " of ", pass[1] + fail[1], ".\n");

  // ---- Variant comparison, from the numbers.
  if (!results.empty()) {
    // Scenarios where the closed-form variant does better, of those where both have a value.
    auto count = [&](auto better) {
      int wins = 0, compared = 0;
      for (const ScenarioResult& r : results) {
        const std::optional<bool> b = better(r.trackers[0], r.trackers[1]);
        if (!b) continue;
        ++compared;
        if (*b) ++wins;
      }
      return std::make_pair(wins, compared);
    };
    auto lower = [](double ranges, double closed) -> std::optional<bool> {
      if (!std::isfinite(ranges) || !std::isfinite(closed)) return std::nullopt;
      return closed < ranges;
    };
    const auto at_pairs = count([&](const TrackerResult& a, const TrackerResult& b) {
      return lower(a.at_paired.total_m, b.at_paired.total_m);
    });
    const auto all = count([&](const TrackerResult& a, const TrackerResult& b) {
      return lower(a.estimator.all.total_m, b.estimator.all.total_m);
    });
    const auto coverage = count([&](const TrackerResult& a, const TrackerResult& b) {
      return lower(std::abs(a.estimator.consistency.coverage95 - 0.95),
                   std::abs(b.estimator.consistency.coverage95 - 0.95));
    });
    absl::StrAppend(&md,
                    "\nRanges versus closed-form UWB update: the closed-form variant has the "
                    "lower total RMSE at the pairs in ",
                    at_pairs.first, " of ", at_pairs.second, " scenarios and over all outputs in ",
                    all.first, " of ", all.second, "; its 95 % coverage is nearer 0.95 in ",
                    coverage.first, " of ", coverage.second, ".\n");
  }

  absl::StrAppend(&md, R"md(
## What is measured

Every scenario is simulated (`server/sim/`, `docs/simulator.md`) as fast as
possible, without threads or a wall clock, and the same event stream is fed to
three estimators: the paper's per-frame pipeline (`server/engine/pipeline.h`)
through the engine's reorder queue (`OrderedQueue`, window = camera latency +
20 ms, released at each event's available time, as `tetherd` does), and two
trackers (`server/tracking/tracker.h`) in arrival order, one per UWB update
variant. The followed operator is `operators/sim-operator`; the trackers get
the simulated operator's face and body identity vectors as templates.

**Recordings.** `tether evaluate --recording FILE` runs the same estimators
on a `tetherd --record` file: its inputs in their recorded arrival order (as
`tetherd --replay` feeds them), its target changes where they were recorded,
the configuration in its header (or `--config`; a simulator recording gets
the simulator's calibration, as the replay does), a reorder window of the
largest recorded capture-to-arrival delay + 20 ms, and its ground-truth
records as the truth (cubic Hermite between samples up to 250 ms apart;
outputs outside them are not scored). A recording without ground truth (from
the robot's sensors) gives what needs none: the time in each state and the
trackers' counters, every error empty (JSON `"ground_truth": false`, errors
null). "No switch" applies when its truth has bystanders. A simulator run recorded with its target from the start
gives the scenario's counts and, within 2 mm, its errors
(`RunRecordingTest`); `tetherd` sets the simulated operator 100 ms into the
run, so its recordings' tracker figures differ a little from the scenario's.
On a `tetherd` recording the range tracker's scored outputs are the poses
`tetherd` published, to the trace's rounding (tests/integration/test_recording.py).

**Configuration.** `DefaultConfig()` (or `--config FILE`) with the
simulator's scenario, seed and duration set. Every UWB anchor without an
offset model is given the simulator's built-in systematic offset as its
`RangeOffsetModel` (generic `+0.02 + 0.004 d`, master `-0.01 + 0.006 d`, further
anchors `0.005 d`, metres), and the simulator is told to use exactly the
configured models as the truth. The evaluation therefore models a
**calibrated robot**: the range correction removes the systematic offset and
what remains is noise and obstruction bias. (`DefaultConfig()` itself has no
offset models; uncorrected, the built-in offsets are +3.6 cm and +1.4 cm at
4 m, `docs/simulator.md`. This evaluation does not measure that case.)

**Errors** are estimate minus the operator's ground truth (`Simulator::TruthAt`)
at the estimate's measurement time, in the robot frame R: x forward, y left.
RMSE per axis is `sqrt(mean(e_x^2))`, `sqrt(mean(e_y^2))`; the total is
`sqrt(mean(|e|^2))`.

- **UWB only**: every UWB cycle, the ranges corrected by `models::CorrectRange`
  (offset model, obstruction rule: obstructed ranges are inflated and less
  the mean NLOS bias, decisions/0015, or skipped under the drop policy) and
  solved in closed form by
  `models::SolveTwoAnchors` (anchors 0 and 1). Of the two mirror solutions the
  one **nearest the truth** is scored: an oracle front/back choice, so this is
  the sensor's accuracy when the side is known, not what a UWB-only follower
  would achieve. Cycles without a fix (a dropped range, circles that do not
  meet) are counted, not scored. The 0.6 m baseline makes the fix accurate
  in range and poor across it (the paper's point), and an obstructed range
  (a positive bias of 0.1-0.5 m, of which the correction leaves up to
  +/- 0.2 m) can push |d1 - d2| towards the baseline and collapse the fix
  onto it, metres off: these rare cycles dominate the RMSE.
  "Line of sight" scores only the cycles where the obstruction rule flags
  neither range (in the simulator it flags exactly the obstructed ones).
- **Sensor consistency**: NEES and 95 % coverage (defined below) of the
  UWB and camera fixes' own covariances (`SolveTwoAnchors`,
  `PersonFromKeypoints`) on the instants scored above: how well the models
  that the estimators weight by describe the simulated sensors.
- **Camera only**: every camera frame, `models::PersonFromKeypoints` for each
  detection; the fix **nearest the operator's truth, if within 1 m**, is
  scored (an oracle association: no identity decision). Frames where the
  operator is not detected (or a bystander's fix is nearer) do not count; n is
  the number of frames scored.
- **Per-frame fused and the pairs**: the per-frame pipeline's TRACKING outputs,
  i.e. a UWB fix fused with a camera fix (eq. 24-25). On exactly these paired
  instants its UWB source (the mirror the pairing chose) and its camera source
  are scored against the truth at their measurement times. With
  `fusion.interpolate_ranges` (the default, decisions/0014) the frame is fused
  with the ranges interpolated to its capture time between the UWB cycles
  before and after it, and the fused estimate and its UWB source carry that
  time: all three are scored at the frame's capture time. (A frame without the
  cycle before it within 2 x `fusion.max_pairing_gap` is fused with the next
  cycle's ranges at that cycle's time, up to `fusion.max_pairing_gap` after the
  frame.) "Fusion beats both sensors" requires the fused RMSE to be below both
  sources' RMSE on x and on y. The pipeline scored here is the paper's whatever
  `fusion.ranges_at_fused` says: the targets are defined against it.
- **Per-frame fused, ranges at the fused point**: the same pipeline with
  `fusion.ranges_at_fused` (the default in `tetherd`): the camera fix fused
  with the two UWB ranges linearised at the fused position
  (`models::FuseRanges`) instead of with the closed-form fix and its
  covariance linearised at the fix (decisions/0012), scored on its own
  paired instants. Informational: no target uses it.
- **Tracker, all outputs**: every published estimate with a position,
  including re-published ones after a late camera frame re-ran the history.
- **Tracker at the pairs**: for each per-frame paired instant, the first
  tracker output after it, within 20 ms: the UWB cycle after the frame, whose
  ranges the pairing interpolated from, so both estimates have seen the frame
  and that cycle (the tracker publishes at UWB cycles). Without one, the
  output nearest in time, within 10 ms. "Live" takes what was
  published then, before the camera frames still in flight (100 ms perception
  latency) arrived. "Revised" takes the tracker's revision of that instant
  after the late frames re-ran its history (`TrackerOutput::revised`): the
  filter estimate with every measurement captured up to that instant, the
  information the per-frame pipeline waits for in its reorder window. An
  instant with no tracker output within 10 ms, or one without a position, is
  counted as unmatched. "tracker (revised) / fused" is the revised total RMSE
  over the per-frame fused total RMSE; the target is <= 0.7.
- **NEES** `e^T P^-1 e`, with P the estimate's 2x2 position covariance, over the
  same outputs as "all outputs" (a covariance that is not positive definite is
  not scored). For a consistent estimator it is chi-square with 2 degrees of
  freedom: mean 2, and 95 % of the truths inside the 95 % ellipse
  (`e^T P^-1 e <= 5.991`); the target is a coverage in [0.93, 0.97]. Successive
  outputs are correlated, so the coverage of one run is noisier than a count of
  independent samples suggests.
- **Switches**, counted as the CLEAR MOT metrics count identity switches
  (Bernardin and Stiefelhagen, 2008; decisions/0013): each output with a
  position is matched to a ground-truth person; the previous output's match
  holds while the estimate is within 0.7 m of that person, and otherwise the
  person nearest
  the estimate within 0.7 m takes it (nobody that close: no match). A switch
  is a match on a bystander whose previous match was the operator: the
  estimate has left the operator (by more than 0.7 m) for a bystander. The
  target (no switch) applies to `crossing` and `default`. For reference,
  "nearest-label switches" counts the same transitions of the nearest
  person's label without the persistence: when a bystander passes within
  0.7 m of the operator an estimate between them can be nearer the
  bystander for a moment and that label flickers, each flicker counting. The
  percentage is the share of matched outputs on a bystander.
- **Returns** (re-acquisition): the operator's visibility is decided at every
  camera frame as the simulator decides it: `models::InFieldOfView` of the
  point on the operator's vertical axis at the camera's height (occlusion by
  bystanders is not counted as leaving the view). A return is the first
  in-view frame after at least 1 s of out-of-view frames. It is reacquired by
  the first TRACKING output whose measurement time lies in the in-view
  interval; the time is from the return to when that output was available (its
  arrival, so it includes the camera latency). "r/n, mean / max" = reacquired
  of returns. A return that the run's end cuts off within 1 s is censored. The
  target: every return reacquired within 1 s.
- **Time in state**: the fraction of the tracker's outputs in each
  `TargetState`.
- **Covariance honesty by state**: the NEES and coverage above split by the
  output's `TargetState`, and per axis of R the mean of e_x^2 / P_xx and
  e_y^2 / P_yy. `tether evaluate --trace FILE` writes the rows behind every
  figure (one per scored output and estimator: state, truth, error,
  covariance, NEES) for a closer look; `tools/evaluation/trace_split.py`
  splits those rows by state and by the operator's motion (still, starting,
  walking, stopping) with the coverage, NEES and e^2 / P along and across the
  line of sight of each group (decisions/0019 has the figures over seeds
  1-12).

**Variants.** `ranges`: the tracker's UWB update is a second-order EKF
update on the two ranges (the range's bend across the line of sight in its
mean and covariance), with a mirror hypothesis beside the robot where two
ranges cannot tell front from back (decisions/0011); `closed_form`: the
closed-form fix and its covariance enter as a position measurement (the
mirror nearest the track's prediction). Both trackers see the same events.

**One seed is one draw.** A track that leaves on the mirror side, or a
coverage at the edge of its band, moves with the seed. `tools/evaluation/seeds.py
--seeds 12` runs this over seeds 1-12 and counts, per scenario, the seeds
with the coverage in the band, those with a track on the mirror side
(decisions/0011 has its figures) and the identity switches summed over the
seeds (decisions/0013 has the figures for `default` and `crossing`), and
gives the coverage pooled over all the seeds' outputs. One 60 s run's
coverage spreads by itself (its errors are correlated in time): with
`--oracle_scale` it also scales each scenario's covariances by the one
factor that makes the pooled coverage exactly 0.95 and counts the seeds then
in the band, which is what a covariance of the right size on average would
score per seed (decisions/0018 has the figures: 73 of 84, not 84).
)md");
  return md;
}

}  // namespace tether::evaluation
