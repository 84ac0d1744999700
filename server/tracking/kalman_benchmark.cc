// Constant-velocity Kalman predict + position update: fixed-size Eigen against
// OpenCV's cv::KalmanFilter running the same model.
//
// Model (cv_filter.h): x = [p_x, p_y, v_x, v_y], F = [I dt I; 0 I],
// Q = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I], H = [I 0], R a 2x2 covariance.
//
// CvFilter::Update works on dynamic-size matrices (one code path for 1-4
// ranges), so the fixed-size filter is written here: FixedCvFilter mirrors
// CvFilter's Predict and UpdatePosition operation for operation (Joseph form,
// symmetrised, LLT of S, NIS, log-likelihood, gate), with fixed-size types.
//
// Before timing, main() runs the same measurement sequence through
// FixedCvFilter, the project's CvFilter and cv::KalmanFilter and aborts unless
// all three agree on the state and covariance to 1e-9 at every step.
//
//   kalman_benchmark --benchmark_min_time=0.2

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "Eigen/Cholesky"
#include "Eigen/Core"
#include "benchmark/benchmark.h"
#include "opencv2/core.hpp"
#include "opencv2/video/tracking.hpp"
#include "server/tracking/cv_filter.h"

namespace tether::tracking {
namespace {

constexpr double kDt = 0.01;         // 100 Hz UWB cycle
constexpr double kAccelPsd = 0.5;    // q [m^2/s^3]
constexpr double kVelSigma = 1.0;    // initial velocity sigma [m/s]
constexpr double kTolerance = 1e-9;  // agreement required before timing

// Fixed-size mirror of CvFilter (Predict, UpdatePosition).
class FixedCvFilter {
 public:
  FixedCvFilter(const Eigen::Vector2d& p, const Eigen::Matrix2d& cov_p, double velocity_sigma_mps) {
    x_.head<2>() = p;
    x_.tail<2>().setZero();
    P_.setZero();
    P_.topLeftCorner<2, 2>() = cov_p;
    P_.bottomRightCorner<2, 2>() =
        Eigen::Matrix2d::Identity() * velocity_sigma_mps * velocity_sigma_mps;
  }

  void Predict(double dt_s, double accel_psd) {
    if (!(dt_s > 0)) return;
    Matrix4 F = Matrix4::Identity();
    F(0, 2) = F(1, 3) = dt_s;
    const double dt2 = dt_s * dt_s, dt3 = dt2 * dt_s;
    Matrix4 Q = Matrix4::Zero();
    Q(0, 0) = Q(1, 1) = accel_psd * dt3 / 3.0;
    Q(0, 2) = Q(2, 0) = Q(1, 3) = Q(3, 1) = accel_psd * dt2 / 2.0;
    Q(2, 2) = Q(3, 3) = accel_psd * dt_s;
    x_ = F * x_;
    P_ = F * P_ * F.transpose() + Q;
    P_ = 0.5 * (P_ + P_.transpose());
  }

  // As CvFilter::UpdatePosition; `ok` false where CvFilter returns an error.
  UpdateResult UpdatePosition(const Eigen::Vector2d& z, const Eigen::Matrix2d& R, double gate,
                              bool* ok) {
    using Matrix24 = Eigen::Matrix<double, 2, 4>;
    using Matrix42 = Eigen::Matrix<double, 4, 2>;
    Matrix24 H = Matrix24::Zero();
    H(0, 0) = H(1, 1) = 1.0;
    const Eigen::Vector2d innovation = z - x_.head<2>();
    const Eigen::Matrix2d S = H * P_ * H.transpose() + R;
    Eigen::LLT<Eigen::Matrix2d> llt(S);
    UpdateResult result;
    *ok = llt.info() == Eigen::Success && S.allFinite();
    if (!*ok) return result;
    result.dof = 2;
    result.nis = innovation.dot(llt.solve(innovation));
    const Eigen::Matrix2d L = llt.matrixL();
    const double log_det = 2.0 * L.diagonal().array().log().sum();
    constexpr double kLog2Pi = 1.8378770664093453;
    result.log_likelihood = -0.5 * (result.nis + log_det + 2.0 * kLog2Pi);
    if (!(result.nis <= gate)) return result;
    const Matrix42 K = llt.solve(H * P_).transpose();
    x_ += K * innovation;
    const Matrix4 I_KH = Matrix4::Identity() - K * H;
    P_ = I_KH * P_ * I_KH.transpose() + K * R * K.transpose();
    P_ = 0.5 * (P_ + P_.transpose());
    result.applied = true;
    return result;
  }

