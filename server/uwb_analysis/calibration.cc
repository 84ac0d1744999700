#include "server/uwb_analysis/calibration.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <optional>
#include <set>

#include "Eigen/Dense"
#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "server/recording/recording.h"
#include "server/uwb_analysis/stats.h"

namespace tether::uwb_analysis {
namespace {

absl::Time FromTimestamp(const google::protobuf::Timestamp& t) {
  return absl::FromUnixSeconds(t.seconds()) + absl::Nanoseconds(t.nanos());
}

// Cubic Hermite between (p0, v0) at 0 and (p1, v1) at dt, evaluated at s*dt.
Eigen::Vector2d Hermite(const Eigen::Vector2d& p0, const Eigen::Vector2d& v0,
                        const Eigen::Vector2d& p1, const Eigen::Vector2d& v1, double dt,
                        double s) {
  const double s2 = s * s, s3 = s2 * s;
  const double h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s;
  const double h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
  return h00 * p0 + h10 * dt * v0 + h01 * p1 + h11 * dt * v1;
}

struct TruthSample {
  absl::Time t;
  Eigen::Vector2d p, v;
};

// Knots for a table: the ends of the data and the multiples of `spacing`
// between them that are at least half a spacing from either end.
std::vector<double> TableKnots(double lo, double hi, double spacing) {
  std::vector<double> knots = {lo};
  if (hi - lo < 1e-9) return knots;
  for (double k = (std::floor(lo / spacing) + 1) * spacing; k < hi - 0.5 * spacing; k += spacing) {
    if (k > lo + 0.5 * spacing) knots.push_back(k);
  }
  knots.push_back(hi);
  return knots;
}

// Hat-function weights of x on `knots` (clamped at the ends).
void HatWeights(const std::vector<double>& knots, double x, int* j, double* w_lo, double* w_hi) {
  if (knots.size() == 1 || x <= knots.front()) {
    *j = 0;
    *w_lo = 1.0;
    *w_hi = 0.0;
    return;
  }
  if (x >= knots.back()) {
    *j = static_cast<int>(knots.size()) - 2;
    *w_lo = 0.0;
    *w_hi = 1.0;
    return;
  }
  const int hi = static_cast<int>(std::upper_bound(knots.begin(), knots.end(), x) - knots.begin());
  *j = hi - 1;
  const double w = (x - knots[*j]) / (knots[hi] - knots[*j]);
  *w_lo = 1.0 - w;
  *w_hi = w;
}

absl::StatusOr<Eigen::VectorXd> LeastSquares(const Eigen::MatrixXd& a, const Eigen::VectorXd& b) {
  Eigen::ColPivHouseholderQR<Eigen::MatrixXd> qr(a);
  qr.setThreshold(1e-10);
  if (qr.rank() < a.cols()) {
    return absl::InvalidArgumentError(
        absl::StrCat("rank ", qr.rank(), " < ", a.cols(), " parameters: too few distinct distances"));
  }
  return Eigen::VectorXd(qr.solve(b));
}

std::string FormatNumber(double v, int digits) {
  std::string s = absl::StrFormat("%.*g", digits, v);
  if (s == "-0") s = "0";
  return s;
}

std::string QuoteYaml(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out.push_back('\\');
    out.push_back(c);
  }
  out.push_back('"');
  return out;
}

}  // namespace

// ---------------------------------------------------------------------------
// Sources.

std::vector<CalibrationSample> CucudasluvSamples(const std::vector<CucudasluvFile>& files, bool los,
                                                 const std::vector<double>& heights_cm) {
  std::vector<CalibrationSample> out;
  for (const CucudasluvFile& f : files) {
    if (f.los != los) continue;
    if (!heights_cm.empty() &&
        std::none_of(heights_cm.begin(), heights_cm.end(),
                     [&](double h) { return std::abs(h - f.height_cm) < 1e-6; })) {
      continue;
    }
    const std::string group =
        absl::StrFormat("d = %g m, h = %s cm", f.distance_m, HeightLabel(f.height_cm));
    const std::string session = absl::StrCat("cucudasluv height ", HeightLabel(f.height_cm), " cm");
    for (const CucudasluvSample& s : f.samples) {
      out.push_back({s.measured_m, f.true_range_m, group, f.distance_m, session});
    }
  }
  return out;
}

