#pragma once
// Time sources. Everything that needs "now" takes a ClockInterface so tests and
// replay can run on a fake clock. Thread-safe.

#include <cstdint>

#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"

namespace tether {

class ClockInterface {
 public:
  virtual ~ClockInterface() = default;
  // Wall-clock time (used for measurement and publish stamps on the wire).
  virtual absl::Time Now() const = 0;
};

// The real clock.
class RealClock final : public ClockInterface {
 public:
  absl::Time Now() const override { return absl::Now(); }
  static RealClock* Get();
};

// Wall-clock time that never jumps: the wall clock read once at construction,
// advanced by the monotonic (steady) clock. Sensor drivers stamp with it, so
// an NTP step or a manual clock change cannot reorder measurements.
class MonotonicWallClock final : public ClockInterface {
 public:
  MonotonicWallClock();
  absl::Time Now() const override;
  static MonotonicWallClock* Get();

 private:
  const absl::Time wall_start_;
  const int64_t steady_start_ns_;
};

// A clock that moves only when told to. Thread-safe.
class FakeClock final : public ClockInterface {
 public:
  explicit FakeClock(absl::Time start = absl::UnixEpoch() + absl::Hours(24 * 365 * 50))
      : now_(start) {}
  absl::Time Now() const override;
  void Advance(absl::Duration d);
  void Set(absl::Time t);

 private:
  mutable absl::Mutex mu_;
  absl::Time now_ ABSL_GUARDED_BY(mu_);
};

}  // namespace tether
