#pragma once
// Loading a network for one model role and checking it against the role's
// contract at start-up: the file exists, OpenCV can read it, and one forward
// pass on a dummy input gives the outputs the decoder expects. Every error
// names the configuration field and the path, so that a wrong model is a clear
// start-up failure instead of garbage (or a crash) at the first frame.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "opencv2/dnn.hpp"

namespace tether::perception {

// `path` as given, when absolute or when `models_dir` is empty; otherwise
// models_dir/path. An empty `path` is replaced by `default_file`.
std::string ResolveModelPath(const std::string& models_dir, const std::string& path,
                             const std::string& default_file);

// Which model a role asks for: the configuration field (for messages, e.g.
// "perception.face_detector.path") and the resolved file path.
struct ModelSource {
  std::string field;
  std::string path;
};

// "field "path"" for error messages.
std::string Describe(const ModelSource& source);

// Reads the network. NotFound when the file is missing or unreadable,
// InvalidArgument when OpenCV cannot parse it (garbage, truncated, an
// unsupported layer).
absl::StatusOr<cv::dnn::Net> ReadNetwork(const ModelSource& source);

// One expected output: its name in the graph and its shape.
struct OutputSpec {
  std::string name;
  std::vector<int> shape;
};

// Runs `net` once on `input` and requires exactly the outputs in `expected`
// (by name, with those shapes). InvalidArgument, naming the field, the path,
// `role` (e.g. "a yunet face detector") and what was found, otherwise; also when
// the forward pass itself throws (an input the network cannot take).
absl::Status CheckForward(const ModelSource& source, const std::string& role, cv::dnn::Net& net,
                          const cv::Mat& input, const std::vector<OutputSpec>& expected);

// "[1,3,112,112]".
std::string ShapeString(const cv::Mat& m);
std::string ShapeString(const std::vector<int>& shape);

// The dims of an n-dimensional Mat.
std::vector<int> Shape(const cv::Mat& m);

// Runs the network and returns the named outputs in the order of `names`
// (OpenCV 4.6 returns unconnected outputs sorted by name).
std::vector<cv::Mat> ForwardNamed(cv::dnn::Net& net, const std::vector<std::string>& names);

}  // namespace tether::perception
