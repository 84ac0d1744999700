#include "server/sim/simulator.h"

#include <cmath>
#include <cstring>
#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sim/random.h"

namespace tether::sim {
namespace {

using ::testing::HasSubstr;

// ---- Helpers ------------------------------------------------------------------

absl::Time Start() { return absl::FromUnixSeconds(1'700'000'000); }

config::TetherConfig MakeConfig(const std::string& scenario, int bystanders, uint64_t seed = 7) {
  config::TetherConfig config;
  config.uwb = models::UwbConfig::PaperDefault();
  config.camera = models::CameraConfig::PaperDefault();
  config.simulator.scenario = scenario;
  config.simulator.bystanders = bystanders;
  config.simulator.seed = seed;
  return config;
}

std::unique_ptr<Simulator> MakeSim(const config::TetherConfig& config,
                                   const SimulatorOptions& options = SimulatorOptions()) {
  auto sim = Simulator::Create(config, Start(), options);
  EXPECT_TRUE(sim.ok()) << sim.status();
  return sim.ok() ? *std::move(sim) : nullptr;
}

std::vector<SimEvent> RunFor(Simulator* sim, double seconds) {
  std::vector<SimEvent> events;
  sim->Step(Start() + absl::Seconds(seconds), &events);
  return events;
}

template <typename T>
std::vector<std::pair<absl::Time, T>> Select(const std::vector<SimEvent>& events) {
  std::vector<std::pair<absl::Time, T>> out;
  for (const SimEvent& e : events) {
    if (const T* p = std::get_if<T>(&e.payload)) out.push_back({e.available_time, *p});
  }
  return out;
}

// Exact bytes of an event, to compare runs bit for bit.
class Bytes {
 public:
  template <typename T>
  void Pod(const T& v) {
    char buf[sizeof(T)];
    std::memcpy(buf, &v, sizeof(T));
    s_.append(buf, sizeof(T));
  }
  void Time(absl::Time t) { Pod(absl::ToUnixNanos(t)); }
  template <typename Derived>
  void Mat(const Eigen::MatrixBase<Derived>& m) {
    for (Eigen::Index i = 0; i < m.size(); ++i) Pod(static_cast<double>(m(i)));
  }
  void Str(const std::string& s) {
    Pod(s.size());
    s_ += s;
  }
  void Floats(const std::vector<float>& v) {
    Pod(v.size());
    for (float f : v) Pod(f);
  }
  void Opt(const std::optional<double>& v) {
    Pod(v.has_value());
    if (v) Pod(*v);
  }
  const std::string& str() const { return s_; }

 private:
  std::string s_;
};

std::string Serialize(const SimEvent& e) {
  Bytes b;
  b.Time(e.available_time);
  b.Pod(e.payload.index());
  if (const auto* u = std::get_if<UwbRanging>(&e.payload)) {
    b.Time(u->capture_time);
    b.Str(u->sensor_id);
    b.Pod(u->sequence);
    for (const models::UwbRange& r : u->ranges) {
      b.Pod(r.range_m);
      b.Opt(r.diagnostics.rx_power_dbm);
      b.Opt(r.diagnostics.first_path_power_dbm);
      b.Opt(r.diagnostics.cir_rise_time_ns);
      b.Opt(r.diagnostics.cir_kurtosis);
    }
  } else if (const auto* d = std::get_if<PersonDetections>(&e.payload)) {
    b.Time(d->capture_time);
    b.Str(d->sensor_id);
    b.Pod(d->frame);
    for (const PersonDetection& p : d->people) {
      for (const Keypoint& k : p.keypoints) {
        b.Pod(k.part);
        b.Pod(k.score);
        b.Mat(k.measurement.pixel);
        b.Pod(k.measurement.depth_m);
        b.Mat(k.measurement.pixel_cov);
      }
      b.Mat(p.box_px);
      b.Pod(p.score);
      b.Floats(p.face_embedding);
      b.Floats(p.body_embedding);
    }
  } else if (const auto* o = std::get_if<Odometry>(&e.payload)) {
    b.Time(o->capture_time);
    b.Mat(o->p_OR);
    b.Pod(o->yaw_rad);
    b.Mat(o->v_R);
    b.Pod(o->yaw_rate_radps);
  } else if (const auto* g = std::get_if<GroundTruth>(&e.payload)) {
    b.Time(g->time);
    for (const GroundTruth::Person& p : g->people) {
      b.Str(p.id);
      b.Pod(p.is_operator);
      b.Mat(p.p_R);
      b.Mat(p.v_R);
      b.Pod(p.yaw_rad);
    }
    b.Mat(g->p_OR);
    b.Pod(g->robot_yaw_rad);
  }
  return b.str();
}

std::vector<std::string> SerializeAll(const std::vector<SimEvent>& events) {
  std::vector<std::string> out;
  for (const SimEvent& e : events) out.push_back(Serialize(e));
  return out;
}

double Dot(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0.0;
  for (size_t i = 0; i < a.size(); ++i) s += static_cast<double>(a[i]) * b[i];
  return s;
}

// Which simulated person a detection shows: the best body-embedding match.
int WhoIs(const Simulator& sim, const PersonDetection& d) {
  const std::vector<std::string> ids = sim.PersonIds();
  int best = -1;
  double best_cos = -2.0;
  for (size_t i = 0; i < ids.size(); ++i) {
    const double c = Dot(d.body_embedding, sim.BodyIdentity(ids[i]));
    if (c > best_cos) {
      best_cos = c;
      best = static_cast<int>(i);
    }
  }
  return best;
}

struct Stats {
  double n = 0, sum = 0, sum2 = 0;
  void Add(double x) {
    ++n;
    sum += x;
    sum2 += x * x;
  }
  double mean() const { return sum / n; }
  double stddev() const { return std::sqrt(std::max(sum2 / n - mean() * mean(), 0.0) * n / (n - 1)); }
};

Eigen::Vector3d AxisPoint(const config::TetherConfig& config, const Eigen::Vector2d& p_R) {
  return Eigen::Vector3d(p_R.x(), p_R.y(), config.camera.X_RC.translation().z());
}

// ---- Creation and identities -------------------------------------------------------

// NextAvailableTime says exactly when Step will next have something: nothing
// just before it, at least one event at it; the end of a bounded run ends it.
TEST(SimulatorTest, NextAvailableTimeIsWhenTheNextEventIsDue) {
  config::TetherConfig config = MakeConfig("default", 2);
  config.simulator.duration_s = 2.0;
  std::unique_ptr<Simulator> sim = MakeSim(config);
  ASSERT_NE(sim, nullptr);
  std::vector<SimEvent> events;
  absl::Time last = Start();
  for (int k = 0; k < 300; ++k) {
    const absl::Time next = sim->NextAvailableTime();
    if (next == absl::InfiniteFuture()) break;
    ASSERT_GE(next, last);
    events.clear();
    sim->Step(next - absl::Nanoseconds(1), &events);
    EXPECT_TRUE(events.empty()) << k;
    sim->Step(next, &events);
    ASSERT_FALSE(events.empty()) << k;
    for (const SimEvent& e : events) EXPECT_EQ(e.available_time, next);
    last = next;
  }
  // Stepped to the end, nothing is due any more.
  events.clear();
  sim->Step(Start() + absl::Seconds(10), &events);
  EXPECT_EQ(sim->NextAvailableTime(), absl::InfiniteFuture());
}

TEST(SimulatorTest, RejectsBadConfiguration) {
  auto config = MakeConfig("nowhere", 1);
  auto sim = Simulator::Create(config, Start());
  ASSERT_FALSE(sim.ok());
  EXPECT_EQ(sim.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(sim.status().message(), HasSubstr("default"));

  config = MakeConfig("default", 1);
  config.simulator.uwb_rate_hz = 0.0;
  sim = Simulator::Create(config, Start());
  ASSERT_FALSE(sim.ok());
  EXPECT_THAT(sim.status().message(), HasSubstr("simulator.uwb_rate_hz"));

  config = MakeConfig("default", 1);
  config.simulator.camera_latency_s = -0.1;
  EXPECT_THAT(Simulator::Create(config, Start()).status().message(),
              HasSubstr("simulator.camera_latency_s"));

  config = MakeConfig("default", 1);
  config.simulator.uwb_latency_s = -0.001;
  EXPECT_THAT(Simulator::Create(config, Start()).status().message(),
              HasSubstr("simulator.uwb_latency_s"));

  config = MakeConfig("default", 1);
  config.uwb.anchors.clear();
  EXPECT_THAT(Simulator::Create(config, Start()).status().message(), HasSubstr("uwb.anchors"));

  SimulatorOptions options;
  options.true_range_offsets.resize(3);
  EXPECT_THAT(Simulator::Create(MakeConfig("default", 1), Start(), options).status().message(),
              HasSubstr("true_range_offsets"));
}

TEST(SimulatorTest, IdentitiesAreUnitNormAndDistinct) {
  auto sim = MakeSim(MakeConfig("default", 3));
  ASSERT_NE(sim, nullptr);
  EXPECT_THAT(sim->PersonIds(),
              ::testing::ElementsAre("operator", "bystander-1", "bystander-2", "bystander-3"));
  for (const std::string& a : sim->PersonIds()) {
    ASSERT_EQ(sim->FaceIdentity(a).size(), static_cast<size_t>(kEmbeddingDim));
    ASSERT_EQ(sim->BodyIdentity(a).size(), static_cast<size_t>(kEmbeddingDim));
    EXPECT_NEAR(Dot(sim->FaceIdentity(a), sim->FaceIdentity(a)), 1.0, 1e-5);
    EXPECT_NEAR(Dot(sim->BodyIdentity(a), sim->BodyIdentity(a)), 1.0, 1e-5);
    EXPECT_LT(std::abs(Dot(sim->FaceIdentity(a), sim->BodyIdentity(a))), 0.2);
    for (const std::string& b : sim->PersonIds()) {
      if (a == b) continue;
      EXPECT_LT(std::abs(Dot(sim->FaceIdentity(a), sim->FaceIdentity(b))), 0.2);
      EXPECT_LT(std::abs(Dot(sim->BodyIdentity(a), sim->BodyIdentity(b))), 0.2);
    }
  }
  EXPECT_TRUE(sim->FaceIdentity("nobody").empty());
  // The operator's identity depends on the seed only, not on the scene.
  auto other = MakeSim(MakeConfig("behind", 0));
  EXPECT_EQ(other->FaceIdentity("operator"), sim->FaceIdentity("operator"));
}

// ---- Determinism, slicing, timing --------------------------------------------------

TEST(SimulatorTest, SameSeedGivesIdenticalEventsAndOtherSeedsDiffer) {
  for (const std::string scenario : {"default", "moving_robot"}) {
    SCOPED_TRACE(scenario);
    auto a = MakeSim(MakeConfig(scenario, 2, 99));
    auto b = MakeSim(MakeConfig(scenario, 2, 99));
    auto c = MakeSim(MakeConfig(scenario, 2, 100));
    const auto ea = SerializeAll(RunFor(a.get(), 20.0));
    const auto eb = SerializeAll(RunFor(b.get(), 20.0));
    const auto ec = SerializeAll(RunFor(c.get(), 20.0));
    ASSERT_GT(ea.size(), 1000u);
    EXPECT_TRUE(ea == eb);
    EXPECT_FALSE(ea == ec);
  }
}

TEST(SimulatorTest, SlicedSteppingEqualsOneBigStep) {
  for (const std::string scenario : {"crossing", "moving_robot", "obstruction"}) {
    SCOPED_TRACE(scenario);
    auto whole = MakeSim(MakeConfig(scenario, 2, 5));
    auto sliced = MakeSim(MakeConfig(scenario, 2, 5));
    const auto expected = SerializeAll(RunFor(whole.get(), 30.0));
    std::vector<SimEvent> events;
    Rng slices(123);
    absl::Time t = Start();
    while (t < Start() + absl::Seconds(30)) {
      // Irregular slices: zero, sub-millisecond, several seconds, and stepping backwards.
      const double r = slices.Uniform();
      if (r < 0.1) {
        sliced->Step(t - absl::Milliseconds(50), &events);
      } else if (r < 0.2) {
        sliced->Step(t, &events);
      } else {
        t = std::min(t + absl::Microseconds(static_cast<int64_t>(slices.Uniform(1, 2e6))),
                     Start() + absl::Seconds(30));
        sliced->Step(t, &events);
      }
    }
    EXPECT_EQ(sliced->now(), Start() + absl::Seconds(30));
    const auto got = SerializeAll(events);
    ASSERT_EQ(got.size(), expected.size());
    for (size_t i = 0; i < got.size(); ++i) ASSERT_EQ(got[i], expected[i]) << "event " << i;
  }
}

TEST(SimulatorTest, RatesWithinOnePercentOverAMinute) {
  for (const auto& [uwb_hz, camera_hz] : {std::pair{50.0, 15.0}, std::pair{100.0, 30.0}}) {
    auto config = MakeConfig("moving_robot", 1);
    config.simulator.uwb_rate_hz = uwb_hz;
    config.simulator.camera_rate_hz = camera_hz;
    auto sim = MakeSim(config);
    const auto events = RunFor(sim.get(), 60.0);
    const double n_uwb = static_cast<double>(Select<UwbRanging>(events).size());
    const double n_cam = static_cast<double>(Select<PersonDetections>(events).size());
    const double n_gt = static_cast<double>(Select<GroundTruth>(events).size());
    const double n_odo = static_cast<double>(Select<Odometry>(events).size());
    EXPECT_NEAR(n_uwb / 60.0, uwb_hz, 0.01 * uwb_hz);
    EXPECT_NEAR(n_cam / 60.0, camera_hz, 0.01 * camera_hz);
    EXPECT_NEAR(n_gt / 60.0, camera_hz, 0.01 * camera_hz);
    EXPECT_NEAR(n_odo / 60.0, kOdometryRateHz, 0.01 * kOdometryRateHz);
  }
  // Ground truth at the UWB rate on request; no odometry for a static robot.
  SimulatorOptions options;
  options.ground_truth_every_uwb_cycle = true;
  auto sim = MakeSim(MakeConfig("default", 1), options);
  const auto events = RunFor(sim.get(), 10.0);
  EXPECT_EQ(Select<GroundTruth>(events).size(), Select<UwbRanging>(events).size() + 1);
  EXPECT_TRUE(Select<Odometry>(events).empty());
}

TEST(SimulatorTest, EventsAreOrderedWithSensorLatencies) {
  auto config = MakeConfig("moving_robot", 2);
  config.simulator.camera_latency_s = 0.12;
  auto sim = MakeSim(config);
  const auto events = RunFor(sim.get(), 20.0);
  uint64_t expected_sequence = 0, expected_frame = 0;
  for (size_t i = 0; i < events.size(); ++i) {
    const SimEvent& e = events[i];
    if (i > 0) {
      ASSERT_LE(events[i - 1].available_time, e.available_time);
    }
    ASSERT_LE(e.available_time, Start() + absl::Seconds(20));
    const absl::Duration latency = e.available_time - CaptureTime(e);
    if (const auto* u = std::get_if<UwbRanging>(&e.payload)) {
      EXPECT_EQ(latency, absl::Milliseconds(5));
      EXPECT_EQ(u->sequence, expected_sequence++);
      EXPECT_EQ(u->ranges.size(), 2u);
      EXPECT_EQ(u->sensor_id, "uwb");
    } else if (const auto* d = std::get_if<PersonDetections>(&e.payload)) {
      EXPECT_EQ(latency, absl::Milliseconds(120));
      EXPECT_EQ(d->frame, expected_frame++);
    } else {
      EXPECT_EQ(latency, absl::ZeroDuration());
    }
  }
  // Capture times are exact multiples of the period.
  const auto uwb = Select<UwbRanging>(events);
  EXPECT_EQ(uwb[0].second.capture_time, Start());
  EXPECT_EQ(uwb[100].second.capture_time, Start() + absl::Seconds(2));
  const auto cams = Select<PersonDetections>(events);
  EXPECT_EQ(cams[15].second.capture_time, Start() + absl::Seconds(1));
}

TEST(SimulatorTest, UwbLatencyComesFromTheConfig) {
  for (const double latency_s : {0.0, 0.0125}) {
    auto config = MakeConfig("default", 1);
    config.simulator.uwb_latency_s = latency_s;
    auto sim = MakeSim(config);
    const auto events = RunFor(sim.get(), 2.0);
    int uwb = 0;
    for (const SimEvent& e : events) {
      if (!std::holds_alternative<UwbRanging>(e.payload)) continue;
      ++uwb;
      EXPECT_EQ(e.available_time - CaptureTime(e), absl::Seconds(latency_s)) << latency_s;
    }
    EXPECT_GT(uwb, 50) << latency_s;
  }
}

TEST(SimulatorTest, DurationIsHonoured) {
  auto config = MakeConfig("default", 2);
  config.simulator.duration_s = 10.0;
  auto sim = MakeSim(config);
  EXPECT_EQ(sim->end_time(), Start() + absl::Seconds(10));
  EXPECT_FALSE(sim->finished());
  std::vector<SimEvent> events;
  sim->Step(Start() + absl::Seconds(100), &events);
  EXPECT_TRUE(sim->finished());
  ASSERT_FALSE(events.empty());
  for (const SimEvent& e : events) EXPECT_LE(e.available_time, Start() + absl::Seconds(10));
  EXPECT_GE(events.back().available_time, Start() + absl::Seconds(10) - absl::Milliseconds(20));
  const size_t n = events.size();
  sim->Step(absl::InfiniteFuture(), &events);
  EXPECT_EQ(events.size(), n);
  // An endless run ignores an infinite until instead of running forever.
  auto endless = MakeSim(MakeConfig("default", 2));
  std::vector<SimEvent> none;
  endless->Step(absl::InfiniteFuture(), &none);
  EXPECT_TRUE(none.empty());
  EXPECT_FALSE(endless->finished());
}

// ---- UWB -------------------------------------------------------------------------------

TEST(SimulatorTest, TrueOffsetsFollowTheDocumentedModels) {
  auto sim = MakeSim(MakeConfig("default", 0));
  // offset(m) = c0 + c1 m  =>  m = (d + c0) / (1 - c1).
  EXPECT_NEAR(sim->TrueMeasuredRange(0, 4.0), (4.0 + 0.02) / (1.0 - 0.004), 1e-12);
  EXPECT_NEAR(sim->TrueMeasuredRange(1, 4.0), (4.0 - 0.01) / (1.0 - 0.006), 1e-12);
  // A configured offset model is the truth, so the service's correction cancels it.
  auto config = MakeConfig("default", 0);
  config.uwb.anchors[0].offset.table = {{1.0, 0.05}, {10.0, 0.14}};
  sim = MakeSim(config);
  const double m = sim->TrueMeasuredRange(0, 5.0);
  EXPECT_NEAR(m - config.uwb.anchors[0].offset.Offset(m), 5.0, 1e-12);
  EXPECT_NEAR(sim->TrueMeasuredRange(1, 4.0), (4.0 - 0.01) / (1.0 - 0.006), 1e-12);
}

TEST(SimulatorTest, LineOfSightRangeNoiseMatchesSigma) {
  auto config = MakeConfig("straight_walk", 0);
  config.uwb.anchors[1].sigma_m = 0.08;
  auto sim = MakeSim(config);
  const auto events = RunFor(sim.get(), 120.0);
  std::vector<Stats> residual(2), raw(2);
  for (const auto& [available, m] : Select<UwbRanging>(events)) {
    const GroundTruth truth = sim->TruthAt(m.capture_time);
    for (int i = 0; i < 2; ++i) {
      const double d = (truth.people[0].p_R - config.uwb.anchors[i].p_RA).norm();
      residual[i].Add(m.ranges[i].range_m - sim->TrueMeasuredRange(i, d));
      raw[i].Add(m.ranges[i].range_m - d);
      const double rx = *m.ranges[i].diagnostics.rx_power_dbm;
      const double gap = rx - *m.ranges[i].diagnostics.first_path_power_dbm;
      EXPECT_GE(rx, -81.0);
      EXPECT_LE(rx, -79.0);
      EXPECT_GE(gap, 1.5);
      EXPECT_LE(gap, 2.5);
    }
  }
  ASSERT_GT(residual[0].n, 5000);
  for (int i = 0; i < 2; ++i) {
    const double sigma = config.uwb.anchors[i].sigma_m;
    EXPECT_NEAR(residual[i].mean(), 0.0, 4.0 * sigma / std::sqrt(residual[i].n));
    EXPECT_NEAR(residual[i].stddev(), sigma, 0.1 * sigma);
  }
  // The raw error shows the systematic offsets (generic > 0; the two differ).
  EXPECT_GT(raw[0].mean(), 0.02);
  EXPECT_LT(raw[1].mean(), raw[0].mean());
}

// Whether any bystander's body disc crosses the anchor->tag segment.
bool GeometricallyBlocked(const GroundTruth& truth, const Eigen::Vector2d& anchor, double radius) {
  const Eigen::Vector2d tag = truth.people[0].p_R;
  for (size_t j = 1; j < truth.people.size(); ++j) {
    const Eigen::Vector2d c = truth.people[j].p_R;
    const Eigen::Vector2d ab = tag - anchor;
    const double u = std::clamp((c - anchor).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
    if ((anchor + u * ab - c).norm() < radius) return true;
  }
  return false;
}

TEST(SimulatorTest, CrossingBystandersCauseBiasedObstructedEpisodes) {
  auto config = MakeConfig("crossing", 2);
  auto sim = MakeSim(config);
  const auto events = RunFor(sim.get(), 120.0);
  Stats nlos_residual, los_residual;
  int episodes = 0;
  std::vector<bool> was_blocked(2, false);
  for (const auto& [available, m] : Select<UwbRanging>(events)) {
    const GroundTruth truth = sim->TruthAt(m.capture_time);
    for (int i = 0; i < 2; ++i) {
      const models::UwbRange& r = m.ranges[i];
      const double gap = *r.diagnostics.rx_power_dbm - *r.diagnostics.first_path_power_dbm;
      const bool flagged = gap > 6.0;
      ASSERT_EQ(flagged, GeometricallyBlocked(truth, config.uwb.anchors[i].p_RA, 0.25))
          << absl::FormatTime(m.capture_time);
      if (flagged) {
        EXPECT_GE(gap, 10.0);
        EXPECT_LE(gap, 15.0);
      }
      const double d = (truth.people[0].p_R - config.uwb.anchors[i].p_RA).norm();
      (flagged ? nlos_residual : los_residual).Add(r.range_m - sim->TrueMeasuredRange(i, d));
      if (flagged && !was_blocked[i]) ++episodes;
      was_blocked[i] = flagged;
    }
  }
  EXPECT_GE(episodes, 8);
  ASSERT_GT(nlos_residual.n, 50);
  // The bias is uniform in [0.1, 0.5] per episode: positive, inside the band.
  EXPECT_GT(nlos_residual.mean(), 0.1);
  EXPECT_LT(nlos_residual.mean(), 0.5);
  EXPECT_GT(nlos_residual.stddev(), 2.0 * 0.05);  // noisier than in line of sight
  EXPECT_NEAR(los_residual.mean(), 0.0, 0.005);
}

TEST(SimulatorTest, NoObstructionWithoutBystanders) {
  for (const std::string scenario : {"crossing", "obstruction", "behind", "moving_robot"}) {
    SCOPED_TRACE(scenario);
    auto sim = MakeSim(MakeConfig(scenario, 0));
    for (const auto& [available, m] : Select<UwbRanging>(RunFor(sim.get(), 60.0))) {
      for (const models::UwbRange& r : m.ranges) {
        ASSERT_LT(*r.diagnostics.rx_power_dbm - *r.diagnostics.first_path_power_dbm, 6.0);
      }
    }
  }
}

TEST(SimulatorTest, ObstructionScenarioHasLongEpisodes) {
  auto sim = MakeSim(MakeConfig("obstruction", 2));
  double longest_s = 0.0, current_s = 0.0, obstructed_s = 0.0;
  for (const auto& [available, m] : Select<UwbRanging>(RunFor(sim.get(), 180.0))) {
    const models::UwbRange& r = m.ranges[0];
    const bool flagged = *r.diagnostics.rx_power_dbm - *r.diagnostics.first_path_power_dbm > 6.0;
    current_s = flagged ? current_s + 0.02 : 0.0;
    obstructed_s += flagged ? 0.02 : 0.0;
    longest_s = std::max(longest_s, current_s);
  }
  EXPECT_GE(longest_s, 4.0);
  EXPECT_GE(obstructed_s, 30.0);  // a good share of the three minutes
}

TEST(SimulatorTest, OptionalBodyShadowingWhenTheOperatorTurnsAway) {
  SimulatorOptions options;
  options.body_shadowing = true;
  auto sim = MakeSim(MakeConfig("straight_walk", 0), options);
  int away_blocked = 0, away = 0, towards_blocked = 0, towards = 0;
  for (const auto& [available, m] : Select<UwbRanging>(RunFor(sim.get(), 60.0))) {
    const GroundTruth truth = sim->TruthAt(m.capture_time);
    const bool walking_away = std::cos(truth.people[0].yaw_rad) > 0.9;
    const auto& r = m.ranges[0];
    const bool flagged = *r.diagnostics.rx_power_dbm - *r.diagnostics.first_path_power_dbm > 6.0;
    (walking_away ? away : towards) += 1;
    (walking_away ? away_blocked : towards_blocked) += flagged ? 1 : 0;
  }
  EXPECT_GT(away, 100);
  EXPECT_GT(towards, 100);
  EXPECT_EQ(away_blocked, away);
  EXPECT_EQ(towards_blocked, 0);
}

// ---- Camera ----------------------------------------------------------------------------

TEST(SimulatorTest, DetectionsOnlyInsideTheFieldOfView) {
  auto config = MakeConfig("behind", 0);
  auto sim = MakeSim(config);
  const auto events = RunFor(sim.get(), 120.0);
  int in_fov = 0, well_inside = 0, detected_well_inside = 0, behind = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(events)) {
    const GroundTruth truth = sim->TruthAt(frame.capture_time);
    const Eigen::Vector2d p = truth.people[0].p_R;
    const bool visible = models::InFieldOfView(config.camera, AxisPoint(config, p));
    ASSERT_LE(frame.people.size(), 1u);
    if (p.x() < 0.0) {
      ++behind;
      EXPECT_TRUE(frame.people.empty()) << "operator behind the robot at " << p.transpose();
    }
    if (!frame.people.empty()) {
      EXPECT_TRUE(visible) << p.transpose();
    }
    in_fov += visible ? 1 : 0;
    // Well inside the view all keypoints are in the image: only random misses.
    if (std::abs(std::atan2(p.y(), p.x())) < 30.0 * kPi / 180.0) {
      ++well_inside;
      detected_well_inside += frame.people.empty() ? 0 : 1;
    }
  }
  EXPECT_GT(behind, 300);
  EXPECT_GT(in_fov, 200);
  ASSERT_GT(well_inside, 200);
  // Missed detections: 5 %, within 4 binomial standard deviations.
  const double rate = static_cast<double>(detected_well_inside) / well_inside;
  EXPECT_NEAR(rate, 0.95, 4.0 * std::sqrt(0.05 * 0.95 / well_inside));
}

TEST(SimulatorTest, LeavingTheFieldOfViewStopsDetections) {
  auto config = MakeConfig("leave_fov", 0);
  auto sim = MakeSim(config);
  int absent_run = 0, longest_absent = 0, present = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 60.0))) {
    if (frame.people.empty()) {
      longest_absent = std::max(longest_absent, ++absent_run);
    } else {
      absent_run = 0;
      ++present;
    }
  }
  EXPECT_GE(longest_absent, 3 * 15);  // several seconds out of view
  EXPECT_GT(present, 300);            // and back
}

TEST(SimulatorTest, KeypointNoiseMatchesTheCameraModel) {
  auto config = MakeConfig("straight_walk", 0);
  auto sim = MakeSim(config);
  const Eigen::Isometry3d X_CR = config.camera.X_RC.inverse();
  Stats col, row, depth_z;
  int keypoints = 0, no_depth = 0, far_outliers = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 120.0))) {
    const GroundTruth truth = sim->TruthAt(frame.capture_time);
    const auto points = SkeletonKeypoints(truth.people[0].p_R, truth.people[0].yaw_rad,
                                          sim->options().floor_z_R_m);
    for (const PersonDetection& d : frame.people) {
      EXPECT_GE(static_cast<int>(d.keypoints.size()), sim->options().min_keypoints);
      EXPECT_EQ(d.body_embedding.size(), static_cast<size_t>(kEmbeddingDim));
      for (const Keypoint& k : d.keypoints) {
        const Eigen::Vector3d p_C = X_CR * points[k.part];
        const auto pixel = models::ProjectToPixel(config.camera.intrinsics, p_C);
        ASSERT_TRUE(pixel.ok());
        col.Add(k.measurement.pixel.x() - pixel->x());
        row.Add(k.measurement.pixel.y() - pixel->y());
        EXPECT_EQ(k.measurement.pixel_cov, Eigen::Matrix2d(Eigen::Vector2d(9.0, 9.0).asDiagonal()));
        EXPECT_GE(k.measurement.pixel.x(), 0.0);
        EXPECT_LT(k.measurement.pixel.x(), config.camera.intrinsics.width);
        EXPECT_GE(k.measurement.pixel.y(), 0.0);
        EXPECT_LT(k.measurement.pixel.y(), config.camera.intrinsics.height);
        ++keypoints;
        const double z = (k.measurement.depth_m - p_C.z()) / models::DepthSigma(config.camera, p_C.z());
        if (k.measurement.depth_m == 0.0) {
          ++no_depth;
        } else if (std::abs(z) > 6.0) {
          ++far_outliers;
        } else {
          depth_z.Add(z);
        }
      }
    }
  }
  ASSERT_GT(keypoints, 10000);
  EXPECT_NEAR(col.mean(), 0.0, 0.1);
  EXPECT_NEAR(row.mean(), 0.0, 0.1);
  EXPECT_NEAR(col.stddev(), 3.0, 0.3);
  EXPECT_NEAR(row.stddev(), 3.0, 0.3);
  EXPECT_NEAR(depth_z.mean(), 0.0, 0.05);
  EXPECT_NEAR(depth_z.stddev(), 1.0, 0.1);
  const double outlier_rate = static_cast<double>(no_depth + far_outliers) / keypoints;
  EXPECT_NEAR(outlier_rate, 0.02, 0.005);
  EXPECT_GT(no_depth, 0);
  EXPECT_GT(far_outliers, 0);
}

