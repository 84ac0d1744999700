#include "server/models/fusion.h"

#include <cmath>
#include <iostream>
#include <limits>
#include <random>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/models/camera.h"
#include "server/models/test_util.h"
#include "server/models/uwb.h"

namespace tether::models {
namespace {

using testing::CovarianceAgrees;
using ::testing::HasSubstr;
using testing::IsSymmetricPsd;
using testing::kSeed;
using testing::MinEigenvalue;
using testing::SampleCovariance;

Gaussian2 Make(double x, double y, double xx, double xy, double yy) {
  Gaussian2 g;
  g.mean << x, y;
  g.cov << xx, xy, xy, yy;
  return g;
}

// Eq. 24-25 as printed, with explicit inverses: fine for well-conditioned input.
Gaussian2 NaiveFuse(const Gaussian2& a, const Gaussian2& b) {
  Gaussian2 out;
  out.cov = (a.cov.inverse() + b.cov.inverse()).inverse();
  out.mean = out.cov * (a.cov.inverse() * a.mean + b.cov.inverse() * b.mean);
  return out;
}

// The paper's figure 12 situation: UWB tight radially, camera tight laterally.
Gaussian2 UwbLike() { return Make(4.0, 0.1, 0.0012, 0.0004, 0.09); }
Gaussian2 CameraLike() { return Make(4.1, 0.0, 0.0230, -0.0011, 0.0007); }

TEST(FuseTest, MatchesEq24And25) {
  const std::vector<Gaussian2> inputs = {UwbLike(), CameraLike()};
  auto fused = Fuse(inputs);
  ASSERT_TRUE(fused.ok()) << fused.status();
  const Gaussian2 naive = NaiveFuse(inputs[0], inputs[1]);
  EXPECT_TRUE(fused->cov.isApprox(naive.cov, 1e-12));
  EXPECT_TRUE(fused->mean.isApprox(naive.mean, 1e-12));
  EXPECT_EQ(fused->cov(0, 1), fused->cov(1, 0));  // symmetrised exactly
}

TEST(FuseTest, FusedIsNoLargerThanEachInputAndPsd) {
  std::mt19937_64 rng(kSeed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_real_distribution<double> logvar(-8.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    std::vector<Gaussian2> inputs;
    const int count = 2 + trial % 3;
    for (int i = 0; i < count; ++i) {
      // Random rotation, random (possibly very unequal) variances.
      const double angle = 3.14159 * u(rng);
      Eigen::Matrix2d R;
      R << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
      Gaussian2 g;
      g.mean << 5 * u(rng), 5 * u(rng);
      g.cov = R * Eigen::Vector2d(std::exp(logvar(rng)), std::exp(logvar(rng))).asDiagonal() *
              R.transpose();
      g.cov = SymmetricPart(g.cov);
      inputs.push_back(g);
    }
    auto fused = Fuse(inputs);
    ASSERT_TRUE(fused.ok()) << fused.status();
    EXPECT_TRUE(IsSymmetricPsd<2>(fused->cov));
    EXPECT_GT(MinEigenvalue<2>(fused->cov), 0.0);
    for (const Gaussian2& g : inputs) {
      // C_i - C_fused is PSD (to round-off relative to C_i).
      EXPECT_GE(MinEigenvalue<2>(g.cov - fused->cov), -1e-10 * g.cov.norm());
    }
  }
}

TEST(FuseTest, ThreeInputsEqualSequentialFusion) {
  const Gaussian2 a = UwbLike();
  const Gaussian2 b = CameraLike();
  const Gaussian2 c = Make(3.9, 0.05, 0.01, 0.002, 0.02);
  auto all = Fuse(std::vector<Gaussian2>{a, b, c});
  auto ab = Fuse(std::vector<Gaussian2>{a, b});
  ASSERT_TRUE(all.ok() && ab.ok());
  auto abc = Fuse(std::vector<Gaussian2>{*ab, c});
  ASSERT_TRUE(abc.ok());
  EXPECT_TRUE(all->cov.isApprox(abc->cov, 1e-12));
  EXPECT_TRUE(all->mean.isApprox(abc->mean, 1e-12));
  // Order does not matter.
  auto cba = Fuse(std::vector<Gaussian2>{c, b, a});
  ASSERT_TRUE(cba.ok());
  EXPECT_TRUE(all->cov.isApprox(cba->cov, 1e-12));
}

TEST(FuseTest, IdenticalInputsHalveTheCovariance) {
  const Gaussian2 a = CameraLike();
  auto fused = Fuse(std::vector<Gaussian2>{a, a});
  ASSERT_TRUE(fused.ok());
  EXPECT_TRUE(fused->cov.isApprox(0.5 * a.cov, 1e-12));
  EXPECT_TRUE(fused->mean.isApprox(a.mean, 1e-12));
}

TEST(FuseTest, IllConditionedInputStaysAccurate) {
  // A near-degenerate UWB ellipse (variance ratio 1e10) fused with a round one:
  // the information form keeps the fused covariance symmetric PSD and below both.
  const Gaussian2 thin = Make(2.0, 0.0, 1e-8, 0.0, 100.0);
  const Gaussian2 round = Make(2.1, 0.2, 0.04, 0.0, 0.04);
  auto fused = Fuse(std::vector<Gaussian2>{thin, round});
  ASSERT_TRUE(fused.ok());
  EXPECT_TRUE(IsSymmetricPsd<2>(fused->cov));
  EXPECT_NEAR(fused->cov(0, 0), 1.0 / (1e8 + 25.0), 1e-20);
  EXPECT_NEAR(fused->cov(1, 1), 1.0 / (0.01 + 25.0), 1e-12);
  EXPECT_NEAR(fused->mean.x(), (2.0 * 1e8 + 2.1 * 25.0) / (1e8 + 25.0), 1e-12);
}

TEST(FuseTest, ErrorsForBadInput) {
  const Gaussian2 good = UwbLike();
  auto one = Fuse(std::vector<Gaussian2>{good});
  ASSERT_FALSE(one.ok());
  EXPECT_THAT(one.status().message(), HasSubstr("at least two"));
  EXPECT_FALSE(Fuse(std::vector<Gaussian2>{}).ok());

  Gaussian2 nan_mean = good;
  nan_mean.mean.x() = std::numeric_limits<double>::quiet_NaN();
  auto nm = Fuse(std::vector<Gaussian2>{good, nan_mean});
  ASSERT_FALSE(nm.ok());
  EXPECT_THAT(nm.status().message(), HasSubstr("estimate 1"));

  Gaussian2 inf_cov = good;
  inf_cov.cov(1, 1) = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(Fuse(std::vector<Gaussian2>{inf_cov, good}).ok());

  const Gaussian2 singular = Make(1.0, 1.0, 1.0, 1.0, 1.0);
  auto s = Fuse(std::vector<Gaussian2>{good, singular});
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.status().message(), HasSubstr("positive definite"));

  const Gaussian2 indefinite = Make(1.0, 1.0, 1.0, 2.0, 1.0);
  EXPECT_FALSE(Fuse(std::vector<Gaussian2>{good, indefinite}).ok());

  Gaussian2 asymmetric = good;
  asymmetric.cov(0, 1) += 0.01;
  EXPECT_FALSE(Fuse(std::vector<Gaussian2>{good, asymmetric}).ok());
}

TEST(FuseTest, MonteCarloErrorCovarianceMatchesFusedCovariance) {
  // Independent estimates of one truth: the fused estimate's error covariance
  // is C_fused, and its 95 % ellipse covers 95 % of the errors.
  const Eigen::Vector2d truth(4.0, 0.5);
  const Gaussian2 a = UwbLike();
  const Gaussian2 b = CameraLike();
  const Eigen::Matrix2d La = a.cov.llt().matrixL();
  const Eigen::Matrix2d Lb = b.cov.llt().matrixL();
  std::mt19937_64 rng(kSeed + 1);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<Eigen::Vector2d> errors;
  Eigen::Matrix2d c_fused = Eigen::Matrix2d::Zero();
  int inside = 0;
  const double k2 = ChiSquare2Quantile(0.95);
  const int samples = 20000;
  for (int i = 0; i < samples; ++i) {
    Gaussian2 sa = a, sb = b;
    sa.mean = truth + La * Eigen::Vector2d(n01(rng), n01(rng));
    sb.mean = truth + Lb * Eigen::Vector2d(n01(rng), n01(rng));
    auto fused = Fuse(std::vector<Gaussian2>{sa, sb});
    ASSERT_TRUE(fused.ok());
    const Eigen::Vector2d err = fused->mean - truth;
    errors.push_back(err);
    c_fused = fused->cov;
    if (err.dot(fused->cov.ldlt().solve(err)) <= k2) ++inside;
  }
  Eigen::Vector2d mean_error;
  const Eigen::Matrix2d sample = SampleCovariance<2>(errors, &mean_error);
  EXPECT_TRUE(CovarianceAgrees(sample, c_fused, 0.05));
  // Unbiased: the mean error is within 4 standard errors of zero.
  EXPECT_LT(mean_error.x() * mean_error.x() / c_fused(0, 0) * samples, 16.0);
  EXPECT_LT(mean_error.y() * mean_error.y() / c_fused(1, 1) * samples, 16.0);
  EXPECT_NEAR(static_cast<double>(inside) / samples, 0.95, 0.006);
}

TEST(FuseTest, UwbAndCameraModelsFuseAsInFigure12) {
  // Tag at x = 4 m straight ahead: UWB is uncertain laterally (y), the camera
  // in depth (x); the fused ellipse is tighter than both in both directions.
  const UwbConfig uwb = UwbConfig::PaperDefault();
  const Eigen::Vector2d truth(4.0, 0.0);
  auto u = SolveTwoAnchors(uwb, (truth - uwb.anchors[0].p_RA).norm(),
                           (truth - uwb.anchors[1].p_RA).norm(), 0.05, 0.05);
  ASSERT_TRUE(u.ok());
  const CameraConfig camera = CameraConfig::PaperDefault();
  PixelMeasurement m;
  m.pixel = {camera.intrinsics.cx, camera.intrinsics.cy};
  m.depth_m = 4.0;
  auto c = BackProject(camera, m);
  ASSERT_TRUE(c.ok());
  EXPECT_GT(u->front.cov(1, 1), u->front.cov(0, 0));        // UWB: lateral dominant
  EXPECT_GT(c->ground_R.cov(0, 0), c->ground_R.cov(1, 1));  // camera: depth dominant
  auto fused = Fuse(std::vector<Gaussian2>{u->front, c->ground_R});
  ASSERT_TRUE(fused.ok());
  for (int i = 0; i < 2; ++i) {
    EXPECT_LT(fused->cov(i, i), u->front.cov(i, i));
    EXPECT_LT(fused->cov(i, i), c->ground_R.cov(i, i));
  }
  EXPECT_TRUE(fused->mean.isApprox(truth, 1e-9));
}

// ---------------------------------------------------------------- FuseRanges

// A camera-like prior at `mean`: sigma_radial along the line of sight from the
// origin, sigma_tangential across it.
Gaussian2 CameraPriorAt(const Eigen::Vector2d& mean, double sigma_radial, double sigma_tangential) {
  const Eigen::Vector2d u = mean.normalized();
  const Eigen::Vector2d v(-u.y(), u.x());
  Gaussian2 g;
  g.mean = mean;
  g.cov = sigma_radial * sigma_radial * u * u.transpose() +
          sigma_tangential * sigma_tangential * v * v.transpose();
  return g;
}

std::vector<RangeObservation> RangesTo(const UwbConfig& uwb, const Eigen::Vector2d& p,
                                       const std::vector<double>& noise, double sigma) {
  std::vector<RangeObservation> out;
  for (size_t i = 0; i < uwb.anchors.size(); ++i) {
    out.push_back({uwb.anchors[i].p_RA, (p - uwb.anchors[i].p_RA).norm() + noise[i], sigma});
  }
  return out;
}

// The cost FuseRanges minimises, with R = diag(sigma_i^2) (no baseline term).
double RangeFusionCost(const Gaussian2& prior, const std::vector<RangeObservation>& ranges,
                       const Eigen::Vector2d& p) {
  const Eigen::Vector2d d = p - prior.mean;
  double cost = d.dot(prior.cov.ldlt().solve(d));
  for (const RangeObservation& r : ranges) {
    const double residual = r.range_m - (p - r.anchor).norm();
    cost += residual * residual / (r.sigma_m * r.sigma_m);
  }
  return cost;
}

TEST(FuseRangesTest, IsTheStationaryPointWithTheGaussNewtonCovariance) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  const Gaussian2 prior = CameraPriorAt({3.9, 0.62}, 0.15, 0.02);
  const std::vector<RangeObservation> ranges = RangesTo(uwb, {4.0, 0.5}, {0.04, -0.03}, 0.05);
  auto fused = FuseRanges(prior, ranges);
  ASSERT_TRUE(fused.ok()) << fused.status();
  // Central differences of the cost vanish at the returned mean.
  const double h = 1e-6;
  for (int i = 0; i < 2; ++i) {
    Eigen::Vector2d step = Eigen::Vector2d::Zero();
    step(i) = h;
    const double gradient = (RangeFusionCost(prior, ranges, fused->mean + step) -
                             RangeFusionCost(prior, ranges, fused->mean - step)) /
                            (2 * h);
    EXPECT_NEAR(gradient, 0.0, 1e-4) << "axis " << i;
  }
  // Covariance: (C^-1 + H^T R^-1 H)^-1 with H by central differences of |p - a_i|.
  Eigen::Matrix2d information = prior.cov.inverse();
  for (const RangeObservation& r : ranges) {
    Eigen::RowVector2d row;
    for (int i = 0; i < 2; ++i) {
      Eigen::Vector2d step = Eigen::Vector2d::Zero();
      step(i) = h;
      row(i) = ((fused->mean + step - r.anchor).norm() - (fused->mean - step - r.anchor).norm()) /
               (2 * h);
    }
    information += row.transpose() * row / (r.sigma_m * r.sigma_m);
  }
  EXPECT_TRUE(fused->cov.isApprox(information.inverse(), 1e-6)) << fused->cov;
  EXPECT_TRUE(IsSymmetricPsd<2>(fused->cov));
}

TEST(FuseRangesTest, AgreeingExactInputsGiveTheTruthAndShrinkBothAxes) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  const Eigen::Vector2d truth(4.0, 0.0);
  const Gaussian2 prior = CameraPriorAt(truth, 0.15, 0.02);
  auto fused = FuseRanges(prior, RangesTo(uwb, truth, {0.0, 0.0}, 0.05), uwb.baseline_sigma_m);
  ASSERT_TRUE(fused.ok()) << fused.status();
  EXPECT_TRUE(fused->mean.isApprox(truth, 1e-9)) << fused->mean.transpose();
  EXPECT_LT(fused->cov(0, 0), 0.05 * 0.05);       // range from the UWB
  EXPECT_LT(fused->cov(1, 1), prior.cov(1, 1));  // bearing from the camera, a little better
}

