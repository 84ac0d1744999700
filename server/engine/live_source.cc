// source: serial — the robot's own sensors. Driver threads push measurements
// into a queue stamped with their capture time; the engine polls them once
// they are available (capture + latency), in arrival order, and its reorder
// queue puts them in capture order.
#include <deque>
#include <memory>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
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
      : clock_(clock), start_(clock->Now()), uwb_latency_(config.serial.latency) {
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
      Push(r.capture_time + uwb_latency_, Measurement(std::move(r)));
    });
  }
  ~LiveSource() override { uwb_->Stop(); }

  void Start() { uwb_->Start(); }

  std::string name() const override { return "serial"; }
  absl::Time start_time() const override { return start_; }
  absl::Duration max_latency() const override { return uwb_latency_ + kSlack; }

  bool Poll(absl::Time until, std::vector<SourceEvent>* out) override {
    absl::MutexLock lock(&mu_);
    while (!pending_.empty() && pending_.front().available_time <= until) {
      out->push_back(std::move(pending_.front()));
      pending_.pop_front();
    }
    return true;  // live sensors never end
  }

  std::vector<SourceSensorHealth> SensorHealth() const override {
    const drivers::UwbDriverHealth h = uwb_->Health();
    SourceSensorHealth s;
    s.id = "uwb";
    s.state = ToSourceState(h.state);
    s.rate_hz = h.rate_hz;
    s.errors = h.parse_errors + h.overlong_lines;
    s.detail = absl::StrCat(drivers::StateName(h.state), "; connected ", h.connects, " times");
    if (h.sequence_gaps > 0) absl::StrAppend(&s.detail, "; ", h.sequence_gaps, " cycles missed");
    if (!h.last_error.empty()) absl::StrAppend(&s.detail, "; last error: ", h.last_error);
    return {s};
  }

 private:
  // Measurements arrive from driver threads a little after their capture
  // time plus latency; the engine's reorder window allows for that.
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
  std::unique_ptr<drivers::UwbSerialDriver> uwb_;
  absl::Mutex mu_;
  std::deque<SourceEvent> pending_ ABSL_GUARDED_BY(mu_);
};

}  // namespace

absl::StatusOr<std::unique_ptr<SourceInterface>> MakeLiveSource(const config::TetherConfig& config,
                                                                ClockInterface* clock) {
  if (config.serial.protocol == config::SerialProtocol::kCsv && config.uwb.anchors.size() != 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("serial.protocol: csv carries two ranges per cycle; uwb.anchors has ",
                     config.uwb.anchors.size(), " anchors (use protocol: pans for more)"));
  }
  auto source = std::make_unique<LiveSource>(config, clock);
  source->Start();
  return source;
}

}  // namespace tether
