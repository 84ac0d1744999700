#pragma once
// A token bucket: `rate_hz` calls a second on average, bursts of `burst`.
// For the heavy RPCs (IdentifyImage, UploadEnrollmentImages: perception on
// every image), so a client cannot starve the robot's own perception of CPU.
// Thread-safe.

#include <algorithm>

#include "absl/synchronization/mutex.h"
#include "absl/time/time.h"

namespace tether::service {

class RateLimiter {
 public:
  // rate_hz <= 0: unlimited.
  RateLimiter(double rate_hz, double burst) : rate_hz_(rate_hz), burst_(std::max(1.0, burst)),
                                              tokens_(burst_) {}

  // True when a call may go ahead now (and takes its token).
  bool TryAcquire(absl::Time now) {
    if (rate_hz_ <= 0) return true;
    absl::MutexLock lock(&mu_);
    if (last_ != absl::InfinitePast()) {
      tokens_ = std::min(burst_, tokens_ + absl::ToDoubleSeconds(now - last_) * rate_hz_);
    }
    last_ = now;
    if (tokens_ < 1.0) return false;
    tokens_ -= 1.0;
    return true;
  }
  double rate_hz() const { return rate_hz_; }

 private:
  const double rate_hz_;
  const double burst_;
  absl::Mutex mu_;
  double tokens_ ABSL_GUARDED_BY(mu_);
  absl::Time last_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
};

}  // namespace tether::service
