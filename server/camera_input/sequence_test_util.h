#pragma once
// Test helpers: RGB-D sequences written into a temporary directory, in both
// layouts, from colour images and depth maps in metres.

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"
#include "opencv2/core.hpp"
#include "opencv2/imgcodecs.hpp"
#include "server/camera_input/intrinsics.h"

namespace tether::camera_input::testing {

// A fresh directory under the test's temporary directory, removed at the end.
class ScopedTempDir {
 public:
  explicit ScopedTempDir(const std::string& name) {
    static int counter = 0;
    const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string test = info ? info->name() : "x";
    std::replace(test.begin(), test.end(), '/', '_');  // parameterised tests: Name/Param
    path_ = (std::filesystem::path(::testing::TempDir()) /
             absl::StrCat("tether_camera_input_", test, "_", name, "_", ::getpid(), "_",
                          counter++))
                .string();
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
  }
  ~ScopedTempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  const std::string& path() const { return path_; }
  std::string operator/(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

inline void WriteText(const std::string& path, const std::string& text) {
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  std::ofstream out(path, std::ios::binary);
  out << text;
  ASSERT_TRUE(out.good()) << path;
}

// "1305031102.175304" (TUM: seconds with six decimals).
inline std::string TumTimestamp(absl::Time t) {
  const int64_t us = absl::ToUnixMicros(t);
  return absl::StrFormat("%d.%06d", us / 1000000, us % 1000000);
}

struct TestFrame {
  cv::Mat colour;    // BGR
  cv::Mat depth_m;   // CV_32F metres (0 = none); empty = no depth file
  absl::Time time;
};

// Depth in metres to the file's units (depth_scale per metre), 16-bit.
inline cv::Mat DepthUnits(const cv::Mat& depth_m, double depth_scale) {
  cv::Mat units;
  depth_m.convertTo(units, CV_16U, depth_scale);
  return units;
}

inline void WriteImage(const std::string& path, const cv::Mat& image) {
  std::filesystem::create_directories(std::filesystem::path(path).parent_path());
  ASSERT_TRUE(cv::imwrite(path, image)) << path;
}

// DIR/colour/NNNNNN.png, DIR/depth/NNNNNN.png, DIR/intrinsics.yaml and, with
// `times`, DIR/times.txt (seconds since the epoch, nine decimals).
inline void WriteFolderSequence(const std::string& dir, const std::vector<TestFrame>& frames,
                                const SequenceIntrinsics& k, bool times, int first_number = 0,
                                const std::string& colour_ext = ".png") {
  WriteText(dir + "/intrinsics.yaml", FormatIntrinsics(k));
  std::string times_txt = "# capture time [s] of each frame, in frame-number order\n";
  for (size_t i = 0; i < frames.size(); ++i) {
    const std::string stem = absl::StrFormat("%06d", first_number + static_cast<int>(i));
    WriteImage(dir + "/colour/" + stem + colour_ext, frames[i].colour);
    if (!frames[i].depth_m.empty()) {
      WriteImage(dir + "/depth/" + stem + ".png", DepthUnits(frames[i].depth_m, k.depth_scale));
    }
    const int64_t ns = absl::ToUnixNanos(frames[i].time);
    absl::StrAppendFormat(&times_txt, "%d.%09d\n", ns / 1000000000, ns % 1000000000);
  }
  std::filesystem::create_directories(dir + "/depth");
  if (times) WriteText(dir + "/times.txt", times_txt);
}

// The TUM layout: DIR/rgb/T.png, DIR/depth/T.png, rgb.txt and depth.txt (with
// TUM's three comment lines). Each depth frame is stamped depth_offset after
// its colour frame; `decoys` adds, per frame, a depth frame decoy_offset away
// holding a wrong depth (the association must not pick it).
inline void WriteTumSequence(const std::string& dir, const std::vector<TestFrame>& frames,
                             const SequenceIntrinsics& k, absl::Duration depth_offset,
                             absl::Duration decoy_offset = absl::ZeroDuration()) {
  WriteText(dir + "/intrinsics.yaml", FormatIntrinsics(k));
  std::string rgb = "# color images\n# file: 'test.bag'\n# timestamp filename\n";
  std::string depth = "# depth maps\n# file: 'test.bag'\n# timestamp filename\n";
  for (const TestFrame& f : frames) {
    const std::string tc = TumTimestamp(f.time);
    WriteImage(dir + "/rgb/" + tc + ".png", f.colour);
    absl::StrAppend(&rgb, tc, " rgb/", tc, ".png\n");
    if (f.depth_m.empty()) continue;
    const std::string td = TumTimestamp(f.time + depth_offset);
    WriteImage(dir + "/depth/" + td + ".png", DepthUnits(f.depth_m, k.depth_scale));
    absl::StrAppend(&depth, td, " depth/", td, ".png\n");
    if (decoy_offset != absl::ZeroDuration()) {
      const std::string tx = TumTimestamp(f.time + decoy_offset);
      cv::Mat wrong = f.depth_m * 3.0;
      WriteImage(dir + "/depth/" + tx + ".png", DepthUnits(wrong, k.depth_scale));
      absl::StrAppend(&depth, tx, " depth/", tx, ".png\n");
    }
  }
  WriteText(dir + "/rgb.txt", rgb);
  WriteText(dir + "/depth.txt", depth);
}

}  // namespace tether::camera_input::testing
