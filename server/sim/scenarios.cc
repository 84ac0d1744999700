#include "server/sim/scenarios.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "Eigen/Geometry"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "server/sim/random.h"

namespace tether::sim {
namespace {

// Stream labels for DeriveSeed (the sensor streams use others, simulator.cc).
constexpr uint64_t kBystanderStream = 0x5C3E0001;
constexpr uint64_t kSlotStream = 0x5C3E0002;
constexpr uint64_t kSwayStream = 0x5C3E0003;
// Postural sway: three sinusoids per axis (0.1-0.7 Hz, the band of quiet
// standing), equal amplitudes.
constexpr std::array<double, 3> kStandingSwayHz = {0.13, 0.31, 0.57};
constexpr std::array<double, 3> kStandingSwayHzY = {0.17, 0.37, 0.61};

// A walker starting or stopping reaches (leaves) walking speed within two or
// three steps, about a second at 1 m/s: the operators' paths speed up and
// slow down at this acceleration where they stand [m/s^2].
constexpr double kGaitAccelMps2 = 1.0;

// Half-width of the central difference used for velocities [s].
constexpr double kVelocityStep_s = 0.005;

double Heading(const Eigen::Vector2d& d, double fallback) {
  return d.squaredNorm() > 1e-18 ? std::atan2(d.y(), d.x()) : fallback;
}

Eigen::Vector2d Lerp(const Eigen::Vector2d& a, const Eigen::Vector2d& b, double u) {
  return a + (b - a) * std::clamp(u, 0.0, 1.0);
}

Eigen::Matrix2d Rotation(double yaw) { return Eigen::Rotation2Dd(yaw).toRotationMatrix(); }

// Robot-frame pose -> world-frame pose.
Pose2 ToWorld(const RobotState& robot, const Pose2& in_r) {
  return {robot.p_OR + Rotation(robot.yaw_rad) * in_r.p, WrapAngle(robot.yaw_rad + in_r.yaw_rad)};
}

// The operator of "moving_robot": walks ahead of the robot along its track,
// with a slowly varying lead and a lateral sway.
class TrackLeader final : public Trajectory {
 public:
  TrackLeader(RobotMotion robot, double lead_m, double lead_swing_m, double lead_period_s,
              double sway_m, double sway_period_s)
      : robot_(robot),
        lead_m_(lead_m),
        lead_swing_m_(lead_swing_m),
        lead_period_s_(lead_period_s),
        sway_m_(sway_m),
        sway_period_s_(sway_period_s) {}

  Pose2 At(double t_s) const override {
    const double s = robot_.ArcLength(t_s) + lead_m_ +
                     lead_swing_m_ * std::sin(2.0 * kPi * t_s / lead_period_s_);
    const Pose2 on_track = robot_.track().At(s);
    const Eigen::Vector2d normal(-std::sin(on_track.yaw_rad), std::cos(on_track.yaw_rad));
    const double sway = sway_m_ * std::sin(2.0 * kPi * t_s / sway_period_s_);
    return {on_track.p + sway * normal, on_track.yaw_rad};
  }

