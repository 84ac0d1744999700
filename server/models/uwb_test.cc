#include "server/models/uwb.h"

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/models/test_util.h"

namespace tether::models {
namespace {

using testing::CovarianceAgrees;
using ::testing::HasSubstr;
using testing::IsSymmetricPsd;
using testing::kSeed;
using testing::Mahalanobis2;
using testing::MinEigenvalue;
using testing::NumericJacobian;
using testing::SampleCovariance;

constexpr double kPi = 3.14159265358979323846;

// Independent evaluation of eq. 4-5 (expanded form, as printed in the paper).
Eigen::Vector2d SolveSt(double d1, double d2, double d3) {
  const double s = (d2 * d2 - d1 * d1) / (2.0 * d3);
  const double a = d1 * d1 - d2 * d2;
  const double q = 2.0 * (d1 * d1 + d2 * d2) - d3 * d3 - a * a / (d3 * d3);
  return {s, 0.5 * std::sqrt(q)};
}

// dQ/d(d1, d2, d3), written out independently of uwb.cc.
Eigen::Vector3d DqDd(double d1, double d2, double d3) {
  const double a = d1 * d1 - d2 * d2;
  return {4 * d1 - 4 * d1 * a / (d3 * d3), 4 * d2 + 4 * d2 * a / (d3 * d3),
          -2 * d3 + 2 * a * a / (d3 * d3 * d3)};
}

// Two anchors with midpoint m, generic anchor at m + (d3/2) e, master at m - (d3/2) e.
UwbConfig Layout(const Eigen::Vector2d& m, double heading_rad, double d3, double sigma,
                 double sigma3) {
  const Eigen::Vector2d e(std::cos(heading_rad), std::sin(heading_rad));
  UwbConfig config;
  config.anchors.resize(2);
  config.anchors[0].id = "generic";
  config.anchors[0].p_RA = m + 0.5 * d3 * e;
  config.anchors[0].sigma_m = sigma;
  config.anchors[1].id = "master";
  config.anchors[1].p_RA = m - 0.5 * d3 * e;
  config.anchors[1].sigma_m = sigma;
  config.baseline_sigma_m = sigma3;
  return config;
}

struct Geometry {
  Eigen::Vector2d m, e, n;
};
Geometry BaselineGeometry(const UwbConfig& config) {
  Geometry g;
  g.m = 0.5 * (config.anchors[0].p_RA + config.anchors[1].p_RA);
  g.e = (config.anchors[0].p_RA - config.anchors[1].p_RA).normalized();
  g.n = Eigen::Vector2d(-g.e.y(), g.e.x());
  return g;
}

Eigen::Vector2d TagAt(const UwbConfig& config, double s, double t) {
  const Geometry g = BaselineGeometry(config);
  return g.m + s * g.e + t * g.n;
}

double Range(const Eigen::Vector2d& a, const Eigen::Vector2d& b) { return (a - b).norm(); }

// The linearised covariance in R without any regularisation: Rot J C_d J^T Rot^T.
Eigen::Matrix2d UnregularisedCovariance(const UwbConfig& config, double d1, double d2,
                                        double sigma1, double sigma2) {
  const Geometry g = BaselineGeometry(config);
  const double d3 = Range(config.anchors[0].p_RA, config.anchors[1].p_RA);
  const Eigen::Matrix<double, 2, 3> J = BaselineJacobian(d1, d2, d3);
  const Eigen::Vector3d var(sigma1 * sigma1, sigma2 * sigma2,
                            config.baseline_sigma_m * config.baseline_sigma_m);
  Eigen::Matrix2d rot;
  rot << g.e, g.n;
  return rot * J * var.asDiagonal() * J.transpose() * rot.transpose();
}

// ---------------------------------------------------------------- layout

TEST(UwbConfigTest, PaperDefaultLayout) {
  const UwbConfig config = UwbConfig::PaperDefault();
  ASSERT_EQ(config.anchors.size(), 2u);
  EXPECT_EQ(config.anchors[0].id, "generic");
  EXPECT_EQ(config.anchors[1].id, "master");
  EXPECT_EQ(config.anchors[0].p_RA, Eigen::Vector2d(0.0, -0.3));
  EXPECT_EQ(config.anchors[1].p_RA, Eigen::Vector2d(0.0, 0.3));
  EXPECT_EQ(config.anchors[0].sigma_m, 0.05);
  EXPECT_EQ(config.anchors[1].sigma_m, 0.05);
  EXPECT_EQ(config.baseline_sigma_m, 0.01);
  EXPECT_EQ(UwbConfig::PaperDefault(1.0).anchors[1].p_RA, Eigen::Vector2d(0.0, 0.5));
  // n = e rotated +90 deg points forward (+x_R) in the default layout.
  EXPECT_TRUE(BaselineGeometry(config).n.isApprox(Eigen::Vector2d(1.0, 0.0)));
}

// ---------------------------------------------------------------- closed form

TEST(SolveTwoAnchorsTest, RecoversTagExactlyInDefaultLayout) {
  const UwbConfig config = UwbConfig::PaperDefault();
  const Eigen::Vector2d a1 = config.anchors[0].p_RA;
  const Eigen::Vector2d a2 = config.anchors[1].p_RA;
  for (const Eigen::Vector2d& p :
       {Eigen::Vector2d(2.0, 0.0), Eigen::Vector2d(4.0, 1.5), Eigen::Vector2d(0.5, -2.0),
        Eigen::Vector2d(7.0, -0.1), Eigen::Vector2d(0.05, 0.2)}) {
    auto fix = SolveTwoAnchors(config, Range(p, a1), Range(p, a2), 0.05, 0.05);
    ASSERT_TRUE(fix.ok()) << fix.status();
    EXPECT_NEAR((fix->front.mean - p).norm(), 0.0, 1e-12) << p.transpose();
    // The mirror solution is the reflection across the baseline (x = 0).
    EXPECT_NEAR((fix->back.mean - Eigen::Vector2d(-p.x(), p.y())).norm(), 0.0, 1e-12);
    // A tag behind the robot is the back solution of the same ranges.
    const Eigen::Vector2d behind(-p.x(), p.y());
    auto fix_behind = SolveTwoAnchors(config, Range(behind, a1), Range(behind, a2), 0.05, 0.05);
    ASSERT_TRUE(fix_behind.ok());
    EXPECT_NEAR((fix_behind->back.mean - behind).norm(), 0.0, 1e-12);
  }
}

TEST(SolveTwoAnchorsTest, RecoversTagExactlyInRotatedTranslatedLayout) {
  const UwbConfig config = Layout({1.3, -0.7}, 2.2, 0.85, 0.05, 0.01);
  const Geometry g = BaselineGeometry(config);
  for (double s : {-3.0, -0.2, 0.0, 0.3, 2.5}) {
    for (double t : {0.4, 1.0, 6.0}) {
      for (double side : {1.0, -1.0}) {
        const Eigen::Vector2d p = g.m + s * g.e + side * t * g.n;
        auto fix = SolveTwoAnchors(config, Range(p, config.anchors[0].p_RA),
                                   Range(p, config.anchors[1].p_RA), 0.05, 0.05);
        ASSERT_TRUE(fix.ok()) << fix.status();
        const Eigen::Vector2d& hit = side > 0 ? fix->front.mean : fix->back.mean;
        const Eigen::Vector2d& mirror = side > 0 ? fix->back.mean : fix->front.mean;
        EXPECT_NEAR((hit - p).norm(), 0.0, 1e-11) << "s=" << s << " t=" << t;
        EXPECT_NEAR((mirror - (g.m + s * g.e - side * t * g.n)).norm(), 0.0, 1e-11);
        EXPECT_TRUE(IsSymmetricPsd<2>(fix->front.cov));
        EXPECT_TRUE(IsSymmetricPsd<2>(fix->back.cov));
      }
    }
  }
}

TEST(SolveTwoAnchorsTest, BackCovarianceIsTheMirrorOfFront) {
  const UwbConfig config = UwbConfig::PaperDefault();
  auto fix = SolveTwoAnchors(config, 3.1, 3.4, 0.05, 0.07);
  ASSERT_TRUE(fix.ok());
  // Reflection across the baseline (x -> -x) flips the sign of xy only.
  EXPECT_DOUBLE_EQ(fix->back.cov(0, 0), fix->front.cov(0, 0));
  EXPECT_DOUBLE_EQ(fix->back.cov(1, 1), fix->front.cov(1, 1));
  EXPECT_DOUBLE_EQ(fix->back.cov(0, 1), -fix->front.cov(0, 1));
  EXPECT_NE(fix->front.cov(0, 1), 0.0);
}

// ---------------------------------------------------------------- Jacobian

TEST(BaselineJacobianTest, MatchesCentralFiniteDifferences) {
  std::mt19937_64 rng(kSeed);
  std::uniform_real_distribution<double> range(0.3, 12.0);
  std::uniform_real_distribution<double> baseline(0.2, 2.0);
  int checked = 0;
  while (checked < 500) {
    const double d3 = baseline(rng);
    const double d1 = range(rng);
    const double d2 = range(rng);
    const double a = d1 * d1 - d2 * d2;
    const double q = 2.0 * (d1 * d1 + d2 * d2) - d3 * d3 - a * a / (d3 * d3);
    // Stay away from the baseline, where t = sqrt(Q)/2 has unbounded curvature
    // and central differences lose accuracy.
    if (q < 0.05 * (d1 * d1 + d2 * d2)) continue;
    const Eigen::Vector3d d(d1, d2, d3);
    const auto f = [](const Eigen::Vector3d& x) { return SolveSt(x(0), x(1), x(2)); };
    const Eigen::Matrix<double, 2, 3> numeric = NumericJacobian<2, 3>(f, d, 1e-6);
    const Eigen::Matrix<double, 2, 3> analytic = BaselineJacobian(d1, d2, d3);
    const double scale = std::max(1.0, numeric.cwiseAbs().maxCoeff());
    EXPECT_LT((analytic - numeric).cwiseAbs().maxCoeff(), 1e-6 * scale)
        << "d = " << d.transpose() << "\nanalytic\n"
        << analytic << "\nnumeric\n"
        << numeric;
    ++checked;
  }
}

TEST(BaselineJacobianTest, PaperEq8SecondRowNeedsOneOver4SqrtQAndSignOfD3Term) {
  // The paper's eq. 8 prints dQ/dd in the second row, without 1/(4 sqrt Q),
  // and with dQ/dd3 = 2 d3 - 2 a^2/d3^3 (sign flipped). Check the corrected form.
  const double d1 = 3.0, d2 = 3.4, d3 = 0.6;
  const Eigen::Matrix<double, 2, 3> J = BaselineJacobian(d1, d2, d3);
  const double a = d1 * d1 - d2 * d2;
  const double q = 2.0 * (d1 * d1 + d2 * d2) - d3 * d3 - a * a / (d3 * d3);
  const Eigen::Vector3d dq = DqDd(d1, d2, d3);
  EXPECT_NEAR(J(1, 2), dq(2) / (4.0 * std::sqrt(q)), 1e-12);
  EXPECT_LT(J(1, 2) * (2 * d3 - 2 * a * a / (d3 * d3 * d3)), 0.0);  // opposite sign to print
  EXPECT_NEAR(J(0, 2), a / (2 * d3 * d3), 1e-12);
}

TEST(BaselineJacobianTest, TRowIsNaNWhereQIsNotPositive) {
  const Eigen::Matrix<double, 2, 3> J = BaselineJacobian(1.0, 2.0, 0.6);  // |d1 - d2| > d3
  EXPECT_TRUE(std::isnan(J(1, 0)));
  EXPECT_TRUE(std::isfinite(J(0, 0)));
}

// ---------------------------------------------------------------- eq. 10

TEST(UwbCovarianceTest, Eq10SymmetricCaseExactFromJacobian) {
  const double d3 = 0.6, sigma = 0.05, sigma3 = 0.01;
  for (double d : {0.5, 1.0, 2.0, 5.0, 10.0}) {
    const Eigen::Matrix<double, 2, 3> J = BaselineJacobian(d, d, d3);
    const Eigen::Matrix2d C =
        J * Eigen::Vector3d(sigma * sigma, sigma * sigma, sigma3 * sigma3).asDiagonal() *
        J.transpose();
    const double c11 = 2 * d * d * sigma * sigma / (d3 * d3);
    const double c22 = 2 * d * d * sigma * sigma / (4 * d * d - d3 * d3) +
                       d3 * d3 * sigma3 * sigma3 / (4 * (4 * d * d - d3 * d3));
    EXPECT_NEAR(C(0, 0), c11, 1e-14 * c11) << d;
    EXPECT_NEAR(C(1, 1), c22, 1e-14 * c22) << d;
    EXPECT_NEAR(C(0, 1), 0.0, 1e-15) << d;
  }
}

TEST(UwbCovarianceTest, Eq10SymmetricCaseFromSolverFarFromBaseline) {
  const double d3 = 0.6, sigma = 0.05, sigma3 = 0.01;
  UwbConfig config = UwbConfig::PaperDefault(d3);
  config.range_circle_curvature = false;  // eq. 10 is first order
  for (double d : {2.0, 3.0, 5.0, 10.0}) {
    auto fix = SolveTwoAnchors(config, d, d, sigma, sigma);
    ASSERT_TRUE(fix.ok());
    // Default layout: s along -y_R, t along +x_R.
    const double c11 = 2 * d * d * sigma * sigma / (d3 * d3);
    const double c22 = 2 * d * d * sigma * sigma / (4 * d * d - d3 * d3) +
                       d3 * d3 * sigma3 * sigma3 / (4 * (4 * d * d - d3 * d3));
    EXPECT_NEAR(fix->front.cov(1, 1) / c11, 1.0, 1e-3) << d;
    EXPECT_NEAR(fix->front.cov(0, 0) / c22, 1.0, 1e-3) << d;
    EXPECT_NEAR(fix->front.cov(0, 1), 0.0, 1e-12) << d;
    EXPECT_FALSE(fix->near_baseline);
  }
}

TEST(UwbCovarianceTest, RegularisationNegligibleFarFromBaseline) {
  // The regularisation scale t_f grows like d sqrt(sin(bearing)) off broadside,
  // so "far" is an angle as much as a distance: within 20 deg of broadside and
  // beyond 2 m it moves the standard deviations by less than 1e-3 relative
  // (about (t_f / t)^4 / 4; 1.5e-3 at 25 deg, 1 % at 40 deg).
  UwbConfig config = Layout({0.2, 0.1}, -0.4, 0.6, 0.05, 0.01);
  config.range_circle_curvature = false;  // compared with the first-order covariance
  const Geometry g = BaselineGeometry(config);
  for (double dist : {2.0, 4.0, 8.0, 15.0}) {
    for (double bearing_deg : {-20.0, -10.0, 0.0, 10.0, 20.0}) {
      const double b = bearing_deg * kPi / 180.0;
      const Eigen::Vector2d p = g.m + dist * (std::sin(b) * g.e + std::cos(b) * g.n);
      const double d1 = Range(p, config.anchors[0].p_RA);
      const double d2 = Range(p, config.anchors[1].p_RA);
      auto fix = SolveTwoAnchors(config, d1, d2, 0.05, 0.05);
      ASSERT_TRUE(fix.ok());
      const Eigen::Matrix2d exact = UnregularisedCovariance(config, d1, d2, 0.05, 0.05);
      const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(exact);
      for (int i = 0; i < 2; ++i) {
        const Eigen::Vector2d v = eig.eigenvectors().col(i);
        const double sigma_reg = std::sqrt(v.dot(fix->front.cov * v));
        const double sigma_exact = std::sqrt(eig.eigenvalues()(i));
        EXPECT_LT(std::abs(sigma_reg / sigma_exact - 1.0), 1e-3)
            << "dist " << dist << " bearing " << bearing_deg << " axis " << i;
      }
    }
  }
}

// ---------------------------------------------------------------- Monte Carlo

// Samples ranges (and the baseline length) with Gaussian noise around a tag
// and returns the front (or back) solutions.
std::vector<Eigen::Vector2d> SampleFixes(const UwbConfig& config, const Eigen::Vector2d& p,
                                         bool front, int samples, std::mt19937_64& rng,
                                         int* failures = nullptr) {
  const Geometry g = BaselineGeometry(config);
  const double d3 = Range(config.anchors[0].p_RA, config.anchors[1].p_RA);
  const double sigma1 = config.anchors[0].sigma_m;
  const double sigma2 = config.anchors[1].sigma_m;
  const double d1 = Range(p, config.anchors[0].p_RA);
  const double d2 = Range(p, config.anchors[1].p_RA);
  std::normal_distribution<double> n01(0.0, 1.0);
  std::vector<Eigen::Vector2d> out;
  out.reserve(samples);
  UwbConfig noisy = config;
  for (int i = 0; i < samples; ++i) {
    // The configured spacing is itself uncertain (sigma3): solve with a
    // perturbed baseline about the same midpoint and direction.
    const double d3_used = d3 + config.baseline_sigma_m * n01(rng);
    noisy.anchors[0].p_RA = g.m + 0.5 * d3_used * g.e;
    noisy.anchors[1].p_RA = g.m - 0.5 * d3_used * g.e;
    auto fix =
        SolveTwoAnchors(noisy, d1 + sigma1 * n01(rng), d2 + sigma2 * n01(rng), sigma1, sigma2);
    if (!fix.ok()) {
      if (failures) ++*failures;
      continue;
    }
    out.push_back(front ? fix->front.mean : fix->back.mean);
  }
  return out;
}

TEST(UwbMonteCarloTest, LinearisedCovarianceMatchesWhereLinearisationHolds) {
  // A 2 m baseline with 2 cm ranging keeps the bearing spread small enough that
  // the curvature of the range circles is negligible from 2 to 8 m.
  const UwbConfig config = Layout({-0.4, 0.9}, 0.7, 2.0, 0.02, 0.005);
  const Geometry g = BaselineGeometry(config);
  std::mt19937_64 rng(kSeed);
  for (double dist : {2.0, 4.0, 8.0}) {
    for (double bearing_deg : {-50.0, 0.0, 30.0, 60.0}) {
      const double b = bearing_deg * kPi / 180.0;
      const Eigen::Vector2d p = g.m + dist * (std::sin(b) * g.e + std::cos(b) * g.n);
      const std::vector<Eigen::Vector2d> fixes = SampleFixes(config, p, true, 20000, rng);
      ASSERT_EQ(fixes.size(), 20000u);
      auto nominal = SolveTwoAnchors(config, Range(p, config.anchors[0].p_RA),
                                     Range(p, config.anchors[1].p_RA), 0.02, 0.02);
      ASSERT_TRUE(nominal.ok());
      EXPECT_TRUE(CovarianceAgrees(SampleCovariance<2>(fixes), nominal->front.cov, 0.10))
          << "dist " << dist << " bearing " << bearing_deg;
    }
  }
}

TEST(UwbMonteCarloTest, PaperLayoutRadialAxisNeedsTheRangeCircleCurvature) {
  // With the paper's 0.6 m baseline and 5 cm ranging the bearing spread is
  // large (0.12 rad at 8 m broadside): the lateral (major) variance is well
  // linearised, but the fix bends along the range circle. The first-order
  // covariance (eq. 10) misses the bend, so beyond about 1.5 m the radial
  // (minor) second moment about the tag exceeds it; the curvature term
  // (UwbConfig::range_circle_curvature) accounts for it.
  UwbConfig first_order = UwbConfig::PaperDefault();
  first_order.range_circle_curvature = false;
  const UwbConfig curved = UwbConfig::PaperDefault();
  std::mt19937_64 rng(kSeed + 1);
  for (double dist : {1.0, 2.0, 4.0, 8.0}) {
    const Eigen::Vector2d p(dist, 0.0);
    const std::vector<Eigen::Vector2d> fixes = SampleFixes(curved, p, true, 20000, rng);
    ASSERT_EQ(fixes.size(), 20000u);
    // Second moments about the tag: the bend also biases the fix inwards.
    Eigen::Matrix2d moment = Eigen::Matrix2d::Zero();
    for (const Eigen::Vector2d& f : fixes) moment += (f - p) * (f - p).transpose();
    moment /= static_cast<double>(fixes.size());
    const double d1 = Range(p, curved.anchors[0].p_RA), d2 = Range(p, curved.anchors[1].p_RA);
    auto linear = SolveTwoAnchors(first_order, d1, d2, 0.05, 0.05);
    auto bent = SolveTwoAnchors(curved, d1, d2, 0.05, 0.05);
    ASSERT_TRUE(linear.ok() && bent.ok());
    EXPECT_NEAR(moment(1, 1) / linear->front.cov(1, 1), 1.0, 0.10) << dist;  // lateral
    EXPECT_NEAR(bent->front.cov(1, 1), linear->front.cov(1, 1), 1e-12) << dist;
    const double first_order_ratio = moment(0, 0) / linear->front.cov(0, 0);
    const double curved_ratio = moment(0, 0) / bent->front.cov(0, 0);
    if (dist <= 1.0) {
      EXPECT_NEAR(first_order_ratio, 1.0, 0.10) << dist;
    } else if (dist >= 4.0) {
      EXPECT_GT(first_order_ratio, 1.5) << dist;
    }
    EXPECT_NEAR(curved_ratio, 1.0, 0.15) << dist;
  }
}

TEST(UwbCovarianceTest, CurvatureTermIsTheRadialMomentOfTheBend) {
  // The term added along the fix's radial direction is r^2 E[(1 - cos d)^2]
  // for a bearing error d ~ N(0, sigma_t^2 / r^2): checked against a Monte
  // Carlo of d, and against 3 sigma_t^4 / (4 r^2) where sigma_t / r is small.
  UwbConfig first_order = Layout({0.3, -0.2}, 0.5, 0.6, 0.05, 0.01);
  first_order.range_circle_curvature = false;
  UwbConfig curved = first_order;
  curved.range_circle_curvature = true;
  const Geometry g = BaselineGeometry(curved);
  std::mt19937_64 rng(kSeed + 2);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (double dist : {1.5, 3.0, 6.0}) {
    for (double bearing_deg : {-40.0, 0.0, 25.0}) {
      const double b = bearing_deg * kPi / 180.0;
      const Eigen::Vector2d p = g.m + dist * (std::sin(b) * g.e + std::cos(b) * g.n);
      const double d1 = Range(p, curved.anchors[0].p_RA), d2 = Range(p, curved.anchors[1].p_RA);
      auto linear = SolveTwoAnchors(first_order, d1, d2, 0.05, 0.05);
      auto bent = SolveTwoAnchors(curved, d1, d2, 0.05, 0.05);
      ASSERT_TRUE(linear.ok() && bent.ok());
      for (const auto& [lin, cur] : {std::pair{&linear->front, &bent->front},
                                     std::pair{&linear->back, &bent->back}}) {
        const Eigen::Vector2d d = lin->mean - g.m;
        const double r = d.norm();
        const Eigen::Vector2d u_r = d / r, u_t(-u_r.y(), u_r.x());
        const double sigma_t = std::sqrt(u_t.dot(lin->cov * u_t));
        const Eigen::Matrix2d added = cur->cov - lin->cov;
        const double bend = u_r.dot(added * u_r);
        // Only along u_r.
        EXPECT_NEAR(u_t.dot(added * u_t), 0.0, 1e-12 * bend);
        EXPECT_NEAR(u_t.dot(added * u_r), 0.0, 1e-12 * bend);
        double mc = 0.0;
        constexpr int kSamples = 200000;
        for (int i = 0; i < kSamples; ++i) {
          const double delta = sigma_t / r * n01(rng);
          mc += r * r * (1.0 - std::cos(delta)) * (1.0 - std::cos(delta));
        }
        mc /= kSamples;
        EXPECT_NEAR(bend / mc, 1.0, 0.03) << dist << " m, " << bearing_deg << " deg";
        const double small_angle = 3.0 * std::pow(sigma_t, 4) / (4.0 * r * r);
        EXPECT_NEAR(bend / small_angle, 1.0, 4.0 * (sigma_t / r) * (sigma_t / r) + 1e-6);
      }
    }
  }
}

// ---------------------------------------------------------------- near the baseline

TEST(UwbNearBaselineTest, OnTheBaselineFinitePsdAndMatchesExactRms) {
  const UwbConfig config = UwbConfig::PaperDefault();
  const double d3 = 0.6, sigma = 0.05, sigma3 = 0.01;
  // Beyond the master, beyond the generic anchor, and between them.
  for (double s : {-4.0, -1.0, 0.1, 0.25, 2.0, 6.0}) {
    const Eigen::Vector2d p = TagAt(config, s, 0.0);
    const double d1 = Range(p, config.anchors[0].p_RA);
    const double d2 = Range(p, config.anchors[1].p_RA);
    auto fix = SolveTwoAnchors(config, d1, d2, sigma, sigma);
    ASSERT_TRUE(fix.ok()) << fix.status();
    EXPECT_TRUE(fix->near_baseline);
    EXPECT_TRUE(IsSymmetricPsd<2>(fix->front.cov)) << s;
    EXPECT_GT(MinEigenvalue<2>(fix->front.cov), 0.0);
    EXPECT_NEAR((fix->front.mean - p).norm(), 0.0, 1e-6);
    // At Q = 0 the reported sigma_t is the RMS of sqrt(max(0, Q))/2 for
    // Q ~ N(0, sigma_Q^2): sqrt(sigma_Q / (4 sqrt(2 pi))).
    const Eigen::Vector3d dq = DqDd(d1, d2, d3);
    const double sigma_q = dq.cwiseProduct(Eigen::Vector3d(sigma, sigma, sigma3)).norm();
    const double sigma_t_expected = std::sqrt(sigma_q / (4.0 * std::sqrt(2.0 * kPi)));
    const Eigen::Vector2d n = BaselineGeometry(config).n;
    EXPECT_NEAR(std::sqrt(n.dot(fix->front.cov * n)) / sigma_t_expected, 1.0, 1e-3) << s;
  }
}

TEST(UwbNearBaselineTest, UncertaintyGrowsTowardsTheBaseline) {
  // Moving a tag towards the baseline, sigma_t keeps growing and then
  // saturates (within t_f ~ 0.9 m here): the regularised model is not capped at
  // the value a far-field point would suggest, and exceeds the unregularised
  // value at t = 1 m.
  const UwbConfig config = UwbConfig::PaperDefault();
  const Eigen::Vector2d n = BaselineGeometry(config).n;
  double previous = 0.0;
  for (double t : {2.0, 1.5, 1.0, 0.6, 0.3, 0.1, 0.0}) {
    const Eigen::Vector2d p = TagAt(config, 2.0, t);
    auto fix = SolveTwoAnchors(config, Range(p, config.anchors[0].p_RA),
                               Range(p, config.anchors[1].p_RA), 0.05, 0.05);
    ASSERT_TRUE(fix.ok());
    const double sigma_t = std::sqrt(n.dot(fix->front.cov * n));
    if (t >= 0.3) {
      EXPECT_GT(sigma_t, previous) << t;
    } else {
      EXPECT_NEAR(sigma_t / previous, 1.0, 0.01) << t;  // saturated
    }
    previous = sigma_t;
  }
  // Unregularised sigma_t at t = 1 m (about 2 t_f here) versus on the baseline.
  const Eigen::Vector2d p1 = TagAt(config, 2.0, 1.0);
  const Eigen::Matrix2d far = UnregularisedCovariance(
      config, Range(p1, config.anchors[0].p_RA), Range(p1, config.anchors[1].p_RA), 0.05, 0.05);
  EXPECT_GT(previous, std::sqrt(n.dot(far * n)));
}

TEST(UwbNearBaselineTest, MonteCarloCoverageIsSane) {
  // The fix near the baseline is far from Gaussian (folded, clamped), so 95 %
  // ellipses cannot cover exactly 95 %; the regularised covariance keeps
  // coverage near 80 % or better (without the cross-term regularisation it
  // drops below 20 % at endfire). Each sample uses its own reported covariance.
  const UwbConfig config = UwbConfig::PaperDefault();
  std::mt19937_64 rng(kSeed + 2);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double k2 = ChiSquare2Quantile(0.95);
  for (const Eigen::Vector2d& st :
       {Eigen::Vector2d(2.0, 0.0), Eigen::Vector2d(1.0, 0.0), Eigen::Vector2d(0.1, 0.0),
        Eigen::Vector2d(-3.0, 0.0), Eigen::Vector2d(2.0, 0.3), Eigen::Vector2d(3.0, 1.0)}) {
    const Eigen::Vector2d p = TagAt(config, st.x(), st.y());
    const double d1 = Range(p, config.anchors[0].p_RA);
    const double d2 = Range(p, config.anchors[1].p_RA);
    int inside = 0, solved = 0;
    for (int i = 0; i < 20000; ++i) {
      auto fix = SolveTwoAnchors(config, d1 + 0.05 * n01(rng), d2 + 0.05 * n01(rng), 0.05, 0.05);
      if (!fix.ok()) continue;  // beyond the infeasibility tolerance: rare
      ++solved;
      ASSERT_TRUE(IsSymmetricPsd<2>(fix->front.cov));
      ASSERT_TRUE(fix->front.mean.allFinite());
      if (Mahalanobis2(fix->front.mean - p, fix->front.cov) <= k2) ++inside;
    }
    EXPECT_GT(solved, 19800) << st.transpose();
    const double coverage = static_cast<double>(inside) / solved;
    EXPECT_GT(coverage, 0.72) << "s, t = " << st.transpose();
    EXPECT_LT(coverage, 0.995) << "s, t = " << st.transpose();
  }
}

TEST(UwbNearBaselineTest, SlightlyInfeasibleRangesClampToTheBaseline) {
  const UwbConfig config = UwbConfig::PaperDefault();  // d3 = 0.6
  // d1 + d2 just below d3 (noise between the anchors): within 3 sigma_Q.
  auto between = SolveTwoAnchors(config, 0.29, 0.30, 0.05, 0.05);
  ASSERT_TRUE(between.ok()) << between.status();
  EXPECT_DOUBLE_EQ(between->front.mean.x(), 0.0);
  EXPECT_TRUE(between->near_baseline);
  EXPECT_TRUE(IsSymmetricPsd<2>(between->front.cov));
  // |d1 - d2| just above d3 (endfire).
  auto endfire = SolveTwoAnchors(config, 2.0, 2.61, 0.05, 0.05);
  ASSERT_TRUE(endfire.ok()) << endfire.status();
  EXPECT_DOUBLE_EQ(endfire->front.mean.x(), 0.0);
  EXPECT_EQ(endfire->front.mean, endfire->back.mean);
}

// ---------------------------------------------------------------- errors

TEST(SolveTwoAnchorsTest, CirclesThatDoNotMeetAreErrorsNamingTheCause) {
  const UwbConfig config = UwbConfig::PaperDefault();
  auto apart = SolveTwoAnchors(config, 0.1, 0.1, 0.05, 0.05);
  ASSERT_FALSE(apart.ok());
  EXPECT_EQ(apart.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(apart.status().message(), HasSubstr("d1 + d2 < d3"));
  auto nested = SolveTwoAnchors(config, 1.0, 2.0, 0.05, 0.05);
  ASSERT_FALSE(nested.ok());
  EXPECT_THAT(nested.status().message(), HasSubstr("|d1 - d2| > d3"));
  // Zero tolerance: any Q < 0 is an error.
  UwbConfig strict = config;
  strict.infeasibility_tolerance_sigma = 0.0;
  EXPECT_FALSE(SolveTwoAnchors(strict, 2.0, 2.61, 0.05, 0.05).ok());
}

TEST(SolveTwoAnchorsTest, InvalidInputsAreErrors) {
  const UwbConfig config = UwbConfig::PaperDefault();
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  for (const auto& [d1, d2] : std::vector<std::pair<double, double>>{{-1.0, 2.0},
                                                                     {2.0, -1.0},
                                                                     {nan, 2.0},
                                                                     {2.0, nan},
                                                                     {inf, 2.0},
                                                                     {2.0, -inf},
                                                                     {0.0, 2.0},
                                                                     {2.0, 0.0},
                                                                     {1e200, 1e200}}) {
    auto fix = SolveTwoAnchors(config, d1, d2, 0.05, 0.05);
    EXPECT_FALSE(fix.ok()) << d1 << ", " << d2;
    EXPECT_EQ(fix.status().code(), absl::StatusCode::kInvalidArgument);
  }
  for (double sigma : {0.0, -0.05, nan, inf}) {
    EXPECT_FALSE(SolveTwoAnchors(config, 2.0, 2.0, sigma, 0.05).ok()) << sigma;
    EXPECT_FALSE(SolveTwoAnchors(config, 2.0, 2.0, 0.05, sigma).ok()) << sigma;
  }
  UwbConfig zero_baseline = config;
  zero_baseline.anchors[1].p_RA = zero_baseline.anchors[0].p_RA;
  auto zero = SolveTwoAnchors(zero_baseline, 2.0, 2.0, 0.05, 0.05);
  ASSERT_FALSE(zero.ok());
  EXPECT_THAT(zero.status().message(), HasSubstr("zero baseline"));
  UwbConfig one_anchor = config;
  one_anchor.anchors.pop_back();
  auto one = SolveTwoAnchors(one_anchor, 2.0, 2.0, 0.05, 0.05);
  ASSERT_FALSE(one.ok());
  EXPECT_THAT(one.status().message(), HasSubstr("two anchors"));
  UwbConfig bad_sigma3 = config;
  bad_sigma3.baseline_sigma_m = nan;
  EXPECT_FALSE(SolveTwoAnchors(bad_sigma3, 2.0, 2.0, 0.05, 0.05).ok());
  UwbConfig nan_anchor = config;
  nan_anchor.anchors[0].p_RA.x() = nan;
  EXPECT_FALSE(SolveTwoAnchors(nan_anchor, 2.0, 2.0, 0.05, 0.05).ok());
}

// ---------------------------------------------------------------- offsets

TEST(RangeOffsetModelTest, EmptyIsZero) {
  RangeOffsetModel model;
  EXPECT_TRUE(model.empty());
  EXPECT_EQ(model.Offset(3.0), 0.0);
}

TEST(RangeOffsetModelTest, PolynomialInMeasuredDistance) {
  RangeOffsetModel model;
  model.polynomial = {0.10, -0.02, 0.001};  // 0.1 - 0.02 d + 0.001 d^2
  EXPECT_FALSE(model.empty());
  for (double d : {0.0, 1.0, 4.5, 20.0}) {
    EXPECT_NEAR(model.Offset(d), 0.10 - 0.02 * d + 0.001 * d * d, 1e-15) << d;
  }
}

TEST(RangeOffsetModelTest, TableInterpolatesAndClampsAtTheEnds) {
  RangeOffsetModel model;
  model.table = {{1.0, 0.20}, {3.0, 0.10}, {7.0, 0.30}};
  EXPECT_DOUBLE_EQ(model.Offset(0.2), 0.20);  // below the first knot: clamped
  EXPECT_DOUBLE_EQ(model.Offset(1.0), 0.20);
  EXPECT_DOUBLE_EQ(model.Offset(2.0), 0.15);
  EXPECT_DOUBLE_EQ(model.Offset(3.0), 0.10);
  EXPECT_DOUBLE_EQ(model.Offset(6.0), 0.25);
  EXPECT_DOUBLE_EQ(model.Offset(7.0), 0.30);
  EXPECT_DOUBLE_EQ(model.Offset(50.0), 0.30);  // above the last knot: clamped
  RangeOffsetModel single;
  single.table = {{5.0, 0.07}};
  EXPECT_DOUBLE_EQ(single.Offset(1.0), 0.07);
  EXPECT_DOUBLE_EQ(single.Offset(9.0), 0.07);
}

TEST(CorrectRangeTest, SubtractsTheOffset) {
  UwbAnchor anchor;
  anchor.id = "generic";
  anchor.sigma_m = 0.05;
  anchor.offset.table = {{1.0, 0.20}, {3.0, 0.10}};
  ObstructionRule rule;
  UwbRange range;
  range.range_m = 2.0;
  auto corrected = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(corrected.ok());
  EXPECT_DOUBLE_EQ(corrected->range_m, 2.0 - 0.15);
  EXPECT_EQ(corrected->sigma_m, 0.05);
  EXPECT_FALSE(corrected->obstructed);
  EXPECT_FALSE(corrected->dropped);
  anchor.offset = RangeOffsetModel{};
  anchor.offset.polynomial = {0.05, 0.01};
  range.range_m = 10.0;
  corrected = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(corrected.ok());
  EXPECT_DOUBLE_EQ(corrected->range_m, 10.0 - 0.15);
}

TEST(CorrectRangeTest, InvalidRangesAreErrors) {
  UwbAnchor anchor;
  anchor.id = "master";
  ObstructionRule rule;
  for (double bad : {-0.1, std::numeric_limits<double>::quiet_NaN(),
                     std::numeric_limits<double>::infinity(), kMaxUwbRangeM + 0.001, 1e12}) {
    UwbRange range;
    range.range_m = bad;
    auto corrected = CorrectRange(anchor, rule, range);
    ASSERT_FALSE(corrected.ok()) << bad;
    EXPECT_EQ(corrected.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(corrected.status().message(), HasSubstr("master"));
  }
  // Beyond what a board reports: the same bound as the serial parsers'.
  UwbRange far;
  far.range_m = 1e12;
  EXPECT_THAT(CorrectRange(anchor, rule, far).status().message(),
              HasSubstr("UWB range is beyond 1000 m: 1e+12 m"));
  far.range_m = kMaxUwbRangeM;
  EXPECT_TRUE(CorrectRange(anchor, rule, far).ok());
}

// ---------------------------------------------------------------- obstruction

TEST(ObstructionRuleTest, PowerGapInflatesOrDrops) {
  UwbAnchor anchor;
  anchor.sigma_m = 0.05;
  ObstructionRule rule;  // max gap 6 dB, inflate x3, less 0.3 m
  UwbRange range;
  range.range_m = 4.0;
  range.diagnostics.rx_power_dbm = -80.0;
  range.diagnostics.first_path_power_dbm = -84.0;  // gap 4 dB: line of sight
  auto los = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(los.ok());
  EXPECT_FALSE(los->obstructed);
  EXPECT_EQ(los->sigma_m, 0.05);

  range.diagnostics.first_path_power_dbm = -90.0;  // gap 10 dB: NLOS
  auto inflated = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(inflated.ok());
  EXPECT_TRUE(inflated->obstructed);
  EXPECT_FALSE(inflated->dropped);
  EXPECT_NEAR(inflated->sigma_m, 0.15, 1e-15);
  EXPECT_DOUBLE_EQ(inflated->range_m, 3.7);  // the mean NLOS excess removed

  rule.policy = ObstructionPolicy::kDrop;
  auto dropped = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(dropped.ok());
  EXPECT_TRUE(dropped->obstructed);
  EXPECT_TRUE(dropped->dropped);
  EXPECT_EQ(dropped->sigma_m, 0.05);
}

TEST(ObstructionRuleTest, TheNlosBiasIsRemovedOnlyFromFlaggedRangesAndNeverBelowZero) {
  UwbAnchor anchor;
  anchor.sigma_m = 0.05;
  anchor.offset.polynomial = {0.1};
  ObstructionRule rule;
  rule.nlos_bias_m = 0.25;
  UwbRange range;
  range.range_m = 2.0;
  range.diagnostics.rx_power_dbm = -80.0;
  range.diagnostics.first_path_power_dbm = -84.0;  // line of sight: offset only
  auto los = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(los.ok());
  EXPECT_DOUBLE_EQ(los->range_m, 1.9);

  range.diagnostics.first_path_power_dbm = -90.0;  // flagged: offset and bias
  auto nlos = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(nlos.ok());
  EXPECT_DOUBLE_EQ(nlos->range_m, 1.65);

  range.range_m = 0.3;  // shorter than offset + bias: a distance stays >= 0
  auto near = CorrectRange(anchor, rule, range);
  ASSERT_TRUE(near.ok());
  EXPECT_EQ(near->range_m, 0.0);

  rule.nlos_bias_m = -0.1;
  auto bad = CorrectRange(anchor, rule, range);
  ASSERT_FALSE(bad.ok());
  EXPECT_THAT(bad.status().message(), HasSubstr("nlos_bias_m"));
}

TEST(ObstructionRuleTest, TestsWithoutTheirDiagnosticAreSkipped) {
  UwbAnchor anchor;
  ObstructionRule rule;
  rule.min_first_path_power_dbm = -95.0;
  rule.max_cir_rise_time_ns = 3.0;
  rule.policy = ObstructionPolicy::kDrop;
  UwbRange range;
  range.range_m = 4.0;
  // No diagnostics at all.
  EXPECT_FALSE(CorrectRange(anchor, rule, range)->obstructed);
  // rx without fp: the gap test cannot run; nothing else applies.
  range.diagnostics.rx_power_dbm = -60.0;
  EXPECT_FALSE(CorrectRange(anchor, rule, range)->obstructed);
  // Weak first path alone triggers the fp test.
  range.diagnostics = {};
  range.diagnostics.first_path_power_dbm = -100.0;
  EXPECT_TRUE(CorrectRange(anchor, rule, range)->dropped);
  // Slow CIR rise alone triggers the rise-time test.
  range.diagnostics = {};
  range.diagnostics.cir_rise_time_ns = 5.0;
  EXPECT_TRUE(CorrectRange(anchor, rule, range)->dropped);
  range.diagnostics.cir_rise_time_ns = 1.0;
  EXPECT_FALSE(CorrectRange(anchor, rule, range)->dropped);
  // A disabled test is skipped even with its diagnostic present.
  rule.max_power_gap_db.reset();
  range.diagnostics = {};
  range.diagnostics.rx_power_dbm = -70.0;
  range.diagnostics.first_path_power_dbm = -90.0;
  EXPECT_FALSE(CorrectRange(anchor, rule, range)->obstructed);
}

// ---------------------------------------------------------------- multi-anchor

std::vector<UwbAnchor> Anchors(const std::vector<Eigen::Vector2d>& positions, double sigma) {
  std::vector<UwbAnchor> anchors;
  for (size_t i = 0; i < positions.size(); ++i) {
    UwbAnchor a;
    a.id = "a" + std::to_string(i);
    a.p_RA = positions[i];
    a.sigma_m = sigma;
    anchors.push_back(a);
  }
  return anchors;
}

std::vector<CorrectedRange> ExactRanges(const std::vector<UwbAnchor>& anchors,
                                        const Eigen::Vector2d& p) {
  std::vector<CorrectedRange> ranges;
  for (const auto& a : anchors) ranges.push_back({Range(p, a.p_RA), a.sigma_m, false, false});
  return ranges;
}

TEST(SolveMultiAnchorTest, RecoversPositionWithThreeAndFourAnchors) {
  const auto three = Anchors({{0.0, -0.3}, {0.0, 0.3}, {-0.4, 0.0}}, 0.05);
  const auto four = Anchors({{0.3, -0.3}, {0.3, 0.3}, {-0.3, 0.3}, {-0.3, -0.3}}, 0.05);
  for (const auto* anchors : {&three, &four}) {
    for (const Eigen::Vector2d& p : {Eigen::Vector2d(3.0, 0.5), Eigen::Vector2d(-2.0, 4.0),
                                     Eigen::Vector2d(0.1, -0.05), Eigen::Vector2d(8.0, -6.0)}) {
      auto fix = SolveMultiAnchor(*anchors, ExactRanges(*anchors, p));
      ASSERT_TRUE(fix.ok()) << fix.status();
      EXPECT_NEAR((fix->mean - p).norm(), 0.0, 1e-9) << p.transpose();
      EXPECT_TRUE(IsSymmetricPsd<2>(fix->cov));
    }
  }
}

TEST(SolveMultiAnchorTest, CovarianceMatchesMonteCarlo) {
  const auto anchors = Anchors({{0.5, -0.5}, {0.5, 0.5}, {-0.5, 0.5}, {-0.5, -0.5}}, 0.05);
  std::mt19937_64 rng(kSeed + 3);
  std::normal_distribution<double> n01(0.0, 1.0);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(1.5, 0.4), Eigen::Vector2d(2.0, -1.0)}) {
    const auto exact = ExactRanges(anchors, p);
    auto nominal = SolveMultiAnchor(anchors, exact);
    ASSERT_TRUE(nominal.ok());
    std::vector<Eigen::Vector2d> fixes;
    for (int i = 0; i < 20000; ++i) {
      auto noisy = exact;
      for (auto& r : noisy) r.range_m += r.sigma_m * n01(rng);
      auto fix = SolveMultiAnchor(anchors, noisy);
      ASSERT_TRUE(fix.ok()) << fix.status();
      fixes.push_back(fix->mean);
    }
    EXPECT_TRUE(CovarianceAgrees(SampleCovariance<2>(fixes), nominal->cov, 0.10)) << p.transpose();
  }
}

TEST(SolveMultiAnchorTest, CollinearAnchorsNeedASeed) {
  const auto anchors = Anchors({{0.0, -0.5}, {0.0, 0.0}, {0.0, 0.5}}, 0.05);
  const Eigen::Vector2d p(2.0, 0.3);
  auto unseeded = SolveMultiAnchor(anchors, ExactRanges(anchors, p));
  ASSERT_FALSE(unseeded.ok());
  EXPECT_THAT(unseeded.status().message(), HasSubstr("collinear"));
  // A seed on either side picks that side's solution.
  auto front = SolveMultiAnchor(anchors, ExactRanges(anchors, p), Eigen::Vector2d(1.0, 0.0));
  ASSERT_TRUE(front.ok()) << front.status();
  EXPECT_NEAR((front->mean - p).norm(), 0.0, 1e-8);
  auto back = SolveMultiAnchor(anchors, ExactRanges(anchors, p), Eigen::Vector2d(-1.0, 0.0));
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_NEAR((back->mean - Eigen::Vector2d(-2.0, 0.3)).norm(), 0.0, 1e-8);
}

TEST(SolveMultiAnchorTest, DroppedRangesAreSkippedAndThreeAreNeeded) {
  auto anchors = Anchors({{0.3, -0.3}, {0.3, 0.3}, {-0.3, 0.3}, {-0.3, -0.3}}, 0.05);
  const Eigen::Vector2d p(2.5, 1.0);
  auto ranges = ExactRanges(anchors, p);
  ranges[2].range_m = 100.0;  // garbage that must not be used
  ranges[2].dropped = true;
  auto fix = SolveMultiAnchor(anchors, ranges);
  ASSERT_TRUE(fix.ok()) << fix.status();
  EXPECT_NEAR((fix->mean - p).norm(), 0.0, 1e-9);
  ranges[0].dropped = true;
  auto too_few = SolveMultiAnchor(anchors, ranges);
  ASSERT_FALSE(too_few.ok());
  EXPECT_THAT(too_few.status().message(), HasSubstr("at least 3"));
  // Mismatched lengths and invalid values.
  EXPECT_FALSE(SolveMultiAnchor(anchors, std::vector<CorrectedRange>(3)).ok());
  ranges = ExactRanges(anchors, p);
  ranges[1].range_m = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(SolveMultiAnchor(anchors, ranges).ok());
  ranges = ExactRanges(anchors, p);
  ranges[1].sigma_m = 0.0;
  EXPECT_FALSE(SolveMultiAnchor(anchors, ranges).ok());
  EXPECT_FALSE(SolveMultiAnchor(anchors, ExactRanges(anchors, p),
                                Eigen::Vector2d(std::numeric_limits<double>::quiet_NaN(), 0.0))
                   .ok());
}

TEST(SolveMultiAnchorTest, AgreesWithTwoAnchorFrontFixWhenAThirdAnchorIsAdded) {
  UwbConfig config = UwbConfig::PaperDefault();
  config.baseline_sigma_m = 0.0;  // Gauss-Newton treats anchor positions as exact
  auto anchors = config.anchors;
  UwbAnchor third;
  third.id = "third";
  third.p_RA = Eigen::Vector2d(-0.4, 0.1);
  third.sigma_m = 0.05;
  anchors.push_back(third);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(3.0, 0.8), Eigen::Vector2d(5.0, -2.0)}) {
    const double d1 = Range(p, anchors[0].p_RA);
    const double d2 = Range(p, anchors[1].p_RA);
    auto two = SolveTwoAnchors(config, d1, d2, 0.05, 0.05);
    ASSERT_TRUE(two.ok());
    auto ranges = ExactRanges(anchors, p);
    auto multi = SolveMultiAnchor(anchors, ranges, two->front.mean);
    ASSERT_TRUE(multi.ok()) << multi.status();
    EXPECT_NEAR((multi->mean - two->front.mean).norm(), 0.0, 1e-9);
    // The third anchor adds information: C_two - C_multi is PSD.
    EXPECT_GE(MinEigenvalue<2>(two->front.cov - multi->cov), -1e-12);
    // A third anchor with a vanishing weight leaves the two-anchor
    // linearisation J C_d J^T (sigma3 = 0) exactly.
    ranges[2].sigma_m = 1e4;
    auto weak = SolveMultiAnchor(anchors, ranges, two->front.mean);
    ASSERT_TRUE(weak.ok());
    const Eigen::Matrix2d linear = UnregularisedCovariance(config, d1, d2, 0.05, 0.05);
    EXPECT_TRUE(weak->cov.isApprox(linear, 1e-6)) << weak->cov << "\n" << linear;
    // Noisy ranges: the seeded and unseeded solutions coincide.
    ranges = ExactRanges(anchors, p);
    ranges[0].range_m += 0.03;
    ranges[1].range_m -= 0.02;
    ranges[2].range_m += 0.04;
    auto seeded = SolveMultiAnchor(anchors, ranges, two->front.mean);
    auto unseeded = SolveMultiAnchor(anchors, ranges);
    ASSERT_TRUE(seeded.ok() && unseeded.ok());
    EXPECT_NEAR((seeded->mean - unseeded->mean).norm(), 0.0, 1e-8);
  }
}

}  // namespace
}  // namespace tether::models
