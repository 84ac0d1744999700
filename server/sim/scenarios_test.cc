#include "server/sim/scenarios.h"

#include <cmath>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sim/random.h"

namespace tether::sim {
namespace {

using ::testing::HasSubstr;

constexpr double kHalfFov = 43.5 * kPi / 180.0;  // the D455's 87 deg

TEST(WrapAngleTest, WrapsIntoHalfOpenInterval) {
  EXPECT_DOUBLE_EQ(WrapAngle(0.0), 0.0);
  EXPECT_DOUBLE_EQ(WrapAngle(kPi), kPi);
  EXPECT_DOUBLE_EQ(WrapAngle(-kPi), kPi);
  EXPECT_NEAR(WrapAngle(3.0 * kPi / 2), -kPi / 2, 1e-12);
  EXPECT_NEAR(WrapAngle(-5.0 * kPi / 2), -kPi / 2, 1e-12);
}

TEST(RandomTest, StreamsAreReproducibleAndDistinct) {
  Rng a(DeriveSeed(1, 2)), b(DeriveSeed(1, 2)), c(DeriveSeed(1, 3));
  for (int i = 0; i < 100; ++i) {
    const double x = a.Gaussian();
    EXPECT_EQ(x, b.Gaussian());
    EXPECT_NE(x, c.Gaussian());
  }
  // Moments of the portable distributions.
  Rng r(42);
  double sum = 0.0, sum2 = 0.0, usum = 0.0;
  constexpr int kN = 200000;
  for (int i = 0; i < kN; ++i) {
    const double g = r.Gaussian();
    sum += g;
    sum2 += g * g;
    const double u = r.Uniform();
    ASSERT_GE(u, 0.0);
    ASSERT_LT(u, 1.0);
    usum += u;
  }
  EXPECT_NEAR(sum / kN, 0.0, 0.01);
  EXPECT_NEAR(sum2 / kN, 1.0, 0.01);
  EXPECT_NEAR(usum / kN, 0.5, 0.005);
}

TEST(TimedPathTest, PolylineTimingAndYaw) {
  const TimedPath path = TimedPath::Polyline(
      {{Eigen::Vector2d(1.5, 0.0), 1.0, 2.0}, {Eigen::Vector2d(6.0, 0.0), 0.5, 3.0}}, true);
  // dwell 2 s, 4.5 m at 0.5 m/s (9 s), dwell 3 s, 4.5 m back at 1 m/s (4.5 s).
  EXPECT_DOUBLE_EQ(path.period_s(), 18.5);
  EXPECT_TRUE(path.At(1.0).p.isApprox(Eigen::Vector2d(1.5, 0.0)));
  EXPECT_NEAR(path.At(1.0).yaw_rad, 0.0, 1e-12);  // about to walk out along +x
  EXPECT_TRUE(path.At(2.0 + 4.5).p.isApprox(Eigen::Vector2d(3.75, 0.0)));
  EXPECT_NEAR(path.At(12.0).yaw_rad, kPi, 1e-12);  // dwelling at the far end, turned around
  EXPECT_TRUE(path.At(12.0).p.isApprox(Eigen::Vector2d(6.0, 0.0)));
  EXPECT_TRUE(path.At(14.0 + 2.25).p.isApprox(Eigen::Vector2d(3.75, 0.0)));
  // Periodic, also for negative times.
  EXPECT_TRUE(path.At(6.5 + 18.5 * 3).p.isApprox(path.At(6.5).p, 1e-9));
  EXPECT_TRUE(path.At(6.5 - 18.5).p.isApprox(path.At(6.5).p, 1e-9));
}

TEST(TimedPathTest, PolylineRampsSpeedUpAndSlowDownAtTheGivenAcceleration) {
  const double a = 1.0;
  const TimedPath path = TimedPath::Polyline(
      {{Eigen::Vector2d(0.0, 0.0), 1.0, 2.0}, {Eigen::Vector2d(4.0, 0.0), 1.0, 2.0},
       {Eigen::Vector2d(4.0, 0.4), 1.0, 1.0}},
      /*loop=*/false, a);
  auto speed = [&](double t) { return (path.At(t + 1e-4).p - path.At(t - 1e-4).p).norm() / 2e-4; };
  // 4 m from rest to rest at 1 m/s: 0.5 m up to speed in 1 s, 3 m cruising, 0.5 m down.
  EXPECT_NEAR(speed(2.5), 0.5, 0.02);  // half a second into the ramp
  EXPECT_NEAR(path.At(3.0).p.x(), 0.5, 1e-3);
  EXPECT_NEAR(speed(3.5), 1.0, 1e-6);
  EXPECT_NEAR(speed(5.5), 1.0, 1e-6);
  EXPECT_NEAR(path.At(6.0).p.x(), 3.5, 1e-3);
  EXPECT_NEAR(speed(6.5), 0.5, 0.02);
  EXPECT_TRUE(path.At(7.0).p.isApprox(Eigen::Vector2d(4.0, 0.0)));
  EXPECT_LT(speed(7.0 + 1.0), 1e-9);  // dwelling
  // 0.4 m is too short to reach 1 m/s: a triangle up to sqrt(a d) in 2 sqrt(d / a).
  const double t_leg = 2.0 * std::sqrt(0.4 / a);
  EXPECT_NEAR(speed(9.0 + t_leg / 2), std::sqrt(a * 0.4), 0.03);
  EXPECT_TRUE(path.At(9.0 + t_leg).p.isApprox(Eigen::Vector2d(4.0, 0.4), 1e-9));
  // The speed never jumps: no step over 0.02 s changes it by more than a * 0.02 (+ sampling).
  for (double t = 0.01; t < 12.0; t += 0.01) {
    EXPECT_LT(std::abs(speed(t + 0.01) - speed(t)), a * 0.01 + 0.021) << t;
  }
}

TEST(TimedPathTest, NonLoopingPathHoldsItsEnd) {
  const TimedPath path = TimedPath::Polyline(
      {{Eigen::Vector2d(0.0, 0.0), 1.0, 0.0}, {Eigen::Vector2d(0.0, 2.0), 1.0, 0.0}}, false);
  EXPECT_TRUE(path.At(10.0).p.isApprox(Eigen::Vector2d(0.0, 2.0)));
  EXPECT_NEAR(path.At(10.0).yaw_rad, kPi / 2, 1e-12);
}

TEST(TimedPathTest, SmoothLoopIsContinuousThroughItsControlPoints) {
  const std::vector<Eigen::Vector2d> control = {{2, 0}, {4, 2}, {6, 0}, {4, -2}};
  const TimedPath path = TimedPath::SmoothLoop(control, 1.2);
  double min_dist_to_p1 = 1e9;
  Eigen::Vector2d prev = path.At(0.0).p;
  EXPECT_TRUE(prev.isApprox(control[0]));
  for (double t = 0.01; t < 2.0 * path.period_s(); t += 0.01) {
    const Eigen::Vector2d p = path.At(t).p;
    EXPECT_LE((p - prev).norm(), 1.2 * 0.01 + 1e-6) << "t " << t;
    min_dist_to_p1 = std::min(min_dist_to_p1, (p - control[1]).norm());
    prev = p;
  }
  EXPECT_LT(min_dist_to_p1, 0.02);
}

TEST(TimedPathTest, CircleKeepsItsRadius) {
  const TimedPath path = TimedPath::Circle(Eigen::Vector2d(1.0, 1.0), 2.5, 0.8, 0.0);
  EXPECT_NEAR(path.period_s(), 2.0 * kPi * 2.5 / 0.8, 1e-3);
  for (double t = 0.0; t < path.period_s(); t += 0.37) {
    const Pose2 pose = path.At(t);
    const Eigen::Vector2d r = pose.p - Eigen::Vector2d(1.0, 1.0);
    EXPECT_NEAR(r.norm(), 2.5, 1e-3);
    // Counter-clockwise: heading is the radius direction + 90 deg.
    EXPECT_NEAR(WrapAngle(pose.yaw_rad - std::atan2(r.y(), r.x()) - kPi / 2), 0.0, 0.02);
  }
}

TEST(StadiumTest, ClosesAndIsContinuous) {
  const Stadium track(8.0, 2.5);
  EXPECT_NEAR(track.length(), 16.0 + 5.0 * kPi, 1e-12);
  EXPECT_TRUE(track.At(0.0).p.isZero());
  EXPECT_TRUE(track.At(track.length() - 1e-9).p.isZero(1e-6));
  Pose2 prev = track.At(0.0);
  for (double s = 0.01; s < track.length(); s += 0.01) {
    const Pose2 pose = track.At(s);
    EXPECT_NEAR((pose.p - prev.p).norm(), 0.01, 1e-6) << "s " << s;
    // The heading is the direction of travel.
    const Eigen::Vector2d d = pose.p - prev.p;
    EXPECT_NEAR(WrapAngle(std::atan2(d.y(), d.x()) - pose.yaw_rad), 0.0, 0.01);
    prev = pose;
  }
  EXPECT_DOUBLE_EQ(track.Curvature(4.0), 0.0);
  EXPECT_DOUBLE_EQ(track.Curvature(9.0), 1.0 / 2.5);
}

TEST(RobotMotionTest, StadiumLoopIntegratesToItsPose) {
  const RobotMotion robot = RobotMotion::StadiumLoop(8.0, 2.5, 0.6, 3.0, 1.5);
  ASSERT_TRUE(robot.moves());
  EXPECT_TRUE(robot.At(1.0).v_R.isZero());  // the stop at the start of the lap
  // Integrate (v, yaw rate) with small steps and compare.
  Eigen::Vector2d p = Eigen::Vector2d::Zero();
  double yaw = 0.0;
  constexpr double kDt = 0.001;
  for (double t = 0.0; t < 40.0; t += kDt) {
    const RobotState s = robot.At(t + 0.5 * kDt);
    p += kDt * Eigen::Vector2d(std::cos(yaw + 0.5 * kDt * s.yaw_rate_radps),
                               std::sin(yaw + 0.5 * kDt * s.yaw_rate_radps)) *
         s.v_R.x();
    yaw += kDt * s.yaw_rate_radps;
  }
  const RobotState end = robot.At(40.0);
  EXPECT_LT((end.p_OR - p).norm(), 0.02);
  EXPECT_NEAR(WrapAngle(end.yaw_rad - yaw), 0.0, 0.01);
  // A lap ends where it started, at rest, and the speed never jumps.
  EXPECT_NEAR(robot.period_s(), 3.0 + 1.5 + (16.0 + 5.0 * kPi) / 0.6, 1e-12);
  EXPECT_TRUE(robot.At(robot.period_s() - 1e-9).p_OR.isZero(1e-6));
  EXPECT_NEAR(robot.At(robot.period_s() - 1e-6).v_R.x(), 0.0, 1e-5);
  double max_jump = 0.0;
  for (double t = 0.0; t < 2.0 * robot.period_s(); t += 0.01) {
    max_jump = std::max(max_jump, std::abs(robot.At(t + 0.01).v_R.x() - robot.At(t).v_R.x()));
  }
  EXPECT_LE(max_jump, 0.6 / 1.5 * 0.01 + 1e-9);
  EXPECT_TRUE(RobotMotion::Static().At(12.0).p_OR.isZero());
}

TEST(SceneTest, UnknownScenarioListsTheKnownOnes) {
  const auto scene = Scene::Create("no_such_scene", 1, 2, kHalfFov);
  ASSERT_FALSE(scene.ok());
  EXPECT_EQ(scene.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(scene.status().message(), HasSubstr("simulator.scenario"));
  EXPECT_THAT(scene.status().message(), HasSubstr("moving_robot"));
  EXPECT_FALSE(Scene::Create("default", 1, -1, kHalfFov).ok());
  EXPECT_FALSE(Scene::Create("default", 1, Scene::kMaxBystanders + 1, kHalfFov).ok());
}

TEST(SceneTest, IsAPureFunctionOfTime) {
  auto scene = Scene::Create("crossing", 5, 3, kHalfFov);
  ASSERT_TRUE(scene.ok()) << scene.status();
  const SceneState a = (*scene)->StateAt(37.25);
  (*scene)->StateAt(1000.0);
  (*scene)->StateAt(3.0);
  const SceneState b = (*scene)->StateAt(37.25);
  ASSERT_EQ(a.people.size(), 4u);
  for (size_t i = 0; i < a.people.size(); ++i) {
    EXPECT_EQ(a.people[i].p_R, b.people[i].p_R);
    EXPECT_EQ(a.people[i].v_R, b.people[i].v_R);
    EXPECT_EQ(a.people[i].yaw_rad, b.people[i].yaw_rad);
  }
  EXPECT_EQ((*scene)->person_id(0), "operator");
  EXPECT_EQ((*scene)->person_id(3), "bystander-3");
}

// Every scenario: people move continuously at walking speeds, forever.
TEST(SceneTest, EveryScenarioHasContinuousWalkingMotion) {
  for (const ScenarioInfo& info : Scenarios()) {
    SCOPED_TRACE(info.name);
    auto scene = Scene::Create(info.name, 11, 3, kHalfFov);
    ASSERT_TRUE(scene.ok()) << scene.status();
    std::vector<Eigen::Vector2d> prev;
    for (int i = 0; i < (*scene)->num_people(); ++i) prev.push_back((*scene)->PersonInWorld(i, 0).p);
    double max_speed = 0.0;
    constexpr double kDt = 0.02;
    for (double t = kDt; t < 600.0; t += kDt) {
      for (int i = 0; i < (*scene)->num_people(); ++i) {
        const Eigen::Vector2d p = (*scene)->PersonInWorld(i, t).p;
        ASSERT_TRUE(p.allFinite());
        max_speed = std::max(max_speed, (p - prev[i]).norm() / kDt);
        prev[i] = p;
      }
    }
    EXPECT_LT(max_speed, 3.0);
  }
}

TEST(SceneTest, BystandersStartAndEndOutsideTheFieldOfView) {
  // The paths (without the sway, so that standing still is a zero velocity).
  auto scene = Scene::Create("default", 3, 2, kHalfFov, BodySway::None());
  ASSERT_TRUE(scene.ok());
  // Sample many times; a bystander standing still is at a side point.
  int still = 0;
  for (double t = 0.0; t < 300.0; t += 0.25) {
    const SceneState s = (*scene)->StateAt(t);
    for (int i = 1; i < 3; ++i) {
      const PersonState& p = s.people[i];
      if (p.v_R.norm() > 1e-6) continue;
      ++still;
      EXPECT_GT(std::abs(p.p_R.y()), p.p_R.x() * std::tan(kHalfFov) + 0.5) << "t " << t;
    }
  }
  EXPECT_GT(still, 10);
}

// The sway about the path: walking, sideways at the stride frequency and
// forwards at the step frequency with the configured amplitudes; standing,
// the postural sway's RMS; everyone exactly on the path with None().
TEST(SceneTest, BodySwayHasTheGaitAndPostureAmplitudes) {
  const BodySway sway;
  auto scene = Scene::Create("straight_walk", 4, 1, kHalfFov, sway);
  auto rails = Scene::Create("straight_walk", 4, 1, kHalfFov, BodySway::None());
  ASSERT_TRUE(scene.ok() && rails.ok());
  double lat2 = 0.0, fwd2 = 0.0, lat_max = 0.0, stand2 = 0.0;
  int walking = 0, standing = 0;
  for (double t = 0.0; t < 600.0; t += 0.01) {
    const Eigen::Vector2d path = (*scene)->PathInWorld(0, t).p;
    EXPECT_EQ(path, (*rails)->PersonInWorld(0, t).p);
    const Eigen::Vector2d offset = (*scene)->PersonInWorld(0, t).p - path;
    const double v_before = ((*scene)->PathInWorld(0, t).p - (*scene)->PathInWorld(0, t - 0.3).p).norm();
    const double v_after = ((*scene)->PathInWorld(0, t + 0.3).p - path).norm();
    if (v_before > 0.299 && v_after > 0.299) {  // walking at 1 m/s (the operator walks along x)
      lat2 += offset.y() * offset.y();
      fwd2 += offset.x() * offset.x();
      lat_max = std::max(lat_max, std::abs(offset.y()));
      ++walking;
    } else if (v_before < 1e-9 && v_after < 1e-9) {  // standing
      stand2 += offset.squaredNorm() / 2.0;
      ++standing;
    }
  }
  ASSERT_GT(walking, 10000);
  ASSERT_GT(standing, 5000);
  EXPECT_NEAR(std::sqrt(lat2 / walking), sway.walking_lateral_m / std::sqrt(2.0), 0.002);
  EXPECT_NEAR(std::sqrt(fwd2 / walking), sway.walking_forward_m / std::sqrt(2.0), 0.001);
  EXPECT_LE(lat_max, sway.walking_lateral_m + 1e-9);
  EXPECT_NEAR(std::sqrt(stand2 / standing), sway.standing_rms_m, 0.3 * sway.standing_rms_m);
  // Bad sway parameters are rejected.
  BodySway bad;
  bad.stride_hz = 0.0;
  EXPECT_FALSE(Scene::Create("straight_walk", 4, 1, kHalfFov, bad).ok());
  bad = BodySway();
  bad.standing_rms_m = -0.01;
  EXPECT_FALSE(Scene::Create("straight_walk", 4, 1, kHalfFov, bad).ok());
}

TEST(SceneTest, DefaultOperatorStaysInItsDistanceBand) {
  auto scene = Scene::Create("default", 1, 0, kHalfFov);
  ASSERT_TRUE(scene.ok());
  double lo = 1e9, hi = 0.0;
  int outside_fov = 0, n = 0;
  for (double t = 0.0; t < 60.0; t += 0.05, ++n) {
    const Eigen::Vector2d p = (*scene)->StateAt(t, false).people[0].p_R;
    lo = std::min(lo, p.norm());
    hi = std::max(hi, p.norm());
    if (std::abs(std::atan2(p.y(), p.x())) > kHalfFov) ++outside_fov;
  }
  EXPECT_GE(lo, 1.5);
  EXPECT_LE(hi, 6.0);
  EXPECT_GT(outside_fov, n / 20);  // leaves the view some of the time ...
  EXPECT_LT(outside_fov, n / 2);   // ... but is mostly in it
}

}  // namespace
}  // namespace tether::sim
