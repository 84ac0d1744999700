// Kalman predict and update with fixed-size Eigen (the tracker's filter).
#include "benchmark/benchmark.h"
#include "server/tracking/cv_filter.h"
#include "server/tracking/imm_filter.h"

namespace tether::tracking {
namespace {

void BM_CvPredictUpdatePosition(benchmark::State& state) {
  CvFilter f({4.0, 1.0}, Eigen::Matrix2d::Identity() * 0.01, 1.0);
  const Eigen::Matrix2d R = Eigen::Vector2d(0.02, 0.001).asDiagonal();
  for (auto _ : state) {
    f.Predict(0.02, 0.5);
    auto r = f.UpdatePosition({4.0, 1.0}, R, 1e9);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_CvPredictUpdatePosition);

void PredictUpdateRanges(benchmark::State& state, RangeOrder order) {
  CvFilter f({4.0, 1.0}, Eigen::Matrix2d::Identity() * 0.01, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0, -0.3}, {0, 0.3}};
  Eigen::VectorXd z(2);
  z << (Eigen::Vector2d(4, 1) - anchors[0]).norm(), (Eigen::Vector2d(4, 1) - anchors[1]).norm();
  const Eigen::MatrixXd R = Eigen::MatrixXd::Identity(2, 2) * 0.0025;
  for (auto _ : state) {
    f.Predict(0.02, 0.5);
    auto r = f.UpdateRanges(anchors, z, R, 1e9, order);
    benchmark::DoNotOptimize(r);
  }
}

void BM_CvPredictUpdateRanges(benchmark::State& state) {
  PredictUpdateRanges(state, RangeOrder::kFirst);
}
BENCHMARK(BM_CvPredictUpdateRanges);

// The tracker's default (decisions/0011): the range's bend in the predicted
// range and the innovation covariance.
void BM_CvPredictUpdateRangesSecondOrder(benchmark::State& state) {
  PredictUpdateRanges(state, RangeOrder::kSecond);
}
BENCHMARK(BM_CvPredictUpdateRangesSecondOrder);

// The operator's track per UWB cycle: the IMM's mix, predict, second-order
// range update and reweigh: state.range(0) = 0 the steady and manoeuvring
// modes, 1 with the standing mode too, 2 with the smooth one as well (the
// default; decisions/0004). state.range(1) = 1: both anchors' ranges flagged,
// with their bias states (decisions/0016: the augmented 8-state path).
void BM_ImmPredictUpdateRanges(benchmark::State& state) {
  std::vector<MotionMode> modes = {{0.05, 4.0}, {2.0, 1.5}};
  if (state.range(0) == 2) {
    MotionMode smooth{0.001, 4.0};
    smooth.needs_camera = true;
    modes.push_back(smooth);
  }
  if (state.range(0) >= 1) {
    MotionMode standing;
    standing.mean_sojourn_s = 4.0;
    standing.standing = true;
    standing.standing_position_psd = 1e-4;
    modes.push_back(standing);
  }
  ImmFilter f(modes, {4.0, 1.0}, Eigen::Matrix2d::Identity() * 0.01, 1.0);
  const std::vector<Eigen::Vector2d> anchors = {{0, -0.3}, {0, 0.3}};
  Eigen::VectorXd z(2);
  z << (Eigen::Vector2d(4, 1) - anchors[0]).norm(), (Eigen::Vector2d(4, 1) - anchors[1]).norm();
  const Eigen::MatrixXd R = Eigen::MatrixXd::Identity(2, 2) * 0.0025;
  std::vector<int> anchor_ids;
  if (state.range(1) == 1) {
    f.StartRangeBias(0, 0.15, 0.002);
    f.StartRangeBias(1, 0.15, 0.002);
    anchor_ids = {0, 1};
  }
  for (auto _ : state) {
    f.Predict(0.02);
    auto r = f.UpdateRanges(anchors, z, R, 1e9, true, RangeOrder::kSecond, true, anchor_ids);
    benchmark::DoNotOptimize(r);
  }
}
BENCHMARK(BM_ImmPredictUpdateRanges)->ArgsProduct({{0, 1, 2}, {0, 1}});

}  // namespace
}  // namespace tether::tracking
