// A recording as a source: inputs, target changes and ground truth in file
// order, each available at its recorded arrival time.

#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "server/engine/source.h"
#include "server/protoconv/protoconv.h"
#include "server/recording/recording.h"

namespace tether {
namespace {

class ReplaySource final : public SourceInterface {
 public:
  ReplaySource(std::string source_name, absl::Time start, std::vector<SourceEvent> events)
      : name_(std::move(source_name)), start_(start), events_(std::move(events)) {}

  std::string name() const override { return "replay"; }
  std::string recorded_source() const override { return name_; }
  absl::Time start_time() const override { return start_; }
  bool in_dispatch_order() const override { return true; }
  absl::Duration max_latency() const override { return absl::ZeroDuration(); }

  std::optional<absl::Time> NextAvailableTime() const override {
    if (next_ >= events_.size()) return std::nullopt;
    return events_[next_].available_time;
  }

  bool Poll(absl::Time until, std::vector<SourceEvent>* out) override {
    while (next_ < events_.size() && events_[next_].available_time <= until) {
      out->push_back(events_[next_++]);
    }
    return next_ < events_.size();
  }

 private:
  std::string name_;
  absl::Time start_;
  std::vector<SourceEvent> events_;
  size_t next_ = 0;
};

// The times a recording may hold: a sensor's clock may be unset (1970 plus
// its uptime) but nothing is stamped centuries ahead. Outside this range the
// engine's arithmetic on durations (prediction, rates) would overflow or take
// forever to reach the record, so such a record is refused, by index.
const absl::Time kEarliestRecordTime = absl::UnixEpoch();
const absl::Time kLatestRecordTime = absl::FromCivil(absl::CivilSecond(2200, 1, 1), absl::UTCTimeZone());

absl::Status CheckTimestamp(const google::protobuf::Timestamp& t, const char* field) {
  if (t.nanos() < 0 || t.nanos() > 999999999) {
    return absl::InvalidArgumentError(
        absl::StrCat(field, ".nanos: ", t.nanos(), " is outside [0, 999999999]"));
  }
  const absl::Time time = protoconv::FromProto(t);
  if (time < kEarliestRecordTime || time >= kLatestRecordTime) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: %d s after 1970 (%s) is outside 1970-01-01 to 2200-01-01", field, t.seconds(),
        absl::FormatTime("%Y-%m-%dT%H:%M:%SZ", time, absl::UTCTimeZone())));
  }
  return absl::OkStatus();
}

absl::Status CheckTimes(const v1::LogRecord& r) {
  if (absl::Status s = CheckTimestamp(r.time(), "time"); !s.ok()) return s;
  if (r.has_arrival_time()) {
    if (absl::Status s = CheckTimestamp(r.arrival_time(), "arrival_time"); !s.ok()) return s;
  }
  if (r.has_header()) {
    if (absl::Status s = CheckTimestamp(r.header().start_time(), "header.start_time"); !s.ok()) {
      return s;
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::unique_ptr<SourceInterface>> MakeReplaySource(const std::string& path) {
  auto records = recording::ReadAll(path);
  if (!records.ok()) return records.status();
  return MakeReplaySource(*records, path);
}

absl::StatusOr<std::unique_ptr<SourceInterface>> MakeReplaySource(
    const std::vector<v1::LogRecord>& records, const std::string& path) {
  std::vector<SourceEvent> events;
  std::string recorded_source = "unknown";
  std::optional<absl::Time> start;
  absl::Time last = absl::InfinitePast();
  for (size_t i = 0; i < records.size(); ++i) {
    const v1::LogRecord& r = records[i];
    if (absl::Status times = CheckTimes(r); !times.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": record ", i, ": ", times.message()));
    }
    const absl::Time time = protoconv::FromProto(r.time());
    const absl::Time arrival =
        r.has_arrival_time() ? protoconv::FromProto(r.arrival_time()) : time;
    // Keep availability monotone so file order is dispatch order.
    const absl::Time available = std::max(arrival, last);
    switch (r.record_case()) {
      case v1::LogRecord::kHeader:
        recorded_source = r.header().source();
        start = protoconv::FromProto(r.header().start_time());
        continue;
      case v1::LogRecord::kTargetPose:
        continue;  // an output: the replay produces its own
      case v1::LogRecord::kSetTarget: {
        TargetChange change;
        change.operator_name = r.set_target().operator_();
        for (const auto& e : r.set_target().face_templates()) {
          change.face_templates.emplace_back(e.values().begin(), e.values().end());
        }
        for (const auto& e : r.set_target().body_templates()) {
          change.body_templates.emplace_back(e.values().begin(), e.values().end());
        }
        events.push_back({available, std::move(change)});
        break;
      }
      case v1::LogRecord::kGroundTruth: {
        GroundTruth g;
        g.time = time;
        for (const auto& p : r.ground_truth().people()) {
          GroundTruth::Person person;
          person.id = p.id();
          person.is_operator = p.is_operator();
          person.p_R = {p.position_m().x(), p.position_m().y()};
          person.v_R = {p.velocity_mps().x(), p.velocity_mps().y()};
          person.yaw_rad = p.yaw_rad();
          g.people.push_back(person);
        }
        g.p_OR = {r.ground_truth().robot_position_m().x(), r.ground_truth().robot_position_m().y()};
        g.robot_yaw_rad = r.ground_truth().robot_yaw_rad();
        events.push_back({available, g});
        break;
      }
      default: {
        auto m = protoconv::FromRecord(r);
        if (!m.ok()) {
          return absl::InvalidArgumentError(
              absl::StrCat(path, ": record ", i, ": ", m.status().message()));
        }
        events.push_back({available, std::move(*m)});
        break;
      }
    }
    last = available;
  }
  if (!start) start = events.empty() ? absl::UnixEpoch() : events.front().available_time;
  return std::unique_ptr<SourceInterface>(
      new ReplaySource(recorded_source, *start, std::move(events)));
}

}  // namespace tether
