#include "server/tracking/imm_filter.h"

#include <algorithm>
#include <cmath>
#include <random>

#include "Eigen/Eigenvalues"
#include "gtest/gtest.h"

namespace tether::tracking {
namespace {

const std::vector<MotionMode> kTwoModes = {{0.1, 4.0}, {2.0, 1.5}};

void ExpectSymmetricPsd(const Matrix4& P) {
  // Exactly: Combine ends with models::SymmetricPart.
  EXPECT_EQ(P, P.transpose());
  Eigen::SelfAdjointEigenSolver<Matrix4> eig(P);
  EXPECT_GE(eig.eigenvalues().minCoeff(), -1e-12);
}

TEST(ImmFilterTest, OneModeIsTheConstantVelocityFilter) {
  const Eigen::Vector2d p(3.0, 0.5);
  const Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 0.04;
  ImmFilter imm({{0.3, 0.0}}, p, cov, 1.0);
  CvFilter cv(p, cov, 1.0);
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  for (int k = 0; k < 50; ++k) {
    imm.Predict(0.02);
    cv.Predict(0.02, 0.3);
    const Eigen::Vector2d z = p + Eigen::Vector2d(0.05 * n01(rng), 0.05 * n01(rng));
    const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.0025;
    ASSERT_TRUE(imm.UpdatePosition(z, R, 1e9).ok());
    ASSERT_TRUE(cv.UpdatePosition(z, R, 1e9).ok());
  }
  EXPECT_LT((imm.x() - cv.x()).norm(), 1e-12);
  EXPECT_LT((imm.P() - cv.P()).norm(), 1e-12);
}

TEST(ImmFilterTest, ManoeuvreModeTakesOverInATurnAndHandsBack) {
  ImmFilter imm(kTwoModes, {2.0, 0.0}, Eigen::Matrix2d::Identity() * 0.01, 0.5);
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  Eigen::Vector2d p(2.0, 0.0), v(1.0, 0.0);
  const double dt = 1.0 / 15.0;
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.03 * 0.03;
  auto step = [&]() {
    p += v * dt;
    imm.Predict(dt);
    const Eigen::Vector2d z = p + Eigen::Vector2d(0.03 * n01(rng), 0.03 * n01(rng));
    ASSERT_TRUE(imm.UpdatePosition(z, R, 1e9).ok());
    ExpectSymmetricPsd(imm.P());
  };
  for (int k = 0; k < 75; ++k) step();  // 5 s straight
  EXPECT_GT(imm.mode_probabilities()[0], 0.7);
  const double straight = imm.mode_probabilities()[1];
  // A sharp turn: the velocity rotates by 90 degrees in 0.4 s.
  double peak = 0.0;
  for (int k = 0; k < 6; ++k) {
    const double a = 3.14159265358979 / 2 / 6;
    v = Eigen::Vector2d(std::cos(a) * v.x() - std::sin(a) * v.y(),
                        std::sin(a) * v.x() + std::cos(a) * v.y());
    step();
    peak = std::max(peak, imm.mode_probabilities()[1]);
  }
  // The manoeuvring mode takes over or nearly (0.48-0.5 depending on the
  // compiler's rounding of this one noise draw): several times its weight
  // while walking straight.
  EXPECT_GT(peak, 0.4);
  EXPECT_GT(peak, 4.0 * straight) << "straight " << straight;
  for (int k = 0; k < 75; ++k) step();  // straight again
  EXPECT_GT(imm.mode_probabilities()[0], 0.7);
  double sum = 0.0;
  for (double m : imm.mode_probabilities()) sum += m;
  EXPECT_NEAR(sum, 1.0, 1e-12);
}

MotionMode StandingMode() {
  MotionMode standing;
  standing.mean_sojourn_s = 4.0;
  standing.standing = true;
  standing.standing_position_psd = 1e-4;
  return standing;
}

std::vector<MotionMode> ThreeModes() {
  std::vector<MotionMode> modes = kTwoModes;
  modes.push_back(StandingMode());
  return modes;
}

// A person standing still, seen by the camera at 15 Hz: the standing mode
// takes over, and the estimate settles tighter than the walking modes allow;
// the same filter on a walker leaves the standing mode.
TEST(ImmFilterTest, StandingModeTakesOverForAStandingPersonOnly) {
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.03 * 0.03;
  const double dt = 1.0 / 15.0;
  auto run = [&](const std::vector<MotionMode>& modes, const Eigen::Vector2d& v,
                 ImmFilter* out) {
    ImmFilter imm(modes, {3.0, 0.0}, Eigen::Matrix2d::Identity() * 0.01, 0.5);
    std::mt19937 rng(21);
    std::normal_distribution<double> n01;
    Eigen::Vector2d p(3.0, 0.0);
    double nees = 0.0;
    int n = 0;
    for (int k = 0; k < 150; ++k) {  // 10 s
      p += v * dt;
      imm.Predict(dt);
      const Eigen::Vector2d z = p + Eigen::Vector2d(0.03 * n01(rng), 0.03 * n01(rng));
      EXPECT_TRUE(imm.UpdatePosition(z, R, 1e9).ok());
      ExpectSymmetricPsd(imm.P());
      if (k >= 75) {
        const Eigen::Vector2d e = imm.position() - p;
        nees += e.dot(imm.position_cov().inverse() * e);
        ++n;
      }
    }
    *out = imm;
    return nees / n;
  };
  ImmFilter three, two, walker;
  const double nees3 = run(ThreeModes(), Eigen::Vector2d::Zero(), &three);
  run(kTwoModes, Eigen::Vector2d::Zero(), &two);
  EXPECT_GT(three.mode_probabilities()[2], 0.9);
  EXPECT_LT(three.velocity().norm(), 0.01);
  // Tighter than walking with q = 0.1 allows, and still consistent.
  EXPECT_LT(three.position_cov().trace(), 0.5 * two.position_cov().trace());
  EXPECT_GT(nees3, 0.5);
  EXPECT_LT(nees3, 4.0);
  run(ThreeModes(), Eigen::Vector2d(1.0, 0.0), &walker);
  EXPECT_LT(walker.mode_probabilities()[2], 0.05);
}

// quiet_observable = false: the prediction moves no probability into the
// standing mode, and a range update leaves its share as it was.
TEST(ImmFilterTest, UnobservableStandingGetsNoInflowAndKeepsItsShare) {
  ImmFilter imm(ThreeModes(), {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
  const double start = imm.mode_probabilities()[2];
  for (int k = 0; k < 100; ++k) imm.Predict(0.02, /*quiet_observable=*/false);
  const double after_predict = imm.mode_probabilities()[2];
  EXPECT_LT(after_predict, start);  // it only flows out
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * 0.0025;
  Eigen::VectorXd z(2);
  for (int i = 0; i < 2; ++i) z(i) = (Eigen::Vector2d(3.1, 0.2) - anchors[i]).norm();
  ImmFilter observable = imm;
  ASSERT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9, true, RangeOrder::kFirst,
                               /*quiet_observable=*/false)
                  .ok());
  ASSERT_TRUE(observable.UpdateRanges(anchors, z, R, 1e9).ok());
  EXPECT_NEAR(imm.mode_probabilities()[2], after_predict, 1e-12);
  EXPECT_GT(std::abs(observable.mode_probabilities()[2] - after_predict), 1e-4);
  // The moving modes are still reweighed among themselves.
  double sum = 0.0;
  for (double m : imm.mode_probabilities()) sum += m;
  EXPECT_NEAR(sum, 1.0, 1e-12);
  ExpectSymmetricPsd(imm.P());
  // Observable again, the standing mode gets its inflow back.
  ImmFilter inflow = imm;
  const double before = inflow.mode_probabilities()[2];
  inflow.Predict(0.5);
  EXPECT_GT(inflow.mode_probabilities()[2], before);
}

// Out of view, a standing share the camera confirmed is weighed by the
// ranges: it holds while they agree with standing and falls when they show
// a walk (the rule above would keep it), but never rises above the camera's.
TEST(ImmFilterTest, ConfirmedStandingIsWeighedByTheRangesUpToTheCamerasShare) {
  const Eigen::Matrix2d R_cam = Eigen::Matrix2d::Identity() * 0.03 * 0.03;
  const Eigen::Vector2d p0(3.0, 0.2);
  ImmFilter seen(ThreeModes(), p0, Eigen::Matrix2d::Identity() * 0.01, 0.5);
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  for (int k = 0; k < 150; ++k) {  // 10 s standing in view at 15 Hz
    seen.Predict(1.0 / 15.0);
    const Eigen::Vector2d z = p0 + 0.03 * Eigen::Vector2d(n01(rng), n01(rng));
    ASSERT_TRUE(seen.UpdatePosition(z, R_cam, 1e9).ok());
  }
  const double cap = seen.mode_probabilities()[2];
  ASSERT_GT(cap, ImmFilter::kConfirmedStandingShare);

  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const double sigma = 0.05;
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * sigma * sigma;
  // 2 s out of view at 50 Hz, the person at p0 + v t.
  auto hide = [&](const Eigen::Vector2d& v, double* max_standing) {
    ImmFilter imm = seen;
    *max_standing = 0.0;
    for (int k = 1; k <= 100; ++k) {
      imm.Predict(0.02, /*quiet_observable=*/false);
      const Eigen::Vector2d p = p0 + v * (0.02 * k);
      Eigen::VectorXd z(2);
      for (int i = 0; i < 2; ++i) z(i) = (p - anchors[i]).norm() + sigma * n01(rng);
      EXPECT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9, true, RangeOrder::kFirst,
                                   /*quiet_observable=*/false)
                      .ok());
      ExpectSymmetricPsd(imm.P());
      double sum = 0.0;
      for (double m : imm.mode_probabilities()) sum += m;
      EXPECT_NEAR(sum, 1.0, 1e-12);
      *max_standing = std::max(*max_standing, imm.mode_probabilities()[2]);
    }
    return imm;
  };
  double max_still = 0.0, max_walk = 0.0;
  const ImmFilter still = hide(Eigen::Vector2d::Zero(), &max_still);
  const ImmFilter walked = hide(Eigen::Vector2d(1.0, 0.0), &max_walk);
  EXPECT_LE(max_still, cap + 1e-12);
  EXPECT_LE(max_walk, cap + 1e-12);
  // Kept as it was, the share would only flow out: to cap exp(-2 s / 4 s) =
  // 0.58 in both (and the walk's estimate would lag 0.40 m).
  EXPECT_GT(still.mode_probabilities()[2], 0.9 * cap);
  EXPECT_LT(walked.mode_probabilities()[2], 0.05);
  // A start from standing to 1 m/s at once: the estimate lags, by tenths.
  EXPECT_LT((walked.position() - (p0 + Eigen::Vector2d(2.0, 0.0))).norm(), 0.35);
}

