#include "server/uwb_analysis/calibration.h"

#include <cmath>
#include <functional>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/time/time.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/config/config.h"
#include "server/protoconv/protoconv.h"
#include "server/recording/recording.h"
#include "server/sim/simulator.h"
#include "server/uwb_analysis/calibration_report.h"
#include "server/uwb_analysis/cucudasluv.h"
#include "server/uwb_analysis/stats.h"
#include "server/uwb_analysis/uwb_commands.h"

namespace tether::uwb_analysis {
namespace {

using ::testing::HasSubstr;
using ::testing::SizeIs;

std::string AssetsDir() {
  const char* env = std::getenv("TETHER_ASSETS_DIR");
  return env != nullptr && env[0] != '\0' ? env : TETHER_DEFAULT_ASSETS_DIR;
}

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() /
          absl::StrCat("tether_uwbcal_", ::testing::UnitTest::GetInstance()->random_seed(), "_", name))
      .string();
}

// Ranges at 2, 4, ..., 60 m (true), n per distance, whose offset as a function
// of the measured range is `offset`, plus N(0, sigma) noise on the measured range.
std::vector<CalibrationSample> Synthetic(const std::function<double(double)>& offset, double sigma,
                                         int n, unsigned seed = 11) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, sigma);
  std::vector<CalibrationSample> out;
  for (int d = 2; d <= 60; d += 2) {
    for (int i = 0; i < n; ++i) {
      // Solve measured - offset(measured) = true + noise by fixed point.
      const double target = d + noise(rng);
      double m = target;
      for (int it = 0; it < 50; ++it) m = target + offset(m);
      out.push_back({m, static_cast<double>(d), absl::StrCat("d", d), static_cast<double>(d), "s"});
    }
  }
  return out;
}

TEST(CalibrationTest, PolynomialFitRecoversTheCoefficients) {
  const std::vector<double> c = {-0.07, 0.012, -1.5e-4, 1.0e-6};
  auto poly = [&](double m) { return c[0] + m * (c[1] + m * (c[2] + m * c[3])); };
  const std::vector<CalibrationSample> s = Synthetic(poly, 0.0, 3);
  for (int degree = 3; degree <= 4; ++degree) {
    absl::StatusOr<models::RangeOffsetModel> m =
        FitOffset(s, {OffsetCandidate::Kind::kPolynomial, degree, 0.0});
    ASSERT_TRUE(m.ok()) << m.status();
    ASSERT_THAT(m->polynomial, SizeIs(degree + 1));
    for (int k = 0; k <= 3; ++k) EXPECT_NEAR(m->polynomial[k], c[k], 1e-7 * std::pow(30.0, -k));
    for (double d = 2; d <= 60; d += 1) EXPECT_NEAR(m->Offset(d), poly(d), 1e-9);
  }
  // With noise: still within the statistical error.
  const std::vector<CalibrationSample> noisy = Synthetic(poly, 0.03, 90);
  absl::StatusOr<models::RangeOffsetModel> m =
      FitOffset(noisy, {OffsetCandidate::Kind::kPolynomial, 3, 0.0});
  ASSERT_TRUE(m.ok());
  for (double d = 2; d <= 60; d += 2) EXPECT_NEAR(m->Offset(d), poly(d), 0.006) << d;
  // Too few distinct distances for the degree.
  std::vector<CalibrationSample> two = {{1, 1, "a", 1, "s"}, {1, 1, "a", 1, "s"}, {2, 2, "b", 2, "s"}};
  EXPECT_FALSE(FitOffset(two, {OffsetCandidate::Kind::kPolynomial, 2, 0.0}).ok());
  EXPECT_FALSE(FitOffset({}, {OffsetCandidate::Kind::kPolynomial, 1, 0.0}).ok());
}

