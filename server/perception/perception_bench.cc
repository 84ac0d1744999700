#include "server/perception/perception_bench.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/core/utility.hpp"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"
#include "server/config/config.h"
#include "server/perception/assets.h"
#include "server/perception/model_loading.h"
#include "server/perception/pipeline.h"

namespace tether::perception {
namespace {

struct BenchArgs {
  std::string config_path;
  std::string image_path;
  int iterations = 30;
  int warmup = 3;
  int threads = -1;  // OpenCV's default
  bool alternatives = true;
  bool help = false;
};

bool ParseCount(const std::string& flag, const std::string& text, int min, int* out,
                std::ostream& err) {
  int v = 0;
  if (!absl::SimpleAtoi(text, &v) || v < min) {
    err << "tether perception-bench: " << flag << ": expected an integer >= " << min << ", got \""
        << text << "\"\n";
    return false;
  }
  *out = v;
  return true;
}

// 0 OK, 2 bad arguments.
int ParseArgs(absl::Span<const std::string> args, BenchArgs* parsed, std::ostream& err) {
  for (size_t i = 0; i < args.size(); ++i) {
    std::string name = args[i];
    std::string value;
    bool has_value = false;
    if (const size_t eq = name.find('='); name.rfind("--", 0) == 0 && eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
      has_value = true;
    }
    auto take = [&]() -> bool {
      if (has_value) return true;
      if (i + 1 >= args.size()) {
        err << "tether perception-bench: " << name << ": missing value\n";
        return false;
      }
      value = args[++i];
      return true;
    };
    if (name == "--help" || name == "-h") {
      parsed->help = true;
    } else if (name == "--no-alternatives" && !has_value) {
      parsed->alternatives = false;
    } else if (name == "--config") {
      if (!take()) return 2;
      parsed->config_path = value;
    } else if (name == "--image") {
      if (!take()) return 2;
      parsed->image_path = value;
    } else if (name == "--iterations") {
      if (!take() || !ParseCount(name, value, 1, &parsed->iterations, err)) return 2;
    } else if (name == "--warmup") {
      if (!take() || !ParseCount(name, value, 0, &parsed->warmup, err)) return 2;
    } else if (name == "--threads") {
      if (!take() || !ParseCount(name, value, 1, &parsed->threads, err)) return 2;
    } else {
      err << "tether perception-bench: unknown argument \"" << args[i] << "\"\n\n"
          << PerceptionBenchUsage();
      return 2;
    }
  }
  return 0;
}

// Nearest-rank percentile.
double Percentile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const size_t rank = static_cast<size_t>(std::ceil(q * v.size()));
  return v[std::clamp<size_t>(rank, 1, v.size()) - 1];
}

// The 1-minute load average: other work on the machine inflates the timings.
std::string LoadAverage() {
  std::ifstream in("/proc/loadavg");
  std::string one;
  in >> one;
  return one.empty() ? "unknown" : one;
}

std::string CpuName() {
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("model name", 0) == 0) {
      const size_t colon = line.find(':');
      if (colon != std::string::npos) return line.substr(colon + 2);
    }
  }
  return "unknown CPU";
}

// A configured model path that is missing is looked up in the assets and the
// fetched-models directory under the same file name.
void FindModel(const std::string& models_dir, std::string* path, const std::string& default_file) {
  const std::string resolved = ResolveModelPath(models_dir, *path, default_file);
  if (resolved.empty() || FileExists(resolved)) return;
  const std::string file = resolved.substr(resolved.find_last_of('/') + 1);
  for (const std::string& candidate : {AssetModel(file), FetchedModel(file)}) {
    if (FileExists(candidate)) {
      *path = candidate;
      return;
    }
  }
}

void FindModels(config::PerceptionConfig* c) {
  FindModel(c->models_dir, &c->face_detector.path, DefaultFaceDetectorFile(c->face_detector.kind));
  if (c->face_detector.kind == config::FaceDetectorKind::kRfb320) {
    FindModel(c->models_dir, &c->face_detector.landmark_path, "fr_landmark.onnx");
  }
  if (c->face_embedder.kind == config::FaceEmbedderKind::kArcFace) {
    FindModel(c->models_dir, &c->face_embedder.path, "fr_feature.onnx");
  }
  if (c->body_embedder.kind == config::BodyEmbedderKind::kOsnet) {
    FindModel(c->models_dir, &c->body_embedder.path, "osnet_x0_25_msmt17.onnx");
  }
  if (c->pose.kind == config::PoseEstimatorKind::kOpenPose) {
    FindModel(c->models_dir, &c->pose.path,
              "tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb");
  }
}

