#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/config/config.h"
#include "server/models/camera.h"
#include "server/models/fusion.h"
#include "server/models/uwb.h"
#include "server/tools/json_writer.h"
#include "server/tools/uncertainty.h"

namespace tether::tools {
namespace {

using ::testing::HasSubstr;
using ::testing::IsEmpty;
using ::testing::Not;

// ---------------------------------------------------------------------------
// A small strict JSON reader, enough to check the tool's output.

struct Json {
  enum class Type { kNull, kBool, kNumber, kString, kArray, kObject } type = Type::kNull;
  bool boolean = false;
  double number = 0.0;
  std::string string;
  std::vector<Json> array;
  std::map<std::string, Json> object;

  bool is_null() const { return type == Type::kNull; }
  bool Has(const std::string& key) const { return object.count(key) > 0; }
  const Json& operator[](const std::string& key) const {
    static const Json kNull;
    auto it = object.find(key);
    return it == object.end() ? kNull : it->second;
  }
  const Json& operator[](size_t i) const { return array.at(i); }
};

class JsonParser {
 public:
  explicit JsonParser(const std::string& text) : text_(text) {}

  // Parses the whole text; false (with error()) when it is not one JSON value.
  bool Parse(Json* out) {
    if (!Value(out)) return false;
    SkipSpace();
    if (pos_ != text_.size()) return Fail("trailing characters");
    return true;
  }
  const std::string& error() const { return error_; }

 private:
  bool Fail(const std::string& what) {
    error_ = what + " at offset " + std::to_string(pos_);
    return false;
  }
  void SkipSpace() {
    while (pos_ < text_.size() && std::isspace(static_cast<unsigned char>(text_[pos_]))) ++pos_;
  }
  bool Literal(const char* word) {
    const std::string w = word;
    if (text_.compare(pos_, w.size(), w) != 0) return Fail("bad literal");
    pos_ += w.size();
    return true;
  }
  bool String(std::string* out) {
    if (text_[pos_] != '"') return Fail("expected string");
    ++pos_;
    while (pos_ < text_.size() && text_[pos_] != '"') {
      char c = text_[pos_++];
      if (static_cast<unsigned char>(c) < 0x20) return Fail("control character in string");
      if (c == '\\') {
        if (pos_ >= text_.size()) return Fail("bad escape");
        const char e = text_[pos_++];
        switch (e) {
          case 'n':
            c = '\n';
            break;
          case 't':
            c = '\t';
            break;
          case 'r':
            c = '\r';
            break;
          case '"':
          case '\\':
          case '/':
            c = e;
            break;
          case 'u':
            if (pos_ + 4 > text_.size()) return Fail("bad \\u escape");
            c = static_cast<char>(std::stoi(text_.substr(pos_, 4), nullptr, 16));
            pos_ += 4;
            break;
          default:
            return Fail("bad escape");
        }
      }
      *out += c;
    }
    if (pos_ >= text_.size()) return Fail("unterminated string");
    ++pos_;
    return true;
  }
  bool Value(Json* out) {
    SkipSpace();
    if (pos_ >= text_.size()) return Fail("unexpected end");
    const char c = text_[pos_];
    if (c == '{') {
      out->type = Json::Type::kObject;
      ++pos_;
      SkipSpace();
      if (text_[pos_] == '}') return ++pos_, true;
      while (true) {
        SkipSpace();
        std::string key;
        if (!String(&key)) return false;
        if (out->object.count(key)) return Fail("duplicate key " + key);
        SkipSpace();
        if (text_[pos_++] != ':') return Fail("expected ':'");
        if (!Value(&out->object[key])) return false;
        SkipSpace();
        if (text_[pos_] == ',') {
          ++pos_;
          continue;
        }
        if (text_[pos_] == '}') return ++pos_, true;
        return Fail("expected ',' or '}'");
      }
    }
    if (c == '[') {
      out->type = Json::Type::kArray;
      ++pos_;
      SkipSpace();
      if (text_[pos_] == ']') return ++pos_, true;
      while (true) {
        out->array.emplace_back();
        if (!Value(&out->array.back())) return false;
        SkipSpace();
        if (text_[pos_] == ',') {
          ++pos_;
          continue;
        }
        if (text_[pos_] == ']') return ++pos_, true;
        return Fail("expected ',' or ']'");
      }
    }
    if (c == '"') {
      out->type = Json::Type::kString;
      return String(&out->string);
    }
    if (c == 't' || c == 'f') {
      out->type = Json::Type::kBool;
      out->boolean = c == 't';
      return Literal(c == 't' ? "true" : "false");
    }
    if (c == 'n') return Literal("null");
    // Number (JSON grammar: -?digits[.digits][e[+-]digits]).
    const size_t start = pos_;
    if (text_[pos_] == '-') ++pos_;
    if (pos_ >= text_.size() || !std::isdigit(static_cast<unsigned char>(text_[pos_]))) {
      return Fail("bad number");
    }
    if (text_[pos_] == '0' && pos_ + 1 < text_.size() &&
        std::isdigit(static_cast<unsigned char>(text_[pos_ + 1]))) {
      return Fail("leading zero");
    }
    while (pos_ < text_.size() && (std::isdigit(static_cast<unsigned char>(text_[pos_])) ||
                                   std::strchr(".eE+-", text_[pos_]) != nullptr)) {
      ++pos_;
    }
    out->type = Json::Type::kNumber;
    size_t used = 0;
    out->number = std::stod(text_.substr(start, pos_ - start), &used);
    if (used != pos_ - start) return Fail("bad number");
    return true;
  }

