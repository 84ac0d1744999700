// SVG drawing of an UncertaintyReport, written by hand (no library), in the
// manner of the paper's figure 12: a top view of the robot frame R with the
// forward axis x_R pointing up the page and y_R (left) pointing left, so the
// picture is what one sees looking down on the robot from above.

#include <algorithm>
#include <charconv>
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "server/models/gaussian.h"
#include "server/tools/json_writer.h"
#include "server/tools/uncertainty.h"

namespace tether::tools {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kRadToDeg = 180.0 / kPi;

struct Style {
  const char* kind;   // class attribute
  const char* label;  // legend text
  const char* colour;
};
constexpr Style kUwbStyle = {"uwb", "UWB", "#1c64b4"};
constexpr Style kCameraStyle = {"camera", "camera", "#d9480f"};
constexpr Style kFusedStyle = {"fused", "fused", "#2b8a3e"};

// Fixed-point with `decimals` digits, "C" locale, no "-0".
std::string Fixed(double v, int decimals = 2) {
  char buffer[64];
  const auto result =
      std::to_chars(buffer, buffer + sizeof(buffer), v, std::chars_format::fixed, decimals);
  std::string s(buffer, result.ptr);
  if (s.find_first_not_of("-0.") == std::string::npos && s[0] == '-') s = s.substr(1);
  return s;
}

std::string XmlEscape(const std::string& text) {
  std::string out;
  for (const char c : text) {
    switch (c) {
      case '&':
        out += "&amp;";
        break;
      case '<':
        out += "&lt;";
        break;
      case '>':
        out += "&gt;";
        break;
      case '"':
        out += "&quot;";
        break;
      default:
        out += c;
    }
  }
  return out;
}

// A step of 1, 2 or 5 times a power of ten giving about `target` intervals.
double NiceStep(double span, double target) {
  const double raw = span / target;
  const double power = std::pow(10.0, std::floor(std::log10(raw)));
  const double m = raw / power;
  return (m < 1.5 ? 1.0 : m < 3.5 ? 2.0 : m < 7.5 ? 5.0 : 10.0) * power;
}

int StepDecimals(double step) {
  return std::max(0, static_cast<int>(std::ceil(-std::log10(step) - 1e-9)));
}

// Axis-aligned bounds in drawing coordinates (u = -y_R to the right, v = x_R up) [m].
struct Bounds {
  double u_lo = INFINITY, u_hi = -INFINITY, v_lo = INFINITY, v_hi = -INFINITY;
  void Add(const Eigen::Vector2d& p_R, double half_x = 0.0, double half_y = 0.0) {
    u_lo = std::min(u_lo, -p_R.y() - half_y);
    u_hi = std::max(u_hi, -p_R.y() + half_y);
    v_lo = std::min(v_lo, p_R.x() - half_x);
    v_hi = std::max(v_hi, p_R.x() + half_x);
  }
};

// A square plot area of `size_px` showing a square `span_m` of the ground plane.
class Panel {
 public:
  Panel(double x_px, double y_px, double size_px, const Bounds& b, double margin_m)
      : x_(x_px), y_(y_px), size_(size_px) {
    span_ = std::max(b.u_hi - b.u_lo, b.v_hi - b.v_lo) + 2.0 * margin_m;
    u_min_ = 0.5 * (b.u_lo + b.u_hi) - 0.5 * span_;
    v_min_ = 0.5 * (b.v_lo + b.v_hi) - 0.5 * span_;
  }
  double scale() const { return size_ / span_; }  // [px/m]
  double sx(double u) const { return x_ + (u - u_min_) * scale(); }
  double sy(double v) const { return y_ + size_ - (v - v_min_) * scale(); }
  // Screen point of a ground point in R.
  std::string XY(const Eigen::Vector2d& p_R, const char* sep = ",") const {
    return absl::StrCat(Fixed(sx(-p_R.y())), sep, Fixed(sy(p_R.x())));
  }
  double x() const { return x_; }
  double y() const { return y_; }
  double size() const { return size_; }
  double u_min() const { return u_min_; }
  double v_min() const { return v_min_; }
  double span() const { return span_; }

