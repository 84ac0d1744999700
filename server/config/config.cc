// Configuration reader: walks the YAML tree once against a fixed schema,
// collecting every problem with its line, column and key path.
//
// yaml-cpp reports syntax errors by throwing; the throws are caught here and
// never leave this file.

#include "server/config/config.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <map>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>
#include <type_traits>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "server/config/yaml_describe.h"
#include "yaml-cpp/eventhandler.h"
#include "yaml-cpp/yaml.h"

namespace tether::config {

TetherConfig DefaultConfig() { return TetherConfig{}; }

bool LoadToolConfig(const std::string& tool, const std::string& path, std::ostream& err,
                    TetherConfig* out) {
  if (path.empty()) {
    *out = DefaultConfig();
    return true;
  }
  absl::StatusOr<TetherConfig> loaded = LoadConfigFile(path);
  if (!loaded.ok()) {
    err << tool << ": --config " << path << ": ";
    if (absl::IsInvalidArgument(loaded.status())) {
      err << "the configuration has problems:\n" << loaded.status().message() << "\n";
    } else {
      err << loaded.status().message() << "\n";
    }
    return false;
  }
  *out = *std::move(loaded);
  return true;
}

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDegToRad = kPi / 180.0;

// ---------------------------------------------------------------------------
// Problem collection.

class Context {
 public:
  explicit Context(std::vector<ConfigProblem>* problems) : problems_(problems) {}

  void Add(const YAML::Mark& mark, const std::string& path, std::string message) {
    ConfigProblem p;
    if (!mark.is_null() && mark.line >= 0) {
      p.line = mark.line + 1;
      p.column = mark.column + 1;
    }
    p.path = path;
    p.message = std::move(message);
    problems_->push_back(std::move(p));
  }

  // Where the value at `path` was written (null mark when it was not given).
  void Remember(const std::string& path, const YAML::Mark& mark) { marks_[path] = mark; }
  bool Given(const std::string& path) const { return marks_.count(path) > 0; }
  YAML::Mark MarkOf(const std::string& path) const {
    auto it = marks_.find(path);
    return it == marks_.end() ? YAML::Mark::null_mark() : it->second;
  }
  // The mark of `path`, else of its closest given ancestor.
  YAML::Mark NearestMark(std::string path) const {
    while (true) {
      auto it = marks_.find(path);
      if (it != marks_.end()) return it->second;
      if (path.empty()) return YAML::Mark::null_mark();
      const size_t cut = path.find_last_of(".[");
      path = cut == std::string::npos ? "" : path.substr(0, cut);
    }
  }

 private:
  std::vector<ConfigProblem>* problems_;
  std::map<std::string, YAML::Mark> marks_;
};

std::string Join(const std::string& path, const std::string& key) {
  return path.empty() ? key : absl::StrCat(path, ".", key);
}
std::string Index(const std::string& path, size_t i) { return absl::StrCat(path, "[", i, "]"); }

// A scalar written with quotes ('1.5' or "1.5") is a string, not a number.
bool IsPlainScalar(const YAML::Node& node) { return node.IsScalar() && node.Tag() != "!"; }

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      const size_t substitution = diagonal + (a[i - 1] == b[j - 1] ? 0 : 1);
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, substitution});
      diagonal = above;
    }
  }
  return row[b.size()];
}

// ---------------------------------------------------------------------------
// Value readers.

// An allowed interval for a number.
struct Range {
  std::optional<double> lo, hi;
  bool lo_open = false, hi_open = false;

  static Range Any() { return {}; }
  static Range Positive() { return {0.0, std::nullopt, true, false}; }
  static Range NonNegative() { return {0.0, std::nullopt, false, false}; }
  static Range AtLeast(double lo) { return {lo, std::nullopt, false, false}; }
  static Range Open(double lo, double hi) { return {lo, hi, true, true}; }
  static Range Closed(double lo, double hi) { return {lo, hi, false, false}; }

  // Empty when `v` is allowed, else "must be ..., got v".
  std::string Check(double v) const {
    const bool lo_ok = !lo || (lo_open ? v > *lo : v >= *lo);
    const bool hi_ok = !hi || (hi_open ? v < *hi : v <= *hi);
    if (lo_ok && hi_ok) return "";
    if (lo && hi) {
      return absl::StrCat("must be in ", lo_open ? "(" : "[", Text(*lo), ", ", Text(*hi),
                          hi_open ? ")" : "]", ", got ", Text(v));
    }
    if (lo) return absl::StrCat("must be ", lo_open ? "> " : ">= ", Text(*lo), ", got ", Text(v));
    return absl::StrCat("must be ", hi_open ? "< " : "<= ", Text(*hi), ", got ", Text(v));
  }

  // All the digits a double carries: StrCat's six would write 1000000 as
  // 1e+06 and 2000001 as 2e+06, which the user never typed.
  static std::string Text(double v) { return absl::StrFormat("%.15g", v); }
};

bool ReadDouble(Context& ctx, const YAML::Node& node, const std::string& path, double* out) {
  if (!IsPlainScalar(node)) {
    ctx.Add(node.Mark(), path,
            absl::StrCat("expected a number, got ", node.IsScalar() ? "the string " : "",
                         DescribeYamlNode(node)));
    return false;
  }
  double value = 0.0;
  if (!absl::SimpleAtod(node.Scalar(), &value)) {
    // YAML spells infinities and NaN as .inf / .nan.
    if (!YAML::convert<double>::decode(node, value)) {
      ctx.Add(node.Mark(), path, absl::StrCat("expected a number, got ", DescribeYamlNode(node)));
      return false;
    }
  }
  if (!std::isfinite(value)) {
    ctx.Add(node.Mark(), path,
            absl::StrCat("must be a finite number, got ", DescribeYamlNode(node)));
    return false;
  }
  *out = value;
  return true;
}

template <typename Int>
bool ReadInteger(Context& ctx, const YAML::Node& node, const std::string& path, Int* out) {
  Int value{};
  if (!IsPlainScalar(node) || !absl::SimpleAtoi(node.Scalar(), &value)) {
    double as_double = 0.0;
    if (IsPlainScalar(node) && absl::SimpleAtod(node.Scalar(), &as_double) &&
        std::isfinite(as_double) && as_double == std::floor(as_double) &&
        !(std::is_unsigned<Int>::value && as_double < 0)) {
      ctx.Add(node.Mark(), path,
              absl::StrCat("must be in [", std::numeric_limits<Int>::min(), ", ",
                           std::numeric_limits<Int>::max(), "], got ", node.Scalar()));
      return false;
    }
    ctx.Add(node.Mark(), path,
            absl::StrCat("expected an integer", std::is_unsigned<Int>::value ? " >= 0" : "",
                         ", got ", node.IsScalar() && !IsPlainScalar(node) ? "the string " : "",
                         DescribeYamlNode(node)));
    return false;
  }
  *out = value;
  return true;
}

bool CheckRange(Context& ctx, const YAML::Node& node, const std::string& path, double value,
                const Range& range) {
  const std::string message = range.Check(value);
  if (message.empty()) return true;
  ctx.Add(node.Mark(), path, message);
  return false;
}

// A handler reads one key's value; `path` is the key's full path.
using Handler = std::function<void(const YAML::Node& value, const std::string& path)>;