 private:
  RobotMotion robot_;
  double lead_m_, lead_swing_m_, lead_period_s_, sway_m_, sway_period_s_;
};

// ---- Scenario definitions (docs/simulator.md lists them with figures) ------

const char* const kDefault = "default";
const char* const kStraightWalk = "straight_walk";
const char* const kCrossing = "crossing";
const char* const kLeaveFov = "leave_fov";
const char* const kBehind = "behind";
const char* const kObstruction = "obstruction";
const char* const kMovingRobot = "moving_robot";

}  // namespace

double WrapAngle(double a) {
  a = std::remainder(a, 2.0 * kPi);  // [-pi, pi]
  return a <= -kPi ? a + 2.0 * kPi : a;
}

// ---- TimedPath --------------------------------------------------------------

TimedPath::TimedPath(std::vector<Knot> knots, bool loop) : knots_(std::move(knots)), loop_(loop) {
  if (knots_.size() == 1) knots_.push_back({knots_[0].t_s + 1.0, knots_[0].p});
  const size_t legs = knots_.size() - 1;
  leg_yaw_.assign(legs, 0.0);
  std::vector<bool> moving(legs);
  for (size_t i = 0; i < legs; ++i) {
    const Eigen::Vector2d d = knots_[i + 1].p - knots_[i].p;
    moving[i] = d.norm() > 1e-9;
    leg_yaw_[i] = Heading(d, 0.0);
  }
  // A standing leg takes the heading of the next moving leg (cyclically when
  // looping), else of the previous one.
  for (size_t i = 0; i < legs; ++i) {
    if (moving[i]) continue;
    bool found = false;
    for (size_t k = 1; k <= legs && !found; ++k) {
      const size_t j = i + k;
      if (j >= legs && !loop_) break;
      if (moving[j % legs]) {
        leg_yaw_[i] = leg_yaw_[j % legs];
        found = true;
      }
    }
    for (size_t k = 1; k <= i && !found; ++k) {
      if (moving[i - k]) {
        leg_yaw_[i] = leg_yaw_[i - k];
        found = true;
      }
    }
  }
}

TimedPath TimedPath::Polyline(const std::vector<Waypoint>& waypoints, bool loop,
                              double accel_mps2) {
  std::vector<Knot> knots;
  double t = 0.0;
  knots.push_back({t, waypoints[0].p});
  auto dwell = [&](const Waypoint& w) {
    if (w.dwell_s > 0.0) {
      t += w.dwell_s;
      knots.push_back({t, w.p});
    }
  };
  // A leg walked at `to.speed_mps`; with accel_mps2 > 0 a leg that starts
  // (ends) standing speeds up from (slows down to) rest at that acceleration,
  // a trapezoidal speed profile (triangular on a short leg), sampled every
  // kRampStep_s.
  auto walk = [&](const Waypoint& from, const Waypoint& to, bool from_rest, bool to_rest) {
    const double d = (to.p - from.p).norm();
    if (d <= 0.0) return;
    const double a = accel_mps2;
    if (!(a > 0.0) || (!from_rest && !to_rest)) {
      t += d / to.speed_mps;
      knots.push_back({t, to.p});
      return;
    }
    const int ramps = (from_rest ? 1 : 0) + (to_rest ? 1 : 0);
    // Peak speed: the cruise speed, or less where the ramps would overlap.
    const double v = std::min(to.speed_mps, std::sqrt(2.0 * a * d / ramps));
    const double t_ramp = v / a, d_ramp = 0.5 * v * t_ramp;
    const double t_in = from_rest ? t_ramp : 0.0, t_out = to_rest ? t_ramp : 0.0;
    const double t_cruise = (d - ramps * d_ramp) / v;
    const double total = t_in + t_cruise + t_out;
    auto arc = [&](double u) {  // distance walked u seconds into the leg
      if (u < t_in) return 0.5 * a * u * u;
      const double d_in = from_rest ? d_ramp : 0.0;
      if (u < t_in + t_cruise) return d_in + v * (u - t_in);
      const double w = total - u;  // time left (only a leg ending at rest gets here)
      return d - 0.5 * a * w * w;
    };
    constexpr double kRampStep_s = 0.02;
    const Eigen::Vector2d dir = (to.p - from.p) / d;
    const double t0 = t;
    auto sample = [&](double u) { knots.push_back({t0 + u, from.p + dir * arc(u)}); };
    for (double u = kRampStep_s; u < t_in; u += kRampStep_s) sample(u);
    if (t_in > 0.0) sample(t_in);
    if (t_out > 0.0 && t_cruise > 0.0) sample(t_in + t_cruise);
    for (double u = t_in + t_cruise + kRampStep_s; u < total; u += kRampStep_s) sample(u);
    t = t0 + total;
    knots.push_back({t, to.p});
  };
  auto standing = [&](size_t i) { return waypoints[i].dwell_s > 0.0; };
  dwell(waypoints[0]);
  const size_t n = waypoints.size();
  for (size_t i = 1; i < n; ++i) {
    // The walk starts from rest at the first waypoint unless the path loops
    // through it without stopping.
    const bool from_rest = standing(i - 1) || (i == 1 && !loop);
    walk(waypoints[i - 1], waypoints[i], from_rest, standing(i) || (i + 1 == n && !loop));
    dwell(waypoints[i]);
  }
  if (loop) walk(waypoints.back(), waypoints[0], standing(n - 1), standing(0));
  return TimedPath(std::move(knots), loop);
}

TimedPath TimedPath::SmoothLoop(const std::vector<Eigen::Vector2d>& control, double speed_mps) {
  const int n = static_cast<int>(control.size());
  constexpr int kSamplesPerSpan = 200;
  std::vector<Eigen::Vector2d> points;
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d& p0 = control[(i + n - 1) % n];
    const Eigen::Vector2d& p1 = control[i];
    const Eigen::Vector2d& p2 = control[(i + 1) % n];
    const Eigen::Vector2d& p3 = control[(i + 2) % n];
    for (int k = 0; k < kSamplesPerSpan; ++k) {
      const double u = static_cast<double>(k) / kSamplesPerSpan;
      const double u2 = u * u, u3 = u2 * u;
      points.push_back(0.5 * (2.0 * p1 + (p2 - p0) * u + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u2 +
                              (3.0 * p1 - p0 - 3.0 * p2 + p3) * u3));
    }
  }
  points.push_back(control[0]);  // close the loop exactly
  std::vector<Knot> knots;
  double s = 0.0;
  knots.push_back({0.0, points[0]});
  for (size_t i = 1; i < points.size(); ++i) {
    s += (points[i] - points[i - 1]).norm();
    knots.push_back({s / speed_mps, points[i]});
  }
  return TimedPath(std::move(knots), /*loop=*/true);
}