// Bystanders hide part of the operator now and then: those fixes are seen
// from one side (IsPartialView) and off the body's centre across the line of
// sight. The partial-view term (camera.partial_view_sigma_m) is what makes
// their covariance cover that error; full views do not need it.
TEST(SimulatorTest, PartialViewsAreFlaggedAndTheirTermCoversTheirError) {
  auto config = MakeConfig("crossing", 4);
  auto sim = MakeSim(config);
  models::CameraConfig without = config.camera;
  without.partial_view_sigma_m = 0.0;
  ASSERT_GT(config.camera.partial_view_sigma_m, 0.0);
  Stats partial_with, partial_without, full_with;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 120.0))) {
    const Eigen::Vector2d truth = sim->TruthAt(frame.capture_time).people[0].p_R;
    const Eigen::Vector2d u = truth.normalized();
    const Eigen::Vector2d v(-u.y(), u.x());  // across the line of sight
    for (const PersonDetection& d : frame.people) {
      auto fix = PersonFromDetection(config.camera, d);
      auto bare = PersonFromDetection(without, d);
      if (!fix.ok() || !bare.ok()) continue;
      const double across = v.dot(fix->ground_R.mean - truth);
      if ((fix->ground_R.mean - truth).norm() > 0.7) continue;  // a bystander
      const double e2 = across * across;
      if (IsPartialView(d.keypoints)) {
        partial_with.Add(e2 / v.dot(fix->ground_R.cov * v));
        partial_without.Add(e2 / v.dot(bare->ground_R.cov * v));
      } else {
        EXPECT_TRUE(fix->ground_R.cov.isApprox(bare->ground_R.cov, 1e-12));
        full_with.Add(e2 / v.dot(fix->ground_R.cov * v));
      }
    }
  }
  std::cout << "partial views " << partial_with.n << ": e^2/P " << partial_without.mean() << " -> "
            << partial_with.mean() << "; full views " << full_with.n << ": " << full_with.mean()
            << "\n";
  ASSERT_GT(partial_with.n, 30);
  ASSERT_GT(full_with.n, 1000);
  // e^2 / P across the ray: chi-square with 1 dof (mean 1) when honest (the
  // full views' body term is on the wide side). Without the term the partial
  // views' errors are over twice their variance and several times the full
  // views' ratio; with it they are inside it.
  EXPECT_GT(partial_without.mean(), 2.0);
  EXPECT_GT(partial_without.mean(), 3.0 * full_with.mean());
  EXPECT_LT(partial_with.mean(), 1.5);
  EXPECT_LT(full_with.mean(), 1.5);
}