// MotionMode::reentered_out_of_view: out of view, the walking modes switch
// back into a standing mode the camera confirmed, at their usual rates (and
// into no other standing mode, nor when the camera last saw a walk), so a
// hidden person who keeps standing keeps the standing mode's tight estimate.
ImmFilter SeenFor10s(const std::vector<MotionMode>& modes, const Eigen::Vector2d& v) {
  ImmFilter imm(modes, {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.01, 0.5);
  std::mt19937 rng(5);
  std::normal_distribution<double> n01;
  Eigen::Vector2d p(3.0, 0.2);
  for (int k = 0; k < 150; ++k) {  // 10 s in view at 15 Hz
    p += v / 15.0;
    imm.Predict(1.0 / 15.0);
    const Eigen::Vector2d z = p + 0.03 * Eigen::Vector2d(n01(rng), n01(rng));
    EXPECT_TRUE(imm.UpdatePosition(z, Eigen::Matrix2d::Identity() * 0.03 * 0.03, 1e9).ok());
  }
  return imm;
}

TEST(ImmFilterTest, ConfirmedStandingIsReenteredOutOfViewWhenTheModeSaysSo) {
  std::vector<MotionMode> modes = ThreeModes();
  modes[2].reentered_out_of_view = true;
  const double dt = 0.1;
  const ImmFilter stood = SeenFor10s(modes, Eigen::Vector2d::Zero());
  const std::vector<double> mu = stood.mode_probabilities();
  ASSERT_GT(mu[2], ImmFilter::kConfirmedStandingShare);
  // Standing (2) keeps exp(-dt / 4 s) of its share; steady (0, 4 s) and
  // manoeuvre (1, 1.5 s) leave at their rates, half into standing each.
  const double keep = std::exp(-dt / 4.0);
  const double inflow = mu[0] * (1.0 - std::exp(-dt / 4.0)) / 2.0 +
                        mu[1] * (1.0 - std::exp(-dt / 1.5)) / 2.0;
  ImmFilter reentered = stood;
  reentered.Predict(dt, /*quiet_observable=*/false);
  EXPECT_NEAR(reentered.mode_probabilities()[2], mu[2] * keep + inflow, 1e-12);
  // The same filter without the setting: standing only flows out.
  std::vector<MotionMode> plain_modes = ThreeModes();
  ImmFilter plain = SeenFor10s(plain_modes, Eigen::Vector2d::Zero());
  ASSERT_NEAR(plain.mode_probabilities()[2], mu[2], 1e-12);
  plain.Predict(dt, /*quiet_observable=*/false);
  EXPECT_NEAR(plain.mode_probabilities()[2], mu[2] * keep, 1e-12);
  // Last seen walking: not confirmed, no inflow even with the setting.
  ImmFilter walker = SeenFor10s(modes, Eigen::Vector2d(0.0, 1.0));
  ASSERT_LT(walker.mode_probabilities()[2], ImmFilter::kConfirmedStandingShare);
  const double walker_standing = walker.mode_probabilities()[2];
  walker.Predict(dt, /*quiet_observable=*/false);
  EXPECT_NEAR(walker.mode_probabilities()[2], walker_standing * keep, 1e-12);

  // Hidden, ranges from a 0.6 m baseline at 50 Hz: the person stands 2 s,
  // walks 1 s at 0.8 m/s towards the robot and a little sideways, and
  // stands again for 4 s. The walk sends the weight to the walking modes;
  // without the setting the standing mode cannot get it back while hidden
  // and the estimate drifts on with the walking modes' velocity; with it,
  // the stop is a stop.
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const double sigma = 0.05;
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * sigma * sigma;
  const Eigen::Vector2d p0(3.0, 0.2), v(-0.1, -0.8);
  auto hide = [&](ImmFilter imm, unsigned seed, double* sq_err, double* nees) {
    std::mt19937 rng(seed);
    std::normal_distribution<double> n01;
    for (int k = 1; k <= 350; ++k) {
      const double t = 0.02 * k;
      const Eigen::Vector2d p = p0 + v * std::clamp(t - 2.0, 0.0, 1.0);
      imm.Predict(0.02, /*quiet_observable=*/false);
      Eigen::VectorXd z(2);
      for (int i = 0; i < 2; ++i) z(i) = (p - anchors[i]).norm() + sigma * n01(rng);
      EXPECT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9, true, RangeOrder::kFirst,
                                   /*quiet_observable=*/false)
                      .ok());
      ExpectSymmetricPsd(imm.P());
      if (t > 5.0) {  // the last 2 s, standing again
        const Eigen::Vector2d e = imm.position() - p;
        *sq_err += e.squaredNorm();
        *nees += e.dot(imm.position_cov().inverse() * e);
      }
    }
    return imm;
  };
  const ImmFilter stood_plain = SeenFor10s(ThreeModes(), Eigen::Vector2d::Zero());
  double sq_on = 0.0, sq_off = 0.0, nees_on = 0.0, nees_off = 0.0;
  constexpr int kRuns = 20;
  for (unsigned seed = 1; seed <= kRuns; ++seed) {
    const ImmFilter on = hide(stood, seed, &sq_on, &nees_on);
    const ImmFilter off = hide(stood_plain, seed, &sq_off, &nees_off);
    EXPECT_GT(on.mode_probabilities()[2], 0.8) << seed;
    EXPECT_LT(off.mode_probabilities()[2], 0.01) << seed;
    EXPECT_LT(on.velocity().norm(), 0.05) << seed;
    EXPECT_LT(on.position_cov().trace(), 0.5 * off.position_cov().trace()) << seed;
  }
  const double outputs = kRuns * 100.0;
  // Over the runs the stop is followed better (RMS error 0.03 against 0.08 m
  // here), and the tighter covariance is still honest (NEES 1.0 of 2; 1.3
  // without the setting).
  EXPECT_LT(sq_on, 0.5 * sq_off);
  EXPECT_GT(nees_on / outputs, 0.5);
  EXPECT_LT(nees_on / outputs, 4.0);
}

