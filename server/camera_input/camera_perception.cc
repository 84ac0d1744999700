#include "server/camera_input/camera_perception.h"

#include <chrono>
#include <optional>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "server/camera_input/intrinsics.h"
#include "server/common/status_macros.h"

namespace tether::camera_input {

absl::StatusOr<models::CameraConfig> CameraConfigForSource(const models::CameraConfig& base,
                                                           const CameraInfo& source) {
  models::CameraConfig camera = base;
  absl::Status s = ApplyIntrinsics(source.intrinsics, &camera);
  if (!s.ok()) return absl::InvalidArgumentError(absl::StrCat(source.name, ": ", s.message()));
  return camera;
}

absl::StatusOr<std::unique_ptr<CameraPerception>> CameraPerception::Create(
    const config::PerceptionConfig& perception, const models::CameraConfig& camera,
    std::string sensor_id) {
  std::unique_ptr<CameraPerception> p(new CameraPerception());
  p->camera_ = camera;
  p->sensor_id_ = std::move(sensor_id);
  ASSIGN_OR_RETURN(p->pipeline_, perception::PerceptionPipeline::Create(perception, camera));
  return p;
}

CameraDetections CameraPerception::ToDetections(const perception::Frame& frame,
                                                perception::PerceptionResult result) const {
  CameraDetections out;
  out.detections = perception::ToPersonDetections(result, frame.capture_time, frame.frame);
  out.detections.sensor_id = sensor_id_;
  out.result = std::move(result);
  return out;
}

absl::StatusOr<CameraDetections> CameraPerception::Process(const perception::Frame& frame) {
  absl::StatusOr<perception::PerceptionResult> r = pipeline_->Process(frame.colour, frame.depth);
  if (!r.ok()) {
    return absl::Status(r.status().code(),
                        absl::StrCat("frame ", frame.frame, ": ", r.status().message()));
  }
  return ToDetections(frame, *std::move(r));
}

CameraFeed::CameraFeed(std::unique_ptr<CameraSourceInterface> source,
                       std::unique_ptr<CameraPerception> perception, Callback callback,
                       Options options)
    : source_(std::move(source)),
      perception_(std::move(perception)),
      callback_(std::move(callback)),
      options_(options) {
  CameraPerception* p = perception_.get();
  worker_ = std::make_unique<perception::PerceptionWorker>(
      [p](const perception::Frame& f) { return p->pipeline().Process(f.colour, f.depth); },
      [this, p](const perception::Frame& f,
                const absl::StatusOr<perception::PerceptionResult>& r) {
        if (r.ok()) {
          callback_(p->ToDetections(f, *r));
        } else {
          callback_(absl::Status(r.status().code(),
                                 absl::StrCat("frame ", f.frame, ": ", r.status().message())));
        }
      },
      options_.rate_hz);
}

CameraFeed::~CameraFeed() { Stop(); }

void CameraFeed::Start() {
  absl::MutexLock lock(&mu_);
  if (started_) return;
  started_ = true;
  stopping_ = false;
  worker_->Start();
  reader_ = std::thread([this] { ReadLoop(); });
}

void CameraFeed::Stop() {
  {
    absl::MutexLock lock(&mu_);
    if (!started_) return;
    stopping_ = true;
  }
  reader_.join();
  worker_->Stop();
  absl::MutexLock lock(&mu_);
  started_ = false;
}

void CameraFeed::ReadLoop() {
  const bool recording = !source_->info().live;
  const bool paced = recording && options_.realtime_factor > 0.0;
  const ClockInterface* clock =
      options_.clock != nullptr ? options_.clock : MonotonicWallClock::Get();
  std::optional<absl::Time> first_capture;
  absl::Time first_wall;
  const auto stop = [this]() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) { return stopping_; };
  while (true) {
    {
      absl::MutexLock lock(&mu_);
      if (stopping_) return;
    }
    absl::StatusOr<std::optional<perception::Frame>> next = source_->Next();
    if (!next.ok()) {
      {
        absl::MutexLock lock(&mu_);
        ++read_errors_;
      }
      callback_(absl::Status(next.status().code(),
                             absl::StrCat(source_->info().name, ": ", next.status().message())));
      continue;
    }
    if (!next->has_value()) {
      absl::MutexLock lock(&mu_);
      source_ended_ = true;
      return;
    }
    perception::Frame frame = **std::move(next);
    if (paced) {
      if (!first_capture) {
        first_capture = frame.capture_time;
        first_wall = clock->Now();
      }
      const absl::Time due =
          first_wall + (frame.capture_time - *first_capture) / options_.realtime_factor;
      if (options_.play_as_live) frame.capture_time = due;
      absl::MutexLock lock(&mu_);
      // Sleeps until the frame is due, waking at once for Stop(). (The
      // deadline is absolute wall time; `clock` runs at its rate.)
      const absl::Time wall_due = absl::Now() + (due - clock->Now());
      if (mu_.AwaitWithDeadline(absl::Condition(&stop), wall_due)) return;
    } else if (recording && options_.play_as_live) {
      frame.capture_time = clock->Now();
    }
    {
      absl::MutexLock lock(&mu_);
      ++frames_read_;
    }
    worker_->Submit(std::move(frame));
  }
}

bool CameraFeed::WaitUntilDone(absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    const Stats s = stats();
    if (s.source_ended && s.worker.processed + s.worker.dropped == s.worker.submitted) return true;
    absl::SleepFor(absl::Milliseconds(5));
  }
  return false;
}

CameraFeed::Stats CameraFeed::stats() const {
  Stats s;
  {
    absl::MutexLock lock(&mu_);
    s.frames_read = frames_read_;
    s.read_errors = read_errors_;
    s.source_ended = source_ended_;
  }
  s.worker = worker_->stats();
  return s;
}

}  // namespace tether::camera_input
