#include "server/perception/worker.h"

#include <utility>

#include "absl/time/clock.h"

namespace tether::perception {

PerceptionWorker::PerceptionWorker(ProcessFn process, Callback callback, double rate_hz)
    : process_(std::move(process)),
      callback_(std::move(callback)),
      period_(rate_hz > 0.0 ? absl::Seconds(1.0 / rate_hz) : absl::ZeroDuration()) {}

std::unique_ptr<PerceptionWorker> PerceptionWorker::ForPipeline(
    std::unique_ptr<PerceptionPipeline> pipeline, Callback callback, double rate_hz) {
  PerceptionPipeline* raw = pipeline.get();
  auto worker = std::make_unique<PerceptionWorker>(
      [raw](const Frame& f) { return raw->Process(f.colour, f.depth); }, std::move(callback),
      rate_hz);
  worker->owned_pipeline_ = std::move(pipeline);
  return worker;
}

PerceptionWorker::~PerceptionWorker() { Stop(); }

void PerceptionWorker::Start() {
  absl::MutexLock lock(&mu_);
  if (started_) return;
  started_ = true;
  stopping_ = false;
  thread_ = std::thread([this] { Run(); });
}

void PerceptionWorker::Stop() {
  {
    absl::MutexLock lock(&mu_);
    if (!started_) return;
    stopping_ = true;
  }
  thread_.join();
  absl::MutexLock lock(&mu_);
  if (slot_.has_value()) {
    ++stats_.dropped;
    slot_.reset();
  }
  started_ = false;
}

bool PerceptionWorker::Submit(Frame frame) {
  absl::MutexLock lock(&mu_);
  ++stats_.submitted;
  const bool replaced = slot_.has_value();
  if (replaced) ++stats_.dropped;
  slot_ = std::move(frame);
  return !replaced;
}

PerceptionWorker::Stats PerceptionWorker::stats() const {
  absl::MutexLock lock(&mu_);
  return stats_;
}

int PerceptionWorker::pending() const {
  absl::MutexLock lock(&mu_);
  return slot_.has_value() ? 1 : 0;
}

void PerceptionWorker::Run() {
  const auto frame_or_stop = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    return stopping_ || slot_.has_value();
  };
  const auto stop = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stopping_; };
  while (true) {
    Frame frame;
    {
      absl::MutexLock lock(&mu_);
      mu_.Await(absl::Condition(&frame_or_stop));
      if (stopping_) return;
      frame = std::move(*slot_);
      slot_.reset();
    }
    const absl::Time start = absl::Now();
    const absl::StatusOr<PerceptionResult> result = process_(frame);
    callback_(frame, result);
    {
      absl::MutexLock lock(&mu_);
      ++stats_.processed;
      if (!result.ok()) ++stats_.failed;
      // Hold the rate: frames arriving meanwhile replace each other in the slot.
      if (mu_.AwaitWithDeadline(absl::Condition(&stop), start + period_)) return;
    }
  }
}

}  // namespace tether::perception
