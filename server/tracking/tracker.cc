#include "server/tracking/tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/models/camera.h"
#include "server/models/gaussian.h"
#include "server/models/similarity.h"
#include "server/models/uwb.h"
#include "server/tracking/assignment.h"

namespace tether::tracking {
namespace {

constexpr double kInitialVelocitySigma = 1.0;  // [m/s] of a new track
// Camera frames agreeing with a UWB-updated operator track that confirm it on return.
constexpr int kReacquireFrames = 3;
// Tentative tracks not seen again within this are dropped.
constexpr absl::Duration kTentativeTimeout = absl::Milliseconds(500);
// Without a UWB update for this long, a UWB cycle that fits no track restarts
// the operator's track from the closed-form fix.
constexpr absl::Duration kUwbRestart = absl::Seconds(1);
// Running-mean weight of a new body embedding.
constexpr double kAppearanceRate = 0.2;


std::string TrackLabel(uint64_t id) { return absl::StrCat("tracks/", id); }

void Normalise(std::vector<float>* v) {
  double n = 0;
  for (float x : *v) n += double(x) * x;
  if (n <= 0) return;
  const double s = 1.0 / std::sqrt(n);
  for (float& x : *v) x = static_cast<float>(x * s);
}

}  // namespace

Eigen::Matrix2d RobotPose::R_OR() const {
  const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
  Eigen::Matrix2d r;
  r << c, -s, s, c;
  return r;
}
Eigen::Vector2d RobotPose::ToO(const Eigen::Vector2d& p_R) const { return R_OR() * p_R + p_OR; }
Eigen::Vector2d RobotPose::ToR(const Eigen::Vector2d& p_O) const {
  return R_OR().transpose() * (p_O - p_OR);
}

Tracker::Tracker(const config::TetherConfig& config)
    : config_(config),
      gate1_(0.0),
      gate2_(models::ChiSquare2Quantile(config.tracking.gate_probability)) {
  // chi-square(1) quantile from the normal quantile: q1 = z^2, with z found by
  // bisection on erfc (no special-function library here).
  const double p = config.tracking.gate_probability;
  double lo = 0.0, hi = 10.0;
  for (int i = 0; i < 100; ++i) {
    const double mid = 0.5 * (lo + hi);
    (std::erf(mid / std::sqrt(2.0)) < p ? lo : hi) = mid;
  }
  gate1_ = lo * lo;
}

void Tracker::SetTarget(const std::string& operator_name,
                        std::vector<std::vector<float>> face_templates,
                        std::vector<std::vector<float>> body_templates) {
  const bool same_target = operator_name == target_;
  target_ = operator_name;
  face_templates_ = std::move(face_templates);
  body_templates_ = std::move(body_templates);
  for (auto& t : face_templates_) Normalise(&t);
  for (auto& t : body_templates_) Normalise(&t);
  // Setting the followed operator again (a client that re-sends its choice)
  // keeps their track: only the templates may have changed.
  if (same_target) return;
  state_.operator_track = 0;
  // A new operator is searched for, not "lost": nothing was tracked for them.
  state_.follower = operator_name.empty() ? TargetState::kNoTarget : TargetState::kSearching;
  state_.switch_candidate = 0;
  state_.switch_count = 0;
  state_.reacquiring = false;
  for (auto& [id, track] : state_.tracks) track.face_score = track.body_score = -1.0;
  // The past was tracked for someone else: do not re-run it for this target.
  history_.clear();
}

RobotPose Tracker::PoseAt(absl::Time t) const {
  RobotPose pose;
  if (odometry_.empty()) return pose;  // no odometry: the robot is static, O = R
  auto after = odometry_.lower_bound(t);
  auto pose_of = [](const Odometry& o) {
    RobotPose p;
    p.p_OR = o.p_OR;
    p.yaw_rad = o.yaw_rad;
    return p;
  };
  if (after == odometry_.begin()) return pose_of(after->second);
  auto before = std::prev(after);
  if (after == odometry_.end()) {
    // Extrapolate from the newest sample with its velocity (at most 0.5 s).
    const Odometry& o = before->second;
    const double dt = std::min(0.5, absl::ToDoubleSeconds(t - o.capture_time));
    RobotPose p = pose_of(o);
    p.p_OR += p.R_OR() * o.v_R * dt;
    p.yaw_rad += o.yaw_rate_radps * dt;
    return p;
  }
  const double span = absl::ToDoubleSeconds(after->first - before->first);
  const double a = span > 0 ? absl::ToDoubleSeconds(t - before->first) / span : 0.0;
  RobotPose p;
  p.p_OR = (1 - a) * before->second.p_OR + a * after->second.p_OR;
  const double dyaw =
      std::remainder(after->second.yaw_rad - before->second.yaw_rad, 2 * M_PI);
  p.yaw_rad = before->second.yaw_rad + a * dyaw;
  return p;
}

TrackerOutput Tracker::Process(const Measurement& m) {
  const absl::Time t = CaptureTime(m);
  if (const auto* o = std::get_if<Odometry>(&m)) {
    odometry_[o->capture_time] = *o;
    // Keep a bounded window of poses.
    while (!odometry_.empty() && odometry_.begin()->first < t - config_.tracking.history * 2) {
      odometry_.erase(odometry_.begin());
    }
  }
  TrackerOutput out;
  // UWB cycles are stamped on receipt, tens of milliseconds after capture:
  // unlike a camera frame (perception may fall behind) or odometry (a
  // client's clock), one older than the whole history is never just late.
  const bool uwb = std::holds_alternative<UwbRanging>(m);
  if (!history_.empty() && t < history_.front().capture) {
    ++state_.counters.too_late;
    // A late frame is dropped. UWB cycles older than the history one after
    // another mean the sensors' clock was set back: waiting for it to catch
    // up would stall tracking for as long as the step, so restart.
    if (!uwb || ++too_late_run_ < kClockStepBackCycles) return out;
    RestartOnNewTimeBase(&out.track_changes);
  }
  if (uwb) too_late_run_ = 0;
  if (history_.empty() || t >= history_.back().capture) {
    history_.push_back({t, m, state_});
    TrackerOutput applied = Apply(m, /*emit=*/true);
    out.target = std::move(applied.target);
    for (auto& c : applied.track_changes) out.track_changes.push_back(std::move(c));
  } else {
    // Late: roll back to just before it and re-run everything after.
    ++state_.counters.late;
    auto pos = std::upper_bound(history_.begin(), history_.end(), t,
                                [](absl::Time x, const HistoryEntry& e) { return x < e.capture; });
    const size_t k = static_cast<size_t>(pos - history_.begin());
    const TrackerCounters counters = state_.counters;
    state_ = history_[k].before;
    // Counters are about what happened, not re-lived.
    state_.counters = counters;
    history_.insert(history_.begin() + static_cast<std::ptrdiff_t>(k), {t, m, State()});
    std::vector<TrackEstimate> changes;
    for (size_t j = k; j < history_.size(); ++j) {
      const TrackerCounters keep = state_.counters;
      history_[j].before = state_;
      // The revised estimate goes out with the next UWB cycle; a re-run
      // publishes itself only when the camera is all there is.
      const bool last = j + 1 == history_.size();
      TrackerOutput step = Apply(history_[j].m, last && !UwbFresh(history_[j].capture),
                                 /*revise=*/!last);
      if (j != k) state_.counters = keep;  // re-runs do not count twice
      for (auto& c : step.track_changes) changes.push_back(std::move(c));
      if (last) {
        out.target = std::move(step.target);
      } else if (step.target) {
        out.revised.push_back(std::move(*step.target));
      }
    }
    // Report each changed track once, in its final state.
    std::map<uint64_t, TrackEstimate> last_change;
    for (auto& c : changes) last_change[c.id] = std::move(c);
    for (auto& [id, c] : last_change) out.track_changes.push_back(std::move(c));
  }
  // Forget what is older than the history window.
  while (history_.size() > 1 && history_.front().capture < history_.back().capture -
                                                              config_.tracking.history) {
    history_.pop_front();
  }
  return out;
}

void Tracker::RestartOnNewTimeBase(std::vector<TrackEstimate>* changes) {
  const RobotPose pose = state_.newest ? PoseAt(*state_.newest) : RobotPose();
  for (const auto& [id, track] : state_.tracks) {
    TrackEstimate e = ToEstimate(track, pose);
    e.status = TrackEstimate::Status::kDeleted;
    changes->push_back(std::move(e));
  }
  State fresh;
  fresh.counters = state_.counters;
  ++fresh.counters.clock_resets;
  fresh.next_id = state_.next_id;  // track ids are never reused
  fresh.follower = target_.empty() ? TargetState::kNoTarget : TargetState::kSearching;
  fresh.pending_reason = "sensor clock stepped back: tracking restarted";
  state_ = std::move(fresh);
  history_.clear();
  odometry_.clear();
  last_idle_.reset();
  too_late_run_ = 0;
}

std::optional<TargetEstimate> Tracker::Idle(absl::Time t) {
  if (target_.empty() || !state_.newest || t - *state_.newest < kIdlePeriod ||
      (last_idle_ && t - *last_idle_ < kIdlePeriod && *last_idle_ > *state_.newest)) {
    return std::nullopt;
  }
  last_idle_ = t;
  // Predict and age a copy: the real state moves only with measurements.
  const State saved = state_;
  PredictAll(t);
  std::vector<TrackEstimate> ignored;
  Lifecycle(t, &ignored);
  UpdateFollower(t);
  TargetEstimate e = MakeTarget(t);
  state_ = saved;
  return e;
}

bool Tracker::CameraFresh(const Track& track, absl::Time t) const {
  return track.last_camera && t - *track.last_camera <= config_.tracking.camera_fresh;
}

bool Tracker::UwbFresh(absl::Time t) const {
  auto op = state_.tracks.find(state_.operator_track);
  return op != state_.tracks.end() && op->second.last_uwb &&
         t - *op->second.last_uwb <= config_.tracking.uwb_fresh;
}

void Tracker::PredictAll(absl::Time t) {
  for (auto& [id, track] : state_.tracks) {
    if (t > track.time) {
      // Whether the camera has seen the track lately: without it, standing
      // cannot be told from walking across the ranges' line of sight.
      const bool seen = CameraFresh(track, t);
      track.filter.Predict(absl::ToDoubleSeconds(t - track.time), seen);
      if (track.mirror) track.mirror->Predict(absl::ToDoubleSeconds(t - track.time), seen);
      track.time = t;
    }
  }
}

static std::vector<MotionMode> MotionModes(const config::TrackingConfig& c) {
  if (c.motion_model == config::MotionModel::kCv) return {{c.accel_psd, 0.0}};
  std::vector<MotionMode> modes = {{c.imm_steady_accel_psd, c.imm_steady_sojourn_s},
                                   {c.imm_manoeuvre_accel_psd, c.imm_manoeuvre_sojourn_s}};
  if (c.imm_smooth) {
    MotionMode smooth{c.imm_smooth_accel_psd, c.imm_smooth_sojourn_s};
    smooth.needs_camera = true;
    modes.push_back(smooth);
  }
  if (c.imm_standing) {
    MotionMode standing;
    standing.mean_sojourn_s = c.imm_standing_sojourn_s;
    standing.sojourn_prior_episodes = c.imm_standing_sojourn_prior_episodes;
    standing.long_stand_after_s = c.imm_standing_long_after_s;
    standing.long_stand_sojourn_s = c.imm_standing_long_sojourn_s;
    standing.standing = true;
    standing.standing_position_psd = c.imm_standing_position_psd;
    standing.reentered_out_of_view = c.imm_standing_reentered_out_of_view;
    modes.push_back(standing);
  }
  return modes;
}

Tracker::Track& Tracker::NewTrack(absl::Time t, const Eigen::Vector2d& p_O,
                                  const Eigen::Matrix2d& cov_O) {
  Track track;
  track.id = state_.next_id++;
  track.filter = ImmFilter(MotionModes(config_.tracking), p_O, cov_O, kInitialVelocitySigma);
  track.time = t;
  track.hits = 1;
  return state_.tracks.emplace(track.id, std::move(track)).first->second;
}

double Tracker::OperatorSimilarity(const std::vector<float>& e,
                                   const std::vector<std::vector<float>>& templates) const {
  double best = -1.0;
  for (const auto& t : templates) best = std::max(best, models::CosineSimilarity(e, t));
  return best;
}

void Tracker::SetOperatorTrack(uint64_t id, const std::string& reason) {
  if (state_.operator_track != 0 && state_.operator_track != id) {
    ++state_.counters.operator_switches;
  }
  state_.operator_track = id;
  state_.switch_candidate = 0;
  state_.switch_count = 0;
  state_.pending_reason = reason;
}

TrackerOutput Tracker::Apply(const Measurement& m, bool emit, bool revise) {
  TrackerOutput out;
  const absl::Time t = CaptureTime(m);
  state_.newest = t;
  // A track unseen past its limit is gone before this measurement can revive
  // it: predicted over a long gap (a stalled sensor, a step of its clock) its
  // covariance is so wide that any fix would pass the gate, and updating
  // from it breaks down numerically (decisions/0026).
  if (!std::holds_alternative<Odometry>(m)) ExpireUnseen(t, &out.track_changes);
  PredictAll(t);
  if (const auto* d = std::get_if<PersonDetections>(&m)) {
    ApplyCamera(*d, &out.track_changes);
    Lifecycle(t, &out.track_changes);
  } else if (const auto* r = std::get_if<UwbRanging>(&m)) {
    ApplyUwb(*r, &out.track_changes);
    // Tracks age with UWB time too: while the camera is stalled, the people
    // it saw coast and are deleted instead of staying forever.
    Lifecycle(t, &out.track_changes);
  } else {
    return out;  // odometry only moves the frame
  }
  UpdateFollower(t);
  // UWB cycles publish (regular, low latency); a camera frame publishes only
  // when no UWB is fresh, so the rate stays the UWB's while both work.
  const bool publish =
      std::holds_alternative<UwbRanging>(m) || (!target_.empty() && !UwbFresh(t));
  if (emit && publish) {
    out.target = MakeTarget(t);
  } else if (revise && publish) {
    out.target = MakeTarget(t, /*revision=*/true);
  }
  return out;
}

Eigen::Matrix2d Tracker::WithPersistentError(const models::Gaussian2& fix_R) const {
  const double s = config_.tracking.camera_persistent_sigma_tangential_m;
  if (s <= 0.0) return fix_R.cov;
  return fix_R.cov + s * s * models::AcrossLineOfSight(config_.camera, fix_R.mean);
}

void Tracker::ApplyCamera(const PersonDetections& d, std::vector<TrackEstimate>* changes) {
  const absl::Time t = d.capture_time;
  const RobotPose pose = PoseAt(t);
  const Eigen::Matrix2d R_OR = pose.R_OR();
  struct Detection {
    models::Gaussian2 fix_O;
    const PersonDetection* source;
  };
  std::vector<Detection> detections;
  for (const PersonDetection& person : d.people) {
    auto fix = PersonFromDetection(config_.camera, person);
    if (!fix.ok()) continue;
    models::Gaussian2 g;
    g.mean = pose.ToO(fix->ground_R.mean);
    g.cov = R_OR * WithPersistentError(fix->ground_R) * R_OR.transpose();
    detections.push_back({g, &person});
  }

  // Assignment over Mahalanobis + appearance cost, gated.
  std::vector<uint64_t> ids;
  for (const auto& [id, track] : state_.tracks) ids.push_back(id);
  Eigen::MatrixXd cost(ids.size(), detections.size());
  for (size_t i = 0; i < ids.size(); ++i) {
    const Track& track = state_.tracks[ids[i]];
    for (size_t j = 0; j < detections.size(); ++j) {
      // In continuous view, the best mode's gate (imm_filter.h); a track
      // coming back into view is gated on its mix.
      auto nis = CameraFresh(track, t)
                     ? track.filter.BestModePositionNis(detections[j].fix_O.mean,
                                                        detections[j].fix_O.cov)
                     : track.filter.PositionNis(detections[j].fix_O.mean, detections[j].fix_O.cov);
      if (!nis.ok() || *nis > gate2_) {
        cost(i, j) = std::numeric_limits<double>::infinity();
        continue;
      }
      double c = *nis;
      const double cos =
          models::CosineSimilarity(track.appearance, detections[j].source->body_embedding);
      if (cos > -1.0) c += config_.tracking.appearance_weight * (1.0 - cos);
      cost(i, j) = c;
    }
  }
  const std::vector<int> assignment = SolveAssignment(cost);
  std::vector<bool> used(detections.size(), false);
  for (size_t i = 0; i < ids.size(); ++i) {
    if (assignment[i] < 0) continue;
    const Detection& det = detections[assignment[i]];
    used[assignment[i]] = true;
    Track& track = state_.tracks[ids[i]];
    auto r = track.filter.UpdatePosition(det.fix_O.mean, det.fix_O.cov,
                                         std::numeric_limits<double>::infinity());
    if (!r.ok()) continue;
    ++state_.counters.camera_updates;
    track.last_camera = t;
    track.mirror.reset();  // the camera sees the side
    ++track.hits;
    if (track.status != TrackEstimate::Status::kConfirmed &&
        track.hits >= config_.tracking.confirm_hits) {
      track.status = TrackEstimate::Status::kConfirmed;
    } else if (track.status == TrackEstimate::Status::kCoasting) {
      track.status = TrackEstimate::Status::kConfirmed;
    }
    const auto& body = det.source->body_embedding;
    if (!body.empty()) {
      if (track.appearance.size() != body.size()) {
        track.appearance = body;
      } else {
        for (size_t k = 0; k < body.size(); ++k) {
          track.appearance[k] = static_cast<float>((1 - kAppearanceRate) * track.appearance[k] +
                                                   kAppearanceRate * body[k]);
        }
      }
      Normalise(&track.appearance);
      if (!body_templates_.empty()) {
        const double s = OperatorSimilarity(body, body_templates_);
        track.body_score = track.body_score < -0.5 ? s : 0.7 * track.body_score + 0.3 * s;
      }
    }
    if (!det.source->face_embedding.empty() && !face_templates_.empty()) {
      track.face_score = OperatorSimilarity(det.source->face_embedding, face_templates_);
    }
    // The tag agrees with this track: evidence that it is the target.
    const bool tag_agrees = ids[i] == state_.operator_track && !target_.empty() &&
                            track.last_uwb && t - *track.last_uwb <= config_.tracking.uwb_fresh;
    track.identity.Observe(config_.identity, gallery_, t,
                           {det.source->face_embedding, det.source->body_embedding},
                           tag_agrees ? target_ : std::string());
    if (ids[i] == state_.operator_track) {
      SourceFix s;
      s.sensor = SourceFix::Sensor::kCamera;
      s.measurement_time = t;
      s.estimate.mean = pose.ToR(det.fix_O.mean);
      s.estimate.cov = R_OR.transpose() * det.fix_O.cov * R_OR;
      s.used = true;
      s.mahalanobis_squared = cost(i, assignment[i]);
      track.camera_fix = s;
    }
    changes->push_back(ToEstimate(track, pose));
  }
  for (size_t j = 0; j < detections.size(); ++j) {
    if (used[j]) continue;
    Track& track = NewTrack(t, detections[j].fix_O.mean, detections[j].fix_O.cov);
    track.last_camera = t;
    track.appearance = detections[j].source->body_embedding;
    Normalise(&track.appearance);
    if (!track.appearance.empty() && !body_templates_.empty()) {
      track.body_score = OperatorSimilarity(track.appearance, body_templates_);
    }
    if (!detections[j].source->face_embedding.empty() && !face_templates_.empty()) {
      track.face_score = OperatorSimilarity(detections[j].source->face_embedding, face_templates_);
    }
    changes->push_back(ToEstimate(track, pose));
  }
}

void Tracker::ApplyUwb(const UwbRanging& r, std::vector<TrackEstimate>* changes) {
  const absl::Time t = r.capture_time;
  const auto& anchors = config_.uwb.anchors;
  if (r.ranges.size() != anchors.size()) {
    ++state_.counters.uwb_errors;
    return;
  }
  const RobotPose pose = PoseAt(t);
  const Eigen::Matrix2d R_OR = pose.R_OR();

  // Corrected, usable ranges.
  std::vector<models::CorrectedRange> corrected;
  std::vector<int> usable;
  bool obstructed = false;
  for (size_t i = 0; i < anchors.size(); ++i) {
    auto c = models::CorrectRange(anchors[i], config_.uwb.obstruction, r.ranges[i]);
    if (!c.ok()) {
      ++state_.counters.uwb_errors;
      return;
    }
    obstructed |= c->obstructed;
    if (c->obstructed) ++state_.counters.obstructed;
    corrected.push_back(*c);
    if (!c->dropped && !c->obstructed) usable.push_back(static_cast<int>(i));
  }
  // An obstructed range is long by its episode's NLOS excess, one draw for
  // as long as the obstruction lasts, so inflating its sigma does not make it
  // honest. With range bias states (decisions/0016) it enters the range
  // update as |p - a| + b with b a state of the track's filter, started where
  // the camera has just seen the track (so that b is learnt from a known
  // position); otherwise it is left out and the other anchors and the
  // prediction carry the track.
  const bool bias_states = config_.tracking.range_bias_states &&
                           config_.tracking.uwb_update == config::UwbUpdate::kRanges;
  if (bias_states) SyncRangeBiases(corrected, t);
  // The ranges the range update uses, by anchor: the unflagged ones, and the
  // flagged ones whose bias the operator's track carries.
  std::vector<int> with_flagged;
  auto op = state_.tracks.find(state_.operator_track);
  for (size_t i = 0; i < anchors.size(); ++i) {
    const models::CorrectedRange& c = corrected[i];
    const bool biased = bias_states && c.obstructed && !c.dropped &&
                        op != state_.tracks.end() &&
                        op->second.filter.range_bias_active(static_cast<int>(i));
    if ((!c.dropped && !c.obstructed) || biased) with_flagged.push_back(static_cast<int>(i));
  }
  if (with_flagged.empty()) return;

  // Range measurement in O: anchors moved with the robot; covariance with the
  // anchor-spacing uncertainty (two-anchor layout) correlated between ranges.
  std::vector<int> ranged;
  std::vector<Eigen::Vector2d> anchors_O;
  Eigen::VectorXd z;
  Eigen::MatrixXd Rz;
  std::vector<int> anchor_ids;  // each range's bias slot (its anchor)
  const auto use_ranges = [&](const std::vector<int>& set) {
    ranged = set;
    anchors_O.clear();
    z.resize(ranged.size());
    Rz = Eigen::MatrixXd::Zero(ranged.size(), ranged.size());
    for (size_t k = 0; k < ranged.size(); ++k) {
      anchors_O.push_back(pose.ToO(anchors[ranged[k]].p_RA));
      z(k) = corrected[ranged[k]].range_m;
      Rz(k, k) = corrected[ranged[k]].sigma_m * corrected[ranged[k]].sigma_m;
    }
    anchor_ids = bias_states ? ranged : std::vector<int>();
  };
  use_ranges(with_flagged);

  // The closed-form fix (both mirrors), for starting a track and for the
  // closed-form update variant.
  std::optional<models::TwoAnchorFix> fix;
  if (anchors.size() == 2 && usable.size() == 2) {
    auto f = models::SolveTwoAnchors(config_.uwb, corrected[0].range_m, corrected[1].range_m,
                                     corrected[0].sigma_m, corrected[1].sigma_m);
    if (f.ok()) fix = *f;
  }
  auto to_O = [&](const models::Gaussian2& g) {
    models::Gaussian2 o;
    o.mean = pose.ToO(g.mean);
    o.cov = R_OR * g.cov * R_OR.transpose();
    return o;
  };

  auto range_cov_for = [&](const Track& track) {
    Eigen::MatrixXd R = Rz;
    if (anchors.size() == 2 && ranged.size() == 2) {
      const Eigen::Vector2d e = (anchors_O[0] - anchors_O[1]).normalized();
      Eigen::Vector2d J;
      for (int k = 0; k < 2; ++k) {
        const Eigen::Vector2d u = (track.filter.position() - anchors_O[k]).normalized();
        J(k) = (k == 0 ? -0.5 : 0.5) * u.dot(e);
      }
      R += J * J.transpose() * config_.uwb.baseline_sigma_m * config_.uwb.baseline_sigma_m;
    }
    return R;
  };
  double gate = ranged.size() == 1 ? gate1_ : gate2_;
  const RangeOrder range_order = config_.tracking.range_update_second_order
                                     ? RangeOrder::kSecond
                                     : RangeOrder::kFirst;
  // The two-anchor layout's mirror line in O at this cycle.
  std::optional<AnchorLine> anchor_line;
  if (anchors.size() == 2) {
    const Eigen::Vector2d a0 = pose.ToO(anchors[0].p_RA), a1 = pose.ToO(anchors[1].p_RA);
    const Eigen::Vector2d along = (a0 - a1).normalized();
    anchor_line = AnchorLine{0.5 * (a0 + a1), Eigen::Vector2d(-along.y(), along.x())};
  }
  auto nis_of = [&](const Track& track) -> double {
    if (config_.tracking.uwb_update == config::UwbUpdate::kClosedForm) {
      if (!fix) return std::numeric_limits<double>::infinity();
      double best = std::numeric_limits<double>::infinity();
      for (const auto* g : {&fix->front, &fix->back}) {
        const models::Gaussian2 o = to_O(*g);
        auto nis = track.filter.PositionNis(o.mean, o.cov);
        if (nis.ok()) best = std::min(best, *nis);
      }
      return best;
    }
    auto nis =
        track.filter.RangesNis(anchors_O, z, range_cov_for(track), range_order, anchor_ids);
    return nis.ok() ? *nis : std::numeric_limits<double>::infinity();
  };
  auto update = [&](Track& track) -> bool {
    if (config_.tracking.uwb_update == config::UwbUpdate::kClosedForm) {
      if (!fix) return false;
      // The mirror nearest the prediction.
      const models::Gaussian2 front = to_O(fix->front), back = to_O(fix->back);
      const bool use_back = (back.mean - track.filter.position()).squaredNorm() <
                            (front.mean - track.filter.position()).squaredNorm();
      const models::Gaussian2& g = use_back ? back : front;
      auto res = track.filter.UpdatePosition(g.mean, g.cov, std::numeric_limits<double>::infinity());
      return res.ok() && res->applied;
    }
    const bool camera_fresh = CameraFresh(track, t);
    const Eigen::MatrixXd R = range_cov_for(track);
    const bool reweigh = camera_fresh || config_.tracking.imm_reweigh_on_uwb_alone;
    const double inf = std::numeric_limits<double>::infinity();
    // Outside the view, beside the robot: take on the mirror hypothesis.
    if (config_.tracking.mirror_hypothesis && anchor_line && ranged.size() == 2 &&
        !camera_fresh && !track.mirror) {
      MaybeSplitMirror(*anchor_line, &track);
    }
    auto res = track.filter.UpdateRanges(anchors_O, z, R, inf, reweigh, range_order,
                                         camera_fresh, anchor_ids);
    if (!res.ok() || !res->applied) return false;
    if (track.mirror) {
      auto mirror_res = track.mirror->UpdateRanges(anchors_O, z, R, inf, reweigh, range_order,
                                                   camera_fresh, anchor_ids);
      if (mirror_res.ok() && mirror_res->applied && anchor_line) {
        WeighMirror(*anchor_line, res->log_likelihood, mirror_res->log_likelihood, &track);
      } else {
        track.mirror.reset();
      }
    }
    return true;
  };
  auto record_source = [&](Track& track) {
    SourceFix s;
    s.sensor = SourceFix::Sensor::kUwb;
    s.measurement_time = t;
    if (fix) {
      // The mirror on the track's side, for display.
      const models::Gaussian2 front = to_O(fix->front), back = to_O(fix->back);
      const bool use_back = (back.mean - track.filter.position()).squaredNorm() <
                            (front.mean - track.filter.position()).squaredNorm();
      s.estimate = use_back ? fix->back : fix->front;
    } else {
      s.estimate.mean = pose.ToR(track.filter.position());
      s.estimate.cov = Eigen::Matrix2d::Identity();
    }
    s.obstructed = obstructed;
    s.used = true;
    track.uwb_fix = s;
  };

  // Identity evidence against the operator: a face or body score measured
  // and below its threshold.
  const auto known_other = [&](const Track& track) {
    return (track.face_score > -0.5 && track.face_score < config_.tracking.face_match_threshold) ||
           (track.body_score > -0.5 && track.body_score < config_.tracking.body_match_threshold);
  };

  // The track other than the operator's that agrees best with the ranges
  // among those `eligible` accepts (0: none within the gate).
  const auto best_agreeing = [&](const auto& eligible) {
    uint64_t best_id = 0;
    double best_nis = gate;
    for (auto& [id, track] : state_.tracks) {
      if (id == state_.operator_track || !eligible(track)) continue;
      const double nis = nis_of(track);
      if (nis <= best_nis) {
        best_nis = nis;
        best_id = id;
      }
    }
    return best_id;
  };
  // One more cycle in favour of moving the operator to `id`; true once there
  // have been kSwitchCycles in a row.
  const auto switch_cycle = [&](uint64_t id) {
    if (state_.switch_candidate == id) {
      ++state_.switch_count;
    } else {
      state_.switch_candidate = id;
      state_.switch_count = 1;
    }
    return state_.switch_count >= kSwitchCycles;
  };
  const auto no_switch = [&] {
    state_.switch_candidate = 0;
    state_.switch_count = 0;
  };
  const auto apply = [&](Track& track) {
    record_source(track);
    if (update(track)) {
      ++state_.counters.uwb_updates;
      track.last_uwb = t;
      changes->push_back(ToEstimate(track, pose));
    }
  };

  // A flagged range whose excess lies far beyond its bias's prior (a real
  // no-direct-path range can be metres long, docs/uwb-obstruction.md) would
  // take the unflagged ranges down with it at the gate; then it is left out
  // (counted as gated) and the others go on alone, as without bias states.
  if (ranged.size() > usable.size() && !usable.empty() && op != state_.tracks.end() &&
      !(nis_of(op->second) <= gate)) {
    ++state_.counters.gated_uwb;
    use_ranges(usable);
    gate = ranged.size() == 1 ? gate1_ : gate2_;
  }

  // 1. The operator's track, if UWB agrees with it.
  if (op != state_.tracks.end() && nis_of(op->second) <= gate) {
    // Two ranges agree with two mirror positions. While the camera does not
    // see the operator's track, a confirmed track the camera does see that
    // also agrees with the ranges is the tag's side (the camera resolves the
    // mirror, the front/back rule): after kSwitchCycles cycles the
    // operator moves to it, unless its face or body says it is someone else.
    const uint64_t seen_id =
        CameraFresh(op->second, t) || anchors.size() != 2
            ? 0
            : best_agreeing([&](const Track& track) {
                return CameraFresh(track, t) && !known_other(track) &&
                       track.status != TrackEstimate::Status::kTentative;
              });
    if (seen_id == 0) {
      no_switch();
    } else if (switch_cycle(seen_id)) {
      SetOperatorTrack(seen_id, absl::StrCat("the camera sees ", TrackLabel(seen_id),
                                             " where the UWB ranges also agree (the mirror "
                                             "resolved) for ",
                                             kSwitchCycles, " cycles"));
      apply(state_.tracks[seen_id]);
      return;
    }
    apply(op->second);
    return;
  }
  // 2. Another track that agrees: the tag may have moved with that person.
  // Only ranges that fix a point (two or more) are UWB consistency: one range
  // agrees with everyone at that distance, so with an anchor obstructed a
  // bystander as far away as the hidden operator would take the tag. Nor does
  // the tag move to a track whose face or body says it is someone else.
  const uint64_t best_id =
      usable.size() < 2
          ? 0
          : best_agreeing([&](const Track& track) { return !known_other(track); });
  const bool have_operator = op != state_.tracks.end();
  if (best_id != 0) {
    if (!have_operator) {
      SetOperatorTrack(best_id, absl::StrCat("UWB tag matches ", TrackLabel(best_id)));
    } else if (switch_cycle(best_id)) {
      SetOperatorTrack(best_id, absl::StrCat("UWB tag consistent with ", TrackLabel(best_id),
                                             " for ", kSwitchCycles, " cycles"));
    }
    if (state_.operator_track == best_id) {
      apply(state_.tracks[best_id]);
      return;
    }
  }
  ++state_.counters.gated_uwb;
  // 3. Nothing agrees: (re)start the operator's track from the closed form
  // when there is none or it has had no UWB for a while.
  const bool stale = !have_operator || !op->second.last_uwb ||
                     t - *op->second.last_uwb > kUwbRestart;
  if (target_.empty() || !fix || !stale) return;
  models::Gaussian2 start = to_O(fix->front);
  if (have_operator) {
    const models::Gaussian2 back = to_O(fix->back);
    if ((back.mean - op->second.filter.position()).squaredNorm() <
        (start.mean - op->second.filter.position()).squaredNorm()) {
      start = back;
    }
  }
  Track& track = NewTrack(t, start.mean, start.cov);
  track.last_uwb = t;
  track.status = TrackEstimate::Status::kConfirmed;  // the tag is real
  SetOperatorTrack(track.id, have_operator ? "UWB restarted the operator's track"
                                           : "started from the UWB fix");
  record_source(track);
  changes->push_back(ToEstimate(track, pose));
}

void Tracker::SyncRangeBiases(const std::vector<models::CorrectedRange>& corrected, absl::Time t) {
  const double sigma = config_.uwb.obstruction.nlos_bias_sigma_m;
  const double psd = config_.tracking.range_bias_psd;
  for (auto& [id, track] : state_.tracks) {
    for (ImmFilter* f : {&track.filter, track.mirror ? &*track.mirror : nullptr}) {
      if (f == nullptr) continue;
      for (size_t i = 0; i < corrected.size() && static_cast<int>(i) < kMaxRangeBiases; ++i) {
        const bool biased = corrected[i].obstructed && !corrected[i].dropped;
        const int a = static_cast<int>(i);
        if (biased && !f->range_bias_active(a) && CameraFresh(track, t)) {
          f->StartRangeBias(a, sigma, psd);
        }
        if (!biased && f->range_bias_active(a)) f->EndRangeBias(a);
      }
    }
  }
}

absl::Duration Tracker::Unseen(const Track& track, absl::Time t) {
  std::optional<absl::Time> last = track.last_camera;
  if (track.last_uwb && (!last || *track.last_uwb > *last)) last = track.last_uwb;
  return last ? t - *last : absl::InfiniteDuration();
}

void Tracker::ExpireUnseen(absl::Time t, std::vector<TrackEstimate>* changes) {
  const RobotPose pose = PoseAt(t);
  for (auto it = state_.tracks.begin(); it != state_.tracks.end();) {
    const Track& track = it->second;
    const bool is_operator = it->first == state_.operator_track;
    const absl::Duration unseen = Unseen(track, t);
    const bool tentative_expired =
        track.status == TrackEstimate::Status::kTentative && unseen > kTentativeTimeout;
    const absl::Duration limit = is_operator ? config_.tracking.lost_after
                                             : config_.tracking.delete_after;
    if (tentative_expired || unseen > limit) {
      TrackEstimate e = ToEstimate(track, pose);
      e.status = TrackEstimate::Status::kDeleted;
      changes->push_back(e);
      if (is_operator) state_.operator_track = 0;
      it = state_.tracks.erase(it);
      continue;
    }
    ++it;
  }
}

void Tracker::Lifecycle(absl::Time t, std::vector<TrackEstimate>* changes) {
  ExpireUnseen(t, changes);
  const RobotPose pose = PoseAt(t);
  for (auto& [id, track] : state_.tracks) {
    if (track.status == TrackEstimate::Status::kConfirmed &&
        Unseen(track, t) > config_.tracking.coast_after) {
      track.status = TrackEstimate::Status::kCoasting;
      changes->push_back(ToEstimate(track, pose));
    }
  }
}

void Tracker::UpdateFollower(absl::Time t) {
  const TargetState before = state_.follower;
  std::string reason;
  TargetState next;
  auto op = state_.tracks.find(state_.operator_track);
  if (target_.empty()) {
    next = TargetState::kNoTarget;
    reason = "no operator selected";
  } else if (op == state_.tracks.end()) {
    next = state_.follower == TargetState::kNoTarget || state_.follower == TargetState::kSearching
               ? TargetState::kSearching
               : TargetState::kLost;
    reason = next == TargetState::kSearching ? "waiting for the operator's UWB tag"
                                             : "operator's track lost";
    state_.reacquiring = false;
  } else {
    Track& track = op->second;
    const bool uwb = track.last_uwb && t - *track.last_uwb <= config_.tracking.uwb_fresh;
    const bool cam = CameraFresh(track, t);
    const bool seen_now = track.last_camera && *track.last_camera == t;
    // Back in view after a gap: re-confirm identity before following by camera.
    if (seen_now && !state_.reacquiring && state_.follower != TargetState::kTracking &&
        state_.follower != TargetState::kCameraOnly && state_.follower != TargetState::kSearching &&
        state_.follower != TargetState::kNoTarget && state_.follower != TargetState::kReacquiring) {
      state_.reacquiring = true;
      state_.reacquire_confirmations = 0;
    }
    if (state_.reacquiring && seen_now) {
      const double face = track.face_score, body = track.body_score;
      if (face >= config_.tracking.face_match_threshold) {
        state_.reacquiring = false;
        reason = absl::StrFormat("re-confirmed by face match %.2f", face);
      } else if (body >= config_.tracking.body_match_threshold) {
        state_.reacquiring = false;
        reason = absl::StrFormat("re-confirmed by body match %.2f", body);
      } else if (uwb && ++state_.reacquire_confirmations >= kReacquireFrames) {
        state_.reacquiring = false;
        reason = absl::StrCat("re-confirmed: camera agrees with the UWB tag for ",
                              kReacquireFrames, " frames");
      }
    }
    // Re-confirmation needs the camera: once it has lost the operator again
    // (or stalled), they are not "back in view" and UWB alone says where.
    if (state_.reacquiring && !cam) state_.reacquiring = false;
    if (state_.reacquiring) {
      next = TargetState::kReacquiring;
      reason = "back in view, confirming identity";
    } else if (uwb && cam) {
      next = TargetState::kTracking;
      if (reason.empty()) reason = "camera and UWB agree";
    } else if (uwb) {
      next = TargetState::kUwbOnly;
      reason = "no camera detection (outside the view or occluded)";
    } else if (cam) {
      next = TargetState::kCameraOnly;
      reason = "no usable UWB range";
    } else {
      std::optional<absl::Time> last = track.last_camera;
      if (track.last_uwb && (!last || *track.last_uwb > *last)) last = track.last_uwb;
      next = last && t - *last <= config_.tracking.lost_after ? TargetState::kCoasting
                                                              : TargetState::kLost;
      reason = next == TargetState::kCoasting ? "no fresh measurement: predicting"
                                              : "no measurement for too long";
    }
  }
  state_.follower = next;
  // The reason names what changed: the state, or the operator's track.
  if (next != before) {
    state_.follower_reason =
        state_.pending_reason.empty() ? reason : absl::StrCat(state_.pending_reason, "; ", reason);
  } else if (!state_.pending_reason.empty()) {
    state_.follower_reason = state_.pending_reason;
  }
  state_.pending_reason.clear();
}

// The mirror hypothesis (decisions/0011): two ranges cannot tell the side
// of the anchors' line, so near it the track carries its mirror image as a
// second filter, and the ranges' likelihoods over the following cycles decide
// which one moves as a person does.
void Tracker::MaybeSplitMirror(const AnchorLine& line, Track* track) {
  const Eigen::Vector2d& n = line.normal;
  const double side = n.dot(track->filter.position() - line.point);
  const double sigma = std::sqrt(n.dot(track->filter.position_cov() * n));
  // Probability mass of the prediction beyond the line.
  const double beyond = 0.5 * std::erfc(std::abs(side) / (sigma * std::sqrt(2.0)));
  if (beyond > config_.tracking.mirror_split_probability) {
    track->mirror = track->filter.Reflected(line.point, n);
    track->mirror_weight = beyond;
    ++state_.counters.mirror_splits;
  }
}

void Tracker::WeighMirror(const AnchorLine& line, double log_l, double mirror_log_l,
                          Track* track) {
  // w' = w L_m / (w L_m + (1 - w) L), in logs.
  const double a = std::log(1.0 - track->mirror_weight) + log_l;
  const double b = std::log(track->mirror_weight) + mirror_log_l;
  track->mirror_weight = 1.0 / (1.0 + std::exp(a - b));
  if (!std::isfinite(track->mirror_weight)) {
    track->mirror.reset();
    return;
  }
  if (track->mirror_weight > 0.5) {
    std::swap(track->filter, *track->mirror);
    track->mirror_weight = 1.0 - track->mirror_weight;
    ++state_.counters.mirror_swaps;
  }
  // Drop the mirror once it is unlikely, or once both hypotheses are on the
  // same side and overlap (it crossed the line too).
  const Eigen::Vector2d d = track->mirror->position() - track->filter.position();
  const double overlap =
      d.dot((track->filter.position_cov() + track->mirror->position_cov()).ldlt().solve(d));
  const bool same_side = line.normal.dot(track->filter.position() - line.point) *
                             line.normal.dot(track->mirror->position() - line.point) >
                         0.0;
  if (track->mirror_weight < config_.tracking.mirror_drop_probability ||
      (same_side && overlap < 4.0)) {
    track->mirror.reset();
  }
}

Eigen::Matrix2d Tracker::PublishedPositionCov(const Track& track) {
  if (!track.mirror) return track.filter.position_cov();
  // The second moment about the published (likelier) mean, the mirror's share
  // included: the side is not settled yet, and the covariance says how far
  // off the estimate is if it is the other one.
  const double w = track.mirror_weight;
  const Eigen::Vector2d d = track.mirror->position() - track.filter.position();
  return (1.0 - w) * track.filter.position_cov() +
         w * (track.mirror->position_cov() + d * d.transpose());
}

TrackEstimate Tracker::ToEstimate(const Track& track, const RobotPose& pose) const {
  TrackEstimate e;
  e.id = track.id;
  e.status = track.status;
  e.measurement_time = track.time;
  const Eigen::Matrix2d R_RO = pose.R_OR().transpose();
  e.position.mean = pose.ToR(track.filter.position());
  e.position.cov = R_RO * PublishedPositionCov(track) * R_RO.transpose();
  e.velocity = R_RO * track.filter.velocity();
  if (track.id == state_.operator_track && !target_.empty()) {
    // The operator's tag is on this track.
    e.operator_name = target_;
    e.has_uwb = track.last_uwb.has_value();
    e.identity_confidence = 1.0;
  } else if (!track.identity.operator_name().empty()) {
    e.operator_name = track.identity.operator_name();
    e.identity_confidence = track.identity.score();
  } else if (gallery_.empty() && !target_.empty() &&
             std::max(track.face_score, track.body_score) >=
                 std::min(config_.tracking.face_match_threshold,
                          config_.tracking.body_match_threshold)) {
    // No gallery (only the target's templates): the target's match.
    e.operator_name = target_;
    e.identity_confidence = std::max(track.face_score, track.body_score);
  } else {
    e.identity_confidence = track.identity.score();
  }
  return e;
}

TargetEstimate Tracker::MakeTarget(absl::Time t, bool revision) {
  TargetEstimate e;
  e.measurement_time = t;
  e.state = state_.follower;
  e.operator_name = target_;
  e.state_reason = state_.follower_reason;
  if (!revision) {
    e.sequence = ++sequence_;
    e.state_changed = !emitted_any_ || emitted_ != state_.follower;
    emitted_any_ = true;
    emitted_ = state_.follower;
  }
  auto op = state_.tracks.find(state_.operator_track);
  if (op != state_.tracks.end()) {
    const Track& track = op->second;
    if (track.uwb_fix && t - track.uwb_fix->measurement_time <= config_.tracking.uwb_fresh) {
      e.sources.push_back(*track.uwb_fix);
    }
    if (track.camera_fix &&
        t - track.camera_fix->measurement_time <= config_.tracking.camera_fresh) {
      e.sources.push_back(*track.camera_fix);
    }
  }
  if (op != state_.tracks.end() && state_.follower != TargetState::kLost) {
    const Track& track = op->second;
    const RobotPose pose = PoseAt(t);
    const Eigen::Matrix2d R_RO = pose.R_OR().transpose();
    models::Gaussian2 odom;
    odom.mean = track.filter.position();
    odom.cov = PublishedPositionCov(track);
    e.odom_position = odom;
    e.odom_velocity = track.filter.velocity();
    models::Gaussian2 p;
    p.mean = pose.ToR(odom.mean);
    p.cov = R_RO * odom.cov * R_RO.transpose();
    e.position = p;
    models::Gaussian2 v;
    v.mean = R_RO * track.filter.velocity();
    v.cov = R_RO * track.filter.velocity_cov() * R_RO.transpose();
    e.velocity = v;
    e.track_id = track.id;
    // The tag is worn by the operator: UWB-backed tracks are theirs; camera
    // evidence alone counts as much as it matches.
    e.identity_confidence =
        track.last_uwb ? 1.0 : std::clamp(std::max(track.face_score, track.body_score), 0.0, 1.0);
  }
  return e;
}

std::vector<TrackEstimate> Tracker::Tracks() const {
  std::vector<TrackEstimate> out;
  const RobotPose pose = state_.newest ? PoseAt(*state_.newest) : RobotPose();
  for (const auto& [id, track] : state_.tracks) out.push_back(ToEstimate(track, pose));
  return out;
}

}  // namespace tether::tracking