struct Samples {
  std::vector<double> face_detect, face_embed, pose, body_embed, total;
  std::vector<double> face_embed_each, body_embed_each;
  size_t faces = 0, people = 0;
};

// 0 OK, 1 failure.
int Bench(const std::string& label, config::PerceptionConfig perception,
          const models::CameraConfig& camera, const cv::Mat& colour, const cv::Mat& depth,
          const BenchArgs& args, std::ostream& out, std::ostream& err) {
  FindModels(&perception);
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> pipeline =
      PerceptionPipeline::Create(perception, camera);
  if (!pipeline.ok()) {
    err << "tether perception-bench: " << label << ": " << pipeline.status().message() << "\n";
    return 1;
  }
  Samples s;
  for (int i = 0; i < args.warmup + args.iterations; ++i) {
    absl::StatusOr<PerceptionResult> r = (*pipeline)->Process(colour, depth);
    if (!r.ok()) {
      err << "tether perception-bench: " << label << ": " << r.status().message() << "\n";
      return 1;
    }
    if (i < args.warmup) continue;
    const StageLatency& l = r->latency;
    s.face_detect.push_back(l.face_detect_ms);
    s.face_embed.push_back(l.face_embed_ms);
    s.pose.push_back(l.pose_ms);
    s.body_embed.push_back(l.body_embed_ms);
    s.total.push_back(l.total_ms);
    s.faces = r->faces.size();
    s.people = r->people.size();
    if (!r->faces.empty()) s.face_embed_each.push_back(l.face_embed_ms / r->faces.size());
    if (!r->people.empty()) s.body_embed_each.push_back(l.body_embed_ms / r->people.size());
  }
  out << label << "  [" << (*pipeline)->Describe() << "]  faces " << s.faces << ", people "
      << s.people << "\n";
  auto row = [&](const char* stage, const std::vector<double>& v) {
    out << absl::StrFormat("  %-22s median %8.2f ms   p90 %8.2f ms\n", stage, Percentile(v, 0.5),
                           Percentile(v, 0.9));
  };
  if (perception.face_detector.kind != config::FaceDetectorKind::kNone) {
    row("face detect", s.face_detect);
  }
  if (perception.face_embedder.kind != config::FaceEmbedderKind::kNone) {
    row("face embed (frame)", s.face_embed);
    if (!s.face_embed_each.empty()) row("face embed (per face)", s.face_embed_each);
  }
  if (perception.pose.kind != config::PoseEstimatorKind::kNone) row("pose", s.pose);
  if (perception.body_embedder.kind != config::BodyEmbedderKind::kNone) {
    row("body embed (frame)", s.body_embed);
    if (!s.body_embed_each.empty()) row("body embed (per body)", s.body_embed_each);
  }
  row("total", s.total);
  return 0;
}

config::PerceptionConfig Only(const config::PerceptionConfig& base) {
  config::PerceptionConfig c = base;
  c.face_detector.kind = config::FaceDetectorKind::kNone;
  c.face_embedder.kind = config::FaceEmbedderKind::kNone;
  c.body_embedder.kind = config::BodyEmbedderKind::kNone;
  c.pose.kind = config::PoseEstimatorKind::kNone;
  return c;
}

}  // namespace

std::string PerceptionBenchUsage() {
  return "Usage: tether perception-bench [--config FILE] [--image FILE] [--iterations N]\n"
         "                               [--warmup N] [--threads N] [--no-alternatives]\n"
         "Per-stage latency of the perception pipeline on a real photo resized to the\n"
         "camera resolution (camera.width x camera.height, default 848x480): median and\n"
         "90th percentile per frame and per face / person (docs/perception.md).\n\n"
         "  --config FILE      configuration (perception and camera sections; default:\n"
         "                     the built-in defaults)\n"
         "  --image FILE       photo (default: the assets' facerec_two_people.jpg)\n"
         "  --iterations N     timed frames per configuration (default 30)\n"
         "  --warmup N         untimed frames first (default 3)\n"
         "  --threads N        OpenCV threads (default: OpenCV's choice)\n"
         "  --no-alternatives  time only the configured pipeline, not every other\n"
         "                     adapter of each role\n"
         "  --help             this text\n";
}

