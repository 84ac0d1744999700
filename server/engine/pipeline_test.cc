#include "server/engine/pipeline.h"

#include <cmath>
#include <vector>

#include "Eigen/Eigenvalues"
#include "gtest/gtest.h"
#include "server/models/camera.h"
#include "server/models/fusion.h"
#include "server/measurements/test_detections.h"

namespace tether {
namespace {

absl::Time T(int ms) { return absl::FromUnixMillis(1000000 + ms); }

config::TetherConfig Config() {
  config::TetherConfig c = config::DefaultConfig();
  return c;
}

// Exact ranges from the configured anchors to p_R.
UwbRanging Ranges(const config::TetherConfig& c, const Eigen::Vector2d& p_R, int ms) {
  UwbRanging r;
  r.capture_time = T(ms);
  for (const auto& a : c.uwb.anchors) {
    models::UwbRange range;
    range.range_m = (p_R - a.p_RA).norm();
    range.diagnostics.rx_power_dbm = -80;
    range.diagnostics.first_path_power_dbm = -82;
    r.ranges.push_back(range);
  }
  return r;
}

// A person at p_R seen by the camera (camera at the origin of R): a full view.
PersonDetection Person(const config::TetherConfig& c, const Eigen::Vector2d& p_R) {
  PersonDetection d = synthetic::PersonSeenAt(c.camera, p_R);
  EXPECT_EQ(d.keypoints.size(), 6u);
  return d;
}

PersonDetections Frame(const config::TetherConfig& c, std::vector<Eigen::Vector2d> people, int ms) {
  PersonDetections f;
  f.capture_time = T(ms);
  for (const auto& p : people) f.people.push_back(Person(c, p));
  return f;
}

void ExpectValidCovariance(const Eigen::Matrix2d& cov) {
  EXPECT_NEAR(cov(0, 1), cov(1, 0), 1e-12);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(cov);
  EXPECT_GT(es.eigenvalues().minCoeff(), 0.0);
}

TEST(PipelineTest, NoTargetWithoutOperator) {
  auto c = Config();
  Pipeline p(c);
  auto out = p.Process(Ranges(c, {3, 0.5}, 0));
  ASSERT_TRUE(out.target);
  EXPECT_EQ(out.target->state, TargetState::kNoTarget);
}

TEST(PipelineTest, FusesUwbWithTheAgreeingPersonAndShrinksBothAxes) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  const Eigen::Vector2d op(4.0, 0.8), bystander(2.5, -1.0);
  p.Process(Frame(c, {bystander, op}, 0));
  auto out = p.Process(Ranges(c, op, 10));
  ASSERT_TRUE(out.target);
  const TargetEstimate& e = *out.target;
  EXPECT_EQ(e.state, TargetState::kTracking);
  ASSERT_TRUE(e.position);
  EXPECT_LT((e.position->mean - op).norm(), 0.1);
  ASSERT_EQ(e.sources.size(), 2u);
  const auto& uwb = e.sources[0].estimate;
  const auto& cam = e.sources[1].estimate;
  EXPECT_LT((cam.mean - op).norm(), 0.2);  // the operator, not the bystander
  ExpectValidCovariance(e.position->cov);
  // Fused no larger than either input, in every direction.
  for (const auto* input : {&uwb.cov, &cam.cov}) {
    Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(*input - e.position->cov);
    EXPECT_GE(es.eigenvalues().minCoeff(), -1e-12);
  }
  EXPECT_EQ(e.operator_name, "operators/alice");
}

// fusion.ranges_at_fused picks the fusion: the camera fix with the ranges
// at the fused point (the default), or eq. 24-25 on the closed-form fix (the
// paper's, tether evaluate's reference). Same pairing and sources either way.
TEST(PipelineTest, FusionIsTheRangesAtTheFusedPointOrThePapersAsConfigured) {
  const Eigen::Vector2d op(4.0, 0.8);
  std::vector<Eigen::Vector2d> means;
  for (const bool ranges_at_fused : {true, false}) {
    auto c = Config();
    c.fusion.ranges_at_fused = ranges_at_fused;
    Pipeline p(c);
    p.SetTarget("operators/alice");
    p.Process(Frame(c, {op}, 0));
    UwbRanging r = Ranges(c, op, 10);
    r.ranges[0].range_m += 0.03;  // noise, so the two fusions differ
    r.ranges[1].range_m -= 0.02;
    auto out = p.Process(r);
    ASSERT_TRUE(out.target && out.target->position);
    const TargetEstimate& e = *out.target;
    ASSERT_EQ(e.sources.size(), 2u);
    ASSERT_TRUE(e.sources[1].used);
    const models::Gaussian2& uwb = e.sources[0].estimate;
    const models::Gaussian2& cam = e.sources[1].estimate;
    absl::StatusOr<models::Gaussian2> expected;
    if (ranges_at_fused) {
      std::vector<models::RangeObservation> observations;
      for (size_t i = 0; i < c.uwb.anchors.size(); ++i) {
        observations.push_back(
            {c.uwb.anchors[i].p_RA, r.ranges[i].range_m, c.uwb.anchors[i].sigma_m});
      }
      expected = models::FuseRanges(cam, observations, c.uwb.baseline_sigma_m);
    } else {
      const models::Gaussian2 pair[] = {uwb, cam};
      expected = models::Fuse(pair);
    }
    ASSERT_TRUE(expected.ok()) << expected.status();
    EXPECT_TRUE(e.position->mean.isApprox(expected->mean, 1e-12)) << ranges_at_fused;
    EXPECT_TRUE(e.position->cov.isApprox(expected->cov, 1e-12)) << ranges_at_fused;
    EXPECT_LT((e.position->mean - op).norm(), 0.1);
    means.push_back(e.position->mean);
  }
  ASSERT_EQ(means.size(), 2u);
  EXPECT_GT((means[0] - means[1]).norm(), 1e-3);  // the two are not the same fusion
}

// A person walking across the view at 1.5 m/s: the frame at 27 ms is fused
// with the ranges interpolated to 27 ms between the cycles at 20 and 40 ms
// (the ranges of the person where the camera saw them), and the estimate
// and its UWB source carry the frame's time. Off, or without the cycle
// before, the frame is fused with the 40 ms cycle's ranges at 40 ms.
TEST(PipelineTest, AFrameIsFusedWithTheRangesAtItsCaptureTime) {
  const auto at = [](int ms) { return Eigen::Vector2d(4.0, -0.5 + 1.5 * ms / 1000.0); };
  for (const bool interpolate : {true, false}) {
    auto c = Config();
    c.fusion.interpolate_ranges = interpolate;
    Pipeline p(c);
    p.SetTarget("operators/alice");
    p.Process(Ranges(c, at(20), 20));
    p.Process(Frame(c, {at(27)}, 27));
    const UwbRanging r40 = Ranges(c, at(40), 40);
    auto out = p.Process(r40);
    ASSERT_TRUE(out.target && out.target->position);
    const TargetEstimate& e = *out.target;
    ASSERT_EQ(e.sources.size(), 2u);
    ASSERT_TRUE(e.sources[1].used);
    EXPECT_EQ(e.measurement_time, T(interpolate ? 27 : 40));
    EXPECT_EQ(e.sources[0].measurement_time, e.measurement_time);
    EXPECT_EQ(e.sources[1].measurement_time, T(27));
    // The fusion of the camera fix with these ranges.
    std::vector<models::RangeObservation> observations;
    const UwbRanging r20 = Ranges(c, at(20), 20);
    for (size_t i = 0; i < c.uwb.anchors.size(); ++i) {
      const double range = interpolate ? 0.65 * r20.ranges[i].range_m + 0.35 * r40.ranges[i].range_m
                                       : r40.ranges[i].range_m;
      observations.push_back({c.uwb.anchors[i].p_RA, range, c.uwb.anchors[i].sigma_m});
    }
    auto expected =
        models::FuseRanges(e.sources[1].estimate, observations, c.uwb.baseline_sigma_m);
    ASSERT_TRUE(expected.ok()) << expected.status();
    EXPECT_TRUE(e.position->mean.isApprox(expected->mean, 1e-9)) << interpolate;
    EXPECT_TRUE(e.position->cov.isApprox(expected->cov, 1e-9)) << interpolate;
    // The UWB source is the closed-form fix of the same ranges.
    auto fix = models::SolveTwoAnchors(c.uwb, observations[0].range_m, observations[1].range_m,
                                       c.uwb.anchors[0].sigma_m, c.uwb.anchors[1].sigma_m);
    ASSERT_TRUE(fix.ok());
    EXPECT_TRUE(e.sources[0].estimate.mean.isApprox(fix->front.mean, 1e-9)) << interpolate;
    if (interpolate) {
      // Nearer where the person was at the frame than the 40 ms ranges put them.
      EXPECT_LT((e.sources[0].estimate.mean - at(27)).norm(), 0.005);
    }
  }
}

TEST(PipelineTest, AFrameWithoutTheCycleBeforeItIsFusedWithTheNextCycle) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  const Eigen::Vector2d op(4.0, 0.3);
  p.Process(Ranges(c, op, 0));  // more than 2 x max_pairing_gap before the next
  p.Process(Frame(c, {op}, 45));
  auto out = p.Process(Ranges(c, op, 50));
  ASSERT_TRUE(out.target && out.target->position);
  ASSERT_EQ(out.target->sources.size(), 2u);
  EXPECT_TRUE(out.target->sources[1].used);
  EXPECT_EQ(out.target->measurement_time, T(50));
}

