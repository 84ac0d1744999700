#include "server/config/config.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace tether::config {
namespace {

using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::Field;
using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::SizeIs;

constexpr double kPi = 3.14159265358979323846;

// Matches a ConfigProblem by line, column, path and part of the message.
::testing::Matcher<ConfigProblem> Problem(int line, int column, const std::string& path,
                                          const std::string& message_part) {
  return AllOf(Field("line", &ConfigProblem::line, line),
               Field("column", &ConfigProblem::column, column),
               Field("path", &ConfigProblem::path, path),
               Field("message", &ConfigProblem::message, HasSubstr(message_part)));
}

}  // namespace

// Readable failure messages.
void PrintTo(const ConfigProblem& p, std::ostream* os) { *os << FormatProblem(p, "test.yaml"); }

namespace {

std::vector<ConfigProblem> Problems(const std::string& yaml) {
  TetherConfig config;
  return ValidateConfig(yaml, &config);
}

std::string Describe(const std::vector<ConfigProblem>& problems) {
  std::string s;
  for (const ConfigProblem& p : problems) s += FormatProblem(p, "test.yaml") + "\n";
  return s;
}

TEST(ConfigTest, DefaultsAreThePapers) {
  const TetherConfig c = DefaultConfig();
  EXPECT_EQ(c.source, SourceKind::kSimulator);
  ASSERT_THAT(c.uwb.anchors, SizeIs(2));
  EXPECT_EQ(c.uwb.anchors[0].id, "generic");
  EXPECT_EQ(c.uwb.anchors[1].id, "master");
  EXPECT_DOUBLE_EQ(c.uwb.anchors[0].p_RA.y(), -0.3);  // d3 = 0.6 m
  EXPECT_DOUBLE_EQ(c.uwb.anchors[1].p_RA.y(), 0.3);
  EXPECT_DOUBLE_EQ(c.uwb.anchors[0].sigma_m, 0.05);
  EXPECT_DOUBLE_EQ(c.uwb.baseline_sigma_m, 0.01);
  EXPECT_EQ(c.camera.intrinsics.width, 848);
  EXPECT_EQ(c.camera.intrinsics.height, 480);
  EXPECT_NEAR(c.camera.intrinsics.fx, 0.5 * 848 / std::tan(0.5 * 87 * kPi / 180), 1e-9);
  EXPECT_DOUBLE_EQ(c.camera.sigma_disparity_px, 0.4);
  EXPECT_DOUBLE_EQ(c.camera.sigma_col_px, 3.0);
  EXPECT_TRUE(c.camera.X_RC.isApprox(models::CameraConfig::DefaultCameraPose()));
  EXPECT_DOUBLE_EQ(c.fusion.gate_probability, 0.99);
  EXPECT_TRUE(c.fusion.ranges_at_fused);
  EXPECT_TRUE(c.fusion.interpolate_ranges);
  EXPECT_EQ(c.service.listen, "127.0.0.1:50051");
  EXPECT_EQ(c.database, "");
}

TEST(ConfigTest, EmptyDocumentGivesDefaults) {
  for (const char* text : {"", "# only a comment\n", "{}", "---\n"}) {
    const absl::StatusOr<TetherConfig> c = ParseConfig(text, "empty.yaml");
    ASSERT_TRUE(c.ok()) << text << ": " << c.status();
    EXPECT_EQ(c->source, SourceKind::kSimulator);
    ASSERT_THAT(c->uwb.anchors, SizeIs(2));
    EXPECT_EQ(c->camera.intrinsics.fx, DefaultConfig().camera.intrinsics.fx);
    EXPECT_EQ(c->source_file, "empty.yaml");
  }
}

TEST(ConfigTest, UnspecifiedKeysKeepDefaults) {
  const absl::StatusOr<TetherConfig> c = ParseConfig("camera:\n  sigma_col_px: 5\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_DOUBLE_EQ(c->camera.sigma_col_px, 5.0);
  EXPECT_DOUBLE_EQ(c->camera.sigma_row_px, 3.0);
  EXPECT_EQ(c->camera.intrinsics.fx, DefaultConfig().camera.intrinsics.fx);
  EXPECT_EQ(c->uwb.anchors.size(), 2u);
  EXPECT_DOUBLE_EQ(c->simulator.uwb_rate_hz, 50.0);
}

TEST(ConfigTest, BodyExtentAndImmReweighing) {
  absl::StatusOr<TetherConfig> c = ParseConfig(
      "camera: {person_sigma_tangential_m: 0.02}\ntracking: {imm_reweigh_on_uwb_alone: false}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->camera.person_sigma_tangential_m, 0.02);
  EXPECT_FALSE(c->tracking.imm_reweigh_on_uwb_alone);
  c = ParseConfig("camera: {person_sigma_tangential_m: ~}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->camera.person_sigma_tangential_m.has_value());
  EXPECT_TRUE(c->tracking.imm_reweigh_on_uwb_alone);
  EXPECT_FALSE(ParseConfig("camera: {person_sigma_tangential_m: -1}\n").ok());
  // The per-frame body term across the ray and the tracker's persistent one.
  EXPECT_EQ(DefaultConfig().camera.person_sigma_tangential_m, 0.015);
  EXPECT_DOUBLE_EQ(DefaultConfig().tracking.camera_persistent_sigma_tangential_m, 0.026);
  c = ParseConfig("tracking: {camera_persistent_sigma_tangential_m: 0}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->tracking.camera_persistent_sigma_tangential_m, 0.0);
  absl::StatusOr<TetherConfig> bad =
      ParseConfig("tracking: {camera_persistent_sigma_tangential_m: -0.01}\n");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("camera_persistent_sigma_tangential_m"), std::string::npos)
      << bad.status();
  EXPECT_DOUBLE_EQ(DefaultConfig().camera.partial_view_sigma_m, 0.1);
  c = ParseConfig("camera: {partial_view_sigma_m: 0}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->camera.partial_view_sigma_m, 0.0);
  EXPECT_FALSE(ParseConfig("camera: {partial_view_sigma_m: -0.1}\n").ok());
}

TEST(ConfigTest, RangeUpdateOrderAndMirrorHypothesis) {
  EXPECT_TRUE(DefaultConfig().tracking.range_update_second_order);
  EXPECT_TRUE(DefaultConfig().tracking.mirror_hypothesis);
  {
    absl::StatusOr<TetherConfig> m = ParseConfig(
        "tracking: {mirror_hypothesis: false, mirror_split_probability: 0.1, "
        "mirror_drop_probability: 0.001}\n");
    ASSERT_TRUE(m.ok()) << m.status();
    EXPECT_FALSE(m->tracking.mirror_hypothesis);
    EXPECT_EQ(m->tracking.mirror_split_probability, 0.1);
    EXPECT_EQ(m->tracking.mirror_drop_probability, 0.001);
    m = ParseConfig("tracking: {mirror_split_probability: 1.5}\n");
    ASSERT_FALSE(m.ok());
    EXPECT_NE(m.status().message().find("mirror_split_probability"), std::string::npos)
        << m.status();
  }
  absl::StatusOr<TetherConfig> c = ParseConfig("tracking: {range_update_second_order: false}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->tracking.range_update_second_order);
  c = ParseConfig("tracking: {range_update_second_order: 2}\n");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("range_update_second_order"), std::string::npos)
      << c.status();
}

TEST(ConfigTest, RangeBiasStates) {
  EXPECT_TRUE(DefaultConfig().tracking.range_bias_states);
  EXPECT_DOUBLE_EQ(DefaultConfig().tracking.range_bias_psd, 0.0001);
  EXPECT_DOUBLE_EQ(DefaultConfig().uwb.obstruction.nlos_bias_sigma_m, 0.15);
  absl::StatusOr<TetherConfig> c = ParseConfig(
      "tracking: {range_bias_states: false, range_bias_psd: 0}\n"
      "uwb: {obstruction: {nlos_bias_sigma_m: 0.4}}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->tracking.range_bias_states);
  EXPECT_EQ(c->tracking.range_bias_psd, 0.0);
  EXPECT_DOUBLE_EQ(c->uwb.obstruction.nlos_bias_sigma_m, 0.4);
}

TEST(ConfigTest, Keepalive) {
  absl::StatusOr<TetherConfig> c = ParseConfig("service: {heartbeat_ms: 500}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->service.keepalive, absl::Seconds(10));
  EXPECT_EQ(c->service.keepalive_timeout, absl::Seconds(5));
  c = ParseConfig("service: {keepalive_ms: 0, keepalive_timeout_ms: 250}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->service.keepalive, absl::ZeroDuration());
  EXPECT_EQ(c->service.keepalive_timeout, absl::Milliseconds(250));
  c = ParseConfig("service: {keepalive_timeout_ms: 0}\n");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("service.keepalive_timeout_ms"), std::string::npos)
      << c.status();
  EXPECT_FALSE(ParseConfig("service: {keepalive_ms: -1}\n").ok());
}

TEST(ConfigTest, RangeCircleCurvature) {
  absl::StatusOr<TetherConfig> c = ParseConfig("uwb: {spacing_m: 0.6}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_TRUE(c->uwb.range_circle_curvature);
  c = ParseConfig("uwb: {range_circle_curvature: false}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->uwb.range_circle_curvature);
  c = ParseConfig("uwb: {range_circle_curvature: 3}\n");
  ASSERT_FALSE(c.ok());
  EXPECT_NE(c.status().message().find("uwb.range_circle_curvature"), std::string::npos)
      << c.status();
}

TEST(ConfigTest, TopLevelValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
source: replay
replay: {file: /data/run1.tlog}
serial: {device: /dev/ttyUSB3, baud: 921600}
database: /var/lib/tether/operators.db
)");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->source, SourceKind::kReplay);
  EXPECT_EQ(c->replay_file, "/data/run1.tlog");
  EXPECT_EQ(c->serial.device, "/dev/ttyUSB3");
  EXPECT_EQ(c->serial.baud, 921600);
  EXPECT_EQ(c->database, "/var/lib/tether/operators.db");

  const absl::StatusOr<TetherConfig> serial = ParseConfig("source: serial\n");
  ASSERT_TRUE(serial.ok()) << serial.status();
  EXPECT_EQ(serial->source, SourceKind::kSerial);
}

TEST(ConfigTest, UwbValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
uwb:
  baseline_sigma_m: 0.02
  infeasibility_tolerance_sigma: 2.5
  anchors:
    - id: left
      x_m: 0.1
      y_m: 0.4
      sigma_m: 0.06
      offset: {polynomial: [0.1, 0.01, -0.001]}
    - id: right
      x_m: 0.1
      y_m: -0.4
      offset:
        table: [[1.0, 0.12], [5.0, 0.2], [20.0, 0.35]]
    - {id: back, x_m: -0.5, y_m: 0}
  obstruction:
    max_power_gap_db: 8
    min_first_path_power_dbm: -95
    max_cir_rise_time_ns: 12.5
    policy: drop
    inflate_factor: 3
    nlos_bias_m: 0.2
)");
  ASSERT_TRUE(c.ok()) << c.status();
  const models::UwbConfig& u = c->uwb;
  EXPECT_DOUBLE_EQ(u.baseline_sigma_m, 0.02);
  EXPECT_DOUBLE_EQ(u.infeasibility_tolerance_sigma, 2.5);
  ASSERT_THAT(u.anchors, SizeIs(3));
  EXPECT_EQ(u.anchors[0].id, "left");
  EXPECT_TRUE(u.anchors[0].p_RA.isApprox(Eigen::Vector2d(0.1, 0.4)));
  EXPECT_DOUBLE_EQ(u.anchors[0].sigma_m, 0.06);
  EXPECT_THAT(u.anchors[0].offset.polynomial, ElementsAre(0.1, 0.01, -0.001));
  EXPECT_TRUE(u.anchors[0].offset.table.empty());
  EXPECT_EQ(u.anchors[1].id, "right");
  EXPECT_DOUBLE_EQ(u.anchors[1].sigma_m, models::UwbAnchor{}.sigma_m);
  EXPECT_THAT(
      u.anchors[1].offset.table,
      ElementsAre(std::make_pair(1.0, 0.12), std::make_pair(5.0, 0.2), std::make_pair(20.0, 0.35)));
  EXPECT_TRUE(u.anchors[2].offset.empty());
  EXPECT_EQ(u.obstruction.max_power_gap_db, 8.0);
  EXPECT_EQ(u.obstruction.min_first_path_power_dbm, -95.0);
  EXPECT_EQ(u.obstruction.max_cir_rise_time_ns, 12.5);
  EXPECT_EQ(u.obstruction.policy, models::ObstructionPolicy::kDrop);
  EXPECT_DOUBLE_EQ(u.obstruction.inflate_factor, 3.0);
  EXPECT_DOUBLE_EQ(u.obstruction.nlos_bias_m, 0.2);
}

TEST(ConfigTest, NullDisablesAnObstructionTest) {
  const absl::StatusOr<TetherConfig> c =
      ParseConfig("uwb:\n  obstruction:\n    max_power_gap_db: ~\n    policy: inflate\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_FALSE(c->uwb.obstruction.max_power_gap_db.has_value());
  EXPECT_EQ(c->uwb.obstruction.policy, models::ObstructionPolicy::kInflate);
}

TEST(ConfigTest, SpacingShorthandBuildsThePaperLayout) {
  const absl::StatusOr<TetherConfig> c = ParseConfig("uwb:\n  spacing_m: 0.8\n");
  ASSERT_TRUE(c.ok()) << c.status();
  ASSERT_THAT(c->uwb.anchors, SizeIs(2));
  EXPECT_EQ(c->uwb.anchors[0].id, "generic");
  EXPECT_TRUE(c->uwb.anchors[0].p_RA.isApprox(Eigen::Vector2d(0.0, -0.4)));
  EXPECT_TRUE(c->uwb.anchors[1].p_RA.isApprox(Eigen::Vector2d(0.0, 0.4)));

  EXPECT_THAT(Problems("uwb:\n  spacing_m: 0.8\n  anchors:\n    - {id: a, x_m: 0, y_m: 0}\n"
                       "    - {id: b, x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(2, 14, "uwb.spacing_m", "either anchors or spacing_m")));
  EXPECT_THAT(Problems("uwb:\n  spacing_m: 0\n"),
              ElementsAre(Problem(2, 14, "uwb.spacing_m", "must be > 0, got 0")));
}

TEST(ConfigTest, CameraValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
camera:
  width: 1280
  height: 720
  hfov_deg: 90
  vfov_deg: 65
  distortion: {k1: -0.05, k2: 0.01, k3: -0.002, p1: 0.0003, p2: -0.0004}
  baseline_m: 0.05
  sigma_disparity_px: 0.2
  sigma_col_px: 2.5
  sigma_row_px: 3.5
  min_depth_m: 0.4
  max_depth_m: 6
  pose: {x_m: 0.2, y_m: -0.05, z_m: 1.1, roll_deg: 1, pitch_deg: 10, yaw_deg: -5}
)");
  ASSERT_TRUE(c.ok()) << c.status();
  const models::CameraConfig& cam = c->camera;
  EXPECT_EQ(cam.intrinsics.width, 1280);
  EXPECT_EQ(cam.intrinsics.height, 720);
  EXPECT_NEAR(cam.intrinsics.fx, 640.0 / std::tan(45 * kPi / 180), 1e-9);
  EXPECT_NEAR(cam.intrinsics.fy, 360.0 / std::tan(32.5 * kPi / 180), 1e-9);
  EXPECT_DOUBLE_EQ(cam.intrinsics.cx, 640);
  EXPECT_DOUBLE_EQ(cam.intrinsics.cy, 360);
  EXPECT_DOUBLE_EQ(cam.intrinsics.distortion.k1, -0.05);
  EXPECT_DOUBLE_EQ(cam.intrinsics.distortion.k2, 0.01);
  EXPECT_DOUBLE_EQ(cam.intrinsics.distortion.k3, -0.002);
  EXPECT_DOUBLE_EQ(cam.intrinsics.distortion.p1, 0.0003);
  EXPECT_DOUBLE_EQ(cam.intrinsics.distortion.p2, -0.0004);
  EXPECT_DOUBLE_EQ(cam.baseline_m, 0.05);
  EXPECT_DOUBLE_EQ(cam.sigma_disparity_px, 0.2);
  EXPECT_DOUBLE_EQ(cam.sigma_col_px, 2.5);
  EXPECT_DOUBLE_EQ(cam.sigma_row_px, 3.5);
  EXPECT_DOUBLE_EQ(cam.min_depth_m, 0.4);
  EXPECT_DOUBLE_EQ(cam.max_depth_m, 6.0);
  const CameraPose pose = CameraPoseFromX_RC(cam.X_RC);
  EXPECT_NEAR(pose.x_m, 0.2, 1e-12);
  EXPECT_NEAR(pose.y_m, -0.05, 1e-12);
  EXPECT_NEAR(pose.z_m, 1.1, 1e-12);
  EXPECT_NEAR(pose.roll_deg, 1, 1e-9);
  EXPECT_NEAR(pose.pitch_deg, 10, 1e-9);
  EXPECT_NEAR(pose.yaw_deg, -5, 1e-9);
}

TEST(ConfigTest, ExplicitIntrinsics) {
  const absl::StatusOr<TetherConfig> c =
      ParseConfig("camera: {width: 640, height: 480, fx: 600, fy: 610, cx: 330.5}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_DOUBLE_EQ(c->camera.intrinsics.fx, 600);
  EXPECT_DOUBLE_EQ(c->camera.intrinsics.fy, 610);
  EXPECT_DOUBLE_EQ(c->camera.intrinsics.cx, 330.5);
  EXPECT_DOUBLE_EQ(c->camera.intrinsics.cy, 240);  // image centre by default

  EXPECT_THAT(Problems("camera:\n  fx: 600\n"),
              ElementsAre(Problem(2, 3, "camera.fy", "missing required key \"fy\"")));
  EXPECT_THAT(Problems("camera:\n  hfov_deg: 80\n  fx: 600\n  fy: 600\n"),
              ElementsAre(Problem(2, 13, "camera.hfov_deg", "not both")));
  EXPECT_THAT(Problems("camera: {fx: 600, fy: 600, cx: 900}\n"),
              ElementsAre(Problem(1, 32, "camera.cx", "must be in [0, 848]")));
}

TEST(ConfigTest, ResolutionAloneKeepsTheFieldOfView) {
  const absl::StatusOr<TetherConfig> c = ParseConfig("camera: {width: 1280, height: 720}\n");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_NEAR(c->camera.intrinsics.fx, 640.0 / std::tan(0.5 * 87 * kPi / 180), 1e-9);
  EXPECT_NEAR(c->camera.intrinsics.fy, 360.0 / std::tan(0.5 * 58 * kPi / 180), 1e-9);
}

TEST(ConfigTest, CameraPoseConvention) {
  EXPECT_TRUE(CameraPoseToX_RC(CameraPose{}).isApprox(models::CameraConfig::DefaultCameraPose()));
  CameraPose yawed;
  yawed.yaw_deg = 90;  // turned left: the optical axis (z_C) points along +y_R
  const Eigen::Isometry3d X_RC = CameraPoseToX_RC(yawed);
  EXPECT_TRUE((X_RC.linear() * Eigen::Vector3d::UnitZ()).isApprox(Eigen::Vector3d::UnitY()));
  CameraPose pitched;
  pitched.pitch_deg = 30;  // tilted down: the optical axis goes below the horizon
  EXPECT_LT((CameraPoseToX_RC(pitched).linear() * Eigen::Vector3d::UnitZ()).z(), -0.49);
  CameraPose any{0.3, -0.2, 1.2, -12, 25, 140};
  const CameraPose back = CameraPoseFromX_RC(CameraPoseToX_RC(any));
  EXPECT_NEAR(back.x_m, any.x_m, 1e-12);
  EXPECT_NEAR(back.y_m, any.y_m, 1e-12);
  EXPECT_NEAR(back.z_m, any.z_m, 1e-12);
  EXPECT_NEAR(back.roll_deg, any.roll_deg, 1e-9);
  EXPECT_NEAR(back.pitch_deg, any.pitch_deg, 1e-9);
  EXPECT_NEAR(back.yaw_deg, any.yaw_deg, 1e-9);
}

TEST(ConfigTest, FusionSimulatorServiceValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
fusion:
  gate_probability: 0.95
  max_pairing_gap_ms: 80
  ranges_at_fused: false
  interpolate_ranges: false
simulator:
  seed: 18446744073709551615
  scenario: crossing
  uwb_rate_hz: 100
  camera_rate_hz: 30
  uwb_latency_ms: 2.5
  camera_latency_ms: 120
  bystanders: 4
  realtime_factor: 0
  duration_s: 60
service:
  listen: 0.0.0.0:6000
  unix_socket: /run/tether/tetherd.sock
  unix_socket_mode: 0640
  max_streams: 32
  fanout_threads: 5
  cpu_wakeup_latency_us: 0
  max_message_bytes: 1048576
  max_rate_hz_default: 20
  heartbeat_ms: 500
)");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_DOUBLE_EQ(c->fusion.gate_probability, 0.95);
  EXPECT_EQ(c->fusion.max_pairing_gap, absl::Milliseconds(80));
  EXPECT_FALSE(c->fusion.ranges_at_fused);
  EXPECT_FALSE(c->fusion.interpolate_ranges);
  EXPECT_EQ(c->simulator.seed, 18446744073709551615ull);
  EXPECT_EQ(c->simulator.scenario, "crossing");
  EXPECT_DOUBLE_EQ(c->simulator.uwb_rate_hz, 100);
  EXPECT_DOUBLE_EQ(c->simulator.camera_rate_hz, 30);
  EXPECT_DOUBLE_EQ(c->simulator.uwb_latency_s, 0.0025);
  EXPECT_DOUBLE_EQ(c->simulator.camera_latency_s, 0.12);
  EXPECT_EQ(c->simulator.bystanders, 4);
  EXPECT_DOUBLE_EQ(c->simulator.realtime_factor, 0);
  EXPECT_DOUBLE_EQ(c->simulator.duration_s, 60);
  EXPECT_EQ(c->service.listen, "0.0.0.0:6000");
  EXPECT_EQ(c->service.unix_socket, "/run/tether/tetherd.sock");
  EXPECT_EQ(DefaultConfig().service.unix_socket, "");
  EXPECT_EQ(c->service.unix_socket_mode, 0640u);
  EXPECT_EQ(DefaultConfig().service.unix_socket_mode, 0660u);
  EXPECT_EQ(c->service.max_streams, 32);
  EXPECT_EQ(c->service.fanout_threads, 5);
  EXPECT_EQ(DefaultConfig().service.fanout_threads, 3);
  EXPECT_EQ(c->service.cpu_wakeup_latency_us, 0);
  EXPECT_EQ(DefaultConfig().service.cpu_wakeup_latency_us, -1);  // the machine's policy
  EXPECT_EQ(c->service.max_message_bytes, 1048576);
  EXPECT_DOUBLE_EQ(c->service.max_rate_hz_default, 20);
  EXPECT_EQ(c->service.heartbeat, absl::Milliseconds(500));
}

TEST(ConfigTest, ManyProblemsReportedAtOnceWithLinesAndPaths) {
  const std::string yaml = R"(source: simulator
uwb:
  anchors:
    - id: generic
      x_m: 0
      y_m: -0.3
    - id: master
      x_m: 0
      y_m: 0.3
      sigma_m: -0.1
camera:
  hfov_deg: 200
  sigma_col_px: abc
simulator:
  uwb_rate_hz: 0
  bystandrs: 3
)";
  const std::vector<ConfigProblem> problems = Problems(yaml);
  EXPECT_THAT(problems,
              ElementsAre(Problem(10, 16, "uwb.anchors[1].sigma_m", "must be > 0, got -0.1"),
                          Problem(12, 13, "camera.hfov_deg", "must be in (0, 180), got 200"),
                          Problem(13, 17, "camera.sigma_col_px", "expected a number, got \"abc\""),
                          Problem(15, 16, "simulator.uwb_rate_hz", "must be > 0, got 0"),
                          Problem(16, 3, "simulator.bystandrs", "did you mean \"bystanders\"?")))
      << Describe(problems);

  const absl::StatusOr<TetherConfig> parsed = ParseConfig(yaml, "robot.yaml");
  ASSERT_FALSE(parsed.ok());
  EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument);
  const std::string message(parsed.status().message());
  EXPECT_THAT(message,
              HasSubstr("robot.yaml:10:16: uwb.anchors[1].sigma_m: must be > 0, got -0.1\n"));
  EXPECT_THAT(message, HasSubstr("robot.yaml:12:13: camera.hfov_deg: must be in (0, 180)"));
  EXPECT_THAT(message, HasSubstr("robot.yaml:16:3: simulator.bystandrs: unknown key"));
}

TEST(ConfigTest, CpuWakeupLatencyIsOffOrMicroseconds) {
  EXPECT_THAT(Problems("service:\n  cpu_wakeup_latency_us: -2\n"),
              ElementsAre(Problem(2, 26, "service.cpu_wakeup_latency_us",
                                  "must be in [-1, 1000000], got -2")));
  EXPECT_THAT(Problems("service:\n  cpu_wakeup_latency_us: 2000000\n"),
              ElementsAre(Problem(2, 26, "service.cpu_wakeup_latency_us",
                                  "must be in [-1, 1000000], got 2000000")));
  EXPECT_THAT(Problems("service:\n  cpu_wakeup_latency_us: 0.5\n"), SizeIs(1));
}

TEST(ConfigTest, SyntaxErrorHasItsLine) {
  const std::vector<ConfigProblem> problems =
      Problems("uwb:\n  baseline_sigma_m: 0.01\n  anchors: [a, b\n");
  ASSERT_THAT(problems, SizeIs(1));
  EXPECT_GE(problems[0].line, 3) << Describe(problems);
  EXPECT_THAT(problems[0].message, HasSubstr("YAML syntax error"));
  EXPECT_EQ(problems[0].path, "");

  const std::vector<ConfigProblem> tab = Problems("camera:\n\tbaseline_m: 0.1\n");
  ASSERT_THAT(tab, SizeIs(1));
  EXPECT_EQ(tab[0].line, 2) << Describe(tab);

  const absl::StatusOr<TetherConfig> c = ParseConfig("a: [1\n", "bad.yaml");
  ASSERT_FALSE(c.ok());
  EXPECT_THAT(std::string(c.status().message()), ::testing::StartsWith("bad.yaml:"));
  EXPECT_THAT(std::string(c.status().message()), HasSubstr(": YAML syntax error: "));
}

TEST(ConfigTest, UnknownKeys) {
  EXPECT_THAT(
      Problems("camra:\n  width: 640\n"),
      ElementsAre(Problem(1, 1, "camra", "unknown key \"camra\"; did you mean \"camera\"?")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0, sigma: 0.1}\n"
                       "    - {id: b, x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(3, 31, "uwb.anchors[0].sigma", "did you mean \"sigma_m\"?")));
  // Nothing close: list what is known.
  EXPECT_THAT(Problems("fusion:\n  colour: red\n"),
              ElementsAre(Problem(2, 3, "fusion.colour",
                                  "known keys here: gate_probability, max_pairing_gap_ms")));
  EXPECT_THAT(Problems("fusion:\n  gate_probability: 0.9\n  gate_probability: 0.8\n"),
              ElementsAre(Problem(3, 3, "fusion.gate_probability", "duplicate key")));
}

TEST(ConfigTest, TypeErrors) {
  EXPECT_THAT(Problems("camera: 5\n"),
              ElementsAre(Problem(1, 9, "camera", "expected a mapping, got \"5\"")));
  EXPECT_THAT(Problems("camera:\n  width: 640.5\n"),
              ElementsAre(Problem(2, 10, "camera.width", "expected an integer, got \"640.5\"")));
  EXPECT_THAT(
      Problems("camera:\n  baseline_m: \"0.1\"\n"),
      ElementsAre(Problem(2, 15, "camera.baseline_m", "expected a number, got the string")));
  EXPECT_THAT(
      Problems("camera:\n  baseline_m: [0.1]\n"),
      ElementsAre(Problem(2, 15, "camera.baseline_m", "expected a number, got a sequence")));
  EXPECT_THAT(Problems("camera:\n  baseline_m: .inf\n"),
              ElementsAre(Problem(2, 15, "camera.baseline_m", "must be a finite number")));
  EXPECT_THAT(Problems("uwb:\n  anchors: {id: a}\n"),
              ElementsAre(Problem(2, 12, "uwb.anchors", "expected a sequence, got a mapping")));
  EXPECT_THAT(Problems("source: camera\n"),
              ElementsAre(Problem(1, 9, "source", "expected one of simulator, replay, serial")));
  EXPECT_THAT(
      Problems("uwb:\n  obstruction: {policy: ignore}\n"),
      ElementsAre(Problem(2, 25, "uwb.obstruction.policy", "expected one of drop, inflate")));
  EXPECT_THAT(Problems("service: {max_streams: 99999999999}\n"),
              ElementsAre(Problem(1, 24, "service.max_streams",
                                  "must be in [-2147483648, 2147483647], got 99999999999")));
  EXPECT_THAT(Problems("simulator: {seed: -1}\n"),
              ElementsAre(Problem(1, 19, "simulator.seed", "expected an integer >= 0")));
  EXPECT_THAT(Problems("service: {listen: [a]}\n"),
              ElementsAre(Problem(1, 19, "service.listen", "expected a string")));
  EXPECT_THAT(Problems("- 1\n- 2\n"),
              ElementsAre(Problem(1, 1, "", "expected a mapping at the top level")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0,"
                       " offset: {table: [[1, 0.1], [2]]}}\n    - {id: b, x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(3, 58, "uwb.anchors[0].offset.table[1]", "expected a pair")));
}

TEST(ConfigTest, RangeErrors) {
  EXPECT_THAT(Problems("camera: {vfov_deg: 0}\n"),
              ElementsAre(Problem(1, 20, "camera.vfov_deg", "must be in (0, 180), got 0")));
  EXPECT_THAT(Problems("camera: {hfov_deg: 180}\n"),
              ElementsAre(Problem(1, 20, "camera.hfov_deg", "must be in (0, 180), got 180")));
  EXPECT_THAT(Problems("camera: {sigma_disparity_px: 0}\n"),
              ElementsAre(Problem(1, 30, "camera.sigma_disparity_px", "must be > 0")));
  EXPECT_THAT(
      Problems("camera: {min_depth_m: 5, max_depth_m: 4}\n"),
      ElementsAre(Problem(1, 39, "camera.max_depth_m", "must be greater than min_depth_m")));
  EXPECT_THAT(Problems("camera: {width: 0}\n"),
              ElementsAre(Problem(1, 17, "camera.width", "must be >= 1, got 0")));
  EXPECT_THAT(Problems("simulator: {camera_rate_hz: -15}\n"),
              ElementsAre(Problem(1, 29, "simulator.camera_rate_hz", "must be > 0, got -15")));
  EXPECT_THAT(Problems("fusion: {gate_probability: 1}\n"),
              ElementsAre(Problem(1, 28, "fusion.gate_probability", "must be in (0, 1), got 1")));
  EXPECT_THAT(Problems("uwb: {obstruction: {inflate_factor: 0.5}}\n"),
              ElementsAre(Problem(1, 37, "uwb.obstruction.inflate_factor", "must be >= 1")));
  EXPECT_THAT(Problems("uwb: {obstruction: {nlos_bias_m: -0.1}}\n"),
              ElementsAre(Problem(1, 34, "uwb.obstruction.nlos_bias_m", "must be >= 0")));
  EXPECT_THAT(Problems("uwb: {obstruction: {nlos_bias_sigma_m: 0}}\n"),
              ElementsAre(Problem(1, 40, "uwb.obstruction.nlos_bias_sigma_m", "must be > 0")));
  EXPECT_THAT(Problems("tracking: {range_bias_psd: -1}\n"),
              ElementsAre(Problem(1, 28, "tracking.range_bias_psd", "must be >= 0")));
  EXPECT_THAT(Problems("service: {heartbeat_ms: 0}\n"),
              ElementsAre(Problem(1, 25, "service.heartbeat_ms", "must be > 0")));
  EXPECT_THAT(Problems("service: {listen: localhost}\n"),
              ElementsAre(Problem(1, 19, "service.listen", "expected HOST:PORT")));
  EXPECT_THAT(Problems("service: {unix_socket: unix:/run/t.sock}\n"),
              ElementsAre(Problem(1, 24, "service.unix_socket", "without unix:")));
  EXPECT_THAT(Problems("service: {unix_socket: /" + std::string(110, 'x') + "}\n"),
              ElementsAre(Problem(1, 24, "service.unix_socket", "at most 107 characters")));
  EXPECT_THAT(Problems("service:\n  listen: unix:/run/t.sock\n  unix_socket: /run/t.sock\n"),
              ElementsAre(Problem(3, 16, "service.unix_socket", "is service.listen's socket")));
  EXPECT_THAT(Problems("service: {unix_socket_mode: 0680}\n"),
              ElementsAre(Problem(1, 29, "service.unix_socket_mode", "expected octal")));
  EXPECT_THAT(Problems("service: {unix_socket_mode: \"rw\"}\n"),
              ElementsAre(Problem(1, 29, "service.unix_socket_mode", "expected octal")));
  EXPECT_THAT(Problems("service: {unix_socket_mode: 01777}\n"),
              ElementsAre(Problem(1, 29, "service.unix_socket_mode", "expected octal")));
  EXPECT_THAT(Problems("service: {unix_socket_mode: 0460}\n"),
              ElementsAre(Problem(1, 29, "service.unix_socket_mode", "owner (tetherd) must keep")));
}

TEST(ConfigTest, AnchorProblems) {
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0}\n"),
              ElementsAre(Problem(3, 5, "uwb.anchors", "at least 2 anchors are required, got 1")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0}\n"
                       "    - {id: a, x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(4, 12, "uwb.anchors[1].id",
                                  "duplicate anchor id \"a\" (also uwb.anchors[0])")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0.3}\n"
                       "    - {id: b, x_m: 0, y_m: 0.3}\n"),
              ElementsAre(Problem(4, 7, "uwb.anchors[1]", "coincides with uwb.anchors[0]")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, y_m: 0}\n    - {x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(3, 7, "uwb.anchors[0].x_m", "missing required key \"x_m\""),
                          Problem(4, 7, "uwb.anchors[1].id", "missing required key \"id\"")));
  EXPECT_THAT(Problems("uwb:\n  anchors:\n    - {id: a, x_m: 0, y_m: 0,"
                       " offset: {table: [[2, 0.1], [1, 0.2]], polynomial: [0.1]}}\n"
                       "    - {id: b, x_m: 0, y_m: 1}\n"),
              ElementsAre(Problem(3, 47, "uwb.anchors[0].offset.table", "not both"),
                          Problem(3, 59, "uwb.anchors[0].offset.table[1][0]", "sorted")));
}

TEST(ConfigTest, ReplayNeedsAFile) {
  EXPECT_THAT(Problems("source: replay\n"),
              ElementsAre(Problem(1, 9, "replay.file", "missing required key \"file\"")));
  EXPECT_THAT(Problems("source: replay\nreplay: {}\n"),
              ElementsAre(Problem(2, 9, "replay.file", "missing required key \"file\"")));
  EXPECT_THAT(Problems("source: replay\nreplay: {file: x.tlog}\n"), IsEmpty());
}

TEST(ConfigTest, FormatProblem) {
  ConfigProblem p;
  p.line = 3;
  p.column = 7;
  p.path = "uwb.anchors[1].sigma_m";
  p.message = "must be > 0, got -0.1";
  EXPECT_EQ(FormatProblem(p, "f.yaml"),
            "f.yaml:3:7: uwb.anchors[1].sigma_m: must be > 0, got -0.1");
  p.line = 0;
  EXPECT_EQ(FormatProblem(p, "f.yaml"), "f.yaml: uwb.anchors[1].sigma_m: must be > 0, got -0.1");
  p.path = "";
  EXPECT_EQ(FormatProblem(p, "f.yaml"), "f.yaml: must be > 0, got -0.1");
}

TEST(ConfigTest, LoadConfigFile) {
  const absl::StatusOr<TetherConfig> missing = LoadConfigFile("/nonexistent/tether.yaml");
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing.status().message()), HasSubstr("/nonexistent/tether.yaml"));

