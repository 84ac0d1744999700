#include "server/tools/uncertainty.h"

#include <cmath>
#include <fstream>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "server/models/camera.h"
#include "server/models/fusion.h"
#include "server/models/uwb.h"
#include "server/common/status_macros.h"
#include "server/tools/flags.h"
#include "server/tools/json_writer.h"

namespace tether::tools {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadToDeg = 180.0 / kPi;
constexpr double kProbability = 0.95;

absl::StatusOr<double> ParseFinite(const std::string& text) {
  double value = 0.0;
  if (!absl::SimpleAtod(text, &value) || !std::isfinite(value)) {
    return absl::InvalidArgumentError(absl::StrCat("\"", text, "\" is not a finite number"));
  }
  return value;
}

// "X,Y" in metres.
absl::StatusOr<Eigen::Vector2d> ParsePosition(const std::string& text) {
  const std::vector<std::string> parts = absl::StrSplit(text, ',');
  if (parts.size() == 2) {
    const absl::StatusOr<double> x = ParseFinite(parts[0]);
    const absl::StatusOr<double> y = ParseFinite(parts[1]);
    if (x.ok() && y.ok()) return Eigen::Vector2d(*x, *y);
  }
  return absl::InvalidArgumentError(
      absl::StrCat("--at \"", text,
                   "\": expected X,Y in metres in the robot frame (e.g. --at 4,0 or --at 6,-2)"));
}

Estimate MakeEstimate(const models::Gaussian2& g) {
  Estimate e;
  e.gaussian = g;
  e.ellipse95 = models::ConfidenceEllipse(g.cov, kProbability);
  return e;
}

void PredictUwb(const config::TetherConfig& config, const Eigen::Vector2d& p_RT,
                PositionPrediction* out) {
  const std::vector<models::UwbAnchor>& anchors = config.uwb.anchors;
  if (anchors.size() < 2) {
    out->uwb_note = "fewer than two UWB anchors are configured";
    return;
  }
  UwbPrediction uwb;
  for (const models::UwbAnchor& a : anchors) uwb.ranges_m.push_back((p_RT - a.p_RA).norm());

  // Two-anchor fix from anchors[0] (generic, d1) and anchors[1] (master, d2);
  // of the mirror solutions, the one nearer the true position (the camera
  // decides this in the real system).
  const absl::StatusOr<models::TwoAnchorFix> fix = models::SolveTwoAnchors(
      config.uwb, uwb.ranges_m[0], uwb.ranges_m[1], anchors[0].sigma_m, anchors[1].sigma_m);
  std::optional<models::Gaussian2> two_anchor;
  std::string side;
  if (fix.ok()) {
    const bool front = (fix->front.mean - p_RT).norm() <= (fix->back.mean - p_RT).norm();
    two_anchor = front ? fix->front : fix->back;
    side = front ? "front" : "back";
    uwb.near_baseline = fix->near_baseline;
  }

  if (anchors.size() == 2) {
    if (!fix.ok()) {
      out->uwb_note = absl::StrCat("UWB model: ", fix.status().message());
      return;
    }
    uwb.estimate = MakeEstimate(*two_anchor);
    uwb.solution = side;
  } else {
    std::vector<models::CorrectedRange> ranges;
    for (size_t i = 0; i < anchors.size(); ++i) {
      models::CorrectedRange r;
      r.range_m = uwb.ranges_m[i];
      r.sigma_m = anchors[i].sigma_m;
      ranges.push_back(r);
    }
    const Eigen::Vector2d seed = two_anchor ? two_anchor->mean : p_RT;
    const absl::StatusOr<models::Gaussian2> multi = models::SolveMultiAnchor(anchors, ranges, seed);
    if (!multi.ok()) {
      out->uwb_note = absl::StrCat("UWB model: ", multi.status().message());
      return;
    }
    uwb.estimate = MakeEstimate(*multi);
    uwb.solution = "multi";
  }
  out->uwb = std::move(uwb);
}

void PredictCamera(const config::TetherConfig& config, const Eigen::Vector2d& p_RT, double height,
                   PositionPrediction* out) {
  const models::CameraConfig& camera = config.camera;
  const models::Intrinsics& k = camera.intrinsics;
  const Eigen::Vector3d p_R(p_RT.x(), p_RT.y(), height);
  const Eigen::Vector3d p_C = camera.X_RC.inverse() * p_R;
  if (!(p_C.z() > 0.0)) {
    out->camera_note = absl::StrCat("behind the camera (depth ", FormatNumber(p_C.z(), 4), " m)");
    return;
  }
  if (p_C.z() < camera.min_depth_m || p_C.z() > camera.max_depth_m) {
    out->camera_note = absl::StrCat(
        "depth ", FormatNumber(p_C.z(), 4), " m is outside the camera's depth range [",
        FormatNumber(camera.min_depth_m), ", ", FormatNumber(camera.max_depth_m), "] m");
    return;
  }
  const absl::StatusOr<Eigen::Vector2d> pixel = models::ProjectToPixel(k, p_C);
  if (!pixel.ok()) {
    out->camera_note = absl::StrCat("camera model: ", pixel.status().message());
    return;
  }
  // (A point far outside the image can fold back inside under strong
  // distortion; the round trip below catches that.)
  if (!(pixel->x() >= 0.0 && pixel->x() <= k.width && pixel->y() >= 0.0 &&
        pixel->y() <= k.height)) {
    out->camera_note = absl::StrCat("outside the camera's field of view (pixel (",
                                    FormatNumber(pixel->x(), 5), ", ", FormatNumber(pixel->y(), 5),
                                    ") is not in the ", k.width, "x", k.height, " image)");
    return;
  }
  models::PixelMeasurement m;
  m.pixel = *pixel;
  m.depth_m = p_C.z();
  m.pixel_cov = Eigen::Vector2d(camera.sigma_col_px * camera.sigma_col_px,
                                camera.sigma_row_px * camera.sigma_row_px)
                    .asDiagonal();
  const absl::StatusOr<models::CameraPoint> point = models::BackProject(camera, m);
  if (!point.ok()) {
    out->camera_note = absl::StrCat("camera model: ", point.status().message());
    return;
  }
  if ((point->ground_R.mean - p_RT).norm() > 1e-3) {
    out->camera_note =
        absl::StrCat("camera model: the back-projected point is ",
                     FormatNumber((point->ground_R.mean - p_RT).norm(), 3),
                     " m from the position (the distortion model does not invert here)");
    return;
  }
  CameraPrediction prediction;
  prediction.estimate = MakeEstimate(point->ground_R);
  prediction.p_C = p_C;
  prediction.pixel = *pixel;
  prediction.depth_m = p_C.z();
  prediction.sigma_depth_m = models::DepthSigma(camera, p_C.z());
  out->camera = std::move(prediction);
}

}  // namespace

