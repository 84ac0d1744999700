#include "server/uwb_analysis/obstruction.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"

namespace tether::uwb_analysis {
namespace {

// A CSV file as rows of fields, header first; errors name the file.
absl::StatusOr<std::vector<std::vector<std::string>>> ReadCsv(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat(path, ": cannot open the file"));
  std::stringstream ss;
  ss << in.rdbuf();
  std::vector<std::vector<std::string>> rows;
  for (absl::string_view line : absl::StrSplit(ss.str(), '\n')) {
    std::vector<std::string> fields = SplitCsvLine(line);
    if (fields.size() == 1 && fields[0].empty()) {
      rows.emplace_back();  // keeps line numbers; skipped by callers
      continue;
    }
    rows.push_back(std::move(fields));
  }
  return rows;
}

absl::Status CsvError(const std::string& path, size_t row, const std::string& message) {
  return absl::InvalidArgumentError(absl::StrCat(path, ":", row + 1, ": ", message));
}

// location -> (x, y) from anchors.csv / tags.csv.
absl::StatusOr<std::map<int, std::pair<double, double>>> ReadLocations(const std::string& path) {
  absl::StatusOr<std::vector<std::vector<std::string>>> rows = ReadCsv(path);
  if (!rows.ok()) return rows.status();
  std::map<int, std::pair<double, double>> out;
  for (size_t i = 1; i < rows->size(); ++i) {
    const std::vector<std::string>& r = (*rows)[i];
    if (r.empty()) continue;
    int id = 0;
    double x = 0.0, y = 0.0;
    if (r.size() < 3 || !absl::SimpleAtoi(r[0], &id) || !absl::SimpleAtod(r[1], &x) ||
        !absl::SimpleAtod(r[2], &y) || !std::isfinite(x) || !std::isfinite(y)) {
      return CsvError(path, i, "expected \"location,x,y\" with numbers");
    }
    out[id] = {x, y};
  }
  return out;
}

bool FileExists(const std::string& path) { return std::ifstream(path, std::ios::binary).good(); }

}  // namespace

const char* ChannelClassName(ChannelClass c) {
  switch (c) {
    case ChannelClass::kLos:
      return "LOS";
    case ChannelClass::kNlos:
      return "NLOS";
    case ChannelClass::kNdpNlos:
      return "NDP NLOS";
  }
  return "?";
}

std::optional<double> ObstructionSample::power_gap_db() const {
  if (!diagnostics.rx_power_dbm || !diagnostics.first_path_power_dbm) return std::nullopt;
  return *diagnostics.rx_power_dbm - *diagnostics.first_path_power_dbm;
}

