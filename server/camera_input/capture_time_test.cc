#include "server/camera_input/capture_time.h"

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace tether::camera_input {
namespace {

using ::testing::HasSubstr;

TEST(CaptureTimeTest, ReceiptMinusLatency) {
  const absl::Time t = absl::FromUnixSeconds(1700000000);
  EXPECT_EQ(CaptureTimeFromReceipt(t, absl::Milliseconds(45)), t - absl::Milliseconds(45));
}

TEST(CaptureTimeTest, StamperReadsTheClockAtEachCall) {
  FakeClock clock(absl::FromUnixSeconds(1700000000));
  const LiveFrameStamper stamper(&clock, absl::Milliseconds(60));
  EXPECT_EQ(stamper.latency(), absl::Milliseconds(60));
  EXPECT_EQ(stamper.Stamp(), absl::FromUnixSeconds(1700000000) - absl::Milliseconds(60));
  clock.Advance(absl::Milliseconds(33));
  EXPECT_EQ(stamper.Stamp(),
            absl::FromUnixSeconds(1700000000) + absl::Milliseconds(33) - absl::Milliseconds(60));
}

TEST(CaptureTimeTest, DefaultClockIsTheMonotonicWallClock) {
  const LiveFrameStamper stamper(nullptr, absl::Milliseconds(50));
  const absl::Time before = MonotonicWallClock::Get()->Now();
  const absl::Time stamp = stamper.Stamp();
  const absl::Time after = MonotonicWallClock::Get()->Now();
  EXPECT_GE(stamp, before - absl::Milliseconds(50));
  EXPECT_LE(stamp, after - absl::Milliseconds(50));
  // On the wall clock's scale (within the process's lifetime of drift).
  EXPECT_LT(absl::AbsDuration(stamp - absl::Now()), absl::Seconds(60));
  // Never goes back.
  absl::Time last = stamper.Stamp();
  for (int i = 0; i < 1000; ++i) {
    const absl::Time now = stamper.Stamp();
    EXPECT_GE(now, last);
    last = now;
  }
}

TEST(EstimateLatencyTest, MedianOfTheSamples) {
  const absl::Time t = absl::FromUnixSeconds(1700000000);
  const absl::Duration ms = absl::Milliseconds(1);
  // A screen clock read off five frames: one frame caught the display mid-refresh.
  std::vector<LatencySample> s = {{t, t + 52 * ms},
                                  {t + 100 * ms, t + 149 * ms},
                                  {t + 200 * ms, t + 251 * ms},
                                  {t + 300 * ms, t + 385 * ms},
                                  {t + 400 * ms, t + 450 * ms}};
  absl::StatusOr<absl::Duration> latency = EstimateLatency(s);
  ASSERT_TRUE(latency.ok()) << latency.status();
  EXPECT_EQ(*latency, 51 * ms);
  s.pop_back();  // even: the mean of the middle two (51 and 52)
  EXPECT_EQ(*EstimateLatency(s), absl::Microseconds(51500));
}

TEST(EstimateLatencyTest, RefusesNoSamplesAndNegativeOnes) {
  EXPECT_TRUE(absl::IsInvalidArgument(EstimateLatency({}).status()));
  const absl::Time t = absl::FromUnixSeconds(1700000000);
  absl::Status s = EstimateLatency({{t, t + absl::Milliseconds(40)}, {t, t - absl::Milliseconds(1)}}).status();
  EXPECT_TRUE(absl::IsInvalidArgument(s));
  EXPECT_THAT(s.message(), HasSubstr("latency sample 1 is negative"));
}

}  // namespace
}  // namespace tether::camera_input
