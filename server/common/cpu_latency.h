#pragma once
// A CPU wake-up latency request (Linux PM QoS, /dev/cpu_dma_latency): while
// the request's file stays open, no CPU enters an idle state whose exit
// latency exceeds the requested microseconds; closing it drops the request.
// The limit is system-wide: it lowers every wake-up on the machine (tetherd's
// hand-offs between its threads and gRPC's, and the clients' on the same
// computer) and costs power, since idle CPUs stay in shallow states or poll
// (decisions/0023, performance.md).

#include <string>

#include "absl/status/statusor.h"

namespace tether {

inline constexpr char kCpuLatencyDevice[] = "/dev/cpu_dma_latency";

class CpuLatencyRequest {
 public:
  // Requests at most `max_wakeup_us` (>= 0) for as long as the object lives.
  // Errors name the device and the system's reason (most often: only root may
  // open it, see deploy/udev/70-tether-cpu-latency.rules).
  static absl::StatusOr<CpuLatencyRequest> Hold(int max_wakeup_us,
                                                const std::string& device = kCpuLatencyDevice);

  CpuLatencyRequest(CpuLatencyRequest&& other) noexcept;
  CpuLatencyRequest& operator=(CpuLatencyRequest&& other) noexcept;
  CpuLatencyRequest(const CpuLatencyRequest&) = delete;
  CpuLatencyRequest& operator=(const CpuLatencyRequest&) = delete;
  ~CpuLatencyRequest();

  int max_wakeup_us() const { return max_wakeup_us_; }

 private:
  CpuLatencyRequest(int fd, int max_wakeup_us) : fd_(fd), max_wakeup_us_(max_wakeup_us) {}
  int fd_ = -1;
  int max_wakeup_us_ = 0;
};

// The limit in force now, over every process's requests (microseconds; the
// kernel's "no limit" is 2000000000).
absl::StatusOr<int> CurrentCpuLatencyLimitUs(const std::string& device = kCpuLatencyDevice);

}  // namespace tether