struct Field {
  std::string key;
  Handler handle;
  bool required = false;
};

Handler Number(Context& ctx, double* out, Range range = Range::Any()) {
  return [&ctx, out, range](const YAML::Node& node, const std::string& path) {
    double v = 0.0;
    if (ReadDouble(ctx, node, path, &v) && CheckRange(ctx, node, path, v, range)) *out = v;
  };
}

// A number written in one unit and stored in a larger one: *out = value /
// per_unit (milliseconds in the file, seconds in the struct: per_unit 1000).
// The range applies to the value as written.
Handler NumberPer(Context& ctx, double* out, double per_unit, Range range) {
  return [&ctx, out, per_unit, range](const YAML::Node& node, const std::string& path) {
    double v = 0.0;
    if (ReadDouble(ctx, node, path, &v) && CheckRange(ctx, node, path, v, range)) {
      *out = v / per_unit;
    }
  };
}

// true or false (YAML 1.2 spellings only: a typo such as "ture" is an error,
// not a silent false).
Handler Boolean(Context& ctx, bool* out) {
  return [&ctx, out](const YAML::Node& node, const std::string& path) {
    const std::string v = node.IsScalar() ? node.Scalar() : "";
    if (node.IsScalar() && (v == "true" || v == "false")) {
      *out = v == "true";
      return;
    }
    ctx.Add(node.Mark(), path,
            absl::StrCat("expected true or false, got ", DescribeYamlNode(node)));
  };
}

// A number that may also be null (written as `~`, `null` or nothing) = not set.
Handler OptionalNumber(Context& ctx, std::optional<double>* out, Range range = Range::Any()) {
  return [&ctx, out, range](const YAML::Node& node, const std::string& path) {
    if (node.IsNull()) {
      *out = std::nullopt;
      return;
    }
    double v = 0.0;
    if (ReadDouble(ctx, node, path, &v) && CheckRange(ctx, node, path, v, range)) *out = v;
  };
}

// A number in `unit_seconds` units stored as a Duration. A finite number too
// large for a Duration (about 292 years) would become an infinite one.
Handler DurationIn(Context& ctx, absl::Duration* out, absl::Duration unit, Range range) {
  return [&ctx, out, unit, range](const YAML::Node& node, const std::string& path) {
    double v = 0.0;
    if (!ReadDouble(ctx, node, path, &v) || !CheckRange(ctx, node, path, v, range)) return;
    const absl::Duration d = v * unit;
    if (d == absl::InfiniteDuration() || d == -absl::InfiniteDuration()) {
      ctx.Add(node.Mark(), path, absl::StrCat("too large for a duration, got ", node.Scalar()));
      return;
    }
    *out = d;
  };
}

template <typename Int>
Handler Integer(Context& ctx, Int* out, Range range = Range::Any()) {
  return [&ctx, out, range](const YAML::Node& node, const std::string& path) {
    Int v{};
    if (ReadInteger(ctx, node, path, &v) &&
        CheckRange(ctx, node, path, static_cast<double>(v), range)) {
      *out = v;
    }
  };
}

// A serial baud rate termios can set (server/drivers/serial_port.cc).
Handler StandardBaud(Context& ctx, int* out) {
  return [&ctx, out](const YAML::Node& node, const std::string& path) {
    static constexpr int kRates[] = {1200,  2400,   4800,   9600,   19200, 38400,
                                     57600, 115200, 230400, 460800, 921600};
    int v = 0;
    if (!ReadInteger(ctx, node, path, &v)) return;
    for (int rate : kRates) {
      if (rate == v) {
        *out = v;
        return;
      }
    }
    ctx.Add(node.Mark(), path,
            absl::StrCat("must be a standard rate (1200, 2400, 4800, 9600, 19200, 38400, 57600, "
                         "115200, 230400, 460800, 921600), got ", v));
  };
}

Handler String(Context& ctx, std::string* out, bool allow_empty) {
  return [&ctx, out, allow_empty](const YAML::Node& node, const std::string& path) {
    if (node.IsNull() && allow_empty) {
      out->clear();
      return;
    }
    if (!node.IsScalar()) {
      ctx.Add(node.Mark(), path, absl::StrCat("expected a string, got ", DescribeYamlNode(node)));
      return;
    }
    if (node.Scalar().empty() && !allow_empty) {
      ctx.Add(node.Mark(), path, "must not be empty");
      return;
    }
    *out = node.Scalar();
  };
}

template <typename E>
Handler Enum(Context& ctx, E* out, std::vector<std::pair<std::string, E>> values) {
  return [&ctx, out, values](const YAML::Node& node, const std::string& path) {
    std::vector<std::string> names;
    for (const auto& [name, value] : values) {
      if (node.IsScalar() && node.Scalar() == name) {
        *out = value;
        return;
      }
      names.push_back(name);
    }
    ctx.Add(node.Mark(), path,
            absl::StrCat("expected one of ", absl::StrJoin(names, ", "), "; got ",
                         DescribeYamlNode(node)));
  };
}

std::string UnknownKeyMessage(const std::string& key, const std::vector<Field>& fields) {
  std::string best;
  size_t best_distance = std::numeric_limits<size_t>::max();
  std::vector<std::string> known;
  for (const Field& f : fields) {
    known.push_back(f.key);
    const size_t d = EditDistance(key, f.key);
    if (d < best_distance) {
      best_distance = d;
      best = f.key;
    }
  }
  const size_t limit = std::max<size_t>(2, std::min(key.size(), best.size()) / 3);
  if (!best.empty() && best_distance <= limit && best_distance < key.size()) {
    return absl::StrCat("unknown key \"", key, "\"; did you mean \"", best, "\"?");
  }
  return absl::StrCat("unknown key \"", key, "\"; known keys here: ", absl::StrJoin(known, ", "));
}

// Reads a mapping against `fields`: unknown keys (with a suggestion), duplicate
// keys and missing required keys are problems. A null node (a key written
// with nothing after it) counts as an empty mapping. Returns false when `node`
// is not a mapping.
bool ReadMap(Context& ctx, const YAML::Node& node, const std::string& path,
             const std::vector<Field>& fields) {
  std::set<std::string> seen;
  if (!node.IsNull()) {
    if (!node.IsMap()) {
      ctx.Add(node.Mark(), path, absl::StrCat("expected a mapping, got ", DescribeYamlNode(node)));
      return false;
    }
    for (auto it = node.begin(); it != node.end(); ++it) {
      const YAML::Node key = it->first;
      const YAML::Node value = it->second;
      if (!key.IsScalar()) {
        ctx.Add(key.Mark(), path,
                absl::StrCat("expected a plain key, got ", DescribeYamlNode(key)));
        continue;
      }
      const std::string& name = key.Scalar();
      const std::string child = Join(path, name);
      auto field = std::find_if(fields.begin(), fields.end(),
                                [&name](const Field& f) { return f.key == name; });
      if (field == fields.end()) {
        ctx.Add(key.Mark(), child, UnknownKeyMessage(name, fields));
        continue;
      }
      if (!seen.insert(name).second) {
        ctx.Add(key.Mark(), child, "duplicate key (already given above)");
        continue;
      }
      ctx.Remember(child, value.Mark());
      field->handle(value, child);
    }
  }
  for (const Field& f : fields) {
    if (f.required && seen.count(f.key) == 0) {
      ctx.Add(node.Mark(), Join(path, f.key), absl::StrCat("missing required key \"", f.key, "\""));
    }
  }
  return true;
}

