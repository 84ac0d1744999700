// The built-in simulator as a source.

#include <algorithm>

#include "server/engine/source.h"
#include "server/sim/simulator.h"

namespace tether {
namespace {

class SimulatorSource final : public SourceInterface {
 public:
  SimulatorSource(std::unique_ptr<sim::Simulator> sim, absl::Duration max_latency)
      : sim_(std::move(sim)), max_latency_(max_latency) {}

  std::string name() const override { return "simulator"; }
  absl::Time start_time() const override { return sim_->start_time(); }
  absl::Duration max_latency() const override { return max_latency_; }
  std::optional<TargetChange> SimulatedOperator() const override {
    TargetChange t;
    t.operator_name = "operators/sim-operator";
    t.face_templates = {sim_->FaceIdentity("operator")};
    t.body_templates = {sim_->BodyIdentity("operator")};
    return t;
  }

  std::optional<absl::Time> NextAvailableTime() const override {
    return sim_->NextAvailableTime();
  }

  bool Poll(absl::Time until, std::vector<SourceEvent>* out) override {
    events_.clear();
    sim_->Step(until, &events_);
    for (sim::SimEvent& e : events_) {
      std::visit(
          [&](auto& payload) {
            using T = std::decay_t<decltype(payload)>;
            if constexpr (std::is_same_v<T, GroundTruth>) {
              out->push_back({e.available_time, std::move(payload)});
            } else {
              out->push_back({e.available_time, Measurement(std::move(payload))});
            }
          },
          e.payload);
    }
    return !sim_->finished();
  }

 private:
  std::unique_ptr<sim::Simulator> sim_;
  absl::Duration max_latency_;
  std::vector<sim::SimEvent> events_;
};

}  // namespace

absl::StatusOr<std::unique_ptr<SourceInterface>> MakeSimulatorSource(
    const config::TetherConfig& config, absl::Time start_time) {
  auto sim = sim::Simulator::Create(config, start_time);
  if (!sim.ok()) return sim.status();
  // The reorder window covers the slowest sensor (usually the camera's
  // perception latency) plus a margin for scheduling.
  const absl::Duration window =
      absl::Seconds(std::max(config.simulator.camera_latency_s, config.simulator.uwb_latency_s)) +
      absl::Milliseconds(20);
  return std::unique_ptr<SourceInterface>(new SimulatorSource(std::move(*sim), window));
}

}  // namespace tether
