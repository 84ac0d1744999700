#pragma once
// tetherd / tether configuration: a YAML file with a fixed schema
// (docs/configuration.md). Every problem (unknown key, wrong type, value out
// of range, missing required value) is reported with file, line, column and
// the key path, all problems at once.
// Thread-compatible; no global state.

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/models/camera.h"
#include "server/models/uwb.h"

namespace tether::config {

// Which measurement source drives the engine.
enum class SourceKind { kSimulator, kReplay, kSerial };

struct SimulatorConfig {
  uint64_t seed = 1;
  std::string scenario = "default";  // a named scene (server/sim/scenarios)
  double uwb_rate_hz = 50.0;         // 50-100 Hz
  double camera_rate_hz = 15.0;      // 15-30 Hz
  double camera_latency_s = 0.1;     // capture -> detections available
  int bystanders = 2;
  double realtime_factor = 1.0;      // 1 = wall-clock pace; 0 = as fast as possible
  double duration_s = 0.0;           // 0 = loop forever
};

struct ServiceConfig {
  std::string listen = "127.0.0.1:50051";
  int max_streams = 256;                  // concurrent server streams
  int max_message_bytes = 4 * 1024 * 1024;
  double max_rate_hz_default = 0.0;       // 0 = every update
  absl::Duration heartbeat = absl::Seconds(1);
};

struct FusionConfig {
  // Pair a camera fix with the UWB fix only when they agree at this probability.
  double gate_probability = 0.99;
  // A camera fix older than this relative to the UWB fix is not paired.
  absl::Duration max_pairing_gap = absl::Milliseconds(150);
};

struct TetherConfig {
  std::string source_file;  // where it came from ("" = built-in defaults)
  SourceKind source = SourceKind::kSimulator;
  std::string replay_file;  // source: replay
  models::UwbConfig uwb = models::UwbConfig::PaperDefault();
  models::CameraConfig camera = models::CameraConfig::PaperDefault();
  FusionConfig fusion;
  SimulatorConfig simulator;
  ServiceConfig service;
  std::string database = "";  // operator store path ("" = in memory)
};

// The built-in defaults: simulator source, the paper's sensor parameters.
TetherConfig DefaultConfig();

// One problem found in a configuration file.
struct ConfigProblem {
  int line = 0;    // 1-based, 0 if unknown
  int column = 0;  // 1-based
  std::string path;     // e.g. "uwb.anchors[1].sigma_m"
  std::string message;  // e.g. "must be > 0, got -0.1"
};

// Parses YAML text. On failure returns InvalidArgument whose message lists every
// problem, one per line, as "FILE:LINE:COL: PATH: MESSAGE".
absl::StatusOr<TetherConfig> ParseConfig(const std::string& yaml_text,
                                         const std::string& file_name = "<config>");
absl::StatusOr<TetherConfig> LoadConfigFile(const std::string& path);

// Lower-level variant for tests: every problem, unformatted.
std::vector<ConfigProblem> ValidateConfig(const std::string& yaml_text, TetherConfig* out);

}  // namespace tether::config
