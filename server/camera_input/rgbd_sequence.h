#pragma once
// A recorded RGB-D sequence read frame by frame (docs/camera-input.md). Two
// layouts of a directory DIR:
//
//  folder  DIR/colour/NNNNNN.png|jpg (or DIR/color/), DIR/depth/NNNNNN.png
//          (16-bit), colour and depth paired by their frame number NNNNNN
//          (any number of digits). Capture times: DIR/times.txt when present,
//          one timestamp [s] per line for the frames in frame-number order
//          (the KITTI convention; `#` comments and blank lines skipped), else
//          a fixed frame rate: frame N at start_time + N / frame_rate_hz.
//  tum     The TUM RGB-D benchmark's: DIR/rgb.txt and DIR/depth.txt, lines
//          "timestamp filename" (filename relative to DIR; `#` comments),
//          each colour frame paired with the nearest depth frame less than
//          max_time_difference away, as TUM's associate.py does (greedily by
//          the smallest difference, each frame used once); colour frames
//          with no depth frame that close are skipped and counted.
//
// The intrinsics come from DIR/intrinsics.yaml (else intrinsics.yml,
// intrinsics.json) or the file named in the options (intrinsics.h). Depth
// images hold depth_scale units per metre (1000: RealSense millimetres; TUM:
// 5000) and are converted to the pipeline's CV_16U millimetres.
//
// Open() reads the index files and checks that every listed image exists, so
// a broken sequence fails at start-up; an image that cannot be decoded, a
// depth image that is not 16-bit single-channel, or a size that does not
// match the colour image or the intrinsics fails when that frame is read.
// Every error names the file (and the line of the index file).
//
// Capture times are the file timestamps (seconds since the Unix epoch as TUM
// writes them, parsed exactly to the nanosecond), shifted so that the first
// frame is at `start_time` when that is set.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "opencv2/core.hpp"
#include "server/camera_input/camera_source.h"
#include "server/camera_input/intrinsics.h"

namespace tether::camera_input {

enum class SequenceLayout {
  kAuto,    // tum when DIR/rgb.txt exists, else folder
  kFolder,
  kTum,
};
const char* SequenceLayoutName(SequenceLayout layout);  // "auto", "folder", "tum"

struct RgbdSequenceOptions {
  SequenceLayout layout = SequenceLayout::kAuto;
  // "" = DIR/intrinsics.yaml, DIR/intrinsics.yml or DIR/intrinsics.json (the
  // first that exists); a relative path is taken relative to DIR.
  std::string intrinsics_path;
  // Overrides the intrinsics file's depth_scale [units per metre].
  std::optional<double> depth_scale;
  // folder layout without times.txt: frames per second (must then be > 0).
  double frame_rate_hz = 0.0;
  // Set: every capture time is shifted so that the first frame is at this
  // time (e.g. the engine's start, to replay a recording as if live). Unset:
  // the file timestamps as they are (fixed rate: frame N at the epoch + N / rate).
  std::optional<absl::Time> start_time;
  // tum layout: a colour and a depth frame further apart than this are not a pair.
  absl::Duration max_time_difference = absl::Milliseconds(20);
  // Restart from the first frame at the end instead of ending (times keep
  // increasing by the sequence's length plus one frame period).
  bool loop = false;
};

// One frame of the sequence as listed.
struct SequenceEntry {
  absl::Time capture_time;
  std::string colour_path;
  std::string depth_path;  // "" = no depth for this frame
  std::string where;       // the index line it came from ("DIR/rgb.txt:12"), else the path
};

// One "timestamp filename" line of a TUM index file.
struct IndexLine {
  absl::Time time;
  std::string file;  // as written (relative to the sequence directory)
  int line = 0;      // 1-based
};

// Parses a timestamp in seconds: digits with an optional fraction
// ("1305031102.175304") exactly to the nanosecond (further digits are
// truncated), else any finite non-negative decimal number SimpleAtod reads
// ("1.3e9"). nullopt when it is not one.
std::optional<absl::Time> ParseTimestamp(const std::string& text);

// Reads a TUM index file (rgb.txt, depth.txt). InvalidArgument naming the file
// and line of the first malformed line (not two fields, a bad timestamp);
// NotFound when the file cannot be opened.
absl::StatusOr<std::vector<IndexLine>> ReadTumIndex(const std::string& path);

// TUM's associate.py: every (colour, depth) pair with |t_c - t_d| <
// max_difference, taken greedily from the smallest difference, each index used
// once; returned sorted by colour time. Inputs need not be sorted.
std::vector<std::pair<size_t, size_t>> AssociateByTime(const std::vector<absl::Time>& colour,
                                                       const std::vector<absl::Time>& depth,
                                                       absl::Duration max_difference);

// A 16-bit depth image in `depth_scale` units per metre to CV_16UC1
// millimetres (rounded; 0 stays 0 = invalid; beyond 65.535 m becomes 0).
// InvalidArgument when `raw` is not CV_16UC1 or the scale is not > 0.
absl::StatusOr<cv::Mat> DepthToMillimetres(const cv::Mat& raw, double depth_scale);

// Reads one depth image file: must decode to 16-bit single-channel.
// Errors name the file and, for the wrong type, what it is.
absl::StatusOr<cv::Mat> ReadDepthImage(const std::string& path);

class RgbdSequenceReader final : public CameraSourceInterface {
 public:
  static absl::StatusOr<std::unique_ptr<RgbdSequenceReader>> Open(
      const std::string& dir, const RgbdSequenceOptions& options = {});

  const CameraInfo& info() const override { return info_; }
  absl::StatusOr<std::optional<perception::Frame>> Next() override;

  // Random access: frame `index` of entries() (frame = index). Errors as Next().
  absl::StatusOr<perception::Frame> ReadFrame(size_t index) const;
  // Back to the first frame.
  void Rewind() { next_ = 0; loops_ = 0; }

  SequenceLayout layout() const { return layout_; }
  const SequenceIntrinsics& intrinsics() const { return intrinsics_; }
  const std::vector<SequenceEntry>& entries() const { return entries_; }
  size_t size() const { return entries_.size(); }
  // tum layout: colour frames without a depth frame within max_time_difference.
  int unmatched_colour_frames() const { return unmatched_colour_; }

 private:
  RgbdSequenceReader() = default;
  absl::Status OpenFolder(const std::string& dir);
  absl::Status OpenTum(const std::string& dir);

  std::string dir_;
  RgbdSequenceOptions options_;
  SequenceLayout layout_ = SequenceLayout::kFolder;
  SequenceIntrinsics intrinsics_;
  CameraInfo info_;
  std::vector<SequenceEntry> entries_;
  int unmatched_colour_ = 0;
  size_t next_ = 0;
  uint64_t loops_ = 0;
  absl::Duration loop_period_ = absl::ZeroDuration();
};

}  // namespace tether::camera_input
