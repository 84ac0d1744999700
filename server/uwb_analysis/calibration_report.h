#pragma once
// `tether calibrate uwb` as a library: gathers the LOS calibration data
// (cucudasluv static logs and/or tetherd recordings), fits every anchor, checks
// the fit on anchor heights that were not used for it, and renders the YAML
// and the Markdown report (docs/uwb-calibration.md).

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "server/config/config.h"
#include "server/uwb_analysis/calibration.h"
#include "server/uwb_analysis/cucudasluv.h"

namespace tether::uwb_analysis {

// The target of the calibration: |bias| at most this after correction, at
// every distance of a held-out height.
inline constexpr double kTargetBiasM = 0.02;
// The paper's range sigma (outdoor, free line of sight).
inline constexpr double kPaperSigmaM = 0.05;
// What the cucudasluv calibration achieves on held-out anchor heights
// (docs/uwb-calibration.md; checked by calibration_test): the mean |bias| over
// a held-out height's distances at most kDocumentedMeanAbsBiasM, its worst
// distance at most kDocumentedMaxAbsBiasM.
inline constexpr double kDocumentedMeanAbsBiasM = 0.04;
inline constexpr double kDocumentedMaxAbsBiasM = 0.11;

struct CalibrationInputs {
  std::vector<CucudasluvFile> cucudasluv;        // empty: none
  std::vector<double> fit_heights_cm = {100.0};  // cucudasluv LOS heights to fit on
  std::vector<std::string> cucudasluv_anchors;   // anchors it calibrates; empty: all
  std::vector<std::string> recordings;           // recording files
  std::optional<config::TetherConfig> base;      // else the first recording's, else defaults
  FitOptions fit;
};

// One held-out anchor height: per distance, before and after the correction.
struct HeightCheck {
  double height_cm = 0.0;
  std::vector<BinRow> rows;
  double mean_abs_before_m = 0.0, mean_abs_after_m = 0.0, max_abs_after_m = 0.0;
  double rms_bias_after_m = 0.0;  // RMS over distances of the bias after
  double mean_std_m = 0.0;        // mean over distances of the std after
  int within_target = 0;          // distances with |bias after| <= kTargetBiasM
};

struct LeaveOneHeightOut {
  double held_out_cm = 0.0;
  OffsetCandidate chosen;  // fitted on the other heights
  HeightCheck check;
};

struct CucudasluvCalibration {
  std::vector<double> heights_cm;      // LOS heights present
  std::vector<double> fit_heights_cm;
  OffsetFit fit;                       // LOS, fit heights
  // Per candidate (fit.scores order): fitted on the fit heights, the mean
  // |bias| over the held-out heights' distances. Reported beside the CV score;
  // not used for the choice (that would tune on the check).
  std::vector<double> candidate_held_out_mean_abs_m;
  std::vector<HeightCheck> held_out;   // LOS, the other heights
  std::vector<LeaveOneHeightOut> loho; // each LOS height predicted from the others
  std::vector<HeightCheck> nlos;       // NLOS (never fitted), every height, with `fit`
  int files = 0, samples = 0, header_only_files = 0, summary_lines = 0, problems = 0;
  // Per distance, max - min over the LOS heights of the bias before correction.
  std::vector<std::pair<double, double>> cross_height_spread_m;
  // Per LOS height: (distance, median RSSI_fp [dBm]) by distance.
  std::vector<std::pair<double, std::vector<std::pair<double, double>>>> los_first_path_dbm;
};

struct CalibrationRun {
  config::TetherConfig base;
  std::string base_source;  // "--config FILE", "the first recording", "built-in defaults"
  std::optional<CucudasluvCalibration> cucudasluv;
  std::vector<std::string> cucudasluv_anchors;
  std::vector<RecordingSamples> recordings;
  std::vector<AnchorCalibration> anchors;  // base.uwb.anchors order
  // The recordings' flagged ranges after each anchor's offset; written as
  // nlos_bias_m when there are at least kMinNlosSamples.
  NlosExcess nlos;
  bool nlos_written = false;
  // With nlos_written: the flagged noise over the anchors' mean sigma_m as
  // written (at least 1), written as obstruction.inflate_factor.
  double nlos_inflate_factor = 0.0;
  std::string yaml;
};

// Errors: no data at all, fit heights not in the data, unreadable recordings,
// an anchor id of --cucudasluv-anchors not in the configuration, a fit failure.
absl::StatusOr<CalibrationRun> RunCalibration(const CalibrationInputs& inputs);

std::string CalibrationMarkdown(const CalibrationRun& run, const std::string& command);

}  // namespace tether::uwb_analysis