TEST(SimulatorTest, CameraAboveTheFloorSeesKeypointsAboveAndBelowIt) {
  auto config = MakeConfig("straight_walk", 0);
  auto sim = MakeSim(config);
  int above = 0, below = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 20.0))) {
    for (const PersonDetection& d : frame.people) {
      for (const Keypoint& k : d.keypoints) {
        (k.measurement.pixel.y() < config.camera.intrinsics.cy ? above : below) += 1;
      }
    }
  }
  EXPECT_GT(above, 100);
  EXPECT_GT(below, 100);
}

TEST(SimulatorTest, FaceEmbeddingsSeparateSameFromDifferentPeople) {
  auto sim = MakeSim(MakeConfig("default", 2, 21));
  const std::vector<std::string> ids = sim->PersonIds();
  Stats same_face, other_face, same_body, other_body;
  double min_same = 1.0, max_other = -1.0;
  int faces = 0, detections = 0, facing_away_with_face = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 180.0))) {
    const GroundTruth truth = sim->TruthAt(frame.capture_time);
    for (const PersonDetection& d : frame.people) {
      ++detections;
      const int who = WhoIs(*sim, d);
      for (size_t i = 0; i < ids.size(); ++i) {
        const double b = Dot(d.body_embedding, sim->BodyIdentity(ids[i]));
        (static_cast<int>(i) == who ? same_body : other_body).Add(b);
      }
      if (d.face_embedding.empty()) continue;
      ++faces;
      // Faces only when the person faces the camera within 60 deg.
      const GroundTruth::Person& p = truth.people[who];
      const Eigen::Vector2d to_cam = -p.p_R.normalized();
      const double facing = std::cos(p.yaw_rad) * to_cam.x() + std::sin(p.yaw_rad) * to_cam.y();
      if (facing < std::cos(60.0 * kPi / 180.0) - 1e-9) ++facing_away_with_face;
      for (size_t i = 0; i < ids.size(); ++i) {
        const double f = Dot(d.face_embedding, sim->FaceIdentity(ids[i]));
        if (static_cast<int>(i) == who) {
          same_face.Add(f);
          min_same = std::min(min_same, f);
        } else {
          other_face.Add(f);
          max_other = std::max(max_other, f);
        }
      }
    }
  }
  ASSERT_GT(faces, 100);
  EXPECT_LT(faces, detections);  // backs and profiles give no face
  EXPECT_EQ(facing_away_with_face, 0);
  EXPECT_GT(same_face.mean(), 0.6);
  EXPECT_LT(same_face.mean(), 0.8);
  // Different people: 0 +/- 0.1 (the mean is set by a few identity pairs, each
  // with a clean cosine of about N(0, 1/sqrt(512)), so it is not a sample mean).
  EXPECT_NEAR(other_face.mean(), 0.0, 0.1);
  EXPECT_LT(other_face.stddev(), 0.1);
  EXPECT_GT(min_same, max_other + 0.3);
  EXPECT_GT(same_body.mean(), 0.55);
  EXPECT_LT(same_body.mean(), 0.8);
  EXPECT_NEAR(other_body.mean(), 0.0, 0.1);
  EXPECT_LT(other_body.stddev(), 0.1);
  std::printf("face cosine: same %.3f +/- %.3f (min %.3f), other %.3f +/- %.3f (max %.3f)\n",
              same_face.mean(), same_face.stddev(), min_same, other_face.mean(),
              other_face.stddev(), max_other);
  std::printf("body cosine: same %.3f +/- %.3f, other %.3f +/- %.3f; faces in %d of %d\n",
              same_body.mean(), same_body.stddev(), other_body.mean(), other_body.stddev(), faces,
              detections);
}

