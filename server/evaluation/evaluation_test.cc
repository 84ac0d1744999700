#include "server/evaluation/evaluation.h"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "Eigen/Cholesky"
#include "absl/strings/numbers.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/config/config.h"
#include "server/evaluation/evaluate_command.h"
#include "server/protoconv/protoconv.h"
#include "server/recording/recording.h"
#include "server/sim/simulator.h"

namespace tether::evaluation {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

// Standard normal pairs by Box-Muller on a seeded engine (the <random>
// distributions are implementation-defined).
class Normal {
 public:
  explicit Normal(uint64_t seed) : rng_(seed) {}
  Eigen::Vector2d Pair() {
    const double u1 = (static_cast<double>(rng_() >> 11) + 0.5) * 0x1.0p-53;
    const double u2 = (static_cast<double>(rng_() >> 11) + 0.5) * 0x1.0p-53;
    const double r = std::sqrt(-2.0 * std::log(u1));
    return {r * std::cos(2 * M_PI * u2), r * std::sin(2 * M_PI * u2)};
  }

 private:
  std::mt19937_64 rng_;
};

// ---------------------------------------------------------------------------
// RMSE.

TEST(RmseAccumulatorTest, EmptyIsNaN) {
  RmseAccumulator a;
  EXPECT_EQ(a.count(), 0);
  EXPECT_TRUE(std::isnan(a.x()));
  EXPECT_TRUE(std::isnan(a.y()));
  EXPECT_TRUE(std::isnan(a.total()));
}

TEST(RmseAccumulatorTest, PerAxisAndTotal) {
  RmseAccumulator a;
  a.Add({3.0, 0.0});
  a.Add({-1.0, 2.0});
  a.Add({0.0, -2.0});
  a.Add({1.0, 0.0});
  EXPECT_EQ(a.count(), 4);
  EXPECT_DOUBLE_EQ(a.x(), std::sqrt((9.0 + 1.0 + 0.0 + 1.0) / 4.0));
  EXPECT_DOUBLE_EQ(a.y(), std::sqrt((0.0 + 4.0 + 4.0 + 0.0) / 4.0));
  EXPECT_DOUBLE_EQ(a.total(), std::sqrt((11.0 + 8.0) / 4.0));
  EXPECT_DOUBLE_EQ(a.total() * a.total(), a.x() * a.x() + a.y() * a.y());
  const Rmse r = ToRmse(a);
  EXPECT_EQ(r.n, 4);
  EXPECT_DOUBLE_EQ(r.total_m, a.total());
}

TEST(RmseAccumulatorTest, GaussianSampleMatchesItsStandardDeviations) {
  Normal normal(7);
  RmseAccumulator a;
  for (int i = 0; i < 40000; ++i) {
    const Eigen::Vector2d z = normal.Pair();
    a.Add({0.3 * z.x(), 0.1 * z.y()});
  }
  EXPECT_NEAR(a.x(), 0.3, 0.3 * 0.02);
  EXPECT_NEAR(a.y(), 0.1, 0.1 * 0.02);
}

// ---------------------------------------------------------------------------
// NEES and coverage.

class ConsistencyTest : public ::testing::Test {
 protected:
  // n errors drawn from N(0, P_true), scored against P_reported.
  static ConsistencyAccumulator Score(const Eigen::Matrix2d& p_true,
                                      const Eigen::Matrix2d& p_reported, int n, uint64_t seed) {
    const Eigen::Matrix2d L = p_true.llt().matrixL();
    Normal normal(seed);
    ConsistencyAccumulator a;
    for (int i = 0; i < n; ++i) a.Add(L * normal.Pair(), p_reported);
    return a;
  }
  Eigen::Matrix2d P() const {
    Eigen::Matrix2d p;
    p << 0.04, 0.012, 0.012, 0.01;  // correlated, anisotropic
    return p;
  }
};

TEST_F(ConsistencyTest, ConsistentSampleHasNeesTwoAndCoverage95) {
  const int n = 40000;
  const ConsistencyAccumulator a = Score(P(), P(), n, 11);
  EXPECT_EQ(a.count(), n);
  EXPECT_EQ(a.invalid(), 0);
  // chi-square(2): mean 2, std 2 -> standard error 2 / sqrt(n) = 0.01.
  EXPECT_NEAR(a.mean_nees(), 2.0, 0.05);
  // Binomial standard error sqrt(0.95 * 0.05 / n) = 0.0011.
  EXPECT_NEAR(a.coverage95(), 0.95, 0.005);
}

TEST_F(ConsistencyTest, OverconfidentCovarianceIsDetected) {
  // Reported covariance 4x too small: NEES x4, coverage 1 - exp(-5.991 / 8).
  const ConsistencyAccumulator a = Score(P(), P() / 4.0, 40000, 12);
  EXPECT_NEAR(a.mean_nees(), 8.0, 0.2);
  EXPECT_NEAR(a.coverage95(), 1.0 - std::exp(-kChiSquare2At95 / 8.0), 0.01);
}

TEST_F(ConsistencyTest, PessimisticCovarianceIsDetected) {
  const ConsistencyAccumulator a = Score(P(), P() * 4.0, 40000, 13);
  EXPECT_NEAR(a.mean_nees(), 0.5, 0.02);
  EXPECT_NEAR(a.coverage95(), 1.0 - std::exp(-kChiSquare2At95 * 2.0), 0.002);
}

TEST_F(ConsistencyTest, ExactValuesAndInvalidCovariances) {
  ConsistencyAccumulator a;
  EXPECT_TRUE(std::isnan(a.mean_nees()));
  EXPECT_TRUE(std::isnan(a.coverage95()));
  a.Add({1.0, 0.0}, Eigen::Vector2d(0.25, 1.0).asDiagonal());  // NEES 4: inside
  a.Add({0.0, 3.0}, Eigen::Matrix2d::Identity());              // NEES 9: outside
  Eigen::Matrix2d singular;
  singular << 1.0, 1.0, 1.0, 1.0;
  a.Add({1.0, 0.0}, singular);
  a.Add({1.0, 0.0}, -Eigen::Matrix2d::Identity());
  a.Add({NAN, 0.0}, Eigen::Matrix2d::Identity());
  EXPECT_EQ(a.count(), 2);
  EXPECT_EQ(a.invalid(), 3);
  EXPECT_DOUBLE_EQ(a.mean_nees(), 6.5);
  EXPECT_DOUBLE_EQ(a.coverage95(), 0.5);
}

// ---------------------------------------------------------------------------
// Identity switches.

GroundTruth Truth(const Eigen::Vector2d& op, const std::vector<Eigen::Vector2d>& bystanders) {
  GroundTruth t;
  t.people.push_back({"operator", true, op, Eigen::Vector2d::Zero(), 0.0});
  for (size_t i = 0; i < bystanders.size(); ++i) {
    t.people.push_back(
        {"bystander-" + std::to_string(i + 1), false, bystanders[i], Eigen::Vector2d::Zero(), 0.0});
  }
  return t;
}

TEST(ClassifyEstimateTest, NearestPersonWithinRadius) {
  const GroundTruth t = Truth({4.0, 0.0}, {{3.0, 0.0}, {4.0, 2.0}});
  EXPECT_EQ(ClassifyEstimate({4.1, 0.0}, t), Identity::kOperator);
  EXPECT_EQ(ClassifyEstimate({3.4, 0.0}, t), Identity::kBystander);  // 0.4 vs 0.6
  EXPECT_EQ(ClassifyEstimate({3.6, 0.0}, t), Identity::kOperator);   // 0.4 vs 0.6
  EXPECT_EQ(ClassifyEstimate({4.0, 1.0}, t), Identity::kNobody);     // 1 m from both
  EXPECT_EQ(ClassifyEstimate({4.0, 1.4}, t), Identity::kBystander);  // 0.6 from bystander-2
  EXPECT_EQ(ClassifyEstimate({4.69, 0.0}, t), Identity::kOperator);
  EXPECT_EQ(ClassifyEstimate({4.71, 0.0}, t), Identity::kNobody);
  EXPECT_EQ(ClassifyEstimate({4.5, 0.0}, t, 0.5), Identity::kOperator);  // inclusive radius
  EXPECT_EQ(ClassifyEstimate({4.5, 0.0}, t, 0.25), Identity::kNobody);
  EXPECT_EQ(ClassifyEstimate({3.5, 0.0}, t), Identity::kOperator);  // tie: the operator
}

TEST(SwitchCounterTest, CountsOperatorToBystanderTransitionsOnly) {
  // Operator at (4, 0), bystander-1 at (4, 3), far apart: the match and the
  // nearest label agree.
  const GroundTruth t = Truth({4.0, 0.0}, {{4.0, 3.0}});
  const Eigen::Vector2d on_op(4.1, 0.0), on_by(4.0, 2.9), nobody(4.0, 1.5);
  SwitchCounter c;
  // Starts on a bystander: not a switch (never was on the operator).
  for (const Eigen::Vector2d& p : {on_by, on_op, on_op, on_by,              // 1
                                   on_by, nobody, on_op, nobody, on_by,     // 2
                                   on_op, nobody, nobody, on_op, on_by}) {  // 3
    c.Add(p, t);
  }
  EXPECT_EQ(c.switches(), 3);
  EXPECT_EQ(c.nearest_label_switches(), 3);
  EXPECT_EQ(c.total(), 14);
  EXPECT_EQ(c.labelled(), 10);
  EXPECT_EQ(c.on_operator(), 5);
  EXPECT_EQ(c.on_bystander(), 5);
}

TEST(SwitchCounterTest, AMatchHoldsWhileTheEstimateStaysWithinTheRadius) {
  // Operator at (4, 0), a bystander 0.6 m away at (4, 0.6).
  const GroundTruth t = Truth({4.0, 0.0}, {{4.0, 0.6}});
  SwitchCounter c;
  c.Add({4.0, 0.1}, t);  // operator
  c.Add({4.0, 0.4}, t);  // nearer the bystander, 0.4 m from the operator: still the operator
  c.Add({4.0, 0.2}, t);  // back
  EXPECT_EQ(c.switches(), 0);
  EXPECT_EQ(c.nearest_label_switches(), 1);  // the nearest label flickered
  EXPECT_EQ(c.on_operator(), 3);
  c.Add({4.0, 0.7}, t);  // 0.7 m from the operator (inclusive): still the operator
  EXPECT_EQ(c.switches(), 0);
  EXPECT_EQ(c.nearest_label_switches(), 2);  // 0.1 m from the bystander: a second flicker
  c.Add({4.0, 1.0}, t);  // 1 m from the operator, 0.4 m from the bystander: a switch
  EXPECT_EQ(c.switches(), 1);
  EXPECT_EQ(c.nearest_label_switches(), 2);  // that label was on the bystander already
  // The bystander's match holds in turn, even nearer the operator.
  c.Add({4.0, 0.25}, t);
  EXPECT_EQ(c.on_bystander(), 2);
  EXPECT_EQ(c.on_operator(), 4);
  // Off the bystander's radius: the operator again, and on to the bystander
  // once more is a second switch.
  c.Add({4.0, -0.2}, t);
  c.Add({4.0, 1.2}, t);
  EXPECT_EQ(c.switches(), 2);
  EXPECT_EQ(c.labelled(), 8);
}

TEST(SwitchCounterTest, PeopleAreMatchedByIdNotByRole) {
  // Two bystanders: moving from one to the other is not a switch (nor is
  // the move back to the operator).
  GroundTruth t = Truth({4.0, 0.0}, {{4.0, 2.0}, {4.0, 2.8}});
  SwitchCounter c;
  c.Add({4.0, 0.0}, t);
  c.Add({4.0, 1.9}, t);   // bystander-1
  c.Add({4.0, 2.7}, t);   // nearer bystander-2, 0.7 m from bystander-1: held by bystander-1
  c.Add({4.0, 2.75}, t);  // bystander-2
  EXPECT_EQ(c.switches(), 1);
  EXPECT_EQ(c.on_bystander(), 3);
}

TEST(SwitchCounterTest, NoSwitchWhileOnTheOperator) {
  const GroundTruth t = Truth({4.0, 0.0}, {{4.0, 3.0}});
  SwitchCounter c;
  for (int i = 0; i < 100; ++i)
    c.Add(i % 7 == 0 ? Eigen::Vector2d(4.0, 1.5) : Eigen::Vector2d(4.0, 0.1), t);
  EXPECT_EQ(c.switches(), 0);
  EXPECT_EQ(c.on_bystander(), 0);
}

// ---------------------------------------------------------------------------
// Re-acquisition.

class ReacquisitionTest : public ::testing::Test {
 protected:
  absl::Time T(double s) const { return t0_ + absl::Milliseconds(std::llround(s * 1000.0)); }
  // Visibility at 20 Hz over [from, to): in view where `in_view(t)`.
  template <typename F>
  void Visibility(ReacquisitionTimer* r, double from, double to, F in_view) const {
    for (int k = static_cast<int>(std::lround(from * 20)); k < std::lround(to * 20); ++k) {
      r->AddVisibility(T(k / 20.0), in_view(k / 20.0));
    }
  }
  // Outputs at 50 Hz over [from, to) in `state`, available `latency` later.
  void Outputs(ReacquisitionTimer* r, double from, double to, TargetState state,
               double latency = 0.0) const {
    for (int k = static_cast<int>(std::lround(from * 50)); k < std::lround(to * 50); ++k) {
      r->AddOutput(T(k / 50.0), T(k / 50.0 + latency), state);
    }
  }
  absl::Time t0_ = absl::FromUnixSeconds(1000);
};

TEST_F(ReacquisitionTest, TimesFromReturnToFirstTrackingOutput) {
  ReacquisitionTimer r;
  // In view [0, 2), out [2, 4), in [4, 10).
  Visibility(&r, 0, 10, [](double t) { return t < 2.0 || t >= 4.0; });
  Outputs(&r, 0, 2, TargetState::kTracking);
  Outputs(&r, 2, 4.3, TargetState::kUwbOnly);
  Outputs(&r, 4.3, 10, TargetState::kTracking, /*latency=*/0.1);
  const ReacquisitionTimer::Result res = r.Compute();
  EXPECT_EQ(res.returns, 1);
  EXPECT_EQ(res.reacquired, 1);
  EXPECT_EQ(res.missed, 0);
  ASSERT_EQ(res.times_s.size(), 1u);
  EXPECT_NEAR(res.times_s[0], 0.4, 1e-9);  // TRACKING at 4.3 s, available at 4.4 s
  EXPECT_NEAR(res.mean_s, 0.4, 1e-9);
  EXPECT_NEAR(res.max_s, 0.4, 1e-9);
}

TEST_F(ReacquisitionTest, ShortAbsencesAreNotReturns) {
  ReacquisitionTimer r;
  // Out for 0.95 s (samples 2.0 .. 2.9): less than 1 s.
  Visibility(&r, 0, 6, [](double t) { return t < 2.0 || t >= 2.95; });
  Outputs(&r, 0, 6, TargetState::kUwbOnly);
  const ReacquisitionTimer::Result res = r.Compute();
  EXPECT_EQ(res.returns, 0);
  EXPECT_TRUE(std::isnan(res.mean_s));
}

TEST_F(ReacquisitionTest, MissedWhenNotTrackingBeforeLeavingAgain) {
  ReacquisitionTimer r;
  // Returns at 3 s and 8 s; the operator leaves again at 5 s.
  Visibility(&r, 0, 12, [](double t) { return t < 1.0 || (t >= 3.0 && t < 5.0) || t >= 8.0; });
  Outputs(&r, 0, 8.5, TargetState::kCoasting);
  Outputs(&r, 5.0, 6.0, TargetState::kTracking);  // after the first interval ended: no credit
  Outputs(&r, 8.5, 12, TargetState::kTracking, 0.1);
  const ReacquisitionTimer::Result res = r.Compute();
  EXPECT_EQ(res.returns, 2);
  EXPECT_EQ(res.reacquired, 1);
  EXPECT_EQ(res.missed, 1);
  ASSERT_EQ(res.times_s.size(), 1u);
  EXPECT_NEAR(res.times_s[0], 0.6, 1e-9);
}

TEST_F(ReacquisitionTest, StartOutOfViewCountsAndLateReturnIsCensored) {
  ReacquisitionTimer r;
  // Out [0, 1.5), in [1.5, 5), out [5, 9.6), in [9.6, 10): cut off by the end.
  Visibility(&r, 0, 10, [](double t) { return (t >= 1.5 && t < 5.0) || t >= 9.6; });
  Outputs(&r, 0, 2.0, TargetState::kSearching);
  Outputs(&r, 2.0, 5.0, TargetState::kTracking);
  Outputs(&r, 5.0, 10.0, TargetState::kUwbOnly);
  const ReacquisitionTimer::Result res = r.Compute();
  EXPECT_EQ(res.returns, 1);
  EXPECT_EQ(res.censored, 1);
  EXPECT_EQ(res.reacquired, 1);
  EXPECT_NEAR(res.max_s, 0.5, 1e-9);
}

TEST_F(ReacquisitionTest, OrderOfInputsDoesNotMatter) {
  ReacquisitionTimer a, b;
  auto vis = [](double t) { return t < 2.0 || t >= 4.0; };
  Visibility(&a, 0, 8, vis);
  Outputs(&a, 4.5, 8, TargetState::kTracking, 0.05);
  Outputs(&b, 4.5, 8, TargetState::kTracking, 0.05);
  Visibility(&b, 4, 8, vis);
  Visibility(&b, 0, 4, vis);
  EXPECT_EQ(a.Compute().times_s, b.Compute().times_s);
  EXPECT_NEAR(a.Compute().max_s, 0.55, 1e-9);
}

// ---------------------------------------------------------------------------
// Time in state.

TEST(StateCounterTest, Fractions) {
  StateCounter c;
  EXPECT_TRUE(std::isnan(c.fraction(TargetState::kTracking)));
  for (int i = 0; i < 6; ++i) c.Add(TargetState::kTracking);
  for (int i = 0; i < 3; ++i) c.Add(TargetState::kUwbOnly);
  c.Add(TargetState::kSearching);
  EXPECT_EQ(c.total(), 10);
  EXPECT_DOUBLE_EQ(c.fraction(TargetState::kTracking), 0.6);
  EXPECT_DOUBLE_EQ(c.fraction(TargetState::kUwbOnly), 0.3);
  EXPECT_DOUBLE_EQ(c.fraction(TargetState::kSearching), 0.1);
  EXPECT_DOUBLE_EQ(c.fraction(TargetState::kLost), 0.0);
}

// ---------------------------------------------------------------------------
// Configuration.

TEST(EvaluationConfigTest, SetsScenarioAndCalibratesTheAnchors) {
  config::TetherConfig base = config::DefaultConfig();
  ASSERT_GE(base.uwb.anchors.size(), 2u);
  base.uwb.anchors[1].offset.polynomial = {0.05};  // a calibration of its own: kept
  EvaluationOptions options;
  options.scenario = "crossing";
  options.seed = 9;
  options.duration_s = 12.5;
  const config::TetherConfig c = EvaluationConfig(base, options);
  EXPECT_EQ(c.simulator.scenario, "crossing");
  EXPECT_EQ(c.simulator.seed, 9u);
  EXPECT_EQ(c.simulator.duration_s, 12.5);
  EXPECT_EQ(c.uwb.anchors[0].offset.polynomial, sim::BuiltInRangeOffset(0).polynomial);
  EXPECT_EQ(c.uwb.anchors[0].offset.polynomial, (std::vector<double>{0.02, 0.004}));
  EXPECT_EQ(c.uwb.anchors[1].offset.polynomial, (std::vector<double>{0.05}));
}

// ---------------------------------------------------------------------------
// A short run.

std::vector<double> AllNumbers(const ScenarioResult& r) {
  std::vector<double> v = {r.uwb_only.x_m,
                           r.uwb_only.y_m,
                           r.uwb_only.total_m,
                           r.camera_only.x_m,
                           r.camera_only.y_m,
                           r.camera_only.total_m,
                           r.per_frame.fused.total_m,
                           r.per_frame.uwb_source.total_m,
                           r.per_frame.camera_source.total_m,
                           r.per_frame.estimator.all.total_m,
                           r.per_frame.mean_pairing_gap_s};
  for (const TrackerResult& t : r.trackers) {
    v.push_back(t.estimator.all.x_m);
    v.push_back(t.estimator.all.y_m);
    v.push_back(t.estimator.all.total_m);
    v.push_back(t.at_paired.total_m);
    v.push_back(t.estimator.consistency.mean_nees);
    v.push_back(t.estimator.consistency.coverage95);
  }
  return v;
}

TEST(RunScenarioTest, ShortRunIsDeterministicAndFinite) {
  EvaluationOptions options;
  options.scenario = "straight_walk";
  options.duration_s = 10.0;
  const absl::StatusOr<ScenarioResult> a = RunScenario(config::DefaultConfig(), options);
  const absl::StatusOr<ScenarioResult> b = RunScenario(config::DefaultConfig(), options);
  ASSERT_TRUE(a.ok()) << a.status();
  ASSERT_TRUE(b.ok()) << b.status();
  EXPECT_EQ(ScenarioJson(*a), ScenarioJson(*b));
  EXPECT_THAT(ScenarioJson(*a), StartsWith("{\"scenario\":\"straight_walk\",\"seed\":1,"));
  EXPECT_EQ(ScenarioJson(*a).find('\n'), std::string::npos);

  // 10 s at 50 Hz UWB and 15 Hz camera (frames of the last 0.1 s are not emitted).
  EXPECT_NEAR(a->uwb_cycles, 500, 2);
  EXPECT_NEAR(a->camera_frames, 149, 2);
  EXPECT_GT(a->uwb_only.n, 400);
  EXPECT_GT(a->camera_only.n, 100);
  EXPECT_GT(a->per_frame.fused.n, 100);
  for (const TrackerResult& t : a->trackers) EXPECT_GT(t.estimator.with_position, 400);
  for (double x : AllNumbers(*a)) {
    EXPECT_TRUE(std::isfinite(x));
    EXPECT_GE(x, 0.0);
  }
  // Plausibility, not tuning. UWB alone is accurate in range (x here, the
  // operator walks straight out) and poor across it (0.6 m baseline); an
  // obstructed range can collapse the fix onto the baseline, so only the
  // line-of-sight cycles are bounded tightly.
  EXPECT_GT(a->uwb_only_los.n, 300);
  EXPECT_LT(a->uwb_only_los.x_m, 0.15);
  EXPECT_GT(a->uwb_only_los.y_m, a->uwb_only_los.x_m);
  EXPECT_LE(a->uwb_only_los.total_m, a->uwb_only.total_m);
  // The camera is better across than in depth.
  EXPECT_LT(a->camera_only.total_m, 0.3);
  EXPECT_LT(a->camera_only.y_m, a->camera_only.x_m);
  for (const TrackerResult& t : a->trackers) EXPECT_LT(t.estimator.all.total_m, 1.0);
  // Targets that apply: fusion (pairs exist), coverage; not the switch target.
  EXPECT_TRUE(a->targets.fusion_beats_sensors.has_value());
  EXPECT_FALSE(a->targets.no_bystander_switch[0].has_value());
  EXPECT_EQ(a->trackers[0].variant, "ranges");
  EXPECT_EQ(a->trackers[1].variant, "closed_form");
}

// The trace holds exactly the outputs behind each estimator's figures: its
// rows give back the reported count, RMSE, mean NEES and coverage.
TEST(RunScenarioTest, TraceRowsReproduceTheReportedFigures) {
  std::ostringstream trace;
  trace << TraceHeader();
  EvaluationOptions options;
  options.scenario = "crossing";
  options.duration_s = 10.0;
  options.trace = &trace;
  const absl::StatusOr<ScenarioResult> r = RunScenario(config::DefaultConfig(), options);
  ASSERT_TRUE(r.ok()) << r.status();

  struct Sums {
    int n = 0;
    double ex2 = 0, ey2 = 0, nees = 0;
    int inside = 0;
  };
  std::map<std::string, Sums> by_estimator;
  std::map<std::string, Sums> by_state;  // tracker_ranges: ratios e^2 / P per axis
  std::istringstream lines(trace.str());
  std::string line;
  ASSERT_TRUE(std::getline(lines, line));
  EXPECT_EQ(line + "\n", TraceHeader());
  while (std::getline(lines, line)) {
    const std::vector<std::string> f = absl::StrSplit(line, ',');
    ASSERT_EQ(f.size(), 12u) << line;
    EXPECT_EQ(f[0], "crossing");
    double ex, ey, pxx, pxy, pyy, nees;
    ASSERT_TRUE(absl::SimpleAtod(f[6], &ex) && absl::SimpleAtod(f[7], &ey) &&
                absl::SimpleAtod(f[8], &pxx) && absl::SimpleAtod(f[9], &pxy) &&
                absl::SimpleAtod(f[10], &pyy) && absl::SimpleAtod(f[11], &nees))
        << line;
    // The NEES column is e^T P^-1 e of the row's own numbers.
    const double det = pxx * pyy - pxy * pxy;
    ASSERT_GT(det, 0.0) << line;
    EXPECT_NEAR(nees, (pyy * ex * ex - 2 * pxy * ex * ey + pxx * ey * ey) / det,
                1e-4 * std::max(1.0, nees))
        << line;
    if (f[1] == "tracker_ranges") {
      Sums& st = by_state[f[3]];
      ++st.n;
      st.ex2 += ex * ex / pxx;
      st.ey2 += ey * ey / pyy;
      st.nees += nees;
    }
    Sums& s = by_estimator[f[1]];
    ++s.n;
    s.ex2 += ex * ex;
    s.ey2 += ey * ey;
    s.nees += nees;
    if (nees <= 5.991464547) ++s.inside;
  }
  const std::vector<std::pair<std::string, const EstimatorResult*>> expected = {
      {"per_frame", &r->per_frame.estimator},
      {"tracker_ranges", &r->trackers[0].estimator},
      {"tracker_closed_form", &r->trackers[1].estimator}};
  for (const auto& [name, e] : expected) {
    SCOPED_TRACE(name);
    const Sums& s = by_estimator[name];
    ASSERT_EQ(s.n, e->with_position);
    ASSERT_GT(s.n, 100);
    EXPECT_NEAR(std::sqrt(s.ex2 / s.n), e->all.x_m, 1e-5);
    EXPECT_NEAR(std::sqrt(s.ey2 / s.n), e->all.y_m, 1e-5);
    EXPECT_NEAR(s.nees / s.n, e->consistency.mean_nees, 1e-3 * e->consistency.mean_nees);
    EXPECT_NEAR(static_cast<double>(s.inside) / s.n, e->consistency.coverage95, 2.0 / s.n);
  }
  // The split by state adds up, and its per-axis ratios are the rows'.
  int64_t total = 0;
  for (int i = 0; i < kNumTargetStates; ++i) {
    const StateConsistency& c = r->trackers[0].estimator.consistency_by_state[i];
    total += c.consistency.n;
    if (c.consistency.n == 0) continue;
    const char* name = TargetStateName(static_cast<TargetState>(i));
    SCOPED_TRACE(name);
    const Sums& s = by_state[name];
    ASSERT_EQ(s.n, c.consistency.n);
    EXPECT_NEAR(s.ex2 / s.n, c.x_ratio, 1e-3 * c.x_ratio + 1e-9);
    EXPECT_NEAR(s.ey2 / s.n, c.y_ratio, 1e-3 * c.y_ratio + 1e-9);
    EXPECT_NEAR(s.nees / s.n, c.consistency.mean_nees, 1e-3 * c.consistency.mean_nees);
  }
  EXPECT_EQ(total, r->trackers[0].estimator.with_position);
}

TEST(RunScenarioTest, OtherSeedsDiffer) {
  EvaluationOptions options;
  options.scenario = "straight_walk";
  options.duration_s = 3.0;
  const absl::StatusOr<ScenarioResult> a = RunScenario(config::DefaultConfig(), options);
  options.seed = 2;
  const absl::StatusOr<ScenarioResult> b = RunScenario(config::DefaultConfig(), options);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE(ScenarioJson(*a), ScenarioJson(*b));
}

TEST(RunScenarioTest, Errors) {
  EvaluationOptions options;
  options.scenario = "nope";
  options.duration_s = 1.0;
  absl::StatusOr<ScenarioResult> r = RunScenario(config::DefaultConfig(), options);
  EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(r.status().message()), HasSubstr("scenario"));
  options.scenario = "default";
  for (double d : {0.0, -1.0, static_cast<double>(INFINITY), static_cast<double>(NAN)}) {
    options.duration_s = d;
    r = RunScenario(config::DefaultConfig(), options);
    EXPECT_EQ(r.status().code(), absl::StatusCode::kInvalidArgument) << d;
    EXPECT_THAT(std::string(r.status().message()), HasSubstr("duration"));
  }
}

