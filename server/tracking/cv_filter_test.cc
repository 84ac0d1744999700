#include "server/tracking/cv_filter.h"

#include <cmath>
#include <random>

#include "Eigen/Cholesky"
#include "Eigen/Eigenvalues"
#include "gtest/gtest.h"

namespace tether::tracking {
namespace {

void ExpectSymmetricPsd(const Matrix4& P) {
  // Exactly: every update ends with models::SymmetricPart.
  EXPECT_EQ(P, P.transpose());
  Eigen::SelfAdjointEigenSolver<Matrix4> es(P);
  EXPECT_GE(es.eigenvalues().minCoeff(), -1e-12);
}

TEST(CvFilterTest, PredictMatchesTheClosedForm) {
  CvFilter f({1.0, 2.0}, Eigen::Matrix2d::Identity() * 0.01, 0.5);
  const double q = 0.7, dt = 0.2;
  f.Predict(dt, q);
  // P = F P0 F^T + Q with P0 = diag(0.01, 0.01, 0.25, 0.25).
  EXPECT_NEAR(f.P()(0, 0), 0.01 + dt * dt * 0.25 + q * dt * dt * dt / 3, 1e-15);
  EXPECT_NEAR(f.P()(0, 2), dt * 0.25 + q * dt * dt / 2, 1e-15);
  EXPECT_NEAR(f.P()(2, 2), 0.25 + q * dt, 1e-15);
  EXPECT_NEAR(f.P()(0, 1), 0.0, 1e-15);
  ExpectSymmetricPsd(f.P());
}

// Standing: F = [I 0; 0 0], Q = [q dt I, 0; 0, 0].
// A covariance with every cross term non-zero (the block form of F P F^T
// must not lean on zeros).
Matrix4 CorrelatedCovariance(unsigned seed) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  Matrix4 A;
  for (int i = 0; i < 16; ++i) A.data()[i] = 0.3 * n01(rng);
  return A * A.transpose() + 0.01 * Matrix4::Identity();
}

TEST(CvFilterTest, PredictIsFPFtPlusQForACorrelatedCovariance) {
  Vector4 x;
  x << 1.0, -2.0, 0.7, 0.2;
  const Matrix4 P0 = CorrelatedCovariance(3);
  CvFilter f = CvFilter::FromState(x, P0);
  const double q = 0.4, dt = 0.05;
  f.Predict(dt, q);
  Matrix4 F = Matrix4::Identity();
  F(0, 2) = F(1, 3) = dt;
  Matrix4 Q = Matrix4::Zero();
  Q.topLeftCorner<2, 2>() = Eigen::Matrix2d::Identity() * q * dt * dt * dt / 3;
  Q.topRightCorner<2, 2>() = Q.bottomLeftCorner<2, 2>() = Eigen::Matrix2d::Identity() * q * dt * dt / 2;
  Q.bottomRightCorner<2, 2>() = Eigen::Matrix2d::Identity() * q * dt;
  EXPECT_LT((f.x() - F * x).cwiseAbs().maxCoeff(), 1e-15);
  EXPECT_LT((f.P() - (F * P0 * F.transpose() + Q)).cwiseAbs().maxCoeff(), 1e-14);
  ExpectSymmetricPsd(f.P());
}

// The range update with 1 to 4 anchors (the fixed-size paths M = 1..4) is
// the Kalman update with the numeric Jacobian of |p - a_i|: mean, standard
// form covariance P - K S K^T, NIS and log N(nu; 0, S).
TEST(CvFilterTest, RangeUpdateIsTheKalmanUpdateForOneToFourAnchors) {
  const std::vector<Eigen::Vector2d> all_anchors = {{0, -0.3}, {0, 0.3}, {-0.4, 0}, {0.2, 0.5}};
  Vector4 x;
  x << 3.0, 1.0, 0.5, -0.2;
  for (int n = 1; n <= 4; ++n) {
    SCOPED_TRACE(n);
    const std::vector<Eigen::Vector2d> anchors(all_anchors.begin(), all_anchors.begin() + n);
    const Matrix4 P0 = CorrelatedCovariance(10 + n);
    Eigen::MatrixXd H = Eigen::MatrixXd::Zero(n, 4);
    Eigen::VectorXd h(n), z(n);
    const double step = 1e-6;
    for (int i = 0; i < n; ++i) {
      h(i) = (x.head<2>() - anchors[i]).norm();
      for (int k = 0; k < 2; ++k) {
        Eigen::Vector2d dp = Eigen::Vector2d::Zero();
        dp(k) = step;
        H(i, k) = ((x.head<2>() + dp - anchors[i]).norm() -
                   (x.head<2>() - dp - anchors[i]).norm()) / (2 * step);
      }
      z(i) = h(i) + 0.05 * (i % 2 == 0 ? 1.0 : -1.0);
    }
    Eigen::MatrixXd R = Eigen::MatrixXd::Identity(n, n) * 0.0025;
    if (n > 1) R(0, 1) = R(1, 0) = 0.001;
    const Eigen::MatrixXd S = H * P0 * H.transpose() + R;
    const Eigen::MatrixXd K = P0 * H.transpose() * S.inverse();
    const Eigen::VectorXd nu = z - h;
    const Vector4 x_expected = x + K * nu;
    const Matrix4 P_expected = P0 - K * S * K.transpose();
    const double nis_expected = nu.dot(S.inverse() * nu);
    const double ll_expected = -0.5 * (nis_expected + std::log(S.determinant()) +
                                       n * std::log(2 * M_PI));

    CvFilter f = CvFilter::FromState(x, P0);
    auto r = f.UpdateRanges(anchors, z, R, std::numeric_limits<double>::infinity());
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->applied);
    EXPECT_EQ(r->dof, n);
    EXPECT_NEAR(r->nis, nis_expected, 1e-6 * nis_expected);
    EXPECT_NEAR(r->log_likelihood, ll_expected, 1e-6);
    EXPECT_LT((f.x() - x_expected).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_LT((f.P() - P_expected).cwiseAbs().maxCoeff(), 1e-7);
    ExpectSymmetricPsd(f.P());
  }
}

TEST(CvFilterTest, PredictStandingZeroesTheVelocityAndWalksThePosition) {
  Vector4 x;
  x << 1.0, 2.0, 0.8, -0.3;
  Matrix4 P = Matrix4::Identity() * 0.01;
  P(0, 2) = P(2, 0) = 0.004;
  P(1, 0) = P(0, 1) = 0.002;
  P(2, 2) = P(3, 3) = 0.25;
  CvFilter f = CvFilter::FromState(x, P);
  const double q = 1e-3, dt = 0.5;
  f.PredictStanding(dt, q);
  EXPECT_EQ(f.position(), Eigen::Vector2d(1.0, 2.0));  // no velocity integrated
  EXPECT_TRUE(f.velocity().isZero());
  EXPECT_NEAR(f.P()(0, 0), 0.01 + q * dt, 1e-15);
  EXPECT_NEAR(f.P()(1, 1), 0.01 + q * dt, 1e-15);
  EXPECT_NEAR(f.P()(0, 1), 0.002, 1e-15);
  EXPECT_TRUE(f.P().bottomRows<2>().isZero());
  EXPECT_TRUE(f.P().rightCols<2>().isZero());
  ExpectSymmetricPsd(f.P());
  // A position update on the singular (zero-velocity) covariance works and
  // leaves the velocity at zero.
  auto r = f.UpdatePosition({1.1, 2.0}, Eigen::Matrix2d::Identity() * 0.01,
                            std::numeric_limits<double>::infinity());
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(f.velocity().isZero());
  EXPECT_GT(f.position().x(), 1.0);
  ExpectSymmetricPsd(f.P());
}

TEST(CvFilterTest, PositionUpdateIsTheBayesProduct) {
  // With zero velocity coupling, the position update is 2-D fusion.
  CvFilter f({0.0, 0.0}, Eigen::Matrix2d::Identity() * 0.04, 1.0);
  Eigen::Matrix2d R;
  R << 0.01, 0.002, 0.002, 0.09;
  const Eigen::Vector2d z(0.3, -0.2);
  auto r = f.UpdatePosition(z, R, std::numeric_limits<double>::infinity());
  ASSERT_TRUE(r.ok());
  EXPECT_TRUE(r->applied);
  const Eigen::Matrix2d P0 = Eigen::Matrix2d::Identity() * 0.04;
  const Eigen::Matrix2d expected_cov = (P0.inverse() + R.inverse()).inverse();
  const Eigen::Vector2d expected_mean = expected_cov * (R.inverse() * z);
  EXPECT_LT((f.position_cov() - expected_cov).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((f.position() - expected_mean).cwiseAbs().maxCoeff(), 1e-12);
  // NIS = nu^T (P + R)^-1 nu.
  EXPECT_NEAR(r->nis, z.dot((P0 + R).inverse() * z), 1e-12);
  ExpectSymmetricPsd(f.P());
}

TEST(CvFilterTest, GateRejectsOutliersWithoutTouchingTheState) {
  CvFilter f({0.0, 0.0}, Eigen::Matrix2d::Identity() * 0.01, 1.0);
  const Vector4 x = f.x();
  auto r = f.UpdatePosition({3.0, 0.0}, Eigen::Matrix2d::Identity() * 0.01, 13.8);
  ASSERT_TRUE(r.ok());
  EXPECT_FALSE(r->applied);
  EXPECT_GT(r->nis, 13.8);
  EXPECT_EQ(f.x(), x);
  EXPECT_FALSE(f.UpdatePosition({0, 0}, Eigen::Matrix2d::Zero() - Eigen::Matrix2d::Identity(), 1e9)
                   .ok());
}

TEST(CvFilterTest, RangeJacobianMatchesNumericDifferentiation) {
  // One EKF step with a tiny prior: the update direction follows H; check H
  // through the NIS's dependence on the ranges instead: NIS(z) is quadratic in
  // z - h(x), so compare h(x) = |p - a| computed by the filter with the truth
  // by evaluating NIS at z = h(x) (zero innovation).
  CvFilter f({3.0, 1.0}, Eigen::Matrix2d::Identity() * 0.01, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0, -0.3}, {0, 0.3}};
  Eigen::VectorXd z(2);
  z << (Eigen::Vector2d(3, 1) - anchors[0]).norm(), (Eigen::Vector2d(3, 1) - anchors[1]).norm();
  auto nis = f.RangesNis(anchors, z, Eigen::MatrixXd::Identity(2, 2) * 0.0025);
  ASSERT_TRUE(nis.ok());
  EXPECT_NEAR(*nis, 0.0, 1e-20);
  // Linearisation: a small displacement of the truth changes the ranges by
  // H dp; the EKF's predicted innovation covariance must equal H P H^T + R
  // with the numeric H.
  Eigen::Matrix<double, 2, 2> H_num;
  const double h = 1e-6;
  for (int k = 0; k < 2; ++k) {
    Eigen::Vector2d dp = Eigen::Vector2d::Zero();
    dp(k) = h;
    for (int i = 0; i < 2; ++i) {
      H_num(i, k) = ((Eigen::Vector2d(3, 1) + dp - anchors[i]).norm() -
                     (Eigen::Vector2d(3, 1) - dp - anchors[i]).norm()) / (2 * h);
    }
  }
  const Eigen::Vector2d nu(0.01, -0.02);
  auto nis2 = f.RangesNis(anchors, z + nu, Eigen::MatrixXd::Identity(2, 2) * 0.0025);
  ASSERT_TRUE(nis2.ok());
  const Eigen::Matrix2d S = H_num * f.position_cov() * H_num.transpose() +
                            Eigen::Matrix2d::Identity() * 0.0025;
  EXPECT_NEAR(*nis2, nu.dot(S.inverse() * nu), 1e-6);
}

TEST(CvFilterTest, RangeUpdateConvergesAndStaysConsistent) {
  // Monte Carlo: a target moving with constant velocity, ranged at 50 Hz by
  // two anchors plus a lateral position fix at 15 Hz; the NEES of the state
  // averages 4 (chi-square with 4 dof).
  std::mt19937_64 rng(42);
  std::normal_distribution<double> n01;
  const std::vector<Eigen::Vector2d> anchors = {{0, -0.3}, {0, 0.3}};
  const double q = 0.2, dt = 0.02, sigma = 0.05;
  double nees_sum = 0;
  int nees_count = 0;
  for (int run = 0; run < 200; ++run) {
    Vector4 truth;
    truth << 4.0, 0.5, -0.3, 0.4;
    CvFilter f(truth.head<2>() + Eigen::Vector2d(0.1 * n01(rng), 0.1 * n01(rng)),
               Eigen::Matrix2d::Identity() * 0.01, 1.0);
    for (int k = 1; k <= 150; ++k) {
      // Truth with white acceleration of density q.
      const double a_sigma = std::sqrt(q / dt);
      const Eigen::Vector2d a(a_sigma * n01(rng), a_sigma * n01(rng));
      truth.head<2>() += truth.tail<2>() * dt + 0.5 * a * dt * dt;
      truth.tail<2>() += a * dt;
      f.Predict(dt, q);
      Eigen::VectorXd z(2);
      for (int i = 0; i < 2; ++i) z(i) = (truth.head<2>() - anchors[i]).norm() + sigma * n01(rng);
      ASSERT_TRUE(
          f.UpdateRanges(anchors, z, Eigen::MatrixXd::Identity(2, 2) * sigma * sigma, 1e9).ok());
      if (k % 3 == 0) {
        const Eigen::Matrix2d R = Eigen::Vector2d(0.2 * 0.2, 0.02 * 0.02).asDiagonal();
        const Eigen::Vector2d zc(truth(0) + 0.2 * n01(rng), truth(1) + 0.02 * n01(rng));
        ASSERT_TRUE(f.UpdatePosition(zc, R, 1e9).ok());
      }
      ExpectSymmetricPsd(f.P());
      if (k > 50) {
        const Vector4 e = truth - f.x();
        nees_sum += e.dot(f.P().ldlt().solve(e));
        ++nees_count;
      }
    }
  }
  const double nees = nees_sum / nees_count;
  // 20000 correlated samples: a loose band around 4.
  EXPECT_GT(nees, 3.4) << "over-confident covariance is too pessimistic";
  EXPECT_LT(nees, 4.8) << "the filter is over-confident";
}

// Starting a range bias and ending it again, with predictions in between,
// leaves the motion state exactly as the 4-state filter has it; while the
// bias is uncorrelated, a position update does not touch it.
TEST(CvFilterTest, ARangeBiasWithoutRangesLeavesTheMotionStateAlone) {
  CvFilter plain({3.0, 1.0}, Eigen::Matrix2d::Identity() * 0.02, 0.8);
  CvFilter biased = plain;
  biased.StartRangeBias(1, 0.2, 0.01);
  EXPECT_EQ(biased.active_biases(), 2u);
  EXPECT_NEAR(biased.range_bias_variance(1), 0.04, 1e-15);
  for (int k = 0; k < 10; ++k) {
    plain.Predict(0.05, 0.3);
    biased.Predict(0.05, 0.3);
  }
  EXPECT_EQ(plain.x(), biased.x());
  EXPECT_EQ(plain.P(), biased.P());
  EXPECT_NEAR(biased.range_bias_variance(1), 0.04 + 0.01 * 0.5, 1e-15);
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * 0.01;
  ASSERT_TRUE(plain.UpdatePosition({3.1, 1.0}, R, 1e9).ok());
  ASSERT_TRUE(biased.UpdatePosition({3.1, 1.0}, R, 1e9).ok());
  EXPECT_LT((plain.x() - biased.x()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_LT((plain.P() - biased.P()).cwiseAbs().maxCoeff(), 1e-12);
  EXPECT_EQ(biased.range_bias(1), 0.0);
  biased.EndRangeBias(1);
  EXPECT_EQ(biased.active_biases(), 0u);
  EXPECT_TRUE(biased.augmented_P().rightCols<4>().isZero());
}

// With the position known, a biased range teaches the bias, not the
// position: the range's innovation goes where the variance is.
TEST(CvFilterTest, ABiasedRangeMovesTheBiasWhereThePositionIsKnown) {
  CvFilter f({4.0, 0.0}, Eigen::Matrix2d::Identity() * 1e-4, 0.01);
  f.StartRangeBias(0, 0.3, 0.0);
  const std::vector<Eigen::Vector2d> anchors = {{0.0, -0.3}};
  Eigen::VectorXd z(1);
  z(0) = (Eigen::Vector2d(4.0, 0.0) - anchors[0]).norm() + 0.25;
  const Eigen::MatrixXd R = Eigen::MatrixXd::Identity(1, 1) * 0.01 * 0.01;
  auto r = f.UpdateRanges(anchors, z, R, 1e9, RangeOrder::kFirst, {0});
  ASSERT_TRUE(r.ok()) << r.status();
  // Scalar Bayes: the bias takes var_b / (var_b + var_r + u^T P_pp u) of it.
  const double share = 0.09 / (0.09 + 1e-4 + 1e-4);
  EXPECT_NEAR(f.range_bias(0), 0.25 * share, 1e-9);
  EXPECT_LT((f.position() - Eigen::Vector2d(4.0, 0.0)).norm(), 1e-3);
  // NIS against the innovation covariance with the bias's variance in it.
  EXPECT_NEAR(r->nis, 0.25 * 0.25 / (0.09 + 1e-4 + 1e-4), 1e-9);
}

// Monte Carlo over obstruction episodes: a walker seen by the camera for 1 s,
// then 3 s of ranges that each carry one constant bias draw. With the bias
// as a state the augmented NEES (4 motion + 2 bias dof) averages 6; the same
// ranges taken as independent, with the bias's variance added to each, make
// the filter over-confident.
TEST(CvFilterTest, RangeBiasStatesAreConsistentWhereIndependentRangesAreNot) {
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n01;
  const std::vector<Eigen::Vector2d> anchors = {{0, -0.3}, {0, 0.3}};
  const double q = 0.05, dt = 0.02, sigma = 0.15, sigma_b = 0.15;
  double nees_state = 0, nees_independent = 0;
  int count = 0;
  for (int run = 0; run < 200; ++run) {
    Vector4 truth;
    truth << 3.5, 0.4, 0.2, -0.3;
    // The prior's mean drawn about the truth with the prior's covariance.
    const Vector4 prior_sigma(0.05, 0.05, 0.5, 0.5);
    Vector4 x0 = truth;
    for (int i = 0; i < 4; ++i) x0(i) += prior_sigma(i) * n01(rng);
    CvFilter with_state =
        CvFilter::FromState(x0, Matrix4(prior_sigma.array().square().matrix().asDiagonal()));
    CvFilter independent = with_state;
    const Eigen::Vector2d bias(sigma_b * n01(rng), sigma_b * n01(rng));
    for (int k = 1; k <= 200; ++k) {
      const double a_sigma = std::sqrt(q / dt);
      const Eigen::Vector2d a(a_sigma * n01(rng), a_sigma * n01(rng));
      truth.head<2>() += truth.tail<2>() * dt + 0.5 * a * dt * dt;
      truth.tail<2>() += a * dt;
      with_state.Predict(dt, q);
      independent.Predict(dt, q);
      if (k <= 50) {
        if (k % 3 == 0) {
          const Eigen::Matrix2d R = Eigen::Vector2d(0.1 * 0.1, 0.02 * 0.02).asDiagonal();
          const Eigen::Vector2d zc(truth(0) + 0.1 * n01(rng), truth(1) + 0.02 * n01(rng));
          ASSERT_TRUE(with_state.UpdatePosition(zc, R, 1e9).ok());
          ASSERT_TRUE(independent.UpdatePosition(zc, R, 1e9).ok());
        }
        continue;
      }
      if (k == 51) {
        with_state.StartRangeBias(0, sigma_b, 0.0);
        with_state.StartRangeBias(1, sigma_b, 0.0);
      }
      Eigen::VectorXd z(2);
      for (int i = 0; i < 2; ++i) {
        z(i) = (truth.head<2>() - anchors[i]).norm() + bias(i) + sigma * n01(rng);
      }
      const Eigen::MatrixXd R = Eigen::MatrixXd::Identity(2, 2) * sigma * sigma;
      ASSERT_TRUE(with_state.UpdateRanges(anchors, z, R, 1e9, RangeOrder::kSecond, {0, 1}).ok());
      ASSERT_TRUE(independent
                      .UpdateRanges(anchors, z,
                                    R + Eigen::MatrixXd::Identity(2, 2) * sigma_b * sigma_b, 1e9,
                                    RangeOrder::kSecond)
                      .ok());
      const Matrix8 P = with_state.augmented_P();
      Eigen::SelfAdjointEigenSolver<Matrix8> es(P);
      ASSERT_GE(es.eigenvalues().minCoeff(), -1e-12);
      ASSERT_EQ(P, P.transpose());
      if (k > 100) {
        Eigen::Matrix<double, 6, 1> e;
        e << truth - with_state.x(), bias(0) - with_state.range_bias(0),
            bias(1) - with_state.range_bias(1);
        Eigen::Matrix<double, 6, 6> P6;
        P6 << P.topLeftCorner<4, 4>(), P.block<4, 2>(0, 4), P.block<2, 4>(4, 0),
            P.block<2, 2>(4, 4);
        nees_state += e.dot(P6.ldlt().solve(e)) / 6.0;
        const Vector4 ei = truth - independent.x();
        nees_independent += ei.dot(independent.P().ldlt().solve(ei)) / 4.0;
        ++count;
      }
    }
  }
  nees_state /= count;
  nees_independent /= count;
  // 20000 correlated samples, NEES per dof: 1 when honest (1.08-1.15 over
  // four seeds: the ranges' curvature beyond second order).
  EXPECT_GT(nees_state, 0.8) << "the bias state is too pessimistic";
  EXPECT_LT(nees_state, 1.3) << "the bias state is over-confident";
  EXPECT_GT(nees_independent, 2.0) << "independent ranges were expected to be over-confident";
}

}  // namespace

// The range update to second order: with the position uncertain across the
// line of sight (UWB alone beside or behind the robot), the range's bend
// biases it long and widens it. Monte Carlo over the prior: the second-order
// innovation's NIS is chi-square with 2 dof on average, the first order's is
// not.
TEST(CvFilterTest, SecondOrderRangeModelIsConsistentWhereTheFirstOrderIsNot) {
  const std::vector<Eigen::Vector2d> anchors = {{0.0, 0.3}, {0.0, -0.3}};
  Matrix4 P = Matrix4::Zero();
  P(0, 0) = 0.02 * 0.02;  // radial (the person is behind, on -x)
  P(1, 1) = 0.30 * 0.30;  // tangential
  P(2, 2) = P(3, 3) = 0.25;
  Vector4 x;
  x << -2.0, 0.0, 0.0, 0.0;
  const CvFilter f = CvFilter::FromState(x, P);
  const double sigma_r = 0.03;
  const Eigen::Matrix2d R = Eigen::Matrix2d::Identity() * sigma_r * sigma_r;
  std::mt19937 rng(7);
  std::normal_distribution<double> n01;
  const Eigen::Matrix2d L = P.topLeftCorner<2, 2>().llt().matrixL();
  const int kSamples = 20000;
  double nis_first = 0, nis_second = 0, mean_range0 = 0;
  for (int i = 0; i < kSamples; ++i) {
    const Eigen::Vector2d p = x.head<2>() + L * Eigen::Vector2d(n01(rng), n01(rng));
    Eigen::VectorXd z(2);
    for (int k = 0; k < 2; ++k) z(k) = (p - anchors[k]).norm() + sigma_r * n01(rng);
    mean_range0 += z(0) / kSamples;
    nis_first += *f.RangesNis(anchors, z, R, RangeOrder::kFirst) / kSamples;
    nis_second += *f.RangesNis(anchors, z, R, RangeOrder::kSecond) / kSamples;
  }
  // The bend: E[|p - a|] = r + sigma_t^2 / (2 r) to second order (r = 2.02 m:
  // +2.2 cm, most of a range sigma).
  const double r0 = (x.head<2>() - anchors[0]).norm();
  const double t2 = std::pow(anchors[0].y() / r0, 2) * P(0, 0) + std::pow(2.0 / r0, 2) * P(1, 1);
  EXPECT_GT(mean_range0 - r0, 0.015);
  EXPECT_NEAR(mean_range0, r0 + t2 / (2 * r0), 0.002);
  // (1.88 measured: the quadratic overstates the bend of sqrt(r^2 + t^2) a
  // little at 2 sigma.)
  EXPECT_NEAR(nis_second, 2.0, 0.15) << "first order: " << nis_first;
  EXPECT_GT(nis_first, 2.5);
  // Where the position is known across the ray the two agree.
  P(1, 1) = 0.02 * 0.02;
  const CvFilter g = CvFilter::FromState(x, P);
  Eigen::VectorXd z(2);
  z << 2.05, 2.0;
  EXPECT_NEAR(*g.RangesNis(anchors, z, R, RangeOrder::kFirst),
              *g.RangesNis(anchors, z, R, RangeOrder::kSecond), 0.05);
}

// The second-order update keeps the covariance symmetric PSD (Joseph form).
TEST(CvFilterTest, SecondOrderRangeUpdateKeepsPsd) {
  const std::vector<Eigen::Vector2d> anchors = {{0.0, 0.3}, {0.0, -0.3}};
  CvFilter f({-2.0, 0.4}, Eigen::Vector2d(0.01, 0.2).asDiagonal(), 1.0);
  Eigen::VectorXd z(2);
  z << 2.0, 2.1;
  for (int i = 0; i < 50; ++i) {
    f.Predict(0.01, 1.0);
    auto r = f.UpdateRanges(anchors, z, Eigen::Matrix2d::Identity() * 0.0009, 1e9,
                            RangeOrder::kSecond);
    ASSERT_TRUE(r.ok());
    ExpectSymmetricPsd(f.P());
  }
  Eigen::VectorXd one(1);
  one << 2.0;
  EXPECT_FALSE(f.UpdateRanges(anchors, one, Eigen::Matrix<double, 1, 1>::Identity() * 0.0009, 1e9,
                              RangeOrder::kSecond)
                   .ok());
}

}  // namespace tether::tracking
