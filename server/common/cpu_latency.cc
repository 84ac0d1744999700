#include "server/common/cpu_latency.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace tether {
namespace {

absl::Status ErrnoError(const std::string& device, const char* what, int error) {
  return absl::Status(error == EACCES || error == EPERM ? absl::StatusCode::kPermissionDenied
                                                        : absl::StatusCode::kUnavailable,
                      absl::StrCat(device, ": cannot ", what, ": ", std::strerror(error)));
}

}  // namespace

absl::StatusOr<CpuLatencyRequest> CpuLatencyRequest::Hold(int max_wakeup_us,
                                                          const std::string& device) {
  if (max_wakeup_us < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("a CPU wake-up latency is >= 0 microseconds, got ", max_wakeup_us));
  }
  const int fd = ::open(device.c_str(), O_WRONLY | O_CLOEXEC);
  if (fd < 0) return ErrnoError(device, "open it for writing", errno);
  // The device takes the value as a binary s32 (or as hex text).
  const int32_t value = max_wakeup_us;
  const ssize_t n = ::write(fd, &value, sizeof value);
  if (n != static_cast<ssize_t>(sizeof value)) {
    const int error = n < 0 ? errno : EIO;
    ::close(fd);
    return ErrnoError(device, "write the request", error);
  }
  return CpuLatencyRequest(fd, max_wakeup_us);
}

CpuLatencyRequest::CpuLatencyRequest(CpuLatencyRequest&& other) noexcept
    : fd_(std::exchange(other.fd_, -1)), max_wakeup_us_(other.max_wakeup_us_) {}

CpuLatencyRequest& CpuLatencyRequest::operator=(CpuLatencyRequest&& other) noexcept {
  if (this != &other) {
    if (fd_ >= 0) ::close(fd_);
    fd_ = std::exchange(other.fd_, -1);
    max_wakeup_us_ = other.max_wakeup_us_;
  }
  return *this;
}

CpuLatencyRequest::~CpuLatencyRequest() {
  if (fd_ >= 0) ::close(fd_);  // the kernel drops the request with the file
}

absl::StatusOr<int> CurrentCpuLatencyLimitUs(const std::string& device) {
  const int fd = ::open(device.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return ErrnoError(device, "open it for reading", errno);
  int32_t value = 0;
  const ssize_t n = ::read(fd, &value, sizeof value);
  const int error = errno;
  ::close(fd);
  if (n != static_cast<ssize_t>(sizeof value)) {
    return ErrnoError(device, "read the limit", n < 0 ? error : EIO);
  }
  return value;
}

}  // namespace tether