// steady, manoeuvre, smooth (needs the camera), standing.
std::vector<MotionMode> FourModes() {
  std::vector<MotionMode> modes = kTwoModes;
  MotionMode smooth{0.001, 4.0};
  smooth.needs_camera = true;
  modes.push_back(smooth);
  modes.push_back(StandingMode());
  return modes;
}

// Row `from` of the switching matrix over dt, as imm_filter.h states the
// rules: leave with 1 - exp(-dt / sojourn), evenly into the allowed modes.
std::vector<double> SwitchRow(size_t from, double dt, bool quiet_observable) {
  const std::vector<MotionMode> modes = FourModes();
  std::vector<double> row;
  const MotionMode& m = modes[from];
  double leave = 1.0 - std::exp(-dt / m.mean_sojourn_s);
  std::vector<size_t> targets;
  for (size_t j = 0; j < modes.size(); ++j) {
    if (j == from || (m.quiet() && modes[j].quiet())) continue;
    if (quiet_observable || !modes[j].quiet()) targets.push_back(j);
  }
  if (!quiet_observable && m.needs_camera) leave = 1.0;
  row.assign(modes.size(), 0.0);
  row[from] = 1.0 - leave;
  for (size_t j : targets) row[j] = leave / targets.size();
  return row;
}

TEST(ImmFilterTest, QuietModesSwitchOnlyThroughTheWalkingOnesAndTheSmoothOneNeedsTheCamera) {
  const double dt = 0.1;
  // From the uniform start one prediction gives mu_j = (1/4) sum_i pi_ij.
  for (bool observable : {true, false}) {
    ImmFilter imm(FourModes(), {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
    imm.Predict(dt, observable);
    std::vector<double> expected(4, 0.0);
    for (size_t i = 0; i < 4; ++i) {
      const std::vector<double> row = SwitchRow(i, dt, observable);
      double sum = 0.0;
      for (size_t j = 0; j < 4; ++j) {
        expected[j] += 0.25 * row[j];
        sum += row[j];
      }
      EXPECT_NEAR(sum, 1.0, 1e-12) << "row " << i;
    }
    for (size_t j = 0; j < 4; ++j) {
      EXPECT_NEAR(imm.mode_probabilities()[j], expected[j], 1e-12)
          << "mode " << j << " observable " << observable;
    }
  }
  // Unobserved, the smooth mode empties into the walking modes at once.
  ImmFilter unseen(FourModes(), {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
  unseen.Predict(dt, /*quiet_observable=*/false);
  EXPECT_EQ(unseen.mode_probabilities()[2], 0.0);
}

// Camera fixes of a person at `p` at 15 Hz (0.03 m noise), starting at
// (3, 0): each Step predicts, updates and checks the covariance.
struct SeenAt15Hz {
  explicit SeenAt15Hz(std::vector<MotionMode> modes, unsigned seed)
      : imm(std::move(modes), {3.0, 0.0}, Eigen::Matrix2d::Identity() * 0.01, 0.5), rng(seed) {}
  void Step() {
    imm.Predict(dt);
    const Eigen::Vector2d z = p + Eigen::Vector2d(0.03 * n01(rng), 0.03 * n01(rng));
    EXPECT_TRUE(imm.UpdatePosition(z, Eigen::Matrix2d::Identity() * 0.03 * 0.03, 1e9).ok());
    ExpectSymmetricPsd(imm.P());
  }
  static constexpr double dt = 1.0 / 15.0;
  ImmFilter imm;
  std::mt19937 rng;
  std::normal_distribution<double> n01;
  Eigen::Vector2d p{3.0, 0.0};
};

// A person who stands `stand_s` at a time between 2 s walks (1 m/s, back and
// forth across the view), seen by the camera at 15 Hz, five times over.
ImmFilter StopAndGo(double stand_s, double prior_episodes, double* standing_share_last_stop) {
  std::vector<MotionMode> modes = ThreeModes();
  modes[2].sojourn_prior_episodes = prior_episodes;
  SeenAt15Hz seen(modes, 8);
  const double dt = SeenAt15Hz::dt;
  double share_sum = 0.0;
  int share_n = 0;
  for (int cycle = 0; cycle < 5; ++cycle) {
    const Eigen::Vector2d v(0.0, cycle % 2 == 0 ? 1.0 : -1.0);
    const int stand_steps = static_cast<int>(std::lround(stand_s / dt));
    for (int k = 0; k < 30 + stand_steps; ++k) {
      if (k < 30) seen.p += v * dt;
      seen.Step();
      if (cycle == 4 && k >= 30 + stand_steps / 2) {
        share_sum += seen.imm.mode_probabilities()[2];
        ++share_n;
      }
    }
  }
  *standing_share_last_stop = share_sum / share_n;
  return seen.imm;
}

// The standing sojourn learnt from the person: each stop is one episode (its
// end counted when the walk starts), its time the exposure, and the sojourn
// is the gamma posterior's mean of 1 / hazard. A long-stander is expected to
// stand longer (less weight on the walking modes while standing), one who
// stops briefly shorter; with no prior weight the sojourn stays fixed.
TEST(ImmFilterTest, StandingSojournIsLearntFromThePersonsStops) {
  double share_long = 0.0, share_brief = 0.0, share_fixed = 0.0;
  const ImmFilter long_stops = StopAndGo(10.0, 2.0, &share_long);
  // Four stops ended (the fifth is going on), each seen for about its 10 s.
  EXPECT_EQ(long_stops.standing_episodes_ended(), 4);
  EXPECT_TRUE(long_stops.in_standing_episode());
  EXPECT_NEAR(long_stops.standing_exposure_s(), 50.0, 5.0);
  const double expected = (2.0 * 4.0 + long_stops.standing_exposure_s()) / (2.0 + 4.0);
  EXPECT_NEAR(long_stops.sojourn_s(2), expected, 1e-9);
  EXPECT_GT(long_stops.sojourn_s(2), 7.0);
  EXPECT_EQ(long_stops.sojourn_s(0), 4.0);  // walking modes keep theirs

  const ImmFilter brief_stops = StopAndGo(2.0, 2.0, &share_brief);
  EXPECT_EQ(brief_stops.standing_episodes_ended(), 4);
  EXPECT_LT(brief_stops.sojourn_s(2), 3.5);

  const ImmFilter fixed = StopAndGo(10.0, 0.0, &share_fixed);
  EXPECT_EQ(fixed.sojourn_s(2), 4.0);
  // The long-stander's standing share in the last stop is higher with the
  // learnt sojourn: less outflow into the walking modes.
  EXPECT_GT(share_long, share_fixed);
}

// A hazard of starting to walk that falls after a long stand
// (MotionMode::long_stand_after_s): a person who walks 2 s, stands 10 s and
// walks on, seen at 15 Hz. In the stand the sojourn goes from 4 s to 24 s
// once the episode is 3.5 s old, the walking modes' share in its last 4 s
// is smaller than under a constant hazard, and when the person walks on the
// episode ends, the short sojourn is back and the walk is followed.
TEST(ImmFilterTest, StandingHazardFallsAfterALongStand) {
  auto run = [](bool long_stand, double* walking_share_late, double* sojourn_early,
                double* sojourn_late, double* sojourn_after, double* error_after) {
    std::vector<MotionMode> modes = ThreeModes();
    if (long_stand) {
      modes[2].long_stand_after_s = 3.5;
      modes[2].long_stand_sojourn_s = 24.0;
    }
    SeenAt15Hz seen(modes, 12);
    double share_sum = 0.0;
    int share_n = 0;
    const int walk = 30, stand = 150;
    for (int k = 0; k < walk + stand + 15; ++k) {
      const double t_stand = (k - walk) * SeenAt15Hz::dt;  // time since the stop
      if (k < walk || k >= walk + stand) seen.p += Eigen::Vector2d(0.0, 1.0) * SeenAt15Hz::dt;
      seen.Step();
      if (k == walk + 22) *sojourn_early = seen.imm.sojourn_s(2);  // 1.5 s into the stop
      if (t_stand >= 6.0 && k < walk + stand) {
        *sojourn_late = seen.imm.sojourn_s(2);
        share_sum += 1.0 - seen.imm.mode_probabilities()[2];
        ++share_n;
      }
    }
    *walking_share_late = share_sum / share_n;
    *sojourn_after = seen.imm.sojourn_s(2);
    *error_after = (seen.imm.position() - seen.p).norm();
  };
  double walking_long = 0, early = 0, late = 0, after = 0, error_long = 0;
  run(true, &walking_long, &early, &late, &after, &error_long);
  EXPECT_EQ(early, 4.0);
  EXPECT_EQ(late, 24.0);
  EXPECT_EQ(after, 4.0);  // walking again: the episode has ended
  double walking_constant = 0, c_early = 0, c_late = 0, c_after = 0, error_constant = 0;
  run(false, &walking_constant, &c_early, &c_late, &c_after, &error_constant);
  EXPECT_EQ(c_late, 4.0);
  // 0.008 against 0.045 here; 7 mm off 1 s into the walk with either.
  EXPECT_LT(walking_long, 0.3 * walking_constant);
  EXPECT_LT(error_long, 0.05);
  EXPECT_LT(error_constant, 0.05);
}

// A person starts to walk while the standing mode holds the weight: a
// walking mode explains the fixes far better than the mix, and
// BestModePositionNis, the smallest of the modes' and the mix's NIS, says so.
TEST(ImmFilterTest, BestModeNisIsTheSmallestOfTheModesAndTheMix) {
  ImmFilter imm(FourModes(), {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.03 * 0.03;
  std::mt19937 rng(3);
  std::normal_distribution<double> n01;
  for (int k = 0; k < 150; ++k) {  // 10 s standing at 15 Hz
    imm.Predict(1.0 / 15);
    const Eigen::Vector2d z = Eigen::Vector2d(3.0, 0.2) + 0.03 * Eigen::Vector2d(n01(rng), n01(rng));
    ASSERT_TRUE(imm.UpdatePosition(z, R, 1e9).ok());
  }
  ASSERT_GT(imm.mode_probabilities()[3], 0.7);  // standing
  // Then starts to walk sideways at 1 m/s^2 (up to 0.5 m/s), fixes without noise.
  double worst_mix = 0.0, best_there = 0.0;
  for (int k = 1; k <= 15; ++k) {
    const double t = k / 15.0;
    const double y = t < 0.5 ? 0.5 * t * t : 0.125 + 0.5 * (t - 0.5);
    const Eigen::Vector2d z(3.0, 0.2 + y);
    imm.Predict(1.0 / 15);
    const double mix = *imm.PositionNis(z, R);
    const double best = *imm.BestModePositionNis(z, R);
    EXPECT_LE(best, mix);
    if (mix > worst_mix) {
      worst_mix = mix;
      best_there = best;
    }
    ASSERT_TRUE(imm.UpdatePosition(z, R, 1e9).ok());
  }
  // Where the start surprises the mix most, a walking mode explains it
  // several times better (3.7 against 0.17 here).
  EXPECT_GT(worst_mix, 2.0);
  EXPECT_LT(best_there, worst_mix / 5);
}

TEST(ImmFilterTest, RangeUpdatesKeepTheCovariancePsdAndGateOnTheMix) {
  ImmFilter imm(kTwoModes, {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.25, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  std::mt19937 rng(9);
  std::normal_distribution<double> n01;
  const Eigen::Vector2d truth(3.0, 0.2);
  for (int k = 0; k < 100; ++k) {
    imm.Predict(0.02);
    Eigen::VectorXd z(2);
    for (int i = 0; i < 2; ++i) z(i) = (truth - anchors[i]).norm() + 0.05 * n01(rng);
    auto r = imm.UpdateRanges(anchors, z, Eigen::Matrix2d::Identity() * 0.0025, 1e9);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->applied);
    ExpectSymmetricPsd(imm.P());
  }
  EXPECT_LT((imm.position() - truth).norm(), 0.5);
  // A range 2 m off is gated on the mixed estimate's NIS, and changes nothing.
  const Vector4 before = imm.x();
  Eigen::VectorXd far(2);
  far << (truth - anchors[0]).norm() + 2.0, (truth - anchors[1]).norm() + 2.0;
  auto r = imm.UpdateRanges(anchors, far, Eigen::Matrix2d::Identity() * 0.0025, 13.8);
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->applied);
  EXPECT_GT(r->nis, 13.8);
  EXPECT_EQ(imm.x(), before);
}

// reweigh = false: the modes are updated, their probabilities are not.
TEST(ImmFilterTest, RangeUpdateWithoutReweighingKeepsTheModeProbabilities) {
  ImmFilter imm(kTwoModes, {3.0, 0.2}, Eigen::Matrix2d::Identity() * 0.25, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * 0.0025;
  Eigen::VectorXd z(2);
  // A person standing for a second: the modes' covariances part.
  for (int k = 0; k < 50; ++k) {
    imm.Predict(0.02);
    for (int i = 0; i < 2; ++i) z(i) = (Eigen::Vector2d(3.0, 0.2) - anchors[i]).norm();
    ASSERT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9).ok());
  }
  imm.Predict(0.02);
  ImmFilter reweighed = imm;
  const std::vector<double> prior = imm.mode_probabilities();
  // Ranges of a person 0.15 m from the prediction: the modes' likelihoods differ.
  for (int i = 0; i < 2; ++i) z(i) = (Eigen::Vector2d(3.15, 0.2) - anchors[i]).norm();
  ASSERT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9, /*reweigh=*/false).ok());
  ASSERT_TRUE(reweighed.UpdateRanges(anchors, z, R, 1e9).ok());
  EXPECT_EQ(imm.mode_probabilities(), prior);
  EXPECT_GT(std::abs(reweighed.mode_probabilities()[0] - prior[0]), 1e-3);
  // The state moved towards the ranges all the same.
  EXPECT_GT(imm.position().x(), 3.01);
  ExpectSymmetricPsd(imm.P());
}


// The mirror hypothesis: reflecting across the anchors' line mirrors every
// mode's position and its covariance, keeps the velocity, and twice is the
// identity; the two ranges see the filter and its mirror alike.
TEST(ImmFilterTest, ReflectedAcrossTheAnchorsLineIsTheMirrorImage) {
  ImmFilter imm(kTwoModes, {0.4, 2.0}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * 0.0025;
  Eigen::VectorXd z(2);
  for (int k = 0; k < 20; ++k) {  // walking towards the line x = 0
    imm.Predict(0.02);
    const Eigen::Vector2d p(0.4 - 0.02 * k, 2.0 + 0.01 * k);
    for (int i = 0; i < 2; ++i) z(i) = (p - anchors[i]).norm();
    ASSERT_TRUE(imm.UpdateRanges(anchors, z, R, 1e9).ok());
  }
  // The line through the anchors: point (0, 0), normal (1, 0).
  const ImmFilter m = imm.Reflected({0.0, 0.0}, {2.0, 0.0});  // the normal need not be unit
  EXPECT_NEAR(m.position().x(), -imm.position().x(), 1e-12);
  EXPECT_NEAR(m.position().y(), imm.position().y(), 1e-12);
  EXPECT_LT((m.velocity() - imm.velocity()).norm(), 1e-12);
  EXPECT_NEAR(m.P()(0, 0), imm.P()(0, 0), 1e-12);
  EXPECT_NEAR(m.P()(0, 1), -imm.P()(0, 1), 1e-12);
  EXPECT_NEAR(m.P()(0, 2), -imm.P()(0, 2), 1e-12);
  EXPECT_NEAR(m.P()(1, 2), imm.P()(1, 2), 1e-12);
  EXPECT_EQ(m.mode_probabilities(), imm.mode_probabilities());
  ExpectSymmetricPsd(m.P());
  const ImmFilter back = m.Reflected({0.0, 0.0}, {1.0, 0.0});
  EXPECT_LT((back.x() - imm.x()).norm(), 1e-12);
  EXPECT_LT((back.P() - imm.P()).norm(), 1e-12);
  // A line off the origin: x = 1 reflects x to 2 - x.
  EXPECT_NEAR(imm.Reflected({1.0, 5.0}, {-1.0, 0.0}).position().x(), 2.0 - imm.position().x(),
              1e-12);
  EXPECT_NEAR(*m.RangesNis(anchors, z, R), *imm.RangesNis(anchors, z, R), 1e-9);
}

// A range bias lives in every mode: it survives the mixing, is learnt from
// the ranges, keeps its value in the mirror image (a range is the same from
// both sides) and goes from all modes at once.
TEST(ImmFilterTest, RangeBiasesAreSharedByTheModesAndSurviveMixing) {
  ImmFilter imm(ThreeModes(), {3.0, 0.5}, Eigen::Matrix2d::Identity() * 1e-4, 0.05);
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}, {0.0, 0.3}};
  const Eigen::MatrixXd R = Eigen::Matrix2d::Identity() * 0.05 * 0.05;
  imm.StartRangeBias(1, 0.2, 0.0);
  EXPECT_EQ(imm.active_biases(), 2u);
  EXPECT_NEAR(imm.range_bias_variance(1), 0.04, 1e-15);
  // Standing still at (3.0, 0.5), anchor 1's range long by 0.18 m; a camera
  // fix now and then holds the position.
  Eigen::VectorXd z(2);
  const Eigen::Vector2d p(3.0, 0.5);
  for (int k = 0; k < 100; ++k) {
    imm.Predict(0.02);
    for (int i = 0; i < 2; ++i) z(i) = (p - anchors[i]).norm() + (i == 1 ? 0.18 : 0.0);
    auto r = imm.UpdateRanges(anchors, z, R, 1e9, true, RangeOrder::kSecond, true, {0, 1});
    ASSERT_TRUE(r.ok()) << r.status();
    if (k % 5 == 0) {
      ASSERT_TRUE(imm.UpdatePosition(p, Eigen::Matrix2d::Identity() * 1e-4, 1e9).ok());
    }
    ExpectSymmetricPsd(imm.P());
  }
  EXPECT_NEAR(imm.range_bias(1), 0.18, 0.02);
  EXPECT_LT(std::sqrt(imm.range_bias_variance(1)), 0.05);
  EXPECT_LT((imm.position() - p).norm(), 0.02);
  // The mix's NIS counts the bias: the same ranges without it would not fit.
  const double with_bias = *imm.RangesNis(anchors, z, R, RangeOrder::kSecond, {0, 1});
  const double without = *imm.RangesNis(anchors, z, R, RangeOrder::kSecond);
  EXPECT_LT(with_bias, 1.0);
  EXPECT_GT(without, 5.0);
  const ImmFilter m = imm.Reflected({0.0, 0.0}, {1.0, 0.0});
  EXPECT_EQ(m.active_biases(), 2u);
  EXPECT_NEAR(m.range_bias(1), imm.range_bias(1), 1e-12);
  EXPECT_NEAR(m.range_bias_variance(1), imm.range_bias_variance(1), 1e-12);
  EXPECT_NEAR(*m.RangesNis(anchors, z, R, RangeOrder::kSecond, {0, 1}), with_bias, 1e-9);
  imm.EndRangeBias(1);
  EXPECT_EQ(imm.active_biases(), 0u);
  imm.Predict(0.02);
  ExpectSymmetricPsd(imm.P());
}

// An update's likelihood is the mixture's, log sum_j mu_j L_j: with one mode,
// the constant-velocity filter's own.
TEST(ImmFilterTest, UpdateLikelihoodIsTheMixtures) {
  const Eigen::Vector2d p(3.0, 0.5);
  const Eigen::Matrix2d cov = Eigen::Matrix2d::Identity() * 0.04;
  ImmFilter one({{0.3, 0.0}}, p, cov, 1.0);
  CvFilter cv(p, cov, 1.0);
  one.Predict(0.1);
  cv.Predict(0.1, 0.3);
  const Eigen::Vector2d z(3.1, 0.45);
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.0025;
  auto a = one.UpdatePosition(z, R, 1e9);
  auto b = cv.UpdatePosition(z, R, 1e9);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NEAR(a->log_likelihood, b->log_likelihood, 1e-12);
  // Two modes started alike: after the prediction they differ only by their
  // densities, so each mode is a CvFilter predicted with its own q.
  ImmFilter two(kTwoModes, p, cov, 1.0);
  two.Predict(0.1);
  const std::vector<double> mu = two.mode_probabilities();
  double sum = 0.0;
  for (int j = 0; j < 2; ++j) {
    CvFilter mode(p, cov, 1.0);
    mode.Predict(0.1, kTwoModes[j].accel_psd);
    auto r = mode.UpdatePosition(z, R, 1e9);
    ASSERT_TRUE(r.ok());
    sum += mu[j] * std::exp(r->log_likelihood);
  }
  auto c = two.UpdatePosition(z, R, 1e9);
  ASSERT_TRUE(c.ok());
  EXPECT_NEAR(c->log_likelihood, std::log(sum), 1e-9);
}

}  // namespace
}  // namespace tether::tracking
