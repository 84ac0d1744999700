#pragma once
// Where measurements come from: the simulator, a recording, or (later) the
// serial and camera drivers. A source is polled by the engine thread.

#include <memory>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/common/clock.h"
#include "server/config/config.h"
#include "server/measurements/measurements.h"

namespace tether {
namespace v1 {
class LogRecord;  // proto/tether/v1/recording.proto
}  // namespace v1

// The followed operator changes ("" = none).
struct TargetChange {
  std::string operator_name;
  // Identity templates (L2-normalised embeddings) for the tracker's evidence.
  std::vector<std::vector<float>> face_templates;
  std::vector<std::vector<float>> body_templates;
};

struct SourceEvent {
  absl::Time available_time;  // when the engine may see it (capture + latency)
  std::variant<Measurement, GroundTruth, TargetChange> payload;
};

// What a source's drivers know about one sensor (a live source only).
struct SourceSensorHealth {
  enum class State { kStreaming, kDegraded, kDisconnected };
  std::string id;  // "uwb", "camera"
  State state = State::kDisconnected;
  double rate_hz = 0.0;  // as the driver receives it
  uint64_t errors = 0;   // parse and device errors (rejected lines, failed frames)
  std::string detail;    // e.g. "reconnected 2 times; last error: byte 812: ..."
};

// Polled by the engine thread only: thread-compatible, except SensorHealth().
class SourceInterface {
 public:
  virtual ~SourceInterface() = default;
  virtual std::string name() const = 0;  // "simulator", "replay", ...
  // The source's own time at the engine's start; the engine's clock runs from it.
  virtual absl::Time start_time() const = 0;
  // Appends every event with available_time <= until, in that order. Returns
  // false once the source has ended (no event will follow).
  virtual bool Poll(absl::Time until, std::vector<SourceEvent>* out) = 0;
  // When the next event will be available, if the source knows (the
  // simulator does; live sensors do not): the engine wakes for it instead of
  // finding it at its next poll, up to kLoopPeriod later.
  virtual std::optional<absl::Time> NextAvailableTime() const { return std::nullopt; }
  // True when the events are already in dispatch order (a recording): the
  // engine then bypasses its reorder queue so a replay reproduces exactly.
  virtual bool in_dispatch_order() const { return false; }
  // Largest capture-to-available latency of its sensors (the reorder window).
  virtual absl::Duration max_latency() const = 0;
  // For a recording: the source it was recorded from ("simulator", ...).
  virtual std::string recorded_source() const { return ""; }
  // The operator a simulated scene follows from the start, with templates.
  virtual std::optional<TargetChange> SimulatedOperator() const { return std::nullopt; }
  // The drivers' view of their sensors; empty for the simulator and replay.
  // Thread-safe (called by Engine::Status() on the caller's thread).
  virtual std::vector<SourceSensorHealth> SensorHealth() const { return {}; }
};

// The built-in simulator (server/sim) as a source.
absl::StatusOr<std::unique_ptr<SourceInterface>> MakeSimulatorSource(
    const config::TetherConfig& config, absl::Time start_time);

// The robot's own sensors (source: serial): the UWB board on its serial port
// and the RGB-D camera (camera_input) through perception, stamped with `clock`
// (MonotonicWallClock in tetherd). Starts the drivers. Sets config->camera's
// intrinsics to the camera's own, so the tracker must be made after this.
absl::StatusOr<std::unique_ptr<SourceInterface>> MakeLiveSource(config::TetherConfig* config,
                                                                ClockInterface* clock);

// A recording (server/recording) as a source: its inputs, target changes and
// ground truth in file order.
absl::StatusOr<std::unique_ptr<SourceInterface>> MakeReplaySource(const std::string& path);
// The same over records already read (`path` names them in errors).
absl::StatusOr<std::unique_ptr<SourceInterface>> MakeReplaySource(
    const std::vector<v1::LogRecord>& records, const std::string& path);

}  // namespace tether