TEST(CalibrationTest, TableFitRecoversAPiecewiseLinearOffset) {
  // Knots at the data ends and every 10 m: the fit is exact for an offset
  // that is linear between those knots.
  const std::vector<CalibrationSample> probe = Synthetic([](double) { return 0.0; }, 0.0, 1);
  const double lo = probe.front().measured_m, hi = probe.back().measured_m;
  models::RangeOffsetModel truth;
  truth.table = {{lo, -0.05}, {10, 0.03}, {20, 0.10}, {30, 0.12}, {40, 0.2}, {50, 0.22}, {hi, 0.25}};
  const std::vector<CalibrationSample> s =
      Synthetic([&](double m) { return truth.Offset(m); }, 0.0, 2);
  absl::StatusOr<models::RangeOffsetModel> m =
      FitOffset(s, {OffsetCandidate::Kind::kTable, 0, 10.0});
  ASSERT_TRUE(m.ok()) << m.status();
  for (double d = 2; d <= 60; d += 0.5) EXPECT_NEAR(m->Offset(d), truth.Offset(d), 2e-3) << d;
  EXPECT_EQ(m->table.size(), 7u);
}

TEST(CalibrationTest, ModelChoicePrefersTheSimplestThatPredicts) {
  // A straight line with noise: degree 1 (2 parameters) is chosen, not a table.
  const std::vector<CalibrationSample> s =
      Synthetic([](double m) { return -0.05 + 0.006 * m; }, 0.03, 60);
  absl::StatusOr<OffsetFit> fit = FitAndChoose(s);
  ASSERT_TRUE(fit.ok()) << fit.status();
  EXPECT_EQ(fit->chosen.kind, OffsetCandidate::Kind::kPolynomial);
  EXPECT_EQ(fit->chosen.degree, 1);
  EXPECT_NEAR(fit->offset.polynomial[0], -0.05, 0.01);
  EXPECT_NEAR(fit->offset.polynomial[1], 0.006, 3e-4);
  for (const BinRow& r : fit->bins) EXPECT_LT(std::abs(r.bias_after_m), 0.02) << r.group;
  // A curved offset needs more than a line.
  const std::vector<CalibrationSample> curved =
      Synthetic([](double m) { return 0.3 * (1 - std::exp(-m / 12.0)) - 0.08; }, 0.02, 40);
  absl::StatusOr<OffsetFit> cfit = FitAndChoose(curved);
  ASSERT_TRUE(cfit.ok());
  EXPECT_GT(ModelParameters(cfit->offset), 2);
}

TEST(CalibrationTest, SigmaOnGaussianNoiseIsWithinTheChiSquareBounds) {
  constexpr double kSigma = 0.03;
  constexpr int kPerBin = 90;
  const std::vector<CalibrationSample> s =
      Synthetic([](double m) { return 0.01 + 0.004 * m; }, kSigma, kPerBin, 23);
  absl::StatusOr<OffsetFit> fit = FitAndChoose(s);
  ASSERT_TRUE(fit.ok());
  // Per bin: (n - 1) s^2 / sigma^2 ~ chi-square(n - 1). Two-sided 1e-4 per
  // bin (30 bins: a false failure about once in 1700 seeds; the seed is fixed).
  const double lo = ChiSquareQuantile(1e-4, kPerBin - 1), hi = ChiSquareQuantile(1 - 1e-4, kPerBin - 1);
  ASSERT_THAT(fit->bins, SizeIs(30));
  for (const BinRow& r : fit->bins) {
    const double stat = (r.n - 1) * r.std_after_m * r.std_after_m / (kSigma * kSigma);
    EXPECT_GT(stat, lo) << r.group;
    EXPECT_LT(stat, hi) << r.group;
  }
  // The written sigma (cross-validated residual RMS) over all 2700 ranges.
  const int n = static_cast<int>(s.size());
  const double stat = n * fit->sigma_m * fit->sigma_m / (kSigma * kSigma);
  EXPECT_GT(stat, ChiSquareQuantile(1e-3, n));
  EXPECT_LT(stat, ChiSquareQuantile(1 - 1e-3, n) * 1.01);  // + the CV prediction error
}

TEST(CalibrationTest, ChiSquareQuantile) {
  // Reference values (R: qchisq).
  EXPECT_NEAR(ChiSquareQuantile(0.95, 10), 18.307, 0.02);
  EXPECT_NEAR(ChiSquareQuantile(0.05, 89), 68.249, 0.05);
  EXPECT_NEAR(ChiSquareQuantile(0.999, 89), 135.978, 0.1);
  EXPECT_NEAR(ChiSquareQuantile(0.999, 100), 149.449, 0.1);
  EXPECT_NEAR(NormalQuantile(0.975), 1.959964, 1e-6);
}

