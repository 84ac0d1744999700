#pragma once
// UWB range calibration (docs/uwb-calibration.md): per anchor, the
// distance-dependent systematic offset of models::RangeOffsetModel
// (offset(d) = measured - true, d the measured distance) and the range sigma,
// fitted on line-of-sight ranges with known ground truth, and written as the
// `uwb:` section of a configuration file (docs/configuration.md).
//
// Offset models: polynomials of degree 0-3 in the measured distance, or
// piecewise-linear tables (knots at the ends of the data and every K metres
// between, clamped outside). The model is chosen by cross-validation (see
// CvOptions): each group (one distance of a static data set, one 1 m bin of a
// recording) is predicted by a fit without its fold; the score is the RMS over
// groups of the predicted group bias. The simplest model within
// `tie_tolerance_m` of the best score wins. The sigma written is the RMS of
// the cross-validated residuals (noise plus what the model cannot predict).
// Thread-compatible; no global state.

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/config/config.h"
#include "server/models/uwb.h"
#include "server/uwb_analysis/cucudasluv.h"

namespace tether::uwb_analysis {

// One range with its ground truth.
struct CalibrationSample {
  double measured_m = 0.0;
  double true_m = 0.0;
  std::string group;    // reporting bin: one distance of one session
  double bin_m = 0.0;   // the group's nominal distance (for sorting, tables, CV blocks)
  std::string session;  // one recording session (a cucudasluv height, a recording file)
};

// ---------------------------------------------------------------------------
// Sources.

// LOS (or NLOS) samples of the cucudasluv files at the given heights (all
// heights when empty); one group per file ("d = 12 m, h = 100.0 cm").
std::vector<CalibrationSample> CucudasluvSamples(const std::vector<CucudasluvFile>& files, bool los,
                                                 const std::vector<double>& heights_cm = {});

struct RecordingOptions {
  double bin_m = 1.0;  // groups: bins of the true range
  // UWB cycles further than this from a ground-truth sample on either side
  // are not used (truth is interpolated between its samples).
  absl::Duration max_truth_gap = absl::Milliseconds(250);
};

// The ranges of one recording (server/recording) paired with the true ranges
// from its ground truth: the operator's position (interpolated, cubic Hermite
// with the recorded velocities, between the truth samples around each UWB
// cycle) to each anchor of the recording's own configuration (its header's
// config_yaml; empty = the built-in defaults). Ranges that the recorded
// configuration's obstruction rule flags are kept apart (the offset fit uses
// line of sight only; they give the NLOS excess); non-finite ones are dropped.
struct RecordingSamples {
  std::string path;
  config::TetherConfig config;  // from the header
  std::string source;           // the header's source ("simulator", ...)
  int uwb_cycles = 0;
  int ranges = 0;
  int used = 0;
  int obstructed = 0;   // flagged by the recorded obstruction rule
  int no_truth = 0;     // no ground truth close enough in time
  int bad = 0;          // non-finite or negative range, or more ranges than anchors
  std::vector<std::vector<CalibrationSample>> per_anchor;  // config.uwb.anchors order
  // The flagged ranges with their truth, for the NLOS excess (same order).
  std::vector<std::vector<CalibrationSample>> obstructed_per_anchor;
};
absl::StatusOr<RecordingSamples> ReadRecordingSamples(const std::string& path,
                                                      const RecordingOptions& options = {});

// ---------------------------------------------------------------------------
// Fitting.

struct OffsetCandidate {
  enum class Kind { kPolynomial, kTable };
  Kind kind = Kind::kPolynomial;
  int degree = 1;               // polynomial
  double knot_spacing_m = 5.0;  // table
  std::string Name() const;     // "polynomial degree 1", "table every 5 m"
};
// Polynomials of degree 0-3, tables every 2, 5 and 10 m.
std::vector<OffsetCandidate> DefaultCandidates();

// Least squares. Errors: no samples; fewer distinct distances than parameters.
absl::StatusOr<models::RangeOffsetModel> FitOffset(const std::vector<CalibrationSample>& samples,
                                                   const OffsetCandidate& candidate);
// Number of parameters of a fitted model (coefficients or knots).
int ModelParameters(const models::RangeOffsetModel& model);

struct CandidateScore {
  OffsetCandidate candidate;
  bool valid = false;          // every fold could be fitted
  std::string error;           // why not
  int parameters = 0;          // of the fit on all samples
  double cv_bias_rms_m = 0.0;  // RMS over groups of the held-out group bias
  double cv_residual_rms_m = 0.0;  // RMS of the held-out residuals
};
// Cross-validation folds: with samples from two or more sessions, one fold per
// session (the bias that one session's geometry adds does not carry to another,
// so a model must be judged on a session it has not seen); with one session,
// `blocks` contiguous blocks of equal width over the groups' bin_m (a model
// must predict a stretch of distances it has not seen, not a single distance
// between two neighbours it has; 0: one fold per group). The score is over
// groups: each group's bias predicted by the fit without its fold.
struct CvOptions {
  bool by_session = true;
  int blocks = 6;
};
CandidateScore CrossValidate(const std::vector<CalibrationSample>& samples,
                             const OffsetCandidate& candidate, const CvOptions& cv = {});

// Per group: bias before (mean measured - true) and after the correction,
// sample std and RMS of the corrected residuals. Sorted by bin_m.
struct BinRow {
  std::string group;
  double bin_m = 0.0;
  int n = 0;
  double offset_m = 0.0;        // the model at the group's mean measured distance
  double bias_before_m = 0.0;
  double bias_after_m = 0.0;
  double std_after_m = 0.0;
  double rms_after_m = 0.0;
};
std::vector<BinRow> EvaluateBins(const std::vector<CalibrationSample>& samples,
                                 const models::RangeOffsetModel& model);

struct FitOptions {
  std::vector<OffsetCandidate> candidates = DefaultCandidates();
  CvOptions cv;
  double tie_tolerance_m = 0.002;  // simplest model within this of the best CV score
};

struct OffsetFit {
  int n = 0;
  double min_measured_m = 0.0, max_measured_m = 0.0;
  std::vector<CandidateScore> scores;  // in candidate order
  OffsetCandidate chosen;
  models::RangeOffsetModel offset;  // the chosen model fitted on all samples
  double sigma_m = 0.0;             // CV residual RMS of the chosen model
  std::vector<BinRow> bins;         // the fit data, after correction
};
// Errors: no samples, or no candidate valid.
absl::StatusOr<OffsetFit> FitAndChoose(const std::vector<CalibrationSample>& samples,
                                       const FitOptions& options = {});

// ---------------------------------------------------------------------------
// NLOS excess (models::ObstructionRule::nlos_bias_m).

// Fewer flagged ranges than this leave nlos_bias_m as configured.
inline constexpr int kMinNlosSamples = 100;
// The least nlos_bias_sigma_m written [m].
inline constexpr double kMinNlosBiasSigmaM = 0.01;

// How much longer the flagged ranges are than line of sight explains: the
// mean and spread of measured - offset(measured) - true over the flagged
// samples of every anchor, each corrected by its own anchor's offset.
//
// The spread splits in two (models::ObstructionRule::nlos_bias_sigma_m): an
// episode's excess holds for as long as it lasts, its noise changes from one
// range to the next. The noise is measured from the differences of
// successive flagged ranges of one anchor (robustly, 1.4826 MAD / sqrt 2, so
// the few jumps between episodes do not count), the episode spread as what
// is left of the variance: sqrt(sd^2 - noise^2).
struct NlosExcess {
  int n = 0;
  double mean_m = 0.0;
  double sd_m = 0.0;
  double noise_sd_m = 0.0;
  double episode_sd_m = 0.0;
};
NlosExcess EstimateNlosExcess(const std::vector<std::vector<CalibrationSample>>& flagged_per_anchor,
                              const std::vector<models::RangeOffsetModel>& offsets);

// ---------------------------------------------------------------------------
// Output.

struct AnchorCalibration {
  std::string anchor_id;
  std::vector<std::string> sources;  // where its samples came from
  std::optional<OffsetFit> fit;      // nullopt: no data, the anchor keeps its configuration
};

// The `uwb:` section: the base configuration's uwb settings with each
// calibrated anchor's offset and sigma_m replaced. `comment` lines are
// written first, each prefixed with "# ". ParseConfig reads it back.
std::string CalibrationYaml(const models::UwbConfig& base,
                            const std::vector<AnchorCalibration>& anchors,
                            const std::vector<std::string>& comment = {});

}  // namespace tether::uwb_analysis
