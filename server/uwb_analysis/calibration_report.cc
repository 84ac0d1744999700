#include "server/uwb_analysis/calibration_report.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "server/uwb_analysis/stats.h"

namespace tether::uwb_analysis {
namespace {

bool SameHeight(double a, double b) { return std::abs(a - b) < 1e-6; }

bool Contains(const std::vector<double>& hs, double h) {
  return std::any_of(hs.begin(), hs.end(), [&](double x) { return SameHeight(x, h); });
}

HeightCheck Check(const std::vector<CucudasluvFile>& files, bool los, double height_cm,
                  const models::RangeOffsetModel& model) {
  HeightCheck c;
  c.height_cm = height_cm;
  c.rows = EvaluateBins(CucudasluvSamples(files, los, {height_cm}), model);
  double sq = 0.0;
  for (const BinRow& r : c.rows) {
    c.mean_abs_before_m += std::abs(r.bias_before_m);
    c.mean_abs_after_m += std::abs(r.bias_after_m);
    c.max_abs_after_m = std::max(c.max_abs_after_m, std::abs(r.bias_after_m));
    sq += r.bias_after_m * r.bias_after_m;
    c.mean_std_m += r.std_after_m;
    if (std::abs(r.bias_after_m) <= kTargetBiasM) ++c.within_target;
  }
  if (!c.rows.empty()) {
    c.mean_abs_before_m /= c.rows.size();
    c.mean_abs_after_m /= c.rows.size();
    c.mean_std_m /= c.rows.size();
    c.rms_bias_after_m = std::sqrt(sq / c.rows.size());
  }
  return c;
}

std::string Heights(const std::vector<double>& hs) {
  std::vector<std::string> s;
  for (double h : hs) s.push_back(HeightLabel(h));
  return absl::StrJoin(s, ", ");
}

std::string Cm(double m) { return absl::StrFormat("%+.1f", 100.0 * m); }
std::string CmU(double m) { return absl::StrFormat("%.1f", 100.0 * m); }

std::string ModelText(const models::RangeOffsetModel& m) {
  if (!m.polynomial.empty()) {
    std::vector<std::string> terms;
    for (size_t k = 0; k < m.polynomial.size(); ++k) {
      const std::string c = absl::StrFormat("%.6g", m.polynomial[k]);
      terms.push_back(k == 0 ? c : k == 1 ? absl::StrCat(c, " d") : absl::StrCat(c, " d^", k));
    }
    return absl::StrCat("offset(d) = ", absl::StrJoin(terms, " + "), " [m]");
  }
  std::vector<std::string> knots;
  for (const auto& [d, o] : m.table) knots.push_back(absl::StrFormat("(%.2f, %+.4f)", d, o));
  return absl::StrCat("table (measured m, offset m): ", absl::StrJoin(knots, ", "));
}

// `held_out`, when not empty, adds a column (one value per score).
void AppendScores(std::string* md, const OffsetFit& fit, const std::vector<double>& held_out = {}) {
  const bool extra = held_out.size() == fit.scores.size();
  absl::StrAppend(md, "| model | parameters | CV bias RMS [cm] | CV residual RMS [cm] |",
                  extra ? " held-out heights: mean abs bias [cm] (not used for the choice) |" : "",
                  "\n|---|---|---|---|", extra ? "---|" : "", "\n");
  for (size_t i = 0; i < fit.scores.size(); ++i) {
    const CandidateScore& s = fit.scores[i];
    const bool chosen = s.candidate.Name() == fit.chosen.Name();
    if (!s.valid) {
      absl::StrAppend(md, "| ", s.candidate.Name(), " | — | not valid: ", s.error, " | |",
                      extra ? " |" : "", "\n");
      continue;
    }
    absl::StrAppend(md, "| ", chosen ? "**" : "", s.candidate.Name(), chosen ? "**" : "", " | ",
                    s.parameters, " | ", CmU(s.cv_bias_rms_m), " | ", CmU(s.cv_residual_rms_m),
                    " |", extra ? absl::StrCat(" ", CmU(held_out[i]), " |") : "", "\n");
  }
}

void AppendBins(std::string* md, const std::vector<BinRow>& rows) {
  absl::StrAppend(md,
                  "| group | n | bias before [cm] | model offset [cm] | bias after [cm] | std after "
                  "[cm] |\n|---|---|---|---|---|---|\n");
  for (const BinRow& r : rows) {
    absl::StrAppend(md, "| ", r.group, " | ", r.n, " | ", Cm(r.bias_before_m), " | ", Cm(r.offset_m),
                    " | ", Cm(r.bias_after_m), " | ", CmU(r.std_after_m), " |\n");
  }
}

}  // namespace

absl::StatusOr<CalibrationRun> RunCalibration(const CalibrationInputs& in) {
  CalibrationRun run;
  if (in.cucudasluv.empty() && in.recordings.empty()) {
    return absl::InvalidArgumentError("no calibration data: give --cucudasluv DIR or --recording FILE");
  }
  for (const std::string& path : in.recordings) {
    absl::StatusOr<RecordingSamples> r = ReadRecordingSamples(path);
    if (!r.ok()) return r.status();
    run.recordings.push_back(*std::move(r));
  }
  if (in.base) {
    run.base = *in.base;
    run.base_source = "--config";
  } else if (!run.recordings.empty()) {
    run.base = run.recordings.front().config;
    run.base_source = absl::StrCat("the configuration of ", run.recordings.front().path);
  } else {
    run.base = config::DefaultConfig();
    run.base_source = "the built-in defaults";
  }

  // ---- cucudasluv: fit on the fit heights, check on the others.
  std::vector<CalibrationSample> cucudasluv_fit_samples;
  if (!in.cucudasluv.empty()) {
    CucudasluvCalibration c;
    std::set<double> los_heights;
    for (const CucudasluvFile& f : in.cucudasluv) {
      ++c.files;
      c.samples += f.samples.size();
      c.summary_lines += f.summary_lines;
      c.problems += f.problems.size();
      if (f.samples.empty()) ++c.header_only_files;
      if (f.los) los_heights.insert(f.height_cm);
    }
    c.heights_cm.assign(los_heights.begin(), los_heights.end());
    for (double h : in.fit_heights_cm) {
      if (!Contains(c.heights_cm, h)) {
        return absl::InvalidArgumentError(absl::StrCat("--fit-heights: no LOS data at height ",
                                                       HeightLabel(h), " cm (there are: ",
                                                       Heights(c.heights_cm), ")"));
      }
    }
    c.fit_heights_cm = in.fit_heights_cm;
    cucudasluv_fit_samples = CucudasluvSamples(in.cucudasluv, /*los=*/true, c.fit_heights_cm);
    absl::StatusOr<OffsetFit> fit = FitAndChoose(cucudasluv_fit_samples, in.fit);
    if (!fit.ok()) return fit.status();
    c.fit = *std::move(fit);
    for (double h : c.heights_cm) {
      if (!Contains(c.fit_heights_cm, h)) {
        c.held_out.push_back(Check(in.cucudasluv, true, h, c.fit.offset));
      }
    }
    for (const CandidateScore& score : c.fit.scores) {
      if (c.held_out.empty()) break;
      absl::StatusOr<models::RangeOffsetModel> m = FitOffset(cucudasluv_fit_samples, score.candidate);
      double sum = 0.0;
      int n = 0;
      for (double h : c.heights_cm) {
        if (Contains(c.fit_heights_cm, h) || !m.ok()) continue;
        for (const BinRow& r : Check(in.cucudasluv, true, h, *m).rows) {
          sum += std::abs(r.bias_after_m);
          ++n;
        }
      }
      c.candidate_held_out_mean_abs_m.push_back(n > 0 ? sum / n : NAN);
    }
    if (c.heights_cm.size() >= 2) {
      for (double h : c.heights_cm) {
        std::vector<double> others;
        for (double o : c.heights_cm) {
          if (!SameHeight(o, h)) others.push_back(o);
        }
        absl::StatusOr<OffsetFit> f =
            FitAndChoose(CucudasluvSamples(in.cucudasluv, true, others), in.fit);
        if (!f.ok()) return f.status();
        c.loho.push_back({h, f->chosen, Check(in.cucudasluv, true, h, f->offset)});
      }
    }
    std::set<double> nlos_heights;
    for (const CucudasluvFile& f : in.cucudasluv) {
      if (!f.los) nlos_heights.insert(f.height_cm);
    }
    for (double h : nlos_heights) c.nlos.push_back(Check(in.cucudasluv, false, h, c.fit.offset));
    // Cross-height spread of the LOS bias per distance.
    std::map<double, std::vector<double>> bias_by_d;
    for (double h : c.heights_cm) {
      for (const BinRow& r : EvaluateBins(CucudasluvSamples(in.cucudasluv, true, {h}), {})) {
        bias_by_d[r.bin_m].push_back(r.bias_before_m);
      }
    }
    for (const auto& [d, b] : bias_by_d) {
      if (b.size() >= 2) {
        c.cross_height_spread_m.emplace_back(
            d, *std::max_element(b.begin(), b.end()) - *std::min_element(b.begin(), b.end()));
      }
    }
    for (double h : c.heights_cm) {
      std::vector<std::pair<double, double>> fp_by_d;
      for (const CucudasluvFile& f : in.cucudasluv) {
        if (!f.los || !SameHeight(f.height_cm, h)) continue;
        std::vector<double> fp;
        for (const CucudasluvSample& smp : f.samples) {
          if (smp.rssi_fp_dbm) fp.push_back(*smp.rssi_fp_dbm);
        }
        if (!fp.empty()) fp_by_d.emplace_back(f.distance_m, Quantile(fp, 0.5));
      }
      c.los_first_path_dbm.emplace_back(h, std::move(fp_by_d));
    }
    run.cucudasluv = std::move(c);

    run.cucudasluv_anchors = in.cucudasluv_anchors;
    if (run.cucudasluv_anchors.empty()) {
      for (const models::UwbAnchor& a : run.base.uwb.anchors) run.cucudasluv_anchors.push_back(a.id);
    }
    for (const std::string& id : run.cucudasluv_anchors) {
      if (std::none_of(run.base.uwb.anchors.begin(), run.base.uwb.anchors.end(),
                       [&](const models::UwbAnchor& a) { return a.id == id; })) {
        return absl::InvalidArgumentError(absl::StrCat(
            "--cucudasluv-anchors: no anchor \"", id, "\" in ", run.base_source));
      }
    }
  }

  // ---- Per anchor.
  for (const models::UwbAnchor& anchor : run.base.uwb.anchors) {
    AnchorCalibration cal;
    cal.anchor_id = anchor.id;
    std::vector<CalibrationSample> samples;
    const bool from_cucudasluv =
        run.cucudasluv && std::find(run.cucudasluv_anchors.begin(), run.cucudasluv_anchors.end(),
                                    anchor.id) != run.cucudasluv_anchors.end();
    if (from_cucudasluv) {
      samples = cucudasluv_fit_samples;
      cal.sources.push_back(absl::StrCat("cucudasluv LOS, heights ",
                                         Heights(run.cucudasluv->fit_heights_cm), " cm"));
    }
    bool from_recording = false;
    for (const RecordingSamples& r : run.recordings) {
      const auto& ra = r.config.uwb.anchors;
      for (size_t i = 0; i < ra.size(); ++i) {
        if (ra[i].id != anchor.id || r.per_anchor[i].empty()) continue;
        samples.insert(samples.end(), r.per_anchor[i].begin(), r.per_anchor[i].end());
        cal.sources.push_back(r.path);
        from_recording = true;
      }
    }
    if (!samples.empty()) {
      if (from_cucudasluv && !from_recording) {
        cal.fit = run.cucudasluv->fit;  // the same data, the same fit
      } else {
        absl::StatusOr<OffsetFit> fit = FitAndChoose(samples, in.fit);
        if (!fit.ok()) {
          return absl::InvalidArgumentError(
              absl::StrCat("anchor \"", anchor.id, "\": ", fit.status().message()));
        }
        cal.fit = *std::move(fit);
      }
    }
    run.anchors.push_back(std::move(cal));
  }

  // The NLOS excess of the recordings' flagged ranges, each after the offset
  // its anchor has now (the new fit, else as configured).
  std::vector<std::vector<CalibrationSample>> flagged;
  std::vector<models::RangeOffsetModel> offsets;
  for (const RecordingSamples& r : run.recordings) {
    const auto& ra = r.config.uwb.anchors;
    for (size_t i = 0; i < ra.size(); ++i) {
      models::RangeOffsetModel offset = ra[i].offset;
      for (const AnchorCalibration& a : run.anchors) {
        if (a.anchor_id == ra[i].id && a.fit) offset = a.fit->offset;
      }
      flagged.push_back(r.obstructed_per_anchor[i]);
      offsets.push_back(std::move(offset));
    }
  }
  run.nlos = EstimateNlosExcess(flagged, offsets);
  models::UwbConfig written = run.base.uwb;
  run.nlos_written = run.nlos.n >= kMinNlosSamples;
  if (run.nlos_written) {
    written.obstruction.nlos_bias_m = std::max(0.0, run.nlos.mean_m);
    // Floored: a prior of zero width would pin the tracker's bias state.
    written.obstruction.nlos_bias_sigma_m = std::max(kMinNlosBiasSigmaM, run.nlos.episode_sd_m);
    // A flagged range's sigma is its anchor's sigma_m times inflate_factor:
    // the factor that gives the measured range-to-range noise.
    double sigma_sum = 0.0;
    int sigma_n = 0;
    for (const models::UwbAnchor& base_anchor : written.anchors) {
      double sigma = base_anchor.sigma_m;
      for (const AnchorCalibration& a : run.anchors) {
        if (a.anchor_id == base_anchor.id && a.fit) sigma = a.fit->sigma_m;
      }
      sigma_sum += sigma;
      ++sigma_n;
    }
    if (sigma_n > 0 && sigma_sum > 0.0 && run.nlos.noise_sd_m > 0.0) {
      run.nlos_inflate_factor = std::max(1.0, run.nlos.noise_sd_m / (sigma_sum / sigma_n));
      written.obstruction.inflate_factor = run.nlos_inflate_factor;
    }
  }

  std::vector<std::string> comment = {
      "UWB range calibration written by `tether calibrate uwb` (docs/uwb-calibration.md).",
      "offset(d) = measured - true as a function of the measured range d; sigma_m = the",
      "cross-validated residual RMS after the correction. Everything else in this section",
      absl::StrCat("is copied from ", run.base_source, ".")};
  for (const AnchorCalibration& a : run.anchors) {
    if (!a.fit) {
      comment.push_back(absl::StrCat("anchor ", a.anchor_id, ": no data, left as configured."));
      continue;
    }
    comment.push_back(absl::StrFormat(
        "anchor %s: %s from %d LOS ranges (%s), measured %.2f-%.2f m; outside that span %s.",
        a.anchor_id, a.fit->chosen.Name(), a.fit->n, absl::StrJoin(a.sources, "; "),
        a.fit->min_measured_m, a.fit->max_measured_m,
        a.fit->chosen.kind == OffsetCandidate::Kind::kPolynomial ? "the polynomial extrapolates"
                                                                 : "the table is clamped"));
  }
  if (run.nlos_written) {
    comment.push_back(absl::StrFormat(
        "obstruction.nlos_bias_m: the mean excess of %d flagged ranges of the recordings over "
        "their offset model (sd %.3f m); nlos_bias_sigma_m: its spread from episode to episode, "
        "the sd less the range-to-range noise (%.3f m); inflate_factor: that noise over the "
        "anchors' mean sigma_m (%.2f).",
        run.nlos.n, run.nlos.sd_m, run.nlos.noise_sd_m, run.nlos_inflate_factor));
  } else {
    comment.push_back(absl::StrFormat(
        "obstruction.nlos_bias_m: as configured (%d flagged ranges with truth, fewer than %d).",
        run.nlos.n, kMinNlosSamples));
  }
  run.yaml = CalibrationYaml(written, run.anchors, comment);
  return run;
}

std::string CalibrationMarkdown(const CalibrationRun& run, const std::string& command) {
  std::string md;
  absl::StrAppend(
      &md, "# UWB range calibration: offset and sigma per anchor\n\n", "Generated by `", command,
      "`; do not edit by hand, re-run the command (it is deterministic). Code: "
      "`server/uwb_analysis/calibration.h`; the model it fills is `models::RangeOffsetModel` "
      "(`server/models/uwb.h`: offset(d) = measured - true, d the measured range); the output is "
      "the `uwb:` section of the configuration ([configuration.md](configuration.md)). Decision: "
      "[0006](decisions/0006-uwb-obstruction-and-calibration.md).\n\n",
      "## Method\n\n",
      "- Line-of-sight ranges with ground truth only: the cucudasluv LOS files, and from "
      "recordings the ranges that the recorded configuration's obstruction rule does not flag.\n",
      "- Candidate models: polynomials of degree 0-3 in the measured range, and piecewise-linear "
      "tables with knots at the ends of the data and every 10, 5 or 2 m between (clamped "
      "outside; a knot with less than a quarter of the mean support is merged into its "
      "neighbours). Least squares on measured - true.\n",
      "- Choice by cross-validation on the fit data. Folds: with data from two or more sessions "
      "(anchor heights, recordings) one fold per session; from one session, six contiguous "
      "blocks of distance. Every group (one distance file, or a 1 m bin of a recording) is "
      "predicted by the fit without its fold; the score is the RMS over groups of the predicted "
      "group bias (CV bias RMS). The model with the fewest parameters within 0.2 cm of the best "
      "score is chosen. Why blocks and sessions, not one distance at a time: the bias wiggles "
      "by a few cm from one 2 m step to the next, and the wiggles differ between sessions; "
      "leaving out single distances rewards a 2 m table that interpolates between neighbours of "
      "the same session (it scored best that way here, 2.1 cm) and then does worse than a cubic "
      "on the other heights. A model has to predict a stretch of distances, or a session, it has "
      "not seen.\n",
      "- `sigma_m` = the RMS of the cross-validated residuals of the chosen model (noise plus "
      "the bias the model cannot predict), which is what a filter should assume at an unseen "
      "distance.\n",
      "- Check on data not used for the fit: the cucudasluv anchor heights left out (target: "
      "|bias| <= ",
      CmU(kTargetBiasM), " cm at every distance), and every height predicted from the other two "
      "(leave one height out).\n\n");

  if (run.cucudasluv) {
    const CucudasluvCalibration& c = *run.cucudasluv;
    absl::StrAppend(
        &md, "## cucudasluv static ranges\n\n",
        "`$TETHER_ASSETS_DIR/uwb/cucudasluv_static` (Apache-2.0): DWM1001 modules, single-sided "
        "two-way ranging, outdoors, 2-60 m in 2 m steps, LOS and NLOS, anchor at 50.0, 100.0 or "
        "137.5 cm, tag at 100 cm; truth = sqrt(d^2 + ((h - 100 cm) / 100)^2). ",
        c.files, " files, ", c.samples, " ranges (", c.header_only_files,
        " files hold only a header; ", c.summary_lines, " summary lines skipped; ", c.problems,
        " malformed rows). Fitted on LOS, height ", Heights(c.fit_heights_cm), " cm (",
        c.fit.n, " ranges, measured ", absl::StrFormat("%.2f-%.2f", c.fit.min_measured_m, c.fit.max_measured_m),
        " m).\n\n",
        "### Model choice\n\n");
    AppendScores(&md, c.fit, c.candidate_held_out_mean_abs_m);
    absl::StrAppend(&md, "\nChosen: **", c.fit.chosen.Name(), "**, ", ModelText(c.fit.offset),
                    "; sigma_m = ", CmU(c.fit.sigma_m), " cm.\n\n");

    // Held-out table by distance.
    std::map<double, std::vector<const BinRow*>> fit_by_d;
    for (const BinRow& r : c.fit.bins) fit_by_d[r.bin_m].push_back(&r);
    absl::StrAppend(&md, "### Bias before and after, per distance\n\n",
                    "Bias = mean(range - truth) per file [cm]; std = the file's standard "
                    "deviation after the correction [cm] (the paper's sigma: ",
                    CmU(kPaperSigmaM), " cm). Fit height ", Heights(c.fit_heights_cm),
                    " cm, held out: ");
    std::vector<double> held;
    for (const HeightCheck& h : c.held_out) held.push_back(h.height_cm);
    absl::StrAppend(&md, held.empty() ? std::string("none") : Heights(held) + " cm", ".\n\n");
    std::string header = "| d [m] | model offset [cm] | fit: before / after / std |";
    std::string rule = "|---|---|---|";
    for (const HeightCheck& h : c.held_out) {
      absl::StrAppend(&header, " ", HeightLabel(h.height_cm), " cm: before / after / std |");
      absl::StrAppend(&rule, "---|");
    }
    absl::StrAppend(&header, " spread of LOS bias over heights [cm] |");
    absl::StrAppend(&rule, "---|");
    absl::StrAppend(&md, header, "\n", rule, "\n");
    std::set<double> distances;
    for (const BinRow& r : c.fit.bins) distances.insert(r.bin_m);
    for (const HeightCheck& h : c.held_out) {
      for (const BinRow& r : h.rows) distances.insert(r.bin_m);
    }
    for (double d : distances) {
      std::string line = absl::StrFormat("| %g |", d);
      const auto fit_rows = fit_by_d.find(d);
      absl::StrAppend(&line, " ", Cm(c.fit.offset.Offset(d)), " |");
      if (fit_rows != fit_by_d.end()) {
        const BinRow& r = *fit_rows->second.front();
        absl::StrAppend(&line, " ", Cm(r.bias_before_m), " / ", Cm(r.bias_after_m), " / ",
                        CmU(r.std_after_m), " |");
      } else {
        absl::StrAppend(&line, " — |");
      }
      for (const HeightCheck& h : c.held_out) {
        const auto it = std::find_if(h.rows.begin(), h.rows.end(),
                                     [&](const BinRow& r) { return r.bin_m == d; });
        if (it == h.rows.end()) {
          absl::StrAppend(&line, " no data |");
          continue;
        }
        const bool miss = std::abs(it->bias_after_m) > kTargetBiasM;
        absl::StrAppend(&line, " ", Cm(it->bias_before_m), " / ", miss ? "**" : "",
                        Cm(it->bias_after_m), miss ? "**" : "", " / ", CmU(it->std_after_m), " |");
      }
      const auto spread = std::find_if(c.cross_height_spread_m.begin(), c.cross_height_spread_m.end(),
                                       [&](const auto& p) { return p.first == d; });
      absl::StrAppend(&line, " ",
                      spread == c.cross_height_spread_m.end() ? std::string("—") : CmU(spread->second),
                      " |");
      absl::StrAppend(&md, line, "\n");
    }
    absl::StrAppend(&md, "\nBold: |bias after| above the ", CmU(kTargetBiasM),
                    " cm target (on held-out heights; the fit column is in-sample).\n\n");

    // Summaries.
    absl::StrAppend(&md, "### Summary on held-out heights\n\n",
                    "| held-out height | fitted on | model | mean abs bias before [cm] | mean abs "
                    "bias after [cm] | RMS bias after [cm] | max abs bias after [cm] | distances "
                    "within 2 cm | mean std after [cm] |\n|---|---|---|---|---|---|---|---|---|\n");
    auto summary_row = [&](const HeightCheck& h, const std::string& fitted_on,
                           const std::string& model) {
      absl::StrAppend(&md, "| ", HeightLabel(h.height_cm), " cm | ", fitted_on, " | ", model, " | ",
                      CmU(h.mean_abs_before_m), " | ", CmU(h.mean_abs_after_m), " | ",
                      CmU(h.rms_bias_after_m), " | ", CmU(h.max_abs_after_m), " | ",
                      h.within_target, " / ", h.rows.size(), " | ", CmU(h.mean_std_m), " |\n");
    };
    for (const HeightCheck& h : c.held_out) {
      summary_row(h, Heights(c.fit_heights_cm) + " cm", c.fit.chosen.Name());
    }
    for (const LeaveOneHeightOut& l : c.loho) {
      std::vector<double> others;
      for (double h : c.heights_cm) {
        if (!SameHeight(h, l.held_out_cm)) others.push_back(h);
      }
      summary_row(l.check, absl::StrCat(Heights(others), " cm (leave one out)"), l.chosen.Name());
    }

    // Honest result.
    int within = 0, total = 0;
    std::vector<std::string> misses;
    for (const HeightCheck& h : c.held_out) {
      within += h.within_target;
      total += h.rows.size();
      for (const BinRow& r : h.rows) {
        if (std::abs(r.bias_after_m) > kTargetBiasM) {
          misses.push_back(absl::StrFormat("%g m at %s cm (%s)", r.bin_m, HeightLabel(h.height_cm),
                                           Cm(r.bias_after_m)));
        }
      }
    }
    double max_spread = 0.0, mean_spread = 0.0;
    for (const auto& [d, s] : c.cross_height_spread_m) {
      max_spread = std::max(max_spread, s);
      mean_spread += s;
    }
    if (!c.cross_height_spread_m.empty()) mean_spread /= c.cross_height_spread_m.size();
    // The LOS first-path power per height: its level at short range and its dip.
    std::vector<std::string> dips;
    for (const auto& [h, fp_by_d] : c.los_first_path_dbm) {
      if (fp_by_d.empty()) continue;
      std::vector<double> near;
      for (const auto& [d, v] : fp_by_d) {
        if (d <= 18.0) near.push_back(v);
      }
      const auto low = std::min_element(fp_by_d.begin(), fp_by_d.end(),
                                        [](const auto& a, const auto& b) { return a.second < b.second; });
      dips.push_back(absl::StrFormat("%s cm: %.1f dBm up to 18 m, %.1f dBm at %g m, %.1f dBm at %g m",
                                     HeightLabel(h), near.empty() ? NAN : Quantile(near, 0.5),
                                     low->second, low->first, fp_by_d.back().second,
                                     fp_by_d.back().first));
    }
    const std::string fp_dip = absl::StrCat(
        "the median LOS first-path power is flat to 18 m and then falls to a minimum at a "
        "different distance for each height, at some heights recovering after it, which fits "
        "ground-reflection (two-ray) interference better than free-space loss: ",
        absl::StrJoin(dips, "; "));
    absl::StrAppend(&md, "\n### Result\n\n");
    if (c.held_out.empty()) {
      int loho_within = 0, loho_total = 0;
      for (const LeaveOneHeightOut& l : c.loho) {
        loho_within += l.check.within_target;
        loho_total += l.check.rows.size();
      }
      absl::StrAppend(&md, "No height is held out (all LOS heights are fitted); the "
                      "leave-one-height-out rows above are the check: |bias| <= ",
                      CmU(kTargetBiasM), " cm at ", loho_within, " of ", loho_total,
                      " distances.\n\n");
    } else {
      std::vector<std::string> befores, afters;
      for (const HeightCheck& h : c.held_out) {
        befores.push_back(
            absl::StrCat(CmU(h.mean_abs_before_m), " cm (", HeightLabel(h.height_cm), " cm)"));
        afters.push_back(absl::StrCat(CmU(h.mean_abs_after_m), " cm"));
      }
      absl::StrAppend(
          &md, "The target |bias| <= ", CmU(kTargetBiasM), " cm is met at ", within, " of ", total,
          " held-out distances",
          misses.empty() ? "." : absl::StrCat("; missed at ", absl::StrJoin(misses, ", "), "."),
          " Before the correction: mean |bias| ", absl::StrJoin(befores, ", "), ", after: ",
          absl::StrJoin(afters, ", "), ".\n\n");
    }
    absl::StrAppend(
        &md,
        "Why not everywhere: the LOS bias at one distance is not the same at the three anchor "
        "heights (spread max - min over heights: mean ",
        CmU(mean_spread), " cm, up to ", CmU(max_spread),
        " cm). The heights are separate recording sessions, and the geometry of the ground "
        "reflection changes with the anchor height, which is the likely cause (",
        fp_dip,
        "); part of the bias therefore depends on more than the measured range, and no "
        "`RangeOffsetModel`, which sees only the measured range, can remove it. What a "
        "calibration can do is take out the range-dependent trend (about ",
        Cm(c.fit.offset.Offset(2.0)), " cm at 2 m to ", Cm(c.fit.offset.Offset(60.0)),
        " cm at 60 m here); the remainder behaves like a slowly varying error of a few cm, which "
        "`sigma_m` (cross-validated) covers.\n\n");
    double worst_mean = 0.0, worst_max = 0.0;
    for (const HeightCheck& h : c.held_out) {
      worst_mean = std::max(worst_mean, h.mean_abs_after_m);
      worst_max = std::max(worst_max, h.max_abs_after_m);
    }
    for (const LeaveOneHeightOut& l : c.loho) {
      worst_mean = std::max(worst_mean, l.check.mean_abs_after_m);
      worst_max = std::max(worst_max, l.check.max_abs_after_m);
    }
    absl::StrAppend(
        &md, "Documented bound (`calibration_test` checks it for the default fit on 100.0 cm "
        "and for the leave-one-height-out fits): on every held-out height, mean |bias| after <= ",
        CmU(kDocumentedMeanAbsBiasM), " cm and the worst distance <= ",
        CmU(kDocumentedMaxAbsBiasM), " cm, at least four times less than before; in this run at "
        "most ", CmU(worst_mean), " cm and ", CmU(worst_max), " cm.",
        c.fit_heights_cm.size() >= 2
            ? std::string("")
            : std::string(" For a robot, calibrate on more than one session (here "
                          "`--fit-heights 50.0,100.0,137.5`): the model is then chosen by "
                          "leave-one-session-out, and the leave-one-height-out rows are the "
                          "estimate for a session it has not seen."),
        "\n\n");

    // Sigma.
    absl::StrAppend(
        &md, "### Sigma\n\n",
        "Within one file (one static distance) the ranges scatter with a standard deviation of ");
    std::vector<std::string> stds;
    for (const HeightCheck& h : c.held_out) stds.push_back(absl::StrCat(CmU(h.mean_std_m), " cm"));
    double fit_std = 0.0, fit_std_max = 0.0;
    for (const BinRow& r : c.fit.bins) {
      fit_std += r.std_after_m;
      fit_std_max = std::max(fit_std_max, r.std_after_m);
    }
    if (!c.fit.bins.empty()) fit_std /= c.fit.bins.size();
    absl::StrAppend(
        &md, CmU(fit_std), " cm on average at the fit height", c.fit_heights_cm.size() > 1 ? "s" : "",
        " (at most ", CmU(fit_std_max),
        " cm; per distance in the table above)",
        stds.empty() ? std::string("") : absl::StrCat(" and ", absl::StrJoin(stds, ", "), " at the held-out heights"),
        ", below the paper's ", CmU(kPaperSigmaM),
        " cm. The written `sigma_m` = ", CmU(c.fit.sigma_m),
        " cm also holds the bias left after the correction (the cross-validated residual RMS); "
        "on a held-out height the residual RMS is ");
    std::vector<std::string> rms;
    for (const HeightCheck& h : c.held_out) {
      double sq = 0.0;
      int n = 0;
      for (const BinRow& r : h.rows) {
        sq += r.rms_after_m * r.rms_after_m * r.n;
        n += r.n;
      }
      rms.push_back(absl::StrCat(CmU(n > 0 ? std::sqrt(sq / n) : 0.0), " cm (",
                                 HeightLabel(h.height_cm), " cm)"));
    }
    absl::StrAppend(&md, rms.empty() ? std::string("not measured (no height is held out)")
                                     : absl::StrJoin(rms, ", "),
                    ".\n\n");

    // NLOS.
    if (!c.nlos.empty()) {
      absl::StrAppend(&md, "### NLOS files (not used for the fit), after the LOS correction\n\n",
                      "| height | distances | mean bias after [cm] | mean abs bias after [cm] | max "
                      "abs bias after [cm] | mean std [cm] |\n|---|---|---|---|---|---|\n");
      for (const HeightCheck& h : c.nlos) {
        double mean = 0.0;
        for (const BinRow& r : h.rows) mean += r.bias_after_m;
        if (!h.rows.empty()) mean /= h.rows.size();
        absl::StrAppend(&md, "| ", HeightLabel(h.height_cm), " cm | ", h.rows.size(), " | ", Cm(mean),
                        " | ", CmU(h.mean_abs_after_m), " | ", CmU(h.max_abs_after_m), " | ",
                        CmU(h.mean_std_m), " |\n");
      }
      double lo = INFINITY, hi = -INFINITY;
      for (const HeightCheck& h : c.nlos) {
        double mean = 0.0;
        for (const BinRow& r : h.rows) mean += r.bias_after_m;
        if (h.rows.empty()) continue;
        mean /= h.rows.size();
        lo = std::min(lo, mean);
        hi = std::max(hi, mean);
      }
      absl::StrAppend(&md, "\nThe obstacle adds ", Cm(lo), " to ", Cm(hi),
                      " cm on average that the LOS calibration does not remove, and the power gap "
                      "barely shows it "
                      "([uwb-obstruction.md](uwb-obstruction.md#cross-check-outdoor-dwm1001-ranges-cucudasluv)).\n\n");
    }
  }

  // Recordings.
  if (run.recordings.empty()) {
    absl::StrAppend(&md, "## Recordings\n\n",
                    "None given. `--recording FILE` adds tetherd recordings that carry ground "
                    "truth (the simulator's): the operator's true position, interpolated to each "
                    "UWB cycle, gives the true range to every anchor; ranges the recorded "
                    "obstruction rule flags are left out of the offset fit and give "
                    "`obstruction.nlos_bias_m`, their mean excess over it, and "
                    "`obstruction.nlos_bias_sigma_m`, its spread from one obstruction episode to "
                    "the next (the spread less the range-to-range noise), and "
                    "`obstruction.inflate_factor`, that noise over the anchors' mean sigma_m. "
                    "`calibration_test` recovers the simulator's built-in offsets this way to "
                    "1 cm, its flagged noise (0.15 m) to 0.3 cm and its factor of 3 as 3.05.\n\n");
  } else {
    absl::StrAppend(&md, "## Recordings\n\n",
                    "| recording | source | UWB cycles | ranges | used (LOS, with truth) | flagged "
                    "obstructed | no truth near | bad |\n|---|---|---|---|---|---|---|---|\n");
    for (const RecordingSamples& r : run.recordings) {
      absl::StrAppend(&md, "| `", r.path, "` | ", r.source, " | ", r.uwb_cycles, " | ", r.ranges,
                      " | ", r.used, " | ", r.obstructed, " | ", r.no_truth, " | ", r.bad, " |\n");
    }
    absl::StrAppend(&md, "\n");
    if (run.nlos_written) {
      absl::StrAppend(&md, absl::StrFormat(
                               "The %d flagged ranges are %+.1f cm longer than their offset "
                               "model explains (sd %.1f cm): written as `obstruction.nlos_bias_m` "
                               "([decisions/0015](decisions/0015-obstructed-ranges-less-their-"
                               "mean-bias.md)). Of the spread, %.1f cm is noise from one range "
                               "to the next (successive differences) and %.1f cm stays for an "
                               "episode: written as `obstruction.nlos_bias_sigma_m`, the prior "
                               "of the tracker's range bias state ([decisions/0016](decisions/"
                               "0016-range-bias-states.md)). The noise is %.2f times the "
                               "anchors' mean sigma_m: written as `obstruction.inflate_factor` "
                               "([decisions/0017](decisions/0017-hidden-standing-and-"
                               "obstruction-noise.md)).\n\n",
                               run.nlos.n, 100.0 * run.nlos.mean_m, 100.0 * run.nlos.sd_m,
                               100.0 * run.nlos.noise_sd_m, 100.0 * run.nlos.episode_sd_m,
                               run.nlos_inflate_factor));
    } else {
      absl::StrAppend(&md, absl::StrFormat("%d flagged ranges with truth, fewer than the %d that "
                                           "`obstruction.nlos_bias_m` is measured from: left as "
                                           "configured.\n\n",
                                           run.nlos.n, kMinNlosSamples));
    }
  }

  // Per anchor.
  absl::StrAppend(&md, "## Per anchor\n\n", "Base configuration: ", run.base_source, ".\n\n");
  for (const AnchorCalibration& a : run.anchors) {
    absl::StrAppend(&md, "### ", a.anchor_id, "\n\n");
    if (!a.fit) {
      absl::StrAppend(&md, "No data; left as configured.\n\n");
      continue;
    }
    absl::StrAppend(&md, "Data: ", absl::StrJoin(a.sources, "; "), " (", a.fit->n,
                    " ranges). Model: **", a.fit->chosen.Name(), "**, ", ModelText(a.fit->offset),
                    "; sigma_m = ", CmU(a.fit->sigma_m), " cm.\n\n");
    const bool same_as_cucudasluv =
        run.cucudasluv && a.sources.size() == 1 && a.fit->n == run.cucudasluv->fit.n;
    if (same_as_cucudasluv) {
      absl::StrAppend(&md, "(The cucudasluv fit above.)\n\n");
      continue;
    }
    AppendScores(&md, *a.fit);
    absl::StrAppend(&md, "\n");
    AppendBins(&md, a.fit->bins);
    absl::StrAppend(&md, "\n");
  }

  absl::StrAppend(&md, "## The configuration written\n\n```yaml\n", run.yaml, "```\n");
  return md;
}

}  // namespace tether::uwb_analysis
