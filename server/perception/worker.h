#pragma once
// Runs perception on its own thread at its own rate, decoupled from the
// camera: the camera thread Submit()s every frame into a single latest-frame
// slot and returns at once; the worker takes the newest frame when it is
// ready (at most rate_hz frames a second). A frame still in the slot when a
// newer one arrives is dropped and counted, never queued: when perception
// falls behind the camera, latency stays at one frame and memory at one slot.
//
// The result goes to the callback, on the worker thread. Thread-safe: Submit
// and stats from any thread.

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <thread>

#include "absl/base/thread_annotations.h"
#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"
#include "server/perception/pipeline.h"

namespace tether::perception {

class PerceptionWorker {
 public:
  using ProcessFn = std::function<absl::StatusOr<PerceptionResult>(const Frame&)>;
  using Callback = std::function<void(const Frame&, const absl::StatusOr<PerceptionResult>&)>;

  struct Stats {
    uint64_t submitted = 0;
    uint64_t processed = 0;  // results delivered (OK or not)
    uint64_t failed = 0;     // of those, errors
    uint64_t dropped = 0;    // replaced in the slot (or left there at Stop) unprocessed
  };

  // `process` runs on the worker thread; `rate_hz` > 0 caps how often it
  // starts (0 = as fast as frames come).
  PerceptionWorker(ProcessFn process, Callback callback, double rate_hz);
  // A worker that owns and runs `pipeline`.
  static std::unique_ptr<PerceptionWorker> ForPipeline(std::unique_ptr<PerceptionPipeline> pipeline,
                                                       Callback callback, double rate_hz);
  ~PerceptionWorker();  // Stop()s

  PerceptionWorker(const PerceptionWorker&) = delete;
  PerceptionWorker& operator=(const PerceptionWorker&) = delete;

  void Start();
  // Finishes the frame in progress, drops the one waiting, joins the thread.
  void Stop();

  // Puts `frame` in the slot. False when that replaced a frame that had not
  // been taken yet (which is dropped). The worker keeps the frame's cv::Mat
  // references: do not write into those buffers afterwards (clone if reused).
  bool Submit(Frame frame);

  Stats stats() const;
  // Frames waiting in the slot: 0 or 1, by construction.
  int pending() const;

 private:
  void Run();

  ProcessFn process_;
  Callback callback_;
  absl::Duration period_;
  std::unique_ptr<PerceptionPipeline> owned_pipeline_;

  mutable absl::Mutex mu_;
  std::optional<Frame> slot_ ABSL_GUARDED_BY(mu_);
  bool stopping_ ABSL_GUARDED_BY(mu_) = false;
  bool started_ ABSL_GUARDED_BY(mu_) = false;
  Stats stats_ ABSL_GUARDED_BY(mu_);
  std::thread thread_;
};

}  // namespace tether::perception
