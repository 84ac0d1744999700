// source: serial — the robot's own sensors: the UWB board (drivers/) and the
// RGB-D camera (camera_input/, through perception). Driver threads push
// measurements, stamped with their capture time, into a queue as they
// arrive; the engine polls them and its reorder queue puts them in capture
// order (the window covers the UWB latency and perception's time per frame).
#include <algorithm>
#include <deque>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "server/camera_input/camera_factory.h"
#include "server/camera_input/camera_perception.h"
#include "server/drivers/uwb_serial_driver.h"
#include "server/engine/source.h"

namespace tether {
namespace {

SourceSensorHealth::State ToSourceState(drivers::UwbDriverHealth::State s) {
  switch (s) {
    case drivers::UwbDriverHealth::State::kStreaming: return SourceSensorHealth::State::kStreaming;
    case drivers::UwbDriverHealth::State::kDegraded: return SourceSensorHealth::State::kDegraded;
    case drivers::UwbDriverHealth::State::kDisconnected: break;
  }
  return SourceSensorHealth::State::kDisconnected;
}

class LiveSource final : public SourceInterface {
 public:
  LiveSource(const config::TetherConfig& config, ClockInterface* clock)
      : clock_(clock),
        start_(clock->Now()),
        uwb_latency_(config.serial.latency),
        camera_window_(config.camera_input.kind == config::CameraInputKind::kNone
                           ? absl::ZeroDuration()
                           : config.camera_input.latency + config.camera_input.processing_budget),
        // A frame takes perception up to a second on a busy 2-core robot.
        camera_stall_(absl::Seconds(2)) {
    if (config.serial.device.empty()) return;  // no UWB board
    drivers::UwbSerialOptions o;
    o.device = config.serial.device;
    o.baud = config.serial.baud;
    o.protocol = config.serial.protocol == config::SerialProtocol::kPans
                     ? drivers::UwbProtocol::kPans
                     : drivers::UwbProtocol::kCsv;
    for (const auto& a : config.uwb.anchors) o.anchor_ids.push_back(a.id);
    o.latency = config.serial.latency;
    o.stall_timeout = config.serial.stall_timeout;
    uwb_ = std::make_unique<drivers::UwbSerialDriver>(std::move(o), clock, [this](UwbRanging r) {
      Push(clock_->Now(), Measurement(std::move(r)));
    });
  }
  ~LiveSource() override {
    if (camera_) camera_->Stop();
    if (uwb_) uwb_->Stop();
  }

  // The camera's frames become detections on the feed's threads.
  void AttachCamera(std::unique_ptr<camera_input::CameraSourceInterface> source,
                    std::unique_ptr<camera_input::CameraPerception> perception, double rate_hz,
                    double realtime_factor) {
    camera_name_ = source->info().name;
    camera_input::CameraFeed::Options options;
    options.rate_hz = rate_hz;
    options.realtime_factor = realtime_factor;
    // A recorded sequence is stamped as it is shown, on the sensors' clock:
    // stamped from the source's start instead, every frame would be as old as
    // the perception models took to load and arrive too late to fuse.
    options.play_as_live = true;
    options.clock = clock_;
    camera_ = std::make_unique<camera_input::CameraFeed>(
        std::move(source), std::move(perception),
        [this](const absl::StatusOr<camera_input::CameraDetections>& d) {
          if (!d.ok()) {
            absl::MutexLock lock(&mu_);
            ++camera_errors_;
            camera_last_error_ = std::string(d.status().message());
            return;
          }
          {
            absl::MutexLock lock(&mu_);
            camera_last_result_ = clock_->Now();
            camera_results_.push_back(*camera_last_result_);
            while (camera_results_.size() > 64) camera_results_.pop_front();
          }
          Push(clock_->Now(), Measurement(d->detections));
        },
        options);
  }

  void Start() {
    if (uwb_) uwb_->Start();
    if (camera_) camera_->Start();
  }

  std::string name() const override { return "serial"; }
  absl::Time start_time() const override { return start_; }
  absl::Duration max_latency() const override {
    return std::max(uwb_latency_, camera_window_) + kSlack;
  }

  bool Poll(absl::Time until, std::vector<SourceEvent>* out) override {
    absl::MutexLock lock(&mu_);
    while (!pending_.empty() && pending_.front().available_time <= until) {
      out->push_back(std::move(pending_.front()));
      pending_.pop_front();
    }
    return true;  // live sensors never end
  }