TEST(CalibrationTest, YamlRoundTripsThroughParseConfig) {
  config::TetherConfig base = config::DefaultConfig();
  base.uwb.obstruction.min_first_path_power_dbm = -87.5;
  base.uwb.obstruction.policy = models::ObstructionPolicy::kDrop;
  models::UwbAnchor third;
  third.id = "rear \"3\"";
  third.p_RA = {-0.25, 0.125};
  third.sigma_m = 0.07;
  third.offset.polynomial = {0.1};
  base.uwb.anchors.push_back(third);

  std::vector<AnchorCalibration> cal(2);
  cal[0].anchor_id = "generic";
  cal[0].fit.emplace();
  cal[0].fit->offset.polynomial = {-0.0712345678, 0.0123456789, -1.23456789e-4, 1.1e-6};
  cal[0].fit->sigma_m = 0.0345678;
  cal[1].anchor_id = "master";
  cal[1].fit.emplace();
  cal[1].fit->offset.table = {{1.9, -0.07}, {10, 0.08}, {60.25, 0.3}};
  cal[1].fit->sigma_m = 0.041;
  const std::string yaml = CalibrationYaml(base.uwb, cal, {"a comment", "", "another"});
  EXPECT_THAT(yaml, HasSubstr("# a comment\n#\n# another\nuwb:\n"));

  absl::StatusOr<config::TetherConfig> parsed = config::ParseConfig(yaml, "calibration.yaml");
  ASSERT_TRUE(parsed.ok()) << parsed.status() << "\n" << yaml;
  const models::UwbConfig& u = parsed->uwb;
  ASSERT_THAT(u.anchors, SizeIs(3));
  EXPECT_EQ(u.anchors[0].id, "generic");
  EXPECT_EQ(u.anchors[1].id, "master");
  EXPECT_EQ(u.anchors[2].id, "rear \"3\"");
  for (int i = 0; i < 3; ++i) {
    EXPECT_DOUBLE_EQ(u.anchors[i].p_RA.x(), base.uwb.anchors[i].p_RA.x());
    EXPECT_DOUBLE_EQ(u.anchors[i].p_RA.y(), base.uwb.anchors[i].p_RA.y());
  }
  EXPECT_NEAR(u.anchors[0].sigma_m, 0.0345678, 1e-5);
  EXPECT_NEAR(u.anchors[1].sigma_m, 0.041, 1e-9);
  EXPECT_DOUBLE_EQ(u.anchors[2].sigma_m, 0.07);  // not calibrated: kept
  ASSERT_THAT(u.anchors[0].offset.polynomial, SizeIs(4));
  for (int k = 0; k < 4; ++k) {
    EXPECT_NEAR(u.anchors[0].offset.polynomial[k], cal[0].fit->offset.polynomial[k],
                1e-8 * std::abs(cal[0].fit->offset.polynomial[k]));
  }
  EXPECT_EQ(u.anchors[1].offset.table, cal[1].fit->offset.table);
  EXPECT_EQ(u.anchors[2].offset.polynomial, std::vector<double>{0.1});
  EXPECT_EQ(u.baseline_sigma_m, base.uwb.baseline_sigma_m);
  EXPECT_EQ(u.infeasibility_tolerance_sigma, base.uwb.infeasibility_tolerance_sigma);
  EXPECT_EQ(u.obstruction.max_power_gap_db, base.uwb.obstruction.max_power_gap_db);
  EXPECT_EQ(u.obstruction.min_first_path_power_dbm, -87.5);
  EXPECT_FALSE(u.obstruction.max_cir_rise_time_ns.has_value());
  EXPECT_EQ(u.obstruction.policy, models::ObstructionPolicy::kDrop);
  EXPECT_EQ(u.obstruction.inflate_factor, base.uwb.obstruction.inflate_factor);
  EXPECT_EQ(u.obstruction.nlos_bias_m, base.uwb.obstruction.nlos_bias_m);
}

