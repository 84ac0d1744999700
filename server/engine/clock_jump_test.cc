// Clock jumps: the sensors' time stamps step forward (+10 s) or back (-5 s),
// as when the host's wall clock is set while tetherd runs (an NTP step, a
// manual change, a replay spliced from two runs). The live drivers stamp with
// MonotonicWallClock, which never jumps, but recordings, the simulator (the
// wall clock) and other stampers can; the tracker must neither crash, nor
// produce NaN, nor stay stuck.
//
// The simulator gives the world and the measurements; a ClockInterface (a
// FakeClock that follows the simulated time and then jumps) re-stamps every
// measurement's capture time as a driver would, at capture. Measurements are
// fed in arrival order (camera frames ~100 ms after capture).
#include <cmath>
#include <map>
#include <optional>
#include <set>
#include <vector>

#include "Eigen/Eigenvalues"
#include "gtest/gtest.h"
#include "server/common/clock.h"
#include "server/sim/simulator.h"
#include "server/tracking/tracker.h"

namespace tether {
namespace {

using tracking::Tracker;

constexpr char kOperator[] = "operators/sim-operator";
const absl::Time kStart = absl::FromUnixSeconds(1700000000);

config::TetherConfig SimConfig(double duration_s) {
  config::TetherConfig c = config::DefaultConfig();
  c.simulator.scenario = "straight_walk";
  c.simulator.duration_s = duration_s;
  c.simulator.seed = 3;
  sim::CalibrateForSimulator(&c);
  return c;
}

// One measurement as the tracker gets it: stamped by the jumping clock; with
// the true (simulated) capture time for the ground truth.
struct Stamped {
  absl::Time true_capture;
  Measurement m;
};

// A driver's clock: reads the simulated time, plus `step` once the simulated
// time has reached `jump_at` (the wall clock was set then).
class JumpingClock {
 public:
  JumpingClock(absl::Time jump_at, absl::Duration step) : jump_at_(jump_at), step_(step) {}
  // The clock's reading at simulated time `t`.
  absl::Time At(absl::Time t) {
    clock_.Set(t >= jump_at_ ? t + step_ : t);
    return clock_.Now();
  }