  std::vector<SourceSensorHealth> SensorHealth() const override {
    std::vector<SourceSensorHealth> out;
    if (uwb_) {
      const drivers::UwbDriverHealth h = uwb_->Health();
      SourceSensorHealth s;
      s.id = "uwb";
      s.state = ToSourceState(h.state);
      s.rate_hz = h.rate_hz;
      s.errors = h.parse_errors + h.overlong_lines;
      s.detail = absl::StrCat(drivers::StateName(h.state), "; connected ", h.connects, " times");
      if (h.sequence_gaps > 0) absl::StrAppend(&s.detail, "; ", h.sequence_gaps, " cycles missed");
      if (!h.last_error.empty()) absl::StrAppend(&s.detail, "; last error: ", h.last_error);
      out.push_back(std::move(s));
    }
    if (camera_) {
      const camera_input::CameraFeed::Stats stats = camera_->stats();
      const absl::Time now = clock_->Now();
      absl::MutexLock lock(&mu_);
      SourceSensorHealth s;
      s.id = "camera";
      if (stats.source_ended) {
        s.state = SourceSensorHealth::State::kDisconnected;
      } else if (camera_last_result_ && now - *camera_last_result_ <= camera_stall_) {
        s.state = SourceSensorHealth::State::kStreaming;
      } else {
        s.state = SourceSensorHealth::State::kDegraded;
      }
      if (camera_results_.size() >= 2 && camera_results_.back() > camera_results_.front() &&
          now - camera_results_.back() <= camera_stall_) {
        s.rate_hz = static_cast<double>(camera_results_.size() - 1) /
                    absl::ToDoubleSeconds(camera_results_.back() - camera_results_.front());
      }
      s.errors = camera_errors_ + stats.read_errors;
      s.detail = absl::StrCat(camera_name_, "; ", stats.frames_read, " frames read, ",
                              stats.worker.dropped, " dropped by perception");
      if (stats.source_ended) absl::StrAppend(&s.detail, "; the recording ended");
      if (!camera_last_error_.empty()) {
        absl::StrAppend(&s.detail, "; last error: ", camera_last_error_);
      }
      out.push_back(std::move(s));
    }
    return out;
  }

 private:
  // Driver threads hand measurements over a little after they are stamped.
  static constexpr absl::Duration kSlack = absl::Milliseconds(20);

  void Push(absl::Time available, Measurement m) {
    absl::MutexLock lock(&mu_);
    // Never before what is already queued: Poll hands them out in order.
    if (!pending_.empty() && available < pending_.back().available_time) {
      available = pending_.back().available_time;
    }
    pending_.push_back({available, std::move(m)});
  }

  ClockInterface* const clock_;
  const absl::Time start_;
  const absl::Duration uwb_latency_;
  const absl::Duration camera_window_;
  const absl::Duration camera_stall_;
  std::unique_ptr<drivers::UwbSerialDriver> uwb_;
  std::unique_ptr<camera_input::CameraFeed> camera_;
  std::string camera_name_;
  mutable absl::Mutex mu_;
  std::deque<SourceEvent> pending_ ABSL_GUARDED_BY(mu_);
  uint64_t camera_errors_ ABSL_GUARDED_BY(mu_) = 0;
  std::string camera_last_error_ ABSL_GUARDED_BY(mu_);
  std::optional<absl::Time> camera_last_result_ ABSL_GUARDED_BY(mu_);
  std::deque<absl::Time> camera_results_ ABSL_GUARDED_BY(mu_);
};

// The configured camera as a camera_input source.
absl::StatusOr<std::unique_ptr<camera_input::CameraSourceInterface>> OpenCamera(
    const config::CameraInputConfig& c, ClockInterface* clock) {
  camera_input::CameraInputConfig ci;
  if (c.kind == config::CameraInputKind::kSequence) {
    ci.kind = camera_input::CameraKind::kSequence;
    ci.sequence_dir = c.sequence_dir;
    ci.sequence.intrinsics_path = c.intrinsics_file;
    ci.sequence.depth_scale = c.depth_scale;
    ci.sequence.frame_rate_hz = c.frame_rate_hz;
    ci.sequence.loop = c.loop;
  } else {
    ci.kind = camera_input::CameraKind::kRealSense;
    ci.realsense.serial = c.realsense_serial;
    ci.realsense.width = c.width;
    ci.realsense.height = c.height;
    ci.realsense.fps = c.fps;
    ci.realsense.latency = c.latency;
  }
  return camera_input::CreateCameraSource(ci, clock);
}

}  // namespace

absl::StatusOr<std::unique_ptr<SourceInterface>> MakeLiveSource(config::TetherConfig* config,
                                                                ClockInterface* clock) {
  if (!config->serial.device.empty() && config->serial.protocol == config::SerialProtocol::kCsv &&
      config->uwb.anchors.size() != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("serial.protocol: csv carries two ranges per cycle; uwb.anchors has ",
                     config->uwb.anchors.size(), " anchors (use protocol: pans for more)"));
  }
  if (config->serial.device.empty() && config->camera_input.kind == config::CameraInputKind::kNone) {
    return absl::InvalidArgumentError(
        "source: serial needs a sensor: set serial.device (the UWB board) or camera_input.kind");
  }
  auto source = std::make_unique<LiveSource>(*config, clock);
  if (config->camera_input.kind != config::CameraInputKind::kNone) {
    auto camera = OpenCamera(config->camera_input, clock);
    if (!camera.ok()) {
      return absl::Status(camera.status().code(),
                          absl::StrCat("camera_input: ", camera.status().message()));
    }
    // The camera model back-projects with the images' own intrinsics.
    auto camera_config = camera_input::CameraConfigForSource(config->camera, (*camera)->info());
    if (!camera_config.ok()) {
      return absl::Status(camera_config.status().code(),
                          absl::StrCat("camera_input: ", camera_config.status().message()));
    }
    config->camera = *camera_config;
    auto perception = camera_input::CameraPerception::Create(config->perception, config->camera);
    if (!perception.ok()) return perception.status();
    source->AttachCamera(std::move(*camera), std::move(*perception), config->perception.rate_hz,
                         config->camera_input.realtime_factor);
  }
  source->Start();
  return source;
}

}  // namespace tether