 private:
  double x_, y_, size_;
  double u_min_ = 0.0, v_min_ = 0.0, span_ = 1.0;
};

// Half extents of an estimate's 95 % ellipse along x_R and y_R: k sqrt(C_ii).
Eigen::Vector2d HalfExtents(const Estimate& e) {
  const double k = std::sqrt(models::ChiSquare2Quantile(0.95));
  return Eigen::Vector2d(k * std::sqrt(std::max(0.0, e.gaussian.cov(0, 0))),
                         k * std::sqrt(std::max(0.0, e.gaussian.cov(1, 1))));
}

struct Drawn {
  const Estimate* estimate;
  const Style* style;
  bool copy = false;  // the fused estimate is one sensor's estimate: drawn dashed, unfilled
};

std::vector<Drawn> EstimatesOf(const PositionPrediction& p) {
  std::vector<Drawn> out;
  if (p.uwb) out.push_back({&p.uwb->estimate, &kUwbStyle});
  if (p.camera) out.push_back({&p.camera->estimate, &kCameraStyle});
  if (p.fused) out.push_back({&*p.fused, &kFusedStyle, p.fused_from.size() < 2});
  return out;
}

void AddEllipse(std::string& svg, const Panel& panel, const Drawn& d, size_t position_index) {
  const Estimate& e = *d.estimate;
  const Style& style = *d.style;
  const double fill_opacity = d.copy ? 0.0 : 0.12;
  const double cx = panel.sx(-e.gaussian.mean.y());
  const double cy = panel.sy(e.gaussian.mean.x());
  // Major axis direction in R (cos a, sin a) is (-sin a, -cos a) on screen.
  const double a = e.ellipse95.angle_rad;
  const double screen_deg = std::atan2(-std::cos(a), -std::sin(a)) * kRadToDeg;
  absl::StrAppend(&svg, "<ellipse class=\"", style.kind, "\" data-position=\"", position_index,
                  "\" cx=\"", Fixed(cx), "\" cy=\"", Fixed(cy), "\" rx=\"",
                  Fixed(std::max(0.01, e.ellipse95.semi_major * panel.scale()), 3), "\" ry=\"",
                  Fixed(std::max(0.01, e.ellipse95.semi_minor * panel.scale()), 3),
                  "\" transform=\"rotate(", Fixed(screen_deg, 3), " ", Fixed(cx), " ", Fixed(cy),
                  ")\" fill=\"", style.colour, "\" fill-opacity=\"", Fixed(fill_opacity, 2),
                  "\" stroke=\"", style.colour, "\" stroke-width=\"1.6\"",
                  d.copy ? " stroke-dasharray=\"5 4\"" : "", "/>\n");
}

void AddCross(std::string& svg, const Panel& panel, const Eigen::Vector2d& p_R, double half_px) {
  const double x = panel.sx(-p_R.y());
  const double y = panel.sy(p_R.x());
  absl::StrAppend(&svg, "<path class=\"truth\" d=\"M", Fixed(x - half_px), " ", Fixed(y), " H",
                  Fixed(x + half_px), " M", Fixed(x), " ", Fixed(y - half_px), " V",
                  Fixed(y + half_px), "\" stroke=\"#000\" stroke-width=\"1.2\"/>\n");
}

// Grid, ticks with labels in metres, frame and axis titles.
void AddAxes(std::string& svg, const Panel& panel, double target_ticks, bool titles) {
  const double step = NiceStep(panel.span(), target_ticks);
  const int decimals = StepDecimals(step);
  const double x0 = panel.x(), y0 = panel.y(), s = panel.size();
  std::string grid, labels;
  // Vertical lines: constant u = -y_R.
  for (double u = std::ceil(panel.u_min() / step - 1e-9) * step;
       u <= panel.u_min() + panel.span() + 1e-9; u += step) {
    const double x = panel.sx(u);
    const bool zero = std::abs(u) < 0.5 * step;
    absl::StrAppend(&grid, "<line x1=\"", Fixed(x), "\" y1=\"", Fixed(y0), "\" x2=\"", Fixed(x),
                    "\" y2=\"", Fixed(y0 + s), "\" stroke=\"", zero ? "#9a9a9a" : "#e3e3e3",
                    "\" stroke-width=\"1\"/>\n");
    absl::StrAppend(&labels, "<line x1=\"", Fixed(x), "\" y1=\"", Fixed(y0 + s), "\" x2=\"",
                    Fixed(x), "\" y2=\"", Fixed(y0 + s + 5), "\" stroke=\"#333\"/>\n", "<text x=\"",
                    Fixed(x), "\" y=\"", Fixed(y0 + s + 18), "\" text-anchor=\"middle\">",
                    Fixed(zero ? 0.0 : -u, decimals), "</text>\n");
  }
  // Horizontal lines: constant v = x_R.
  for (double v = std::ceil(panel.v_min() / step - 1e-9) * step;
       v <= panel.v_min() + panel.span() + 1e-9; v += step) {
    const double y = panel.sy(v);
    const bool zero = std::abs(v) < 0.5 * step;
    absl::StrAppend(&grid, "<line x1=\"", Fixed(x0), "\" y1=\"", Fixed(y), "\" x2=\"",
                    Fixed(x0 + s), "\" y2=\"", Fixed(y), "\" stroke=\"",
                    zero ? "#9a9a9a" : "#e3e3e3", "\" stroke-width=\"1\"/>\n");
    absl::StrAppend(&labels, "<line x1=\"", Fixed(x0 - 5), "\" y1=\"", Fixed(y), "\" x2=\"",
                    Fixed(x0), "\" y2=\"", Fixed(y), "\" stroke=\"#333\"/>\n", "<text x=\"",
                    Fixed(x0 - 8), "\" y=\"", Fixed(y + 4), "\" text-anchor=\"end\">",
                    Fixed(zero ? 0.0 : v, decimals), "</text>\n");
  }
  absl::StrAppend(&svg, "<g class=\"grid\">\n", grid, "</g>\n<g class=\"ticks\">\n", labels,
                  "</g>\n");
  if (titles) {
    absl::StrAppend(&svg, "<text x=\"", Fixed(x0 + 0.5 * s), "\" y=\"", Fixed(y0 + s + 38),
                    "\" text-anchor=\"middle\">y [m] (robot frame R, + = left)</text>\n",
                    "<text transform=\"translate(", Fixed(x0 - 46), " ", Fixed(y0 + 0.5 * s),
                    ") rotate(-90)\" text-anchor=\"middle\">x [m] (robot frame R, + = "
                    "forward)</text>\n");
  }
}

void AddFrame(std::string& svg, const Panel& panel) {
  absl::StrAppend(&svg, "<rect x=\"", Fixed(panel.x()), "\" y=\"", Fixed(panel.y()), "\" width=\"",
                  Fixed(panel.size()), "\" height=\"", Fixed(panel.size()),
                  "\" fill=\"none\" stroke=\"#333\" stroke-width=\"1\"/>\n");
}

// The camera's horizontal field of view on the ground plane between the
// minimum and maximum depth: rays through the left and right image edges in
// the principal point's row, without distortion.
void AddFieldOfView(std::string& svg, const Panel& panel, const models::CameraConfig& camera) {
  const models::Intrinsics& k = camera.intrinsics;
  const Eigen::Vector2d c_R = camera.X_RC.translation().head<2>();
  auto ray = [&](double column) {
    const Eigen::Vector3d d_C((column - k.cx) / k.fx, 0.0, 1.0);
    return Eigen::Vector2d((camera.X_RC.linear() * d_C).head<2>());
  };
  const Eigen::Vector2d left = ray(0.0), right = ray(k.width);
  const std::vector<Eigen::Vector2d> band = {
      c_R + camera.min_depth_m * left, c_R + camera.max_depth_m * left,
      c_R + camera.max_depth_m * right, c_R + camera.min_depth_m * right};
  std::string points;
  for (const Eigen::Vector2d& p : band) absl::StrAppend(&points, panel.XY(p), " ");
  absl::StrAppend(&svg, "<polygon class=\"fov\" points=\"", points,
                  "\" fill=\"#f5d90a\" fill-opacity=\"0.13\" stroke=\"none\"/>\n");
  for (const Eigen::Vector2d& edge : {left, right}) {
    absl::StrAppend(&svg, "<line class=\"fov-edge\" x1=\"", Fixed(panel.sx(-c_R.y())), "\" y1=\"",
                    Fixed(panel.sy(c_R.x())), "\" x2=\"",
                    Fixed(panel.sx(-(c_R + camera.max_depth_m * edge).y())), "\" y2=\"",
                    Fixed(panel.sy((c_R + camera.max_depth_m * edge).x())),
                    "\" stroke=\"#b08900\" stroke-width=\"1\" stroke-dasharray=\"6 4\"/>\n");
  }
}

void AddRobot(std::string& svg, const Panel& panel, const SensorParameters& p) {
  // Baseline between the first two anchors.
  if (p.anchors.size() >= 2) {
    absl::StrAppend(&svg, "<line class=\"baseline\" x1=\"", panel.XY(p.anchors[0].p_RA, "\" y1=\""),
                    "\" x2=\"", panel.XY(p.anchors[1].p_RA, "\" y2=\""),
                    "\" stroke=\"#555\" stroke-width=\"2\"/>\n");
  }
  // Labels go outwards from the anchors' centroid so that close anchors stay readable.
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (const models::UwbAnchor& a : p.anchors) centroid += a.p_RA / p.anchors.size();
  for (const models::UwbAnchor& a : p.anchors) {
    const double x = panel.sx(-a.p_RA.y()), y = panel.sy(a.p_RA.x());
    const bool drawn_left = a.p_RA.y() > centroid.y();
    absl::StrAppend(&svg, "<rect class=\"anchor\" x=\"", Fixed(x - 4), "\" y=\"", Fixed(y - 4),
                    "\" width=\"8\" height=\"8\" fill=\"#6a1b9a\"/>\n", "<text x=\"",
                    Fixed(drawn_left ? x - 8 : x + 8), "\" y=\"", Fixed(y + 16),
                    "\" text-anchor=\"", drawn_left ? "end" : "start",
                    "\" font-size=\"10\" fill=\"#6a1b9a\">", XmlEscape(a.id), "</text>\n");
  }
  // Camera: a triangle pointing along its optical axis.
  const Eigen::Vector2d c_R = p.camera.X_RC.translation().head<2>();
  Eigen::Vector2d axis = (p.camera.X_RC.linear() * Eigen::Vector3d::UnitZ()).head<2>();
  if (axis.norm() < 1e-6) axis = Eigen::Vector2d::UnitX();
  axis.normalize();
  const double px = 1.0 / panel.scale();  // one pixel [m]
  const Eigen::Vector2d side(-axis.y(), axis.x());
  const Eigen::Vector2d tip = c_R + 13 * px * axis;
  const Eigen::Vector2d b1 = c_R - 4 * px * axis + 5 * px * side;
  const Eigen::Vector2d b2 = c_R - 4 * px * axis - 5 * px * side;
  absl::StrAppend(&svg, "<polygon class=\"camera-body\" points=\"", panel.XY(tip), " ",
                  panel.XY(b1), " ", panel.XY(b2), "\" fill=\"#222\"/>\n");
}

// Small frame glyph in the panel's upper right corner, on a white card: x_R up, y_R left.
void AddFrameGlyph(std::string& svg, const Panel& panel) {
  const double x = panel.x() + panel.size() - 16, y = panel.y() + 52;
  absl::StrAppend(&svg, "<rect x=\"", Fixed(x - 50), "\" y=\"", Fixed(y - 46),
                  "\" width=\"60\" height=\"54\" rx=\"4\" fill=\"#fff\" fill-opacity=\"0.85\" "
                  "stroke=\"#ccc\"/>\n");
  absl::StrAppend(
      &svg, "<g class=\"frame-R\" stroke=\"#c2255c\" stroke-width=\"1.5\" fill=\"#c2255c\">\n",
      "<line x1=\"", Fixed(x), "\" y1=\"", Fixed(y), "\" x2=\"", Fixed(x), "\" y2=\"",
      Fixed(y - 34), "\"/><polygon points=\"", Fixed(x), ",", Fixed(y - 40), " ", Fixed(x - 3), ",",
      Fixed(y - 32), " ", Fixed(x + 3), ",", Fixed(y - 32), "\"/>\n", "<line x1=\"", Fixed(x),
      "\" y1=\"", Fixed(y), "\" x2=\"", Fixed(x - 34), "\" y2=\"", Fixed(y),
      "\"/><polygon points=\"", Fixed(x - 40), ",", Fixed(y), " ", Fixed(x - 32), ",", Fixed(y - 3),
      " ", Fixed(x - 32), ",", Fixed(y + 3), "\"/>\n", "<text x=\"", Fixed(x + 5), "\" y=\"",
      Fixed(y - 34), "\" stroke=\"none\" font-size=\"11\">x</text>", "<text x=\"", Fixed(x - 42),
      "\" y=\"", Fixed(y - 6), "\" stroke=\"none\" font-size=\"11\">y</text>", "<text x=\"",
      Fixed(x - 14), "\" y=\"", Fixed(y - 14),
      "\" stroke=\"none\" font-size=\"11\" font-weight=\"bold\">R</text>\n", "</g>\n");
}

std::string PositionLabel(const Eigen::Vector2d& p) {
  return absl::StrCat("(", FormatNumber(p.x(), 4), ", ", FormatNumber(p.y(), 4), ") m");
}

}  // namespace