TimedPath TimedPath::Circle(const Eigen::Vector2d& center, double radius_m, double speed_mps,
                            double start_angle_rad) {
  const int n = std::max(16, static_cast<int>(std::ceil(2.0 * kPi * radius_m / 0.02)));
  const double chord = 2.0 * radius_m * std::sin(kPi / n);
  std::vector<Knot> knots;
  for (int i = 0; i <= n; ++i) {
    const double a = start_angle_rad + 2.0 * kPi * (i % n) / n;
    knots.push_back({i * chord / speed_mps, center + radius_m * Eigen::Vector2d(std::cos(a), std::sin(a))});
  }
  return TimedPath(std::move(knots), /*loop=*/true);
}

Pose2 TimedPath::At(double t_s) const {
  const double t0 = knots_.front().t_s;
  double t = t_s;
  if (loop_) {
    const double period = period_s();
    t = t0 + (t - t0) - std::floor((t - t0) / period) * period;
  }
  t = std::clamp(t, t0, knots_.back().t_s);
  auto it = std::upper_bound(knots_.begin(), knots_.end(), t,
                             [](double v, const Knot& k) { return v < k.t_s; });
  size_t i = static_cast<size_t>(std::max<std::ptrdiff_t>(it - knots_.begin() - 1, 0));
  i = std::min(i, knots_.size() - 2);
  const Knot& a = knots_[i];
  const Knot& b = knots_[i + 1];
  const double dt = b.t_s - a.t_s;
  const double u = dt > 0.0 ? (t - a.t_s) / dt : 0.0;
  return {Lerp(a.p, b.p, u), leg_yaw_[i]};
}

// ---- Stadium and the robot ----------------------------------------------------

Stadium::Stadium(double straight_m, double radius_m)
    : straight_m_(straight_m), radius_m_(radius_m) {}

double Stadium::length() const { return 2.0 * straight_m_ + 2.0 * kPi * radius_m_; }

Pose2 Stadium::At(double s_m) const {
  const double len = length();
  double s = s_m - std::floor(s_m / len) * len;
  const double l = straight_m_, r = radius_m_, arc = kPi * radius_m_;
  if (s < l) return {Eigen::Vector2d(s, 0.0), 0.0};
  s -= l;
  if (s < arc) {
    const double phi = s / r;
    return {Eigen::Vector2d(l + r * std::sin(phi), r - r * std::cos(phi)), WrapAngle(phi)};
  }
  s -= arc;
  if (s < l) return {Eigen::Vector2d(l - s, 2.0 * r), kPi};
  s -= l;
  const double phi = s / r;
  return {Eigen::Vector2d(-r * std::sin(phi), r + r * std::cos(phi)), WrapAngle(kPi + phi)};
}

double Stadium::Curvature(double s_m) const {
  const double len = length();
  const double s = s_m - std::floor(s_m / len) * len;
  const double l = straight_m_, arc = kPi * radius_m_;
  const bool bend = (s >= l && s < l + arc) || s >= 2.0 * l + arc;
  return bend ? 1.0 / radius_m_ : 0.0;
}

RobotMotion RobotMotion::Static() { return RobotMotion(Stadium(1.0, 1.0), 0.0, 0.0, 0.0); }

