#include "server/uwb_analysis/obstruction.h"

#include <fstream>
#include <random>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/uwb_analysis/obstruction_report.h"

namespace tether::uwb_analysis {
namespace {

using ::testing::HasSubstr;

std::string AssetsDir() {
  const char* env = std::getenv("TETHER_ASSETS_DIR");
  return env != nullptr && env[0] != '\0' ? env : TETHER_DEFAULT_ASSETS_DIR;
}

ObstructionSample Sample(int file, ChannelClass c, double gap, double fp, double error) {
  ObstructionSample s;
  s.file_id = file;
  s.label = c;
  s.true_range_m = 3.0;
  s.range_m = 3.0 + error;
  s.diagnostics.first_path_power_dbm = fp;
  s.diagnostics.rx_power_dbm = fp + gap;
  s.diagnostics.cir_rise_time_ns = gap;  // any monotone stand-in
  return s;
}

// LOS gaps 2-4 dB, NLOS 9-11 dB with +0.5 m error, NDP 12-14 dB with +1.5 m.
std::vector<ObstructionSample> Synthetic() {
  std::vector<ObstructionSample> s;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(0.0, 2.0);
  for (int i = 0; i < 200; ++i) {
    s.push_back(Sample(1 + i % 3, ChannelClass::kLos, 2.0 + u(rng), -82.0, 0.1));
    s.push_back(Sample(4 + i % 3, ChannelClass::kNlos, 9.0 + u(rng), -95.0, 0.5));
    s.push_back(Sample(7 + i % 3, ChannelClass::kNdpNlos, 12.0 + u(rng), -100.0, 1.5));
  }
  return s;
}

TEST(ObstructionTest, EvaluateRuleCountsPerClass) {
  const std::vector<ObstructionSample> s = Synthetic();
  models::ObstructionRule rule;
  rule.max_power_gap_db = 10.0;  // flags about half of NLOS, all NDP
  const RuleResult r = EvaluateRule(s, rule);
  EXPECT_EQ(r.n[0], 200);
  EXPECT_EQ(r.flagged[0], 0);
  EXPECT_GT(r.flagged[1], 60);
  EXPECT_LT(r.flagged[1], 140);
  EXPECT_EQ(r.flagged[2], 200);
  EXPECT_EQ(r.accepted.n + r.rejected.n, 600);
  EXPECT_NEAR(r.rejected_by_class[2].mean, 1.5, 1e-9);
  EXPECT_NEAR(r.accepted_by_class[0].rms, 0.1, 1e-9);
  EXPECT_NEAR(r.accepted_by_class[0].p95_abs, 0.1, 1e-9);
  // Restricted to some logs.
  const RuleResult one = EvaluateRule(s, rule, {7});
  EXPECT_EQ(one.n[0] + one.n[1], 0);
  EXPECT_EQ(one.n[2], 67);
  // A missing diagnostic is not tested.
  std::vector<ObstructionSample> blind = s;
  for (auto& x : blind) x.diagnostics = {};
  EXPECT_EQ(EvaluateRule(blind, rule).rejected.n, 0);
}

TEST(ObstructionTest, ChooseRuleSeparatesTheClasses) {
  const std::vector<ObstructionSample> s = Synthetic();
  const models::ObstructionRule gap = ChooseRule(s, {}, RuleFamily::kPowerGap);
  ASSERT_TRUE(gap.max_power_gap_db.has_value());
  EXPECT_FALSE(gap.min_first_path_power_dbm.has_value());
  // Every threshold in [4, 9) separates; the middle of the tied set is chosen.
  EXPECT_GE(*gap.max_power_gap_db, 5.5);
  EXPECT_LE(*gap.max_power_gap_db, 7.5);
  const RuleResult r = EvaluateRule(s, gap);
  EXPECT_EQ(r.flagged[0], 0);
  EXPECT_EQ(r.obstructed_detection(), 1.0);

  const models::ObstructionRule fp = ChooseRule(s, {}, RuleFamily::kFirstPathPower);
  ASSERT_TRUE(fp.min_first_path_power_dbm.has_value());
  EXPECT_GT(*fp.min_first_path_power_dbm, -95.0);
  EXPECT_LE(*fp.min_first_path_power_dbm, -82.0);
  // Both tests separate: fewer tests win, and the power gap before FP.
  const models::ObstructionRule both = ChooseRule(s, {}, RuleFamily::kGapOrFirstPath);
  EXPECT_TRUE(both.max_power_gap_db.has_value());
  EXPECT_FALSE(both.min_first_path_power_dbm.has_value());
}

TEST(ObstructionTest, ChooseRuleRespectsTheFalseAlarmLimit) {
  std::vector<ObstructionSample> s = Synthetic();
  // 10 % of LOS with NLOS-like gaps: no rule may flag more than 5 % of LOS.
  for (int i = 0; i < 20; ++i) s[3 * i].diagnostics.rx_power_dbm = -82.0 + 12.5;
  ObstructionReportOptions options;
  const models::ObstructionRule rule = ChooseRule(s, {}, RuleFamily::kPowerGap, options);
  const RuleResult r = EvaluateRule(s, rule);
  EXPECT_LE(r.rate(ChannelClass::kLos), 0.05);
  EXPECT_GT(r.obstructed_detection(), 0.3);
}

TEST(ObstructionTest, DescribeRule) {
  models::ObstructionRule r;
  EXPECT_EQ(DescribeRule(r), "RX-FP > 6 dB");
  r.min_first_path_power_dbm = -88.5;
  r.max_cir_rise_time_ns = 8;
  EXPECT_EQ(DescribeRule(r), "RX-FP > 6 dB or FP < -88.5 dBm or rise > 8 ns");
  models::ObstructionRule none;
  none.max_power_gap_db.reset();
  EXPECT_EQ(DescribeRule(none), "none");
}

// ---- Real data (skipped without the shared assets).

class RealObstructionTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const std::string dir = AssetsDir() + "/uwb/kolakowski_cirs_2018";
    if (!std::ifstream(dir + "/labels.csv").good()) return;
    absl::StatusOr<ObstructionDataset> d = LoadKolakowskiDataset(dir);
    ASSERT_TRUE(d.ok()) << d.status();
    data_ = new ObstructionDataset(*std::move(d));
    report_ = new ObstructionReport(BuildObstructionReport(*data_));
  }
  static void TearDownTestSuite() {
    delete report_;
    delete data_;
    report_ = nullptr;
    data_ = nullptr;
  }
  void SetUp() override {
    if (data_ == nullptr) {
      GTEST_SKIP() << "missing " << AssetsDir()
                   << "/uwb/kolakowski_cirs_2018 (shared assets: set TETHER_ASSETS_DIR)";
    }
  }
  static ObstructionDataset* data_;
  static ObstructionReport* report_;
};
ObstructionDataset* RealObstructionTest::data_ = nullptr;
ObstructionReport* RealObstructionTest::report_ = nullptr;

