#pragma once
// Obstruction (non-line-of-sight) detection on real DW1000 data: the
// Kolakowski & Modelski 2018 CIR data set (a furnished flat, 57 anchor-tag
// geometries labelled LOS, NLOS or "NDP NLOS" = no direct path; the shared
// assets hold 17 of the logs). Loads the logs with their ground-truth ranges,
// computes the diagnostics of each range (power gap RX - FP, first-path
// power, CIR features), and evaluates models::ObstructionRule, the project's
// own rule (server/models/uwb.h), per class. docs/uwb-obstruction.md.
// Thread-compatible; no global state.

#include <array>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/models/uwb.h"
#include "server/uwb_analysis/cir_features.h"
#include "server/uwb_analysis/decaranging_log.h"
#include "server/uwb_analysis/stats.h"

namespace tether::uwb_analysis {

enum class ChannelClass { kLos = 0, kNlos = 1, kNdpNlos = 2 };
inline constexpr int kNumClasses = 3;
// "LOS", "NLOS", "NDP NLOS" (the data set's labels).
const char* ChannelClassName(ChannelClass c);

// One range of a log with its ground truth and the diagnostics of the frame
// it came with (the exchange's final message, as received by the anchor).
struct ObstructionSample {
  int file_id = 0;
  int line = 0;  // of the "Dist:" line
  ChannelClass label = ChannelClass::kLos;
  double true_range_m = 0.0;
  double range_m = 0.0;                    // "Dist" (DecaRanging's range)
  std::optional<double> range_raw_m;       // "DistRaw"
  models::RangeDiagnostics diagnostics;    // fp / rx power, CIR rise time, kurtosis
  std::optional<double> mean_excess_delay_ns;
  std::optional<double> rms_delay_spread_ns;
  std::optional<double> power_gap_db() const;  // rx - fp when both are known
  double error_m() const { return range_m - true_range_m; }
};

struct LogSummary {
  int file_id = 0;
  ChannelClass label = ChannelClass::kLos;
  int anchor_location = 0, tag_location = 0;
  double true_range_m = 0.0;
  int lines = 0, frames = 0, ranges = 0;
  int ranges_without_frame = 0;  // no RX OK frame before the range line
  int ranges_without_cir = 0;    // the frame's CIR was incomplete or unusable
  int problems = 0;                        // reader problems, all kinds
  int non_text_lines = 0;                  // of which: lines with stray bytes (ignored)
  std::vector<LogProblem> other_problems;  // the others (up to 20)
};

struct ObstructionDataset {
  std::vector<ObstructionSample> samples;
  std::vector<LogSummary> logs;      // the logs found, by file id
  std::vector<int> missing_logs;     // labelled in labels.csv, no N.log.gz
};

// `dir` holds labels.csv, pairs.csv, anchors.csv, tags.csv and N.log.gz.
// Errors: a CSV missing or malformed (with file and line), no log at all.
// Problems inside a log are counted in its LogSummary, never fatal.
absl::StatusOr<ObstructionDataset> LoadKolakowskiDataset(const std::string& dir,
                                                         const CirFeatureOptions& options = {});

// Per-range samples as CSV (one header line), for plotting.
std::string SamplesCsv(const ObstructionDataset& data);

// ---------------------------------------------------------------------------
// Evaluating a rule.

struct RuleResult {
  models::ObstructionRule rule;
  std::array<int, kNumClasses> n{};        // ranges per class
  std::array<int, kNumClasses> flagged{};  // flagged as obstructed
  ErrorStats accepted, rejected;           // error (measured - true), all classes
  std::array<ErrorStats, kNumClasses> accepted_by_class, rejected_by_class;
  double rate(ChannelClass c) const;       // flagged / n of the class (0 when empty)
  double obstructed_detection() const;     // NLOS and NDP NLOS pooled
};

// Flags each sample with models::CorrectRange (an anchor without offset):
// exactly the test the tracker applies. `files`, when not empty, restricts the
// samples to those logs.
RuleResult EvaluateRule(const std::vector<ObstructionSample>& samples,
                        const models::ObstructionRule& rule, const std::vector<int>& files = {});

// A short description: "RX-FP > 7.5 dB or FP < -87.5 dBm"; "none" for no test.
std::string DescribeRule(const models::ObstructionRule& rule);

// ---------------------------------------------------------------------------
// Choosing a rule, and the report.

struct ObstructionReportOptions {
  // A chosen rule flags at most this share of the LOS ranges it is chosen on;
  // within that it flags the most obstructed (NLOS + NDP NLOS) ranges.
  double max_los_false_alarm = 0.05;
  // Threshold grids (inclusive, step): power gap [dB], first-path power
  // [dBm], rise time [ns].
  double gap_min_db = 2.0, gap_max_db = 20.0, gap_step_db = 0.5;
  double fp_min_dbm = -110.0, fp_max_dbm = -78.0, fp_step_db = 0.5;
  double rise_min_ns = 1.0, rise_max_ns = 20.0, rise_step_ns = 0.5;
};

// Which tests a rule family may use.
enum class RuleFamily {
  kPowerGap,              // max_power_gap_db
  kFirstPathPower,        // min_first_path_power_dbm
  kRiseTime,              // max_cir_rise_time_ns
  kGapOrFirstPath,        // either or both of the first two
};

// The best rule of `family` on the samples of `files` (all when empty): at
// most options.max_los_false_alarm of their LOS ranges flagged, the most
// obstructed ranges flagged; ties go to fewer LOS ranges flagged, fewer tests,
// the power gap before the first-path power, then to the thresholds nearest
// the middle of the tied set (the largest margin on both sides). The search
// uses the same comparisons as models::CorrectRange on plain values.
// Deterministic. Policy and inflate factor are the defaults.
models::ObstructionRule ChooseRule(const std::vector<ObstructionSample>& samples,
                                   const std::vector<int>& files, RuleFamily family,
                                   const ObstructionReportOptions& options = {});

struct SweepRow {
  double threshold = 0.0;
  RuleResult result;
};

struct LeaveOneOutRow {
  int file_id = 0;
  ChannelClass label = ChannelClass::kLos;
  models::ObstructionRule rule;  // chosen on the other logs
  int n = 0, flagged = 0;
};

// A rule family chosen on all logs, and the honest check: for each log, the
// rule chosen on the other logs applied to it.
struct FamilyResult {
  RuleFamily family = RuleFamily::kPowerGap;
  RuleResult on_all;                         // chosen and evaluated on all logs
  std::vector<LeaveOneOutRow> leave_one_out;
  std::array<int, kNumClasses> loo_n{}, loo_flagged{};
  double loo_rate(ChannelClass c) const;
};
const char* RuleFamilyName(RuleFamily f);

struct ObstructionReport {
  ObstructionReportOptions options;
  std::vector<SweepRow> power_gap_sweep;   // max_power_gap_db alone, 1 dB steps
  std::vector<SweepRow> first_path_sweep;  // min_first_path_power_dbm alone, 2 dB steps
  std::vector<SweepRow> rise_time_sweep;   // max_cir_rise_time_ns alone, 1 ns steps
  RuleResult no_rule;                      // nothing flagged
  RuleResult project_default;              // ObstructionRule{} (RX - FP > 6 dB)
  // kPowerGap, kFirstPathPower, kRiseTime, kGapOrFirstPath, in that order.
  std::vector<FamilyResult> families;
  const FamilyResult& family(RuleFamily f) const;
};

ObstructionReport BuildObstructionReport(const ObstructionDataset& data,
                                         const ObstructionReportOptions& options = {});

}  // namespace tether::uwb_analysis
