#pragma once
// Helpers shared by the models tests: seeded sampling and covariance checks.
// Test-only; not part of tether_models.

#include <cmath>
#include <random>
#include <vector>

#include "Eigen/Core"
#include "Eigen/Eigenvalues"
#include "gtest/gtest.h"

namespace tether::models::testing {

// Fixed seed: Monte Carlo tests are reproducible on a given standard library.
inline constexpr uint64_t kSeed = 20210427;

// Unbiased sample covariance about the sample mean.
template <int N>
Eigen::Matrix<double, N, N> SampleCovariance(const std::vector<Eigen::Matrix<double, N, 1>>& xs,
                                             Eigen::Matrix<double, N, 1>* mean_out = nullptr) {
  Eigen::Matrix<double, N, 1> mean = Eigen::Matrix<double, N, 1>::Zero();
  for (const auto& x : xs) mean += x;
  mean /= static_cast<double>(xs.size());
  Eigen::Matrix<double, N, N> cov = Eigen::Matrix<double, N, N>::Zero();
  for (const auto& x : xs) cov += (x - mean) * (x - mean).transpose();
  cov /= static_cast<double>(xs.size() - 1);
  if (mean_out) *mean_out = mean;
  return cov;
}

template <int N>
double MinEigenvalue(const Eigen::Matrix<double, N, N>& m) {
  const Eigen::Matrix<double, N, N> sym = 0.5 * (m + m.transpose());
  return Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, N, N>>(sym, Eigen::EigenvaluesOnly)
      .eigenvalues()(0);
}

// Symmetric and PSD up to round-off relative to the matrix's size.
template <int N>
::testing::AssertionResult IsSymmetricPsd(const Eigen::Matrix<double, N, N>& m) {
  if (!m.allFinite()) return ::testing::AssertionFailure() << "not finite:\n" << m;
  const double scale = m.cwiseAbs().maxCoeff();
  if ((m - m.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale) {
    return ::testing::AssertionFailure() << "not symmetric:\n" << m;
  }
  if (MinEigenvalue<N>(m) < -1e-12 * scale) {
    return ::testing::AssertionFailure()
           << "not PSD (min eigenvalue " << MinEigenvalue<N>(m) << "):\n"
           << m;
  }
  return ::testing::AssertionSuccess();
}

// Sample covariance against a linearised one, as the tests' contract puts it:
// per element (diagonal within `rel`, off-diagonal within rel * sqrt(xx yy)),
// and the variances along the linearised major/minor axes within `rel`.
inline ::testing::AssertionResult CovarianceAgrees(const Eigen::Matrix2d& sample,
                                                   const Eigen::Matrix2d& linear, double rel) {
  for (int i = 0; i < 2; ++i) {
    if (std::abs(sample(i, i) / linear(i, i) - 1.0) > rel) {
      return ::testing::AssertionFailure()
             << "variance " << i << ": sample " << sample(i, i) << " vs linear " << linear(i, i);
    }
  }
  const double off_tol = rel * std::sqrt(linear(0, 0) * linear(1, 1));
  if (std::abs(sample(0, 1) - linear(0, 1)) > off_tol) {
    return ::testing::AssertionFailure()
           << "covariance: sample " << sample(0, 1) << " vs linear " << linear(0, 1);
  }
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(linear);
  for (int i = 0; i < 2; ++i) {
    const Eigen::Vector2d v = eig.eigenvectors().col(i);
    const double along = v.dot(sample * v);
    if (std::abs(along / eig.eigenvalues()(i) - 1.0) > rel) {
      return ::testing::AssertionFailure()
             << (i == 1 ? "major" : "minor") << " axis variance: sample " << along << " vs linear "
             << eig.eigenvalues()(i);
    }
  }
  return ::testing::AssertionSuccess();
}

// Central finite-difference Jacobian of f: R^N -> R^M.
template <int M, int N, typename F>
Eigen::Matrix<double, M, N> NumericJacobian(F f, const Eigen::Matrix<double, N, 1>& x, double h) {
  Eigen::Matrix<double, M, N> J;
  for (int j = 0; j < N; ++j) {
    Eigen::Matrix<double, N, 1> xp = x;
    Eigen::Matrix<double, N, 1> xm = x;
    xp(j) += h;
    xm(j) -= h;
    J.col(j) = (f(xp) - f(xm)) / (2.0 * h);
  }
  return J;
}

// Squared Mahalanobis distance of `err` under `cov` (2x2, by LDLT).
inline double Mahalanobis2(const Eigen::Vector2d& err, const Eigen::Matrix2d& cov) {
  return err.dot(cov.ldlt().solve(err));
}

}  // namespace tether::models::testing