// Calls `element` for each item of a sequence; false if `node` is not one.
bool ReadSequence(Context& ctx, const YAML::Node& node, const std::string& path,
                  const std::function<void(const YAML::Node&, const std::string&)>& element) {
  if (!node.IsSequence()) {
    ctx.Add(node.Mark(), path, absl::StrCat("expected a sequence, got ", DescribeYamlNode(node)));
    return false;
  }
  for (size_t i = 0; i < node.size(); ++i) {
    const std::string child = Index(path, i);
    ctx.Remember(child, node[i].Mark());
    element(node[i], child);
  }
  return true;
}

// ---------------------------------------------------------------------------
// Sections.

void ReadOffset(Context& ctx, const YAML::Node& node, const std::string& path,
                models::RangeOffsetModel* out) {
  models::RangeOffsetModel offset;
  ReadMap(ctx, node, path,
          {{"polynomial",
            [&](const YAML::Node& n, const std::string& p) {
              ReadSequence(ctx, n, p, [&](const YAML::Node& c, const std::string& cp) {
                double v = 0.0;
                if (ReadDouble(ctx, c, cp, &v)) offset.polynomial.push_back(v);
              });
            }},
           {"table", [&](const YAML::Node& n, const std::string& p) {
              ReadSequence(ctx, n, p, [&](const YAML::Node& row, const std::string& rp) {
                if (!row.IsSequence() || row.size() != 2) {
                  ctx.Add(row.Mark(), rp,
                          absl::StrCat("expected a pair [measured_distance_m, offset_m], got ",
                                       row.IsSequence() ? absl::StrCat("a sequence of ", row.size())
                                                        : DescribeYamlNode(row)));
                  return;
                }
                double d = 0.0, off = 0.0;
                const bool ok_d = ReadDouble(ctx, row[0], Index(rp, 0), &d) &&
                                  CheckRange(ctx, row[0], Index(rp, 0), d, Range::NonNegative());
                const bool ok_off = ReadDouble(ctx, row[1], Index(rp, 1), &off);
                if (!ok_d || !ok_off) return;
                if (!offset.table.empty() && d <= offset.table.back().first) {
                  ctx.Add(row[0].Mark(), Index(rp, 0),
                          absl::StrCat("table rows must be sorted by strictly increasing "
                                       "distance; ",
                                       d, " follows ", offset.table.back().first));
                  return;
                }
                offset.table.emplace_back(d, off);
              });
            }}});
  if (ctx.Given(Join(path, "polynomial")) && ctx.Given(Join(path, "table"))) {
    ctx.Add(ctx.MarkOf(Join(path, "table")), Join(path, "table"),
            "give either polynomial or table, not both");
  }
  *out = std::move(offset);
}

void ReadAnchor(Context& ctx, const YAML::Node& node, const std::string& path,
                models::UwbAnchor* out) {
  ReadMap(ctx, node, path,
          {{"id", String(ctx, &out->id, /*allow_empty=*/false), true},
           {"x_m", Number(ctx, &out->p_RA.x()), true},
           {"y_m", Number(ctx, &out->p_RA.y()), true},
           {"sigma_m", Number(ctx, &out->sigma_m, Range::Positive())},
           {"offset", [&](const YAML::Node& n, const std::string& p) {
              ReadOffset(ctx, n, p, &out->offset);
            }}});
}

void ReadUwb(Context& ctx, const YAML::Node& node, const std::string& path,
             models::UwbConfig* out) {
  std::optional<double> spacing_m;
  std::vector<models::UwbAnchor> anchors;
  bool anchors_readable = false;  // `anchors` was a sequence
  models::ObstructionRule& rule = out->obstruction;
  ReadMap(ctx, node, path,
          {{"baseline_sigma_m", Number(ctx, &out->baseline_sigma_m, Range::NonNegative())},
           {"infeasibility_tolerance_sigma",
            Number(ctx, &out->infeasibility_tolerance_sigma, Range::NonNegative())},
           {"range_circle_curvature", Boolean(ctx, &out->range_circle_curvature)},
           {"spacing_m", OptionalNumber(ctx, &spacing_m, Range::Positive())},
           {"anchors",
            [&](const YAML::Node& n, const std::string& p) {
              anchors_readable =
                  ReadSequence(ctx, n, p, [&](const YAML::Node& a, const std::string& ap) {
                    anchors.emplace_back();
                    ReadAnchor(ctx, a, ap, &anchors.back());
                  });
            }},
           {"obstruction", [&](const YAML::Node& n, const std::string& p) {
              ReadMap(ctx, n, p,
                      {{"max_power_gap_db",
                        OptionalNumber(ctx, &rule.max_power_gap_db, Range::NonNegative())},
                       {"min_first_path_power_dbm",
                        OptionalNumber(ctx, &rule.min_first_path_power_dbm)},
                       {"max_cir_rise_time_ns",
                        OptionalNumber(ctx, &rule.max_cir_rise_time_ns, Range::Positive())},
                       {"policy", Enum(ctx, &rule.policy,
                                       {{"drop", models::ObstructionPolicy::kDrop},
                                        {"inflate", models::ObstructionPolicy::kInflate}})},
                       {"inflate_factor", Number(ctx, &rule.inflate_factor, Range::AtLeast(1.0))},
                       {"nlos_bias_m", Number(ctx, &rule.nlos_bias_m, Range::AtLeast(0.0))},
                       {"nlos_bias_sigma_m",
                        Number(ctx, &rule.nlos_bias_sigma_m, Range::Positive())}});
            }}});

  const std::string anchors_path = Join(path, "anchors");
  const std::string spacing_path = Join(path, "spacing_m");
  if (ctx.Given(anchors_path)) {
    if (ctx.Given(spacing_path)) {
      ctx.Add(ctx.MarkOf(spacing_path), spacing_path, "give either anchors or spacing_m, not both");
    }
    if (!anchors_readable) return;  // reported; keep the default anchors
    if (anchors.size() < 2) {
      ctx.Add(ctx.MarkOf(anchors_path), anchors_path,
              absl::StrCat("at least 2 anchors are required, got ", anchors.size()));
    }
    for (size_t j = 0; j < anchors.size(); ++j) {
      for (size_t i = 0; i < j; ++i) {
        if (!anchors[j].id.empty() && anchors[j].id == anchors[i].id) {
          const std::string id_path = Join(Index(anchors_path, j), "id");
          ctx.Add(ctx.NearestMark(id_path), id_path,
                  absl::StrCat("duplicate anchor id \"", anchors[j].id, "\" (also ",
                               Index(anchors_path, i), ")"));
          break;
        }
      }
      for (size_t i = 0; i < j; ++i) {
        if ((anchors[j].p_RA - anchors[i].p_RA).norm() < 1e-3) {
          ctx.Add(ctx.NearestMark(Index(anchors_path, j)), Index(anchors_path, j),
                  absl::StrCat("coincides with ", Index(anchors_path, i),
                               " (closer than 1 mm): the anchors must be apart"));
          break;
        }
      }
    }
    out->anchors = std::move(anchors);
  } else if (spacing_m) {
    out->anchors = models::UwbConfig::PaperDefault(*spacing_m).anchors;
  }
}

