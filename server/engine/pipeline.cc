#include "server/engine/pipeline.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "server/models/fusion.h"
#include "server/models/similarity.h"
#include "server/models/uwb.h"

namespace tether {
namespace {

// A dropped (obstructed) range is replaced by the last good one for this long,
// as the paper does ("we do not update the distance information").
constexpr absl::Duration kRangeHold = absl::Milliseconds(500);
// Without a UWB fix for this long, camera frames drive the estimate.
constexpr absl::Duration kUwbStale = absl::Milliseconds(300);
// Without any fix of the operator for this long, the target is lost.
constexpr absl::Duration kLostAfter = absl::Seconds(1);
// The side (front/back) chosen last is kept for this long when the camera
// cannot decide.
constexpr absl::Duration kSideMemory = absl::Seconds(2);
// Track table: confirmed after this many hits, coasting when unseen for
// kCoastAfter, deleted when unseen for kDeleteAfter.
constexpr int kConfirmHits = 3;
constexpr absl::Duration kCoastAfter = absl::Milliseconds(200);
constexpr absl::Duration kDeleteAfter = absl::Seconds(1);
// Walking speed bound used to widen the association gate between frames.
constexpr double kMaxSpeedMps = 2.0;
// A camera frame this recent still vouches for the target (state TRACKING,
// the mirror side), though only a synchronous one is fused.
constexpr absl::Duration kAssociationGap = absl::Milliseconds(150);
// A body embedding below this cosine to every template is someone else.
constexpr double kBodyMatch = 0.45;


models::Gaussian2 Widened(const models::Gaussian2& g, double dt_s) {
  models::Gaussian2 out = g;
  const double grow = kMaxSpeedMps * std::max(dt_s, 0.0);
  out.cov += Eigen::Matrix2d::Identity() * grow * grow;
  return out;
}

}  // namespace

Pipeline::Pipeline(const config::TetherConfig& config)
    : config_(config), held_ranges_(config.uwb.anchors.size()) {}

void Pipeline::SetTarget(const std::string& operator_name,
                         std::vector<std::vector<float>> body_templates) {
  body_templates_ = std::move(body_templates);
  if (operator_name == target_) return;
  target_ = operator_name;
  last_target_.reset();
  last_target_time_.reset();
}

std::vector<TrackEstimate> Pipeline::Tracks() const {
  std::vector<TrackEstimate> out;
  out.reserve(tracks_.size());
  for (const auto& [id, track] : tracks_) out.push_back(track.estimate);
  return out;
}

TargetEstimate Pipeline::NewEstimate(absl::Time t, TargetState state) {
  TargetEstimate e;
  e.sequence = ++sequence_;
  e.measurement_time = t;
  e.state = target_.empty() ? TargetState::kNoTarget : state;
  e.operator_name = target_;
  return e;
}

PipelineOutput Pipeline::Process(const Measurement& m) {
  if (const auto* r = std::get_if<UwbRanging>(&m)) return ProcessUwb(*r);
  if (const auto* d = std::get_if<PersonDetections>(&m)) return ProcessCamera(*d);
  // Odometry moves the tracks' frame; the per-frame pipeline has no state to
  // move (the tracker uses it).
  return {};
}

PipelineOutput Pipeline::ProcessUwb(const UwbRanging& r) {
  PipelineOutput out;
  ++uwb_counters_.measurements;
  uwb_counters_.last_capture_time = r.capture_time;
  const auto& anchors = config_.uwb.anchors;
  if (r.ranges.size() != anchors.size()) {
    ++uwb_counters_.errors;
    return out;
  }

  // Correct each range; obstructed ranges are inflated or replaced by the
  // last good value.
  std::vector<models::CorrectedRange> ranges;
  bool obstructed = false;
  for (size_t i = 0; i < anchors.size(); ++i) {
    auto corrected = models::CorrectRange(anchors[i], config_.uwb.obstruction, r.ranges[i]);
    if (!corrected.ok()) {
      ++uwb_counters_.errors;
      return out;
    }
    if (corrected->obstructed) {
      ++uwb_counters_.obstructed;
      obstructed = true;
    }
    if (corrected->dropped) {
      ++uwb_counters_.rejected;
      const auto& held = held_ranges_[i];
      if (!held || r.capture_time - held->time > kRangeHold) {
        ranges.push_back(*corrected);  // stays dropped: no usable value
        continue;
      }
      corrected->range_m = held->range_m;
      corrected->sigma_m = held->sigma_m;
      corrected->dropped = false;
    } else if (!corrected->obstructed) {
      held_ranges_[i] = HeldRange{corrected->range_m, corrected->sigma_m, r.capture_time};
    }
    ranges.push_back(*corrected);
  }

  const std::optional<UwbCycle> previous_cycle =
      std::exchange(last_cycle_, UwbCycle{r.capture_time, ranges});

  const std::vector<models::Gaussian2> candidates = SolveCandidates(ranges);
  if (candidates.empty()) return out;  // camera frames carry on alone (kUwbStale)
  last_uwb_fix_time_ = r.capture_time;

  if (target_.empty()) {
    out.target = NewEstimate(r.capture_time, TargetState::kNoTarget);
    return out;
  }

  // The last camera frame, if recent enough to vouch for the target (and to
  // pick the mirror); it is fused only when synchronous with this cycle.
  const CameraFrame* frame = nullptr;
  if (last_frame_ && absl::AbsDuration(r.capture_time - last_frame_->capture_time) <=
                         kAssociationGap) {
    frame = &*last_frame_;
  }

  // Pick the candidate and the person fix that agree best.
  int best_candidate = -1;
  int best_person = -1;
  double best_d2 = std::numeric_limits<double>::infinity();
  if (frame != nullptr) {
    const double dt = absl::ToDoubleSeconds(absl::AbsDuration(r.capture_time - frame->capture_time));
    for (size_t c = 0; c < candidates.size(); ++c) {
      for (size_t p = 0; p < frame->people.size(); ++p) {
        if (!frame->may_be_operator[p]) continue;
        auto d2 = models::MahalanobisSquared(candidates[c], Widened(frame->people[p], dt));
        if (d2.ok() && *d2 < best_d2) {
          best_d2 = *d2;
          best_candidate = static_cast<int>(c);
          best_person = static_cast<int>(p);
        }
      }
    }
  }
  const double gate = models::ChiSquare2Quantile(config_.fusion.gate_probability);
  const bool agrees = best_person >= 0 && best_d2 <= gate;
  // The paper fuses simultaneous measurements: a frame is fused once, with
  // the first UWB cycle within max_pairing_gap of its capture (at 50 Hz UWB,
  // at most 20 ms later). Fusing an older frame would carry the person's
  // motion since its capture into the estimate.
  const bool fuse = agrees && !frame->fused &&
                    absl::AbsDuration(r.capture_time - frame->capture_time) <=
                        config_.fusion.max_pairing_gap;

  // Front/back: the camera decides when it agrees; otherwise the side nearest
  // the last estimate; otherwise the front (where the camera looks).
  size_t chosen = 0;
  if (agrees) {
    chosen = static_cast<size_t>(best_candidate);
  } else if (candidates.size() == 2 && last_target_ && last_target_time_ &&
             r.capture_time - *last_target_time_ <= kSideMemory) {
    const double d_front = (candidates[0].mean - last_target_->mean).squaredNorm();
    const double d_back = (candidates[1].mean - last_target_->mean).squaredNorm();
    chosen = d_back < d_front ? 1 : 0;
  }
  const models::Gaussian2& uwb = candidates[chosen];

  TargetEstimate e = NewEstimate(r.capture_time, TargetState::kUwbOnly);
  SourceFix uwb_source;
  uwb_source.sensor = SourceFix::Sensor::kUwb;
  uwb_source.measurement_time = r.capture_time;
  uwb_source.estimate = uwb;
  uwb_source.obstructed = obstructed;
  uwb_source.used = true;

  if (best_person >= 0) {
    SourceFix cam_source;
    cam_source.sensor = SourceFix::Sensor::kCamera;
    cam_source.measurement_time = frame->capture_time;
    cam_source.estimate = frame->people[best_person];
    cam_source.mahalanobis_squared = best_d2;
    cam_source.used = false;
    uwb_source.mahalanobis_squared = best_d2;
    if (agrees) {
      // Both sensors see the target; between synchronous frames the
      // position is the UWB fix's.
      e.state = TargetState::kTracking;
      MarkUwbTrack(frame->track_ids[best_person], &out.track_changes);
    } else {
      ++fusion_rejections_;
    }
    if (fuse) {
      // The UWB side at the frame's capture time: the ranges interpolated
      // between the cycle before the frame and this one.
      std::vector<models::CorrectedRange> fuse_ranges = ranges;
      models::Gaussian2 fuse_uwb = uwb;
      absl::Time fuse_time = r.capture_time;
      if (auto at_frame = InterpolatedRanges(previous_cycle, frame->capture_time, r.capture_time,
                                             ranges)) {
        const std::vector<models::Gaussian2> c =
            SolveCandidates(*at_frame, /*count_errors=*/false);
        if (c.size() == candidates.size()) {
          fuse_ranges = std::move(*at_frame);
          fuse_uwb = c[chosen];
          fuse_time = frame->capture_time;
        }
      }
      absl::StatusOr<models::Gaussian2> fused;
      if (config_.fusion.ranges_at_fused) {
        std::vector<models::RangeObservation> observations;
        for (size_t i = 0; i < anchors.size(); ++i) {
          if (fuse_ranges[i].dropped) continue;
          observations.push_back(
              {anchors[i].p_RA, fuse_ranges[i].range_m, fuse_ranges[i].sigma_m});
        }
        fused = models::FuseRanges(frame->people[best_person], observations,
                                   anchors.size() == 2 ? config_.uwb.baseline_sigma_m : 0.0);
      } else {
        const models::Gaussian2 pair[] = {fuse_uwb, frame->people[best_person]};
        fused = models::Fuse(pair);
      }
      if (fused.ok()) {
        e.position = *fused;
        e.measurement_time = fuse_time;
        uwb_source.measurement_time = fuse_time;
        uwb_source.estimate = fuse_uwb;
        cam_source.used = true;
        last_frame_->fused = true;
      }
    }
    e.sources.push_back(uwb_source);
    e.sources.push_back(cam_source);
  } else {
    e.sources.push_back(uwb_source);
  }
  if (!e.position) e.position = uwb;
  // The tag is worn by the followed operator: a UWB-based estimate is theirs.
  // (Face and body evidence refine this in the identity module.)
  e.identity_confidence = 1.0;
  last_target_ = e.position;
  last_target_time_ = r.capture_time;
  out.target = std::move(e);
  return out;
}

std::vector<models::Gaussian2> Pipeline::SolveCandidates(
    const std::vector<models::CorrectedRange>& ranges, bool count_errors) {
  const auto& anchors = config_.uwb.anchors;
  std::vector<models::Gaussian2> candidates;
  const bool any_dropped =
      std::any_of(ranges.begin(), ranges.end(), [](const auto& c) { return c.dropped; });
  if (!any_dropped && anchors.size() == 2) {
    auto fix = models::SolveTwoAnchors(config_.uwb, ranges[0].range_m, ranges[1].range_m,
                                       ranges[0].sigma_m, ranges[1].sigma_m);
    if (fix.ok()) {
      candidates = {fix->front, fix->back};
    } else if (count_errors) {
      ++uwb_counters_.errors;
    }
  } else if (anchors.size() >= 3) {
    std::optional<Eigen::Vector2d> seed;
    if (last_target_) seed = last_target_->mean;
    auto fix = models::SolveMultiAnchor(anchors, ranges, seed);
    if (fix.ok()) {
      candidates = {*fix};
    } else if (count_errors) {
      ++uwb_counters_.errors;
    }
  }
  return candidates;
}

std::optional<std::vector<models::CorrectedRange>> Pipeline::InterpolatedRanges(
    const std::optional<UwbCycle>& previous, absl::Time at, absl::Time now,
    const std::vector<models::CorrectedRange>& ranges) const {
  if (!config_.fusion.interpolate_ranges || !previous || !(previous->time <= at && at < now) ||
      now - previous->time > 2 * config_.fusion.max_pairing_gap ||
      previous->ranges.size() != ranges.size()) {
    return std::nullopt;
  }
  const double a = absl::ToDoubleSeconds(at - previous->time) /
                   absl::ToDoubleSeconds(now - previous->time);
  std::vector<models::CorrectedRange> out = ranges;
  for (size_t i = 0; i < ranges.size(); ++i) {
    const models::CorrectedRange& before = previous->ranges[i];
    if (before.dropped || ranges[i].dropped) return std::nullopt;
    out[i].range_m = (1.0 - a) * before.range_m + a * ranges[i].range_m;
    // Not the (1-a)^2 s0^2 + a^2 s1^2 of independent errors: on real boards
    // successive ranges share most of their error (multipath changes slowly
    // with the geometry), so the interpolation is credited with no gain.
    out[i].sigma_m = std::max(before.sigma_m, ranges[i].sigma_m);
    out[i].obstructed = before.obstructed || ranges[i].obstructed;
  }
  return out;
}

PipelineOutput Pipeline::ProcessCamera(const PersonDetections& d) {
  PipelineOutput out;
  ++camera_counters_.measurements;
  camera_counters_.last_capture_time = d.capture_time;

  CameraFrame frame;
  frame.capture_time = d.capture_time;
  for (const PersonDetection& person : d.people) {
    auto fix = PersonFromDetection(config_.camera, person);
    if (!fix.ok()) {
      ++camera_counters_.rejected;
      continue;
    }
    frame.people.push_back(fix->ground_R);
    // Without an embedding or templates, identity cannot rule anyone out.
    bool may_be_operator = true;
    if (!body_templates_.empty() && !person.body_embedding.empty()) {
      double best = -1.0;
      for (const auto& t : body_templates_) {
        best = std::max(best, models::CosineSimilarity(person.body_embedding, t));
      }
      may_be_operator = best >= kBodyMatch;
    }
    frame.may_be_operator.push_back(may_be_operator);
  }
  frame.track_ids = UpdateTracks(d.capture_time, frame.people, &out.track_changes);
  last_frame_ = std::move(frame);

  if (target_.empty()) return out;
  const bool uwb_stale =
      !last_uwb_fix_time_ || d.capture_time - *last_uwb_fix_time_ > kUwbStale;
  if (!uwb_stale) return out;  // UWB cycles publish; this frame pairs with them

  // UWB is missing: follow the person nearest the last estimate, if any.
  if (last_target_ && last_target_time_ && d.capture_time - *last_target_time_ <= kLostAfter) {
    const double dt = absl::ToDoubleSeconds(d.capture_time - *last_target_time_);
    const double gate = models::ChiSquare2Quantile(config_.fusion.gate_probability);
    int best = -1;
    double best_d2 = gate;
    for (size_t p = 0; p < last_frame_->people.size(); ++p) {
      if (!last_frame_->may_be_operator[p]) continue;
      auto d2 = models::MahalanobisSquared(Widened(*last_target_, dt), last_frame_->people[p]);
      if (d2.ok() && *d2 <= best_d2) {
        best_d2 = *d2;
        best = static_cast<int>(p);
      }
    }
    if (best >= 0) {
      TargetEstimate e = NewEstimate(d.capture_time, TargetState::kCameraOnly);
      e.position = last_frame_->people[best];
      SourceFix cam;
      cam.sensor = SourceFix::Sensor::kCamera;
      cam.measurement_time = d.capture_time;
      cam.estimate = *e.position;
      cam.used = true;
      e.sources.push_back(cam);
      // Camera alone: as sure as the association with the last estimate
      // (the chi-square(2) tail probability of its Mahalanobis distance).
      e.identity_confidence = std::exp(-0.5 * best_d2);
      last_target_ = e.position;
      last_target_time_ = d.capture_time;
      out.target = std::move(e);
      return out;
    }
  }
  if (!last_target_time_ || d.capture_time - *last_target_time_ > kLostAfter) {
    out.target = NewEstimate(d.capture_time, TargetState::kLost);
  }
  return out;
}

std::vector<uint64_t> Pipeline::UpdateTracks(absl::Time t,
                                             const std::vector<models::Gaussian2>& fixes,
                                             std::vector<TrackEstimate>* changes) {
  std::vector<uint64_t> assigned(fixes.size(), 0);
  const double gate = models::ChiSquare2Quantile(config_.fusion.gate_probability);
  // Greedy nearest neighbour over all (track, fix) pairs, best pair first.
  struct Pair {
    double d2;
    uint64_t track;
    size_t fix;
  };
  std::vector<Pair> pairs;
  for (const auto& [id, track] : tracks_) {
    const double dt = absl::ToDoubleSeconds(t - track.last_seen);
    for (size_t f = 0; f < fixes.size(); ++f) {
      auto d2 = models::MahalanobisSquared(Widened(track.estimate.position, dt), fixes[f]);
      if (d2.ok() && *d2 <= gate) pairs.push_back({*d2, id, f});
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const Pair& a, const Pair& b) {
    return a.d2 != b.d2 ? a.d2 < b.d2 : (a.track != b.track ? a.track < b.track : a.fix < b.fix);
  });
  std::map<uint64_t, bool> track_used;
  for (const Pair& p : pairs) {
    if (assigned[p.fix] != 0 || track_used[p.track]) continue;
    assigned[p.fix] = p.track;
    track_used[p.track] = true;
    Track& track = tracks_[p.track];
    const double dt = absl::ToDoubleSeconds(t - track.last_seen);
    if (dt > 0) {
      const Eigen::Vector2d v = (fixes[p.fix].mean - track.estimate.position.mean) / dt;
      track.estimate.velocity = 0.7 * track.estimate.velocity + 0.3 * v;  // light smoothing
    }
    track.estimate.position = fixes[p.fix];
    track.estimate.measurement_time = t;
    track.last_seen = t;
    ++track.hits;
    track.estimate.status = track.hits >= kConfirmHits ? TrackEstimate::Status::kConfirmed
                                                       : TrackEstimate::Status::kTentative;
    changes->push_back(track.estimate);
  }
  for (size_t f = 0; f < fixes.size(); ++f) {
    if (assigned[f] != 0) continue;
    Track track;
    track.estimate.id = next_track_id_++;
    track.estimate.position = fixes[f];
    track.estimate.measurement_time = t;
    track.last_seen = t;
    track.hits = 1;
    assigned[f] = track.estimate.id;
    changes->push_back(track.estimate);
    tracks_.emplace(track.estimate.id, std::move(track));
  }
  // Unseen tracks coast, then are deleted.
  for (auto it = tracks_.begin(); it != tracks_.end();) {
    Track& track = it->second;
    const absl::Duration unseen = t - track.last_seen;
    if (unseen > kDeleteAfter) {
      track.estimate.status = TrackEstimate::Status::kDeleted;
      changes->push_back(track.estimate);
      if (uwb_track_ == it->first) uwb_track_ = 0;
      it = tracks_.erase(it);
      continue;
    }
    if (unseen > kCoastAfter && track.estimate.status != TrackEstimate::Status::kCoasting) {
      track.estimate.status = TrackEstimate::Status::kCoasting;
      changes->push_back(track.estimate);
    }
    ++it;
  }
  return assigned;
}

void Pipeline::MarkUwbTrack(uint64_t track_id, std::vector<TrackEstimate>* changes) {
  if (track_id == uwb_track_) return;
  auto set = [&](uint64_t id, bool has_uwb) {
    auto it = tracks_.find(id);
    if (it == tracks_.end()) return;
    it->second.estimate.has_uwb = has_uwb;
    it->second.estimate.operator_name = has_uwb ? target_ : "";
    it->second.estimate.identity_confidence = has_uwb ? 1.0 : 0.0;
    changes->push_back(it->second.estimate);
  };
  if (uwb_track_ != 0) set(uwb_track_, false);
  uwb_track_ = track_id;
  set(uwb_track_, true);
}

}  // namespace tether
