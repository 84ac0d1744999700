#include "server/camera_input/rgbd_sequence.h"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <tuple>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"
#include "opencv2/imgcodecs.hpp"
#include "server/common/status_macros.h"

namespace tether::camera_input {
namespace {

namespace fs = std::filesystem;

bool IsDigits(const std::string& s) {
  return !s.empty() && std::all_of(s.begin(), s.end(), [](unsigned char c) { return std::isdigit(c); });
}

bool IsRegularFile(const std::string& path) {
  std::error_code ec;
  return fs::is_regular_file(path, ec);
}

std::string JoinPath(const std::string& dir, const std::string& name) {
  if (name.empty() || name[0] == '/') return name;
  return (fs::path(dir) / name).string();
}

// "PATH" or "PATH (rgb.txt:12)".
std::string Where(const std::string& path, const std::string& where) {
  return where.empty() || where == path ? path : absl::StrCat(path, " (", where, ")");
}

std::string DescribeType(const cv::Mat& m) {
  const char* depth = "?";
  switch (m.depth()) {
    case CV_8U: depth = "8-bit"; break;
    case CV_8S: depth = "8-bit signed"; break;
    case CV_16U: depth = "16-bit"; break;
    case CV_16S: depth = "16-bit signed"; break;
    case CV_32S: depth = "32-bit integer"; break;
    case CV_32F: depth = "32-bit float"; break;
    case CV_64F: depth = "64-bit float"; break;
    default: break;
  }
  return absl::StrCat(depth, " ", m.channels(), "-channel");
}

// The lines of a text file, each with its 1-based number, without comments
// (from '#') and surrounding blanks; blank lines dropped.
absl::StatusOr<std::vector<std::pair<int, std::string>>> ReadLines(const std::string& path,
                                                                   const char* what) {
  std::ifstream in(path);
  if (!in) {
    return absl::NotFoundError(
        absl::StrCat(path, ": cannot open the ", what, ": ", std::strerror(errno)));
  }
  std::vector<std::pair<int, std::string>> lines;
  std::string line;
  int number = 0;
  while (std::getline(in, line)) {
    ++number;
    const size_t hash = line.find('#');
    if (hash != std::string::npos) line.resize(hash);
    const std::string text(absl::StripAsciiWhitespace(line));
    if (!text.empty()) lines.emplace_back(number, text);
  }
  return lines;
}

std::string Quote(const std::string& s) {
  return absl::StrCat("\"", s.size() > 60 ? s.substr(0, 57) + "..." : s, "\"");
}

// The images of a folder by frame number: NNNNNN.ext with `exts`.
absl::StatusOr<std::map<uint64_t, std::string>> ListFrames(const std::string& dir,
                                                           const std::vector<std::string>& exts,
                                                           const char* what) {
  std::map<uint64_t, std::string> frames;
  std::error_code ec;
  fs::directory_iterator it(dir, ec);
  if (ec) return absl::NotFoundError(absl::StrCat(dir, ": cannot list the ", what, " folder: ", ec.message()));
  for (const fs::directory_entry& entry : it) {
    if (!entry.is_regular_file(ec)) continue;
    const std::string ext = absl::AsciiStrToLower(entry.path().extension().string());
    if (std::find(exts.begin(), exts.end(), ext) == exts.end()) continue;  // not an image
    const std::string stem = entry.path().stem().string();
    const std::string path = entry.path().string();
    uint64_t n = 0;
    if (!IsDigits(stem) || !absl::SimpleAtoi(stem, &n)) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": a ", what, " image must be named by its frame number (NNNNNN", ext, ")"));
    }
    auto [pos, inserted] = frames.emplace(n, path);
    if (!inserted) {
      const auto [first, second] = std::minmax(pos->second, path);
      return absl::InvalidArgumentError(absl::StrCat(first, " and ", second, ": two ", what,
                                                     " images for frame ", n));
    }
  }
  return frames;
}

}  // namespace

const char* SequenceLayoutName(SequenceLayout layout) {
  switch (layout) {
    case SequenceLayout::kAuto: return "auto";
    case SequenceLayout::kFolder: return "folder";
    case SequenceLayout::kTum: return "tum";
  }
  return "?";
}