void ReadCamera(Context& ctx, const YAML::Node& node, const std::string& path,
                models::CameraConfig* out) {
  const models::Intrinsics defaults = out->intrinsics;
  std::optional<int> width, height;
  std::optional<double> hfov_deg, vfov_deg, fx, fy, cx, cy;
  models::Distortion distortion = defaults.distortion;
  CameraPose pose = CameraPoseFromX_RC(out->X_RC);
  // Reads into an optional without allowing null.
  auto optional_number = [&ctx](std::optional<double>* o, Range range) -> Handler {
    return [&ctx, o, range](const YAML::Node& n, const std::string& p) {
      double v = 0.0;
      if (ReadDouble(ctx, n, p, &v) && CheckRange(ctx, n, p, v, range)) *o = v;
    };
  };
  auto optional_int = [&ctx](std::optional<int>* o, Range range) -> Handler {
    return [&ctx, o, range](const YAML::Node& n, const std::string& p) {
      int v = 0;
      if (ReadInteger(ctx, n, p, &v) && CheckRange(ctx, n, p, v, range)) *o = v;
    };
  };
  ReadMap(ctx, node, path,
          {{"width", optional_int(&width, Range::AtLeast(1))},
           {"height", optional_int(&height, Range::AtLeast(1))},
           {"hfov_deg", optional_number(&hfov_deg, Range::Open(0, 180))},
           {"vfov_deg", optional_number(&vfov_deg, Range::Open(0, 180))},
           {"fx", optional_number(&fx, Range::Positive())},
           {"fy", optional_number(&fy, Range::Positive())},
           {"cx", optional_number(&cx, Range::Any())},
           {"cy", optional_number(&cy, Range::Any())},
           {"distortion",
            [&](const YAML::Node& n, const std::string& p) {
              ReadMap(ctx, n, p,
                      {{"k1", Number(ctx, &distortion.k1)},
                       {"k2", Number(ctx, &distortion.k2)},
                       {"k3", Number(ctx, &distortion.k3)},
                       {"p1", Number(ctx, &distortion.p1)},
                       {"p2", Number(ctx, &distortion.p2)}});
            }},
           {"baseline_m", Number(ctx, &out->baseline_m, Range::Positive())},
           {"sigma_disparity_px", Number(ctx, &out->sigma_disparity_px, Range::Positive())},
           {"sigma_col_px", Number(ctx, &out->sigma_col_px, Range::Positive())},
           {"sigma_row_px", Number(ctx, &out->sigma_row_px, Range::Positive())},
           {"min_depth_m", Number(ctx, &out->min_depth_m, Range::Positive())},
           {"max_depth_m", Number(ctx, &out->max_depth_m, Range::Positive())},
           {"person_sigma_m", Number(ctx, &out->person_sigma_m, Range::NonNegative())},
           {"person_sigma_tangential_m",
            OptionalNumber(ctx, &out->person_sigma_tangential_m, Range::NonNegative())},
           {"partial_view_sigma_m",
            Number(ctx, &out->partial_view_sigma_m, Range::NonNegative())},
           {"keypoint_pixel_correlation",
            Number(ctx, &out->keypoint_pixel_correlation, Range::Closed(0.0, 1.0))},
           {"keypoint_depth_correlation",
            Number(ctx, &out->keypoint_depth_correlation, Range::Closed(0.0, 1.0))},
           {"pose", [&](const YAML::Node& n, const std::string& p) {
              ReadMap(ctx, n, p,
                      {{"x_m", Number(ctx, &pose.x_m)},
                       {"y_m", Number(ctx, &pose.y_m)},
                       {"z_m", Number(ctx, &pose.z_m)},
                       {"roll_deg", Number(ctx, &pose.roll_deg, Range::Closed(-180, 180))},
                       {"pitch_deg", Number(ctx, &pose.pitch_deg, Range::Closed(-90, 90))},
                       {"yaw_deg", Number(ctx, &pose.yaw_deg, Range::Closed(-180, 180))}});
            }}});

  // Intrinsics: from the field of view (eq. 14-15) or explicit focal lengths.
  const bool fov_given = ctx.Given(Join(path, "hfov_deg")) || ctx.Given(Join(path, "vfov_deg"));
  const bool focal_given = ctx.Given(Join(path, "fx")) || ctx.Given(Join(path, "fy")) ||
                           ctx.Given(Join(path, "cx")) || ctx.Given(Join(path, "cy"));
  const int w = width.value_or(defaults.width);
  const int h = height.value_or(defaults.height);
  if (fov_given && focal_given) {
    const std::string key = ctx.Given(Join(path, "hfov_deg")) ? "hfov_deg" : "vfov_deg";
    ctx.Add(ctx.MarkOf(Join(path, key)), Join(path, key),
            "give the field of view (hfov_deg, vfov_deg) or the focal lengths "
            "(fx, fy, cx, cy), not both");
  }
  if (focal_given && !fov_given) {
    for (const char* key : {"fx", "fy"}) {
      if (!ctx.Given(Join(path, key))) {
        ctx.Add(ctx.NearestMark(path), Join(path, key),
                absl::StrCat("missing required key \"", key, "\" (fx and fy go together)"));
      }
    }
    models::Intrinsics k = defaults;
    k.width = w;
    k.height = h;
    k.fx = fx.value_or(defaults.fx);
    k.fy = fy.value_or(defaults.fy);
    k.cx = cx.value_or(0.5 * w);
    k.cy = cy.value_or(0.5 * h);
    if (cx && !(*cx >= 0 && *cx <= w)) {
      ctx.Add(ctx.MarkOf(Join(path, "cx")), Join(path, "cx"),
              absl::StrCat("must be in [0, ", w, "] (the image width), got ", *cx));
    }
    if (cy && !(*cy >= 0 && *cy <= h)) {
      ctx.Add(ctx.MarkOf(Join(path, "cy")), Join(path, "cy"),
              absl::StrCat("must be in [0, ", h, "] (the image height), got ", *cy));
    }
    out->intrinsics = k;
  } else if (fov_given || width || height) {
    // The defaults' field of view, recovered from their focal lengths.
    const double default_hfov = 2.0 * std::atan(0.5 * defaults.width / defaults.fx);
    const double default_vfov = 2.0 * std::atan(0.5 * defaults.height / defaults.fy);
    out->intrinsics =
        models::Intrinsics::FromFov(w, h, hfov_deg ? *hfov_deg * kDegToRad : default_hfov,
                                    vfov_deg ? *vfov_deg * kDegToRad : default_vfov);
  }
  out->intrinsics.distortion = distortion;

  if (!(out->max_depth_m > out->min_depth_m)) {
    const std::string key = ctx.Given(Join(path, "max_depth_m")) ? Join(path, "max_depth_m")
                                                                 : Join(path, "min_depth_m");
    ctx.Add(ctx.NearestMark(key), key,
            absl::StrCat("max_depth_m (", out->max_depth_m, ") must be greater than min_depth_m (",
                         out->min_depth_m, ")"));
  }
  if (ctx.Given(Join(path, "pose"))) out->X_RC = CameraPoseToX_RC(pose);
}

