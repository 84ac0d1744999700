#include "server/protoconv/protoconv.h"

#include <cmath>

#include "absl/strings/str_cat.h"

namespace tether::protoconv {

google::protobuf::Timestamp ToProto(absl::Time t) {
  google::protobuf::Timestamp ts;
  const int64_t ns = absl::ToUnixNanos(t);
  int64_t seconds = ns / 1000000000;
  int64_t nanos = ns % 1000000000;
  if (nanos < 0) {
    nanos += 1000000000;
    --seconds;
  }
  ts.set_seconds(seconds);
  ts.set_nanos(static_cast<int32_t>(nanos));
  return ts;
}

absl::Time FromProto(const google::protobuf::Timestamp& t) {
  return absl::FromUnixSeconds(t.seconds()) + absl::Nanoseconds(t.nanos());
}

void ToProto(const models::Gaussian2& g, v1::Point2* mean, v1::Covariance2* cov) {
  mean->set_x(g.mean.x());
  mean->set_y(g.mean.y());
  cov->set_xx(g.cov(0, 0));
  cov->set_xy(0.5 * (g.cov(0, 1) + g.cov(1, 0)));
  cov->set_yy(g.cov(1, 1));
}

models::Gaussian2 FromProto(const v1::Point2& mean, const v1::Covariance2& cov) {
  models::Gaussian2 g;
  g.mean = {mean.x(), mean.y()};
  g.cov << cov.xx(), cov.xy(), cov.xy(), cov.yy();
  return g;
}

v1::TargetState ToProto(TargetState s) {
  switch (s) {
    case TargetState::kTracking: return v1::TARGET_STATE_TRACKING;
    case TargetState::kUwbOnly: return v1::TARGET_STATE_UWB_ONLY;
    case TargetState::kCameraOnly: return v1::TARGET_STATE_CAMERA_ONLY;
    case TargetState::kCoasting: return v1::TARGET_STATE_COASTING;
    case TargetState::kReacquiring: return v1::TARGET_STATE_REACQUIRING;
    case TargetState::kLost: return v1::TARGET_STATE_LOST;
    case TargetState::kNoTarget: return v1::TARGET_STATE_NO_TARGET;
    case TargetState::kSearching: return v1::TARGET_STATE_SEARCHING;
  }
  return v1::TARGET_STATE_UNSPECIFIED;
}

void ToProto(const TargetEstimate& e, bool include_sources, v1::TargetPose* out) {
  out->set_sequence(e.sequence);
  *out->mutable_measurement_time() = ToProto(e.measurement_time);
  out->set_frame("robot");
  if (e.position) ToProto(*e.position, out->mutable_position_m(), out->mutable_position_covariance_m2());
  if (e.velocity) {
    out->set_has_velocity(true);
    ToProto(*e.velocity, out->mutable_velocity_mps(), out->mutable_velocity_covariance_m2ps2());
  }
  out->set_state(ToProto(e.state));
  out->set_operator_(e.operator_name);
  out->set_identity_confidence(e.identity_confidence);
  out->set_state_reason(e.state_reason);
  out->set_state_changed(e.state_changed);
  if (e.odom_position) {
    ToProto(*e.odom_position, out->mutable_odom_position_m(),
            out->mutable_odom_position_covariance_m2());
  }
  if (e.odom_velocity) {
    out->mutable_odom_velocity_mps()->set_x(e.odom_velocity->x());
    out->mutable_odom_velocity_mps()->set_y(e.odom_velocity->y());
  }
  if (e.track_id != 0) out->set_track(TrackName(e.track_id));
  if (!include_sources) return;
  for (const SourceFix& s : e.sources) {
    v1::SourceEstimate* p = out->add_sources();
    p->set_sensor(s.sensor == SourceFix::Sensor::kUwb ? v1::SourceEstimate::SENSOR_UWB
                                                      : v1::SourceEstimate::SENSOR_CAMERA);
    *p->mutable_measurement_time() = ToProto(s.measurement_time);
    ToProto(s.estimate, p->mutable_position_m(), p->mutable_position_covariance_m2());
    p->set_obstructed(s.obstructed);
    p->set_used(s.used);
    if (s.mahalanobis_squared) p->set_mahalanobis_squared(*s.mahalanobis_squared);
  }
}

std::string TrackName(uint64_t id) { return absl::StrCat("tracks/", id); }

void ToProto(const TrackEstimate& t, v1::Track* out) {
  out->set_id(TrackName(t.id));
  switch (t.status) {
    case TrackEstimate::Status::kTentative: out->set_status(v1::Track::STATUS_TENTATIVE); break;
    case TrackEstimate::Status::kConfirmed: out->set_status(v1::Track::STATUS_CONFIRMED); break;
    case TrackEstimate::Status::kCoasting: out->set_status(v1::Track::STATUS_COASTING); break;
    case TrackEstimate::Status::kDeleted: out->set_status(v1::Track::STATUS_DELETED); break;
  }
  *out->mutable_measurement_time() = ToProto(t.measurement_time);
  out->set_frame("robot");
  ToProto(t.position, out->mutable_position_m(), out->mutable_position_covariance_m2());
  out->mutable_velocity_mps()->set_x(t.velocity.x());
  out->mutable_velocity_mps()->set_y(t.velocity.y());
  out->set_operator_(t.operator_name);
  out->set_identity_confidence(t.identity_confidence);
  out->set_has_uwb(t.has_uwb);
}

namespace {

template <typename Opt>
void SetIf(const Opt& value, void (v1::UwbRangeRecord::*setter)(double), v1::UwbRangeRecord* r) {
  if (value) (r->*setter)(*value);
}

void ToRecord(const UwbRanging& m, v1::LogRecord* r) {
  auto* u = r->mutable_uwb();
  u->set_sensor_id(m.sensor_id);
  u->set_sequence(m.sequence);
  for (const models::UwbRange& range : m.ranges) {
    auto* p = u->add_ranges();
    p->set_range_m(range.range_m);
    SetIf(range.diagnostics.first_path_power_dbm, &v1::UwbRangeRecord::set_first_path_power_dbm, p);
    SetIf(range.diagnostics.rx_power_dbm, &v1::UwbRangeRecord::set_rx_power_dbm, p);
    SetIf(range.diagnostics.cir_rise_time_ns, &v1::UwbRangeRecord::set_cir_rise_time_ns, p);
    SetIf(range.diagnostics.cir_kurtosis, &v1::UwbRangeRecord::set_cir_kurtosis, p);
  }
}

void ToRecord(const PersonDetections& m, v1::LogRecord* r) {
  auto* d = r->mutable_detections();
  d->set_sensor_id(m.sensor_id);
  d->set_frame(m.frame);
  for (const PersonDetection& person : m.people) {
    auto* p = d->add_people();
    for (const Keypoint& k : person.keypoints) {
      auto* kp = p->add_keypoints();
      kp->set_part(k.part);
      kp->set_score(k.score);
      kp->set_col_px(k.measurement.pixel.x());
      kp->set_row_px(k.measurement.pixel.y());
      kp->set_depth_m(k.measurement.depth_m);
      kp->mutable_pixel_covariance_px2()->set_xx(k.measurement.pixel_cov(0, 0));
      kp->mutable_pixel_covariance_px2()->set_xy(k.measurement.pixel_cov(0, 1));
      kp->mutable_pixel_covariance_px2()->set_yy(k.measurement.pixel_cov(1, 1));
    }
    p->set_left_px(person.box_px[0]);
    p->set_top_px(person.box_px[1]);
    p->set_width_px(person.box_px[2]);
    p->set_height_px(person.box_px[3]);
    p->set_score(person.score);
    p->mutable_face_embedding()->Add(person.face_embedding.begin(), person.face_embedding.end());
    p->mutable_body_embedding()->Add(person.body_embedding.begin(), person.body_embedding.end());
    p->set_face_height_px(person.face_height_px);
    p->set_face_sharpness(person.face_sharpness);
  }
}

void ToRecord(const Odometry& m, v1::LogRecord* r) {
  auto* o = r->mutable_odometry();
  o->mutable_position_m()->set_x(m.p_OR.x());
  o->mutable_position_m()->set_y(m.p_OR.y());
  o->set_yaw_rad(m.yaw_rad);
  o->mutable_velocity_mps()->set_x(m.v_R.x());
  o->mutable_velocity_mps()->set_y(m.v_R.y());
  o->set_yaw_rate_radps(m.yaw_rate_radps);
}

}  // namespace

v1::LogRecord ToRecord(const Measurement& m, absl::Time arrival_time) {
  v1::LogRecord r;
  *r.mutable_time() = ToProto(CaptureTime(m));
  *r.mutable_arrival_time() = ToProto(arrival_time);
  std::visit([&r](const auto& x) { ToRecord(x, &r); }, m);
  return r;
}

v1::LogRecord ToRecord(const GroundTruth& g) {
  v1::LogRecord r;
  *r.mutable_time() = ToProto(g.time);
  auto* t = r.mutable_ground_truth();
  for (const GroundTruth::Person& p : g.people) {
    auto* q = t->add_people();
    q->set_id(p.id);
    q->set_is_operator(p.is_operator);
    q->mutable_position_m()->set_x(p.p_R.x());
    q->mutable_position_m()->set_y(p.p_R.y());
    q->mutable_velocity_mps()->set_x(p.v_R.x());
    q->mutable_velocity_mps()->set_y(p.v_R.y());
    q->set_yaw_rad(p.yaw_rad);
  }
  t->mutable_robot_position_m()->set_x(g.p_OR.x());
  t->mutable_robot_position_m()->set_y(g.p_OR.y());
  t->set_robot_yaw_rad(g.robot_yaw_rad);
  return r;
}

absl::StatusOr<Measurement> FromRecord(const v1::LogRecord& r) {
  const absl::Time t = FromProto(r.time());
  switch (r.record_case()) {
    case v1::LogRecord::kUwb: {
      UwbRanging m;
      m.capture_time = t;
      m.sensor_id = r.uwb().sensor_id();
      m.sequence = r.uwb().sequence();
      for (const auto& p : r.uwb().ranges()) {
        models::UwbRange range;
        range.range_m = p.range_m();
        if (p.has_first_path_power_dbm()) range.diagnostics.first_path_power_dbm = p.first_path_power_dbm();
        if (p.has_rx_power_dbm()) range.diagnostics.rx_power_dbm = p.rx_power_dbm();
        if (p.has_cir_rise_time_ns()) range.diagnostics.cir_rise_time_ns = p.cir_rise_time_ns();
        if (p.has_cir_kurtosis()) range.diagnostics.cir_kurtosis = p.cir_kurtosis();
        m.ranges.push_back(range);
      }
      return m;
    }
    case v1::LogRecord::kDetections: {
      PersonDetections m;
      m.capture_time = t;
      m.sensor_id = r.detections().sensor_id();
      m.frame = r.detections().frame();
      for (const auto& p : r.detections().people()) {
        PersonDetection person;
        for (const auto& kp : p.keypoints()) {
          Keypoint k;
          k.part = kp.part();
          k.score = kp.score();
          k.measurement.pixel = {kp.col_px(), kp.row_px()};
          k.measurement.depth_m = kp.depth_m();
          const auto& c = kp.pixel_covariance_px2();
          k.measurement.pixel_cov << c.xx(), c.xy(), c.xy(), c.yy();
          person.keypoints.push_back(k);
        }
        person.box_px = {p.left_px(), p.top_px(), p.width_px(), p.height_px()};
        person.score = p.score();
        person.face_embedding.assign(p.face_embedding().begin(), p.face_embedding().end());
        person.body_embedding.assign(p.body_embedding().begin(), p.body_embedding().end());
        person.face_height_px = p.face_height_px();
        // Recordings from before the field read 0: unknown, not blurred.
        person.face_sharpness = p.face_sharpness() == 0.0 ? -1.0 : p.face_sharpness();
        m.people.push_back(std::move(person));
      }
      return m;
    }
    case v1::LogRecord::kOdometry: {
      Odometry m;
      m.capture_time = t;
      const auto& o = r.odometry();
      m.p_OR = {o.position_m().x(), o.position_m().y()};
      m.yaw_rad = o.yaw_rad();
      m.v_R = {o.velocity_mps().x(), o.velocity_mps().y()};
      m.yaw_rate_radps = o.yaw_rate_radps();
      return m;
    }
    default:
      return absl::InvalidArgumentError(
          absl::StrCat("record: not an input measurement (case ", r.record_case(), ")"));
  }
}

}  // namespace tether::protoconv
