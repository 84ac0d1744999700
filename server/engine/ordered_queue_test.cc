#include "server/engine/ordered_queue.h"

#include "gtest/gtest.h"

namespace tether {
namespace {

absl::Time T(int ms) { return absl::FromUnixMillis(1000000 + ms); }

Measurement Uwb(int ms) {
  UwbRanging r;
  r.capture_time = T(ms);
  return r;
}

Measurement Camera(int ms) {
  PersonDetections d;
  d.capture_time = T(ms);
  return d;
}

TEST(OrderedQueueTest, DispatchesInCaptureOrderAfterTheWindow) {
  OrderedQueue q(absl::Milliseconds(120));
  q.Push(Uwb(0));
  q.Push(Uwb(20));
  q.Push(Uwb(40));
  q.Push(Camera(10));  // arrives late (perception latency), captured earlier
  std::vector<Measurement> out;
  q.Release(T(125), &out);  // only captures <= 5 ms are due
  ASSERT_EQ(out.size(), 1u);
  EXPECT_EQ(CaptureTime(out[0]), T(0));
  q.Release(T(170), &out);
  ASSERT_EQ(out.size(), 4u);
  EXPECT_EQ(CaptureTime(out[1]), T(10));
  EXPECT_TRUE(std::holds_alternative<PersonDetections>(out[1]));
  EXPECT_EQ(CaptureTime(out[2]), T(20));
  EXPECT_EQ(CaptureTime(out[3]), T(40));
  EXPECT_EQ(q.late(), 0u);
}

TEST(OrderedQueueTest, LateMeasurementIsCountedNotLost) {
  OrderedQueue q(absl::Milliseconds(50));
  q.Push(Uwb(100));
  std::vector<Measurement> out;
  q.Release(T(200), &out);
  q.Push(Camera(20));  // older than what was already dispatched
  q.Release(T(200), &out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(q.late(), 1u);
}

TEST(OrderedQueueTest, TiesKeepPushOrderAndDrainEmptiesIt) {
  OrderedQueue q(absl::Seconds(10));
  q.Push(Camera(5));
  q.Push(Uwb(5));
  std::vector<Measurement> out;
  q.Release(T(6), &out);
  EXPECT_TRUE(out.empty());
  q.Drain(&out);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_TRUE(std::holds_alternative<PersonDetections>(out[0]));
  EXPECT_EQ(q.size(), 0u);
}

}  // namespace
}  // namespace tether