TEST(CalibrationTest, CucudasluvFileReader) {
  const std::string path = TempPath("12m.csv");
  std::ofstream(path, std::ios::binary)
      << "timestamp,Transmission #,Distance,RSSI(dBm),RSSI_fp(dBm)\n"
         "1.0,1,12.10,-80.5,-81.5\r\n"
         "1.1,2,12.20,-80.0,\n"
         "1.2,3,abc,-80.0,-81.0\n"
         "1.3,4,12.3\n"
         "\n"
         "Distance Mean,12.15\n"
         "Distance Std,0.05\n";
  absl::StatusOr<CucudasluvFile> f = ReadCucudasluvFile(path, true, 50.0, 12.0);
  ASSERT_TRUE(f.ok()) << f.status();
  ASSERT_THAT(f->samples, SizeIs(2));
  EXPECT_DOUBLE_EQ(f->samples[0].measured_m, 12.10);
  EXPECT_DOUBLE_EQ(*f->samples[0].rssi_fp_dbm, -81.5);
  EXPECT_FALSE(f->samples[1].rssi_fp_dbm.has_value());
  EXPECT_EQ(f->summary_lines, 2);
  ASSERT_THAT(f->problems, SizeIs(2));
  EXPECT_EQ(f->problems[0].line, 4);
  EXPECT_EQ(f->problems[1].line, 5);
  EXPECT_DOUBLE_EQ(f->true_range_m, std::sqrt(144.0 + 0.25));
  std::ofstream(path, std::ios::binary) << "a,b\n1,2\n";
  EXPECT_FALSE(ReadCucudasluvFile(path, true, 50.0, 12.0).ok());
  std::remove(path.c_str());
}

// A simulator run written as a recording: ranges, ground truth at the camera
// rate (15 Hz, interpolated to the 50 Hz UWB cycles), the built-in offsets.
std::string SimulatedRecording(const std::string& name) {
  config::TetherConfig config = config::DefaultConfig();
  config.simulator.scenario = "default";
  config.simulator.duration_s = 120.0;
  config.simulator.realtime_factor = 0.0;
  const absl::Time start = absl::FromUnixSeconds(1700000000);
  absl::StatusOr<std::unique_ptr<sim::Simulator>> s = sim::Simulator::Create(config, start);
  EXPECT_TRUE(s.ok()) << s.status();
  if (!s.ok()) return "";
  std::vector<sim::SimEvent> events;
  (*s)->Step((*s)->end_time(), &events);
  const std::string path = TempPath(name);
  absl::StatusOr<std::unique_ptr<recording::RecordingWriter>> w =
      recording::RecordingWriter::Open(path);
  EXPECT_TRUE(w.ok());
  v1::LogRecord header;
  header.mutable_header()->set_source("simulator");
  EXPECT_TRUE((*w)->Write(header).ok());
  for (const sim::SimEvent& e : events) {
    if (const auto* u = std::get_if<UwbRanging>(&e.payload)) {
      EXPECT_TRUE((*w)->Write(protoconv::ToRecord(Measurement(*u), e.available_time)).ok());
    } else if (const auto* g = std::get_if<GroundTruth>(&e.payload)) {
      EXPECT_TRUE((*w)->Write(protoconv::ToRecord(*g)).ok());
    }
  }
  EXPECT_TRUE((*w)->Flush().ok());
  return path;
}