 private:
  FakeClock clock_;
  const absl::Time jump_at_;
  const absl::Duration step_;
};

struct SimRun {
  std::unique_ptr<sim::Simulator> sim;
  std::vector<Stamped> inputs;  // arrival order
};

SimRun Simulate(const config::TetherConfig& c, JumpingClock* clock) {
  SimRun run;
  auto sim = sim::Simulator::Create(c, kStart);
  EXPECT_TRUE(sim.ok()) << sim.status();
  run.sim = std::move(*sim);
  std::vector<sim::SimEvent> events;
  run.sim->Step(run.sim->end_time(), &events);
  for (const sim::SimEvent& e : events) {
    std::visit(
        [&](const auto& p) {
          using T = std::decay_t<decltype(p)>;
          if constexpr (!std::is_same_v<T, GroundTruth>) {
            T stamped = p;
            stamped.capture_time = clock->At(p.capture_time);
            run.inputs.push_back({p.capture_time, Measurement(stamped)});
          }
        },
        e.payload);
  }
  return run;
}

void SetSimTarget(Tracker* t, const sim::Simulator& sim) {
  t->SetTarget(kOperator, {sim.FaceIdentity("operator")}, {sim.BodyIdentity("operator")});
}

// No NaN, no infinity, a symmetric positive definite covariance.
void ExpectSane(const TargetEstimate& e) {
  if (!e.position) return;
  ASSERT_TRUE(e.position->mean.allFinite()) << e.position->mean.transpose();
  ASSERT_TRUE(e.position->cov.allFinite()) << e.position->cov;
  ASSERT_LT(std::abs(e.position->cov(0, 1) - e.position->cov(1, 0)), 1e-9);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> es(e.position->cov);
  ASSERT_GT(es.eigenvalues().minCoeff(), 0.0) << e.position->cov;
  if (e.velocity) {
    ASSERT_TRUE(e.velocity->mean.allFinite());
    ASSERT_TRUE(e.velocity->cov.allFinite());
  }
}

bool Following(TargetState s) {
  return s == TargetState::kTracking || s == TargetState::kUwbOnly ||
         s == TargetState::kCameraOnly;
}

struct Output {
  absl::Time true_capture;
  TargetEstimate target;
};

// Feeds the inputs in arrival order; returns the target estimates.
std::vector<Output> Feed(Tracker* tracker, const SimRun& run,
                         std::vector<TrackEstimate>* changes = nullptr) {
  std::vector<Output> out;
  for (const Stamped& s : run.inputs) {
    tracking::TrackerOutput o = tracker->Process(s.m);
    if (o.target) {
      ExpectSane(*o.target);
      out.push_back({s.true_capture, *o.target});
    }
    if (changes) {
      for (auto& c : o.track_changes) changes->push_back(std::move(c));
    }
  }
  return out;
}

double Error(const sim::Simulator& sim, const Output& o) {
  const GroundTruth truth = sim.TruthAt(o.true_capture);
  return (truth.people[0].p_R - o.target.position->mean).norm();
}

// +1 per published estimate; `idle` estimates (Tracker::Idle) not in `outputs`.
void ExpectSequenceIncreases(const std::vector<Output>& outputs, uint64_t idle = 0) {
  ASSERT_FALSE(outputs.empty());
  for (size_t i = 1; i < outputs.size(); ++i) {
    ASSERT_GT(outputs[i].target.sequence, outputs[i - 1].target.sequence) << i;
  }
  EXPECT_EQ(outputs.back().target.sequence - outputs.front().target.sequence,
            outputs.size() - 1 + idle);
}

// After `from` (true time), the first following estimate comes within
// `within`, and from then on the estimate is close to the truth.
void ExpectRecovers(const sim::Simulator& sim, const std::vector<Output>& outputs,
                    absl::Time from, absl::Duration within) {
  std::optional<absl::Time> recovered;
  int after = 0, close = 0;
  for (const Output& o : outputs) {
    if (o.true_capture < from) continue;
    if (!recovered && Following(o.target.state) && o.target.position) {
      recovered = o.true_capture;
    }
    if (!recovered || !o.target.position || o.true_capture < *recovered + absl::Seconds(1)) {
      continue;
    }
    ++after;
    close += Error(sim, o) < 0.5;
  }
  ASSERT_TRUE(recovered.has_value()) << "never followed the operator again";
  EXPECT_LE(*recovered - from, within) << "tracking stayed stuck after the jump";
  ASSERT_GT(after, 100);
  EXPECT_GT(close, after * 9 / 10) << close << " of " << after << " within 0.5 m";
}

TEST(ClockJumpTest, ForwardJumpCoastsExpiresAndRecovers) {
  const config::TetherConfig c = SimConfig(25);
  const absl::Time jump_at = kStart + absl::Seconds(10);
  JumpingClock clock(jump_at, absl::Seconds(10));
  SimRun run = Simulate(c, &clock);

  Tracker tracker(c);
  SetSimTarget(&tracker, *run.sim);
  std::vector<Output> outputs;
  std::vector<TrackEstimate> changes;
  std::set<uint64_t> tracks_before;
  absl::Time last_stamp_before = absl::InfinitePast();
  size_t i = 0;
  // Up to the jump.
  for (; i < run.inputs.size() && run.inputs[i].true_capture < jump_at; ++i) {
    tracking::TrackerOutput o = tracker.Process(run.inputs[i].m);
    if (o.target) outputs.push_back({run.inputs[i].true_capture, *o.target});
    last_stamp_before = std::max(last_stamp_before, CaptureTime(run.inputs[i].m));
  }
  ASSERT_FALSE(outputs.empty());
  EXPECT_TRUE(Following(outputs.back().target.state));
  for (const TrackEstimate& t : tracker.Tracks()) tracks_before.insert(t.id);
  ASSERT_FALSE(tracks_before.empty());

  // Silence across the jump, as the engine's idle updates see it: a short
  // gap coasts, the 10 s the clock skipped lose the target. Idle changes no track.
  std::optional<TargetEstimate> idle = tracker.Idle(last_stamp_before + absl::Milliseconds(500));
  ASSERT_TRUE(idle.has_value());
  ExpectSane(*idle);
  EXPECT_EQ(idle->state, TargetState::kCoasting);
  idle = tracker.Idle(last_stamp_before + absl::Seconds(10));
  ASSERT_TRUE(idle.has_value());
  ExpectSane(*idle);
  EXPECT_EQ(idle->state, TargetState::kLost);
  EXPECT_EQ(tracker.Tracks().size(), tracks_before.size());

  // After the jump.
  for (; i < run.inputs.size(); ++i) {
    tracking::TrackerOutput o = tracker.Process(run.inputs[i].m);
    if (o.target) {
      ExpectSane(*o.target);
      outputs.push_back({run.inputs[i].true_capture, *o.target});
    }
    for (auto& ch : o.track_changes) changes.push_back(std::move(ch));
  }
  ExpectSequenceIncreases(outputs, /*idle=*/2);
  // Nothing that was tracked before survived 10 s unseen as a person other
  // than the operator: every such track was deleted (not left coasting).
  std::set<uint64_t> deleted;
  for (const TrackEstimate& ch : changes) {
    if (ch.status == TrackEstimate::Status::kDeleted) deleted.insert(ch.id);
  }
  std::set<uint64_t> live;
  for (const TrackEstimate& t : tracker.Tracks()) {
    live.insert(t.id);
    if (tracks_before.count(t.id) && !t.has_uwb) {
      ADD_FAILURE() << "tracks/" << t.id << " outlived the jump without a measurement";
    }
  }
  for (uint64_t id : tracks_before) {
    if (!live.count(id)) {
      EXPECT_TRUE(deleted.count(id)) << "tracks/" << id << " vanished unannounced";
    }
  }
  // Frames captured before the jump and arriving after it are too late
  // (the clock says 10 s before the newest); nothing else is.
  EXPECT_LE(tracker.counters().too_late, 3u);
  EXPECT_EQ(tracker.counters().clock_resets, 0u);
  ExpectRecovers(*run.sim, outputs, jump_at, absl::Seconds(1));
  // The estimates after the jump carry the new stamps.
  EXPECT_GE(outputs.back().target.measurement_time, kStart + absl::Seconds(30));
}

TEST(ClockJumpTest, BackwardJumpIsDetectedAndTrackingRestarts) {
  const config::TetherConfig c = SimConfig(25);
  const absl::Time jump_at = kStart + absl::Seconds(10);
  JumpingClock clock(jump_at, absl::Seconds(-5));
  SimRun run = Simulate(c, &clock);

  Tracker tracker(c);
  SetSimTarget(&tracker, *run.sim);
  std::vector<TrackEstimate> changes;
  const std::vector<Output> outputs = Feed(&tracker, run, &changes);
  ExpectSequenceIncreases(outputs);

  // The measurements from "the past" were counted, then recognised as a
  // step of the clock: one restart, not a stall until the clock catches up
  // (which would leave no estimate for ~4 s).
  EXPECT_GE(tracker.counters().too_late,
            static_cast<uint64_t>(Tracker::kClockStepBackCycles - 1));
  EXPECT_LE(tracker.counters().too_late, 20u);
  EXPECT_EQ(tracker.counters().clock_resets, 1u);
  std::optional<absl::Time> first_after;
  for (const Output& o : outputs) {
    if (o.true_capture >= jump_at) {
      first_after = o.true_capture;
      break;
    }
  }
  ASSERT_TRUE(first_after.has_value());
  EXPECT_LE(*first_after - jump_at, absl::Milliseconds(500)) << "no estimate after the jump";
  ExpectRecovers(*run.sim, outputs, jump_at, absl::Seconds(1));
  // The restart deleted the tracks of the old time base (subscribers hear it).
  int deletions = 0;
  for (const TrackEstimate& ch : changes) deletions += ch.status == TrackEstimate::Status::kDeleted;
  EXPECT_GE(deletions, 1);
  // Estimates after the restart are on the new (earlier) time base.
  EXPECT_LT(outputs.back().target.measurement_time, kStart + absl::Seconds(25));
}

// A genuinely late frame (perception stalled 1.5 s, beyond the 1 s history)
// is dropped and counted, and is not mistaken for a clock step.
TEST(ClockJumpTest, LateFramesAreDroppedNotMistakenForAClockStep) {
  const config::TetherConfig c = SimConfig(20);
  JumpingClock clock(absl::InfiniteFuture(), absl::ZeroDuration());
  SimRun run = Simulate(c, &clock);
  // Hold back 12 camera frames captured from t = 8 s (perception stalled),
  // delivered in a burst 1.5 s after the first: more in a row than a clock
  // step needs, but camera frames.
  std::vector<Stamped> held, reordered;
  bool released = false;
  for (const Stamped& s : run.inputs) {
    const bool camera = std::holds_alternative<PersonDetections>(s.m);
    if (!released && camera && held.size() < 12 && s.true_capture >= kStart + absl::Seconds(8)) {
      held.push_back(s);
      continue;
    }
    reordered.push_back(s);
    if (!released && held.size() == 12 &&
        s.true_capture >= held.front().true_capture + absl::Milliseconds(1900)) {
      reordered.insert(reordered.end(), held.begin(), held.end());
      released = true;
    }
  }
  ASSERT_TRUE(released);
  run.inputs = std::move(reordered);
  Tracker tracker(c);
  SetSimTarget(&tracker, *run.sim);
  const std::vector<Output> outputs = Feed(&tracker, run);
  ExpectSequenceIncreases(outputs);
  EXPECT_GE(tracker.counters().too_late, 10u);
  EXPECT_LE(tracker.counters().too_late, 12u);
  EXPECT_EQ(tracker.counters().clock_resets, 0u);
  ExpectRecovers(*run.sim, outputs, kStart, absl::Seconds(1));
}

// Odometry from a client whose clock is 10 s behind is too late, every
// sample of it, but is not the sensors' clock: no restart.
TEST(ClockJumpTest, OldOdometryDoesNotRestartTracking) {
  const config::TetherConfig c = SimConfig(15);
  JumpingClock clock(absl::InfiniteFuture(), absl::ZeroDuration());
  SimRun run = Simulate(c, &clock);
  Tracker tracker(c);
  SetSimTarget(&tracker, *run.sim);
  std::vector<Output> outputs;
  for (const Stamped& s : run.inputs) {
    if (s.true_capture >= kStart + absl::Seconds(5) &&
        s.true_capture < kStart + absl::Seconds(6)) {
      for (int k = 0; k < 3; ++k) {
        Odometry o;
        o.capture_time = s.true_capture - absl::Seconds(10);
        tracker.Process(o);
      }
    }
    tracking::TrackerOutput o = tracker.Process(s.m);
    if (o.target) outputs.push_back({s.true_capture, *o.target});
  }
  EXPECT_GT(tracker.counters().too_late, 50u);
  EXPECT_EQ(tracker.counters().clock_resets, 0u);
  ExpectRecovers(*run.sim, outputs, kStart, absl::Seconds(1));
}

}  // namespace
}  // namespace tether