RobotMotion RobotMotion::StadiumLoop(double straight_m, double radius_m, double speed_mps,
                                     double stop_s, double accel_s) {
  const Stadium track(straight_m, radius_m);
  // The ramps cover speed * accel_s of the lap; keep them shorter than the lap.
  accel_s = std::min(accel_s, 0.5 * track.length() / speed_mps);
  return RobotMotion(track, speed_mps, stop_s, accel_s);
}

double RobotMotion::period_s() const {
  if (!moves()) return 0.0;
  // stop, ramp up, cruise, ramp down: the ramps together cover speed * accel_s.
  return stop_s_ + accel_s_ + track_.length() / speed_mps_;
}

void RobotMotion::Profile(double t_s, double* s_m, double* v_mps) const {
  *s_m = 0.0;
  *v_mps = 0.0;
  if (!moves()) return;
  const double period = period_s();
  double u = t_s - std::floor(t_s / period) * period - stop_s_;
  if (u < 0.0) return;
  const double v = speed_mps_, ta = accel_s_;
  const double a = ta > 0.0 ? v / ta : 0.0;
  const double cruise_s = track_.length() / v - ta;  // time at full speed
  if (u < ta) {
    *s_m = 0.5 * a * u * u;
    *v_mps = a * u;
    return;
  }
  u -= ta;
  if (u < cruise_s) {
    *s_m = 0.5 * v * ta + v * u;
    *v_mps = v;
    return;
  }
  u = std::min(u - cruise_s, ta);
  *s_m = 0.5 * v * ta + v * cruise_s + v * u - 0.5 * a * u * u;
  *v_mps = v - a * u;
}

double RobotMotion::ArcLength(double t_s) const {
  double s = 0.0, v = 0.0;
  Profile(t_s, &s, &v);
  return s;
}

RobotState RobotMotion::At(double t_s) const {
  RobotState state;
  if (!moves()) return state;
  double s = 0.0, v = 0.0;
  Profile(t_s, &s, &v);
  const Pose2 pose = track_.At(s);
  state.p_OR = pose.p;
  state.yaw_rad = pose.yaw_rad;
  state.v_R = Eigen::Vector2d(v, 0.0);
  state.yaw_rate_radps = v * track_.Curvature(s);
  return state;
}

// ---- Scenario catalogue ---------------------------------------------------------

const std::vector<ScenarioInfo>& Scenarios() {
  static const auto* const kScenarios = new std::vector<ScenarioInfo>{
      {kDefault,
       "the operator walks a smooth loop 1.5-6 m in front of the robot, twice leaving the "
       "camera's view to a side; bystanders cross between robot and operator every 12-20 s"},
      {kStraightWalk, "the operator walks straight away from the robot (1.5 m to 6 m) and back"},
      {kCrossing,
       "the operator sways slowly at ~4 m while bystanders cross the line of sight every 9-13 s"},
      {kLeaveFov, "the operator walks out of the camera's view to the left, back, to the right, back"},
      {kBehind, "the operator walks a circle of radius 2.5 m around the robot, passing behind it"},
      {kObstruction,
       "the operator stands and walks slowly; bystanders walk into the line of sight and stand "
       "in it for 5-9 s"},
      {kMovingRobot,
       "the robot drives a stadium loop (straights and U-turns) with the operator walking ~2.5 m "
       "ahead; odometry at 50 Hz"},
  };
  return *kScenarios;
}