void ReadPerception(Context& ctx, const YAML::Node& node, const std::string& path,
                    PerceptionConfig* out) {
  FaceDetectorConfig& fd = out->face_detector;
  PoseEstimatorConfig& pose = out->pose;
  // The yunet input must tile into its stride-32 output grid.
  auto multiple_of_32 = [&ctx](int* o) -> Handler {
    return [&ctx, o](const YAML::Node& n, const std::string& p) {
      int v = 0;
      if (!ReadInteger(ctx, n, p, &v) || !CheckRange(ctx, n, p, v, Range::Closed(32, 4096))) return;
      if (v % 32 != 0) {
        ctx.Add(n.Mark(), p, absl::StrCat("must be a multiple of 32, got ", v));
        return;
      }
      *o = v;
    };
  };
  ReadMap(
      ctx, node, path,
      {{"models_dir", String(ctx, &out->models_dir, /*allow_empty=*/true)},
       {"rate_hz", Number(ctx, &out->rate_hz, Range::Positive())},
       {"depth_window_px", Integer(ctx, &out->depth_window_px, Range::Closed(1, 63))},
       {"face_detector",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p,
                  {{"kind", Enum(ctx, &fd.kind,
                                 {{"yunet", FaceDetectorKind::kYuNet},
                                  {"blazeface", FaceDetectorKind::kBlazeFace},
                                  {"rfb320", FaceDetectorKind::kRfb320},
                                  {"none", FaceDetectorKind::kNone}})},
                   {"path", String(ctx, &fd.path, /*allow_empty=*/true)},
                   {"landmark_path", String(ctx, &fd.landmark_path, /*allow_empty=*/true)},
                   {"score_threshold",
                    OptionalNumber(ctx, &fd.score_threshold, Range::Open(0, 1))},
                   {"nms_iou_threshold", Number(ctx, &fd.nms_iou_threshold, Range::Open(0, 1))},
                   {"input_width", multiple_of_32(&fd.input_width)},
                   {"input_height", multiple_of_32(&fd.input_height)}});
        }},
       {"face_embedder",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p,
                  {{"kind", Enum(ctx, &out->face_embedder.kind,
                                 {{"arcface", FaceEmbedderKind::kArcFace},
                                  {"none", FaceEmbedderKind::kNone}})},
                   {"path", String(ctx, &out->face_embedder.path, /*allow_empty=*/true)}});
        }},
       {"body_embedder",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p,
                  {{"kind", Enum(ctx, &out->body_embedder.kind,
                                 {{"osnet", BodyEmbedderKind::kOsnet},
                                  {"histogram", BodyEmbedderKind::kHistogram},
                                  {"none", BodyEmbedderKind::kNone}})},
                   {"path", String(ctx, &out->body_embedder.path, /*allow_empty=*/true)}});
        }},
       {"pose", [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p,
                  {{"kind", Enum(ctx, &pose.kind,
                                 {{"openpose", PoseEstimatorKind::kOpenPose},
                                  {"hog", PoseEstimatorKind::kHog},
                                  {"none", PoseEstimatorKind::kNone}})},
                   {"path", String(ctx, &pose.path, /*allow_empty=*/true)},
                   {"heatmap_threshold", Number(ctx, &pose.heatmap_threshold, Range::Open(0, 1))},
                   {"paf_threshold", Number(ctx, &pose.paf_threshold, Range::Closed(0, 1))},
                   {"min_keypoints", Integer(ctx, &pose.min_keypoints, Range::Closed(1, 18))},
                   {"hog_image_scale",
                    Number(ctx, &pose.hog_image_scale, Range{0.0, 4.0, true, false})}});
        }}});
}

// host:port, [v6]:port or unix:PATH.
std::string CheckListenAddress(const std::string& address) {
  if (address.rfind("unix:", 0) == 0) {
    return address.size() > 5 ? "" : "expected unix:PATH, got \"unix:\"";
  }
  const size_t colon = address.rfind(':');
  int port = -1;
  if (colon == std::string::npos || colon == 0 ||
      !absl::SimpleAtoi(address.substr(colon + 1), &port) || port < 0 || port > 65535) {
    return absl::StrCat("expected HOST:PORT (PORT in 0-65535) or unix:PATH, got \"", address, "\"");
  }
  return "";
}

