#include "server/measurements/measurements.h"

namespace tether {

absl::Time CaptureTime(const Measurement& m) {
  return std::visit([](const auto& x) { return x.capture_time; }, m);
}

}  // namespace tether
