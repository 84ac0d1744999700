#include "server/common/cpu_latency.h"

#include <fcntl.h>
#include <unistd.h>

#include <cstdint>
#include <fstream>
#include <string>
#include <utility>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace tether {
namespace {

using ::testing::HasSubstr;

// A regular file stands in for the device: what Hold writes is what the
// kernel reads, a native s32.
std::string StandInDevice() {
  static int counter = 0;
  const std::string path =
      absl::StrCat(::testing::TempDir(), "tether-cpu-latency-", ::getpid(), "-", counter++);
  std::ofstream(path, std::ios::trunc).put('\0');
  return path;
}

int32_t FileValue(const std::string& path) {
  auto value = CurrentCpuLatencyLimitUs(path);
  EXPECT_TRUE(value.ok()) << value.status();
  return value.value_or(-1);
}

TEST(CpuLatencyRequestTest, WritesTheRequestAsABinaryS32) {
  const std::string device = StandInDevice();
  auto request = CpuLatencyRequest::Hold(1234, device);
  ASSERT_TRUE(request.ok()) << request.status();
  EXPECT_EQ(request->max_wakeup_us(), 1234);
  EXPECT_EQ(FileValue(device), 1234);
  std::ifstream in(device, std::ios::binary | std::ios::ate);
  EXPECT_EQ(in.tellg(), 4);  // exactly the four bytes of the s32
}

TEST(CpuLatencyRequestTest, RefusesANegativeLatency) {
  auto request = CpuLatencyRequest::Hold(-1, StandInDevice());
  EXPECT_EQ(request.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(request.status().message(), HasSubstr("-1"));
}

TEST(CpuLatencyRequestTest, NamesTheDeviceItCannotOpen) {
  const std::string missing = absl::StrCat(::testing::TempDir(), "no-such-dir/cpu_dma_latency");
  auto request = CpuLatencyRequest::Hold(0, missing);
  ASSERT_FALSE(request.ok());
  EXPECT_THAT(request.status().message(), HasSubstr(missing));
  EXPECT_THAT(request.status().message(), HasSubstr("No such file"));
  EXPECT_FALSE(CurrentCpuLatencyLimitUs(missing).ok());
}

// The real device: the limit in force follows the request while it is held.
// Other processes may hold lower limits, so only "at most" is checked.
TEST(CpuLatencyRequestTest, TheKernelHonoursTheRequestWhileItIsHeld) {
  if (::access(kCpuLatencyDevice, W_OK) != 0) {
    GTEST_SKIP() << kCpuLatencyDevice << " is not writable here (root only by default)";
  }
  {
    auto request = CpuLatencyRequest::Hold(3);
    ASSERT_TRUE(request.ok()) << request.status();
    auto limit = CurrentCpuLatencyLimitUs();
    ASSERT_TRUE(limit.ok()) << limit.status();
    EXPECT_LE(*limit, 3);
    // Moving the request keeps it in force; only the last owner releases it.
    CpuLatencyRequest moved = std::move(*request);
    EXPECT_LE(CurrentCpuLatencyLimitUs().value_or(-1), 3);
    EXPECT_GE(CurrentCpuLatencyLimitUs().value_or(-1), 0);
  }
}

}  // namespace
}  // namespace tether
