// The intrinsics file: a YAML (or JSON) mapping read against a fixed schema,
// every problem collected with its line and column. yaml-cpp throws on syntax
// errors; the throws are caught here and never leave this file.

#include "server/camera_input/intrinsics.h"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <optional>
#include <sstream>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "server/config/yaml_describe.h"
#include "yaml-cpp/yaml.h"

namespace tether::camera_input {
namespace {

class Problems {
 public:
  explicit Problems(std::string file) : file_(std::move(file)) {}
  void Add(const YAML::Mark& mark, const std::string& key, const std::string& message) {
    std::string where = file_;
    if (!mark.is_null() && mark.line >= 0) {
      absl::StrAppend(&where, ":", mark.line + 1, ":", mark.column + 1);
    }
    lines_.push_back(absl::StrCat(where, ": ", key.empty() ? "" : key + ": ", message));
  }
  bool empty() const { return lines_.empty(); }
  absl::Status ToStatus() const { return absl::InvalidArgumentError(absl::StrJoin(lines_, "\n")); }

 private:
  std::string file_;
  std::vector<std::string> lines_;
};

// A finite number written as a plain scalar (a quoted "5" is a string).
std::optional<double> ReadNumber(Problems& p, const YAML::Node& node, const std::string& key) {
  double v = 0.0;
  if (!node.IsScalar() || node.Tag() == "!" || !absl::SimpleAtod(node.Scalar(), &v)) {
    p.Add(node.Mark(), key,
          absl::StrCat("expected a number, got ", config::DescribeYamlNode(node)));
    return std::nullopt;
  }
  if (!std::isfinite(v)) {
    p.Add(node.Mark(), key,
          absl::StrCat("must be a finite number, got ", config::DescribeYamlNode(node)));
    return std::nullopt;
  }
  return v;
}

std::optional<double> ReadPositive(Problems& p, const YAML::Node& node, const std::string& key) {
  std::optional<double> v = ReadNumber(p, node, key);
  if (v && *v <= 0.0) {
    p.Add(node.Mark(), key, absl::StrCat("must be > 0, got ", node.Scalar()));
    return std::nullopt;
  }
  return v;
}

std::optional<int> ReadSize(Problems& p, const YAML::Node& node, const std::string& key) {
  std::optional<double> v = ReadNumber(p, node, key);
  if (!v) return std::nullopt;
  if (*v < 1.0 || *v > 100000.0 || std::floor(*v) != *v) {
    p.Add(node.Mark(), key, absl::StrCat("must be a positive integer [px], got ", node.Scalar()));
    return std::nullopt;
  }
  return static_cast<int>(*v);
}

void ReadDistortion(Problems& p, const YAML::Node& node, models::Distortion* d) {
  // OpenCV's order.
  const char* names[] = {"k1", "k2", "p1", "p2", "k3"};
  double* fields[] = {&d->k1, &d->k2, &d->p1, &d->p2, &d->k3};
  if (node.IsNull()) return;  // "distortion:" with nothing: none
  if (node.IsSequence()) {
    if (node.size() != 4 && node.size() != 5) {
      p.Add(node.Mark(), "distortion",
            absl::StrCat("expected [k1, k2, p1, p2, k3] (4 or 5 numbers), got ", node.size()));
      return;
    }
    for (size_t i = 0; i < node.size(); ++i) {
      if (std::optional<double> v =
              ReadNumber(p, node[i], absl::StrCat("distortion[", i, "]"))) {
        *fields[i] = *v;
      }
    }
    return;
  }
  if (!node.IsMap()) {
    p.Add(node.Mark(), "distortion",
          absl::StrCat("expected a mapping {k1, k2, p1, p2, k3} or a list, got ",
                       config::DescribeYamlNode(node)));
    return;
  }
  for (const auto& kv : node) {
    const std::string key = kv.first.Scalar();
    bool known = false;
    for (int i = 0; i < 5; ++i) {
      if (key == names[i]) {
        known = true;
        if (std::optional<double> v = ReadNumber(p, kv.second, "distortion." + key)) {
          *fields[i] = *v;
        }
      }
    }
    if (!known) {
      p.Add(kv.first.Mark(), "distortion." + key, "unknown key (known: k1, k2, p1, p2, k3)");
    }
  }
}

}  // namespace

absl::StatusOr<SequenceIntrinsics> ParseIntrinsics(const std::string& text,
                                                   const std::string& file_name,
                                                   bool require_depth_scale) {
  Problems problems(file_name);
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    problems.Add(e.mark, "", absl::StrCat("not valid YAML or JSON: ", e.msg));
    return problems.ToStatus();
  }
  if (!root.IsMap()) {
    problems.Add(root.Mark(), "",
                 absl::StrCat("expected a mapping with fx, fy, cx, cy, width, height, "
                              "depth_scale, got ",
                              config::DescribeYamlNode(root)));
    return problems.ToStatus();
  }

