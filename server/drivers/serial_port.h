#pragma once
// A serial port in raw 8N1 mode (termios), read with a timeout. POSIX only.
// Also works on a pseudo-terminal's slave side, which the tests use.
// Thread-compatible: one reader thread; Write may be called from it too.

#include <memory>
#include <string>
#include "absl/strings/string_view.h"

#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace tether::drivers {

class SerialPort {
 public:
  // Opens `device` (e.g. /dev/ttyACM0) at `baud` (one of the standard rates
  // 1200..921600), raw 8N1, no flow control, no modem control lines.
  // Errors: InvalidArgument for an unsupported baud rate, NotFound /
  // PermissionDenied / Unavailable from open(2), naming the device.
  static absl::StatusOr<std::unique_ptr<SerialPort>> Open(const std::string& device, int baud);
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  // Waits up to `timeout` for bytes and appends what is there to `out` (no
  // bytes on a timeout: OK). Unavailable once the device is gone (unplugged,
  // pty master closed): the caller closes and reopens.
  absl::Status Read(absl::Duration timeout, std::string* out);
  // Writes all of `bytes` (waits up to `timeout` for room).
  absl::Status Write(absl::string_view bytes, absl::Duration timeout = absl::Seconds(1));

  const std::string& device() const { return device_; }

 private:
  SerialPort(std::string device, int fd) : device_(std::move(device)), fd_(fd) {}
  std::string device_;
  int fd_ = -1;
};

// True for a baud rate Open accepts.
bool IsSupportedBaud(int baud);

}  // namespace tether::drivers