std::optional<absl::Time> ParseTimestamp(const std::string& text) {
  const size_t dot = text.find('.');
  const std::string whole = text.substr(0, dot);
  const std::string fraction = dot == std::string::npos ? "" : text.substr(dot + 1);
  int64_t seconds = 0;
  if (IsDigits(whole) && (fraction.empty() || IsDigits(fraction)) &&
      absl::SimpleAtoi(whole, &seconds) && seconds < int64_t{1} << 40) {
    int64_t nanos = 0;
    for (size_t i = 0; i < 9; ++i) nanos = nanos * 10 + (i < fraction.size() ? fraction[i] - '0' : 0);
    return absl::UnixEpoch() + absl::Seconds(seconds) + absl::Nanoseconds(nanos);
  }
  // Else a decimal in exponent notation (no hex, no "inf").
  const bool decimal = !text.empty() && std::all_of(text.begin(), text.end(), [](unsigned char c) {
    return std::isdigit(c) || c == '.' || c == 'e' || c == 'E' || c == '+' || c == '-';
  });
  double value = 0.0;
  if (decimal && absl::SimpleAtod(text, &value) && std::isfinite(value) && value >= 0.0 &&
      value < 1e12) {
    return absl::UnixEpoch() + absl::Seconds(value);
  }
  return std::nullopt;
}

absl::StatusOr<std::vector<IndexLine>> ReadTumIndex(const std::string& path) {
  ASSIGN_OR_RETURN(const auto lines, ReadLines(path, "index file"));
  std::vector<IndexLine> out;
  for (const auto& [number, text] : lines) {
    const std::vector<std::string> parts =
        absl::StrSplit(text, absl::ByAnyChar(" \t"), absl::SkipWhitespace());
    if (parts.size() != 2) {
      return absl::InvalidArgumentError(absl::StrCat(path, ":", number,
                                                     ": expected \"timestamp filename\", got ",
                                                     Quote(text)));
    }
    const std::optional<absl::Time> t = ParseTimestamp(parts[0]);
    if (!t) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ":", number, ": expected a timestamp in seconds (e.g. 1305031102.175304), got ",
          Quote(parts[0])));
    }
    out.push_back({*t, parts[1], number});
  }
  return out;
}

std::vector<std::pair<size_t, size_t>> AssociateByTime(const std::vector<absl::Time>& colour,
                                                       const std::vector<absl::Time>& depth,
                                                       absl::Duration max_difference) {
  // Depth indices by time, so each colour frame's candidates are a window.
  std::vector<size_t> by_time(depth.size());
  for (size_t i = 0; i < by_time.size(); ++i) by_time[i] = i;
  std::sort(by_time.begin(), by_time.end(),
            [&](size_t a, size_t b) { return std::tie(depth[a], a) < std::tie(depth[b], b); });
  std::vector<std::tuple<absl::Duration, absl::Time, absl::Time, size_t, size_t>> candidates;
  for (size_t c = 0; c < colour.size(); ++c) {
    auto lo = std::lower_bound(by_time.begin(), by_time.end(), colour[c] - max_difference,
                               [&](size_t d, absl::Time t) { return depth[d] < t; });
    for (auto it = lo; it != by_time.end() && depth[*it] <= colour[c] + max_difference; ++it) {
      const absl::Duration diff = absl::AbsDuration(colour[c] - depth[*it]);
      if (diff < max_difference) candidates.emplace_back(diff, colour[c], depth[*it], c, *it);
    }
  }
  // associate.py sorts (difference, a, b) and takes greedily.
  std::sort(candidates.begin(), candidates.end());
  std::vector<bool> colour_used(colour.size(), false), depth_used(depth.size(), false);
  std::vector<std::pair<size_t, size_t>> matches;
  for (const auto& [diff, tc, td, c, d] : candidates) {
    if (colour_used[c] || depth_used[d]) continue;
    colour_used[c] = depth_used[d] = true;
    matches.emplace_back(c, d);
  }
  std::sort(matches.begin(), matches.end(), [&](const auto& a, const auto& b) {
    return std::tie(colour[a.first], a.first) < std::tie(colour[b.first], b.first);
  });
  return matches;
}