TEST(PipelineTest, CameraResolvesTheMirrorBehindTheBaseline) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  const Eigen::Vector2d op(3.0, 1.0);
  p.Process(Frame(c, {op}, 0));
  auto out = p.Process(Ranges(c, op, 10));
  ASSERT_TRUE(out.target && out.target->position);
  EXPECT_GT(out.target->position->mean.x(), 0);
  // Out of view, the side nearest the last estimate is kept.
  const Eigen::Vector2d moved(2.9, 1.1);
  out = p.Process(Ranges(c, moved, 500));
  ASSERT_TRUE(out.target && out.target->position);
  EXPECT_EQ(out.target->state, TargetState::kUwbOnly);
  EXPECT_LT((out.target->position->mean - moved).norm(), 0.05);
}

TEST(PipelineTest, InconsistentCameraFixIsRejectedAndCounted) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  p.Process(Frame(c, {{5.0, -2.0}}, 0));  // someone else, far from the tag
  auto out = p.Process(Ranges(c, {2.0, 1.0}, 10));
  ASSERT_TRUE(out.target);
  EXPECT_EQ(out.target->state, TargetState::kUwbOnly);
  EXPECT_EQ(p.fusion_rejections(), 1u);
  ASSERT_EQ(out.target->sources.size(), 2u);
  EXPECT_FALSE(out.target->sources[1].used);
}

