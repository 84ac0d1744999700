#include "server/models/gaussian.h"

#include <cmath>
#include <limits>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/models/test_util.h"

namespace tether::models {
namespace {

using ::testing::HasSubstr;
using testing::kSeed;

constexpr double kPi = 3.14159265358979323846;

TEST(ChiSquare2QuantileTest, ExactValues) {
  // The paper's k = 2.4477 at 95 %.
  EXPECT_NEAR(std::sqrt(ChiSquare2Quantile(0.95)), 2.4477, 1e-4);
  EXPECT_NEAR(ChiSquare2Quantile(0.95), -2.0 * std::log(0.05), 1e-14);
  EXPECT_NEAR(ChiSquare2Quantile(0.99), 9.21034037, 1e-8);
  EXPECT_NEAR(ChiSquare2Quantile(0.5), 2.0 * std::log(2.0), 1e-15);
  EXPECT_EQ(ChiSquare2Quantile(0.0), 0.0);
  // The CDF of chi-square(2) inverts it: 1 - exp(-k^2/2) = p.
  for (double p : {1e-9, 0.1, 0.683, 0.9, 0.999999}) {
    EXPECT_NEAR(1.0 - std::exp(-0.5 * ChiSquare2Quantile(p)), p, 1e-12) << p;
  }
}

TEST(ConfidenceEllipseTest, AxisAlignedAndRotated) {
  const double k = std::sqrt(ChiSquare2Quantile(0.95));
  Eigen::Matrix2d cov;
  cov << 4.0, 0.0, 0.0, 1.0;
  Ellipse e = ConfidenceEllipse(cov);
  EXPECT_NEAR(e.semi_major, 2.0 * k, 1e-12);
  EXPECT_NEAR(e.semi_minor, 1.0 * k, 1e-12);
  EXPECT_NEAR(e.angle_rad, 0.0, 1e-12);

  // Major axis along y: angle pi/2 (the closed end of the interval).
  cov << 1.0, 0.0, 0.0, 9.0;
  e = ConfidenceEllipse(cov, 0.5);
  EXPECT_NEAR(e.semi_major, 3.0 * std::sqrt(ChiSquare2Quantile(0.5)), 1e-12);
  EXPECT_NEAR(e.angle_rad, kPi / 2, 1e-12);

  // R diag(a^2, b^2) R^T for angles across the range.
  for (double angle : {-1.5, -0.7, -0.1, 0.3, 1.2, 1.5}) {
    Eigen::Matrix2d R;
    R << std::cos(angle), -std::sin(angle), std::sin(angle), std::cos(angle);
    cov = R * Eigen::Vector2d(0.25, 0.01).asDiagonal() * R.transpose();
    e = ConfidenceEllipse(cov);
    EXPECT_NEAR(e.semi_major, 0.5 * k, 1e-12);
    EXPECT_NEAR(e.semi_minor, 0.1 * k, 1e-12);
    EXPECT_NEAR(e.angle_rad, angle, 1e-12);
    EXPECT_GT(e.angle_rad, -kPi / 2);
    EXPECT_LE(e.angle_rad, kPi / 2);
  }
  // An axis is a line: an angle of pi - 0.2 is reported as -0.2.
  Eigen::Matrix2d R;
  R << std::cos(kPi - 0.2), -std::sin(kPi - 0.2), std::sin(kPi - 0.2), std::cos(kPi - 0.2);
  e = ConfidenceEllipse(R * Eigen::Vector2d(4.0, 1.0).asDiagonal() * R.transpose());
  EXPECT_NEAR(e.angle_rad, -0.2, 1e-12);
}

TEST(ConfidenceEllipseTest, CircleAndDegenerate) {
  Ellipse circle = ConfidenceEllipse(Eigen::Matrix2d::Identity() * 0.04);
  EXPECT_NEAR(circle.semi_major, circle.semi_minor, 1e-15);
  EXPECT_EQ(circle.angle_rad, 0.0);
  Eigen::Matrix2d line;
  line << 1.0, 1.0, 1.0, 1.0;  // all variance along (1, 1)
  Ellipse flat = ConfidenceEllipse(line);
  EXPECT_NEAR(flat.semi_minor, 0.0, 1e-7);
  EXPECT_NEAR(flat.angle_rad, kPi / 4, 1e-12);
}

TEST(ConfidenceEllipseTest, MonteCarloCoverageMatchesProbability) {
  // Points drawn from N(0, cov) fall inside the ellipse at the stated rate.
  Eigen::Matrix2d cov;
  cov << 0.09, 0.05, 0.05, 0.04;
  const Ellipse e = ConfidenceEllipse(cov, 0.95);
  const Eigen::Matrix2d L = cov.llt().matrixL();
  std::mt19937_64 rng(kSeed);
  std::normal_distribution<double> n01(0.0, 1.0);
  const int samples = 40000;
  int inside = 0;
  const double c = std::cos(e.angle_rad), s = std::sin(e.angle_rad);
  for (int i = 0; i < samples; ++i) {
    const Eigen::Vector2d p = L * Eigen::Vector2d(n01(rng), n01(rng));
    const double u = c * p.x() + s * p.y();   // along the major axis
    const double v = -s * p.x() + c * p.y();  // along the minor axis
    if (u * u / (e.semi_major * e.semi_major) + v * v / (e.semi_minor * e.semi_minor) <= 1.0) {
      ++inside;
    }
  }
  // Binomial standard error at 95 %: sqrt(0.95 * 0.05 / 40000) = 0.0011.
  EXPECT_NEAR(static_cast<double>(inside) / samples, 0.95, 0.005);
}

TEST(ValidateCovarianceTest, AcceptsPsdAndPd) {
  Eigen::Matrix2d cov;
  cov << 2.0, 0.5, 0.5, 1.0;
  EXPECT_TRUE(ValidateCovariance(cov, true).ok());
  EXPECT_TRUE(ValidateCovariance(cov, false).ok());
  Eigen::Matrix2d singular;
  singular << 1.0, 1.0, 1.0, 1.0;
  EXPECT_TRUE(ValidateCovariance(singular, false).ok());
  EXPECT_FALSE(ValidateCovariance(singular, true).ok());
  EXPECT_TRUE(ValidateCovariance(Eigen::Matrix2d::Zero(), false).ok());
  EXPECT_FALSE(ValidateCovariance(Eigen::Matrix2d::Zero(), true).ok());
  // Round-off asymmetry well inside the relative tolerance.
  Eigen::Matrix2d nearly = cov;
  nearly(0, 1) += 1e-12;
  EXPECT_TRUE(ValidateCovariance(nearly, true).ok());
  // Tiny variances (mm^2 and below) are judged relative to their own size.
  EXPECT_TRUE(ValidateCovariance(cov * 1e-10, true).ok());
}

TEST(ValidateCovarianceTest, RejectsWithMessageNamingTheInput) {
  Eigen::Matrix2d asym;
  asym << 1.0, 0.2, 0.3, 1.0;
  absl::Status s = ValidateCovariance(asym, false, "UWB covariance");
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("UWB covariance"));
  EXPECT_THAT(s.message(), HasSubstr("symmetric"));