absl::StatusOr<cv::Mat> DepthToMillimetres(const cv::Mat& raw, double depth_scale) {
  if (raw.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "depth image must be 16-bit single-channel, got ", DescribeType(raw)));
  }
  if (!(depth_scale > 0.0) || !std::isfinite(depth_scale)) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth_scale must be > 0 [units per metre], got ", depth_scale));
  }
  if (depth_scale == 1000.0) return raw;
  cv::Mat mm;
  raw.convertTo(mm, CV_32F, 1000.0 / depth_scale);
  mm.setTo(0.0f, mm > 65535.0f);  // beyond what millimetres hold: no depth, not a wrong one
  cv::Mat out;
  mm.convertTo(out, CV_16U);  // rounds to the nearest millimetre
  return out;
}

absl::StatusOr<cv::Mat> ReadDepthImage(const std::string& path) {
  if (!IsRegularFile(path)) return absl::NotFoundError(absl::StrCat(path, ": no such depth image"));
  cv::Mat raw = cv::imread(path, cv::IMREAD_UNCHANGED);
  if (raw.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": cannot decode the depth image (not an image OpenCV reads)"));
  }
  if (raw.type() != CV_16UC1) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": depth must be a 16-bit single-channel image (PNG), got ", DescribeType(raw)));
  }
  return raw;
}

absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> RgbdSequenceReader::Open(
    const std::string& dir, const RgbdSequenceOptions& options) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    return absl::NotFoundError(absl::StrCat(dir, ": no such sequence directory"));
  }
  std::unique_ptr<RgbdSequenceReader> r(new RgbdSequenceReader());
  r->dir_ = dir;
  r->options_ = options;

  // Intrinsics first: every later check needs the image size.
  std::string intrinsics_path = options.intrinsics_path;
  if (intrinsics_path.empty()) {
    for (const char* name : {"intrinsics.yaml", "intrinsics.yml", "intrinsics.json"}) {
      if (IsRegularFile(JoinPath(dir, name))) {
        intrinsics_path = JoinPath(dir, name);
        break;
      }
    }
    if (intrinsics_path.empty()) {
      return absl::NotFoundError(absl::StrCat(
          JoinPath(dir, "intrinsics.yaml"),
          ": no intrinsics file (nor intrinsics.yml, intrinsics.json); write one with width, "
          "height, fx, fy, cx, cy, depth_scale (docs/camera-input.md)"));
    }
  } else {
    intrinsics_path = JoinPath(dir, intrinsics_path);
  }
  ASSIGN_OR_RETURN(r->intrinsics_,
                   LoadIntrinsicsFile(intrinsics_path, !options.depth_scale.has_value()));
  if (options.depth_scale) {
    if (!(*options.depth_scale > 0.0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "depth_scale must be > 0 [units per metre], got ", *options.depth_scale));
    }
    r->intrinsics_.depth_scale = *options.depth_scale;
  }
  if (options.max_time_difference < absl::ZeroDuration()) {
    return absl::InvalidArgumentError("max_time_difference must be >= 0");
  }

  SequenceLayout layout = options.layout;
  if (layout == SequenceLayout::kAuto) {
    layout = IsRegularFile(JoinPath(dir, "rgb.txt")) ? SequenceLayout::kTum : SequenceLayout::kFolder;
  }
  r->layout_ = layout;
  RETURN_IF_ERROR(layout == SequenceLayout::kTum ? r->OpenTum(dir) : r->OpenFolder(dir));
  if (r->entries_.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(dir, ": the sequence has no frames"));
  }

  if (options.start_time) {
    const absl::Duration shift = *options.start_time - r->entries_.front().capture_time;
    for (SequenceEntry& e : r->entries_) e.capture_time += shift;
  }
  const size_t n = r->entries_.size();
  const absl::Duration span = r->entries_.back().capture_time - r->entries_.front().capture_time;
  const absl::Duration period =
      n > 1 ? span / static_cast<int64_t>(n - 1)
            : (options.frame_rate_hz > 0 ? absl::Seconds(1.0 / options.frame_rate_hz)
                                         : absl::Milliseconds(33));
  r->loop_period_ = span + period;

  r->info_.name = absl::StrCat("rgbd-sequence ", dir, " (", SequenceLayoutName(layout), ")");
  r->info_.intrinsics = r->intrinsics_.intrinsics;
  r->info_.depth_scale = r->intrinsics_.depth_scale;
  r->info_.live = false;
  return r;
}

