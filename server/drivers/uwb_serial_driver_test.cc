// The driver against a scripted device on a pseudo-terminal: the driver opens
// a symlink that points at the pty's slave side, so "unplug" closes the master
// and "replug" points the link at a fresh pty, as a USB board re-enumerating.
#include "server/drivers/uwb_serial_driver.h"

#include <fcntl.h>
#include <poll.h>
#include <stdlib.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "absl/time/clock.h"
#include "gtest/gtest.h"
#include "server/drivers/serial_port.h"

namespace tether::drivers {
namespace {

namespace fs = std::filesystem;

// The board's side: a pty master; the driver opens link_path().
class FakeBoard {
 public:
  explicit FakeBoard(fs::path link) : link_(std::move(link)) { Plug(); }
  ~FakeBoard() { Unplug(); }

  void Plug() {
    master_ = ::posix_openpt(O_RDWR | O_NOCTTY);
    ASSERT_GE(master_, 0);
    ASSERT_EQ(::grantpt(master_), 0);
    ASSERT_EQ(::unlockpt(master_), 0);
    const std::string slave = ::ptsname(master_);
    std::error_code ec;
    fs::remove(link_, ec);
    fs::create_symlink(slave, link_);
  }
  void Unplug() {
    if (master_ >= 0) ::close(master_);
    master_ = -1;
    std::error_code ec;
    fs::remove(link_, ec);
  }
  void Send(const std::string& bytes) {
    ASSERT_EQ(::write(master_, bytes.data(), bytes.size()), static_cast<ssize_t>(bytes.size()));
  }
  // What the driver wrote to the board, waiting up to `timeout` for `want`.
  bool Expect(const std::string& want, absl::Duration timeout) {
    const absl::Time deadline = absl::Now() + timeout;
    while (absl::Now() < deadline) {
      if (absl::StrContains(received_, want)) {
        received_.erase(0, received_.find(want) + want.size());
        return true;
      }
      pollfd p{master_, POLLIN, 0};
      if (::poll(&p, 1, 20) > 0 && (p.revents & POLLIN)) {
        char buf[256];
        const ssize_t n = ::read(master_, buf, sizeof buf);
        if (n > 0) received_.append(buf, static_cast<size_t>(n));
      }
    }
    return false;
  }
  const fs::path& link() const { return link_; }

 private:
  fs::path link_;
  int master_ = -1;
  std::string received_;
};

class Collector {
 public:
  void Add(UwbRanging r) {
    absl::MutexLock lock(&mu_);
    cycles_.push_back(std::move(r));
  }
  std::vector<UwbRanging> Get() {
    absl::MutexLock lock(&mu_);
    return cycles_;
  }
  size_t size() {
    absl::MutexLock lock(&mu_);
    return cycles_.size();
  }

 private:
  absl::Mutex mu_;
  std::vector<UwbRanging> cycles_;
};

template <typename Pred>
bool WaitFor(Pred pred, absl::Duration timeout = absl::Seconds(3)) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    if (pred()) return true;
    absl::SleepFor(absl::Milliseconds(5));
  }
  return pred();
}

class UwbSerialDriverTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::path(::testing::TempDir()) /
           absl::StrCat("uwb_driver_", ::getpid(), "_",
                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  UwbSerialOptions Options(UwbProtocol protocol) {
    UwbSerialOptions o;
    o.device = (dir_ / "ttyUWB").string();
    o.protocol = protocol;
    o.anchor_ids = {"0C1B", "1151"};
    o.latency = absl::Milliseconds(7);
    o.stall_timeout = absl::Milliseconds(300);
    o.backoff_initial = absl::Milliseconds(20);
    o.backoff_max = absl::Milliseconds(200);
    return o;
  }
  fs::path dir_;
  Collector got_;
};