TEST(FuseRangesTest, BaselineUncertaintyOnlyWidens) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  // Agreeing inputs: both converge to the same point, so the covariances are
  // linearised at the same place and differ by the spacing's term alone.
  const Gaussian2 prior = CameraPriorAt({2.05, 1.45}, 0.10, 0.02);
  const auto ranges = RangesTo(uwb, {2.05, 1.45}, {0.0, 0.0}, 0.05);
  auto without = FuseRanges(prior, ranges, 0.0);
  auto with = FuseRanges(prior, ranges, 0.05);
  ASSERT_TRUE(without.ok() && with.ok());
  EXPECT_GT(MinEigenvalue<2>(with->cov - without->cov), -1e-15);
  EXPECT_GT((with->cov - without->cov).trace(), 1e-7);
  // With more than two ranges the spacing of a pair means nothing: ignored.
  auto three = ranges;
  three.push_back({Eigen::Vector2d(-0.3, 0.0), (Eigen::Vector2d(2.05, 1.45) -
                                                Eigen::Vector2d(-0.3, 0.0)).norm(), 0.05});
  auto three_without = FuseRanges(prior, three, 0.0);
  auto three_with = FuseRanges(prior, three, 0.05);
  ASSERT_TRUE(three_without.ok() && three_with.ok());
  EXPECT_TRUE(three_with->cov.isApprox(three_without->cov, 1e-12));
}

