#pragma once
// Dispatches measurements from several sensors in capture-time order.
// A measurement is held until the queue's clock has passed its capture time
// plus the reorder window (the largest expected sensor latency: camera
// detections arrive about 100 ms after capture), so a late camera frame is
// still dispatched before the UWB cycles captured after it. A measurement
// that arrives later than the window is dispatched at once and counted.
// Modelled on cartographer's OrderedMultiQueue, with a bounded wait.
// Not thread-safe: the engine thread owns it.

#include <cstdint>
#include <queue>
#include <vector>

#include "absl/time/time.h"
#include "server/measurements/measurements.h"

namespace tether {

class OrderedQueue {
 public:
  explicit OrderedQueue(absl::Duration window) : window_(window) {}

  void Push(Measurement m);
  // Advances the clock and appends, in capture-time order, every measurement
  // whose capture time + window <= now.
  void Release(absl::Time now, std::vector<Measurement>* out);
  // Appends everything still queued, in order (end of input).
  void Drain(std::vector<Measurement>* out);

  size_t size() const { return heap_.size(); }
  uint64_t late() const { return late_; }

 private:
  struct Entry {
    absl::Time capture;
    uint64_t order;  // push order, breaks ties deterministically
    Measurement m;
  };
  struct Later {
    bool operator()(const Entry& a, const Entry& b) const {
      return a.capture != b.capture ? a.capture > b.capture : a.order > b.order;
    }
  };
  absl::Duration window_;
  std::priority_queue<Entry, std::vector<Entry>, Later> heap_;
  uint64_t next_order_ = 0;
  absl::Time released_until_ = absl::InfinitePast();  // capture time of the last dispatched
  uint64_t late_ = 0;
};

}  // namespace tether
