#include "server/service/listen_address.h"

#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace tether::service {
namespace {

using ::testing::HasSubstr;

// A fresh private directory under TMPDIR (or /tmp), removed with its files.
class TempDir {
 public:
  TempDir() {
    const char* base = std::getenv("TMPDIR");
    std::string pattern = std::string(base && *base ? base : "/tmp") + "/tether-listen-XXXXXX";
    path_ = mkdtemp(pattern.data()) ? pattern : "";
  }
  ~TempDir() {
    for (const char* f : {"/s", "/f"}) unlink((path_ + f).c_str());
    rmdir(path_.c_str());
  }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

// A bound Unix socket at `path`, listening when `listen` (else bound only:
// the file a killed process leaves behind, nobody accepting). The caller
// closes the descriptor.
int BoundSocket(const std::string& path, bool listen) {
  const int fd = socket(AF_UNIX, SOCK_STREAM, 0);
  sockaddr_un addr{};
  addr.sun_family = AF_UNIX;
  std::memcpy(addr.sun_path, path.data(), path.size());
  if (bind(fd, reinterpret_cast<const sockaddr*>(&addr), sizeof(addr)) != 0) return -1;
  if (listen && ::listen(fd, 4) != 0) return -1;
  return fd;
}

TEST(ListenAddressTest, LoopbackAddresses) {
  EXPECT_TRUE(IsLoopbackAddress("127.0.0.1:50051"));
  EXPECT_TRUE(IsLoopbackAddress("127.5.0.1:1"));
  EXPECT_TRUE(IsLoopbackAddress("localhost:50051"));
  EXPECT_TRUE(IsLoopbackAddress("[::1]:50051"));
  EXPECT_TRUE(IsLoopbackAddress("unix:/run/tether/tetherd.sock"));
  EXPECT_FALSE(IsLoopbackAddress("0.0.0.0:50051"));
  EXPECT_FALSE(IsLoopbackAddress("[::]:50051"));
  EXPECT_FALSE(IsLoopbackAddress("192.168.1.5:50051"));
  EXPECT_FALSE(IsLoopbackAddress("robot.local:50051"));
}

TEST(ListenAddressTest, UnixSocketPathOfBothForms) {
  EXPECT_EQ(UnixSocketPath("unix:/run/tether/tetherd.sock"), "/run/tether/tetherd.sock");
  EXPECT_EQ(UnixSocketPath("unix:///run/tether/tetherd.sock"), "/run/tether/tetherd.sock");
  EXPECT_EQ(UnixSocketPath("unix:tetherd.sock"), "tetherd.sock");
  EXPECT_EQ(UnixSocketPath("127.0.0.1:50051"), "");
}

TEST(ListenAddressTest, NothingThereOrAStaleSocketIsFine) {
  TempDir dir;
  ASSERT_FALSE(dir.path().empty());
  const std::string path = dir.path() + "/s";
  EXPECT_TRUE(CheckUnixSocketPath(path, "service.unix_socket").ok());
  // Bound but not listening: connect() is refused, as for the socket of a
  // process that was killed.
  const int fd = BoundSocket(path, /*listen=*/false);
  ASSERT_GE(fd, 0);
  const absl::Status stale = CheckUnixSocketPath(path, "service.unix_socket");
  EXPECT_TRUE(stale.ok()) << stale;
  close(fd);
}

TEST(ListenAddressTest, ALiveListenerIsRefused) {
  TempDir dir;
  const std::string path = dir.path() + "/s";
  const int fd = BoundSocket(path, /*listen=*/true);
  ASSERT_GE(fd, 0);
  const absl::Status status = CheckUnixSocketPath(path, "service.unix_socket");
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(status.message(), HasSubstr("service.unix_socket: unix:" + path));
  EXPECT_THAT(status.message(), HasSubstr("another process is listening"));
  close(fd);
  // Closed: the file stays, nobody listens, and it may be replaced.
  EXPECT_TRUE(CheckUnixSocketPath(path, "service.unix_socket").ok());
}

TEST(ListenAddressTest, ARegularFileOrAMissingDirectoryIsRefused) {
  TempDir dir;
  const std::string file = dir.path() + "/f";
  std::ofstream(file) << "not a socket";
  absl::Status status = CheckUnixSocketPath(file, "service.unix_socket");
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(status.message(), HasSubstr("something other than a socket"));
  status = CheckUnixSocketPath(dir.path() + "/missing/s", "service.unix_socket");
  EXPECT_EQ(status.code(), absl::StatusCode::kFailedPrecondition);
  EXPECT_THAT(status.message(), HasSubstr("does not exist"));
  status = CheckUnixSocketPath("/" + std::string(200, 'x'), "service.listen");
  EXPECT_THAT(status.message(), HasSubstr("1-107 characters"));
}

TEST(ListenAddressTest, SetsTheSocketsMode) {
  TempDir dir;
  const std::string path = dir.path() + "/s";
  const int fd = BoundSocket(path, /*listen=*/true);
  ASSERT_GE(fd, 0);
  for (unsigned mode : {0600u, 0660u}) {
    ASSERT_TRUE(SetUnixSocketMode(path, mode).ok());
    struct stat st;
    ASSERT_EQ(stat(path.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 07777, mode);
  }
  close(fd);
  const absl::Status status = SetUnixSocketMode(dir.path() + "/missing", 0660);
  EXPECT_THAT(status.message(), HasSubstr("service.unix_socket_mode"));
}

}  // namespace
}  // namespace tether::service