  std::optional<int> width, height;
  std::optional<double> fx, fy, cx, cy, depth_scale;
  models::Distortion distortion;
  std::map<std::string, YAML::Mark> marks;
  for (const auto& kv : root) {
    const std::string key = kv.first.Scalar();
    const YAML::Node& v = kv.second;
    marks[key] = v.Mark();
    if (key == "width") {
      width = ReadSize(problems, v, key);
    } else if (key == "height") {
      height = ReadSize(problems, v, key);
    } else if (key == "fx") {
      fx = ReadPositive(problems, v, key);
    } else if (key == "fy") {
      fy = ReadPositive(problems, v, key);
    } else if (key == "cx") {
      cx = ReadNumber(problems, v, key);
    } else if (key == "cy") {
      cy = ReadNumber(problems, v, key);
    } else if (key == "depth_scale") {
      depth_scale = ReadPositive(problems, v, key);
    } else if (key == "distortion") {
      ReadDistortion(problems, v, &distortion);
    } else {
      problems.Add(kv.first.Mark(), key,
                   "unknown key (known: width, height, fx, fy, cx, cy, depth_scale, distortion)");
    }
  }
  // Missing fields (named one by one) and the principal point in the image.
  const struct {
    const char* key;
    bool present;
  } required[] = {{"width", marks.count("width") > 0},   {"height", marks.count("height") > 0},
                  {"fx", marks.count("fx") > 0},         {"fy", marks.count("fy") > 0},
                  {"cx", marks.count("cx") > 0},         {"cy", marks.count("cy") > 0},
                  {"depth_scale", marks.count("depth_scale") > 0 || !require_depth_scale}};
  for (const auto& r : required) {
    if (!r.present) {
      problems.Add(YAML::Mark::null_mark(), r.key,
                   "missing (required: width, height, fx, fy, cx, cy, depth_scale)");
    }
  }
  if (cx && width && (*cx < 0.0 || *cx > *width)) {
    problems.Add(marks["cx"], "cx",
                 absl::StrCat("must be inside the image, in [0, width = ", *width, "], got ", *cx));
  }
  if (cy && height && (*cy < 0.0 || *cy > *height)) {
    problems.Add(marks["cy"], "cy",
                 absl::StrCat("must be inside the image, in [0, height = ", *height, "], got ",
                              *cy));
  }
  if (!problems.empty()) return problems.ToStatus();

  SequenceIntrinsics out;
  out.intrinsics.width = *width;
  out.intrinsics.height = *height;
  out.intrinsics.fx = *fx;
  out.intrinsics.fy = *fy;
  out.intrinsics.cx = *cx;
  out.intrinsics.cy = *cy;
  out.intrinsics.distortion = distortion;
  out.depth_scale = depth_scale.value_or(1000.0);
  out.file = file_name;
  return out;
}

absl::StatusOr<SequenceIntrinsics> LoadIntrinsicsFile(const std::string& path,
                                                      bool require_depth_scale) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat(path, ": cannot open the intrinsics file: ", std::strerror(errno)));
  }
  std::ostringstream text;
  text << in.rdbuf();
  return ParseIntrinsics(text.str(), path, require_depth_scale);
}

std::string FormatIntrinsics(const SequenceIntrinsics& k) {
  const models::Intrinsics& i = k.intrinsics;
  std::ostringstream out;
  out.precision(17);
  out << "# Camera intrinsics of the colour image (docs/camera-input.md).\n"
      << "width: " << i.width << "\nheight: " << i.height << "\nfx: " << i.fx << "\nfy: " << i.fy
      << "\ncx: " << i.cx << "\ncy: " << i.cy << "\ndepth_scale: " << k.depth_scale << "\n";
  if (!i.distortion.IsZero()) {
    const models::Distortion& d = i.distortion;
    out << "distortion: {k1: " << d.k1 << ", k2: " << d.k2 << ", p1: " << d.p1
        << ", p2: " << d.p2 << ", k3: " << d.k3 << "}\n";
  }
  return out.str();
}

absl::Status ApplyIntrinsics(const models::Intrinsics& k, models::CameraConfig* camera) {
  const models::Distortion& d = k.distortion;
  const bool finite = std::isfinite(k.fx) && std::isfinite(k.fy) && std::isfinite(k.cx) &&
                      std::isfinite(k.cy) && std::isfinite(d.k1) && std::isfinite(d.k2) &&
                      std::isfinite(d.k3) && std::isfinite(d.p1) && std::isfinite(d.p2);
  if (k.width <= 0 || k.height <= 0 || !(k.fx > 0.0) || !(k.fy > 0.0) || !finite) {
    return absl::InvalidArgumentError(absl::StrCat(
        "camera intrinsics not usable: ", k.width, "x", k.height, " px, fx ", k.fx, ", fy ", k.fy,
        ", cx ", k.cx, ", cy ", k.cy, " (need a positive size and focal lengths, finite values)"));
  }
  camera->intrinsics = k;
  return absl::OkStatus();
}

}  // namespace tether::camera_input