absl::StatusOr<ObstructionDataset> LoadKolakowskiDataset(const std::string& dir,
                                                         const CirFeatureOptions& options) {
  const std::string labels_path = dir + "/labels.csv";
  const std::string pairs_path = dir + "/pairs.csv";
  absl::StatusOr<std::vector<std::vector<std::string>>> labels = ReadCsv(labels_path);
  if (!labels.ok()) return labels.status();
  absl::StatusOr<std::vector<std::vector<std::string>>> pairs = ReadCsv(pairs_path);
  if (!pairs.ok()) return pairs.status();
  absl::StatusOr<std::map<int, std::pair<double, double>>> anchors =
      ReadLocations(dir + "/anchors.csv");
  if (!anchors.ok()) return anchors.status();
  absl::StatusOr<std::map<int, std::pair<double, double>>> tags = ReadLocations(dir + "/tags.csv");
  if (!tags.ok()) return tags.status();

  std::map<int, std::pair<int, int>> pair_of;  // file -> (anchor, tag)
  for (size_t i = 1; i < pairs->size(); ++i) {
    const std::vector<std::string>& r = (*pairs)[i];
    if (r.empty()) continue;
    int file = 0, a = 0, t = 0;
    if (r.size() < 3 || !absl::SimpleAtoi(r[0], &file) || !absl::SimpleAtoi(r[1], &a) ||
        !absl::SimpleAtoi(r[2], &t)) {
      return CsvError(pairs_path, i, "expected \"file_number,anchor_location,tag_location\"");
    }
    pair_of[file] = {a, t};
  }

  ObstructionDataset data;
  for (size_t i = 1; i < labels->size(); ++i) {
    const std::vector<std::string>& r = (*labels)[i];
    if (r.empty()) continue;
    int file = 0;
    if (r.size() < 2 || !absl::SimpleAtoi(r[0], &file)) {
      return CsvError(labels_path, i, "expected \"file_id,label\"");
    }
    ChannelClass label;
    if (r[1] == "LOS") {
      label = ChannelClass::kLos;
    } else if (r[1] == "NLOS") {
      label = ChannelClass::kNlos;
    } else if (r[1] == "NDP NLOS") {
      label = ChannelClass::kNdpNlos;
    } else {
      return CsvError(labels_path, i,
                      absl::StrCat("unknown label \"", r[1], "\" (LOS, NLOS, NDP NLOS)"));
    }
    const std::string log_path = absl::StrCat(dir, "/", file, ".log.gz");
    if (!FileExists(log_path)) {
      data.missing_logs.push_back(file);
      continue;
    }
    const auto p = pair_of.find(file);
    if (p == pair_of.end()) {
      return CsvError(labels_path, i, absl::StrCat("log ", file, " has no row in pairs.csv"));
    }
    const auto a = anchors->find(p->second.first);
    const auto t = tags->find(p->second.second);
    if (a == anchors->end() || t == tags->end()) {
      return absl::InvalidArgumentError(absl::StrCat(
          pairs_path, ": log ", file, ": anchor location ", p->second.first, " or tag location ",
          p->second.second, " is not in anchors.csv / tags.csv"));
    }
    absl::StatusOr<DecaRangingLog> log = ReadDecaRangingLog(log_path);
    if (!log.ok()) return log.status();

    LogSummary s;
    s.file_id = file;
    s.label = label;
    s.anchor_location = p->second.first;
    s.tag_location = p->second.second;
    s.true_range_m = std::hypot(a->second.first - t->second.first,
                                a->second.second - t->second.second);
    s.lines = log->lines;
    s.frames = static_cast<int>(log->frames.size());
    s.ranges = static_cast<int>(log->ranges.size());
    s.problems = static_cast<int>(log->problems.size());
    for (const LogProblem& problem : log->problems) {
      if (absl::StrContains(problem.message, "non-text byte")) {
        ++s.non_text_lines;
      } else if (s.other_problems.size() < 20) {
        s.other_problems.push_back(problem);
      }
    }
    for (const RangeLine& range : log->ranges) {
      ObstructionSample sample;
      sample.file_id = file;
      sample.line = range.line;
      sample.label = label;
      sample.true_range_m = s.true_range_m;
      sample.range_m = range.dist_m;
      sample.range_raw_m = range.dist_raw_m;
      if (range.frame < 0) {
        ++s.ranges_without_frame;
      } else {
        const CirFrame& frame = log->frames[range.frame];
        sample.diagnostics.rx_power_dbm = frame.rsl_dbm;
        sample.diagnostics.first_path_power_dbm = frame.fsl_dbm;
        absl::StatusOr<CirFeatures> features =
            frame.cir_complete
                ? ComputeCirFeatures(frame.cir, frame.first_path_index, options)
                : absl::StatusOr<CirFeatures>(absl::InvalidArgumentError("incomplete CIR"));
        if (features.ok()) {
          sample.diagnostics.cir_rise_time_ns = features->rise_time_ns;
          sample.diagnostics.cir_kurtosis = features->kurtosis;
          sample.mean_excess_delay_ns = features->mean_excess_delay_ns;
          sample.rms_delay_spread_ns = features->rms_delay_spread_ns;
        } else {
          ++s.ranges_without_cir;
        }
      }
      data.samples.push_back(std::move(sample));
    }
    data.logs.push_back(std::move(s));
  }
  if (data.logs.empty()) {
    return absl::NotFoundError(absl::StrCat(dir, ": no N.log.gz of labels.csv is there"));
  }
  return data;
}