absl::StatusOr<RecordingSamples> ReadRecordingSamples(const std::string& path,
                                                      const RecordingOptions& options) {
  absl::StatusOr<std::vector<v1::LogRecord>> records = recording::ReadAll(path);
  if (!records.ok()) return records.status();
  if (records->empty() || !records->front().has_header()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": not a recording (the first record is not a header)"));
  }
  RecordingSamples out;
  out.path = path;
  const v1::RecordingHeader& header = records->front().header();
  out.source = header.source();
  if (header.config_yaml().empty()) {
    out.config = config::DefaultConfig();
  } else {
    absl::StatusOr<config::TetherConfig> c =
        config::ParseConfig(header.config_yaml(), absl::StrCat(path, " (header config)"));
    if (!c.ok()) return c.status();
    out.config = *std::move(c);
  }
  const std::vector<models::UwbAnchor>& anchors = out.config.uwb.anchors;
  out.per_anchor.resize(anchors.size());
  out.obstructed_per_anchor.resize(anchors.size());

  std::vector<TruthSample> truth;
  for (const v1::LogRecord& r : *records) {
    if (!r.has_ground_truth()) continue;
    for (const auto& person : r.ground_truth().people()) {
      if (!person.is_operator()) continue;
      truth.push_back({FromTimestamp(r.time()),
                       {person.position_m().x(), person.position_m().y()},
                       {person.velocity_mps().x(), person.velocity_mps().y()}});
      break;
    }
  }
  std::stable_sort(truth.begin(), truth.end(),
                   [](const TruthSample& a, const TruthSample& b) { return a.t < b.t; });

  for (const v1::LogRecord& r : *records) {
    if (!r.has_uwb()) continue;
    ++out.uwb_cycles;
    const absl::Time t = FromTimestamp(r.time());
    const auto hi = std::lower_bound(truth.begin(), truth.end(), t,
                                     [](const TruthSample& s, absl::Time x) { return s.t < x; });
    std::optional<Eigen::Vector2d> p;
    if (hi != truth.end() && hi->t == t) {
      p = hi->p;
    } else if (hi != truth.end() && hi != truth.begin()) {
      const TruthSample& a = *(hi - 1);
      const TruthSample& b = *hi;
      if (t - a.t <= options.max_truth_gap && b.t - t <= options.max_truth_gap) {
        const double dt = absl::ToDoubleSeconds(b.t - a.t);
        p = Hermite(a.p, a.v, b.p, b.v, dt, absl::ToDoubleSeconds(t - a.t) / dt);
      }
    }
    const auto& ranges = r.uwb().ranges();
    out.ranges += ranges.size();
    if (!p) {
      out.no_truth += ranges.size();
      continue;
    }
    for (int i = 0; i < ranges.size(); ++i) {
      if (i >= static_cast<int>(anchors.size())) {
        ++out.bad;
        continue;
      }
      const v1::UwbRangeRecord& rr = ranges[i];
      models::UwbRange range;
      range.range_m = rr.range_m();
      if (rr.has_first_path_power_dbm()) range.diagnostics.first_path_power_dbm = rr.first_path_power_dbm();
      if (rr.has_rx_power_dbm()) range.diagnostics.rx_power_dbm = rr.rx_power_dbm();
      if (rr.has_cir_rise_time_ns()) range.diagnostics.cir_rise_time_ns = rr.cir_rise_time_ns();
      if (rr.has_cir_kurtosis()) range.diagnostics.cir_kurtosis = rr.cir_kurtosis();
      models::UwbAnchor plain = anchors[i];
      plain.offset = {};
      const absl::StatusOr<models::CorrectedRange> c =
          models::CorrectRange(plain, out.config.uwb.obstruction, range);
      if (!c.ok()) {
        ++out.bad;
        continue;
      }
      const double true_m = (*p - anchors[i].p_RA).norm();
      const double bin = std::floor(true_m / options.bin_m) * options.bin_m;
      CalibrationSample sample{rr.range_m(), true_m,
                               absl::StrFormat("%s: %g-%g m", anchors[i].id, bin, bin + options.bin_m),
                               bin + 0.5 * options.bin_m, path};
      if (c->obstructed) {
        ++out.obstructed;
        out.obstructed_per_anchor[i].push_back(std::move(sample));
        continue;
      }
      out.per_anchor[i].push_back(std::move(sample));
      ++out.used;
    }
  }
  return out;
}