TEST(CalibrationTest, RecoversTheSimulatorsOffsetsFromARecording) {
  const std::string path = SimulatedRecording("sim.tlog");
  ASSERT_FALSE(path.empty());
  absl::StatusOr<RecordingSamples> r = ReadRecordingSamples(path);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->source, "simulator");
  EXPECT_GT(r->uwb_cycles, 5000);
  EXPECT_GT(r->used, 0.8 * r->ranges);
  EXPECT_GT(r->obstructed, 0);  // bystanders cross the line of sight

  CalibrationInputs in;
  in.recordings = {path};
  absl::StatusOr<CalibrationRun> run = RunCalibration(in);
  ASSERT_TRUE(run.ok()) << run.status();
  ASSERT_THAT(run->anchors, SizeIs(2));
  for (size_t i = 0; i < 2; ++i) {
    SCOPED_TRACE(run->anchors[i].anchor_id);
    ASSERT_TRUE(run->anchors[i].fit.has_value());
    const OffsetFit& fit = *run->anchors[i].fit;
    const models::RangeOffsetModel truth = sim::BuiltInRangeOffset(i);
    for (double d = std::ceil(fit.min_measured_m); d <= fit.max_measured_m; d += 0.5) {
      EXPECT_NEAR(fit.offset.Offset(d), truth.Offset(d), 0.01) << d;
    }
    // The simulator's LOS noise is the anchor's sigma_m, 0.05 m.
    EXPECT_NEAR(fit.sigma_m, 0.05, 0.005);
  }
  // The flagged ranges' excess: what the simulator added to them (its
  // episode biases, drawn in [0.1, 0.5] m, and tripled noise), measured here
  // against its own offsets and the truth.
  double excess = 0.0;
  int flagged = 0;
  for (size_t i = 0; i < 2; ++i) {
    const models::RangeOffsetModel truth = sim::BuiltInRangeOffset(i);
    for (const CalibrationSample& f : r->obstructed_per_anchor[i]) {
      excess += f.measured_m - truth.Offset(f.measured_m) - f.true_m;
      ++flagged;
    }
  }
  ASSERT_GE(flagged, kMinNlosSamples);
  excess /= flagged;
  EXPECT_EQ(run->nlos.n, flagged);
  EXPECT_TRUE(run->nlos_written);
  EXPECT_NEAR(run->nlos.mean_m, excess, 0.01);  // the fitted offsets are within 1 cm
  EXPECT_GT(run->nlos.mean_m, 0.1);
  EXPECT_LT(run->nlos.mean_m, 0.5);
  // Its two parts: the simulator's flagged noise is 3 x 0.05 m, and its
  // episode biases are uniform over 0.4 m (sd 0.115 m), a dozen or so draws
  // here, so only the order of magnitude is checked.
  EXPECT_NEAR(run->nlos.noise_sd_m, 0.15, 0.015);
  EXPECT_GT(run->nlos.episode_sd_m, 0.05);
  EXPECT_LT(run->nlos.episode_sd_m, 0.2);
  EXPECT_NEAR(run->nlos.sd_m * run->nlos.sd_m,
              run->nlos.noise_sd_m * run->nlos.noise_sd_m +
                  run->nlos.episode_sd_m * run->nlos.episode_sd_m,
              1e-12);
  // The written configuration parses and carries the fits.
  absl::StatusOr<config::TetherConfig> parsed = config::ParseConfig(run->yaml);
  ASSERT_TRUE(parsed.ok()) << parsed.status() << "\n" << run->yaml;
  EXPECT_FALSE(parsed->uwb.anchors[0].offset.empty());
  EXPECT_NEAR(parsed->uwb.obstruction.nlos_bias_m, run->nlos.mean_m, 1e-6);
  EXPECT_NEAR(parsed->uwb.obstruction.nlos_bias_sigma_m, run->nlos.episode_sd_m, 1e-6);
  // The noise over the fitted sigma_m (0.05 m): the simulator's factor of 3.
  EXPECT_NEAR(run->nlos_inflate_factor, 3.0, 0.35);
  EXPECT_NEAR(parsed->uwb.obstruction.inflate_factor, run->nlos_inflate_factor, 1e-6);
  EXPECT_THAT(CalibrationMarkdown(*run, "tether calibrate uwb"), HasSubstr("## Recordings"));
  std::remove(path.c_str());
}

// ---- Real data (skipped without the shared assets).