int RunPerceptionBenchCommand(absl::Span<const std::string> args, std::ostream& out,
                              std::ostream& err) {
  BenchArgs parsed;
  if (const int rc = ParseArgs(args, &parsed, err); rc != 0) return rc;
  if (parsed.help) {
    out << PerceptionBenchUsage();
    return 0;
  }
  config::TetherConfig config;
  if (!config::LoadToolConfig("tether perception-bench", parsed.config_path, err, &config)) {
    return 2;
  }
  if (parsed.threads > 0) cv::setNumThreads(parsed.threads);
  const std::string image_path =
      parsed.image_path.empty() ? AssetImage("facerec_two_people.jpg") : parsed.image_path;
  const cv::Mat photo = cv::imread(image_path, cv::IMREAD_COLOR);
  if (photo.empty()) {
    err << "tether perception-bench: cannot read the image \"" << image_path
        << "\" (set TETHER_ASSETS_DIR or give --image)\n";
    return 1;
  }
  const models::Intrinsics& k = config.camera.intrinsics;
  cv::Mat colour;
  cv::resize(photo, colour, cv::Size(k.width, k.height), 0, 0, cv::INTER_AREA);
  // Everyone 2 m away: enough for the 3-D stage to run on every keypoint.
  const cv::Mat depth(colour.size(), CV_16UC1, cv::Scalar(2000));

  out << "perception-bench: " << colour.cols << "x" << colour.rows << " from " << image_path << "; "
      << parsed.iterations << " frames after " << parsed.warmup << " warm-up; CPU " << CpuName()
      << ", " << cv::getNumberOfCPUs() << " logical CPUs, OpenCV " << CV_VERSION << " with "
      << cv::getNumThreads() << " threads; load average " << LoadAverage() << "\n\n";

  const config::PerceptionConfig& p = config.perception;
  if (Bench("configured", p, config.camera, colour, depth, parsed, out, err) != 0) return 1;
  if (!parsed.alternatives) return 0;

  // Every adapter of every role alone, so each stage's cost is its own.
  std::vector<std::pair<std::string, config::PerceptionConfig>> runs;
  for (auto [name, kind] : {std::pair{"yunet", config::FaceDetectorKind::kYuNet},
                            std::pair{"blazeface", config::FaceDetectorKind::kBlazeFace},
                            std::pair{"rfb320", config::FaceDetectorKind::kRfb320}}) {
    config::PerceptionConfig c = Only(p);
    c.face_detector.kind = kind;
    if (kind != p.face_detector.kind) c.face_detector.path.clear();
    runs.emplace_back(absl::StrCat("face detector ", name, " alone"), c);
  }
  for (auto [name, kind] : {std::pair{"openpose", config::PoseEstimatorKind::kOpenPose},
                            std::pair{"hog", config::PoseEstimatorKind::kHog}}) {
    config::PerceptionConfig c = Only(p);
    c.pose.kind = kind;
    if (kind != p.pose.kind) c.pose.path.clear();
    runs.emplace_back(absl::StrCat("pose ", name, " alone"), c);
  }
  // Embedders need their detector's output: pose (openpose) for bodies.
  for (auto [name, kind] : {std::pair{"osnet", config::BodyEmbedderKind::kOsnet},
                            std::pair{"histogram", config::BodyEmbedderKind::kHistogram}}) {
    config::PerceptionConfig c = Only(p);
    c.pose = p.pose;
    c.body_embedder.kind = kind;
    if (kind != p.body_embedder.kind) c.body_embedder.path.clear();
    runs.emplace_back(absl::StrCat("body embedder ", name, " (with the configured pose)"), c);
  }
  int rc = 0;
  for (const auto& [label, c] : runs) {
    out << "\n";
    // One missing model does not stop the others.
    if (Bench(label, c, config.camera, colour, depth, parsed, out, err) != 0) rc = 1;
  }
  return rc;
}

int RunPerceptionBenchCommand(int argc, char** argv) {
  std::vector<std::string> args;
  for (int i = 1; i < argc; ++i) args.push_back(argv[i]);
  return RunPerceptionBenchCommand(args, std::cout, std::cerr);
}

}  // namespace tether::perception
