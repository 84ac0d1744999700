#include "server/sim/simulator.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/string_view.h"
#include "server/common/status_macros.h"

namespace tether::sim {

models::RangeOffsetModel BuiltInRangeOffset(size_t anchor) {
  models::RangeOffsetModel model;
  model.polynomial = anchor == 0   ? std::vector<double>{0.02, 0.004}
                     : anchor == 1 ? std::vector<double>{-0.01, 0.006}
                                   : std::vector<double>{0.0, 0.005};
  return model;
}

void CalibrateForSimulator(config::TetherConfig* config) {
  for (size_t i = 0; i < config->uwb.anchors.size(); ++i) {
    if (config->uwb.anchors[i].offset.empty()) config->uwb.anchors[i].offset = BuiltInRangeOffset(i);
  }
}

namespace {

constexpr double kFaceHeightM = 0.22;
constexpr double kSimulatedFaceSharpness = 150.0;

// Stream labels for DeriveSeed (the scene uses others, scenarios.cc).
constexpr uint64_t kUwbNoiseStream = 0x5E450001;
constexpr uint64_t kCameraNoiseStream = 0x5E450002;
constexpr uint64_t kIdentityStream = 0x5E450003;

// Which side of the body a keypoint is seen from (self-occlusion).
enum class Facing { kAny, kFront, kRight, kLeft };

// One keypoint of the skeleton in the person's body frame: forward, left, and
// height above the floor [m].
struct SkeletonPart {
  double forward;
  double left;
  double height;
  Facing facing;
};

// COCO-18 order (measurements.h).
constexpr std::array<SkeletonPart, kNumKeypoints> kSkeleton = {{
    {0.10, 0.0, 1.60, Facing::kFront},     // 0 nose
    {0.0, 0.0, 1.45, Facing::kAny},        // 1 neck
    {0.0, -0.20, 1.40, Facing::kAny},      // 2 r-shoulder
    {0.0, -0.23, 1.12, Facing::kAny},      // 3 r-elbow
    {0.05, -0.24, 0.85, Facing::kAny},     // 4 r-wrist
    {0.0, 0.20, 1.40, Facing::kAny},       // 5 l-shoulder
    {0.0, 0.23, 1.12, Facing::kAny},       // 6 l-elbow
    {0.05, 0.24, 0.85, Facing::kAny},      // 7 l-wrist
    {0.0, -0.10, 0.90, Facing::kAny},      // 8 r-hip
    {0.02, -0.10, 0.50, Facing::kAny},     // 9 r-knee
    {0.0, -0.10, 0.05, Facing::kAny},      // 10 r-ankle
    {0.0, 0.10, 0.90, Facing::kAny},       // 11 l-hip
    {0.02, 0.10, 0.50, Facing::kAny},      // 12 l-knee
    {0.0, 0.10, 0.05, Facing::kAny},       // 13 l-ankle
    {0.08, -0.035, 1.65, Facing::kFront},  // 14 r-eye
    {0.08, 0.035, 1.65, Facing::kFront},   // 15 l-eye
    {0.0, -0.075, 1.62, Facing::kRight},   // 16 r-ear
    {0.0, 0.075, 1.62, Facing::kLeft},     // 17 l-ear
}};
constexpr int kNose = 0;

// Distance from c to the segment [a, b].
double DistanceToSegment(const Eigen::Vector2d& c, const Eigen::Vector2d& a,
                         const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  const double u = len2 > 0.0 ? std::clamp((c - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
  return (a + u * ab - c).norm();
}

// Whether the union of `intervals` covers [lo, hi].
bool Covers(std::vector<std::pair<double, double>> intervals, double lo, double hi) {
  std::sort(intervals.begin(), intervals.end());
  double reach = lo;
  for (const auto& [a, b] : intervals) {
    if (a > reach) break;
    reach = std::max(reach, b);
    if (reach >= hi) return true;
  }
  return reach >= hi;
}

std::vector<float> RandomUnitVector(Rng* rng) {
  std::vector<double> v(kEmbeddingDim);
  double norm2 = 0.0;
  for (double& x : v) {
    x = rng->Gaussian();
    norm2 += x * x;
  }
  const double inv = 1.0 / std::sqrt(norm2);
  std::vector<float> out(kEmbeddingDim);
  for (int i = 0; i < kEmbeddingDim; ++i) out[i] = static_cast<float>(v[i] * inv);
  return out;
}

absl::Status Invalid(absl::string_view field, absl::string_view message) {
  return absl::InvalidArgumentError(absl::StrCat(field, ": ", message));
}

bool Finite(double x) { return std::isfinite(x); }

absl::Status Validate(const config::TetherConfig& config, const SimulatorOptions& options) {
  const config::SimulatorConfig& s = config.simulator;
  if (!(s.uwb_rate_hz > 0.0 && s.uwb_rate_hz <= 1000.0)) {
    return Invalid("simulator.uwb_rate_hz", absl::StrCat("must be in (0, 1000], got ", s.uwb_rate_hz));
  }
  if (!(s.camera_rate_hz > 0.0 && s.camera_rate_hz <= 1000.0)) {
    return Invalid("simulator.camera_rate_hz",
                   absl::StrCat("must be in (0, 1000], got ", s.camera_rate_hz));
  }
  if (!(s.camera_latency_s >= 0.0 && s.camera_latency_s <= 10.0)) {
    return Invalid("simulator.camera_latency_s",
                   absl::StrCat("must be in [0, 10] s, got ", s.camera_latency_s));
  }
  if (!(s.uwb_latency_s >= 0.0 && s.uwb_latency_s <= 10.0)) {
    return Invalid("simulator.uwb_latency_s",
                   absl::StrCat("must be in [0, 10] s, got ", s.uwb_latency_s));
  }
  if (!(s.duration_s >= 0.0 && Finite(s.duration_s))) {
    return Invalid("simulator.duration_s", absl::StrCat("must be finite and >= 0, got ", s.duration_s));
  }
  if (config.uwb.anchors.empty()) return Invalid("uwb.anchors", "at least one anchor is needed");
  for (size_t i = 0; i < config.uwb.anchors.size(); ++i) {
    const models::UwbAnchor& a = config.uwb.anchors[i];
    if (!(a.sigma_m >= 0.0 && Finite(a.sigma_m))) {
      return Invalid(absl::StrCat("uwb.anchors[", i, "].sigma_m"),
                     absl::StrCat("must be finite and >= 0, got ", a.sigma_m));
    }
    if (!a.p_RA.allFinite()) return Invalid(absl::StrCat("uwb.anchors[", i, "].p_RA"), "not finite");
  }
  const models::CameraConfig& c = config.camera;
  const models::Intrinsics& k = c.intrinsics;
  if (k.width <= 0 || k.height <= 0) {
    return Invalid("camera.intrinsics", absl::StrCat("image size must be positive, got ", k.width,
                                                     "x", k.height));
  }
  if (!(k.fx > 0.0 && k.fy > 0.0 && Finite(k.fx) && Finite(k.fy))) {
    return Invalid("camera.intrinsics", absl::StrCat("focal lengths must be positive, got fx ",
                                                     k.fx, ", fy ", k.fy));
  }
  if (!(c.baseline_m > 0.0)) return Invalid("camera.baseline_m", "must be > 0");
  if (!(c.sigma_disparity_px >= 0.0 && c.sigma_col_px >= 0.0 && c.sigma_row_px >= 0.0)) {
    return Invalid("camera", "sigma_disparity_px, sigma_col_px and sigma_row_px must be >= 0");
  }
  if (!c.X_RC.matrix().allFinite()) return Invalid("camera.X_RC", "not finite");

  const SimulatorOptions& o = options;
  if (!o.true_range_offsets.empty() && o.true_range_offsets.size() != config.uwb.anchors.size()) {
    return Invalid("options.true_range_offsets",
                   absl::StrCat("needs one model per anchor (", config.uwb.anchors.size(), "), got ",
                                o.true_range_offsets.size()));
  }
  if (!(o.body_radius_m > 0.0)) return Invalid("options.body_radius_m", "must be > 0");
  if (!(o.nlos_bias_min_m >= 0.0 && o.nlos_bias_max_m >= o.nlos_bias_min_m)) {
    return Invalid("options.nlos_bias_m", "needs 0 <= min <= max");
  }
  if (!(o.nlos_noise_factor >= 0.0)) return Invalid("options.nlos_noise_factor", "must be >= 0");
  if (!(o.nlos_power_gap_max_db >= o.nlos_power_gap_min_db)) {
    return Invalid("options.nlos_power_gap_db", "needs min <= max");
  }
  for (double p : {o.miss_probability, o.depth_outlier_probability}) {
    if (!(p >= 0.0 && p <= 1.0)) return Invalid("options", "probabilities must be in [0, 1]");
  }
  if (o.min_keypoints < 1) return Invalid("options.min_keypoints", "must be >= 1");
  if (!(o.keypoint_score_min >= 0.0 && o.keypoint_score_min <= 1.0)) {
    return Invalid("options.keypoint_score_min", "must be in [0, 1]");
  }
  if (!(o.face_noise_min >= 0.0 && o.face_noise_max >= o.face_noise_min &&
        o.body_noise_min >= 0.0 && o.body_noise_max >= o.body_noise_min)) {
    return Invalid("options", "embedding noise needs 0 <= min <= max");
  }
  return absl::OkStatus();
}

}  // namespace

absl::Time CaptureTime(const SimEvent& event) {
  struct Visitor {
    absl::Time operator()(const GroundTruth& g) const { return g.time; }
    absl::Time operator()(const UwbRanging& m) const { return m.capture_time; }
    absl::Time operator()(const PersonDetections& m) const { return m.capture_time; }
    absl::Time operator()(const Odometry& m) const { return m.capture_time; }
  };
  return std::visit(Visitor{}, event.payload);
}

std::array<Eigen::Vector3d, kNumKeypoints> SkeletonKeypoints(const Eigen::Vector2d& p_R,
                                                             double yaw_rad, double floor_z_R_m) {
  const double c = std::cos(yaw_rad), s = std::sin(yaw_rad);
  std::array<Eigen::Vector3d, kNumKeypoints> out;
  for (int i = 0; i < kNumKeypoints; ++i) {
    const SkeletonPart& part = kSkeleton[i];
    out[i] = Eigen::Vector3d(p_R.x() + c * part.forward - s * part.left,
                             p_R.y() + s * part.forward + c * part.left,
                             floor_z_R_m + part.height);
  }
  return out;
}

absl::StatusOr<std::unique_ptr<Simulator>> Simulator::Create(const config::TetherConfig& config,
                                                             absl::Time start_time) {
  return Create(config, start_time, SimulatorOptions());
}

absl::StatusOr<std::unique_ptr<Simulator>> Simulator::Create(const config::TetherConfig& config,
                                                             absl::Time start_time,
                                                             const SimulatorOptions& options) {
  RETURN_IF_ERROR(Validate(config, options));
  std::unique_ptr<Simulator> sim(new Simulator());
  const config::SimulatorConfig& sc = config.simulator;
  sim->sim_config_ = sc;
  sim->uwb_ = config.uwb;
  sim->camera_ = config.camera;
  sim->options_ = options;
  sim->X_CR_ = config.camera.X_RC.inverse();
  const double half_fov =
      std::atan(0.5 * config.camera.intrinsics.width / config.camera.intrinsics.fx);
  ASSIGN_OR_RETURN(sim->scene_,
                   Scene::Create(sc.scenario, sc.seed, sc.bystanders, half_fov,
                                 sc.body_sway ? BodySway() : BodySway::None()));

  sim->start_ = start_time;
  sim->end_ = sc.duration_s > 0.0 ? start_time + absl::Seconds(sc.duration_s)
                                  : absl::InfiniteFuture();
  sim->now_ = start_time;

  Stream& truth = sim->streams_[kTruthStream];
  truth.enabled = true;
  truth.rate_hz = options.ground_truth_every_uwb_cycle ? sc.uwb_rate_hz : sc.camera_rate_hz;
  truth.latency = absl::ZeroDuration();
  Stream& odometry = sim->streams_[kOdometryStream];
  odometry.enabled = sim->scene_->robot_moves();
  odometry.rate_hz = kOdometryRateHz;
  odometry.latency = absl::ZeroDuration();
  Stream& uwb = sim->streams_[kUwbStream];
  uwb.enabled = true;
  uwb.rate_hz = sc.uwb_rate_hz;
  uwb.latency = absl::Seconds(sc.uwb_latency_s);
  Stream& camera = sim->streams_[kCameraStream];
  camera.enabled = true;
  camera.rate_hz = sc.camera_rate_hz;
  camera.latency = absl::Seconds(sc.camera_latency_s);

  const size_t n_anchors = config.uwb.anchors.size();
  for (size_t i = 0; i < n_anchors; ++i) {
    if (!options.true_range_offsets.empty()) {
      sim->true_offsets_.push_back(options.true_range_offsets[i]);
    } else if (!config.uwb.anchors[i].offset.empty()) {
      sim->true_offsets_.push_back(config.uwb.anchors[i].offset);
    } else {
      sim->true_offsets_.push_back(BuiltInRangeOffset(i));
    }
  }
  sim->channels_.assign(n_anchors, AnchorChannel());
  sim->uwb_rng_ = Rng(DeriveSeed(sc.seed, kUwbNoiseStream));
  sim->camera_rng_ = Rng(DeriveSeed(sc.seed, kCameraNoiseStream));
  for (int i = 0; i < sim->scene_->num_people(); ++i) {
    Rng face_rng(DeriveSeed(sc.seed, kIdentityStream, static_cast<uint64_t>(i), 0));
    Rng body_rng(DeriveSeed(sc.seed, kIdentityStream, static_cast<uint64_t>(i), 1));
    sim->identities_.push_back({RandomUnitVector(&face_rng), RandomUnitVector(&body_rng)});
    sim->person_index_[sim->scene_->person_id(i)] = i;
  }
  return sim;
}

absl::Time Simulator::SampleTime(const Stream& s, int64_t k) const {
  const long double ns = static_cast<long double>(k) * 1e9L / static_cast<long double>(s.rate_hz);
  return start_ + absl::Nanoseconds(static_cast<int64_t>(std::llround(ns)));
}

absl::Time Simulator::NextAvailableTime() const {
  absl::Time next = absl::InfiniteFuture();
  for (const Stream& stream : streams_) {
    if (!stream.enabled) continue;
    next = std::min(next, SampleTime(stream, stream.next) + stream.latency);
  }
  return next <= end_ ? next : absl::InfiniteFuture();
}

void Simulator::Step(absl::Time until, std::vector<SimEvent>* out) {
  const absl::Time limit = std::min(until, end_);
  if (limit == absl::InfiniteFuture()) return;  // endless run: needs a finite until
  struct Pending {
    absl::Time available;
    int stream;
    int64_t index;
    SimEvent event;
  };
  std::vector<Pending> batch;
  for (int id = 0; id < kNumStreams; ++id) {
    Stream& stream = streams_[id];
    if (!stream.enabled) continue;
    while (true) {
      const absl::Time capture = SampleTime(stream, stream.next);
      const absl::Time available = capture + stream.latency;
      if (available > limit) break;
      Pending p{available, id, stream.next, SimEvent{available, GroundTruth()}};
      switch (id) {
        case kTruthStream:
          p.event.payload = MakeTruth(capture);
          break;
        case kOdometryStream:
          p.event.payload = MakeOdometry(capture);
          break;
        case kUwbStream:
          p.event.payload = MakeUwb(capture, stream.next);
          break;
        case kCameraStream:
          p.event.payload = MakeDetections(capture, stream.next);
          break;
        default:
          break;
      }
      batch.push_back(std::move(p));
      ++stream.next;
    }
  }
  std::sort(batch.begin(), batch.end(), [](const Pending& a, const Pending& b) {
    if (a.available != b.available) return a.available < b.available;
    if (a.stream != b.stream) return a.stream < b.stream;
    return a.index < b.index;
  });
  out->reserve(out->size() + batch.size());
  for (Pending& p : batch) out->push_back(std::move(p.event));
  now_ = std::max(now_, until);
}

const std::vector<float>& Simulator::FaceIdentity(const std::string& person_id) const {
  static const auto* const kEmpty = new std::vector<float>();
  const auto it = person_index_.find(person_id);
  return it == person_index_.end() ? *kEmpty : identities_[it->second].face;
}

const std::vector<float>& Simulator::BodyIdentity(const std::string& person_id) const {
  static const auto* const kEmpty = new std::vector<float>();
  const auto it = person_index_.find(person_id);
  return it == person_index_.end() ? *kEmpty : identities_[it->second].body;
}

std::vector<std::string> Simulator::PersonIds() const {
  std::vector<std::string> ids;
  for (int i = 0; i < scene_->num_people(); ++i) ids.push_back(scene_->person_id(i));
  return ids;
}

GroundTruth Simulator::TruthAt(absl::Time t) const { return MakeTruth(t); }

double Simulator::TrueMeasuredRange(int anchor, double true_range_m) const {
  // offset is a function of the measured distance m: solve m = d + offset(m)
  // by fixed-point iteration (offset slopes are far below 1).
  const models::RangeOffsetModel& model = true_offsets_[anchor];
  double m = true_range_m;
  for (int i = 0; i < 50; ++i) {
    const double next = true_range_m + model.Offset(m);
    const bool done = std::abs(next - m) < 1e-12;
    m = next;
    if (done) break;
  }
  return m;
}

GroundTruth Simulator::MakeTruth(absl::Time t) const {
  const SceneState state = scene_->StateAt(SceneTime(t));
  GroundTruth truth;
  truth.time = t;
  for (int i = 0; i < scene_->num_people(); ++i) {
    GroundTruth::Person person;
    person.id = scene_->person_id(i);
    person.is_operator = i == 0;
    person.p_R = state.people[i].p_R;
    person.v_R = state.people[i].v_R;
    person.yaw_rad = state.people[i].yaw_rad;
    truth.people.push_back(std::move(person));
  }
  truth.p_OR = state.robot.p_OR;
  truth.robot_yaw_rad = state.robot.yaw_rad;
  return truth;
}

Odometry Simulator::MakeOdometry(absl::Time t) const {
  const RobotState robot = scene_->Robot(SceneTime(t));
  Odometry odometry;
  odometry.capture_time = t;
  odometry.p_OR = robot.p_OR;
  odometry.yaw_rad = robot.yaw_rad;
  odometry.v_R = robot.v_R;
  odometry.yaw_rate_radps = robot.yaw_rate_radps;
  return odometry;
}

UwbRanging Simulator::MakeUwb(absl::Time t, int64_t k) {
  const SceneState state = scene_->StateAt(SceneTime(t), /*with_velocity=*/false);
  const PersonState& op = state.people[0];
  const Eigen::Vector2d p_RT = op.p_R;  // tag on the operator's chest; height ignored
  const Eigen::Vector2d facing(std::cos(op.yaw_rad), std::sin(op.yaw_rad));
  const double shadow_cos = std::cos(options_.body_shadowing_angle_deg * kPi / 180.0);
  UwbRanging ranging;
  ranging.capture_time = t;
  ranging.sequence = static_cast<uint64_t>(k);
  for (size_t i = 0; i < uwb_.anchors.size(); ++i) {
    const models::UwbAnchor& anchor = uwb_.anchors[i];
    const Eigen::Vector2d to_anchor = anchor.p_RA - p_RT;
    const double d = to_anchor.norm();
    bool blocked = false;
    for (size_t j = 1; j < state.people.size() && !blocked; ++j) {
      blocked = DistanceToSegment(state.people[j].p_R, anchor.p_RA, p_RT) < options_.body_radius_m;
    }
    if (options_.body_shadowing && !blocked && d > 0.0) {
      blocked = facing.dot(to_anchor / d) < shadow_cos;
    }
    AnchorChannel& channel = channels_[i];
    if (blocked && !channel.obstructed) {
      channel.bias_m = uwb_rng_.Uniform(options_.nlos_bias_min_m, options_.nlos_bias_max_m);
    }
    channel.obstructed = blocked;
    const double sigma = anchor.sigma_m * (blocked ? options_.nlos_noise_factor : 1.0);
    double range = TrueMeasuredRange(static_cast<int>(i), d) + (blocked ? channel.bias_m : 0.0) +
                   sigma * uwb_rng_.Gaussian();
    range = std::max(range, 0.0);
    const double rx = options_.rx_power_dbm +
                      uwb_rng_.Uniform(-options_.rx_power_spread_db, options_.rx_power_spread_db);
    const double gap =
        blocked ? uwb_rng_.Uniform(options_.nlos_power_gap_min_db, options_.nlos_power_gap_max_db)
                : options_.los_power_gap_db + uwb_rng_.Uniform(-0.5, 0.5);
    models::UwbRange r;
    r.range_m = range;
    r.diagnostics.rx_power_dbm = rx;
    r.diagnostics.first_path_power_dbm = rx - gap;
    ranging.ranges.push_back(r);
  }
  return ranging;
}

std::vector<float> Simulator::NoisyEmbedding(const std::vector<float>& identity, double noise_min,
                                             double noise_max) {
  const double sigma = camera_rng_.Uniform(noise_min, noise_max) / std::sqrt(double{kEmbeddingDim});
  std::vector<double> v(identity.size());
  double norm2 = 0.0;
  for (size_t i = 0; i < identity.size(); ++i) {
    v[i] = identity[i] + sigma * camera_rng_.Gaussian();
    norm2 += v[i] * v[i];
  }
  const double inv = norm2 > 0.0 ? 1.0 / std::sqrt(norm2) : 0.0;
  std::vector<float> out(identity.size());
  for (size_t i = 0; i < identity.size(); ++i) out[i] = static_cast<float>(v[i] * inv);
  return out;
}

PersonDetections Simulator::MakeDetections(absl::Time t, int64_t k) {
  const SceneState state = scene_->StateAt(SceneTime(t), /*with_velocity=*/false);
  PersonDetections frame;
  frame.capture_time = t;
  frame.frame = static_cast<uint64_t>(k);
  const models::Intrinsics& intr = camera_.intrinsics;
  const Eigen::Vector3d p_RC = camera_.X_RC.translation();
  const Eigen::Vector2d c = p_RC.head<2>();
  const int n = static_cast<int>(state.people.size());
  const double r_body = options_.body_radius_m;

  // Each body's bearing, distance and angular half-width seen from the camera.
  std::vector<double> bearing(n), distance(n), half_width(n);
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d d = state.people[i].p_R - c;
    distance[i] = d.norm();
    bearing[i] = std::atan2(d.y(), d.x());
    half_width[i] = distance[i] > r_body ? std::asin(r_body / distance[i]) : kPi / 2;
  }
  const Eigen::Matrix2d pixel_cov =
      Eigen::Vector2d(camera_.sigma_col_px * camera_.sigma_col_px,
                      camera_.sigma_row_px * camera_.sigma_row_px)
          .asDiagonal();
  const double face_cos = std::cos(options_.face_max_angle_deg * kPi / 180.0);

  for (int i = 0; i < n; ++i) {
    const PersonState& person = state.people[i];
    if (!models::InFieldOfView(camera_, Eigen::Vector3d(person.p_R.x(), person.p_R.y(), p_RC.z()))) {
      continue;
    }
    // Fully hidden behind nearer people?
    std::vector<std::pair<double, double>> nearer;
    std::vector<int> occluders;
    for (int j = 0; j < n; ++j) {
      if (j == i || distance[j] >= distance[i]) continue;
      occluders.push_back(j);
      const double rel = WrapAngle(bearing[j] - bearing[i]);
      nearer.push_back({rel - half_width[j], rel + half_width[j]});
    }
    if (Covers(nearer, -half_width[i], half_width[i])) continue;
    if (camera_rng_.Bernoulli(options_.miss_probability)) continue;

    // Direction to the camera in the person's body frame (x forward, y left).
    const Eigen::Vector2d to_cam_R = (c - person.p_R).normalized();
    const double cy = std::cos(person.yaw_rad), sy = std::sin(person.yaw_rad);
    const Eigen::Vector2d to_cam(cy * to_cam_R.x() + sy * to_cam_R.y(),
                                 -sy * to_cam_R.x() + cy * to_cam_R.y());
    const auto points = SkeletonKeypoints(person.p_R, person.yaw_rad, options_.floor_z_R_m);
    // Keypoint noise: a share common to the whole person in this frame (the
    // same disparity bias over the body, a shift of the whole skeleton) and an
    // independent share, as camera.keypoint_*_correlation says.
    const double rho_px = camera_.keypoint_pixel_correlation;
    const double rho_z = camera_.keypoint_depth_correlation;
    const Eigen::Vector2d common_px(camera_rng_.Gaussian(), camera_rng_.Gaussian());
    const double common_z = camera_rng_.Gaussian();
    PersonDetection detection;
    bool nose_seen = false;
    double score_sum = 0.0;
    for (int part = 0; part < kNumKeypoints; ++part) {
      switch (kSkeleton[part].facing) {
        case Facing::kFront:
          if (to_cam.x() <= 0.0) continue;
          break;
        case Facing::kRight:
          if (to_cam.y() > 0.3) continue;
          break;
        case Facing::kLeft:
          if (to_cam.y() < -0.3) continue;
          break;
        case Facing::kAny:
          break;
      }
      const Eigen::Vector3d& p_R = points[part];
      const double b = std::atan2(p_R.y() - c.y(), p_R.x() - c.x());
      bool hidden = false;
      for (int j : occluders) {
        if (std::abs(WrapAngle(b - bearing[j])) < half_width[j]) hidden = true;
      }
      if (hidden) continue;
      const Eigen::Vector3d p_C = X_CR_ * p_R;
      if (p_C.z() <= 0.0) continue;
      const absl::StatusOr<Eigen::Vector2d> pixel = models::ProjectToPixel(intr, p_C);
      if (!pixel.ok()) continue;
      const Eigen::Vector2d unit_px =
          std::sqrt(rho_px) * common_px +
          std::sqrt(1.0 - rho_px) * Eigen::Vector2d(camera_rng_.Gaussian(), camera_rng_.Gaussian());
      const Eigen::Vector2d noisy =
          *pixel + Eigen::Vector2d(camera_.sigma_col_px, camera_.sigma_row_px).cwiseProduct(unit_px);
      const double z = p_C.z();
      double depth = z + models::DepthSigma(camera_, z) *
                             (std::sqrt(rho_z) * common_z +
                              std::sqrt(1.0 - rho_z) * camera_rng_.Gaussian());
      if (camera_rng_.Bernoulli(options_.depth_outlier_probability)) {
        depth = camera_rng_.Bernoulli(0.5) ? 0.0 : z + camera_rng_.Uniform(0.5, 4.0);
      }
      const double score = camera_rng_.Uniform(options_.keypoint_score_min, 1.0);
      if (!(noisy.x() >= 0.0 && noisy.x() < intr.width && noisy.y() >= 0.0 &&
            noisy.y() < intr.height)) {
        continue;
      }
      Keypoint keypoint;
      keypoint.part = part;
      keypoint.score = score;
      keypoint.measurement.pixel = noisy;
      keypoint.measurement.depth_m = std::max(depth, 0.0);
      keypoint.measurement.pixel_cov = pixel_cov;
      detection.keypoints.push_back(keypoint);
      score_sum += score;
      nose_seen = nose_seen || part == kNose;
    }
    if (static_cast<int>(detection.keypoints.size()) < options_.min_keypoints) continue;

    Eigen::Vector2d lo = detection.keypoints[0].measurement.pixel, hi = lo;
    for (const Keypoint& kp : detection.keypoints) {
      lo = lo.cwiseMin(kp.measurement.pixel);
      hi = hi.cwiseMax(kp.measurement.pixel);
    }
    const Eigen::Vector2d pad = (0.1 * (hi - lo)).cwiseMax(Eigen::Vector2d(4.0, 4.0));
    lo = (lo - pad).cwiseMax(Eigen::Vector2d::Zero());
    hi = (hi + pad).cwiseMin(Eigen::Vector2d(intr.width, intr.height));
    detection.box_px = Eigen::Vector4d(lo.x(), lo.y(), hi.x() - lo.x(), hi.y() - lo.y());
    detection.score = score_sum / static_cast<double>(detection.keypoints.size());
    const Identity& identity = identities_[i];
    if (nose_seen && to_cam.x() >= face_cos) {
      detection.face_embedding =
          NoisyEmbedding(identity.face, options_.face_noise_min, options_.face_noise_max);
      // A face is about 0.22 m from chin to crown; the simulator renders no
      // pixels, so its faces are sharp (a nominal sharpness well above the
      // enrollment check's 20).
      detection.face_height_px = intr.fy * kFaceHeightM / std::max(distance[i], 0.1);
      detection.face_sharpness = kSimulatedFaceSharpness;
    }
    detection.body_embedding =
        NoisyEmbedding(identity.body, options_.body_noise_min, options_.body_noise_max);
    frame.people.push_back(std::move(detection));
  }
  // Detector order, not identity order: left to right in the image.
  std::stable_sort(frame.people.begin(), frame.people.end(),
                   [](const PersonDetection& a, const PersonDetection& b) {
                     return a.box_px.x() < b.box_px.x();
                   });
  return frame;
}

}  // namespace tether::sim
