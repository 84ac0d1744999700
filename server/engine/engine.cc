#include "server/engine/engine.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/protoconv/protoconv.h"

namespace tether {
namespace {

// How much engine time one loop iteration covers when running as fast as possible.
constexpr absl::Duration kFastStep = absl::Milliseconds(100);
// Loop period in real time: bounds the added latency of polling.
constexpr absl::Duration kLoopPeriod = absl::Milliseconds(2);
constexpr absl::Duration kTickPeriod = absl::Milliseconds(10);
constexpr absl::Duration kRateWindow = absl::Seconds(2);

// Measurements per second over the last kRateWindow of capture times.
double Rate(std::deque<absl::Time>* times) {
  if (times->size() < 2) return 0.0;
  const absl::Time newest = times->back();
  while (newest - times->front() > kRateWindow) times->pop_front();
  const double span_s = absl::ToDoubleSeconds(newest - times->front());
  return span_s > 0 ? static_cast<double>(times->size() - 1) / span_s : 0.0;
}

}  // namespace

absl::StatusOr<std::unique_ptr<Engine>> Engine::Create(const config::TetherConfig& config,
                                                       std::unique_ptr<SourceInterface> source,
                                                       EngineOptions options,
                                                       ClockInterface* clock) {
  if (source == nullptr) return absl::InvalidArgumentError("engine: no source");
  if (!(options.speed >= 0)) return absl::InvalidArgumentError("engine: speed must be >= 0");
  std::unique_ptr<Engine> engine(
      new Engine(config, std::move(source), std::move(options), clock));
  if (!engine->options_.record_path.empty()) {
    auto writer = recording::RecordingWriter::Open(engine->options_.record_path);
    if (!writer.ok()) return writer.status();
    engine->writer_ = std::move(*writer);
    v1::LogRecord header;
    *header.mutable_time() = protoconv::ToProto(engine->source_start_);
    auto* h = header.mutable_header();
    h->set_tether_version(TETHER_VERSION);
    h->set_source(engine->source_->name());
    h->set_config_yaml(engine->options_.config_yaml);
    *h->mutable_start_time() = protoconv::ToProto(engine->source_start_);
    engine->Record(header);
  }
  // The status is whole before the loop's first pass: a client asking as
  // soon as the server is up sees every sensor (with nothing counted yet),
  // not an empty list.
  engine->PublishSnapshot();
  return engine;
}

Engine::Engine(const config::TetherConfig& config, std::unique_ptr<SourceInterface> source,
               EngineOptions options, ClockInterface* clock)
    : config_(config),
      source_(std::move(source)),
      options_(std::move(options)),
      clock_(clock),
      tracker_(config.tracking.estimator == config::Estimator::kTracker
                   ? std::make_unique<tracking::Tracker>(config)
                   : nullptr),
      pipeline_(config),
      // The tracker fuses late measurements at their capture time itself, so it
      // takes them as they arrive (no added latency); the per-frame pipeline
      // needs them in capture order.
      queue_(source_->in_dispatch_order() || tracker_ != nullptr ? absl::ZeroDuration()
                                                                 : source_->max_latency()),
      source_start_(source_->start_time()),
      source_now_(source_->start_time()),
      now_(source_->start_time()) {
  status_.source = source_->name();
  status_.estimator = tracker_ ? "tracker" : "per_frame";
  status_.start_time = source_start_;
}

Engine::~Engine() { Stop(); }

void Engine::AddObserver(EngineObserver* observer) { observers_.push_back(observer); }

void Engine::Start() {
  wall_start_ = options_.source_is_wall_clock ? source_start_ : clock_->Now();
  thread_ = std::thread([this] { Run(); });
}

void Engine::Stop() {
  stop_ = true;
  if (thread_.joinable()) thread_.join();
  if (writer_) writer_->Flush().IgnoreError();
}

void Engine::WaitUntilFinished() { finished_.WaitForNotification(); }

void Engine::SetTarget(const std::string& operator_name,
                       std::vector<std::vector<float>> face_templates,
                       std::vector<std::vector<float>> body_templates) {
  absl::MutexLock lock(&mu_);
  target_ = operator_name;
  inbox_.push_back(
      TargetChange{operator_name, std::move(face_templates), std::move(body_templates)});
}

void Engine::SetGallery(identity::Gallery gallery) {
  absl::MutexLock lock(&mu_);
  pending_gallery_ = std::move(gallery);
}

void Engine::PushOdometry(const Odometry& odometry) {
  absl::MutexLock lock(&mu_);
  inbox_.push_back(Measurement(odometry));
  ++status_.odometry_samples;
}

std::string Engine::target() const {
  absl::MutexLock lock(&mu_);
  return target_;
}

std::optional<TargetEstimate> Engine::last_target() const {
  absl::MutexLock lock(&mu_);
  return last_target_;
}

std::vector<TrackEstimate> Engine::Tracks() const {
  absl::MutexLock lock(&mu_);
  return tracks_;
}

EngineStatus Engine::Status() const {
  EngineStatus s;
  {
    absl::MutexLock lock(&mu_);
    s = status_;
  }
  // The drivers' view, asked now rather than on every engine loop
  // (SensorHealth() is thread-safe).
  for (SourceSensorHealth& h : source_->SensorHealth()) {
    for (SensorStatusSnapshot& sensor : s.sensors) {
      if (sensor.id == h.id) sensor.driver = std::move(h);
    }
  }
  return s;
}

absl::Time Engine::Now() const {
  absl::MutexLock lock(&mu_);
  return now_;
}

void Engine::Record(const v1::LogRecord& record) {
  if (!writer_) return;
  // A full disk must not stop the robot: the recording is best effort, and
  // the failure shows in the log once.
  static bool reported = false;
  absl::Status s = writer_->Write(record);
  if (!s.ok() && !reported) {
    reported = true;
    fprintf(stderr, "tetherd: recording stopped: %s\n", std::string(s.message()).c_str());
  }
}

void Engine::Dispatch(const std::variant<Measurement, TargetChange>& input, absl::Time now) {
  if (const auto* change = std::get_if<TargetChange>(&input)) {
    pipeline_.SetTarget(change->operator_name, change->body_templates);
    if (tracker_) {
      tracker_->SetTarget(change->operator_name, change->face_templates, change->body_templates);
    }
    if (writer_) {
      v1::LogRecord r;
      *r.mutable_time() = protoconv::ToProto(now);
      *r.mutable_arrival_time() = protoconv::ToProto(now);
      auto* t = r.mutable_set_target();
      t->set_operator_(change->operator_name);
      for (const auto& e : change->face_templates) {
        t->add_face_templates()->mutable_values()->Add(e.begin(), e.end());
      }
      for (const auto& e : change->body_templates) {
        t->add_body_templates()->mutable_values()->Add(e.begin(), e.end());
      }
      Record(r);
    }
    return;
  }
  const Measurement& m = std::get<Measurement>(input);
  if (writer_) Record(protoconv::ToRecord(m, now));
  if (std::holds_alternative<UwbRanging>(m)) {
    uwb_times_.push_back(CaptureTime(m));
    ++uwb_counters_.measurements;
    uwb_counters_.last_capture_time = CaptureTime(m);
  }
  if (const auto* d = std::get_if<PersonDetections>(&m)) {
    for (EngineObserver* o : observers_) o->OnDetections(*d);
    camera_times_.push_back(CaptureTime(m));
    ++camera_counters_.measurements;
    camera_counters_.last_capture_time = CaptureTime(m);
  }

  PipelineOutput out;
  if (tracker_) {
    tracking::TrackerOutput t = tracker_->Process(m);
    out.target = std::move(t.target);
    out.track_changes = std::move(t.track_changes);
  } else {
    out = pipeline_.Process(m);
  }
  Publish(std::move(out));
}

void Engine::Publish(PipelineOutput out) {
  if (out.target) {
    ++estimates_;
    if (writer_) {
      v1::LogRecord r;
      *r.mutable_time() = protoconv::ToProto(out.target->measurement_time);
      protoconv::ToProto(*out.target, /*include_sources=*/true, r.mutable_target_pose());
      Record(r);
    }
    for (EngineObserver* o : observers_) o->OnTarget(*out.target);
  }
  if (!out.track_changes.empty()) {
    for (EngineObserver* o : observers_) o->OnTrackChanges(out.track_changes);
  }
  absl::MutexLock lock(&mu_);
  if (out.target) last_target_ = out.target;
  if (!out.track_changes.empty()) tracks_ = tracker_ ? tracker_->Tracks() : pipeline_.Tracks();
}

void Engine::PublishSnapshot() {
  EngineStatus s;
  s.source = source_->name();
  s.estimator = tracker_ ? "tracker" : "per_frame";
  s.start_time = source_start_;
  SensorCounters uwb = uwb_counters_, camera = camera_counters_;
  if (tracker_) {
    const tracking::TrackerCounters& c = tracker_->counters();
    uwb.errors = c.uwb_errors;
    uwb.rejected = c.gated_uwb;
    uwb.obstructed = c.obstructed;
    camera.rejected = c.gated_camera;
    s.gated_uwb = c.gated_uwb;
    s.gated_camera = c.gated_camera;
    s.late_measurements = c.late + c.too_late;
    s.clock_resets = c.clock_resets;
  } else {
    uwb.errors = pipeline_.uwb_counters().errors;
    uwb.rejected = pipeline_.uwb_counters().rejected;
    uwb.obstructed = pipeline_.uwb_counters().obstructed;
    camera.rejected = pipeline_.camera_counters().rejected;
    s.fusion_rejections = pipeline_.fusion_rejections();
    s.late_measurements = queue_.late();
  }
  s.sensors.push_back({"uwb", uwb, Rate(&uwb_times_), std::nullopt});
  s.sensors.push_back({"camera", camera, Rate(&camera_times_), std::nullopt});
  // (`driver`: filled in by Status(), when someone asks.)
  s.estimates = estimates_;
  s.finished = finished_.HasBeenNotified();
  absl::MutexLock lock(&mu_);
  s.odometry_samples = status_.odometry_samples;
  s.tracks = static_cast<int>(tracks_.size());
  status_ = std::move(s);
  now_ = source_now_;
}

absl::Duration Engine::SleepBeforeNextPoll() const {
  // Clients' inputs and ticks are served at least every kLoopPeriod; a
  // source that knows when its next event is due is polled right then, so a
  // simulated measurement is published as soon as it is available, not up
  // to a loop period later.
  if (finished_.HasBeenNotified() || options_.speed <= 0) return kLoopPeriod;
  const std::optional<absl::Time> next = source_->NextAvailableTime();
  if (!next || *next == absl::InfiniteFuture()) return kLoopPeriod;
  const absl::Time next_wall = wall_start_ + (*next - source_start_) / options_.speed;
  return std::clamp(next_wall - clock_->Now(), absl::ZeroDuration(), kLoopPeriod);
}

void Engine::Run() {
  bool more = true;
  absl::Time last_tick = absl::InfinitePast();
  std::vector<SourceEvent> events;
  std::vector<Measurement> ready;
  std::vector<std::variant<Measurement, TargetChange>> inbox;
  while (!stop_) {
    absl::Time until = options_.speed > 0
                           ? source_start_ + (clock_->Now() - wall_start_) * options_.speed
                           : source_now_ + kFastStep;
    if (options_.speed <= 0 && queue_.size() == 0) {
      // As fast as possible with nothing pending: skip to the source's next
      // event, so that a pause in a recording costs one loop, not one per
      // 100 ms of it.
      const std::optional<absl::Time> next = more ? source_->NextAvailableTime() : std::nullopt;
      if (next && *next > until && *next != absl::InfiniteFuture()) until = *next;
    }
    if (until < source_now_) until = source_now_;

    events.clear();
    if (more) more = source_->Poll(until, &events);
    source_now_ = until;

    // Inputs pushed by clients (odometry, target changes) join at engine time.
    std::optional<identity::Gallery> gallery;
    {
      absl::MutexLock lock(&mu_);
      inbox.swap(inbox_);
      gallery.swap(pending_gallery_);
    }
    if (gallery && tracker_) tracker_->SetGallery(std::move(*gallery));
    for (auto& input : inbox) {
      if (auto* m = std::get_if<Measurement>(&input)) {
        queue_.Push(std::move(*m));
      } else {
        Dispatch(input, source_now_);
      }
    }
    inbox.clear();

    for (SourceEvent& e : events) {
      if (auto* truth = std::get_if<GroundTruth>(&e.payload)) {
        if (writer_) Record(protoconv::ToRecord(*truth));
      } else if (auto* change = std::get_if<TargetChange>(&e.payload)) {
        // A change from the source (a recording, the simulated scene); the
        // clients' own changes set target_ when they are made (SetTarget).
        {
          absl::MutexLock lock(&mu_);
          target_ = change->operator_name;
        }
        Dispatch(*change, e.available_time);
      } else if (source_->in_dispatch_order()) {
        Dispatch(std::get<Measurement>(e.payload), e.available_time);
      } else {
        queue_.Push(std::move(std::get<Measurement>(e.payload)));
      }
    }

    ready.clear();
    if (more) {
      queue_.Release(source_now_, &ready);
    } else {
      queue_.Drain(&ready);
    }
    for (Measurement& m : ready) Dispatch(m, source_now_);
    if (options_.idle_updates && tracker_ && more) {
      // Capture times up to now minus the latency window have all arrived.
      PipelineOutput idle;
      idle.target = tracker_->Idle(source_now_ - source_->max_latency());
      if (idle.target) Publish(std::move(idle));
    }

    if (source_now_ - last_tick >= kTickPeriod) {
      last_tick = source_now_;
      for (EngineObserver* o : observers_) o->OnTick(source_now_);
    }
    PublishSnapshot();

    if (!more && queue_.size() == 0 && !finished_.HasBeenNotified()) {
      if (writer_) writer_->Flush().IgnoreError();
      finished_.Notify();
      PublishSnapshot();
    }
    if (finished_.HasBeenNotified() && options_.speed == 0) {
      // Nothing more will come; idle without spinning.
      absl::SleepFor(absl::Milliseconds(10));
      continue;
    }
    if (options_.speed > 0 || finished_.HasBeenNotified()) absl::SleepFor(SleepBeforeNextPoll());
  }
}

}  // namespace tether
