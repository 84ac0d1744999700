// Per-measurement cost of the models on the tracker's hot path. The inputs vary
// slightly between iterations so the compiler cannot fold the work away.

#include <vector>

#include "benchmark/benchmark.h"
#include "server/models/camera.h"
#include "server/models/fusion.h"
#include "server/models/uwb.h"

namespace tether::models {
namespace {

void BM_SolveTwoAnchors(benchmark::State& state) {
  const UwbConfig config = UwbConfig::PaperDefault();
  double d1 = 4.01, d2 = 4.12;
  for (auto _ : state) {
    auto fix = SolveTwoAnchors(config, d1, d2, 0.05, 0.05);
    benchmark::DoNotOptimize(fix);
    d1 += 1e-9;
  }
}
BENCHMARK(BM_SolveTwoAnchors);

void BM_CorrectRangeAndSolveTwoAnchors(benchmark::State& state) {
  UwbConfig config = UwbConfig::PaperDefault();
  for (auto& a : config.anchors) a.offset.table = {{1.0, 0.12}, {5.0, 0.08}, {10.0, 0.15}};
  UwbRange r1, r2;
  r1.range_m = 4.1;
  r2.range_m = 4.2;
  r1.diagnostics.rx_power_dbm = r2.diagnostics.rx_power_dbm = -80.0;
  r1.diagnostics.first_path_power_dbm = r2.diagnostics.first_path_power_dbm = -83.0;
  for (auto _ : state) {
    auto c1 = CorrectRange(config.anchors[0], config.obstruction, r1);
    auto c2 = CorrectRange(config.anchors[1], config.obstruction, r2);
    auto fix = SolveTwoAnchors(config, c1->range_m, c2->range_m, c1->sigma_m, c2->sigma_m);
    benchmark::DoNotOptimize(fix);
    r1.range_m += 1e-9;
  }
}
BENCHMARK(BM_CorrectRangeAndSolveTwoAnchors);

void BM_SolveMultiAnchor4(benchmark::State& state) {
  std::vector<UwbAnchor> anchors(4);
  const Eigen::Vector2d positions[4] = {{0.3, -0.3}, {0.3, 0.3}, {-0.3, 0.3}, {-0.3, -0.3}};
  std::vector<CorrectedRange> ranges(4);
  const Eigen::Vector2d p(3.0, 1.0);
  for (int i = 0; i < 4; ++i) {
    anchors[i].p_RA = positions[i];
    ranges[i] = {(p - positions[i]).norm() + 0.01 * (i - 1.5), 0.05, false, false};
  }
  for (auto _ : state) {
    auto fix = SolveMultiAnchor(anchors, ranges);
    benchmark::DoNotOptimize(fix);
  }
}
BENCHMARK(BM_SolveMultiAnchor4);

void BM_BackProject(benchmark::State& state) {
  CameraConfig config = CameraConfig::PaperDefault();
  if (state.range(0) != 0) {
    config.intrinsics.distortion.k1 = -0.0553;
    config.intrinsics.distortion.k2 = 0.0654;
    config.intrinsics.distortion.p1 = -0.00072;
    config.intrinsics.distortion.p2 = 0.00061;
    config.intrinsics.distortion.k3 = -0.0207;
  }
  PixelMeasurement m;
  m.pixel = {700.0, 300.0};
  m.depth_m = 4.0;
  for (auto _ : state) {
    auto point = BackProject(config, m);
    benchmark::DoNotOptimize(point);
    m.pixel.x() += 1e-9;
  }
}
BENCHMARK(BM_BackProject)->ArgName("distorted")->Arg(0)->Arg(1);

void BM_Fuse2(benchmark::State& state) {
  Gaussian2 uwb, cam;
  uwb.mean << 4.0, 0.1;
  uwb.cov << 0.0012, 0.0004, 0.0004, 0.09;
  cam.mean << 4.1, 0.0;
  cam.cov << 0.0230, -0.0011, -0.0011, 0.0007;
  Gaussian2 inputs[2] = {uwb, cam};
  for (auto _ : state) {
    auto fused = Fuse(inputs);
    benchmark::DoNotOptimize(fused);
    inputs[0].mean.x() += 1e-9;
  }
}
BENCHMARK(BM_Fuse2);

// The per-frame pipeline's default fusion: the camera fix with the two ranges
// linearised at the fused point (Gauss-Newton, decisions/0012).
void BM_FuseRanges2(benchmark::State& state) {
  const UwbConfig uwb = UwbConfig::PaperDefault();
  Gaussian2 cam;
  cam.mean << 4.1, 0.0;
  cam.cov << 0.0230, -0.0011, -0.0011, 0.0007;
  const Eigen::Vector2d tag(4.0, 0.1);
  std::vector<RangeObservation> ranges;
  for (const UwbAnchor& a : uwb.anchors) {
    ranges.push_back({a.p_RA, (tag - a.p_RA).norm() + 0.02, 0.05});
  }
  for (auto _ : state) {
    auto fused = FuseRanges(cam, ranges, uwb.baseline_sigma_m);
    benchmark::DoNotOptimize(fused);
    cam.mean.x() += 1e-9;
  }
}
BENCHMARK(BM_FuseRanges2);

}  // namespace
}  // namespace tether::models