// ---------------------------------------------------------------------------
// Fitting.

std::string OffsetCandidate::Name() const {
  if (kind == Kind::kPolynomial) return absl::StrCat("polynomial degree ", degree);
  return absl::StrFormat("table every %g m", knot_spacing_m);
}

std::vector<OffsetCandidate> DefaultCandidates() {
  std::vector<OffsetCandidate> c;
  for (int d = 0; d <= 3; ++d) c.push_back({OffsetCandidate::Kind::kPolynomial, d, 0.0});
  for (double k : {10.0, 5.0, 2.0}) c.push_back({OffsetCandidate::Kind::kTable, 0, k});
  return c;
}

int ModelParameters(const models::RangeOffsetModel& model) {
  return !model.polynomial.empty() ? static_cast<int>(model.polynomial.size())
                                   : static_cast<int>(model.table.size());
}

absl::StatusOr<models::RangeOffsetModel> FitOffset(const std::vector<CalibrationSample>& samples,
                                                   const OffsetCandidate& candidate) {
  if (samples.empty()) return absl::InvalidArgumentError("no samples to fit");
  double lo = INFINITY, hi = -INFINITY;
  for (const CalibrationSample& s : samples) {
    if (!std::isfinite(s.measured_m) || !std::isfinite(s.true_m)) {
      return absl::InvalidArgumentError("a sample is not finite");
    }
    lo = std::min(lo, s.measured_m);
    hi = std::max(hi, s.measured_m);
  }
  const int n = static_cast<int>(samples.size());
  Eigen::VectorXd b(n);
  for (int i = 0; i < n; ++i) b[i] = samples[i].measured_m - samples[i].true_m;
  models::RangeOffsetModel model;

  if (candidate.kind == OffsetCandidate::Kind::kPolynomial) {
    if (candidate.degree < 0 || candidate.degree > 8) {
      return absl::InvalidArgumentError("polynomial degree must be in [0, 8]");
    }
    const int k = candidate.degree + 1;
    // Scaled abscissa for conditioning: x = d / scale.
    const double scale = std::max(std::abs(lo), std::abs(hi)) > 0.0
                             ? std::max(std::abs(lo), std::abs(hi))
                             : 1.0;
    Eigen::MatrixXd a(n, k);
    for (int i = 0; i < n; ++i) {
      const double x = samples[i].measured_m / scale;
      double p = 1.0;
      for (int j = 0; j < k; ++j, p *= x) a(i, j) = p;
    }
    absl::StatusOr<Eigen::VectorXd> c = LeastSquares(a, b);
    if (!c.ok()) return c.status();
    for (int j = 0; j < k; ++j) model.polynomial.push_back((*c)[j] / std::pow(scale, j));
    return model;
  }

  if (!(candidate.knot_spacing_m > 0.0)) {
    return absl::InvalidArgumentError("table knot spacing must be > 0");
  }
  std::vector<double> knots = TableKnots(lo, hi, candidate.knot_spacing_m);
  // Drop interior knots with less than a quarter of the mean support (a knot
  // between clusters of data would be extrapolated from far away), the
  // weakest first, until every knot has support.
  for (int pass = 0; pass < 1000; ++pass) {
    std::vector<double> weight(knots.size(), 0.0);
    for (const CalibrationSample& s : samples) {
      int j = 0;
      double wl = 0, wh = 0;
      HatWeights(knots, s.measured_m, &j, &wl, &wh);
      weight[j] += wl;
      if (j + 1 < static_cast<int>(knots.size())) weight[j + 1] += wh;
    }
    const double min_weight = 0.25 * static_cast<double>(samples.size()) / knots.size();
    int drop = -1;
    for (size_t j = 1; j + 1 < knots.size(); ++j) {
      if (weight[j] < min_weight && (drop < 0 || weight[j] < weight[drop])) {
        drop = static_cast<int>(j);
      }
    }
    if (drop < 0) break;
    knots.erase(knots.begin() + drop);
  }
  const int k = static_cast<int>(knots.size());
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(n, k);
  for (int i = 0; i < n; ++i) {
    int j = 0;
    double wl = 0, wh = 0;
    HatWeights(knots, samples[i].measured_m, &j, &wl, &wh);
    a(i, j) += wl;
    if (j + 1 < k) a(i, j + 1) += wh;
  }
  absl::StatusOr<Eigen::VectorXd> c = LeastSquares(a, b);
  if (!c.ok()) return c.status();
  for (int j = 0; j < k; ++j) model.table.emplace_back(knots[j], (*c)[j]);
  return model;
}