  const std::string path = ::testing::TempDir() + "config_test_load.yaml";
  {
    std::ofstream out(path);
    out << "camera:\n  baseline_m: -1\n";
  }
  const absl::StatusOr<TetherConfig> bad = LoadConfigFile(path);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(std::string(bad.status().message()),
            path + ":2:15: camera.baseline_m: must be > 0, got -1");
  {
    std::ofstream out(path);
    out << "camera:\n  baseline_m: 0.05\n";
  }
  const absl::StatusOr<TetherConfig> good = LoadConfigFile(path);
  ASSERT_TRUE(good.ok()) << good.status();
  EXPECT_DOUBLE_EQ(good->camera.baseline_m, 0.05);
  EXPECT_EQ(good->source_file, path);
  std::remove(path.c_str());
}

TEST(ConfigTest, ExampleConfigsParseCleanly) {
  for (const char* name : {"simulator.yaml", "paper-hardware.yaml"}) {
    const std::string path = std::string(TETHER_SOURCE_DIR) + "/deploy/config/" + name;
    const absl::StatusOr<TetherConfig> c = LoadConfigFile(path);
    EXPECT_TRUE(c.ok()) << c.status();
  }
  const absl::StatusOr<TetherConfig> hw =
      LoadConfigFile(std::string(TETHER_SOURCE_DIR) + "/deploy/config/paper-hardware.yaml");
  ASSERT_TRUE(hw.ok()) << hw.status();
  EXPECT_EQ(hw->source, SourceKind::kSerial);
  ASSERT_THAT(hw->uwb.anchors, SizeIs(2));
  EXPECT_EQ(hw->uwb.anchors[0].id, "generic");
  EXPECT_EQ(hw->service.unix_socket, "/run/tether/tetherd.sock");
}

