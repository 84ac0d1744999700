#include "server/camera_input/capture_time.h"

#include <algorithm>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace tether::camera_input {

LiveFrameStamper::LiveFrameStamper(const ClockInterface* clock, absl::Duration latency)
    : clock_(clock != nullptr ? clock : MonotonicWallClock::Get()), latency_(latency) {}

absl::StatusOr<absl::Duration> EstimateLatency(const std::vector<LatencySample>& samples) {
  if (samples.empty()) return absl::InvalidArgumentError("no latency samples");
  std::vector<absl::Duration> d;
  for (size_t i = 0; i < samples.size(); ++i) {
    const absl::Duration latency = samples[i].received - samples[i].shown;
    if (latency < absl::ZeroDuration()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "latency sample ", i, " is negative (", absl::FormatDuration(latency),
          "): received before it was shown; the two times are not on one clock"));
    }
    d.push_back(latency);
  }
  std::sort(d.begin(), d.end());
  const size_t mid = d.size() / 2;
  return d.size() % 2 == 1 ? d[mid] : (d[mid - 1] + d[mid]) / 2;
}

}  // namespace tether::camera_input