absl::StatusOr<std::unique_ptr<Scene>> Scene::Create(const std::string& scenario, uint64_t seed,
                                                     int bystanders, double camera_half_fov_rad,
                                                     const BodySway& sway) {
  if (bystanders < 0 || bystanders > kMaxBystanders) {
    return absl::InvalidArgumentError(absl::StrCat("simulator.bystanders: must be in [0, ",
                                                   kMaxBystanders, "], got ", bystanders));
  }
  if (!(sway.walking_lateral_m >= 0.0 && sway.walking_forward_m >= 0.0 &&
        sway.standing_rms_m >= 0.0 && sway.stride_hz > 0.0 && sway.walking_speed_mps > 0.0 &&
        std::isfinite(sway.walking_lateral_m + sway.walking_forward_m + sway.standing_rms_m +
                      sway.stride_hz + sway.walking_speed_mps))) {
    return absl::InvalidArgumentError(
        "body sway: amplitudes must be finite and >= 0, stride frequency and walking speed > 0");
  }
  if (!(camera_half_fov_rad > 0.0 && camera_half_fov_rad < kPi / 2)) {
    return absl::InvalidArgumentError(
        absl::StrCat("camera: half horizontal field of view must be in (0, pi/2), got ",
                     camera_half_fov_rad));
  }
  std::unique_ptr<Scene> scene(new Scene());
  scene->scenario_ = scenario;
  scene->seed_ = seed;
  scene->tan_half_fov_ = std::tan(camera_half_fov_rad);
  BystanderBehaviour& b = scene->behaviour_;
  using V = Eigen::Vector2d;

  if (scenario == kDefault) {
    // A loop through the camera's view; the points at (2.6, 3.3) and (3.2, -3.6)
    // lie outside the default 87 deg field of view.
    scene->operator_ = std::make_unique<TimedPath>(TimedPath::SmoothLoop(
        {V(2.0, 0.0), V(3.0, 1.2), V(2.6, 3.3), V(4.0, 2.6), V(5.3, 0.8), V(5.0, -1.5),
         V(3.2, -3.6), V(2.2, -1.8), V(1.7, -0.5)},
        1.0));
  } else if (scenario == kStraightWalk) {
    scene->operator_ = std::make_unique<TimedPath>(TimedPath::Polyline(
        {{V(1.5, 0.0), 1.0, 2.0}, {V(6.0, 0.0), 1.0, 2.0}}, /*loop=*/true, kGaitAccelMps2));
  } else if (scenario == kCrossing) {
    scene->operator_ = std::make_unique<TimedPath>(TimedPath::Polyline(
        {{V(3.6, -0.8), 0.5, 3.0}, {V(4.4, 0.8), 0.5, 3.0}}, /*loop=*/true, kGaitAccelMps2));
    b.period_min_s = 9.0;
    b.period_max_s = 13.0;
    b.max_depth_m = 3.5;
    b.speed_min_mps = 1.1;
    b.wait_max_s = 1.0;
  } else if (scenario == kLeaveFov) {
    scene->operator_ = std::make_unique<TimedPath>(TimedPath::Polyline(
        {{V(3.0, 0.0), 1.0, 3.0},
         {V(3.0, 4.2), 1.0, 4.0},
         {V(3.0, 0.0), 1.0, 3.0},
         {V(3.0, -4.2), 1.0, 4.0}},
        /*loop=*/true, kGaitAccelMps2));
    // Bystanders wait further out, off the line from the robot to the operator
    // standing at the side.
    b.side_margin_m = 2.5;
    b.max_depth_m = 3.0;
    b.period_min_s = 16.0;
    b.period_max_s = 22.0;
  } else if (scenario == kBehind) {
    scene->operator_ = std::make_unique<TimedPath>(
        TimedPath::Circle(V(0.0, 0.0), 2.5, 0.8, /*start_angle_rad=*/0.0));
  } else if (scenario == kObstruction) {
    scene->operator_ = std::make_unique<TimedPath>(TimedPath::Polyline(
        {{V(3.0, 0.3), 0.6, 8.0}, {V(4.2, -0.6), 0.6, 8.0}, {V(3.6, 0.9), 0.6, 8.0}},
        /*loop=*/true, kGaitAccelMps2));
    b.kind = BystanderBehaviour::Kind::kStand;
    b.period_min_s = 24.0;
    b.period_max_s = 32.0;
    b.fraction_min = 0.35;
    b.fraction_max = 0.65;
    b.speed_max_mps = 1.4;
    b.stand_min_s = 5.0;
    b.stand_max_s = 9.0;
  } else if (scenario == kMovingRobot) {
    scene->robot_ = RobotMotion::StadiumLoop(/*straight_m=*/8.0, /*radius_m=*/2.5,
                                             /*speed_mps=*/0.6, /*stop_s=*/3.0,
                                             /*accel_s=*/1.5);
    scene->operator_ = std::make_unique<TrackLeader>(scene->robot_, /*lead_m=*/2.5,
                                                     /*lead_swing_m=*/0.6, /*lead_period_s=*/17.0,
                                                     /*sway_m=*/0.4, /*sway_period_s=*/11.0);
  } else {
    std::vector<std::string> names;
    for (const ScenarioInfo& s : Scenarios()) names.push_back(s.name);
    return absl::InvalidArgumentError(absl::StrCat("simulator.scenario: unknown scenario \"",
                                                   scenario, "\"; known: ",
                                                   absl::StrJoin(names, ", ")));
  }

  scene->ids_.push_back("operator");
  for (int i = 0; i < bystanders; ++i) {
    SplitMix64 rng(DeriveSeed(seed, kBystanderStream, static_cast<uint64_t>(i)));
    Bystander by;
    by.period_s = rng.Uniform(b.period_min_s, b.period_max_s);
    by.phase_s = rng.Uniform(0.0, by.period_s);
    by.side0 = rng.Uniform() < 0.5 ? 1 : -1;
    scene->bystanders_.push_back(by);
    scene->ids_.push_back(absl::StrCat("bystander-", i + 1));
  }
  scene->sway_ = sway;
  for (size_t i = 0; i < scene->ids_.size(); ++i) {
    SplitMix64 rng(DeriveSeed(seed, kSwayStream, static_cast<uint64_t>(i)));
    SwayPhases phases;
    phases.stride = rng.Uniform(0.0, 2.0 * kPi);
    for (double& p : phases.standing) p = rng.Uniform(0.0, 2.0 * kPi);
    scene->sway_phases_.push_back(phases);
  }
  return scene;
}