void ReadRoot(Context& ctx, const YAML::Node& root, TetherConfig* out) {
  ctx.Remember("", root.Mark());
  if (!root.IsNull() && !root.IsMap()) {
    ctx.Add(root.Mark(), "",
            absl::StrCat("expected a mapping at the top level, got ", DescribeYamlNode(root)));
    return;
  }
  ReadMap(
      ctx, root, "",
      {{"source", Enum(ctx, &out->source,
                       {{"simulator", SourceKind::kSimulator},
                        {"replay", SourceKind::kReplay},
                        {"serial", SourceKind::kSerial}})},
       {"replay",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p, {{"file", String(ctx, &out->replay_file, false)}});
        }},
       {"serial",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(ctx, n, p,
                  {{"device", String(ctx, &out->serial.device, true)},
                   {"baud", StandardBaud(ctx, &out->serial.baud)},
                   {"protocol", Enum(ctx, &out->serial.protocol,
                                     {{"csv", SerialProtocol::kCsv},
                                      {"pans", SerialProtocol::kPans}})},
                   {"latency_ms", DurationIn(ctx, &out->serial.latency, absl::Milliseconds(1),
                                             Range::Closed(0, 10000))},
                   {"stall_timeout_ms", DurationIn(ctx, &out->serial.stall_timeout,
                                                   absl::Milliseconds(1),
                                                   Range::Closed(10, 60000))}});
        }},
       {"camera_input",
        [&](const YAML::Node& n, const std::string& p) {
          CameraInputConfig& c = out->camera_input;
          ReadMap(
              ctx, n, p,
              {{"kind", Enum(ctx, &c.kind,
                             {{"none", CameraInputKind::kNone},
                              {"sequence", CameraInputKind::kSequence},
                              {"realsense", CameraInputKind::kRealSense}})},
               {"sequence",
                [&](const YAML::Node& sn, const std::string& sp) {
                  ReadMap(ctx, sn, sp,
                          {{"dir", String(ctx, &c.sequence_dir, false)},
                           {"intrinsics", String(ctx, &c.intrinsics_file, true)},
                           {"depth_scale",
                            [&](const YAML::Node& dn, const std::string& dp) {
                              double v = 0;
                              if (ReadDouble(ctx, dn, dp, &v) &&
                                  CheckRange(ctx, dn, dp, v, Range::Positive())) {
                                c.depth_scale = v;
                              }
                            }},
                           {"frame_rate_hz", Number(ctx, &c.frame_rate_hz, Range::NonNegative())},
                           {"loop", Boolean(ctx, &c.loop)},
                           {"realtime_factor",
                            Number(ctx, &c.realtime_factor, Range::NonNegative())}});
                }},
               {"realsense",
                [&](const YAML::Node& rn, const std::string& rp) {
                  ReadMap(ctx, rn, rp,
                          {{"serial", String(ctx, &c.realsense_serial, true)},
                           {"width", Integer(ctx, &c.width, Range::Closed(64, 4096))},
                           {"height", Integer(ctx, &c.height, Range::Closed(48, 4096))},
                           {"fps", Integer(ctx, &c.fps, Range::Closed(1, 300))}});
                }},
               {"latency_ms", DurationIn(ctx, &c.latency, absl::Milliseconds(1),
                                         Range::Closed(0, 10000))},
               {"processing_budget_ms", DurationIn(ctx, &c.processing_budget,
                                                   absl::Milliseconds(1),
                                                   Range::Closed(0, 10000))}});
          if (c.kind == CameraInputKind::kSequence && c.sequence_dir.empty()) {
            ctx.Add(n.Mark(), p + ".sequence.dir", "required with kind: sequence");
          }
        }},
       {"uwb", [&](const YAML::Node& n, const std::string& p) { ReadUwb(ctx, n, p, &out->uwb); }},
       {"camera",
        [&](const YAML::Node& n, const std::string& p) { ReadCamera(ctx, n, p, &out->camera); }},
       {"fusion",
        [&](const YAML::Node& n, const std::string& p) {
          ReadMap(
              ctx, n, p,
              {{"gate_probability", Number(ctx, &out->fusion.gate_probability, Range::Open(0, 1))},
               {"max_pairing_gap_ms", DurationIn(ctx, &out->fusion.max_pairing_gap,
                                                 absl::Milliseconds(1), Range::NonNegative())},
               {"ranges_at_fused", Boolean(ctx, &out->fusion.ranges_at_fused)},
               {"interpolate_ranges", Boolean(ctx, &out->fusion.interpolate_ranges)}});
        }},
       {"tracking",
        [&](const YAML::Node& n, const std::string& p) {
          TrackingConfig& t = out->tracking;
          ReadMap(
              ctx, n, p,
              {{"estimator", Enum(ctx, &t.estimator,
                                  {{"tracker", Estimator::kTracker},
                                   {"per_frame", Estimator::kPerFrame}})},
               {"uwb_update", Enum(ctx, &t.uwb_update,
                                   {{"ranges", UwbUpdate::kRanges},
                                    {"closed_form", UwbUpdate::kClosedForm}})},
               {"motion_model",
                Enum(ctx, &t.motion_model, {{"cv", MotionModel::kCv}, {"imm", MotionModel::kImm}})},
               {"accel_psd", Number(ctx, &t.accel_psd, Range::Positive())},
               {"imm_steady_accel_psd", Number(ctx, &t.imm_steady_accel_psd, Range::Positive())},
               {"imm_manoeuvre_accel_psd",
                Number(ctx, &t.imm_manoeuvre_accel_psd, Range::Positive())},
               {"imm_steady_sojourn_s", Number(ctx, &t.imm_steady_sojourn_s, Range::Positive())},
               {"imm_manoeuvre_sojourn_s",
                Number(ctx, &t.imm_manoeuvre_sojourn_s, Range::Positive())},
               {"imm_smooth", Boolean(ctx, &t.imm_smooth)},
               {"imm_smooth_accel_psd", Number(ctx, &t.imm_smooth_accel_psd, Range::Positive())},
               {"imm_smooth_sojourn_s", Number(ctx, &t.imm_smooth_sojourn_s, Range::Positive())},
               {"imm_reweigh_on_uwb_alone", Boolean(ctx, &t.imm_reweigh_on_uwb_alone)},
               {"imm_standing", Boolean(ctx, &t.imm_standing)},
               {"imm_standing_position_psd",
                Number(ctx, &t.imm_standing_position_psd, Range::Positive())},
               {"imm_standing_sojourn_s", Number(ctx, &t.imm_standing_sojourn_s, Range::Positive())},
               {"imm_standing_sojourn_prior_episodes",
                Number(ctx, &t.imm_standing_sojourn_prior_episodes, Range::NonNegative())},
               {"imm_standing_long_after_s",
                Number(ctx, &t.imm_standing_long_after_s, Range::NonNegative())},
               {"imm_standing_long_sojourn_s",
                Number(ctx, &t.imm_standing_long_sojourn_s, Range::Positive())},
               {"imm_standing_reentered_out_of_view",
                Boolean(ctx, &t.imm_standing_reentered_out_of_view)},
               {"range_update_second_order", Boolean(ctx, &t.range_update_second_order)},
               {"range_bias_states", Boolean(ctx, &t.range_bias_states)},
               {"range_bias_psd", Number(ctx, &t.range_bias_psd, Range::NonNegative())},
               {"mirror_hypothesis", Boolean(ctx, &t.mirror_hypothesis)},
               {"mirror_split_probability", Number(ctx, &t.mirror_split_probability, Range::Open(0, 1))},
               {"mirror_drop_probability", Number(ctx, &t.mirror_drop_probability, Range::Open(0, 1))},
               {"camera_persistent_sigma_tangential_m",
                Number(ctx, &t.camera_persistent_sigma_tangential_m, Range::NonNegative())},
               {"gate_probability", Number(ctx, &t.gate_probability, Range::Open(0, 1))},
               {"history_ms",
                DurationIn(ctx, &t.history, absl::Milliseconds(1), Range::Positive())},
               {"confirm_hits", Integer(ctx, &t.confirm_hits, Range::AtLeast(1))},
               {"coast_after_ms",
                DurationIn(ctx, &t.coast_after, absl::Milliseconds(1), Range::Positive())},
               {"delete_after_ms",
                DurationIn(ctx, &t.delete_after, absl::Milliseconds(1), Range::Positive())},
               {"uwb_fresh_ms",
                DurationIn(ctx, &t.uwb_fresh, absl::Milliseconds(1), Range::Positive())},
               {"camera_fresh_ms",
                DurationIn(ctx, &t.camera_fresh, absl::Milliseconds(1), Range::Positive())},
               {"lost_after_ms",
                DurationIn(ctx, &t.lost_after, absl::Milliseconds(1), Range::Positive())},
               {"face_match_threshold",
                Number(ctx, &t.face_match_threshold, Range::Closed(-1, 1))},
               {"body_match_threshold",
                Number(ctx, &t.body_match_threshold, Range::Closed(-1, 1))},
               {"appearance_weight", Number(ctx, &t.appearance_weight, Range::NonNegative())}});
        }},
       {"simulator",
        [&](const YAML::Node& n, const std::string& p) {
          SimulatorConfig& s = out->simulator;
          ReadMap(ctx, n, p,
                  {{"seed", Integer(ctx, &s.seed)},
                   {"scenario", String(ctx, &s.scenario, false)},
                   {"uwb_rate_hz", Number(ctx, &s.uwb_rate_hz, Range::Positive())},
                   {"camera_rate_hz", Number(ctx, &s.camera_rate_hz, Range::Positive())},
                   {"uwb_latency_ms",
                    NumberPer(ctx, &s.uwb_latency_s, 1000.0, Range::NonNegative())},
                   {"camera_latency_ms",
                    NumberPer(ctx, &s.camera_latency_s, 1000.0, Range::NonNegative())},
                   {"bystanders", Integer(ctx, &s.bystanders, Range::NonNegative())},
                   {"realtime_factor", Number(ctx, &s.realtime_factor, Range::NonNegative())},
                   {"duration_s", Number(ctx, &s.duration_s, Range::NonNegative())},
                   {"body_sway", Boolean(ctx, &s.body_sway)}});
        }},
       {"service",
        [&](const YAML::Node& n, const std::string& p) {
          ServiceConfig& s = out->service;
          ReadMap(
              ctx, n, p,
              {{"listen",
                [&](const YAML::Node& v, const std::string& vp) {
                  std::string address;
                  String(ctx, &address, false)(v, vp);
                  if (address.empty()) return;
                  const std::string problem = CheckListenAddress(address);
                  if (problem.empty()) {
                    s.listen = address;
                  } else {
                    ctx.Add(v.Mark(), vp, problem);
                  }
                }},
               {"unix_socket",
                [&](const YAML::Node& v, const std::string& vp) {
                  std::string path;
                  String(ctx, &path, true)(v, vp);
                  // sockaddr_un.sun_path holds 107 characters and a NUL.
                  if (path.size() > 107) {
                    ctx.Add(v.Mark(), vp, absl::StrCat("a socket path has at most 107 characters, got ",
                                                       path.size()));
                  } else if (absl::StartsWith(path, "unix:")) {
                    ctx.Add(v.Mark(), vp, "a path, without unix:");
                  } else {
                    s.unix_socket = path;
                  }
                }},
               {"unix_socket_mode",
                [&](const YAML::Node& v, const std::string& vp) {
                  // Octal permission bits, as chmod takes them ("0660").
                  std::string text;
                  String(ctx, &text, false)(v, vp);
                  if (text.empty()) return;
                  unsigned mode = 0;
                  bool octal = text.size() <= 4;
                  for (char c : text) {
                    octal = octal && c >= '0' && c <= '7';
                    mode = mode * 8 + static_cast<unsigned>(c - '0');
                  }
                  if (!octal || mode > 0777) {
                    ctx.Add(v.Mark(), vp,
                            absl::StrCat("expected octal permission bits such as \"0660\", got \"",
                                         text, "\""));
                  } else if ((mode & 0600) != 0600) {
                    ctx.Add(v.Mark(), vp, "the owner (tetherd) must keep read and write (0600)");
                  } else {
                    s.unix_socket_mode = mode;
                  }
                }},
               {"max_streams", Integer(ctx, &s.max_streams, Range::AtLeast(1))},
               {"fanout_threads", Integer(ctx, &s.fanout_threads, Range::Closed(1, 16))},
               {"cpu_wakeup_latency_us",
                Integer(ctx, &s.cpu_wakeup_latency_us, Range::Closed(-1, 1000000))},
               {"max_message_bytes", Integer(ctx, &s.max_message_bytes, Range::AtLeast(1))},
               {"max_rate_hz_default", Number(ctx, &s.max_rate_hz_default, Range::NonNegative())},
               {"heartbeat_ms",
                DurationIn(ctx, &s.heartbeat, absl::Milliseconds(1), Range::Positive())},
               {"keepalive_ms",
                DurationIn(ctx, &s.keepalive, absl::Milliseconds(1), Range::NonNegative())},
               {"keepalive_timeout_ms",
                DurationIn(ctx, &s.keepalive_timeout, absl::Milliseconds(1), Range::Positive())},
               {"tls",
                [&](const YAML::Node& tn, const std::string& tp) {
                  ReadMap(ctx, tn, tp,
                          {{"cert_file", String(ctx, &s.tls.cert_file, false)},
                           {"key_file", String(ctx, &s.tls.key_file, false)},
                           {"client_ca_file", String(ctx, &s.tls.client_ca_file, true)}});
                  if (s.tls.cert_file.empty() != s.tls.key_file.empty()) {
                    ctx.Add(tn.Mark(), tp, "cert_file and key_file go together");
                  }
                  if (!s.tls.client_ca_file.empty() && s.tls.cert_file.empty()) {
                    ctx.Add(tn.Mark(), tp + ".client_ca_file", "needs cert_file and key_file");
                  }
                }},
               {"tokens_file", String(ctx, &s.tokens_file, true)},
               {"allow_insecure_remote", Boolean(ctx, &s.allow_insecure_remote)},
               {"heavy_rpc_rate_hz", Number(ctx, &s.heavy_rpc_rate_hz, Range::NonNegative())},
               {"heavy_rpc_burst", Number(ctx, &s.heavy_rpc_burst, Range::AtLeast(1))},
               {"max_memory_bytes",
                Integer(ctx, &s.max_memory_bytes, Range::AtLeast(16 << 20))},
               {"max_threads", Integer(ctx, &s.max_threads, Range::Closed(4, 4096))}});
          if (!s.unix_socket.empty() && s.listen == "unix:" + s.unix_socket) {
            ctx.Add(n["unix_socket"].Mark(), p + ".unix_socket",
                    "is service.listen's socket already; leave one of them out");
          }
        }},
       {"perception",
        [&](const YAML::Node& n, const std::string& p) {
          ReadPerception(ctx, n, p, &out->perception);
        }},
       {"identity",
        [&](const YAML::Node& n, const std::string& p) {
          IdentityConfig& c = out->identity;
          ReadMap(ctx, n, p,
                  {{"face_threshold", Number(ctx, &c.face_threshold, Range::Closed(-1, 1))},
                   {"face_slope", Number(ctx, &c.face_slope, Range::Positive())},
                   {"body_threshold", Number(ctx, &c.body_threshold, Range::Closed(-1, 1))},
                   {"body_slope", Number(ctx, &c.body_slope, Range::Positive())},
                   {"face_max_log_odds", Number(ctx, &c.face_max_log_odds, Range::Positive())},
                   {"body_max_log_odds", Number(ctx, &c.body_max_log_odds, Range::Positive())},
                   {"uwb_log_odds", Number(ctx, &c.uwb_log_odds, Range::NonNegative())},
                   {"memory_s", Number(ctx, &c.memory_s, Range::Positive())},
                   {"accept_score", Number(ctx, &c.accept_score, Range::Open(0, 1))},
                   {"store_images", Boolean(ctx, &c.store_images)},
                   {"release_score", Number(ctx, &c.release_score, Range::Open(0, 1))}});
          if (c.release_score > c.accept_score) {
            ctx.Add(n.Mark(), p + ".release_score",
                    absl::StrCat("must be <= accept_score (", c.accept_score, "), got ",
                                 c.release_score));
          }
        }},
       {"database", String(ctx, &out->database, /*allow_empty=*/true)},
       {"operator_store",
        [&](const YAML::Node& n, const std::string& p) {
          OperatorStoreConfig& s = out->operator_store;
          ReadMap(ctx, n, p,
                  {{"kind", Enum(ctx, &s.kind,
                                 {{"sqlite", OperatorStoreKind::kSqlite},
                                  {"postgres", OperatorStoreKind::kPostgres},
                                  {"memory", OperatorStoreKind::kMemory}})},
                   {"postgres",
                    [&](const YAML::Node& pn, const std::string& pp) {
                      ReadMap(ctx, pn, pp,
                              {{"conninfo", String(ctx, &s.postgres.conninfo, false)},
                               {"cache", String(ctx, &s.postgres.cache, false)},
                               {"poll_interval_ms",
                                DurationIn(ctx, &s.postgres.poll_interval, absl::Milliseconds(1),
                                           Range::Closed(10, 60000))}});
                    }}});
          if (s.kind == OperatorStoreKind::kPostgres) {
            if (s.postgres.conninfo.empty()) {
              ctx.Add(n.Mark(), p + ".postgres.conninfo", "required with kind: postgres");
            }
            if (s.postgres.cache.empty()) {
              ctx.Add(n.Mark(), p + ".postgres.cache", "required with kind: postgres");
            }
          }
        }}});

  if (out->source == SourceKind::kReplay && out->replay_file.empty()) {
    ctx.Add(ctx.Given("replay") ? ctx.MarkOf("replay") : ctx.MarkOf("source"), "replay.file",
            "missing required key \"file\" (source is replay)");
  }
}

}  // namespace