TEST(SimulatorTest, NearerPeopleOccludeFartherOnes) {
  auto config = MakeConfig("obstruction", 2);
  auto sim = MakeSim(config);
  int hidden_frames = 0, hidden_but_detected = 0;
  for (const auto& [available, frame] : Select<PersonDetections>(RunFor(sim.get(), 180.0))) {
    const GroundTruth truth = sim->TruthAt(frame.capture_time);
    const Eigen::Vector2d op = truth.people[0].p_R;
    const double op_half = std::asin(0.25 / op.norm());
    bool hidden = false;
    for (size_t j = 1; j < truth.people.size(); ++j) {
      const Eigen::Vector2d b = truth.people[j].p_R;
      if (b.norm() >= op.norm()) continue;
      const double rel = std::abs(WrapAngle(std::atan2(b.y(), b.x()) - std::atan2(op.y(), op.x())));
      if (rel + op_half <= std::asin(0.25 / b.norm())) hidden = true;
    }
    if (!hidden) continue;
    ++hidden_frames;
    for (const PersonDetection& d : frame.people) hidden_but_detected += WhoIs(*sim, d) == 0;
  }
  EXPECT_GT(hidden_frames, 100);
  EXPECT_EQ(hidden_but_detected, 0);
}

// ---- Ground truth and the moving robot --------------------------------------------------