std::string UncertaintyUsage() {
  return R"(Usage: tether uncertainty [--config FILE] --at X,Y [--at X,Y ...] [--height Z] [--svg FILE]

Predicts the UWB, camera and fused position estimates (mean, covariance and
95 % ellipse) at operator positions, from the sensor parameters in the
configuration (the paper's figure 12). Prints one JSON object per position.

  --config FILE  configuration file (docs/configuration.md); default: the
                 built-in defaults (the paper's sensors, anchor spacing d3 = 0.6 m)
  --at X,Y       operator position in the robot frame R [m], x forward, y left;
                 repeatable
  --height Z     height of the point the camera sees, z in R [m]; default: the
                 camera's optical-centre height (0 with the default pose)
  --svg FILE     also draw the ellipses, the robot and the field of view as SVG
  --help         this text
)";
}

absl::StatusOr<UncertaintyArgs> ParseUncertaintyArgs(absl::Span<const std::string> args) {
  UncertaintyArgs parsed;
  ASSIGN_OR_RETURN(const Flags flags,
                   SplitFlags(args, {"--config", "--at", "--svg", "--height"}));
  parsed.help = flags.help;
  for (const Flag& flag : flags.flags) {
    const std::string& name = flag.name;
    const std::string* value = &flag.value;
    if (name == "--at") {
      absl::StatusOr<Eigen::Vector2d> p = ParsePosition(*value);
      if (!p.ok()) return p.status();
      parsed.positions.push_back(*p);
    } else if (name == "--height") {
      absl::StatusOr<double> h = ParseFinite(*value);
      if (!h.ok()) {
        return absl::InvalidArgumentError(
            absl::StrCat("--height \"", *value, "\": expected a height in metres"));
      }
      parsed.target_height_m = *h;
    } else if (value->empty()) {
      return absl::InvalidArgumentError(absl::StrCat(name, ": missing value"));
    } else if (name == "--config") {
      parsed.config_path = *value;
    } else {
      parsed.svg_path = *value;
    }
  }
  if (parsed.positions.empty() && !parsed.help) {
    return absl::InvalidArgumentError("--at: at least one position is required (e.g. --at 4,0)");
  }
  return parsed;
}

double DefaultTargetHeight(const config::TetherConfig& config) {
  return config.camera.X_RC.translation().z();
}

PositionPrediction PredictPosition(const config::TetherConfig& config, const Eigen::Vector2d& p_RT,
                                   double target_height_m) {
  PositionPrediction out;
  out.p_RT = p_RT;
  out.target_height_m = target_height_m;
  PredictUwb(config, p_RT, &out);
  PredictCamera(config, p_RT, target_height_m, &out);
  if (out.uwb && out.camera) {
    const models::Gaussian2 inputs[] = {out.uwb->estimate.gaussian, out.camera->estimate.gaussian};
    const absl::StatusOr<models::Gaussian2> fused = models::Fuse(inputs);
    if (fused.ok()) {
      out.fused = MakeEstimate(*fused);
      out.fused_from = {"uwb", "camera"};
    } else {
      out.fused_note = absl::StrCat("fusion: ", fused.status().message());
    }
  } else if (out.uwb) {
    out.fused = out.uwb->estimate;
    out.fused_from = {"uwb"};
  } else if (out.camera) {
    out.fused = out.camera->estimate;
    out.fused_from = {"camera"};
  }
  return out;
}

UncertaintyReport ComputeUncertainty(const config::TetherConfig& config,
                                     const UncertaintyArgs& args) {
  UncertaintyReport report;
  SensorParameters& p = report.parameters;
  p.anchors = config.uwb.anchors;
  if (p.anchors.size() >= 2) p.d3_m = (p.anchors[1].p_RA - p.anchors[0].p_RA).norm();
  p.baseline_sigma_m = config.uwb.baseline_sigma_m;
  p.camera = config.camera;
  p.camera_pose = config::CameraPoseFromX_RC(config.camera.X_RC);
  p.target_height_m = args.target_height_m.value_or(DefaultTargetHeight(config));
  for (const Eigen::Vector2d& p_RT : args.positions) {
    report.positions.push_back(PredictPosition(config, p_RT, p.target_height_m));
  }
  return report;
}

// ---------------------------------------------------------------------------
// JSON.

namespace {

void WriteVector(JsonWriter& w, const Eigen::VectorXd& v) {
  w.BeginArray();
  for (Eigen::Index i = 0; i < v.size(); ++i) w.Number(v[i]);
  w.EndArray();
}

void WriteEstimateFields(JsonWriter& w, const Estimate& e) {
  w.Key("mean");
  WriteVector(w, e.gaussian.mean);
  const Eigen::Matrix2d& c = e.gaussian.cov;
  const double xy = 0.5 * (c(0, 1) + c(1, 0));
  w.Key("cov").BeginArray();
  w.BeginArray().Number(c(0, 0)).Number(xy).EndArray();
  w.BeginArray().Number(xy).Number(c(1, 1)).EndArray();
  w.EndArray();
  w.Key("ellipse95").BeginObject();
  w.Key("semi_major_m").Number(e.ellipse95.semi_major);
  w.Key("semi_minor_m").Number(e.ellipse95.semi_minor);
  w.Key("angle_deg").Number(e.ellipse95.angle_rad * kRadToDeg);
  w.EndObject();
}

void WriteParameters(JsonWriter& w, const SensorParameters& p) {
  const models::CameraConfig& cam = p.camera;
  const models::Intrinsics& k = cam.intrinsics;
  w.BeginObject();
  w.Key("uwb").BeginObject();
  w.Key("anchors").BeginArray();
  for (const models::UwbAnchor& a : p.anchors) {
    w.BeginObject();
    w.Key("id").String(a.id);
    w.Key("x_m").Number(a.p_RA.x());
    w.Key("y_m").Number(a.p_RA.y());
    w.Key("sigma_m").Number(a.sigma_m);
    w.EndObject();
  }
  w.EndArray();
  w.Key("d3_m").Number(p.d3_m);
  w.Key("baseline_sigma_m").Number(p.baseline_sigma_m);
  w.EndObject();
  w.Key("camera").BeginObject();
  w.Key("width").Int(k.width);
  w.Key("height").Int(k.height);
  w.Key("fx").Number(k.fx);
  w.Key("fy").Number(k.fy);
  w.Key("cx").Number(k.cx);
  w.Key("cy").Number(k.cy);
  w.Key("hfov_deg").Number(2.0 * std::atan(0.5 * k.width / k.fx) * kRadToDeg);
  w.Key("vfov_deg").Number(2.0 * std::atan(0.5 * k.height / k.fy) * kRadToDeg);
  w.Key("distortion").BeginObject();
  w.Key("k1").Number(k.distortion.k1);
  w.Key("k2").Number(k.distortion.k2);
  w.Key("k3").Number(k.distortion.k3);
  w.Key("p1").Number(k.distortion.p1);
  w.Key("p2").Number(k.distortion.p2);
  w.EndObject();
  w.Key("baseline_m").Number(cam.baseline_m);
  w.Key("sigma_disparity_px").Number(cam.sigma_disparity_px);
  w.Key("sigma_col_px").Number(cam.sigma_col_px);
  w.Key("sigma_row_px").Number(cam.sigma_row_px);
  w.Key("min_depth_m").Number(cam.min_depth_m);
  w.Key("max_depth_m").Number(cam.max_depth_m);
  w.Key("pose").BeginObject();
  w.Key("x_m").Number(p.camera_pose.x_m);
  w.Key("y_m").Number(p.camera_pose.y_m);
  w.Key("z_m").Number(p.camera_pose.z_m);
  w.Key("roll_deg").Number(p.camera_pose.roll_deg);
  w.Key("pitch_deg").Number(p.camera_pose.pitch_deg);
  w.Key("yaw_deg").Number(p.camera_pose.yaw_deg);
  w.EndObject();
  w.EndObject();
  w.Key("target_height_m").Number(p.target_height_m);
  w.Key("probability").Number(kProbability);
  w.Key("k").Number(std::sqrt(models::ChiSquare2Quantile(kProbability)));
  w.EndObject();
}

}  // namespace

std::string PositionJson(const SensorParameters& parameters, const PositionPrediction& position) {
  JsonWriter w;
  w.BeginObject();
  w.Key("at");
  WriteVector(w, position.p_RT);
  w.Key("parameters");
  WriteParameters(w, parameters);

  w.Key("uwb");
  if (position.uwb) {
    const UwbPrediction& u = *position.uwb;
    w.BeginObject();
    WriteEstimateFields(w, u.estimate);
    w.Key("ranges_m").BeginArray();
    for (double r : u.ranges_m) w.Number(r);
    w.EndArray();
    w.Key("solution").String(u.solution);
    w.Key("near_baseline").Bool(u.near_baseline);
    w.EndObject();
  } else {
    w.Null();
    w.Key("uwb_note").String(position.uwb_note);
  }

  w.Key("camera");
  if (position.camera) {
    const CameraPrediction& c = *position.camera;
    w.BeginObject();
    WriteEstimateFields(w, c.estimate);
    w.Key("p_C_m");
    WriteVector(w, c.p_C);
    w.Key("pixel");
    WriteVector(w, c.pixel);
    w.Key("depth_m").Number(c.depth_m);
    w.Key("sigma_depth_m").Number(c.sigma_depth_m);
    w.EndObject();
  } else {
    w.Null();
    w.Key("camera_note").String(position.camera_note);
  }

  w.Key("fused");
  if (position.fused) {
    w.BeginObject();
    WriteEstimateFields(w, *position.fused);
    w.Key("from").BeginArray();
    for (const std::string& s : position.fused_from) w.String(s);
    w.EndArray();
    w.EndObject();
  } else {
    w.Null();
    if (!position.fused_note.empty()) w.Key("fused_note").String(position.fused_note);
  }
  w.EndObject();
  return w.str();
}

void WriteUncertaintyJson(const UncertaintyReport& report, std::ostream& out) {
  for (const PositionPrediction& position : report.positions) {
    out << PositionJson(report.parameters, position) << '\n';
  }
}

// ---------------------------------------------------------------------------
// The subcommand.

int RunUncertaintyCommand(absl::Span<const std::string> args, std::ostream& out,
                          std::ostream& err) {
  const absl::StatusOr<UncertaintyArgs> parsed = ParseUncertaintyArgs(args);
  if (!parsed.ok()) {
    err << "tether uncertainty: " << parsed.status().message() << "\n"
        << "Run 'tether uncertainty --help' for usage.\n";
    return 2;
  }
  if (parsed->help) {
    out << UncertaintyUsage();
    return 0;
  }
  config::TetherConfig config;
  if (!config::LoadToolConfig("tether uncertainty", parsed->config_path, err, &config)) return 2;
  const UncertaintyReport report = ComputeUncertainty(config, *parsed);
  WriteUncertaintyJson(report, out);
  out.flush();
  if (!parsed->svg_path.empty()) {
    std::ofstream svg(parsed->svg_path, std::ios::binary | std::ios::trunc);
    svg << RenderUncertaintySvg(report);
    svg.close();
    if (!svg) {
      err << "tether uncertainty: --svg " << parsed->svg_path << ": cannot write the file\n";
      return 1;
    }
  }
  return 0;
}

}  // namespace tether::tools