Eigen::Isometry3d CameraPoseToX_RC(const CameraPose& pose) {
  Eigen::Isometry3d X_RM = Eigen::Isometry3d::Identity();
  X_RM.linear() = (Eigen::AngleAxisd(pose.yaw_deg * kDegToRad, Eigen::Vector3d::UnitZ()) *
                   Eigen::AngleAxisd(pose.pitch_deg * kDegToRad, Eigen::Vector3d::UnitY()) *
                   Eigen::AngleAxisd(pose.roll_deg * kDegToRad, Eigen::Vector3d::UnitX()))
                      .toRotationMatrix();
  X_RM.translation() = Eigen::Vector3d(pose.x_m, pose.y_m, pose.z_m);
  return X_RM * models::CameraConfig::DefaultCameraPose();
}

CameraPose CameraPoseFromX_RC(const Eigen::Isometry3d& X_RC) {
  const Eigen::Isometry3d X_RM = X_RC * models::CameraConfig::DefaultCameraPose().inverse();
  const Eigen::Matrix3d& R = X_RM.linear();
  CameraPose pose;
  pose.x_m = X_RM.translation().x();
  pose.y_m = X_RM.translation().y();
  pose.z_m = X_RM.translation().z();
  pose.yaw_deg = std::atan2(R(1, 0), R(0, 0)) / kDegToRad;
  pose.pitch_deg = std::asin(std::clamp(-R(2, 0), -1.0, 1.0)) / kDegToRad;
  pose.roll_deg = std::atan2(R(2, 1), R(2, 2)) / kDegToRad;
  return pose;
}