  const std::string& text_;
  size_t pos_ = 0;
  std::string error_;
};

std::vector<Json> ParseLines(const std::string& output) {
  std::vector<Json> lines;
  std::istringstream in(output);
  std::string line;
  while (std::getline(in, line)) {
    Json j;
    JsonParser parser(line);
    EXPECT_TRUE(parser.Parse(&j)) << parser.error() << "\n" << line;
    lines.push_back(std::move(j));
  }
  return lines;
}

// ---------------------------------------------------------------------------

struct RunResult {
  int code = 0;
  std::string out, err;
};

RunResult RunTool(const std::vector<std::string>& args) {
  std::ostringstream out, err;
  RunResult r;
  r.code = RunUncertaintyCommand(args, out, err);
  r.out = out.str();
  r.err = err.str();
  return r;
}

// The output rounds to 10 significant digits.
void ExpectClose(double actual, double expected, double abs_floor = 1e-12) {
  EXPECT_NEAR(actual, expected, std::max(abs_floor, 1e-9 * std::abs(expected)));
}

void ExpectEstimate(const Json& j, const models::Gaussian2& g) {
  ASSERT_FALSE(j.is_null());
  ExpectClose(j["mean"][0].number, g.mean.x());
  ExpectClose(j["mean"][1].number, g.mean.y());
  ExpectClose(j["cov"][0][0].number, g.cov(0, 0));
  ExpectClose(j["cov"][0][1].number, g.cov(0, 1));
  ExpectClose(j["cov"][1][0].number, g.cov(1, 0));
  ExpectClose(j["cov"][1][1].number, g.cov(1, 1));
  const models::Ellipse e = models::ConfidenceEllipse(g.cov, 0.95);
  ExpectClose(j["ellipse95"]["semi_major_m"].number, e.semi_major);
  ExpectClose(j["ellipse95"]["semi_minor_m"].number, e.semi_minor);
  ExpectClose(j["ellipse95"]["angle_deg"].number, e.angle_rad * 180.0 / 3.14159265358979323846,
              1e-9);
}

std::string WriteTemp(const std::string& name, const std::string& text) {
  const std::string path = ::testing::TempDir() + name;
  std::ofstream(path) << text;
  return path;
}

TEST(UncertaintyArgsTest, ParsesEveryFlag) {
  const absl::StatusOr<UncertaintyArgs> a = ParseUncertaintyArgs(
      {"--config", "c.yaml", "--at", "4,0", "--at=6,-2", "--svg=out.svg", "--height", "1.2"});
  ASSERT_TRUE(a.ok()) << a.status();
  EXPECT_EQ(a->config_path, "c.yaml");
  ASSERT_EQ(a->positions.size(), 2u);
  EXPECT_EQ(a->positions[0], Eigen::Vector2d(4, 0));
  EXPECT_EQ(a->positions[1], Eigen::Vector2d(6, -2));
  EXPECT_EQ(a->svg_path, "out.svg");
  EXPECT_EQ(a->target_height_m, 1.2);
  EXPECT_FALSE(a->help);
  EXPECT_TRUE(ParseUncertaintyArgs({"--help"})->help);
}

TEST(UncertaintyArgsTest, ErrorsNameTheArgument) {
  struct Case {
    std::vector<std::string> args;
    std::string message_part;
  };
  const std::vector<Case> cases = {
      {{}, "--at: at least one position"},
      {{"--config", "c.yaml"}, "--at: at least one position"},
      {{"--at", "4;0"}, "--at \"4;0\""},
      {{"--at", "4,0,1"}, "--at \"4,0,1\""},
      {{"--at", "x,1"}, "--at \"x,1\""},
      {{"--at", "nan,1"}, "--at \"nan,1\""},
      {{"--at", "4,"}, "--at \"4,\""},
      {{"--at"}, "--at: missing value"},
      {{"--at", "4,0", "--svg"}, "--svg: missing value"},
      {{"--at", "4,0", "--config="}, "--config: missing value"},
      {{"--at", "4,0", "--frobnicate"}, "unknown flag \"--frobnicate\""},
      {{"--at", "4,0", "-v"}, "unknown flag \"-v\""},
      {{"4,0"}, "unexpected argument \"4,0\""},
      {{"--at", "4,0", "--height", "high"}, "--height \"high\""},
  };
  for (const Case& c : cases) {
    const absl::StatusOr<UncertaintyArgs> a = ParseUncertaintyArgs(c.args);
    ASSERT_FALSE(a.ok()) << c.message_part;
    EXPECT_EQ(a.status().code(), absl::StatusCode::kInvalidArgument);
    EXPECT_THAT(std::string(a.status().message()), HasSubstr(c.message_part));

    const RunResult r = RunTool(c.args);
    EXPECT_EQ(r.code, 2) << c.message_part;
    EXPECT_THAT(r.err, HasSubstr(c.message_part));
    EXPECT_THAT(r.out, IsEmpty());
  }
}

TEST(UncertaintyCommandTest, HelpPrintsUsage) {
  const RunResult r = RunTool({"--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, HasSubstr("Usage: tether uncertainty"));
  EXPECT_THAT(r.out, HasSubstr("--at X,Y"));
}

TEST(UncertaintyCommandTest, ConfigErrorsExitWithTwo) {
  const std::string path =
      WriteTemp("tools_test_bad.yaml", "camera:\n  hfov_deg: 300\nuwb: {spacing_m: -1}\n");
  const RunResult r = RunTool({"--config", path, "--at", "4,0"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("--config " + path));
  EXPECT_THAT(r.err, HasSubstr(path + ":2:13: camera.hfov_deg: must be in (0, 180)"));
  EXPECT_THAT(r.err, HasSubstr(path + ":3:18: uwb.spacing_m: must be > 0"));
  EXPECT_THAT(r.out, IsEmpty());
  std::remove(path.c_str());

  const RunResult missing = RunTool({"--config", "/nonexistent/x.yaml", "--at", "4,0"});
  EXPECT_EQ(missing.code, 2);
  EXPECT_THAT(missing.err, HasSubstr("/nonexistent/x.yaml"));
}

// The numbers in the JSON are those of the models called directly.
TEST(UncertaintyCommandTest, JsonMatchesDirectModelCalls) {
  const RunResult r = RunTool({"--at", "4,0", "--at", "6,-2"});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::vector<Json> lines = ParseLines(r.out);
  ASSERT_EQ(lines.size(), 2u);

  const config::TetherConfig config = config::DefaultConfig();
  const models::CameraConfig& cam = config.camera;
  const std::vector<Eigen::Vector2d> at = {{4, 0}, {6, -2}};
  for (size_t i = 0; i < at.size(); ++i) {
    SCOPED_TRACE(i);
    const Json& j = lines[i];
    const Eigen::Vector2d p = at[i];
    EXPECT_EQ(j["at"][0].number, p.x());
    EXPECT_EQ(j["at"][1].number, p.y());

    // Parameters: the defaults, d3 = 0.6 m.
    const Json& params = j["parameters"];
    EXPECT_EQ(params["uwb"]["d3_m"].number, 0.6);
    EXPECT_EQ(params["uwb"]["baseline_sigma_m"].number, 0.01);
    ASSERT_EQ(params["uwb"]["anchors"].array.size(), 2u);
    EXPECT_EQ(params["uwb"]["anchors"][0]["id"].string, "generic");
    EXPECT_EQ(params["uwb"]["anchors"][0]["y_m"].number, -0.3);
    EXPECT_EQ(params["uwb"]["anchors"][1]["sigma_m"].number, 0.05);
    ExpectClose(params["camera"]["fx"].number, cam.intrinsics.fx);
    ExpectClose(params["camera"]["hfov_deg"].number, 87.0);
    EXPECT_EQ(params["camera"]["baseline_m"].number, 0.095);
    EXPECT_EQ(params["camera"]["sigma_disparity_px"].number, 0.4);
    EXPECT_EQ(params["camera"]["sigma_col_px"].number, 3);
    EXPECT_EQ(params["camera"]["sigma_row_px"].number, 3);
    EXPECT_EQ(params["target_height_m"].number, 0);
    ExpectClose(params["k"].number, 2.4477468306808);

    // UWB: exact ranges, front solution.
    const double d1 = (p - config.uwb.anchors[0].p_RA).norm();
    const double d2 = (p - config.uwb.anchors[1].p_RA).norm();
    const absl::StatusOr<models::TwoAnchorFix> fix =
        models::SolveTwoAnchors(config.uwb, d1, d2, 0.05, 0.05);
    ASSERT_TRUE(fix.ok()) << fix.status();
    ExpectEstimate(j["uwb"], fix->front);
    EXPECT_EQ(j["uwb"]["solution"].string, "front");
    ExpectClose(j["uwb"]["ranges_m"][0].number, d1);
    ExpectClose(j["uwb"]["ranges_m"][1].number, d2);

    // Camera: project, then back-project with the pixel covariance.
    const Eigen::Vector3d p_C = cam.X_RC.inverse() * Eigen::Vector3d(p.x(), p.y(), 0.0);
    const absl::StatusOr<Eigen::Vector2d> pixel = models::ProjectToPixel(cam.intrinsics, p_C);
    ASSERT_TRUE(pixel.ok());
    models::PixelMeasurement m;
    m.pixel = *pixel;
    m.depth_m = p_C.z();
    m.pixel_cov = Eigen::Vector2d(9.0, 9.0).asDiagonal();
    const absl::StatusOr<models::CameraPoint> point = models::BackProject(cam, m);
    ASSERT_TRUE(point.ok()) << point.status();
    ExpectEstimate(j["camera"], point->ground_R);
    ExpectClose(j["camera"]["pixel"][0].number, pixel->x());
    ExpectClose(j["camera"]["pixel"][1].number, pixel->y());
    ExpectClose(j["camera"]["depth_m"].number, p_C.z());
    ExpectClose(j["camera"]["sigma_depth_m"].number, models::DepthSigma(cam, p_C.z()));
    EXPECT_FALSE(j.Has("camera_note"));

    // Fused (eq. 24-25).
    const models::Gaussian2 inputs[] = {fix->front, point->ground_R};
    const absl::StatusOr<models::Gaussian2> fused = models::Fuse(inputs);
    ASSERT_TRUE(fused.ok());
    ExpectEstimate(j["fused"], *fused);
    ASSERT_EQ(j["fused"]["from"].array.size(), 2u);
  }
  // Figure 12 (x = 0, z = 4 in the paper's camera frame): on the optical axis
  // the camera ellipse is radial (along x_R), the UWB one angular (along y_R)
  // and the fused one smaller than both in both directions.
  const Json& first = lines[0];
  EXPECT_NEAR(std::abs(first["camera"]["ellipse95"]["angle_deg"].number), 0.0, 1e-6);
  EXPECT_NEAR(std::abs(first["uwb"]["ellipse95"]["angle_deg"].number), 90.0, 1e-6);
  EXPECT_LT(first["fused"]["cov"][0][0].number, first["camera"]["cov"][0][0].number);
  EXPECT_LT(first["fused"]["cov"][1][1].number, first["uwb"]["cov"][1][1].number);
  EXPECT_LT(first["fused"]["cov"][0][0].number, first["uwb"]["cov"][0][0].number);
  EXPECT_LT(first["fused"]["cov"][1][1].number, first["camera"]["cov"][1][1].number);
}

TEST(UncertaintyCommandTest, OutOfViewHasNoCameraAndFusedIsUwb) {
  // (2, 5) is 68 deg to the left (HFOV/2 = 43.5 deg); (-3, 0) is behind; (0.2, 0) too close.
  const RunResult r = RunTool({"--at", "2,5", "--at", "-3,0", "--at", "0.2,0"});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::vector<Json> lines = ParseLines(r.out);
  ASSERT_EQ(lines.size(), 3u);
  for (const Json& j : lines) {
    EXPECT_TRUE(j.Has("camera"));
    EXPECT_TRUE(j["camera"].is_null());
    EXPECT_FALSE(j["camera_note"].string.empty());
    ASSERT_FALSE(j["uwb"].is_null());
    EXPECT_EQ(j["fused"]["mean"][0].number, j["uwb"]["mean"][0].number);
    EXPECT_EQ(j["fused"]["cov"][1][1].number, j["uwb"]["cov"][1][1].number);
    ASSERT_EQ(j["fused"]["from"].array.size(), 1u);
    EXPECT_EQ(j["fused"]["from"][0].string, "uwb");
  }
  EXPECT_THAT(lines[0]["camera_note"].string, HasSubstr("field of view"));
  EXPECT_THAT(lines[1]["camera_note"].string, HasSubstr("behind"));
  EXPECT_THAT(lines[2]["camera_note"].string, HasSubstr("depth"));
  // Behind the robot the UWB mirror solution is the right one.
  EXPECT_EQ(lines[1]["uwb"]["solution"].string, "back");
  ExpectClose(lines[1]["uwb"]["mean"][0].number, -3.0, 1e-9);
}

TEST(UncertaintyCommandTest, ConfigurationIsUsed) {
  // Three anchors and a camera turned 90 deg to the left, 1 m up, height given.
  const std::string path = WriteTemp("tools_test_config.yaml", R"(
uwb:
  anchors:
    - {id: a, x_m: 0, y_m: -0.4, sigma_m: 0.04}
    - {id: b, x_m: 0, y_m: 0.4, sigma_m: 0.04}
    - {id: c, x_m: -0.5, y_m: 0, sigma_m: 0.04}
camera:
  pose: {z_m: 1.0, yaw_deg: 90}
)");
  const RunResult r = RunTool({"--config", path, "--at", "0.5,4", "--at", "4,0"});
  ASSERT_EQ(r.code, 0) << r.err;
  const std::vector<Json> lines = ParseLines(r.out);
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_EQ(lines[0]["parameters"]["uwb"]["anchors"].array.size(), 3u);
  ExpectClose(lines[0]["parameters"]["uwb"]["d3_m"].number, 0.8);
  ExpectClose(lines[0]["parameters"]["camera"]["pose"]["yaw_deg"].number, 90.0);
  EXPECT_EQ(lines[0]["parameters"]["target_height_m"].number, 1.0);  // the camera's height
  EXPECT_EQ(lines[0]["uwb"]["solution"].string, "multi");
  ExpectClose(lines[0]["uwb"]["mean"][0].number, 0.5, 1e-6);
  ExpectClose(lines[0]["uwb"]["mean"][1].number, 4.0, 1e-6);
  ASSERT_FALSE(lines[0]["camera"].is_null()) << lines[0]["camera_note"].string;
  ExpectClose(lines[0]["camera"]["depth_m"].number, 4.0);
  ExpectClose(lines[0]["camera"]["pixel"][1].number, 240.0);  // level with the camera
  EXPECT_TRUE(lines[1]["camera"].is_null());  // straight ahead is 90 deg off the camera's axis

  // --height moves the point in the image, not on the ground.
  const RunResult high = RunTool({"--config", path, "--at", "0.5,4", "--height", "1.5"});
  ASSERT_EQ(high.code, 0) << high.err;
  const std::vector<Json> h = ParseLines(high.out);
  ASSERT_EQ(h.size(), 1u);
  EXPECT_LT(h[0]["camera"]["pixel"][1].number, 240.0);  // above the principal point
  ExpectClose(h[0]["camera"]["mean"][0].number, 0.5, 1e-6);
  std::remove(path.c_str());
}

TEST(UncertaintyCommandTest, DistortedCameraUsesTheDistortionModel) {
  const std::string path = WriteTemp("tools_test_distorted.yaml",
                                     "camera:\n  distortion: {k1: -0.08, k2: 0.01, p1: 0.001}\n");
  const RunResult r0 = RunTool({"--config", path, "--at", "5,2"});
  ASSERT_EQ(r0.code, 0) << r0.err;
  const std::vector<Json> lines = ParseLines(r0.out);
  ASSERT_EQ(lines.size(), 1u);
  ASSERT_FALSE(lines[0]["camera"].is_null()) << lines[0]["camera_note"].string;

  const absl::StatusOr<config::TetherConfig> config = config::LoadConfigFile(path);
  ASSERT_TRUE(config.ok()) << config.status();
  const PositionPrediction p = PredictPosition(*config, Eigen::Vector2d(5, 2), 0.0);
  ASSERT_TRUE(p.camera.has_value()) << p.camera_note;
  const Eigen::Vector3d p_C = config->camera.X_RC.inverse() * Eigen::Vector3d(5, 2, 0);
  const absl::StatusOr<Eigen::Vector2d> pixel =
      models::ProjectToPixel(config->camera.intrinsics, p_C);
  ASSERT_TRUE(pixel.ok());
  ExpectClose(lines[0]["camera"]["pixel"][0].number, pixel->x());
  EXPECT_NEAR(p.camera->estimate.gaussian.mean.x(), 5.0, 1e-6);
  EXPECT_NEAR(p.camera->estimate.gaussian.mean.y(), 2.0, 1e-6);
  ExpectEstimate(lines[0]["camera"], p.camera->estimate.gaussian);
  std::remove(path.c_str());
}

size_t Count(const std::string& text, const std::string& what) {
  size_t n = 0;
  for (size_t pos = text.find(what); pos != std::string::npos; pos = text.find(what, pos + 1)) ++n;
  return n;
}

TEST(UncertaintySvgTest, WritesThreeEllipsesPerPosition) {
  const std::string path = ::testing::TempDir() + "tools_test.svg";
  std::remove(path.c_str());
  const RunResult r = RunTool({"--at", "4,0", "--at", "6,2", "--svg", path});
  ASSERT_EQ(r.code, 0) << r.err;
  std::ifstream in(path);
  ASSERT_TRUE(in.good()) << path;
  std::stringstream buffer;
  buffer << in.rdbuf();
  const std::string svg = buffer.str();
  EXPECT_EQ(svg.rfind("<?xml", 0), 0u);
  EXPECT_THAT(svg, HasSubstr("<svg xmlns=\"http://www.w3.org/2000/svg\""));
  EXPECT_EQ(svg.substr(svg.size() - 7), "</svg>\n");
  for (int i = 0; i < 2; ++i) {
    for (const char* kind : {"uwb", "camera", "fused"}) {
      const std::string tag = std::string("<ellipse class=\"") + kind + "\" data-position=\"" +
                              std::to_string(i) + "\"";
      // Once in the overview, once in the position's zoomed panel.
      EXPECT_EQ(Count(svg, tag), 2u) << tag;
    }
  }
  EXPECT_EQ(Count(svg, "<ellipse "), 12u);
  EXPECT_EQ(Count(svg, "class=\"anchor\""), 2u);
  EXPECT_EQ(Count(svg, "class=\"fov\""), 1u);
  EXPECT_THAT(svg, HasSubstr("class=\"legend\""));
  EXPECT_THAT(svg, Not(HasSubstr("nan")));
  EXPECT_THAT(svg, Not(HasSubstr("inf")));
  // Every element that opens is closed (a cheap well-formedness check).
  EXPECT_EQ(Count(svg, "<g"), Count(svg, "</g>"));
  EXPECT_EQ(Count(svg, "<text"), Count(svg, "</text>"));
  std::remove(path.c_str());
}

TEST(UncertaintySvgTest, UnwritableFileFails) {
  const RunResult r = RunTool({"--at", "4,0", "--svg", "/nonexistent-dir/x.svg"});
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("--svg /nonexistent-dir/x.svg"));
}

TEST(JsonWriterTest, WritesValidJson) {
  JsonWriter w;
  w.BeginObject();
  w.Key("a").Number(0.1);
  w.Key("b").BeginArray().Number(1).Number(-0.0).Number(NAN).Number(1e-300).EndArray();
  w.Key("s").String("quote\" backslash\\ newline\n tab\t \x01");
  w.Key("o").BeginObject().Key("t").Bool(true).Key("n").Null().EndObject();
  w.Key("i").Int(-42);
  w.EndObject();
  EXPECT_EQ(w.str(),
            "{\"a\":0.1,\"b\":[1,0,null,1e-300],\"s\":\"quote\\\" backslash\\\\ newline\\n "
            "tab\\t \\u0001\","
            "\"o\":{\"t\":true,\"n\":null},\"i\":-42}");
  Json j;
  JsonParser parser(w.str());
  ASSERT_TRUE(parser.Parse(&j)) << parser.error();
  EXPECT_EQ(j["s"].string, "quote\" backslash\\ newline\n tab\t \x01");
  EXPECT_EQ(FormatNumber(2.0 / 3.0), "0.6666666667");
  EXPECT_EQ(FormatNumber(1234567.0), "1234567");
}

}  // namespace
}  // namespace tether::tools