std::string SamplesCsv(const ObstructionDataset& data) {
  std::string out =
      "file,line,label,true_range_m,range_m,range_raw_m,error_m,rx_power_dbm,"
      "first_path_power_dbm,power_gap_db,rise_time_ns,kurtosis,mean_excess_delay_ns,"
      "rms_delay_spread_ns\n";
  auto opt = [](const std::optional<double>& v) {
    return v ? absl::StrFormat("%.6g", *v) : std::string();
  };
  for (const ObstructionSample& s : data.samples) {
    absl::StrAppend(&out, s.file_id, ",", s.line, ",", ChannelClassName(s.label), ",",
                    absl::StrFormat("%.4f,%.6f,", s.true_range_m, s.range_m), opt(s.range_raw_m),
                    ",", absl::StrFormat("%.6f", s.error_m()), ",",
                    opt(s.diagnostics.rx_power_dbm), ",", opt(s.diagnostics.first_path_power_dbm),
                    ",", opt(s.power_gap_db()), ",", opt(s.diagnostics.cir_rise_time_ns), ",",
                    opt(s.diagnostics.cir_kurtosis), ",", opt(s.mean_excess_delay_ns), ",",
                    opt(s.rms_delay_spread_ns), "\n");
  }
  return out;
}

}  // namespace tether::uwb_analysis