TEST_F(UwbSerialDriverTest, CsvCyclesArriveStampedAtCaptureWithCountersForBadLines) {
  FakeBoard board(dir_ / "ttyUWB");
  UwbSerialDriver driver(Options(UwbProtocol::kCsv), RealClock::Get(),
                         [&](UwbRanging r) { got_.Add(std::move(r)); });
  driver.Start();
  ASSERT_TRUE(WaitFor([&] { return driver.Health().connects == 1; }));
  absl::SleepFor(absl::Milliseconds(50));  // the driver flushes stale input on open

  const absl::Time before = absl::Now();
  board.Send("# sequence,d1_m,d2_m\n1,2.00,2.10\r\n2,2.01,");  // a line split across writes
  absl::SleepFor(absl::Milliseconds(30));
  board.Send("2.11,-80.0,-78.5,-90.0,-79.0\n");
  board.Send("garbage\x01\x02\n3,nan,2.1\n3,abc,2.1\n1,2,3,4\n");
  board.Send(std::string(2000, 'z') + "\n");  // an overlong line
  board.Send("5,2.05,2.15\n");                 // sequence 3 and 4 missing
  ASSERT_TRUE(WaitFor([&] { return got_.size() == 3; }));
  const absl::Time after = absl::Now();

  const auto cycles = got_.Get();
  EXPECT_EQ(cycles[0].sequence, 1u);
  EXPECT_DOUBLE_EQ(cycles[0].ranges[0].range_m, 2.00);
  EXPECT_DOUBLE_EQ(cycles[1].ranges[1].range_m, 2.11);
  EXPECT_DOUBLE_EQ(*cycles[1].ranges[0].diagnostics.first_path_power_dbm, -80.0);
  EXPECT_DOUBLE_EQ(*cycles[1].ranges[1].diagnostics.rx_power_dbm, -79.0);
  EXPECT_EQ(cycles[2].sequence, 5u);
  for (const auto& c : cycles) {
    EXPECT_GE(c.capture_time, before - absl::Milliseconds(7));
    EXPECT_LE(c.capture_time, after - absl::Milliseconds(7));
  }
  ASSERT_TRUE(WaitFor([&] { return driver.Health().overlong_lines == 1; }));
  const UwbDriverHealth h = driver.Health();
  EXPECT_EQ(h.cycles, 3u);
  EXPECT_EQ(h.parse_errors, 4u);
  EXPECT_EQ(h.ignored_lines, 1u);
  EXPECT_EQ(h.sequence_gaps, 2u);
  EXPECT_EQ(h.state, UwbDriverHealth::State::kStreaming);
  EXPECT_TRUE(absl::StrContains(h.last_error, "expected 3 fields")) << h.last_error;
}

TEST_F(UwbSerialDriverTest, PansEntersTheShellStartsLecAndParsesDist) {
  FakeBoard board(dir_ / "ttyUWB");
  UwbSerialDriver driver(Options(UwbProtocol::kPans), RealClock::Get(),
                         [&](UwbRanging r) { got_.Add(std::move(r)); });
  driver.Start();
  // Two carriage returns, then `lec` once the prompt is shown.
  ASSERT_TRUE(board.Expect("\r", absl::Seconds(2)));
  ASSERT_TRUE(board.Expect("\r", absl::Seconds(1)));
  board.Send("\r\nDWM1001 TWR Real Time Location System\r\n\r\nHelp      :  ? or help\r\n\r\ndwm> ");
  ASSERT_TRUE(board.Expect("lec\r", absl::Seconds(2)));
  board.Send("lec\r\n");
  for (int i = 0; i < 5; ++i) {
    board.Send(absl::StrCat("DIST,2,AN0,0C1B,0.00,-0.30,0.00,", 2.0 + 0.1 * i,
                            ",AN1,1151,0.00,0.30,0.00,", 2.5 + 0.1 * i, ",POS,2.1,0.2,0.8,60\r\n"));
  }
  board.Send("DIST,2,AN0,0C1B,0.00,-0.30,0.00,2.0\r\n");  // wrong field count
  ASSERT_TRUE(WaitFor([&] { return got_.size() == 5; }));
  const auto cycles = got_.Get();
  EXPECT_DOUBLE_EQ(cycles[4].ranges[0].range_m, 2.4);
  EXPECT_DOUBLE_EQ(cycles[4].ranges[1].range_m, 2.9);
  EXPECT_EQ(cycles[0].sequence + 4, cycles[4].sequence);
  ASSERT_TRUE(WaitFor([&] { return driver.Health().parse_errors == 1; }));
}