std::string RenderUncertaintySvg(const UncertaintyReport& report) {
  const SensorParameters& params = report.parameters;
  const size_t n = report.positions.size();

  // Layout [px].
  const double overview_x = 80, overview_y = 96, overview_size = 560;
  const double zoom_size = 230, zoom_cell_w = zoom_size + 100, zoom_cell_h = zoom_size + 120;
  const double zoom_x0 = overview_x + overview_size + 90;
  const size_t columns = n <= 2 ? 1 : 2;
  const size_t rows = (n + columns - 1) / columns;
  const double width = zoom_x0 + columns * zoom_cell_w;
  const double height = std::max(overview_y + overview_size + 70, overview_y + rows * zoom_cell_h);

  // Overview extent: robot, origin and every ellipse.
  Bounds bounds;
  bounds.Add(Eigen::Vector2d::Zero());
  for (const models::UwbAnchor& a : params.anchors) bounds.Add(a.p_RA);
  bounds.Add(params.camera.X_RC.translation().head<2>());
  for (const PositionPrediction& p : report.positions) {
    bounds.Add(p.p_RT);
    for (const Drawn& d : EstimatesOf(p)) {
      const Eigen::Vector2d h = HalfExtents(*d.estimate);
      bounds.Add(d.estimate->gaussian.mean, h.x(), h.y());
    }
  }
  const double extent = std::max(bounds.u_hi - bounds.u_lo, bounds.v_hi - bounds.v_lo);
  const Panel overview(overview_x, overview_y, overview_size, bounds, std::max(0.4, 0.08 * extent));

  std::string svg;
  absl::StrAppend(&svg,
                  "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                  "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"",
                  Fixed(width, 0), "\" height=\"", Fixed(height, 0), "\" viewBox=\"0 0 ",
                  Fixed(width, 0), " ", Fixed(height, 0),
                  "\" font-family=\"DejaVu Sans, Arial, sans-serif\" font-size=\"12\">\n"
                  "<title>Tether uncertainty: UWB, camera and fused 95 % ellipses</title>\n"
                  "<rect width=\"100%\" height=\"100%\" fill=\"#fff\"/>\n");
  absl::StrAppend(&svg, "<defs>\n<clipPath id=\"clip-overview\"><rect x=\"", Fixed(overview_x),
                  "\" y=\"", Fixed(overview_y), "\" width=\"", Fixed(overview_size), "\" height=\"",
                  Fixed(overview_size), "\"/></clipPath>\n");
  for (size_t i = 0; i < n; ++i) {
    const double zx = zoom_x0 + (i % columns) * zoom_cell_w;
    const double zy = overview_y + (i / columns) * zoom_cell_h;
    absl::StrAppend(&svg, "<clipPath id=\"clip-zoom-", i, "\"><rect x=\"", Fixed(zx), "\" y=\"",
                    Fixed(zy), "\" width=\"", Fixed(zoom_size), "\" height=\"", Fixed(zoom_size),
                    "\"/></clipPath>\n");
  }
  absl::StrAppend(&svg, "</defs>\n");

  // Title and legend.
  absl::StrAppend(
      &svg, "<text x=\"", Fixed(overview_x), "\" y=\"28\" font-size=\"16\" font-weight=\"bold\">",
      "Operator position uncertainty: 95 % ellipses (k = ",
      Fixed(std::sqrt(models::ChiSquare2Quantile(0.95)), 4), ")</text>\n", "<text x=\"",
      Fixed(overview_x), "\" y=\"46\" fill=\"#555\">",
      "anchors d3 = ", FormatNumber(params.d3_m, 4), " m, camera ", params.camera.intrinsics.width,
      "x", params.camera.intrinsics.height, " px, b = ", FormatNumber(params.camera.baseline_m, 4),
      " m; top view, forward is up</text>\n");
  {
    std::string legend = "<g class=\"legend\">\n";
    double lx = overview_x;
    const double ly = 70;
    for (const Style* s : {&kUwbStyle, &kCameraStyle, &kFusedStyle}) {
      absl::StrAppend(&legend, "<rect x=\"", Fixed(lx), "\" y=\"", Fixed(ly - 10),
                      "\" width=\"22\" height=\"12\" rx=\"6\" fill=\"", s->colour,
                      "\" fill-opacity=\"0.25\" stroke=\"", s->colour,
                      "\" stroke-width=\"1.6\"/><text x=\"", Fixed(lx + 28), "\" y=\"", Fixed(ly),
                      "\">", s->label, "</text>\n");
      lx += 100;
    }
    absl::StrAppend(&legend, "<rect x=\"", Fixed(lx), "\" y=\"", Fixed(ly - 10),
                    "\" width=\"22\" height=\"12\" fill=\"#f5d90a\" fill-opacity=\"0.3\" "
                    "stroke=\"#b08900\" stroke-dasharray=\"4 3\"/><text x=\"",
                    Fixed(lx + 28), "\" y=\"", Fixed(ly), "\">camera field of view</text>\n");
    lx += 170;
    absl::StrAppend(&legend, "<rect x=\"", Fixed(lx + 7), "\" y=\"", Fixed(ly - 8),
                    "\" width=\"8\" height=\"8\" fill=\"#6a1b9a\"/><text x=\"", Fixed(lx + 28),
                    "\" y=\"", Fixed(ly), "\">UWB anchor</text>\n");
    lx += 110;
    absl::StrAppend(&legend, "<path d=\"M", Fixed(lx + 5), " ", Fixed(ly - 4), " H", Fixed(lx + 17),
                    " M", Fixed(lx + 11), " ", Fixed(ly - 10), " V", Fixed(ly + 2),
                    "\" stroke=\"#000\" stroke-width=\"1.2\"/><text x=\"", Fixed(lx + 28),
                    "\" y=\"", Fixed(ly), "\">true position</text>\n</g>\n");
    svg += legend;
  }

  // Overview panel.
  absl::StrAppend(&svg, "<g class=\"overview\">\n");
  AddAxes(svg, overview, 8, /*titles=*/true);
  absl::StrAppend(&svg, "<g clip-path=\"url(#clip-overview)\">\n");
  AddFieldOfView(svg, overview, params.camera);
  AddRobot(svg, overview, params);
  for (size_t i = 0; i < n; ++i) {
    const PositionPrediction& p = report.positions[i];
    for (const Drawn& d : EstimatesOf(p)) AddEllipse(svg, overview, d, i);
    AddCross(svg, overview, p.p_RT, 5);
    absl::StrAppend(&svg, "<text x=\"", Fixed(overview.sx(-p.p_RT.y()) + 7), "\" y=\"",
                    Fixed(overview.sy(p.p_RT.x()) - 7), "\" font-weight=\"bold\">P", i + 1,
                    "</text>\n");
  }
  AddFrameGlyph(svg, overview);
  absl::StrAppend(&svg, "</g>\n");
  AddFrame(svg, overview);
  absl::StrAppend(&svg, "</g>\n");

  // One zoomed panel per position.
  for (size_t i = 0; i < n; ++i) {
    const PositionPrediction& p = report.positions[i];
    const double zx = zoom_x0 + (i % columns) * zoom_cell_w;
    const double zy = overview_y + (i / columns) * zoom_cell_h;
    Bounds zb;
    zb.Add(p.p_RT, 0.02, 0.02);
    for (const Drawn& d : EstimatesOf(p)) {
      const Eigen::Vector2d h = HalfExtents(*d.estimate);
      zb.Add(d.estimate->gaussian.mean, h.x(), h.y());
    }
    const double zextent = std::max(zb.u_hi - zb.u_lo, zb.v_hi - zb.v_lo);
    const Panel zoom(zx, zy, zoom_size, zb, 0.06 * zextent);
    absl::StrAppend(&svg, "<g class=\"zoom\" data-position=\"", i, "\">\n", "<text x=\"", Fixed(zx),
                    "\" y=\"", Fixed(zy - 8), "\" font-weight=\"bold\">P", i + 1, " at ",
                    PositionLabel(p.p_RT), " (zoom)</text>\n");
    AddAxes(svg, zoom, 5, /*titles=*/false);
    absl::StrAppend(&svg, "<g clip-path=\"url(#clip-zoom-", i, ")\">\n");
    for (const Drawn& d : EstimatesOf(p)) AddEllipse(svg, zoom, d, i);
    AddCross(svg, zoom, p.p_RT, 6);
    absl::StrAppend(&svg, "</g>\n");
    AddFrame(svg, zoom);
    // Caption: the semi-axes of each ellipse.
    double cy = zy + zoom_size + 40;
    auto caption = [&](const Style& s, const std::string& text) {
      absl::StrAppend(&svg, "<text x=\"", Fixed(zx), "\" y=\"", Fixed(cy), "\" fill=\"", s.colour,
                      "\" font-size=\"11\">", XmlEscape(text), "</text>\n");
      cy += 15;
    };
    auto axes_text = [](const char* name, const Estimate& e) {
      return absl::StrCat(name, ": ", Fixed(e.ellipse95.semi_major, 3), " x ",
                          Fixed(e.ellipse95.semi_minor, 3), " m, ",
                          Fixed(e.ellipse95.angle_rad * kRadToDeg, 1), " deg");
    };
    if (p.uwb) {
      caption(kUwbStyle, axes_text("UWB", p.uwb->estimate));
    } else {
      caption(kUwbStyle, "UWB: " + p.uwb_note);
    }
    if (p.camera) {
      caption(kCameraStyle, axes_text("camera", p.camera->estimate));
    } else {
      caption(kCameraStyle, "camera: " + p.camera_note);
    }
    if (p.fused && p.fused_from.size() < 2) {
      caption(kFusedStyle, absl::StrCat("fused: = ", p.fused_from.empty() ? "" : p.fused_from[0],
                                        " alone (dashed)"));
    } else if (p.fused) {
      caption(kFusedStyle, axes_text("fused", *p.fused));
    } else {
      caption(kFusedStyle, "fused: none");
    }
    absl::StrAppend(&svg, "</g>\n");
  }
  absl::StrAppend(&svg, "</svg>\n");
  return svg;
}

}  // namespace tether::tools