CandidateScore CrossValidate(const std::vector<CalibrationSample>& samples,
                             const OffsetCandidate& candidate, const CvOptions& cv) {
  CandidateScore score;
  score.candidate = candidate;
  absl::StatusOr<models::RangeOffsetModel> all = FitOffset(samples, candidate);
  if (!all.ok()) {
    score.error = std::string(all.status().message());
    return score;
  }
  score.parameters = ModelParameters(*all);
  std::set<std::string> sessions;
  double bin_lo = INFINITY, bin_hi = -INFINITY;
  for (const CalibrationSample& s : samples) {
    sessions.insert(s.session);
    bin_lo = std::min(bin_lo, s.bin_m);
    bin_hi = std::max(bin_hi, s.bin_m);
  }
  const bool by_session = cv.by_session && sessions.size() >= 2;
  const bool by_block = !by_session && cv.blocks >= 2 && bin_hi > bin_lo;
  auto fold_of = [&](const CalibrationSample& s) {
    if (by_session) return s.session;
    if (by_block) {
      const int b = std::min(cv.blocks - 1, static_cast<int>(std::floor(
                                                (s.bin_m - bin_lo) / (bin_hi - bin_lo) * cv.blocks)));
      return absl::StrCat("block ", b);
    }
    return s.group;
  };
  std::set<std::string> folds;
  for (const CalibrationSample& s : samples) folds.insert(fold_of(s));
  if (folds.size() < 2) {
    score.error = "cross-validation needs at least two folds";
    return score;
  }
  double bias_sq = 0.0, res_sq = 0.0;
  int n = 0, groups = 0;
  for (const std::string& fold : folds) {
    std::vector<CalibrationSample> train, test;
    for (const CalibrationSample& s : samples) (fold_of(s) == fold ? test : train).push_back(s);
    absl::StatusOr<models::RangeOffsetModel> m = FitOffset(train, candidate);
    if (!m.ok()) {
      score.error = absl::StrCat("without fold ", fold, ": ", m.status().message());
      return score;
    }
    std::map<std::string, std::pair<double, int>> bias;  // group -> (sum, n)
    for (const CalibrationSample& s : test) {
      const double r = s.measured_m - m->Offset(s.measured_m) - s.true_m;
      bias[s.group].first += r;
      ++bias[s.group].second;
      res_sq += r * r;
      ++n;
    }
    for (const auto& [g, b] : bias) {
      const double mean = b.first / b.second;
      bias_sq += mean * mean;
      ++groups;
    }
  }
  score.valid = true;
  score.cv_bias_rms_m = std::sqrt(bias_sq / groups);
  score.cv_residual_rms_m = std::sqrt(res_sq / n);
  return score;
}

