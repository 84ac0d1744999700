#pragma once
// The UWB board on a serial port: opens it, speaks its protocol (the paper's
// CSV cycles, or the DWM1001 PANS shell's `lec` output), turns every good line
// into a UwbRanging stamped at capture, and survives the board going away:
// it reconnects with exponential backoff and keeps its counters.
//
// Capture time = host monotonic clock at receipt of the line's end minus the
// configured latency (docs/sensors.md says how to measure it).
//
// One thread per driver. Start/Stop from one thread; Health() from any.

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/time.h"
#include "server/common/clock.h"
#include "server/drivers/uwb_line_parser.h"
#include "server/measurements/measurements.h"

namespace tether::drivers {

enum class UwbProtocol { kCsv, kPans };

struct UwbSerialOptions {
  std::string device = "/dev/ttyACM0";
  int baud = 115200;
  UwbProtocol protocol = UwbProtocol::kCsv;
  // The configured anchors' ids, in order (PANS matches ranges by id; CSV
  // needs exactly two anchors).
  std::vector<std::string> anchor_ids;
  absl::Duration latency = absl::ZeroDuration();  // capture = receipt - latency
  // No cycle for this long while connected: degraded (and, for PANS, `lec`
  // is sent again in case the board left it).
  absl::Duration stall_timeout = absl::Seconds(1);
  absl::Duration backoff_initial = absl::Milliseconds(100);
  absl::Duration backoff_max = absl::Seconds(5);
  size_t max_line_bytes = 512;
  std::string sensor_id = "uwb";
};

// What the driver knows about its board; a copy.
struct UwbDriverHealth {
  enum class State { kStreaming, kDegraded, kDisconnected };
  State state = State::kDisconnected;
  double rate_hz = 0.0;        // cycles per second over the last 2 s
  uint64_t cycles = 0;         // good cycles delivered
  uint64_t parse_errors = 0;   // rejected lines (garbage, wrong fields, NaN, ...)
  uint64_t overlong_lines = 0;
  uint64_t ignored_lines = 0;  // comments, shell chatter
  uint64_t sequence_gaps = 0;  // cycles missing by the device's counter (CSV)
  uint64_t connects = 0;       // successful opens
  uint64_t disconnects = 0;
  std::optional<absl::Time> last_cycle_time;
  std::string last_error;      // newest parse or device error, for the status detail
};
const char* StateName(UwbDriverHealth::State state);

class UwbSerialDriver {
 public:
  using Callback = std::function<void(UwbRanging)>;

  // `clock` stamps measurements (MonotonicWallClock in production); `on_cycle`
  // runs on the driver's thread and must return quickly.
  UwbSerialDriver(UwbSerialOptions options, ClockInterface* clock, Callback on_cycle);
  ~UwbSerialDriver();  // Stop()

  void Start();
  void Stop();  // idempotent; joins the thread
  UwbDriverHealth Health() const;

 private:
  void Run();
  // One connection: returns when the device is gone or Stop() was called.
  void Serve(class SerialPort& port);
  bool EnterPansShell(SerialPort& port);  // true once `lec` was sent after a prompt
  void HandleLine(const LineFramer::Line& line, absl::Time receipt);
  void NoteError(const std::string& error, bool parse_error);
  bool Sleep(absl::Duration d);  // false when stopping

  const UwbSerialOptions options_;
  ClockInterface* const clock_;
  const Callback on_cycle_;
  absl::Notification stop_;
  std::thread thread_;
  LineFramer framer_;
  std::optional<uint64_t> last_sequence_;  // driver thread only
  uint64_t pans_cycles_ = 0;               // driver thread only

  mutable absl::Mutex mu_;
  UwbDriverHealth health_ ABSL_GUARDED_BY(mu_);
  std::vector<absl::Time> recent_ ABSL_GUARDED_BY(mu_);  // cycle times, last 2 s
};

}  // namespace tether::drivers