TEST(ConfigTest, PerceptionDefaults) {
  const PerceptionConfig p = DefaultConfig().perception;
  EXPECT_EQ(p.models_dir, "models");
  EXPECT_DOUBLE_EQ(p.rate_hz, 15.0);
  EXPECT_EQ(p.depth_window_px, 5);
  // The defaults need only what scripts/fetch-models gets (or no model).
  EXPECT_EQ(p.face_detector.kind, FaceDetectorKind::kRfb320);
  EXPECT_EQ(p.face_embedder.kind, FaceEmbedderKind::kArcFace);
  EXPECT_EQ(p.body_embedder.kind, BodyEmbedderKind::kHistogram);
  EXPECT_EQ(p.pose.kind, PoseEstimatorKind::kHog);
  EXPECT_EQ(p.face_detector.path, "");  // the kind's default file
  EXPECT_FALSE(p.face_detector.score_threshold.has_value());  // the kind's own
  EXPECT_EQ(p.face_detector.input_width, 640);
  EXPECT_EQ(p.face_detector.input_height, 384);
  EXPECT_DOUBLE_EQ(p.pose.heatmap_threshold, 0.3);
  EXPECT_EQ(p.pose.min_keypoints, 3);
}

TEST(ConfigTest, PerceptionValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
perception:
  models_dir: /opt/tether/models
  rate_hz: 10
  depth_window_px: 7
  face_detector:
    kind: yunet
    path: face_detection_yunet_2026may.onnx
    score_threshold: 0.7
    nms_iou_threshold: 0.4
    input_width: 864
    input_height: 480
  face_embedder: {kind: arcface, path: /abs/fr_feature.onnx}
  body_embedder: {kind: osnet, path: osnet_x0_25_msmt17.onnx}
  pose:
    kind: openpose
    path: tfpose.pb
    heatmap_threshold: 0.5
    paf_threshold: 0.1
    min_keypoints: 4
    hog_image_scale: 0.5
)");
  ASSERT_TRUE(c.ok()) << c.status();
  const PerceptionConfig& p = c->perception;
  EXPECT_EQ(p.models_dir, "/opt/tether/models");
  EXPECT_DOUBLE_EQ(p.rate_hz, 10);
  EXPECT_EQ(p.depth_window_px, 7);
  EXPECT_EQ(p.face_detector.kind, FaceDetectorKind::kYuNet);
  EXPECT_EQ(p.face_detector.path, "face_detection_yunet_2026may.onnx");
  EXPECT_EQ(p.face_detector.score_threshold, 0.7);
  EXPECT_DOUBLE_EQ(p.face_detector.nms_iou_threshold, 0.4);
  EXPECT_EQ(p.face_detector.input_width, 864);
  EXPECT_EQ(p.face_detector.input_height, 480);
  EXPECT_EQ(p.face_embedder.kind, FaceEmbedderKind::kArcFace);
  EXPECT_EQ(p.face_embedder.path, "/abs/fr_feature.onnx");
  EXPECT_EQ(p.body_embedder.kind, BodyEmbedderKind::kOsnet);
  EXPECT_EQ(p.pose.kind, PoseEstimatorKind::kOpenPose);
  EXPECT_EQ(p.pose.path, "tfpose.pb");
  EXPECT_DOUBLE_EQ(p.pose.heatmap_threshold, 0.5);
  EXPECT_DOUBLE_EQ(p.pose.paf_threshold, 0.1);
  EXPECT_EQ(p.pose.min_keypoints, 4);
  EXPECT_DOUBLE_EQ(p.pose.hog_image_scale, 0.5);

  const absl::StatusOr<TetherConfig> off = ParseConfig(
      "perception:\n  face_detector: {kind: none}\n  face_embedder: {kind: none}\n"
      "  body_embedder: {kind: histogram}\n  pose: {kind: hog}\n");
  ASSERT_TRUE(off.ok()) << off.status();
  EXPECT_EQ(off->perception.face_detector.kind, FaceDetectorKind::kNone);
  EXPECT_EQ(off->perception.body_embedder.kind, BodyEmbedderKind::kHistogram);
  EXPECT_EQ(off->perception.pose.kind, PoseEstimatorKind::kHog);
}