TEST(MarkdownReportTest, StatesTheCommandAndHasEveryScenario) {
  EvaluationOptions options;
  options.scenario = "crossing";
  options.duration_s = 2.0;
  const absl::StatusOr<ScenarioResult> a = RunScenario(config::DefaultConfig(), options);
  ASSERT_TRUE(a.ok()) << a.status();
  const std::string md = MarkdownReport({*a}, "tether evaluate --markdown x.md");
  EXPECT_THAT(md, StartsWith("# Accuracy"));
  EXPECT_THAT(md, HasSubstr("Generated by `tether evaluate --markdown x.md`"));
  EXPECT_THAT(md, HasSubstr("| `crossing` | ranges |"));
  EXPECT_THAT(md, HasSubstr("| `crossing` | closed_form |"));
  EXPECT_THAT(md, HasSubstr("## What is measured"));
}

// ---------------------------------------------------------------------------
// The command.

struct BadArgs {
  std::vector<std::string> args;
  std::string mentions;
};

TEST(EvaluateArgsTest, Defaults) {
  const absl::StatusOr<EvaluateArgs> a = ParseEvaluateArgs({});
  ASSERT_TRUE(a.ok());
  EXPECT_EQ(a->scenarios.size(), 7u);
  EXPECT_EQ(a->scenarios.front(), "default");
  EXPECT_EQ(a->seed, 1u);
  EXPECT_EQ(a->duration_s, 60.0);
  EXPECT_TRUE(a->config_path.empty());
  EXPECT_TRUE(a->markdown_path.empty());
}

