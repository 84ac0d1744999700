#include "server/drivers/serial_port.h"

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace tether::drivers {
namespace {

struct BaudEntry {
  int baud;
  speed_t constant;
};
constexpr BaudEntry kBauds[] = {
    {1200, B1200},     {2400, B2400},     {4800, B4800},     {9600, B9600},
    {19200, B19200},   {38400, B38400},   {57600, B57600},   {115200, B115200},
    {230400, B230400}, {460800, B460800}, {921600, B921600},
};

absl::Status ErrnoStatus(int err, const std::string& what) {
  const std::string message = absl::StrCat(what, ": ", std::strerror(err));
  switch (err) {
    case ENOENT:
    case ENXIO:
    case ENODEV:
      return absl::NotFoundError(message);
    case EACCES:
    case EPERM:
      return absl::PermissionDeniedError(message);
    default:
      return absl::UnavailableError(message);
  }
}

int PollTimeoutMs(absl::Duration timeout) {
  if (timeout <= absl::ZeroDuration()) return 0;
  const int64_t ms = absl::ToInt64Milliseconds(absl::Ceil(timeout, absl::Milliseconds(1)));
  return ms > 60000 ? 60000 : static_cast<int>(ms);
}

}  // namespace

bool IsSupportedBaud(int baud) {
  for (const BaudEntry& e : kBauds) {
    if (e.baud == baud) return true;
  }
  return false;
}

absl::StatusOr<std::unique_ptr<SerialPort>> SerialPort::Open(const std::string& device, int baud) {
  speed_t speed = 0;
  bool found = false;
  for (const BaudEntry& e : kBauds) {
    if (e.baud == baud) {
      speed = e.constant;
      found = true;
    }
  }
  if (!found) {
    return absl::InvalidArgumentError(
        absl::StrCat("serial.baud: unsupported rate ", baud, " (1200-921600, standard rates)"));
  }
  const int fd = ::open(device.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) return ErrnoStatus(errno, absl::StrCat("serial device ", device));
  termios tio{};
  if (::tcgetattr(fd, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    return ErrnoStatus(err, absl::StrCat(device, " is not a terminal (tcgetattr)"));
  }
  ::cfmakeraw(&tio);  // 8 data bits, no parity, no echo, no line editing
  tio.c_cflag &= ~(CSTOPB | CRTSCTS);  // 1 stop bit, no hardware flow control
  tio.c_cflag |= CLOCAL | CREAD;       // ignore modem lines
  tio.c_iflag &= ~(IXON | IXOFF | IXANY);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0 ||
      ::tcsetattr(fd, TCSANOW, &tio) != 0) {
    const int err = errno;
    ::close(fd);
    return ErrnoStatus(err, absl::StrCat(device, ": cannot set raw 8N1 at ", baud, " baud"));
  }
  ::tcflush(fd, TCIFLUSH);  // stale bytes from before we opened it
  return std::unique_ptr<SerialPort>(new SerialPort(device, fd));
}

SerialPort::~SerialPort() {
  if (fd_ >= 0) ::close(fd_);
}

absl::Status SerialPort::Read(absl::Duration timeout, std::string* out) {
  pollfd p{fd_, POLLIN, 0};
  const int n = ::poll(&p, 1, PollTimeoutMs(timeout));
  if (n < 0) {
    if (errno == EINTR) return absl::OkStatus();
    return ErrnoStatus(errno, absl::StrCat(device_, ": poll"));
  }
  if (n == 0) return absl::OkStatus();
  if (p.revents & POLLIN) {
    char buf[4096];
    const ssize_t got = ::read(fd_, buf, sizeof buf);
    if (got > 0) {
      out->append(buf, static_cast<size_t>(got));
      return absl::OkStatus();
    }
    if (got < 0 && (errno == EAGAIN || errno == EINTR)) return absl::OkStatus();
    if (got < 0) return ErrnoStatus(errno, absl::StrCat(device_, ": read"));
    return absl::UnavailableError(absl::StrCat(device_, ": end of file (device gone)"));
  }
  if (p.revents & (POLLHUP | POLLERR | POLLNVAL)) {
    return absl::UnavailableError(absl::StrCat(device_, ": hung up (device gone)"));
  }
  return absl::OkStatus();
}

absl::Status SerialPort::Write(absl::string_view bytes, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd_, bytes.data(), bytes.size());
    if (n > 0) {
      bytes.remove_prefix(static_cast<size_t>(n));
      continue;
    }
    if (n < 0 && errno != EAGAIN && errno != EINTR) {
      return ErrnoStatus(errno, absl::StrCat(device_, ": write"));
    }
    const absl::Duration left = deadline - absl::Now();
    if (left <= absl::ZeroDuration()) {
      return absl::UnavailableError(absl::StrCat(device_, ": write timed out"));
    }
    pollfd p{fd_, POLLOUT, 0};
    ::poll(&p, 1, PollTimeoutMs(left));
  }
  return absl::OkStatus();
}

}  // namespace tether::drivers