TEST(ConfigTest, PaperHardwareNamesTheStrongModels) {
  const absl::StatusOr<TetherConfig> hw =
      LoadConfigFile(std::string(TETHER_SOURCE_DIR) + "/deploy/config/paper-hardware.yaml");
  ASSERT_TRUE(hw.ok()) << hw.status();
  const PerceptionConfig& p = hw->perception;
  EXPECT_EQ(p.face_detector.kind, FaceDetectorKind::kYuNet);
  EXPECT_EQ(p.body_embedder.kind, BodyEmbedderKind::kOsnet);
  EXPECT_EQ(p.pose.kind, PoseEstimatorKind::kOpenPose);
  EXPECT_EQ(p.models_dir, "/var/lib/tether/models");
}

TEST(ConfigTest, PerceptionProblems) {
  EXPECT_THAT(Problems("perception: {face_detector: {kind: mtcnn}}\n"),
              ElementsAre(Problem(1, 36, "perception.face_detector.kind",
                                  "expected one of yunet, blazeface, rfb320, none")));
  EXPECT_THAT(Problems("perception: {face_detector: {input_width: 100}}\n"),
              ElementsAre(Problem(1, 43, "perception.face_detector.input_width",
                                  "must be a multiple of 32, got 100")));
  EXPECT_THAT(Problems("perception: {pose: {heatmap_threshold: 1.5}}\n"),
              ElementsAre(Problem(1, 40, "perception.pose.heatmap_threshold",
                                  "must be in (0, 1), got 1.5")));
  EXPECT_THAT(Problems("perception: {pose: {min_keypoints: 0}}\n"),
              ElementsAre(Problem(1, 36, "perception.pose.min_keypoints", "must be in [1, 18]")));
  EXPECT_THAT(Problems("perception: {rate_hz: 0}\n"),
              ElementsAre(Problem(1, 23, "perception.rate_hz", "must be > 0")));
  EXPECT_THAT(Problems("perception: {body_embeder: {kind: osnet}}\n"),
              ElementsAre(Problem(1, 14, "perception.body_embeder",
                                  "did you mean \"body_embedder\"?")));
  EXPECT_THAT(Problems("perception: {face_embedder: {kind: osnet}}\n"),
              ElementsAre(Problem(1, 36, "perception.face_embedder.kind",
                                  "expected one of arcface, none")));
}