// Monte Carlo of the per-frame pair (decisions/0012): the tag ahead and to the
// side, the camera's fix precise across its ray and poor along it, the ranges
// noisy. Fusing the ranges at the fused point is consistent (NEES chi-square
// with 2 dof) and more accurate than fusing the closed-form fix, whose
// covariance is linearised at the fix: its lateral error tilts the fix's
// precise axis, and the camera's poor range lets that tilt move the result.
TEST(FuseRangesTest, MonteCarloIsConsistentAndBeatsFusingTheClosedFormFix) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  const Eigen::Vector2d truth(4.0, 0.8);
  const double sigma_range = 0.05;
  const Gaussian2 camera_model = CameraPriorAt(truth, 0.15, 0.02);
  const Eigen::Matrix2d L = camera_model.cov.llt().matrixL();
  std::mt19937_64 rng(kSeed + 7);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double k2 = ChiSquare2Quantile(0.95);
  const int samples = 20000;
  int inside = 0;
  double nees_sum = 0.0;
  Eigen::Vector2d sse_ranges = Eigen::Vector2d::Zero(), sse_fix = Eigen::Vector2d::Zero();
  for (int i = 0; i < samples; ++i) {
    Gaussian2 camera = camera_model;
    camera.mean = truth + L * Eigen::Vector2d(n01(rng), n01(rng));
    const auto ranges =
        RangesTo(uwb, truth, {sigma_range * n01(rng), sigma_range * n01(rng)}, sigma_range);
    auto fused = FuseRanges(camera, ranges);
    ASSERT_TRUE(fused.ok()) << fused.status();
    const Eigen::Vector2d err = fused->mean - truth;
    const double nees = err.dot(fused->cov.ldlt().solve(err));
    nees_sum += nees;
    if (nees <= k2) ++inside;
    sse_ranges += err.cwiseAbs2();
    auto fix = SolveTwoAnchors(uwb, ranges[0].range_m, ranges[1].range_m, sigma_range,
                               sigma_range);
    ASSERT_TRUE(fix.ok()) << fix.status();
    auto paper = Fuse(std::vector<Gaussian2>{fix->front, camera});
    ASSERT_TRUE(paper.ok());
    sse_fix += (paper->mean - truth).cwiseAbs2();
  }
  const double coverage = static_cast<double>(inside) / samples;
  // Binomial standard error of a 95 % coverage over 20000 samples: 0.0015.
  EXPECT_NEAR(coverage, 0.95, 0.006);
  EXPECT_NEAR(nees_sum / samples, 2.0, 0.1);
  const Eigen::Vector2d rmse_ranges = (sse_ranges / samples).cwiseSqrt();
  const Eigen::Vector2d rmse_fix = (sse_fix / samples).cwiseSqrt();
  std::cout << "RMSE x/y ranges at the fused point " << rmse_ranges.transpose()
            << ", closed-form fix " << rmse_fix.transpose() << "\n";
  EXPECT_LT(rmse_ranges.norm(), 0.9 * rmse_fix.norm());
  EXPECT_LT(rmse_ranges.x(), rmse_fix.x());
  EXPECT_LT(rmse_ranges.y(), rmse_fix.y());
}