std::string FormatProblem(const ConfigProblem& problem, const std::string& file_name) {
  std::string text = file_name;
  if (problem.line > 0) absl::StrAppend(&text, ":", problem.line, ":", problem.column);
  absl::StrAppend(&text, ": ");
  if (!problem.path.empty()) absl::StrAppend(&text, problem.path, ": ");
  absl::StrAppend(&text, problem.message);
  return text;
}

namespace {

// Where each document of a YAML stream starts, from the parser's events (no
// nodes are built). yaml-cpp 0.7 never gets past a stray ',' outside a flow
// collection (the text "#\n," is enough): it reports an empty document there
// again and again, so YAML::LoadAll grows its document list until memory runs
// out. A document that starts where the previous one did ends the count: the
// caller reports that as a syntax error.
class DocumentStartCollector final : public YAML::EventHandler {
 public:
  void OnDocumentStart(const YAML::Mark& mark) override { starts.push_back(mark); }
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark&, YAML::anchor_t) override {}
  void OnAlias(const YAML::Mark&, YAML::anchor_t) override {}
  void OnScalar(const YAML::Mark&, const std::string&, YAML::anchor_t,
                const std::string&) override {}
  void OnSequenceStart(const YAML::Mark&, const std::string&, YAML::anchor_t,
                       YAML::EmitterStyle::value) override {}
  void OnSequenceEnd() override {}
  void OnMapStart(const YAML::Mark&, const std::string&, YAML::anchor_t,
                  YAML::EmitterStyle::value) override {}
  void OnMapEnd() override {}

  std::vector<YAML::Mark> starts;
};

std::vector<YAML::Mark> DocumentStarts(const std::string& yaml_text) {
  std::istringstream in(yaml_text);
  YAML::Parser parser(in);
  DocumentStartCollector collector;
  while (parser.HandleNextDocument(collector)) {
    const size_t n = collector.starts.size();
    if (n >= 2 && collector.starts[n - 1].pos == collector.starts[n - 2].pos) break;  // stuck
  }
  return collector.starts;
}

}  // namespace

std::vector<ConfigProblem> ValidateConfig(const std::string& yaml_text, TetherConfig* out) {
  std::vector<ConfigProblem> problems;
  TetherConfig config = DefaultConfig();
  Context ctx(&problems);
  try {
    // The documents are counted from the parser's events first: YAML::LoadAll
    // never returns on some inputs (DocumentStarts).
    const std::vector<YAML::Mark> starts = DocumentStarts(yaml_text);
    if (starts.size() > 1 && starts.back().pos == starts[starts.size() - 2].pos) {
      const YAML::Mark& at = starts.back();
      const char c = at.pos >= 0 && static_cast<size_t>(at.pos) < yaml_text.size()
                         ? yaml_text[static_cast<size_t>(at.pos)]
                         : '?';
      ctx.Add(at, "",
              absl::StrCat("YAML syntax error: unexpected '", std::string(1, c),
                           "' (it starts no value; a ',' belongs inside [ ] or { })"));
    } else {
      if (starts.size() > 1) {
        ctx.Add(starts[1], "", absl::StrCat("expected one YAML document, got ", starts.size()));
      }
      if (!starts.empty()) ReadRoot(ctx, YAML::Load(yaml_text), &config);
    }
  } catch (const YAML::Exception& e) {
    // Syntax errors (ParserException) carry the position; anything else from
    // yaml-cpp is reported the same way.
    ctx.Add(e.mark, "", absl::StrCat("YAML syntax error: ", e.msg));
  }
  std::stable_sort(problems.begin(), problems.end(),
                   [](const ConfigProblem& a, const ConfigProblem& b) {
                     const int la = a.line > 0 ? a.line : std::numeric_limits<int>::max();
                     const int lb = b.line > 0 ? b.line : std::numeric_limits<int>::max();
                     return std::tie(la, a.column) < std::tie(lb, b.column);
                   });
  if (out != nullptr) *out = std::move(config);
  return problems;
}

absl::StatusOr<TetherConfig> ParseConfig(const std::string& yaml_text,
                                         const std::string& file_name) {
  TetherConfig config;
  const std::vector<ConfigProblem> problems = ValidateConfig(yaml_text, &config);
  if (!problems.empty()) {
    std::vector<std::string> lines;
    lines.reserve(problems.size());
    for (const ConfigProblem& p : problems) lines.push_back(FormatProblem(p, file_name));
    return absl::InvalidArgumentError(absl::StrJoin(lines, "\n"));
  }
  config.source_file = file_name;
  return config;
}

absl::StatusOr<TetherConfig> LoadConfigFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat("cannot read configuration file \"", path, "\": ", std::strerror(errno)));
  }
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) {
    return absl::DataLossError(absl::StrCat("error reading configuration file \"", path, "\""));
  }
  return ParseConfig(text.str(), path);
}

}  // namespace tether::config