TEST_F(RealObstructionTest, LoadsEveryLogWithDiagnostics) {
  EXPECT_EQ(data_->logs.size(), 17u);
  EXPECT_EQ(data_->logs.size() + data_->missing_logs.size(), 57u);
  EXPECT_GT(data_->samples.size(), 2000u);
  int with_cir = 0, with_gap = 0;
  for (const ObstructionSample& s : data_->samples) {
    with_cir += s.diagnostics.cir_rise_time_ns.has_value();
    with_gap += s.power_gap_db().has_value();
    EXPECT_GT(s.true_range_m, 1.0);
  }
  EXPECT_GT(with_cir, 0.99 * data_->samples.size());
  EXPECT_GT(with_gap, 0.99 * data_->samples.size());
}

TEST_F(RealObstructionTest, DetectionBetterThanChance) {
  for (const FamilyResult& f : report_->families) {
    SCOPED_TRACE(RuleFamilyName(f.family));
    const RuleResult& r = f.on_all;
    // The choice criterion, checked through models::CorrectRange.
    EXPECT_LE(r.rate(ChannelClass::kLos), report_->options.max_los_false_alarm + 1e-12);
    // Better than chance: obstructed ranges flagged more often than LOS ones,
    // also for a rule chosen without the log it is applied to.
    EXPECT_GT(r.obstructed_detection(), r.rate(ChannelClass::kLos) + 0.2);
    const double loo_obstructed =
        static_cast<double>(f.loo_flagged[1] + f.loo_flagged[2]) / (f.loo_n[1] + f.loo_n[2]);
    EXPECT_GT(loo_obstructed, f.loo_rate(ChannelClass::kLos) + 0.2);
  }
  // The documented figures (docs/uwb-obstruction.md): the power gap alone at
  // its chosen threshold flags most NDP NLOS ranges and few LOS ones, and the
  // ranges it accepts are more accurate than all ranges.
  const FamilyResult& gap = report_->family(RuleFamily::kPowerGap);
  EXPECT_GT(gap.on_all.rate(ChannelClass::kNdpNlos), 0.6);
  EXPECT_LT(gap.loo_rate(ChannelClass::kLos), 0.05);
  EXPECT_LT(gap.on_all.accepted.rms, report_->no_rule.accepted.rms);
  EXPECT_LT(gap.on_all.accepted.mean, gap.on_all.rejected.mean);
}

TEST_F(RealObstructionTest, MarkdownHasTheSections) {
  const std::string md = ObstructionMarkdown(*data_, *report_, {}, "tether evaluate-obstruction");
  for (const char* s : {"## Data", "## Per log", "## Threshold sweeps", "## Rules compared",
                        "## Leave one log out", "## Recommendation", "max_power_gap_db"}) {
    EXPECT_THAT(md, HasSubstr(s));
  }
}

}  // namespace
}  // namespace tether::uwb_analysis