// ---- People ---------------------------------------------------------------------

Pose2 Scene::OperatorInRobot(double t_s) const {
  const RobotState robot = robot_.At(t_s);
  const Pose2 w = operator_->At(t_s);
  return {Rotation(robot.yaw_rad).transpose() * (w.p - robot.p_OR),
          WrapAngle(w.yaw_rad - robot.yaw_rad)};
}

Scene::Slot Scene::SlotAt(int b, int64_t n) const {
  const Bystander& by = bystanders_[b];
  SplitMix64 rng(DeriveSeed(seed_, kSlotStream, static_cast<uint64_t>(b), static_cast<uint64_t>(n)));
  Slot slot;
  slot.n = n;
  slot.start_s = static_cast<double>(n) * by.period_s - by.phase_s;
  slot.fraction = rng.Uniform(behaviour_.fraction_min, behaviour_.fraction_max);
  slot.wait_s = rng.Uniform(0.0, behaviour_.wait_max_s);
  slot.speed_mps = rng.Uniform(behaviour_.speed_min_mps, behaviour_.speed_max_mps);
  slot.stand_s = rng.Uniform(behaviour_.stand_min_s, behaviour_.stand_max_s);
  slot.side = (n & 1) == 0 ? by.side0 : -by.side0;
  return slot;
}

Eigen::Vector2d Scene::SidePoint(const Slot& slot) const {
  // Depth from where the operator is shortly after the slot's pause.
  const double op_x = OperatorInRobot(slot.start_s + slot.wait_s + 2.0).p.x();
  const double x = std::clamp(slot.fraction * std::max(op_x, 1.5), behaviour_.min_depth_m,
                              behaviour_.max_depth_m);
  const double y = x * tan_half_fov_ + behaviour_.side_margin_m;
  return Eigen::Vector2d(x, slot.side * y);
}

Eigen::Vector2d Scene::StandPoint(const Slot& slot, double t_s) const {
  Eigen::Vector2d p = slot.fraction * OperatorInRobot(t_s).p;
  const double r = p.norm();
  if (r < behaviour_.min_depth_m) {
    p = r > 1e-9 ? Eigen::Vector2d(p * (behaviour_.min_depth_m / r))
                 : Eigen::Vector2d(behaviour_.min_depth_m, 0.0);
  }
  return p;
}