TEST(CalibrationRealDataTest, HeldOutHeightsWithinTheDocumentedBias) {
  const std::string dir = AssetsDir() + "/uwb/cucudasluv_static";
  if (!std::filesystem::is_directory(dir)) {
    GTEST_SKIP() << "missing " << dir << " (shared assets: set TETHER_ASSETS_DIR)";
  }
  absl::StatusOr<std::vector<CucudasluvFile>> files = ReadCucudasluvDir(dir);
  ASSERT_TRUE(files.ok()) << files.status();
  CalibrationInputs in;
  in.cucudasluv = *files;
  absl::StatusOr<CalibrationRun> run = RunCalibration(in);
  ASSERT_TRUE(run.ok()) << run.status();
  ASSERT_TRUE(run->cucudasluv.has_value());
  const CucudasluvCalibration& c = *run->cucudasluv;
  ASSERT_THAT(c.held_out, SizeIs(2));  // 50.0 and 137.5 cm
  // The documented result (docs/uwb-calibration.md): on the held-out heights
  // the mean |bias| falls at least fourfold and stays at or below
  // kDocumentedMeanAbsBiasM; the worst distance is within kDocumentedMaxAbsBiasM.
  for (const HeightCheck& h : c.held_out) {
    SCOPED_TRACE(HeightLabel(h.height_cm));
    EXPECT_EQ(h.rows.size(), h.height_cm > 100 ? 28u : 30u);
    EXPECT_LE(h.mean_abs_after_m, kDocumentedMeanAbsBiasM);
    EXPECT_LE(h.max_abs_after_m, kDocumentedMaxAbsBiasM);
    EXPECT_LT(4 * h.mean_abs_after_m, h.mean_abs_before_m);
    EXPECT_LT(h.mean_std_m, kPaperSigmaM);
  }
  for (const LeaveOneHeightOut& l : c.loho) {
    SCOPED_TRACE(HeightLabel(l.held_out_cm));
    EXPECT_LE(l.check.mean_abs_after_m, kDocumentedMeanAbsBiasM);
    EXPECT_LE(l.check.max_abs_after_m, kDocumentedMaxAbsBiasM);
    EXPECT_LT(4 * l.check.mean_abs_after_m, l.check.mean_abs_before_m);
  }
  absl::StatusOr<config::TetherConfig> parsed = config::ParseConfig(run->yaml);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
}

}  // namespace
}  // namespace tether::uwb_analysis

namespace tether::uwb_analysis {
namespace {

TEST(UwbCommandsTest, CalibrateFromARecordingWritesParsableYaml) {
  const std::string rec = SimulatedRecording("cli.tlog");
  ASSERT_FALSE(rec.empty());
  const std::string yaml = TempPath("cli.yaml");
  const std::string md = TempPath("cli.md");
  std::ostringstream out, err;
  const int rc = RunCalibrateCommand({"uwb", "--recording", rec, "--out", yaml, "--markdown", md},
                                     out, err);
  ASSERT_EQ(rc, 0) << err.str();
  std::ifstream in(yaml);
  std::stringstream text;
  text << in.rdbuf();
  absl::StatusOr<config::TetherConfig> parsed = config::ParseConfig(text.str(), yaml);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  EXPECT_FALSE(parsed->uwb.anchors[1].offset.empty());
  EXPECT_THAT(out.str(), HasSubstr("# UWB range calibration"));
  EXPECT_TRUE(std::ifstream(md).good());
  for (const std::string& p : {rec, yaml, md}) std::remove(p.c_str());
}

TEST(UwbCommandsTest, ArgumentErrors) {
  auto run = [](std::vector<std::string> args, std::string* err_text = nullptr) {
    std::ostringstream out, err;
    const int rc = RunCalibrateCommand(args, out, err);
    if (err_text) *err_text = err.str();
    return rc;
  };
  std::string err;
  EXPECT_EQ(run({}, &err), 2);
  EXPECT_THAT(err, HasSubstr("uwb"));
  EXPECT_EQ(run({"camera"}, &err), 2);
  EXPECT_THAT(err, HasSubstr("unknown sensor"));
  EXPECT_EQ(run({"uwb"}, &err), 2);
  EXPECT_THAT(err, HasSubstr("no calibration data"));
  EXPECT_EQ(run({"uwb", "--cucudasluv", "/nonexistent", "--fit-heights", "x"}, &err), 2);
  EXPECT_THAT(err, HasSubstr("--fit-heights"));
  EXPECT_EQ(run({"uwb", "--bogus", "1"}, &err), 2);
  EXPECT_EQ(run({"uwb", "--cucudasluv", "/nonexistent"}, &err), 1);
  EXPECT_EQ(run({"uwb", "--recording", "/nonexistent.tlog"}, &err), 1);
  EXPECT_EQ(run({"uwb", "--help"}), 0);

  std::ostringstream out, e;
  EXPECT_EQ(RunEvaluateObstructionCommand({"--assets", "/nonexistent"}, out, e), 1);
  EXPECT_THAT(e.str(), HasSubstr("TETHER_ASSETS_DIR"));
  EXPECT_EQ(RunEvaluateObstructionCommand({"--frobnicate"}, out, e), 2);
  EXPECT_EQ(RunEvaluateObstructionCommand({"--help"}, out, e), 0);
}

}  // namespace
}  // namespace tether::uwb_analysis