TEST_F(UwbSerialDriverTest, UnplugWhileStreamingThenReplugReconnects) {
  FakeBoard board(dir_ / "ttyUWB");
  UwbSerialDriver driver(Options(UwbProtocol::kCsv), RealClock::Get(),
                         [&](UwbRanging r) { got_.Add(std::move(r)); });
  driver.Start();
  ASSERT_TRUE(WaitFor([&] { return driver.Health().connects == 1; }));
  absl::SleepFor(absl::Milliseconds(50));
  uint64_t seq = 0;
  auto stream_for = [&](absl::Duration d) {
    const absl::Time end = absl::Now() + d;
    while (absl::Now() < end) {
      board.Send(absl::StrCat(++seq, ",2.0,2.1\n"));
      absl::SleepFor(absl::Milliseconds(10));
    }
  };
  stream_for(absl::Milliseconds(300));
  ASSERT_TRUE(WaitFor([&] { return driver.Health().state == UwbDriverHealth::State::kStreaming; }));
  EXPECT_GT(driver.Health().rate_hz, 20.0);

  board.Send("77,2.0,");  // unplugged in the middle of a line
  board.Unplug();
  ASSERT_TRUE(WaitFor(
      [&] { return driver.Health().state == UwbDriverHealth::State::kDisconnected; }));
  const UwbDriverHealth gone = driver.Health();
  EXPECT_EQ(gone.disconnects, 1u);
  EXPECT_FALSE(gone.last_error.empty());
  const size_t before_replug = got_.size();
  absl::SleepFor(absl::Milliseconds(300));  // the driver retries with backoff meanwhile
  EXPECT_EQ(driver.Health().connects, 1u);

  board.Plug();
  ASSERT_TRUE(WaitFor([&] { return driver.Health().connects == 2; }));
  absl::SleepFor(absl::Milliseconds(50));
  stream_for(absl::Milliseconds(300));
  ASSERT_TRUE(WaitFor([&] { return got_.size() > before_replug + 10; }));
  EXPECT_EQ(driver.Health().state, UwbDriverHealth::State::kStreaming);
  // The half line from before the unplug never became a cycle.
  for (const auto& c : got_.Get()) EXPECT_NE(c.sequence, 77u);
  driver.Stop();
}

TEST_F(UwbSerialDriverTest, AbsentDeviceIsRetriedUntilItAppears) {
  UwbSerialDriver driver(Options(UwbProtocol::kCsv), RealClock::Get(),
                         [&](UwbRanging r) { got_.Add(std::move(r)); });
  driver.Start();
  absl::SleepFor(absl::Milliseconds(200));
  UwbDriverHealth h = driver.Health();
  EXPECT_EQ(h.state, UwbDriverHealth::State::kDisconnected);
  EXPECT_EQ(h.connects, 0u);
  EXPECT_TRUE(absl::StrContains(h.last_error, "ttyUWB")) << h.last_error;
  FakeBoard board(dir_ / "ttyUWB");
  ASSERT_TRUE(WaitFor([&] { return driver.Health().connects == 1; }));
  absl::SleepFor(absl::Milliseconds(50));
  board.Send("1,3.0,3.1\n");
  ASSERT_TRUE(WaitFor([&] { return got_.size() == 1; }));
}

TEST_F(UwbSerialDriverTest, StalledBoardIsDegradedNotDisconnected) {
  FakeBoard board(dir_ / "ttyUWB");
  UwbSerialDriver driver(Options(UwbProtocol::kCsv), RealClock::Get(),
                         [&](UwbRanging r) { got_.Add(std::move(r)); });
  driver.Start();
  ASSERT_TRUE(WaitFor([&] { return driver.Health().connects == 1; }));
  absl::SleepFor(absl::Milliseconds(50));
  board.Send("1,3.0,3.1\n");
  ASSERT_TRUE(WaitFor([&] { return got_.size() == 1; }));
  EXPECT_EQ(driver.Health().state, UwbDriverHealth::State::kStreaming);
  ASSERT_TRUE(
      WaitFor([&] { return driver.Health().state == UwbDriverHealth::State::kDegraded; }));
}

TEST(SerialPortTest, ErrorsNameTheDeviceAndTheBaud) {
  auto missing = SerialPort::Open("/nonexistent/ttyX", 115200);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
  EXPECT_TRUE(absl::StrContains(missing.status().message(), "/nonexistent/ttyX"));
  auto baud = SerialPort::Open("/dev/null", 12345);
  ASSERT_FALSE(baud.ok());
  EXPECT_TRUE(absl::StrContains(baud.status().message(), "serial.baud"));
  auto not_tty = SerialPort::Open("/dev/null", 115200);
  ASSERT_FALSE(not_tty.ok());
  EXPECT_TRUE(absl::StrContains(not_tty.status().message(), "not a terminal"));
}

}  // namespace
}  // namespace tether::drivers
