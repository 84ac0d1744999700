#include "server/common/clock.h"

#include "gtest/gtest.h"

namespace tether {
namespace {

TEST(FakeClockTest, MovesOnlyWhenTold) {
  FakeClock clock(absl::FromUnixSeconds(100));
  EXPECT_EQ(clock.Now(), absl::FromUnixSeconds(100));
  clock.Advance(absl::Milliseconds(250));
  EXPECT_EQ(clock.Now(), absl::FromUnixMillis(100250));
  clock.Set(absl::FromUnixSeconds(7));
  EXPECT_EQ(clock.Now(), absl::FromUnixSeconds(7));
}

TEST(RealClockTest, IsMonotoneEnough) {
  absl::Time a = RealClock::Get()->Now();
  absl::Time b = RealClock::Get()->Now();
  EXPECT_LE(a, b);
}

}  // namespace
}  // namespace tether
