// The worker's single latest-frame slot: when processing is slower than the
// camera, frames are dropped and counted, never queued.

#include "server/perception/worker.h"

#include <atomic>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "absl/synchronization/notification.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

Frame MakeFrame(uint64_t id) {
  Frame f;
  f.frame = id;
  f.capture_time = absl::Now();
  f.colour = cv::Mat(48, 64, CV_8UC3, cv::Scalar(0, 0, 0));
  return f;
}

// Records which frames were processed; the first call blocks until released.
class BlockingProcessor {
 public:
  absl::StatusOr<PerceptionResult> operator()(const Frame& f) {
    {
      absl::MutexLock lock(&mu_);
      seen_.push_back(f.frame);
    }
    if (first_.exchange(false)) {
      started_.Notify();
      release_.WaitForNotification();
    }
    return PerceptionResult();
  }
  std::vector<uint64_t> seen() const {
    absl::MutexLock lock(&mu_);
    return seen_;
  }
  absl::Notification started_;
  absl::Notification release_;

 private:
  std::atomic<bool> first_{true};
  mutable absl::Mutex mu_;
  std::vector<uint64_t> seen_;
};

TEST(PerceptionWorkerTest, DropsFramesInsteadOfQueueing) {
  BlockingProcessor processor;
  std::atomic<int> delivered{0};
  PerceptionWorker worker(
      [&](const Frame& f) { return processor(f); },
      [&](const Frame&, const absl::StatusOr<PerceptionResult>&) { ++delivered; },
      /*rate_hz=*/0.0);
  worker.Start();
  EXPECT_TRUE(worker.Submit(MakeFrame(1)));
  processor.started_.WaitForNotification();  // frame 1 is being processed (blocked)

  // The camera keeps going: frames 2..20 arrive while the worker is busy.
  int replaced = 0;
  for (uint64_t id = 2; id <= 20; ++id) {
    if (!worker.Submit(MakeFrame(id))) ++replaced;
    EXPECT_EQ(worker.pending(), 1);  // one slot, never more
  }
  EXPECT_EQ(replaced, 18);  // 3..20 each replaced the one before
  PerceptionWorker::Stats s = worker.stats();
  EXPECT_EQ(s.submitted, 20u);
  EXPECT_EQ(s.dropped, 18u);
  EXPECT_EQ(s.processed, 0u);

  processor.release_.Notify();
  // The worker takes the newest frame, 20, and then has nothing left.
  for (int i = 0; i < 200 && worker.stats().processed < 2; ++i)
    absl::SleepFor(absl::Milliseconds(5));
  absl::SleepFor(absl::Milliseconds(20));
  s = worker.stats();
  EXPECT_EQ(s.processed, 2u);
  EXPECT_EQ(worker.pending(), 0);
  EXPECT_THAT(processor.seen(), ::testing::ElementsAre(1u, 20u));
  EXPECT_EQ(delivered.load(), 2);
  worker.Stop();
  EXPECT_EQ(worker.stats().dropped, 18u);
}

TEST(PerceptionWorkerTest, HoldsItsRate) {
  std::atomic<int> processed{0};
  PerceptionWorker worker(
      [&](const Frame&) {
        ++processed;
        return absl::StatusOr<PerceptionResult>(PerceptionResult());
      },
      [](const Frame&, const absl::StatusOr<PerceptionResult>&) {}, /*rate_hz=*/20.0);
  worker.Start();
  // A 200 Hz camera for 0.5 s: the worker runs at most ~20 Hz x 0.5 s (+1).
  const absl::Time start = absl::Now();
  uint64_t id = 0;
  while (absl::Now() - start < absl::Milliseconds(500)) {
    worker.Submit(MakeFrame(++id));
    absl::SleepFor(absl::Milliseconds(5));
  }
  worker.Stop();
  const PerceptionWorker::Stats s = worker.stats();
  EXPECT_LE(processed.load(), 12);
  EXPECT_GE(processed.load(), 5);
  EXPECT_EQ(s.processed, static_cast<uint64_t>(processed.load()));
  // Every frame was either processed or dropped: none is queued anywhere.
  EXPECT_EQ(s.submitted, s.processed + s.dropped);
}

TEST(PerceptionWorkerTest, ErrorsAreDeliveredAndCounted) {
  absl::Notification done;
  absl::Status got;
  PerceptionWorker worker(
      [](const Frame&) { return absl::StatusOr<PerceptionResult>(absl::InternalError("boom")); },
      [&](const Frame&, const absl::StatusOr<PerceptionResult>& r) {
        got = r.status();
        done.Notify();
      },
      0.0);
  worker.Start();
  worker.Submit(MakeFrame(1));
  ASSERT_TRUE(done.WaitForNotificationWithTimeout(absl::Seconds(5)));
  worker.Stop();
  EXPECT_EQ(got.message(), "boom");
  EXPECT_EQ(worker.stats().failed, 1u);
}

TEST(PerceptionWorkerTest, RunsTheRealPipelineAndDropsWhenBehind) {
  const std::string model = AssetModel("face_detection_yunet_2026may.onnx");
  TETHER_SKIP_IF_MISSING(model);
  TETHER_SKIP_IF_MISSING(AssetImage("facerec_two_people.jpg"));
  config::PerceptionConfig config;
  config.face_detector.kind = config::FaceDetectorKind::kYuNet;
  config.face_detector.path = model;
  config.face_embedder.kind = config::FaceEmbedderKind::kNone;
  config.body_embedder.kind = config::BodyEmbedderKind::kNone;
  config.pose.kind = config::PoseEstimatorKind::kNone;
  absl::StatusOr<std::unique_ptr<PerceptionPipeline>> pipeline =
      PerceptionPipeline::Create(config, models::CameraConfig::PaperDefault());
  ASSERT_TRUE(pipeline.ok()) << pipeline.status();
  cv::Mat colour;
  cv::resize(testing::LoadPhoto("facerec_two_people.jpg"), colour, cv::Size(848, 480));
  absl::Mutex mu;
  std::vector<size_t> faces;
  auto worker = PerceptionWorker::ForPipeline(
      *std::move(pipeline),
      [&](const Frame&, const absl::StatusOr<PerceptionResult>& r) {
        absl::MutexLock lock(&mu);
        faces.push_back(r.ok() ? r->faces.size() : 0);
      },
      /*rate_hz=*/10.0);
  worker->Start();
  // A 100 Hz camera for 0.6 s against a 10 Hz worker.
  for (uint64_t id = 1; id <= 60; ++id) {
    Frame f;
    f.frame = id;
    f.colour = colour;
    worker->Submit(std::move(f));
    absl::SleepFor(absl::Milliseconds(10));
  }
  worker->Stop();
  const PerceptionWorker::Stats s = worker->stats();
  EXPECT_GT(s.dropped, 40u);
  EXPECT_EQ(s.submitted, s.processed + s.dropped);
  absl::MutexLock lock(&mu);
  ASSERT_FALSE(faces.empty());
  for (size_t n : faces) EXPECT_EQ(n, 2u);
}

}  // namespace
}  // namespace tether::perception
