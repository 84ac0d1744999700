#pragma once
// Scenes for the built-in simulator (docs/simulator.md): the robot's motion in
// the odometry frame O and every person's trajectory, as pure functions of the
// time t [s] since the simulation started.
//
// Frames: O is the odometry (world) frame on the floor; R is the robot frame,
// x forward, y left (metres, radians, yaw measured from +x towards +y). The
// robot is static at the origin of O (R = O) except in "moving_robot".
// People are discs on the floor: a position, and a yaw (the direction the
// chest faces). Person 0 is the operator ("operator", wearing the UWB tag);
// persons 1..N are bystanders ("bystander-1" ...).
//
// The operator walks a fixed path per scenario (waypoint polylines with dwells,
// smooth closed splines, a circle, or a path that leads the moving robot).
// Bystanders repeat a behaviour in time slots: in slot n a bystander starts at a
// side point outside the camera's field of view, crosses the robot's view
// (kCross) or walks into the line of sight and stands in it for a while
// (kStand), then walks on to the next slot's side point. Bystander paths are
// laid out in R (for a moving robot they move with it, so they keep crossing its
// view) and converted to O.
//
// Randomness: the scene's random choices (slot length and phase per bystander;
// crossing depth, pause, speed and standing time per slot) come from
// counter-based streams keyed by (seed, bystander, slot), so the scene has no
// state and can be evaluated at any time, in any order.
//
// Thread-compatible; every const method is free of side effects, so a built
// Scene may be read from several threads at once.

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace tether::sim {

// A pose on the floor.
struct Pose2 {
  Eigen::Vector2d p = Eigen::Vector2d::Zero();  // [m]
  double yaw_rad = 0.0;
};

// Wraps an angle to (-pi, pi].
double WrapAngle(double a);

// The robot's motion at one instant.
struct RobotState {
  Eigen::Vector2d p_OR = Eigen::Vector2d::Zero();  // position in O [m]
  double yaw_rad = 0.0;                            // heading in O
  Eigen::Vector2d v_R = Eigen::Vector2d::Zero();   // velocity over the floor, in R [m/s]
  double yaw_rate_radps = 0.0;
};

// One person at one instant, in R.
struct PersonState {
  Eigen::Vector2d p_R = Eigen::Vector2d::Zero();  // [m]
  // Velocity over the floor (relative to O) expressed in R axes [m/s]. For a
  // moving robot the apparent rate d(p_R)/dt differs by the robot's motion.
  Eigen::Vector2d v_R = Eigen::Vector2d::Zero();
  double yaw_rad = 0.0;  // facing direction in R
};

// Everyone at one instant.
struct SceneState {
  double t_s = 0.0;
  RobotState robot;
  std::vector<PersonState> people;  // indexed like Scene::person_id
};

// A pose as a function of time.
class Trajectory {
 public:
  virtual ~Trajectory() = default;
  virtual Pose2 At(double t_s) const = 0;
};

// One corner of a polyline path: walk to `p` at `speed_mps`, then stand there
// for `dwell_s`.
struct Waypoint {
  Eigen::Vector2d p = Eigen::Vector2d::Zero();
  double speed_mps = 1.0;
  double dwell_s = 0.0;
};

// A piecewise-linear timed path through knots (t_i, p_i); optionally periodic.
// Yaw is the heading of the current leg; while standing still it is the heading
// of the next leg (the person has turned to go on).
class TimedPath final : public Trajectory {
 public:
  // Starts at waypoints[0] (its speed is the speed of the closing leg when
  // `loop`), dwells, walks to the next ... With `loop` the path walks back to
  // waypoints[0] and repeats; otherwise it stays at the last waypoint.
  // Requires at least one waypoint and positive speeds. With accel_mps2 > 0
  // the walk speeds up from rest and slows down to rest at that acceleration
  // where it starts or ends standing (a dwell, or the ends of a path that does
  // not loop); 0 = the speed jumps.
  static TimedPath Polyline(const std::vector<Waypoint>& waypoints, bool loop,
                            double accel_mps2 = 0.0);
  // A closed uniform Catmull-Rom spline through `control` (at least 3 points),
  // walked at constant speed, sampled every ~2 cm.
  static TimedPath SmoothLoop(const std::vector<Eigen::Vector2d>& control, double speed_mps);
  // A circle walked counter-clockwise at constant speed from `start_angle_rad`.
  static TimedPath Circle(const Eigen::Vector2d& center, double radius_m, double speed_mps,
                          double start_angle_rad);

  Pose2 At(double t_s) const override;
  double period_s() const { return knots_.back().t_s - knots_.front().t_s; }
  bool loop() const { return loop_; }

 private:
  struct Knot {
    double t_s;
    Eigen::Vector2d p;
  };
  TimedPath(std::vector<Knot> knots, bool loop);

  std::vector<Knot> knots_;
  std::vector<double> leg_yaw_;  // one per leg (knots_.size() - 1, at least one)
  bool loop_;
};

// A closed "stadium" track: from the origin heading +x, a straight of
// `straight_m`, a left half-circle of `radius_m`, a straight back and a left
// half-circle back to the origin. Positions and headings by arc length s
// (wrapped to one lap).
class Stadium {
 public:
  Stadium(double straight_m, double radius_m);
  double length() const;
  Pose2 At(double s_m) const;      // position and heading of the track at s
  double Curvature(double s_m) const;  // 1/radius on the bends, 0 on the straights

 private:
  double straight_m_;
  double radius_m_;
};

// The robot's pose in O over time: static at the origin, or driving laps of a
// stadium track. Each lap: stand for `stop_s`, speed up at constant
// acceleration to `speed_mps` over `accel_s`, drive, slow down over `accel_s`
// to stop exactly back at the origin (velocity continuous).
class RobotMotion {
 public:
  static RobotMotion Static();
  static RobotMotion StadiumLoop(double straight_m, double radius_m, double speed_mps,
                                 double stop_s, double accel_s);
  RobotState At(double t_s) const;
  // Distance driven along the track in the current lap [m] (0 when static).
  double ArcLength(double t_s) const;
  bool moves() const { return speed_mps_ > 0.0; }
  double period_s() const;  // one lap, 0 when static
  const Stadium& track() const { return track_; }

 private:
  RobotMotion(Stadium track, double speed_mps, double stop_s, double accel_s)
      : track_(track), speed_mps_(speed_mps), stop_s_(stop_s), accel_s_(accel_s) {}
  void Profile(double t_s, double* s_m, double* v_mps) const;
  Stadium track_;
  double speed_mps_;
  double stop_s_;
  double accel_s_;
};

// What the bystanders of a scenario do in each time slot (see the file comment).
struct BystanderBehaviour {
  enum class Kind { kCross, kStand };
  Kind kind = Kind::kCross;
  double period_min_s = 12.0;  // slot length, drawn once per bystander in [min, max]
  double period_max_s = 20.0;
  // Depth of the crossing (or of the standing point) as a fraction of the
  // operator's distance, drawn per slot; the crossing depth is clamped to
  // [min_depth_m, max_depth_m].
  double fraction_min = 0.3;
  double fraction_max = 0.7;
  double min_depth_m = 0.7;
  double max_depth_m = 4.5;
  double speed_min_mps = 1.0;  // walking speed, drawn per slot
  double speed_max_mps = 1.5;
  double wait_max_s = 2.0;  // pause at the side point before the slot's walk
  double stand_min_s = 0.0;  // kStand: time on the line of sight, drawn per slot
  double stand_max_s = 0.0;
  double side_margin_m = 1.0;  // side points lie this far beyond the FOV edge
  double reposition_speed_mps = 0.8;  // kCross: walk to the next side point
};

// Name and one-line description of a built-in scenario.
struct ScenarioInfo {
  std::string name;
  std::string summary;
};
// Every built-in scenario, "default" first.
const std::vector<ScenarioInfo>& Scenarios();

// How a person's torso moves about their path's point: people do not glide
// on rails. Walking, the body's centre sways sideways once per stride and
// surges forwards and back once per step (twice per stride); standing, it
// drifts in a slow postural sway. The walking share is the person's speed
// over the path (central difference over +/- 0.25 s) relative to
// walking_speed_mps, capped at 1, so the sway fades in and out with the
// speed and the position stays continuous. Sums of sinusoids with phases
// drawn per person from the scene's seed: a pure function of time, like the
// paths. Defaults from gait and posture studies: the centre of mass moves
// about 4 cm from side to side per stride (+/- 2 cm) at ~0.9 Hz while
// walking at 1 m/s, its forward speed varies by about +/- 0.1 m/s at the
// step frequency (+/- 0.9 cm), and quiet standing sways by 5-10 mm RMS.
struct BodySway {
  double walking_lateral_m = 0.02;  // amplitude at the stride frequency
  double walking_forward_m = 0.009; // amplitude at the step frequency
  double stride_hz = 0.9;
  double walking_speed_mps = 0.5;   // full sway at and above this speed
  double standing_rms_m = 0.006;    // per axis, over 0.1-0.7 Hz
  // No sway: every person exactly on their path.
  static BodySway None() { return {0.0, 0.0, 0.9, 0.5, 0.0}; }
  bool IsNone() const {
    return walking_lateral_m == 0.0 && walking_forward_m == 0.0 && standing_rms_m == 0.0;
  }
};

// A scene: the robot, the operator and the bystanders of one scenario.
class Scene {
 public:
  static constexpr int kMaxBystanders = 16;

  // `camera_half_fov_rad`: half the camera's horizontal field of view, used to
  // place the bystanders' side points outside it. Errors (InvalidArgument): an
  // unknown scenario (the message lists the known ones), bystanders outside
  // [0, kMaxBystanders], a half field of view outside (0, pi/2).
  static absl::StatusOr<std::unique_ptr<Scene>> Create(const std::string& scenario,
                                                       uint64_t seed, int bystanders,
                                                       double camera_half_fov_rad,
                                                       const BodySway& sway = BodySway());

  const std::string& scenario() const { return scenario_; }
  bool robot_moves() const { return robot_.moves(); }
  int num_people() const { return static_cast<int>(ids_.size()); }
  const std::string& person_id(int i) const { return ids_[i]; }
  const BystanderBehaviour& bystander_behaviour() const { return behaviour_; }

  RobotState Robot(double t_s) const { return robot_.At(t_s); }
  // Person i's pose in O: the path's point plus the body's sway.
  Pose2 PersonInWorld(int i, double t_s) const;
  // Person i's path in O, without the sway.
  Pose2 PathInWorld(int i, double t_s) const;
  // Everyone in R. Velocities are central differences of the positions in O
  // over +/- 5 ms (skipped, left zero, when `with_velocity` is false).
  SceneState StateAt(double t_s, bool with_velocity = true) const;

 private:
  struct Bystander {
    double period_s;
    double phase_s;
    int side0;  // +1: the first slot starts on the left (+y), -1: on the right
  };
  // Phases of one person's sway sinusoids [rad].
  struct SwayPhases {
    double stride;
    std::array<double, 6> standing;  // x: 3, y: 3
  };
  struct Slot {
    int64_t n;
    double start_s;  // slot start time
    double fraction, wait_s, speed_mps, stand_s;
    int side;
  };

  Scene() = default;
  Pose2 OperatorInRobot(double t_s) const;
  Slot SlotAt(int b, int64_t n) const;
  Eigen::Vector2d SidePoint(const Slot& slot) const;
  Eigen::Vector2d StandPoint(const Slot& slot, double t_s) const;
  Pose2 BystanderInRobot(int b, double t_s) const;

  std::string scenario_;
  uint64_t seed_ = 0;
  double tan_half_fov_ = 1.0;
  RobotMotion robot_ = RobotMotion::Static();
  std::unique_ptr<Trajectory> operator_;
  BystanderBehaviour behaviour_;
  std::vector<Bystander> bystanders_;
  std::vector<std::string> ids_;
  BodySway sway_;
  std::vector<SwayPhases> sway_phases_;  // one per person
};

}  // namespace tether::sim