TEST(SimulatorTest, GroundTruthDescribesEveryone) {
  config::TetherConfig config = MakeConfig("straight_walk", 2);
  config.simulator.body_sway = false;  // the operator exactly on the x axis
  auto sim = MakeSim(config);
  const auto truths = Select<GroundTruth>(RunFor(sim.get(), 30.0));
  ASSERT_FALSE(truths.empty());
  for (const auto& [available, truth] : truths) {
    ASSERT_EQ(truth.people.size(), 3u);
    EXPECT_EQ(truth.time, available);
    EXPECT_TRUE(truth.people[0].is_operator);
    EXPECT_EQ(truth.people[0].id, "operator");
    EXPECT_FALSE(truth.people[2].is_operator);
    EXPECT_EQ(truth.people[2].id, "bystander-2");
    EXPECT_TRUE(truth.p_OR.isZero());
    // The operator walks along the x axis at 1 m/s or stands, and speeds up
    // and slows down at 1 m/s^2 (within 0.5 m of the ends).
    const GroundTruth::Person& op = truth.people[0];
    EXPECT_NEAR(op.p_R.y(), 0.0, 1e-9);
    const double speed = op.v_R.norm();
    EXPECT_LE(speed, 1.0 + 1e-6);
    EXPECT_TRUE(std::abs(speed - 1.0) < 1e-6 || speed < 1e-6 ||
                (op.p_R.x() < 2.01 || op.p_R.x() > 5.49))
        << speed << " at x = " << op.p_R.x();
  }
}