namespace tether::uwb_analysis {

// ---------------------------------------------------------------------------
// Rules.

namespace {

bool InFiles(const std::vector<int>& files, int file) {
  return files.empty() || std::find(files.begin(), files.end(), file) != files.end();
}

// The same test as models::CorrectRange (IsObstructed in server/models/uwb.cc),
// on plain values, for the threshold searches. EvaluateRule uses CorrectRange
// itself, and the tests check the chosen rules through it.
struct FastSample {
  int label = 0;
  std::optional<double> gap, fp, rise;
};

bool FastFlag(const FastSample& s, const std::optional<double>& max_gap,
              const std::optional<double>& min_fp, const std::optional<double>& max_rise) {
  if (max_gap && s.gap && *s.gap > *max_gap) return true;
  if (min_fp && s.fp && *s.fp < *min_fp) return true;
  if (max_rise && s.rise && *s.rise > *max_rise) return true;
  return false;
}

std::vector<double> Grid(double lo, double hi, double step) {
  std::vector<double> g;
  if (!(step > 0.0)) return g;
  const int n = static_cast<int>(std::floor((hi - lo) / step + 1e-9));
  for (int i = 0; i <= n; ++i) g.push_back(lo + i * step);
  return g;
}

}  // namespace

double RuleResult::rate(ChannelClass c) const {
  const int i = static_cast<int>(c);
  return n[i] > 0 ? static_cast<double>(flagged[i]) / n[i] : 0.0;
}

double RuleResult::obstructed_detection() const {
  const int total = n[1] + n[2];
  return total > 0 ? static_cast<double>(flagged[1] + flagged[2]) / total : 0.0;
}

RuleResult EvaluateRule(const std::vector<ObstructionSample>& samples,
                        const models::ObstructionRule& rule, const std::vector<int>& files) {
  RuleResult r;
  r.rule = rule;
  models::UwbAnchor anchor;  // no offset: only the obstruction test matters here
  anchor.id = "evaluation";
  std::vector<double> acc, rej;
  std::array<std::vector<double>, kNumClasses> acc_c, rej_c;
  for (const ObstructionSample& s : samples) {
    if (!InFiles(files, s.file_id)) continue;
    const int c = static_cast<int>(s.label);
    ++r.n[c];
    models::UwbRange range;
    range.range_m = s.range_m;
    range.diagnostics = s.diagnostics;
    const absl::StatusOr<models::CorrectedRange> corrected = models::CorrectRange(anchor, rule, range);
    // A range CorrectRange refuses (negative, not finite) counts as rejected.
    const bool flagged = !corrected.ok() || corrected->obstructed;
    if (flagged) {
      ++r.flagged[c];
      rej.push_back(s.error_m());
      rej_c[c].push_back(s.error_m());
    } else {
      acc.push_back(s.error_m());
      acc_c[c].push_back(s.error_m());
    }
  }
  r.accepted = ComputeErrorStats(acc);
  r.rejected = ComputeErrorStats(rej);
  for (int c = 0; c < kNumClasses; ++c) {
    r.accepted_by_class[c] = ComputeErrorStats(acc_c[c]);
    r.rejected_by_class[c] = ComputeErrorStats(rej_c[c]);
  }
  return r;
}

std::string DescribeRule(const models::ObstructionRule& rule) {
  std::vector<std::string> parts;
  if (rule.max_power_gap_db) parts.push_back(absl::StrFormat("RX-FP > %g dB", *rule.max_power_gap_db));
  if (rule.min_first_path_power_dbm) {
    parts.push_back(absl::StrFormat("FP < %g dBm", *rule.min_first_path_power_dbm));
  }
  if (rule.max_cir_rise_time_ns) {
    parts.push_back(absl::StrFormat("rise > %g ns", *rule.max_cir_rise_time_ns));
  }
  if (parts.empty()) return "none";
  std::string out = parts[0];
  for (size_t i = 1; i < parts.size(); ++i) absl::StrAppend(&out, " or ", parts[i]);
  return out;
}

models::ObstructionRule ChooseRule(const std::vector<ObstructionSample>& samples,
                                   const std::vector<int>& files, RuleFamily family,
                                   const ObstructionReportOptions& options) {
  std::vector<FastSample> fs;
  int n_los = 0, n_obs = 0;
  for (const ObstructionSample& s : samples) {
    if (!InFiles(files, s.file_id)) continue;
    FastSample f;
    f.label = static_cast<int>(s.label);
    f.gap = s.power_gap_db();
    f.fp = s.diagnostics.first_path_power_dbm;
    f.rise = s.diagnostics.cir_rise_time_ns;
    (f.label == 0 ? n_los : n_obs)++;
    fs.push_back(f);
  }
  // Candidate thresholds per test; index -1 = test off.
  const std::vector<double> gaps = Grid(options.gap_min_db, options.gap_max_db, options.gap_step_db);
  const std::vector<double> fps = Grid(options.fp_min_dbm, options.fp_max_dbm, options.fp_step_db);
  const std::vector<double> rises =
      Grid(options.rise_min_ns, options.rise_max_ns, options.rise_step_ns);
  const bool use_gap = family == RuleFamily::kPowerGap || family == RuleFamily::kGapOrFirstPath;
  const bool use_fp =
      family == RuleFamily::kFirstPathPower || family == RuleFamily::kGapOrFirstPath;
  const bool use_rise = family == RuleFamily::kRiseTime;

  struct Candidate {
    int gi = -1, fi = -1, ri = -1;
    int los = 0, obs = 0;
    int tests() const { return (gi >= 0) + (fi >= 0) + (ri >= 0); }
    // Pattern rank for ties between patterns with as many tests: the power
    // gap (the DW1000 manual's test) first.
    int pattern() const { return (gi >= 0 ? 0 : 4) + (fi >= 0 ? 0 : 2) + (ri >= 0 ? 0 : 1); }
  };
  std::vector<Candidate> feasible;
  const int g_hi = use_gap ? static_cast<int>(gaps.size()) : 0;
  const int f_hi = use_fp ? static_cast<int>(fps.size()) : 0;
  const int r_hi = use_rise ? static_cast<int>(rises.size()) : 0;
  for (int gi = -1; gi < g_hi; ++gi) {
    for (int fi = -1; fi < f_hi; ++fi) {
      for (int ri = -1; ri < r_hi; ++ri) {
        Candidate c{gi, fi, ri};
        const std::optional<double> g = gi >= 0 ? std::optional<double>(gaps[gi]) : std::nullopt;
        const std::optional<double> f = fi >= 0 ? std::optional<double>(fps[fi]) : std::nullopt;
        const std::optional<double> r = ri >= 0 ? std::optional<double>(rises[ri]) : std::nullopt;
        for (const FastSample& s : fs) {
          if (FastFlag(s, g, f, r)) (s.label == 0 ? c.los : c.obs)++;
        }
        const double fa = n_los > 0 ? static_cast<double>(c.los) / n_los : 0.0;
        if (fa <= options.max_los_false_alarm + 1e-12) feasible.push_back(c);
      }
    }
  }
  // Best: most obstructed flagged, then fewest LOS flagged, then fewest tests,
  // then the preferred pattern.
  auto better = [](const Candidate& a, const Candidate& b) {
    if (a.obs != b.obs) return a.obs > b.obs;
    if (a.los != b.los) return a.los < b.los;
    if (a.tests() != b.tests()) return a.tests() < b.tests();
    return a.pattern() < b.pattern();
  };
  Candidate best = feasible.front();  // the all-off rule is always feasible
  for (const Candidate& c : feasible) {
    if (better(c, best)) best = c;
  }
  // The tied set (same counts and pattern); take the member nearest to its centroid.
  std::vector<Candidate> tied;
  for (const Candidate& c : feasible) {
    if (!better(c, best) && !better(best, c)) tied.push_back(c);
  }
  double cg = 0, cf = 0, cr = 0;
  for (const Candidate& c : tied) {
    cg += c.gi;
    cf += c.fi;
    cr += c.ri;
  }
  cg /= tied.size();
  cf /= tied.size();
  cr /= tied.size();
  Candidate pick = tied.front();
  double best_d = INFINITY;
  for (const Candidate& c : tied) {
    const double d = (c.gi - cg) * (c.gi - cg) + (c.fi - cf) * (c.fi - cf) + (c.ri - cr) * (c.ri - cr);
    if (d < best_d - 1e-12) {
      best_d = d;
      pick = c;
    }
  }
  models::ObstructionRule rule;
  rule.max_power_gap_db = pick.gi >= 0 ? std::optional<double>(gaps[pick.gi]) : std::nullopt;
  rule.min_first_path_power_dbm =
      pick.fi >= 0 ? std::optional<double>(fps[pick.fi]) : std::nullopt;
  rule.max_cir_rise_time_ns = pick.ri >= 0 ? std::optional<double>(rises[pick.ri]) : std::nullopt;
  return rule;
}

const char* RuleFamilyName(RuleFamily f) {
  switch (f) {
    case RuleFamily::kPowerGap:
      return "power gap";
    case RuleFamily::kFirstPathPower:
      return "first-path power";
    case RuleFamily::kRiseTime:
      return "CIR rise time";
    case RuleFamily::kGapOrFirstPath:
      return "power gap or first-path power";
  }
  return "?";
}

double FamilyResult::loo_rate(ChannelClass c) const {
  const int i = static_cast<int>(c);
  return loo_n[i] > 0 ? static_cast<double>(loo_flagged[i]) / loo_n[i] : 0.0;
}

const FamilyResult& ObstructionReport::family(RuleFamily f) const {
  for (const FamilyResult& r : families) {
    if (r.family == f) return r;
  }
  return families.front();
}

ObstructionReport BuildObstructionReport(const ObstructionDataset& data,
                                         const ObstructionReportOptions& options) {
  ObstructionReport rep;
  rep.options = options;
  const std::vector<ObstructionSample>& s = data.samples;
  auto only = [](std::optional<double> gap, std::optional<double> fp, std::optional<double> rise) {
    models::ObstructionRule r;
    r.max_power_gap_db = gap;
    r.min_first_path_power_dbm = fp;
    r.max_cir_rise_time_ns = rise;
    return r;
  };
  for (double g = 3.0; g <= 15.0 + 1e-9; g += 1.0) {
    rep.power_gap_sweep.push_back({g, EvaluateRule(s, only(g, std::nullopt, std::nullopt))});
  }
  for (double f = -80.0; f >= -106.0 - 1e-9; f -= 2.0) {
    rep.first_path_sweep.push_back({f, EvaluateRule(s, only(std::nullopt, f, std::nullopt))});
  }
  for (double r = 2.0; r <= 16.0 + 1e-9; r += 1.0) {
    rep.rise_time_sweep.push_back({r, EvaluateRule(s, only(std::nullopt, std::nullopt, r))});
  }
  rep.no_rule = EvaluateRule(s, only(std::nullopt, std::nullopt, std::nullopt));
  rep.project_default = EvaluateRule(s, models::ObstructionRule{});

  for (RuleFamily family : {RuleFamily::kPowerGap, RuleFamily::kFirstPathPower,
                            RuleFamily::kRiseTime, RuleFamily::kGapOrFirstPath}) {
    FamilyResult fr;
    fr.family = family;
    fr.on_all = EvaluateRule(s, ChooseRule(s, {}, family, options));
    for (const LogSummary& held : data.logs) {
      std::vector<int> others;
      for (const LogSummary& l : data.logs) {
        if (l.file_id != held.file_id) others.push_back(l.file_id);
      }
      LeaveOneOutRow row;
      row.file_id = held.file_id;
      row.label = held.label;
      row.rule = ChooseRule(s, others, family, options);
      const RuleResult r = EvaluateRule(s, row.rule, {held.file_id});
      const int c = static_cast<int>(held.label);
      row.n = r.n[c];
      row.flagged = r.flagged[c];
      fr.loo_n[c] += row.n;
      fr.loo_flagged[c] += row.flagged;
      fr.leave_one_out.push_back(row);
    }
    rep.families.push_back(std::move(fr));
  }
  return rep;
}

}  // namespace tether::uwb_analysis