TEST(EvaluateArgsTest, ParsesEveryFlag) {
  const std::vector<std::string> args = {
      "--scenario", "crossing", "--scenario=behind", "--seed", "42",      "--duration=12.5",
      "--config",   "c.yaml",   "--markdown",        "out.md", "--trace", "t.csv"};
  const absl::StatusOr<EvaluateArgs> a = ParseEvaluateArgs(args);
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->scenarios, (std::vector<std::string>{"crossing", "behind"}));
  EXPECT_EQ(a->seed, 42u);
  EXPECT_EQ(a->duration_s, 12.5);
  EXPECT_EQ(a->config_path, "c.yaml");
  EXPECT_EQ(a->markdown_path, "out.md");
  EXPECT_EQ(a->trace_path, "t.csv");
}

TEST(EvaluateArgsTest, BadArgumentsNameTheArgument) {
  const std::vector<BadArgs> cases = {
      {{"--bogus"}, "--bogus"},
      {{"stray"}, "stray"},
      {{"--scenario"}, "--scenario: missing value"},
      {{"--scenario", "nope"}, "--scenario \"nope\": unknown scenario; known: default,"},
      {{"--scenario="}, "--scenario: missing value"},
      {{"--seed", "abc"}, "--seed \"abc\""},
      {{"--seed", "-1"}, "--seed \"-1\""},
      {{"--seed", "1.5"}, "--seed \"1.5\""},
      {{"--seed", "9223372036854775808"}, "--seed \"9223372036854775808\""},
      {{"--seed", "1", "--seed", "2"}, "--seed: given more than once"},
      {{"--duration", "0"}, "--duration \"0\""},
      {{"--duration", "-3"}, "--duration \"-3\""},
      {{"--duration", "inf"}, "--duration \"inf\""},
      {{"--duration", "nan"}, "--duration \"nan\""},
      {{"--duration", "ten"}, "--duration \"ten\""},
      {{"--config"}, "--config: missing value"},
      {{"--markdown="}, "--markdown: missing value"},
  };
  for (const BadArgs& c : cases) {
    const absl::StatusOr<EvaluateArgs> a = ParseEvaluateArgs(c.args);
    ASSERT_FALSE(a.ok()) << c.mentions;
    EXPECT_EQ(a.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(a.status().message()), HasSubstr(c.mentions));

    std::ostringstream out, err;
    EXPECT_EQ(RunEvaluateCommand(c.args, out, err), 2) << c.mentions;
    EXPECT_THAT(err.str(), HasSubstr(c.mentions));
    EXPECT_EQ(out.str(), "");
  }
}