std::vector<BinRow> EvaluateBins(const std::vector<CalibrationSample>& samples,
                                 const models::RangeOffsetModel& model) {
  std::map<std::string, std::vector<const CalibrationSample*>> by_group;
  for (const CalibrationSample& s : samples) by_group[s.group].push_back(&s);
  std::vector<BinRow> rows;
  for (const auto& [group, members] : by_group) {
    BinRow row;
    row.group = group;
    row.bin_m = members.front()->bin_m;
    row.n = static_cast<int>(members.size());
    std::vector<double> before, after;
    double measured = 0.0;
    for (const CalibrationSample* s : members) {
      before.push_back(s->measured_m - s->true_m);
      after.push_back(s->measured_m - model.Offset(s->measured_m) - s->true_m);
      measured += s->measured_m;
    }
    row.offset_m = model.Offset(measured / members.size());
    row.bias_before_m = Mean(before);
    row.bias_after_m = Mean(after);
    row.std_after_m = SampleStd(after);
    row.rms_after_m = ComputeErrorStats(after).rms;
    rows.push_back(row);
  }
  std::stable_sort(rows.begin(), rows.end(),
                   [](const BinRow& a, const BinRow& b) { return a.bin_m < b.bin_m; });
  return rows;
}

absl::StatusOr<OffsetFit> FitAndChoose(const std::vector<CalibrationSample>& samples,
                                       const FitOptions& options) {
  if (samples.empty()) return absl::InvalidArgumentError("no samples to fit");
  OffsetFit fit;
  fit.n = static_cast<int>(samples.size());
  fit.min_measured_m = INFINITY;
  fit.max_measured_m = -INFINITY;
  for (const CalibrationSample& s : samples) {
    fit.min_measured_m = std::min(fit.min_measured_m, s.measured_m);
    fit.max_measured_m = std::max(fit.max_measured_m, s.measured_m);
  }
  double best = INFINITY;
  for (const OffsetCandidate& c : options.candidates) {
    fit.scores.push_back(CrossValidate(samples, c, options.cv));
    if (fit.scores.back().valid) best = std::min(best, fit.scores.back().cv_bias_rms_m);
  }
  if (!std::isfinite(best)) {
    std::vector<std::string> why;
    for (const CandidateScore& s : fit.scores) why.push_back(s.candidate.Name() + ": " + s.error);
    return absl::InvalidArgumentError(
        absl::StrCat("no offset model could be fitted (", absl::StrJoin(why, "; "), ")"));
  }
  // The simplest within the tolerance; polynomials before tables at equal size.
  const CandidateScore* pick = nullptr;
  for (const CandidateScore& s : fit.scores) {
    if (!s.valid || s.cv_bias_rms_m > best + options.tie_tolerance_m) continue;
    const auto key = [](const CandidateScore& x) {
      return std::make_pair(x.parameters,
                            x.candidate.kind == OffsetCandidate::Kind::kPolynomial ? 0 : 1);
    };
    if (pick == nullptr || key(s) < key(*pick)) pick = &s;
  }
  fit.chosen = pick->candidate;
  fit.sigma_m = pick->cv_residual_rms_m;
  absl::StatusOr<models::RangeOffsetModel> model = FitOffset(samples, fit.chosen);
  if (!model.ok()) return model.status();
  fit.offset = *std::move(model);
  fit.bins = EvaluateBins(samples, fit.offset);
  return fit;
}

// ---------------------------------------------------------------------------
// Output.

NlosExcess EstimateNlosExcess(const std::vector<std::vector<CalibrationSample>>& flagged_per_anchor,
                              const std::vector<models::RangeOffsetModel>& offsets) {
  NlosExcess out;
  double sum = 0.0, sum2 = 0.0;
  for (size_t i = 0; i < flagged_per_anchor.size() && i < offsets.size(); ++i) {
    for (const CalibrationSample& s : flagged_per_anchor[i]) {
      const double e = s.measured_m - offsets[i].Offset(s.measured_m) - s.true_m;
      if (!std::isfinite(e)) continue;
      sum += e;
      sum2 += e * e;
      ++out.n;
    }
  }
  if (out.n == 0) return out;
  out.mean_m = sum / out.n;
  out.sd_m = std::sqrt(std::max(0.0, sum2 / out.n - out.mean_m * out.mean_m));
  // Successive differences within each anchor's flagged ranges.
  std::vector<double> diffs;
  for (size_t i = 0; i < flagged_per_anchor.size() && i < offsets.size(); ++i) {
    std::optional<double> previous;
    for (const CalibrationSample& s : flagged_per_anchor[i]) {
      const double e = s.measured_m - offsets[i].Offset(s.measured_m) - s.true_m;
      if (!std::isfinite(e)) continue;
      if (previous) diffs.push_back(std::abs(e - *previous));
      previous = e;
    }
  }
  if (!diffs.empty()) {
    std::nth_element(diffs.begin(), diffs.begin() + diffs.size() / 2, diffs.end());
    // |d| of a zero-mean normal difference: its median is 0.6745 sigma_d, and
    // sigma_d = sqrt(2) sigma_noise.
    out.noise_sd_m = diffs[diffs.size() / 2] * 1.482602218505602 / std::sqrt(2.0);
  }
  out.episode_sd_m =
      std::sqrt(std::max(0.0, out.sd_m * out.sd_m - out.noise_sd_m * out.noise_sd_m));
  return out;
}

