#include "server/engine/engine.h"

#include "gtest/gtest.h"
#include "server/recording/recording.h"
#include "server/sim/simulator.h"

namespace tether {
namespace {

class CollectingObserver : public EngineObserver {
 public:
  void OnTarget(const TargetEstimate& e) override {
    absl::MutexLock lock(&mu_);
    targets_.push_back(e);
  }
  void OnTrackChanges(const std::vector<TrackEstimate>& c) override {
    absl::MutexLock lock(&mu_);
    track_changes_ += c.size();
  }
  std::vector<TargetEstimate> targets() {
    absl::MutexLock lock(&mu_);
    return targets_;
  }
  size_t track_changes() {
    absl::MutexLock lock(&mu_);
    return track_changes_;
  }

 private:
  absl::Mutex mu_;
  std::vector<TargetEstimate> targets_;
  size_t track_changes_ = 0;
};

config::TetherConfig SimConfig(double duration_s) {
  config::TetherConfig c = config::DefaultConfig();
  c.simulator.duration_s = duration_s;
  c.simulator.seed = 7;
  sim::CalibrateForSimulator(&c);
  return c;
}

// Runs a simulated engine as fast as possible to the end of the source.
std::vector<TargetEstimate> RunToEnd(std::unique_ptr<SourceInterface> source,
                                     const config::TetherConfig& c, const std::string& record,
                                     bool set_target) {
  EngineOptions options;
  options.speed = 0;
  options.record_path = record;
  const std::optional<TargetChange> op = source->SimulatedOperator();
  auto engine = Engine::Create(c, std::move(source), options);
  EXPECT_TRUE(engine.ok()) << engine.status();
  CollectingObserver observer;
  (*engine)->AddObserver(&observer);
  if (set_target) {
    EXPECT_TRUE(op.has_value());
    (*engine)->SetTarget(op->operator_name, op->face_templates, op->body_templates);
  }
  (*engine)->Start();
  (*engine)->WaitUntilFinished();
  (*engine)->Stop();
  return observer.targets();
}

TEST(EngineTest, SimulatorDrivesTheOperatorEstimate) {
  auto c = SimConfig(20);
  auto source = MakeSimulatorSource(c, absl::FromUnixSeconds(1700000000));
  ASSERT_TRUE(source.ok()) << source.status();
  auto targets = RunToEnd(std::move(*source), c, "", true);
  // 50 Hz UWB for 20 s: about 1000 estimates, in capture order.
  EXPECT_GT(targets.size(), 900u);
  int tracking = 0;
  for (size_t i = 1; i < targets.size(); ++i) {
    EXPECT_GE(targets[i].measurement_time, targets[i - 1].measurement_time);
    EXPECT_EQ(targets[i].sequence, targets[i - 1].sequence + 1);
    tracking += targets[i].state == TargetState::kTracking;
  }
  EXPECT_GT(tracking, 100) << "the camera should pair with UWB some of the time";
}

TEST(EngineTest, PerFramePipelineIsSelectable) {
  auto c = SimConfig(10);
  c.tracking.estimator = config::Estimator::kPerFrame;
  auto source = MakeSimulatorSource(c, absl::FromUnixSeconds(1700000000));
  ASSERT_TRUE(source.ok());
  auto targets = RunToEnd(std::move(*source), c, "", true);
  EXPECT_GT(targets.size(), 400u);
  int tracking = 0;
  for (const auto& t : targets) tracking += t.state == TargetState::kTracking;
  EXPECT_GT(tracking, 50);
}

TEST(EngineTest, StatusListsTheSensorsBeforeTheLoopRuns) {
  auto c = SimConfig(5);
  auto source = MakeSimulatorSource(c, absl::FromUnixSeconds(1700000000));
  ASSERT_TRUE(source.ok()) << source.status();
  auto engine = Engine::Create(c, std::move(*source), EngineOptions());
  ASSERT_TRUE(engine.ok()) << engine.status();
  // Not started: what a client asking right after start-up would see.
  const EngineStatus s = (*engine)->Status();
  EXPECT_EQ(s.source, "simulator");
  ASSERT_EQ(s.sensors.size(), 2u);
  EXPECT_EQ(s.sensors[0].id, "uwb");
  EXPECT_EQ(s.sensors[1].id, "camera");
  EXPECT_EQ(s.sensors[0].counters.measurements, 0u);
  EXPECT_EQ(s.estimates, 0u);
}

class ReplayTest : public ::testing::TestWithParam<config::Estimator> {};

TEST_P(ReplayTest, ReplayReproducesTheOutputsExactly) {
  auto c = SimConfig(15);
  c.tracking.estimator = GetParam();
  // Unique per instance: ctest runs the instances in parallel processes.
  const std::string tag = std::to_string(static_cast<int>(GetParam()));
  const std::string first = ::testing::TempDir() + "/first" + tag + ".tlog";
  const std::string second = ::testing::TempDir() + "/second" + tag + ".tlog";
  auto source = MakeSimulatorSource(c, absl::FromUnixSeconds(1700000000));
  ASSERT_TRUE(source.ok());
  auto original = RunToEnd(std::move(*source), c, first, true);

  auto replay = MakeReplaySource(first);
  ASSERT_TRUE(replay.ok()) << replay.status();
  auto replayed = RunToEnd(std::move(*replay), c, second, false);

  ASSERT_EQ(original.size(), replayed.size());
  ASSERT_GT(original.size(), 500u);
  for (size_t i = 0; i < original.size(); ++i) {
    const auto& a = original[i];
    const auto& b = replayed[i];
    ASSERT_EQ(a.sequence, b.sequence);
    ASSERT_EQ(a.measurement_time, b.measurement_time);
    ASSERT_EQ(a.state, b.state) << i;
    ASSERT_EQ(a.position.has_value(), b.position.has_value());
    if (a.position) {
      ASSERT_EQ(a.position->mean, b.position->mean) << i;  // bit for bit
      ASSERT_EQ(a.position->cov, b.position->cov) << i;
    }
  }
  // The recordings' outputs match too, record for record.
  auto ra = recording::ReadAll(first);
  auto rb = recording::ReadAll(second);
  ASSERT_TRUE(ra.ok() && rb.ok());
  std::vector<std::string> pa, pb;
  for (const auto& r : *ra) if (r.has_target_pose()) pa.push_back(r.target_pose().SerializeAsString());
  for (const auto& r : *rb) if (r.has_target_pose()) pb.push_back(r.target_pose().SerializeAsString());
  EXPECT_EQ(pa, pb);
  int truth = 0;
  for (const auto& r : *ra) truth += r.has_ground_truth();
  EXPECT_GT(truth, 100) << "simulation recordings carry the ground truth";
}

INSTANTIATE_TEST_SUITE_P(BothEstimators, ReplayTest,
                         ::testing::Values(config::Estimator::kTracker,
                                           config::Estimator::kPerFrame));

TEST(EngineTest, MissingRecordingIsAClearError) {
  auto s = MakeReplaySource("/nonexistent.tlog");
  EXPECT_EQ(s.status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace tether