absl::Status RgbdSequenceReader::OpenFolder(const std::string& dir) {
  std::string colour_dir;
  for (const char* name : {"colour", "color"}) {
    std::error_code ec;
    if (fs::is_directory(JoinPath(dir, name), ec)) {
      colour_dir = JoinPath(dir, name);
      break;
    }
  }
  if (colour_dir.empty()) {
    return absl::NotFoundError(absl::StrCat(
        dir, ": no colour/ (or color/) folder and no rgb.txt: not an RGB-D sequence in either "
             "layout (docs/camera-input.md)"));
  }
  const std::string depth_dir = JoinPath(dir, "depth");
  std::error_code ec;
  if (!fs::is_directory(depth_dir, ec)) {
    return absl::NotFoundError(absl::StrCat(depth_dir, ": no depth folder (16-bit NNNNNN.png)"));
  }
  ASSIGN_OR_RETURN(const auto colour, ListFrames(colour_dir, {".png", ".jpg", ".jpeg"}, "colour"));
  ASSIGN_OR_RETURN(const auto depth, ListFrames(depth_dir, {".png", ".tif", ".tiff"}, "depth"));

  // Capture times.
  std::vector<absl::Time> times;
  const std::string times_path = JoinPath(dir, "times.txt");
  if (IsRegularFile(times_path)) {
    ASSIGN_OR_RETURN(const auto lines, ReadLines(times_path, "timestamps file"));
    int previous_line = 0;
    for (const auto& [number, text] : lines) {
      const std::optional<absl::Time> t = ParseTimestamp(text);
      if (!t) {
        return absl::InvalidArgumentError(
            absl::StrCat(times_path, ":", number,
                         ": expected one timestamp in seconds per line, got ", Quote(text)));
      }
      if (!times.empty() && *t < times.back()) {
        return absl::InvalidArgumentError(absl::StrCat(
            times_path, ":", number, ": timestamp ", text, " is before the one on line ",
            previous_line, ": frames must be in capture order"));
      }
      times.push_back(*t);
      previous_line = number;
    }
    if (times.size() != colour.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          times_path, ": ", times.size(), " timestamps for ", colour.size(), " colour images in ",
          colour_dir, " (one line per frame, in frame-number order)"));
    }
  } else if (options_.frame_rate_hz > 0.0 && std::isfinite(options_.frame_rate_hz)) {
    for (const auto& [n, path] : colour) {
      times.push_back(absl::UnixEpoch() +
                      absl::Nanoseconds(std::llround(static_cast<double>(n) * 1e9 /
                                                     options_.frame_rate_hz)));
    }
  } else {
    return absl::InvalidArgumentError(absl::StrCat(
        dir, ": no times.txt and no frame rate (frame_rate_hz > 0) to time the frames by"));
  }

  size_t i = 0;
  for (const auto& [n, colour_path] : colour) {
    auto d = depth.find(n);
    if (d == depth.end()) {
      return absl::NotFoundError(absl::StrCat(
          JoinPath(depth_dir, fs::path(colour_path).stem().string() + ".png"),
          ": missing: no depth image for frame ", n, " (", colour_path, ")"));
    }
    SequenceEntry e;
    e.capture_time = times[i++];
    e.colour_path = colour_path;
    e.depth_path = d->second;
    e.where = colour_path;
    entries_.push_back(std::move(e));
  }
  return absl::OkStatus();
}