  const Vector4& x() const { return x_; }
  const Matrix4& P() const { return P_; }

 private:
  Vector4 x_ = Vector4::Zero();
  Matrix4 P_ = Matrix4::Identity();
};

// The same model in cv::KalmanFilter (CV_64F): F and Q fixed for dt.
cv::KalmanFilter MakeOpenCvFilter(const Eigen::Vector2d& p, const Eigen::Matrix2d& cov_p,
                                  const Eigen::Matrix2d& R) {
  cv::KalmanFilter kf(4, 2, 0, CV_64F);
  const double dt2 = kDt * kDt, dt3 = dt2 * kDt;
  kf.transitionMatrix = (cv::Mat_<double>(4, 4) << 1, 0, kDt, 0,  //
                         0, 1, 0, kDt,                            //
                         0, 0, 1, 0,                              //
                         0, 0, 0, 1);
  const double a = kAccelPsd * dt3 / 3.0, b = kAccelPsd * dt2 / 2.0, c = kAccelPsd * kDt;
  kf.processNoiseCov = (cv::Mat_<double>(4, 4) << a, 0, b, 0,  //
                        0, a, 0, b,                            //
                        b, 0, c, 0,                            //
                        0, b, 0, c);
  kf.measurementMatrix = (cv::Mat_<double>(2, 4) << 1, 0, 0, 0,  //
                          0, 1, 0, 0);
  kf.measurementNoiseCov = (cv::Mat_<double>(2, 2) << R(0, 0), R(0, 1), R(1, 0), R(1, 1));
  kf.statePost = (cv::Mat_<double>(4, 1) << p.x(), p.y(), 0, 0);
  kf.errorCovPost = cv::Mat::zeros(4, 4, CV_64F);
  for (int i = 0; i < 2; ++i) {
    for (int j = 0; j < 2; ++j) kf.errorCovPost.at<double>(i, j) = cov_p(i, j);
  }
  kf.errorCovPost.at<double>(2, 2) = kf.errorCovPost.at<double>(3, 3) = kVelSigma * kVelSigma;
  return kf;
}

// A person walking at about 1.2 m/s with a slow turn, seen with noise R.
struct Scenario {
  Eigen::Vector2d p0{4.0, 1.0};
  Eigen::Matrix2d cov_p0 = Eigen::Matrix2d::Identity() * 0.01;
  Eigen::Matrix2d R;
  std::vector<Eigen::Vector2d> z;
};

const Scenario& TheScenario() {
  static const Scenario* s = [] {
    auto* sc = new Scenario;
    sc->R << 0.02, 0.004, 0.004, 0.01;
    std::mt19937_64 rng(7);
    std::normal_distribution<double> n01(0.0, 1.0);
    const Eigen::Matrix2d L = sc->R.llt().matrixL();
    Eigen::Vector2d p = sc->p0;
    for (int k = 0; k < 1024; ++k) {
      const double heading = 0.3 * std::sin(0.5 * k * kDt);
      p += kDt * 1.2 * Eigen::Vector2d(std::cos(heading), std::sin(heading));
      sc->z.push_back(p + L * Eigen::Vector2d(n01(rng), n01(rng)));
    }
    return sc;
  }();
  return *s;
}

double MaxAbsDiff(const Vector4& x, const Matrix4& P, const cv::Mat& cx, const cv::Mat& cP) {
  double d = 0.0;
  for (int i = 0; i < 4; ++i) {
    d = std::max(d, std::abs(x(i) - cx.at<double>(i)));
    for (int j = 0; j < 4; ++j) d = std::max(d, std::abs(P(i, j) - cP.at<double>(i, j)));
  }
  return d;
}

// Runs the sequence through the three filters; aborts on any disagreement.
void CheckAgreementOrDie() {
  const Scenario& sc = TheScenario();
  const double inf = std::numeric_limits<double>::infinity();
  FixedCvFilter fixed(sc.p0, sc.cov_p0, kVelSigma);
  CvFilter project(sc.p0, sc.cov_p0, kVelSigma);
  cv::KalmanFilter kf = MakeOpenCvFilter(sc.p0, sc.cov_p0, sc.R);
  cv::Mat z(2, 1, CV_64F);
  double worst_cv = 0.0, worst_project = 0.0;
  for (size_t k = 0; k < sc.z.size(); ++k) {
    fixed.Predict(kDt, kAccelPsd);
    project.Predict(kDt, kAccelPsd);
    kf.predict();
    bool ok = false;
    const UpdateResult r = fixed.UpdatePosition(sc.z[k], sc.R, inf, &ok);
    auto rp = project.UpdatePosition(sc.z[k], sc.R, inf);
    z.at<double>(0) = sc.z[k].x();
    z.at<double>(1) = sc.z[k].y();
    kf.correct(z);
    if (!ok || !r.applied || !rp.ok() || !rp->applied) {
      std::fprintf(stderr, "kalman_benchmark: update %zu not applied\n", k);
      std::abort();
    }
    const double d_cv = MaxAbsDiff(fixed.x(), fixed.P(), kf.statePost, kf.errorCovPost);
    const double d_pr = std::max((fixed.x() - project.x()).cwiseAbs().maxCoeff(),
                                 (fixed.P() - project.P()).cwiseAbs().maxCoeff());
    const double d_nis = std::abs(r.nis - rp->nis) + std::abs(r.log_likelihood - rp->log_likelihood);
    worst_cv = std::max(worst_cv, d_cv);
    worst_project = std::max({worst_project, d_pr, d_nis});
    if (!(d_cv <= kTolerance) || !(d_pr <= kTolerance) || !(d_nis <= kTolerance)) {
      std::fprintf(stderr,
                   "kalman_benchmark: filters disagree at step %zu: |fixed - OpenCV| = %g, "
                   "|fixed - CvFilter| = %g (state/cov), %g (NIS/log-likelihood); tolerance %g\n",
                   k, d_cv, d_pr, d_nis, kTolerance);
      std::abort();
    }
  }
  std::fprintf(stderr,
               "kalman_benchmark: %zu predict+update steps agree: max |fixed - cv::KalmanFilter| = "
               "%.3g, max |fixed - CvFilter| = %.3g (tolerance %g)\n",
               sc.z.size(), worst_cv, worst_project, kTolerance);
}

// Ours: fixed-size Eigen, with the NIS, log-likelihood and gate of CvFilter.
void BM_FixedEigenPredictUpdate(benchmark::State& state) {
  const Scenario& sc = TheScenario();
  FixedCvFilter f(sc.p0, sc.cov_p0, kVelSigma);
  const size_t n = sc.z.size();
  size_t k = 0;
  for (auto _ : state) {
    f.Predict(kDt, kAccelPsd);
    bool ok = false;
    UpdateResult r = f.UpdatePosition(sc.z[k], sc.R, 1e9, &ok);
    benchmark::DoNotOptimize(r);
    benchmark::DoNotOptimize(f.P().data());
    if (++k == n) k = 0;
  }
}
BENCHMARK(BM_FixedEigenPredictUpdate);

// cv::KalmanFilter: predict() + correct() (no NIS or gate; standard-form P).
void BM_OpenCvPredictUpdate(benchmark::State& state) {
  const Scenario& sc = TheScenario();
  cv::KalmanFilter kf = MakeOpenCvFilter(sc.p0, sc.cov_p0, sc.R);
  cv::Mat z(2, 1, CV_64F);
  const size_t n = sc.z.size();
  size_t k = 0;
  for (auto _ : state) {
    kf.predict();
    z.at<double>(0) = sc.z[k].x();
    z.at<double>(1) = sc.z[k].y();
    const cv::Mat& x = kf.correct(z);
    benchmark::DoNotOptimize(x.data);
    if (++k == n) k = 0;
  }
}
BENCHMARK(BM_OpenCvPredictUpdate);

}  // namespace
}  // namespace tether::tracking

int main(int argc, char** argv) {
  tether::tracking::CheckAgreementOrDie();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