  Eigen::Matrix2d indefinite;
  indefinite << 1.0, 2.0, 2.0, 1.0;  // eigenvalues 3, -1
  s = ValidateCovariance(indefinite, false);
  EXPECT_THAT(s.message(), HasSubstr("semi-definite"));

  Eigen::Matrix2d negative = -Eigen::Matrix2d::Identity();
  EXPECT_FALSE(ValidateCovariance(negative, false).ok());

  Eigen::Matrix2d nan = Eigen::Matrix2d::Identity();
  nan(1, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THAT(ValidateCovariance(nan, false).message(), HasSubstr("finite"));
  Eigen::Matrix2d inf = Eigen::Matrix2d::Identity();
  inf(0, 0) = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(ValidateCovariance(inf, false).ok());
}

TEST(SymmetricPartTest, InPlaceIsExactlySymmetric) {
  // In place, as the filters use it: `P = 0.5 * (P + P.transpose())` would
  // leave P(0, 1) = 2.75 and P(1, 0) = 3.5 here (Eigen aliasing).
  Eigen::Matrix4d P;
  P << 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16;
  const Eigen::Matrix4d expected = (P + P.transpose()) / 2;
  P = SymmetricPart(P);
  EXPECT_EQ(P, expected);
  EXPECT_EQ(P, P.transpose());
  Eigen::Matrix2d A;
  A << 1, 2, 3, 4;
  A = SymmetricPart(A);
  EXPECT_EQ(A(0, 1), 2.5);
  EXPECT_EQ(A(1, 0), 2.5);
  Eigen::MatrixXd D = Eigen::MatrixXd::Random(6, 6);
  D = SymmetricPart(D);
  EXPECT_EQ(D, D.transpose());
}

}  // namespace
}  // namespace tether::models