TEST(EvaluateCommandTest, HelpAndMissingConfig) {
  std::ostringstream out, err;
  EXPECT_EQ(RunEvaluateCommand({"--help"}, out, err), 0);
  EXPECT_THAT(out.str(), HasSubstr("Usage: tether evaluate"));
  std::ostringstream out2, err2;
  EXPECT_EQ(RunEvaluateCommand({"--config", "/nonexistent/tether.yaml"}, out2, err2), 2);
  EXPECT_THAT(err2.str(), HasSubstr("--config /nonexistent/tether.yaml"));
}

TEST(EvaluateCommandTest, PrintsOneLinePerScenarioAndWritesMarkdown) {
  const std::string md_path = ::testing::TempDir() + "/evaluation_test_report.md";
  std::remove(md_path.c_str());
  std::ostringstream out, err;
  const std::vector<std::string> args = {"--scenario", "leave_fov", "--scenario", "behind",
                                         "--duration", "2",         "--markdown", md_path};
  ASSERT_EQ(RunEvaluateCommand(args, out, err), 0) << err.str();
  std::istringstream lines(out.str());
  std::string line;
  std::vector<std::string> got;
  while (std::getline(lines, line)) got.push_back(line);
  ASSERT_EQ(got.size(), 2u);
  EXPECT_THAT(got[0], StartsWith("{\"scenario\":\"leave_fov\""));
  EXPECT_THAT(got[1], StartsWith("{\"scenario\":\"behind\""));
  std::ifstream md(md_path);
  std::stringstream text;
  text << md.rdbuf();
  EXPECT_THAT(text.str(), HasSubstr("Generated by `tether evaluate --scenario leave_fov "
                                    "--scenario behind --duration 2 --markdown "));
  EXPECT_THAT(text.str(), HasSubstr("| `behind` | closed_form |"));

  std::ostringstream out2, err2;
  EXPECT_EQ(RunEvaluateCommand(
                {"--scenario", "behind", "--duration", "1", "--markdown", "/nonexistent-dir/x.md"},
                out2, err2),
            1);
  EXPECT_THAT(err2.str(), HasSubstr("--markdown /nonexistent-dir/x.md"));
}