TEST(SimulatorTest, MovingRobotOdometryMatchesGroundTruth) {
  auto sim = MakeSim(MakeConfig("moving_robot", 2));
  const auto events = RunFor(sim.get(), 60.0);
  const auto odometry = Select<Odometry>(events);
  const auto truths = Select<GroundTruth>(events);
  ASSERT_GT(odometry.size(), 2900u);
  std::map<int64_t, Odometry> by_time;
  for (const auto& [available, o] : odometry) {
    EXPECT_EQ(available, o.capture_time);
    by_time[absl::ToUnixNanos(o.capture_time)] = o;
  }
  int matched = 0;
  for (const auto& [available, truth] : truths) {
    const auto it = by_time.find(absl::ToUnixNanos(truth.time));
    if (it == by_time.end()) continue;
    ++matched;
    EXPECT_EQ(it->second.p_OR, truth.p_OR);
    EXPECT_EQ(it->second.yaw_rad, truth.robot_yaw_rad);
  }
  EXPECT_GT(matched, 250);  // every 200 ms
  // Dead reckoning from the odometry velocities reproduces the reported poses.
  Eigen::Vector2d p = odometry[0].second.p_OR;
  double yaw = odometry[0].second.yaw_rad;
  double travelled = 0.0;
  for (size_t i = 1; i < odometry.size(); ++i) {
    const Odometry& a = odometry[i - 1].second;
    const double dt = absl::ToDoubleSeconds(odometry[i].second.capture_time - a.capture_time);
    const double mid_yaw = yaw + 0.5 * dt * a.yaw_rate_radps;
    p += dt * Eigen::Vector2d(std::cos(mid_yaw), std::sin(mid_yaw)) * a.v_R.x();
    yaw += dt * a.yaw_rate_radps;
    travelled += dt * a.v_R.x();
  }
  EXPECT_GT(travelled, 25.0);
  EXPECT_LT((p - odometry.back().second.p_OR).norm(), 0.1);
  EXPECT_NEAR(WrapAngle(yaw - odometry.back().second.yaw_rad), 0.0, 0.05);
  // People move in O: convert back and check the operator walks ahead at walking speed.
  Eigen::Vector2d prev_O = Eigen::Vector2d::Zero();
  for (size_t i = 0; i < truths.size(); ++i) {
    const GroundTruth& g = truths[i].second;
    const Eigen::Vector2d op_R = g.people[0].p_R;
    EXPECT_GT(op_R.x(), 1.0);
    EXPECT_LT(op_R.norm(), 4.0);
    const Eigen::Vector2d op_O = g.p_OR + Eigen::Rotation2Dd(g.robot_yaw_rad) * op_R;
    if (i > 0) {
      const double dt = absl::ToDoubleSeconds(g.time - truths[i - 1].second.time);
      EXPECT_LT((op_O - prev_O).norm() / dt, 1.5);
      // The ground-truth velocity is the velocity over the floor, in R.
      const Eigen::Vector2d v_O = Eigen::Rotation2Dd(g.robot_yaw_rad) * g.people[0].v_R;
      EXPECT_LT((v_O - (op_O - prev_O) / dt).norm(), 0.1);
    }
    prev_O = op_O;
  }
}

}  // namespace
}  // namespace tether::sim