std::string CalibrationYaml(const models::UwbConfig& base,
                            const std::vector<AnchorCalibration>& anchors,
                            const std::vector<std::string>& comment) {
  std::string y;
  for (const std::string& line : comment) absl::StrAppend(&y, line.empty() ? "#" : "# " + line, "\n");
  absl::StrAppend(&y, "uwb:\n");
  absl::StrAppend(&y, "  baseline_sigma_m: ", FormatNumber(base.baseline_sigma_m, 9), "\n");
  absl::StrAppend(&y, "  infeasibility_tolerance_sigma: ",
                  FormatNumber(base.infeasibility_tolerance_sigma, 9), "\n");
  absl::StrAppend(&y, "  anchors:\n");
  for (const models::UwbAnchor& a : base.anchors) {
    const AnchorCalibration* cal = nullptr;
    for (const AnchorCalibration& c : anchors) {
      if (c.anchor_id == a.id && c.fit) cal = &c;
    }
    const double sigma = cal ? std::max(cal->fit->sigma_m, 1e-4) : a.sigma_m;
    const models::RangeOffsetModel& offset = cal ? cal->fit->offset : a.offset;
    absl::StrAppend(&y, "    - id: ", QuoteYaml(a.id), "\n");
    absl::StrAppend(&y, "      x_m: ", FormatNumber(a.p_RA.x(), 9), "\n");
    absl::StrAppend(&y, "      y_m: ", FormatNumber(a.p_RA.y(), 9), "\n");
    absl::StrAppend(&y, "      sigma_m: ", FormatNumber(sigma, 4), cal ? "" : "  # not calibrated",
                    "\n");
    if (!offset.polynomial.empty()) {
      std::vector<std::string> c;
      for (double v : offset.polynomial) c.push_back(FormatNumber(v, 9));
      absl::StrAppend(&y, "      offset:\n        polynomial: [", absl::StrJoin(c, ", "), "]\n");
    } else if (!offset.table.empty()) {
      absl::StrAppend(&y, "      offset:\n        table:\n");
      for (const auto& [d, off] : offset.table) {
        absl::StrAppend(&y, "          - [", FormatNumber(d, 9), ", ", FormatNumber(off, 9), "]\n");
      }
    }
  }
  const models::ObstructionRule& r = base.obstruction;
  auto opt = [](const std::optional<double>& v) { return v ? FormatNumber(*v, 9) : std::string("~"); };
  absl::StrAppend(&y, "  obstruction:\n");
  absl::StrAppend(&y, "    max_power_gap_db: ", opt(r.max_power_gap_db), "\n");
  absl::StrAppend(&y, "    min_first_path_power_dbm: ", opt(r.min_first_path_power_dbm), "\n");
  absl::StrAppend(&y, "    max_cir_rise_time_ns: ", opt(r.max_cir_rise_time_ns), "\n");
  absl::StrAppend(&y, "    policy: ", r.policy == models::ObstructionPolicy::kDrop ? "drop" : "inflate",
                  "\n");
  absl::StrAppend(&y, "    inflate_factor: ", FormatNumber(r.inflate_factor, 9), "\n");
  absl::StrAppend(&y, "    nlos_bias_m: ", FormatNumber(r.nlos_bias_m, 9), "\n");
  absl::StrAppend(&y, "    nlos_bias_sigma_m: ", FormatNumber(r.nlos_bias_sigma_m, 9), "\n");
  return y;
}

}  // namespace tether::uwb_analysis