TEST(PipelineTest, BadRangesAreCountedNotFused) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  UwbRanging r = Ranges(c, {3, 0}, 0);
  r.ranges[0].range_m = std::nan("");
  EXPECT_FALSE(p.Process(r).target);
  r.ranges.pop_back();
  EXPECT_FALSE(p.Process(r).target);
  EXPECT_EQ(p.uwb_counters().errors, 2u);
}

TEST(PipelineTest, TracksAreCreatedConfirmedAndDeleted) {
  auto c = Config();
  Pipeline p(c);
  for (int i = 0; i < 4; ++i) p.Process(Frame(c, {{3.0, 0.5}, {5.0, -1.5}}, i * 66));
  auto tracks = p.Tracks();
  ASSERT_EQ(tracks.size(), 2u);
  for (const auto& t : tracks) EXPECT_EQ(t.status, TrackEstimate::Status::kConfirmed);
  auto out = p.Process(Frame(c, {}, 2000));
  int deleted = 0;
  for (const auto& t : out.track_changes) deleted += t.status == TrackEstimate::Status::kDeleted;
  EXPECT_EQ(deleted, 2);
  EXPECT_TRUE(p.Tracks().empty());
}

TEST(PipelineTest, CameraOnlyWhenUwbGoesQuiet) {
  auto c = Config();
  Pipeline p(c);
  p.SetTarget("operators/alice");
  const Eigen::Vector2d op(3.0, 0.2);
  p.Process(Frame(c, {op}, 0));
  ASSERT_TRUE(p.Process(Ranges(c, op, 10)).target);
  auto out = p.Process(Frame(c, {op + Eigen::Vector2d(0.05, 0)}, 500));
  ASSERT_TRUE(out.target);
  EXPECT_EQ(out.target->state, TargetState::kCameraOnly);
  out = p.Process(Frame(c, {}, 3000));
  ASSERT_TRUE(out.target);
  EXPECT_EQ(out.target->state, TargetState::kLost);
}

}  // namespace
}  // namespace tether
