#pragma once
// Capture times of camera frames (docs/camera-input.md#time).
//
// A recorded frame carries its file timestamp. A live frame is stamped by the
// rule
//
//     capture_time = host clock at receipt - the sensor's latency
//
// where "receipt" is when the driver hands the frame to this process and the
// latency (exposure middle to receipt: exposure, read-out, USB transfer,
// driver) is configured per sensor and measured once per camera model and
// mode (docs/camera-input.md says how: film a running clock on a screen, or
// an LED blinked at a known time). The host clock is MonotonicWallClock
// (server/common/clock.h): the wall clock at start-up advanced by the steady
// clock, so an NTP step of the wall clock cannot make frames go back in time
// or jump, and the stamps compare with the other sensors' host-clock stamps.

#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "server/common/clock.h"

namespace tether::camera_input {

// The rule: receipt - latency.
inline absl::Time CaptureTimeFromReceipt(absl::Time receipt, absl::Duration latency) {
  return receipt - latency;
}

// Stamps live frames: clock->Now() - latency at each call, i.e. call it as soon
// as the driver returns the frame. Thread-safe when the clock is.
class LiveFrameStamper {
 public:
  // `clock` must outlive the stamper; null = MonotonicWallClock::Get().
  LiveFrameStamper(const ClockInterface* clock, absl::Duration latency);
  absl::Time Stamp() const { return CaptureTimeFromReceipt(clock_->Now(), latency_); }
  absl::Duration latency() const { return latency_; }

 private:
  const ClockInterface* clock_;
  absl::Duration latency_;
};

// One latency measurement: the host clock's time `shown` in the scene when
// the frame was exposed (a clock on a screen read off the image, or an LED
// switched on at that host time), and when that frame was received.
struct LatencySample {
  absl::Time shown;
  absl::Time received;
};

// The median of received - shown over the samples: the latency to configure.
// InvalidArgument when there are none or one is negative (the clocks are not
// the same clock).
absl::StatusOr<absl::Duration> EstimateLatency(const std::vector<LatencySample>& samples);

}  // namespace tether::camera_input