// ---- Recordings.

// A scenario as tetherd records a simulator run: header, the operator's
// target change, every input at its arrival time, the ground truth.
std::string RecordScenario(const std::string& name, const EvaluationOptions& options,
                           bool with_truth = true) {
  const config::TetherConfig config = EvaluationConfig(config::DefaultConfig(), options);
  sim::SimulatorOptions sim_options;
  for (const models::UwbAnchor& a : config.uwb.anchors) {
    sim_options.true_range_offsets.push_back(a.offset);
  }
  const absl::Time start = absl::FromUnixSeconds(1'700'000'000);
  absl::StatusOr<std::unique_ptr<sim::Simulator>> sim =
      sim::Simulator::Create(config, start, sim_options);
  EXPECT_TRUE(sim.ok()) << sim.status();
  if (!sim.ok()) return "";
  std::vector<sim::SimEvent> events;
  (*sim)->Step((*sim)->end_time(), &events);
  const std::string path = ::testing::TempDir() + "/" + name;
  absl::StatusOr<std::unique_ptr<recording::RecordingWriter>> w =
      recording::RecordingWriter::Open(path);
  EXPECT_TRUE(w.ok()) << w.status();
  if (!w.ok()) return "";
  v1::LogRecord header;
  header.mutable_header()->set_source("simulator");
  *header.mutable_header()->mutable_start_time() = protoconv::ToProto(start);
  EXPECT_TRUE((*w)->Write(header).ok());
  v1::LogRecord target;
  *target.mutable_time() = protoconv::ToProto(start);
  target.mutable_set_target()->set_operator_("operators/sim-operator");
  for (const std::vector<float>& e : {(*sim)->FaceIdentity("operator")}) {
    target.mutable_set_target()->add_face_templates()->mutable_values()->Add(e.begin(), e.end());
  }
  for (const std::vector<float>& e : {(*sim)->BodyIdentity("operator")}) {
    target.mutable_set_target()->add_body_templates()->mutable_values()->Add(e.begin(), e.end());
  }
  EXPECT_TRUE((*w)->Write(target).ok());
  for (sim::SimEvent& e : events) {
    if (const auto* g = std::get_if<GroundTruth>(&e.payload)) {
      if (with_truth) {
        v1::LogRecord r = protoconv::ToRecord(*g);
        *r.mutable_arrival_time() = protoconv::ToProto(e.available_time);
        EXPECT_TRUE((*w)->Write(r).ok());
      }
      continue;
    }
    Measurement m = std::visit(
        [](auto& payload) -> Measurement {
          using T = std::decay_t<decltype(payload)>;
          if constexpr (std::is_same_v<T, GroundTruth>) {
            return Odometry();  // unreachable: handled above
          } else {
            return Measurement(payload);
          }
        },
        e.payload);
    EXPECT_TRUE((*w)->Write(protoconv::ToRecord(m, e.available_time)).ok());
  }
  EXPECT_TRUE((*w)->Flush().ok());
  return path;
}

// The same inputs from a file: the sensors, the pipeline and the trackers see
// what they see in RunScenario, so every count matches and the errors differ
// only by the truth's interpolation between its recorded samples.
TEST(RunRecordingTest, ASimulatorRecordingScoresAsItsScenario) {
  EvaluationOptions options;
  options.scenario = "crossing";
  options.duration_s = 20.0;
  const std::string path = RecordScenario("crossing.tlog", options);
  ASSERT_FALSE(path.empty());
  const absl::StatusOr<ScenarioResult> live = RunScenario(config::DefaultConfig(), options);
  const absl::StatusOr<ScenarioResult> replayed = RunRecording(path, std::nullopt);
  ASSERT_TRUE(live.ok()) << live.status();
  ASSERT_TRUE(replayed.ok()) << replayed.status();
  EXPECT_EQ(replayed->scenario, "crossing.tlog");
  EXPECT_EQ(replayed->recording, path);
  EXPECT_EQ(replayed->bystanders, live->bystanders);
  EXPECT_EQ(replayed->uwb_cycles, live->uwb_cycles);
  EXPECT_EQ(replayed->camera_frames, live->camera_frames);
  EXPECT_EQ(replayed->uwb_only.n, live->uwb_only.n);
  EXPECT_NEAR(replayed->uwb_only.total_m, live->uwb_only.total_m, 0.002);
  EXPECT_EQ(replayed->camera_only.n, live->camera_only.n);
  EXPECT_NEAR(replayed->camera_only.total_m, live->camera_only.total_m, 0.002);
  EXPECT_EQ(replayed->per_frame.fused.n, live->per_frame.fused.n);
  EXPECT_GT(replayed->per_frame.fused.n, 100);
  EXPECT_NEAR(replayed->per_frame.fused.total_m, live->per_frame.fused.total_m, 0.002);
  for (int v = 0; v < 2; ++v) {
    SCOPED_TRACE(live->trackers[v].variant);
    const TrackerResult& a = live->trackers[v];
    const TrackerResult& b = replayed->trackers[v];
    EXPECT_EQ(b.estimator.outputs, a.estimator.outputs);
    EXPECT_EQ(b.estimator.with_position, a.estimator.with_position);
    EXPECT_NEAR(b.estimator.all.total_m, a.estimator.all.total_m, 0.002);
    EXPECT_NEAR(b.estimator.consistency.coverage95, a.estimator.consistency.coverage95, 0.01);
    EXPECT_EQ(b.at_paired.n, a.at_paired.n);
    EXPECT_NEAR(b.at_paired_revised.total_m, a.at_paired_revised.total_m, 0.002);
    EXPECT_EQ(b.estimator.identity.switches, a.estimator.identity.switches);
    for (int i = 0; i < kNumTargetStates; ++i) {
      EXPECT_DOUBLE_EQ(b.estimator.time_in_state[i], a.estimator.time_in_state[i]) << i;
    }
  }
  // Bystanders in its truth: the no-switch target applies.
  EXPECT_TRUE(replayed->targets.no_bystander_switch[0].has_value());
  EXPECT_THAT(ScenarioJson(*replayed),
              StartsWith("{\"scenario\":\"crossing.tlog\",\"recording\":"));
  std::remove(path.c_str());
}

// A recording from the robot's own sensors has no truth: the states and
// counters are still measured, the errors are empty, no target applies.
TEST(RunRecordingTest, WithoutGroundTruthOnlyTheStatesAreMeasured) {
  EvaluationOptions options;
  options.scenario = "leave_fov";
  options.duration_s = 10.0;
  const std::string path = RecordScenario("no_truth.tlog", options, /*with_truth=*/false);
  ASSERT_FALSE(path.empty());
  const absl::StatusOr<ScenarioResult> live = RunScenario(config::DefaultConfig(), options);
  const absl::StatusOr<ScenarioResult> r = RunRecording(path, std::nullopt);
  ASSERT_TRUE(live.ok()) << live.status();
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->ground_truth);
  EXPECT_EQ(r->uwb_cycles, live->uwb_cycles);
  EXPECT_EQ(r->uwb_only.n, 0);
  EXPECT_EQ(r->per_frame.fused.n, 0);
  for (int v = 0; v < 2; ++v) {
    const TrackerResult& t = r->trackers[v];
    EXPECT_EQ(t.estimator.all.n, 0);
    EXPECT_EQ(t.estimator.outputs, live->trackers[v].estimator.outputs);
    for (int i = 0; i < kNumTargetStates; ++i) {
      EXPECT_DOUBLE_EQ(t.estimator.time_in_state[i], live->trackers[v].estimator.time_in_state[i]);
    }
    EXPECT_FALSE(r->targets.coverage[v].has_value());
    EXPECT_FALSE(r->targets.no_bystander_switch[v].has_value());
    EXPECT_FALSE(r->targets.reacquisition[v].has_value());
  }
  EXPECT_FALSE(r->targets.fusion_beats_sensors.has_value());
  EXPECT_THAT(ScenarioJson(*r), HasSubstr("\"ground_truth\":false"));
  EXPECT_THAT(MarkdownReport({*r}, "tether evaluate --recording no_truth.tlog"),
              HasSubstr("none, so only the time in each state"));
  std::remove(path.c_str());
}