TEST(FuseRangesTest, ErrorsNameTheInput) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  const Gaussian2 prior = CameraPriorAt({3.0, 0.0}, 0.15, 0.02);
  const auto ranges = RangesTo(uwb, {3.0, 0.0}, {0.0, 0.0}, 0.05);
  auto none = FuseRanges(prior, {});
  ASSERT_FALSE(none.ok());
  EXPECT_THAT(none.status().message(), HasSubstr("at least one range"));

  auto nan_range = ranges;
  nan_range[1].range_m = std::numeric_limits<double>::quiet_NaN();
  auto n = FuseRanges(prior, nan_range);
  ASSERT_FALSE(n.ok());
  EXPECT_THAT(n.status().message(), HasSubstr("range 1"));

  auto zero_sigma = ranges;
  zero_sigma[0].sigma_m = 0.0;
  auto z = FuseRanges(prior, zero_sigma);
  ASSERT_FALSE(z.ok());
  EXPECT_THAT(z.status().message(), HasSubstr("sigma must be positive"));

  Gaussian2 singular = prior;
  singular.cov << 1.0, 1.0, 1.0, 1.0;
  auto s = FuseRanges(singular, ranges);
  ASSERT_FALSE(s.ok());
  EXPECT_THAT(s.status().message(), HasSubstr("prior"));

  EXPECT_FALSE(FuseRanges(prior, ranges, -0.01).ok());
  // A prior centred on an anchor: the range has no direction there.
  Gaussian2 on_anchor = prior;
  on_anchor.mean = uwb.anchors[0].p_RA;
  auto a = FuseRanges(on_anchor, ranges);
  ASSERT_FALSE(a.ok());
  EXPECT_THAT(a.status().message(), HasSubstr("anchor 0"));
}

