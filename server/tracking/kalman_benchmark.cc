// Constant-velocity Kalman predict + position update: the tracker's own
// filter (CvFilter, fixed-size Eigen) against OpenCV's cv::KalmanFilter
// running the same model.
//
// Model (cv_filter.h): x = [p_x, p_y, v_x, v_y], F = [I dt I; 0 I],
// Q = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I], H = [I 0], R a 2x2 covariance.
// CvFilter::Predict and UpdatePosition run on fixed-size matrices (the
// update in Joseph form, symmetrised, with the LLT of S, NIS,
// log-likelihood and gate); cv::KalmanFilter does less (standard-form P
// update, no NIS or gate).
//
// Before timing, main() runs the same measurement sequence through both and
// aborts unless they agree on the state and covariance to 1e-9 at every step.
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

// Runs the sequence through both filters; aborts on any disagreement.
void CheckAgreementOrDie() {
  const Scenario& sc = TheScenario();
  const double inf = std::numeric_limits<double>::infinity();
  CvFilter ours(sc.p0, sc.cov_p0, kVelSigma);
  cv::KalmanFilter kf = MakeOpenCvFilter(sc.p0, sc.cov_p0, sc.R);
  cv::Mat z(2, 1, CV_64F);
  double worst = 0.0;
  for (size_t k = 0; k < sc.z.size(); ++k) {
    ours.Predict(kDt, kAccelPsd);
    kf.predict();
    auto r = ours.UpdatePosition(sc.z[k], sc.R, inf);
    z.at<double>(0) = sc.z[k].x();
    z.at<double>(1) = sc.z[k].y();
    kf.correct(z);
    if (!r.ok() || !r->applied) {
      std::fprintf(stderr, "kalman_benchmark: update %zu not applied\n", k);
      std::abort();
    }
    const double d = MaxAbsDiff(ours.x(), ours.P(), kf.statePost, kf.errorCovPost);
    worst = std::max(worst, d);
    if (!(d <= kTolerance)) {
      std::fprintf(stderr,
                   "kalman_benchmark: filters disagree at step %zu: |CvFilter - OpenCV| = %g "
                   "(state/cov); tolerance %g\n",
                   k, d, kTolerance);
      std::abort();
    }
  }
  std::fprintf(stderr,
               "kalman_benchmark: %zu predict+update steps agree: max |CvFilter - "
               "cv::KalmanFilter| = %.3g (tolerance %g)\n",
               sc.z.size(), worst, kTolerance);
}

// Ours: the tracker's CvFilter (fixed-size Eigen), with its NIS,
// log-likelihood and gate.
void BM_CvFilterPredictUpdate(benchmark::State& state) {
  const Scenario& sc = TheScenario();
  CvFilter f(sc.p0, sc.cov_p0, kVelSigma);
  const size_t n = sc.z.size();
  size_t k = 0;
  for (auto _ : state) {
    f.Predict(kDt, kAccelPsd);
    auto r = f.UpdatePosition(sc.z[k], sc.R, 1e9);
    benchmark::DoNotOptimize(r);
    benchmark::DoNotOptimize(f.P().data());
    if (++k == n) k = 0;
  }
}
BENCHMARK(BM_CvFilterPredictUpdate);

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
