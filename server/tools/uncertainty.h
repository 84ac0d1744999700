#pragma once
// `tether uncertainty`: a design tool that predicts, for operator positions on
// the ground plane of the robot frame R, the UWB, camera and fused position
// estimates with their covariances and 95 % ellipses, from the sensor
// parameters in the configuration (the paper's figure 12; Luchetti et al.
// 2021, sections 4-5). See docs/uncertainty-tool.md.
//
// For a position p_RT = (x, y) [m] in R:
//   UWB:    exact ranges d_i = |p_RT - p_RA_i| to the configured anchors (the
//           tag is taken at the anchors' height; offsets are systematic and are
//           assumed corrected, so they do not enter), then
//           models::SolveTwoAnchors (two anchors; of the two mirror solutions
//           the one nearer p_RT, which the camera decides in the real system) or
//           models::SolveMultiAnchor (three or more, seeded with the two-anchor fix).
//   Camera: the point p_R = (x, y, h), with h the target height (default: the
//           optical centre's height in R, so that the point lies in the image row
//           of the principal point as in the paper's eq. 23), goes to C by
//           X_RC^-1, to a pixel by models::ProjectToPixel, and back by
//           models::BackProject with depth p_C.z and pixel covariance
//           diag(sigma_c^2, sigma_r^2). A point behind the camera, outside the
//           image or outside [min_depth_m, max_depth_m] has no camera estimate.
//   Fused:  models::Fuse of both (eq. 24-25), or the one estimate that exists.
//
// Pure computation apart from RunUncertaintyCommand, which reads the
// configuration file and writes the SVG file. Thread-compatible.

#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "server/config/config.h"
#include "server/models/gaussian.h"

namespace tether::tools {

// Command-line arguments of `tether uncertainty`.
struct UncertaintyArgs {
  std::string config_path;                 // --config FILE ("" = DefaultConfig())
  std::vector<Eigen::Vector2d> positions;  // --at X,Y (repeatable), p_RT [m] in R
  std::optional<double> target_height_m;   // --height Z [m] in R (default: camera height)
  std::string svg_path;                    // --svg FILE ("" = none)
  bool help = false;                       // --help / -h
};

// Parses the arguments that follow the subcommand name. Errors
// (InvalidArgument) name the offending argument. At least one --at is
// required unless --help is given.
absl::StatusOr<UncertaintyArgs> ParseUncertaintyArgs(absl::Span<const std::string> args);

// Usage text of the subcommand.
std::string UncertaintyUsage();

// One estimate with its 95 % ellipse.
struct Estimate {
  models::Gaussian2 gaussian;  // mean [m], cov [m^2] in R
  models::Ellipse ellipse95;   // at probability 0.95 (k = 2.4477)
};

struct UwbPrediction {
  Estimate estimate;
  std::vector<double> ranges_m;  // exact range to each anchor, in anchor order
  std::string solution;          // "front", "back" (two anchors) or "multi"
  bool near_baseline = false;    // the two-anchor linearisation is weak here
};

struct CameraPrediction {
  Estimate estimate;
  Eigen::Vector3d p_C = Eigen::Vector3d::Zero();    // the point in C [m]
  Eigen::Vector2d pixel = Eigen::Vector2d::Zero();  // (c, r) [px]
  double depth_m = 0.0;                             // z in C
  double sigma_depth_m = 0.0;                       // eq. 13
};

// The predictions at one position. A missing prediction comes with a note
// saying why (out of view, a model error).
struct PositionPrediction {
  Eigen::Vector2d p_RT = Eigen::Vector2d::Zero();
  double target_height_m = 0.0;
  std::optional<UwbPrediction> uwb;
  std::string uwb_note;
  std::optional<CameraPrediction> camera;
  std::string camera_note;
  std::optional<Estimate> fused;
  std::vector<std::string> fused_from;  // which of "uwb", "camera" went in
  std::string fused_note;               // set when fusing failed
};

// The sensor parameters used, as reported in the output.
struct SensorParameters {
  std::vector<models::UwbAnchor> anchors;
  double d3_m = 0.0;  // distance between anchors[0] and anchors[1]
  double baseline_sigma_m = 0.0;
  models::CameraConfig camera;
  config::CameraPose camera_pose;
  double target_height_m = 0.0;
};

struct UncertaintyReport {
  SensorParameters parameters;
  std::vector<PositionPrediction> positions;
};

// Default target height: the camera's optical centre height in R.
double DefaultTargetHeight(const config::TetherConfig& config);

// Predicts one position. Model errors become notes, not errors.
PositionPrediction PredictPosition(const config::TetherConfig& config, const Eigen::Vector2d& p_RT,
                                   double target_height_m);

// Predicts every position in `args` with `config` (args.config_path is not read here).
UncertaintyReport ComputeUncertainty(const config::TetherConfig& config,
                                     const UncertaintyArgs& args);

// One JSON object per position, one per line (JSON Lines), each with the
// parameters, "uwb", "camera" (or null and "camera_note") and "fused".
void WriteUncertaintyJson(const UncertaintyReport& report, std::ostream& out);
std::string PositionJson(const SensorParameters& parameters, const PositionPrediction& position);

// A stand-alone SVG document: the robot (anchors, camera, field of view), every
// position's three 95 % ellipses in one overview panel with metre ticks, and a
// zoomed panel per position, with a legend.
std::string RenderUncertaintySvg(const UncertaintyReport& report);

// The whole subcommand: parses `args`, loads the configuration, writes JSON to
// `out`, the SVG file when asked, messages to `err`. Returns the exit code:
// 0 success, 1 an output file could not be written, 2 bad arguments or configuration.
int RunUncertaintyCommand(absl::Span<const std::string> args, std::ostream& out, std::ostream& err);

}  // namespace tether::tools