// ---------------------------------------------------------------- Mahalanobis

TEST(MahalanobisTest, KnownValue) {
  // C_a + C_b = diag(1, 4), delta = (1, 2): 1/1 + 4/4 = 2.
  const Gaussian2 a = Make(1.0, 2.0, 0.5, 0.0, 3.0);
  const Gaussian2 b = Make(0.0, 0.0, 0.5, 0.0, 1.0);
  auto m2 = MahalanobisSquared(a, b);
  ASSERT_TRUE(m2.ok());
  EXPECT_NEAR(*m2, 2.0, 1e-14);
  // Correlated: S = [[2, 1], [1, 2]], delta = (1, -1): delta^T S^-1 delta = 2.
  const Gaussian2 c = Make(1.0, -1.0, 1.0, 0.5, 1.0);
  const Gaussian2 d = Make(0.0, 0.0, 1.0, 0.5, 1.0);
  auto m2c = MahalanobisSquared(c, d);
  ASSERT_TRUE(m2c.ok());
  EXPECT_NEAR(*m2c, 2.0, 1e-14);
  // Symmetric in its arguments.
  EXPECT_NEAR(*MahalanobisSquared(d, c), *m2c, 1e-15);
}

TEST(MahalanobisTest, SingularInputsAreFineWhenTheSumIsNot) {
  const Gaussian2 line_x = Make(0.0, 0.0, 1.0, 0.0, 0.0);
  const Gaussian2 line_y = Make(1.0, 1.0, 0.0, 0.0, 1.0);
  auto m2 = MahalanobisSquared(line_x, line_y);
  ASSERT_TRUE(m2.ok());
  EXPECT_NEAR(*m2, 2.0, 1e-14);
  EXPECT_FALSE(MahalanobisSquared(line_x, line_x).ok());  // sum singular
  Gaussian2 nan = line_x;
  nan.mean.y() = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(MahalanobisSquared(nan, line_y).ok());
}

TEST(ConsistentTest, UsesTheChiSquareQuantile) {
  const Gaussian2 a = Make(0.0, 0.0, 0.5, 0.0, 0.5);  // S = I
  Gaussian2 b = Make(0.0, 0.0, 0.5, 0.0, 0.5);
  const double k2 = ChiSquare2Quantile(0.99);  // 9.21
  b.mean.x() = std::sqrt(k2) - 1e-6;
  EXPECT_TRUE(*Consistent(a, b));
  b.mean.x() = std::sqrt(k2) + 1e-6;
  EXPECT_FALSE(*Consistent(a, b));
  EXPECT_TRUE(*Consistent(a, b, 0.999));
  EXPECT_FALSE(Consistent(a, b, 1.0).ok());
  EXPECT_FALSE(Consistent(a, b, 0.0).ok());
  EXPECT_FALSE(Consistent(a, b, std::numeric_limits<double>::quiet_NaN()).ok());
}

}  // namespace
}  // namespace tether::models