absl::Status RgbdSequenceReader::OpenTum(const std::string& dir) {
  const std::string rgb_txt = JoinPath(dir, "rgb.txt");
  const std::string depth_txt = JoinPath(dir, "depth.txt");
  ASSIGN_OR_RETURN(const std::vector<IndexLine> rgb, ReadTumIndex(rgb_txt));
  ASSIGN_OR_RETURN(const std::vector<IndexLine> depth, ReadTumIndex(depth_txt));
  std::vector<absl::Time> rgb_times, depth_times;
  for (const IndexLine& l : rgb) rgb_times.push_back(l.time);
  for (const IndexLine& l : depth) depth_times.push_back(l.time);
  const auto matches = AssociateByTime(rgb_times, depth_times, options_.max_time_difference);
  unmatched_colour_ = static_cast<int>(rgb.size() - matches.size());
  for (const auto& [c, d] : matches) {
    SequenceEntry e;
    e.capture_time = rgb[c].time;
    e.colour_path = JoinPath(dir, rgb[c].file);
    e.depth_path = JoinPath(dir, depth[d].file);
    e.where = absl::StrCat(rgb_txt, ":", rgb[c].line);
    if (!IsRegularFile(e.colour_path)) {
      return absl::NotFoundError(
          absl::StrCat(e.colour_path, " (", e.where, "): no such colour image"));
    }
    if (!IsRegularFile(e.depth_path)) {
      return absl::NotFoundError(absl::StrCat(e.depth_path, " (", depth_txt, ":", depth[d].line,
                                              "): no such depth image"));
    }
    entries_.push_back(std::move(e));
  }
  return absl::OkStatus();
}

absl::StatusOr<perception::Frame> RgbdSequenceReader::ReadFrame(size_t index) const {
  if (index >= entries_.size()) {
    return absl::OutOfRangeError(
        absl::StrCat("frame ", index, " of a sequence of ", entries_.size()));
  }
  const SequenceEntry& e = entries_[index];
  const models::Intrinsics& k = intrinsics_.intrinsics;
  perception::Frame frame;
  frame.frame = index;
  frame.capture_time = e.capture_time;
  // Sensor frames: no EXIF rotation (the depth image would not follow it).
  frame.colour = cv::imread(e.colour_path, cv::IMREAD_COLOR | cv::IMREAD_IGNORE_ORIENTATION);
  if (frame.colour.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        Where(e.colour_path, e.where), ": cannot decode the colour image (not an image OpenCV reads)"));
  }
  if (frame.colour.cols != k.width || frame.colour.rows != k.height) {
    return absl::InvalidArgumentError(absl::StrCat(
        Where(e.colour_path, e.where), ": the colour image is ", frame.colour.cols, "x",
        frame.colour.rows, " but the intrinsics (", intrinsics_.file, ") are for ", k.width, "x",
        k.height));
  }
  if (!e.depth_path.empty()) {
    ASSIGN_OR_RETURN(const cv::Mat raw, ReadDepthImage(e.depth_path));
    if (raw.size() != frame.colour.size()) {
      return absl::InvalidArgumentError(absl::StrCat(
          e.depth_path, ": the depth image is ", raw.cols, "x", raw.rows, " but its colour image ",
          e.colour_path, " is ", frame.colour.cols, "x", frame.colour.rows,
          ": depth must be aligned to colour, pixel for pixel"));
    }
    absl::StatusOr<cv::Mat> mm = DepthToMillimetres(raw, intrinsics_.depth_scale);
    if (!mm.ok()) return absl::InvalidArgumentError(absl::StrCat(e.depth_path, ": ", mm.status().message()));
    frame.depth = *std::move(mm);
  }
  return frame;
}

absl::StatusOr<std::optional<perception::Frame>> RgbdSequenceReader::Next() {
  if (next_ >= entries_.size()) {
    if (!options_.loop || entries_.empty()) return std::optional<perception::Frame>();
    next_ = 0;
    ++loops_;
  }
  const size_t index = next_++;
  absl::StatusOr<perception::Frame> frame = ReadFrame(index);
  if (!frame.ok()) return frame.status();
  frame->frame = loops_ * entries_.size() + index;
  frame->capture_time += loop_period_ * static_cast<int64_t>(loops_);
  return std::optional<perception::Frame>(*std::move(frame));
}

}  // namespace tether::camera_input