TEST(ConfigTest, TrackingAndIdentityValuesRoundTrip) {
  const absl::StatusOr<TetherConfig> c = ParseConfig(R"(
tracking:
  motion_model: cv
  accel_psd: 0.5
  imm_steady_accel_psd: 0.07
  imm_manoeuvre_accel_psd: 3
  imm_standing: false
  imm_standing_position_psd: 0.0004
  imm_standing_sojourn_s: 6
  imm_standing_sojourn_prior_episodes: 2
  imm_standing_long_after_s: 0
  imm_standing_long_sojourn_s: 30
  imm_standing_reentered_out_of_view: false
  imm_smooth: false
  imm_smooth_accel_psd: 0.002
  imm_smooth_sojourn_s: 3
simulator:
  body_sway: false
identity:
  face_threshold: 0.4
  body_slope: 6
  accept_score: 0.9
  release_score: 0.6
  store_images: true
)");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_EQ(c->tracking.motion_model, MotionModel::kCv);
  EXPECT_DOUBLE_EQ(c->tracking.accel_psd, 0.5);
  EXPECT_DOUBLE_EQ(c->tracking.imm_steady_accel_psd, 0.07);
  EXPECT_DOUBLE_EQ(c->tracking.imm_manoeuvre_accel_psd, 3.0);
  EXPECT_FALSE(c->tracking.imm_standing);
  EXPECT_DOUBLE_EQ(c->tracking.imm_standing_position_psd, 0.0004);
  EXPECT_DOUBLE_EQ(c->tracking.imm_standing_sojourn_s, 6.0);
  EXPECT_DOUBLE_EQ(c->tracking.imm_standing_sojourn_prior_episodes, 2.0);
  EXPECT_DOUBLE_EQ(DefaultConfig().tracking.imm_standing_sojourn_prior_episodes, 0.0);
  EXPECT_DOUBLE_EQ(c->tracking.imm_standing_long_after_s, 0.0);
  EXPECT_DOUBLE_EQ(c->tracking.imm_standing_long_sojourn_s, 30.0);
  EXPECT_DOUBLE_EQ(DefaultConfig().tracking.imm_standing_long_after_s, 3.5);
  EXPECT_DOUBLE_EQ(DefaultConfig().tracking.imm_standing_long_sojourn_s, 24.0);
  EXPECT_FALSE(c->tracking.imm_standing_reentered_out_of_view);
  EXPECT_TRUE(DefaultConfig().tracking.imm_standing_reentered_out_of_view);
  EXPECT_FALSE(c->tracking.imm_smooth);
  EXPECT_DOUBLE_EQ(c->tracking.imm_smooth_accel_psd, 0.002);
  EXPECT_DOUBLE_EQ(c->tracking.imm_smooth_sojourn_s, 3.0);
  EXPECT_FALSE(c->simulator.body_sway);
  EXPECT_TRUE(DefaultConfig().tracking.imm_standing);
  EXPECT_TRUE(DefaultConfig().tracking.imm_smooth);
  EXPECT_TRUE(DefaultConfig().simulator.body_sway);
  EXPECT_THAT(Problems("tracking: {imm_smooth_accel_psd: -1}\n"),
              ElementsAre(Problem(1, 34, "tracking.imm_smooth_accel_psd", "must be > 0")));
  EXPECT_THAT(Problems("tracking: {imm_standing_position_psd: 0}\n"),
              ElementsAre(Problem(1, 39, "tracking.imm_standing_position_psd", "must be > 0")));
  EXPECT_THAT(Problems("tracking: {imm_standing_sojourn_prior_episodes: -1}\n"),
              ElementsAre(Problem(1, 49, "tracking.imm_standing_sojourn_prior_episodes",
                                  "must be >= 0")));
  EXPECT_THAT(Problems("tracking: {imm_standing_long_after_s: -2}\n"),
              ElementsAre(Problem(1, 39, "tracking.imm_standing_long_after_s", "must be >= 0")));
  EXPECT_THAT(Problems("tracking: {imm_standing_long_sojourn_s: 0}\n"),
              ElementsAre(Problem(1, 41, "tracking.imm_standing_long_sojourn_s", "must be > 0")));
  EXPECT_THAT(Problems("simulator: {body_sway: maybe}\n"),
              ElementsAre(Problem(1, 24, "simulator.body_sway", "expected true or false")));
  EXPECT_DOUBLE_EQ(c->identity.face_threshold, 0.4);
  EXPECT_DOUBLE_EQ(c->identity.body_slope, 6.0);
  EXPECT_DOUBLE_EQ(c->identity.accept_score, 0.9);
  EXPECT_DOUBLE_EQ(c->identity.release_score, 0.6);
  EXPECT_TRUE(c->identity.store_images);
  EXPECT_EQ(DefaultConfig().tracking.motion_model, MotionModel::kImm);
  EXPECT_FALSE(DefaultConfig().identity.store_images);
}

TEST(ConfigTest, IdentityProblems) {
  EXPECT_THAT(Problems("identity: {store_images: yes please}\n"),
              ElementsAre(Problem(1, 26, "identity.store_images", "expected true or false")));
  EXPECT_THAT(Problems("identity: {accept_score: 0.6, release_score: 0.7}\n"),
              ElementsAre(Problem(1, 11, "identity.release_score", "must be <= accept_score")));
  EXPECT_THAT(Problems("tracking: {motion_model: kalman}\n"),
              ElementsAre(Problem(1, 26, "tracking.motion_model", "expected one of")));
}

}  // namespace
}  // namespace tether::config