TEST(RunRecordingTest, UnreadableFilesAreErrors) {
  const std::string junk = ::testing::TempDir() + "/junk.tlog";
  std::ofstream(junk, std::ios::binary) << "not a recording at all";
  EXPECT_FALSE(RunRecording(junk, std::nullopt).ok());
  std::remove(junk.c_str());
  EXPECT_FALSE(RunRecording(::testing::TempDir() + "/missing.tlog", std::nullopt).ok());
}

TEST(EvaluateCommandTest, EvaluatesARecording) {
  EvaluationOptions options;
  options.scenario = "leave_fov";
  options.duration_s = 3.0;
  const std::string path = RecordScenario("cli.tlog", options);
  ASSERT_FALSE(path.empty());
  std::ostringstream out, err;
  ASSERT_EQ(RunEvaluateCommand({"--recording", path}, out, err), 0) << err.str();
  const std::string printed = out.str();
  EXPECT_THAT(printed, StartsWith("{\"scenario\":\"cli.tlog\",\"recording\":\"" + path));
  EXPECT_EQ(std::count(printed.begin(), printed.end(), '\n'), 1);
  std::ostringstream out2, err2;
  EXPECT_EQ(RunEvaluateCommand({"--recording", path, "--scenario", "behind"}, out2, err2), 2);
  EXPECT_THAT(err2.str(), HasSubstr("--recording: not with --scenario"));
  std::remove(path.c_str());
}

}  // namespace
}  // namespace tether::evaluation
