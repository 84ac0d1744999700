#include "server/common/clock.h"

#include <chrono>

namespace tether {
namespace {
int64_t SteadyNanos() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}
}  // namespace

MonotonicWallClock::MonotonicWallClock() : wall_start_(absl::Now()), steady_start_ns_(SteadyNanos()) {}

absl::Time MonotonicWallClock::Now() const {
  return wall_start_ + absl::Nanoseconds(SteadyNanos() - steady_start_ns_);
}

MonotonicWallClock* MonotonicWallClock::Get() {
  static MonotonicWallClock* clock = new MonotonicWallClock();
  return clock;
}

RealClock* RealClock::Get() {
  static RealClock* clock = new RealClock();
  return clock;
}

absl::Time FakeClock::Now() const {
  absl::MutexLock lock(&mu_);
  return now_;
}

void FakeClock::Advance(absl::Duration d) {
  absl::MutexLock lock(&mu_);
  now_ += d;
}

void FakeClock::Set(absl::Time t) {
  absl::MutexLock lock(&mu_);
  now_ = t;
}

}  // namespace tether