Pose2 Scene::BystanderInRobot(int b, double t_s) const {
  const Bystander& by = bystanders_[b];
  const int64_t n = static_cast<int64_t>(std::floor((t_s + by.phase_s) / by.period_s));
  const Slot slot = SlotAt(b, n);
  const Slot next = SlotAt(b, n + 1);
  const Eigen::Vector2d a = SidePoint(slot);
  const Eigen::Vector2d a_next = SidePoint(next);
  const double period = by.period_s;
  const double u = t_s - slot.start_s;  // [0, period)
  // Standing at a side point: face the way the walk will go (across the view).
  const double face = slot.side > 0 ? -kPi / 2 : kPi / 2;
  const double face_next = -face;
  if (u < slot.wait_s) return {a, face};
  double t = slot.wait_s;  // time into the slot where the current phase starts
  Eigen::Vector2d from;     // where the final walk to a_next starts
  double final_speed = behaviour_.reposition_speed_mps;
  if (behaviour_.kind == BystanderBehaviour::Kind::kCross) {
    const Eigen::Vector2d end(a.x(), -a.y());
    const double cross_s = std::min((end - a).norm() / slot.speed_mps, period - t - 0.5);
    if (u < t + cross_s) return {Lerp(a, end, (u - t) / cross_s), Heading(end - a, face)};
    t += cross_s;
    from = end;
  } else {
    const double approach_s = std::min((StandPoint(slot, slot.start_s + t) - a).norm() /
                                           slot.speed_mps,
                                       std::max(period - t - slot.stand_s - 1.0, 0.5));
    const Eigen::Vector2d arrive = StandPoint(slot, slot.start_s + t + approach_s);
    const double approach_yaw = Heading(arrive - a, face);
    if (u < t + approach_s) return {Lerp(a, arrive, (u - t) / approach_s), approach_yaw};
    t += approach_s;
    if (u < t + slot.stand_s) return {StandPoint(slot, t_s), approach_yaw};
    t += slot.stand_s;
    from = StandPoint(slot, slot.start_s + t);
    final_speed = slot.speed_mps;
  }
  const double remaining = std::max(period - t, 1e-3);
  const double walk_s = std::min((a_next - from).norm() / final_speed, remaining);
  if (u < t + walk_s && walk_s > 0.0) {
    return {Lerp(from, a_next, (u - t) / walk_s), Heading(a_next - from, face_next)};
  }
  return {a_next, face_next};
}

Pose2 Scene::PathInWorld(int i, double t_s) const {
  if (i == 0) return operator_->At(t_s);
  return ToWorld(robot_.At(t_s), BystanderInRobot(i - 1, t_s));
}

Pose2 Scene::PersonInWorld(int i, double t_s) const {
  Pose2 pose = PathInWorld(i, t_s);
  if (sway_.IsNone()) return pose;
  // The walking share and direction from the path over +/- 0.25 s: both
  // continuous in t, so the sway fades in and out without a jump.
  constexpr double kHalfWindow_s = 0.25;
  const Eigen::Vector2d d =
      PathInWorld(i, t_s + kHalfWindow_s).p - PathInWorld(i, t_s - kHalfWindow_s).p;
  const double speed = d.norm() / (2.0 * kHalfWindow_s);
  const double walking = std::min(1.0, speed / sway_.walking_speed_mps);
  const SwayPhases& ph = sway_phases_[i];
  if (walking > 0.0) {
    const Eigen::Vector2d forward = d / d.norm();
    const Eigen::Vector2d left(-forward.y(), forward.x());
    const double stride = 2.0 * kPi * sway_.stride_hz * t_s + ph.stride;
    pose.p += walking * (sway_.walking_lateral_m * std::sin(stride) * left +
                         sway_.walking_forward_m * std::sin(2.0 * stride) * forward);
  }
  if (walking < 1.0 && sway_.standing_rms_m > 0.0) {
    // Three equal sinusoids per axis: RMS = amplitude * sqrt(3 / 2).
    const double a = sway_.standing_rms_m / std::sqrt(1.5);
    Eigen::Vector2d s = Eigen::Vector2d::Zero();
    for (int k = 0; k < 3; ++k) {
      s.x() += a * std::sin(2.0 * kPi * kStandingSwayHz[k] * t_s + ph.standing[k]);
      s.y() += a * std::sin(2.0 * kPi * kStandingSwayHzY[k] * t_s + ph.standing[3 + k]);
    }
    pose.p += (1.0 - walking) * s;
  }
  return pose;
}

SceneState Scene::StateAt(double t_s, bool with_velocity) const {
  SceneState state;
  state.t_s = t_s;
  state.robot = robot_.At(t_s);
  const Eigen::Matrix2d R_RO = Rotation(state.robot.yaw_rad).transpose();
  state.people.reserve(ids_.size());
  for (int i = 0; i < num_people(); ++i) {
    const Pose2 w = PersonInWorld(i, t_s);
    PersonState person;
    person.p_R = R_RO * (w.p - state.robot.p_OR);
    person.yaw_rad = WrapAngle(w.yaw_rad - state.robot.yaw_rad);
    if (with_velocity) {
      const Eigen::Vector2d v_O = (PersonInWorld(i, t_s + kVelocityStep_s).p -
                                   PersonInWorld(i, t_s - kVelocityStep_s).p) /
                                  (2.0 * kVelocityStep_s);
      person.v_R = R_RO * v_O;
    }
    state.people.push_back(person);
  }
  return state;
}

}  // namespace tether::sim
