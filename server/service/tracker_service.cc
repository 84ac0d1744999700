#include "server/service/tracker_service.h"

#include <algorithm>
#include <cmath>
#include <deque>
#include <map>
#include <utility>

#include "absl/strings/str_cat.h"
#include "server/protoconv/protoconv.h"
#include "server/service/status_util.h"

namespace tether::service {
namespace {

constexpr int kDefaultPageSize = 100;
constexpr int kMaxPageSize = 1000;
// A subscriber's conflation buffer for track updates; past this it is
// replaced by a fresh snapshot (bounded memory for a stalled client).
constexpr size_t kMaxPendingTracks = 1000;

// The period that `max_rate_hz` allows, or an error naming the field.
absl::StatusOr<absl::Duration> MinPeriod(double max_rate_hz) {
  if (!std::isfinite(max_rate_hz) || max_rate_hz < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("max_rate_hz: must be a finite number >= 0 (0 = every update), got ",
                     max_rate_hz));
  }
  if (max_rate_hz == 0) return absl::ZeroDuration();
  return absl::Seconds(1.0 / max_rate_hz);
}

// Characters (code points) of a UTF-8 string; protobuf has already checked
// that a `string` field is valid UTF-8.
size_t Utf8Length(const std::string& s) {
  size_t n = 0;
  for (unsigned char c : s) n += (c & 0xC0) != 0x80;
  return n;
}

}  // namespace

// ------------------------------------------------------------ Stream reactors

// A server stream that sends only the newest state: the subclass keeps what
// is pending (under mu_) and builds the next message when the previous write
// has finished. At most one write is in flight; finishing waits for it.
template <typename Msg>
class ConflatingWriter : public grpc::ServerWriteReactor<Msg> {
 public:
  // Sends the next message if there is one and no write is in flight.
  void MaybeWrite(absl::Time now) {
    const Msg* next = nullptr;
    {
      absl::MutexLock lock(&mu_);
      if (in_flight_ || finish_requested_) return;
      next = NextLocked(now);
      if (next == nullptr) return;
      in_flight_ = true;
    }
    this->StartWrite(next);
  }

  void RequestFinish(const grpc::Status& status) {
    {
      absl::MutexLock lock(&mu_);
      if (finish_requested_) return;
      finish_requested_ = true;
      final_status_ = status;
      if (in_flight_) return;  // OnWriteDone finishes
    }
    this->Finish(status);
  }

  void OnWriteDone(bool ok) override {
    bool finish_now = false;
    {
      absl::MutexLock lock(&mu_);
      in_flight_ = false;
      finish_now = finish_requested_;
    }
    if (finish_now) {
      this->Finish(final_status_);
      return;
    }
    if (!ok) {
      RequestFinish(grpc::Status(grpc::StatusCode::CANCELLED, "write failed: client gone"));
      return;
    }
    MaybeWrite(absl::Now());
  }

  void OnCancel() override { RequestFinish(grpc::Status::CANCELLED); }

 protected:
  // The next message to write, or nullptr; it must stay valid until the write
  // is done (the subclass owns it and changes it only here).
  virtual const Msg* NextLocked(absl::Time now) ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) = 0;

  absl::Mutex mu_;
  bool finish_requested_ ABSL_GUARDED_BY(mu_) = false;

 private:
  bool in_flight_ ABSL_GUARDED_BY(mu_) = false;
  grpc::Status final_status_;  // written before finish_requested_ is set
};

// StreamTargetPose: reads the service's ring of shared, serialised poses
// through its own cursor (tracker_service.h). Owned by itself while gRPC uses
// it (self_, released in OnDone) and by the stream lists' copies, so the
// fan-out thread may still call MaybeWrite on a finished stream (a no-op).
class PoseStream final : public ConflatingWriter<grpc::ByteBuffer> {
 public:
  static std::shared_ptr<PoseStream> Create(TrackerService* service, absl::Duration min_period,
                                            bool include_sources) {
    std::shared_ptr<PoseStream> s(new PoseStream(service, min_period, include_sources));
    s->self_ = s;
    return s;
  }

  bool rate_limited() const { return min_period_ > absl::ZeroDuration(); }

  void OnDone() override {
    std::shared_ptr<PoseStream> self;
    {
      absl::MutexLock lock(&mu_);
      self = std::move(self_);
    }
    service_->RemovePoseStream(this);
    // `self` may be the last reference: nothing after this line.
  }

 private:
  PoseStream(TrackerService* service, absl::Duration min_period, bool include_sources)
      : service_(service),
        min_period_(min_period),
        include_sources_(include_sources),
        // Poses published from now on; none from before the subscription.
        sent_(service->poses_published()) {}

  const grpc::ByteBuffer* NextLocked(absl::Time now) override ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    if (self_ == nullptr) return nullptr;  // done
    if (now - last_write_ < min_period_) return nullptr;
    std::shared_ptr<const EncodedPose> next = service_->NextPose(sent_, rate_limited());
    if (next == nullptr) return nullptr;
    in_flight_msg_ = std::move(next);
    sent_ = in_flight_msg_->index;
    last_write_ = now;
    return include_sources_ ? &in_flight_msg_->full : &in_flight_msg_->lean;
  }

  TrackerService* const service_;
  const absl::Duration min_period_;
  const bool include_sources_;
  std::shared_ptr<PoseStream> self_ ABSL_GUARDED_BY(mu_);
  uint64_t sent_ ABSL_GUARDED_BY(mu_);  // publication index of the newest pose written
  std::shared_ptr<const EncodedPose> in_flight_msg_ ABSL_GUARDED_BY(mu_);
  absl::Time last_write_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
};

// StreamTracks: a snapshot, then the newest state of each changed track, then
// heartbeats when idle.
class TracksStream final : public ConflatingWriter<v1::StreamTracksResponse> {
 public:
  TracksStream(TrackerService* service, absl::Duration min_period, absl::Duration heartbeat)
      : service_(service), min_period_(min_period), heartbeat_(heartbeat) {}

  void SetSnapshot(std::vector<TrackEstimate> tracks, absl::Time time) {
    absl::MutexLock lock(&mu_);
    snapshot_ = std::move(tracks);
    snapshot_time_ = time;
    snapshot_pending_ = true;
    started_ = true;
    pending_.clear();
    order_.clear();
  }

  // Engine thread: conflate per track id.
  void Offer(const std::vector<TrackEstimate>& changes) {
    absl::MutexLock lock(&mu_);
    if (finish_requested_) return;
    for (const TrackEstimate& t : changes) {
      if (pending_.emplace(t.id, t).second) {
        order_.push_back(t.id);
      } else {
        pending_[t.id] = t;
      }
    }
    if (pending_.size() > kMaxPendingTracks) overflowed_ = true;
  }

  void OnDone() override {
    service_->RemoveTracksStream(this);
    delete this;
  }

 private:
  const v1::StreamTracksResponse* NextLocked(absl::Time now) override
      ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_) {
    // The ticker may reach a stream registered a moment before its snapshot
    // is set: nothing goes out before the snapshot.
    if (!started_) return nullptr;
    if (overflowed_) {
      // Too far behind: start over from the current state.
      overflowed_ = false;
      pending_.clear();
      order_.clear();
      snapshot_pending_ = true;
      snapshot_ = service_->engine_->Tracks();
      snapshot_time_ = now;
    }
    msg_.Clear();
    if (snapshot_pending_) {
      snapshot_pending_ = false;
      auto* snap = msg_.mutable_snapshot();
      for (const TrackEstimate& t : snapshot_) protoconv::ToProto(t, snap->add_tracks());
      *snap->mutable_measurement_time() = protoconv::ToProto(snapshot_time_);
      snapshot_.clear();
    } else if (!order_.empty() && now - last_write_ >= min_period_) {
      const uint64_t id = order_.front();
      order_.pop_front();
      protoconv::ToProto(pending_[id], msg_.mutable_update());
      pending_.erase(id);
    } else if (order_.empty() && now - last_write_ >= heartbeat_) {
      msg_.mutable_heartbeat();
    } else {
      return nullptr;
    }
    msg_.set_sequence(++sequence_);
    *msg_.mutable_publish_time() = protoconv::ToProto(absl::Now());
    last_write_ = now;
    return &msg_;
  }

  TrackerService* const service_;
  const absl::Duration min_period_;
  const absl::Duration heartbeat_;
  bool started_ ABSL_GUARDED_BY(mu_) = false;  // SetSnapshot has run
  bool snapshot_pending_ ABSL_GUARDED_BY(mu_) = false;
  std::vector<TrackEstimate> snapshot_ ABSL_GUARDED_BY(mu_);
  absl::Time snapshot_time_ ABSL_GUARDED_BY(mu_);
  std::map<uint64_t, TrackEstimate> pending_ ABSL_GUARDED_BY(mu_);
  std::deque<uint64_t> order_ ABSL_GUARDED_BY(mu_);
  bool overflowed_ ABSL_GUARDED_BY(mu_) = false;
  v1::StreamTracksResponse msg_ ABSL_GUARDED_BY(mu_);
  uint64_t sequence_ ABSL_GUARDED_BY(mu_) = 0;
  absl::Time last_write_ ABSL_GUARDED_BY(mu_) = absl::InfinitePast();
};

// ------------------------------------------------------------ TrackerService

TrackerService::TrackerService(Engine* engine, identity::OperatorStoreInterface* operators,
                               ServiceOptions options, ImageAnalyser* images)
    : engine_(engine),
      operators_(operators),
      options_(std::move(options)),
      images_(images),
      heavy_rpcs_(options_.heavy_rpc_rate_hz, options_.heavy_rpc_burst) {
  RefreshGallery();
  const size_t workers = static_cast<size_t>(std::max(options_.fanout_threads, 1));
  for (size_t w = 0; w < workers; ++w) {
    fanout_threads_.emplace_back([this, w, workers] { FanOut(w, workers); });
  }
}

TrackerService::~TrackerService() {
  {
    absl::MutexLock lock(&fanout_mu_);
    fanout_stop_ = true;
  }
  fanout_cv_.SignalAll();
  for (std::thread& t : fanout_threads_) t.join();
}

int TrackerService::stream_count() const {
  absl::MutexLock lock(&mu_);
  return streams_;
}

grpc::Status TrackerService::AdmitStream() {
  absl::MutexLock lock(&mu_);
  if (shutting_down_) return grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down");
  if (streams_ >= options_.max_streams) {
    return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                        absl::StrCat("too many streams: the server allows ", options_.max_streams,
                                     " concurrent streams (service.max_streams)"));
  }
  ++streams_;
  return grpc::Status::OK;
}

void TrackerService::RemovePoseStream(PoseStream* s) {
  // Destroyed outside the lock (the last reference may be among them).
  std::shared_ptr<PoseStream> removed, removed_limited;
  {
    absl::MutexLock lock(&mu_);
    const auto take = [s](std::vector<std::shared_ptr<PoseStream>>* v) {
      std::shared_ptr<PoseStream> out;
      for (auto& p : *v) {
        if (p.get() != s) continue;
        out = std::move(p);
        p = std::move(v->back());
        v->pop_back();
        break;
      }
      return out;
    };
    removed = take(&pose_streams_);
    removed_limited = take(&limited_pose_streams_);
    if (removed == nullptr) return;
    --streams_;
    ++pose_streams_version_;
  }
  WakeFanOut();  // so its snapshot lets go of the stream (the last walk, at the next pose)
}

void TrackerService::RemoveTracksStream(TracksStream* s) {
  absl::MutexLock lock(&mu_);
  if (tracks_streams_.erase(s) > 0) --streams_;
}

void TrackerService::FinishAllStreams() {
  absl::MutexLock lock(&mu_);
  shutting_down_ = true;
  // Reactions never run inline in Finish (user reactors are not inlineable),
  // so OnDone cannot re-enter this lock here.
  const grpc::Status unavailable(grpc::StatusCode::UNAVAILABLE, "server is shutting down");
  for (const auto& s : pose_streams_) s->RequestFinish(unavailable);
  for (TracksStream* s : tracks_streams_) s->RequestFinish(unavailable);
  AbortEnrollmentsLocked();
}

uint64_t TrackerService::poses_published() const {
  absl::ReaderMutexLock lock(&poses_mu_);
  return poses_published_;
}

std::shared_ptr<const EncodedPose> TrackerService::NextPose(uint64_t after,
                                                            bool newest_only) const {
  absl::ReaderMutexLock lock(&poses_mu_);
  const uint64_t newest = poses_published_;
  if (newest <= after) return nullptr;
  // In order while at most kPoseStreamQueue behind; further behind (or rate
  // limited), the newest: a reader that fell behind gets fresh poses, not the
  // rest of a backlog.
  const uint64_t index = newest_only || newest - after > kPoseStreamQueue ? newest : after + 1;
  return ring_[index % kPoseStreamQueue];
}

void TrackerService::WakeFanOut() {
  {
    absl::MutexLock lock(&fanout_mu_);
    ++fanout_wakes_;
  }
  fanout_cv_.SignalAll();
}

void TrackerService::FanOut(size_t worker, size_t workers) {
  // Rate-limited streams wait for their period; they are checked this often
  // (and on every pose). The others need no tick.
  constexpr absl::Duration kRateTick = absl::Milliseconds(5);
  std::shared_ptr<const PoseStreamList> all;
  PoseStreamList limited;
  uint64_t version = 0, walked = 0, seen_wakes = 0;
  absl::Time last_tick = absl::InfinitePast();
  for (;;) {
    {
      absl::MutexLock lock(&fanout_mu_);
      const absl::Time deadline =
          limited.empty() ? absl::InfiniteFuture() : last_tick + kRateTick;
      while (!fanout_stop_ && fanout_wakes_ == seen_wakes) {
        if (fanout_cv_.WaitWithDeadline(&fanout_mu_, deadline)) break;  // timed out
      }
      if (fanout_stop_) return;
      seen_wakes = fanout_wakes_;
    }
    {
      absl::MutexLock lock(&mu_);
      if (pose_streams_snapshot_version_ != pose_streams_version_ || !pose_streams_snapshot_) {
        pose_streams_snapshot_ = std::make_shared<const PoseStreamList>(pose_streams_);
        pose_streams_snapshot_version_ = pose_streams_version_;
      }
      all = pose_streams_snapshot_;
      if (version != pose_streams_version_) {
        version = pose_streams_version_;
        limited = limited_pose_streams_;
      }
    }
    const uint64_t published = poses_published();
    const absl::Time now = absl::Now();
    if (published != walked) {
      // A new pose: every idle stream starts writing it (busy ones take it
      // in their OnWriteDone), each stream claimed by whichever fan-out
      // thread gets to it first.
      std::shared_ptr<PoseWalk> walk;
      {
        absl::MutexLock lock(&fanout_mu_);
        if (!walk_ || walk_->pose < published) walk_ = std::make_shared<PoseWalk>(published, all);
        walk = walk_;
      }
      walked = std::max(published, walk->pose);
      const PoseStreamList& streams = *walk->streams;
      for (size_t i = walk->next.fetch_add(1, std::memory_order_relaxed); i < streams.size();
           i = walk->next.fetch_add(1, std::memory_order_relaxed)) {
        streams[i]->MaybeWrite(now);
      }
      last_tick = now;
    } else if (!limited.empty() && now - last_tick >= kRateTick) {
      for (size_t i = worker; i < limited.size(); i += workers) limited[i]->MaybeWrite(now);
      last_tick = now;
    }
  }
}

void TrackerService::OnTarget(const TargetEstimate& estimate) {
  // Convert and serialise once; every subscriber shares the bytes. Nothing in
  // a TargetPose is per subscriber except whether it has `sources`.
  v1::TargetPose msg;
  protoconv::ToProto(estimate, /*include_sources=*/true, &msg);
  *msg.mutable_publish_time() = protoconv::ToProto(absl::Now());
  auto pose = std::make_shared<EncodedPose>();
  bool own = false;
  // The typed method's own serialiser: the bytes it would have sent.
  grpc::Status full = grpc::SerializationTraits<v1::TargetPose>::Serialize(msg, &pose->full, &own);
  msg.clear_sources();
  grpc::Status lean = grpc::SerializationTraits<v1::TargetPose>::Serialize(msg, &pose->lean, &own);
  if (!full.ok() || !lean.ok()) return;  // only for messages over 2 GB
  std::shared_ptr<const EncodedPose> dropped;
  {
    absl::MutexLock lock(&poses_mu_);
    pose->index = ++poses_published_;
    dropped = std::exchange(ring_[pose->index % kPoseStreamQueue], std::move(pose));
  }
  WakeFanOut();
}

void TrackerService::OnTrackChanges(const std::vector<TrackEstimate>& changes) {
  const absl::Time now = absl::Now();
  absl::MutexLock lock(&mu_);
  for (TracksStream* s : tracks_streams_) {
    s->Offer(changes);
    s->MaybeWrite(now);
  }
}

void TrackerService::OnTick(absl::Time) {
  // StreamTracks' rate limits and heartbeats, enrollments' timeouts. (Pose
  // streams are ticked by the fan-out thread, and only the rate-limited ones.)
  const absl::Time now = absl::Now();
  absl::MutexLock lock(&mu_);
  for (TracksStream* s : tracks_streams_) s->MaybeWrite(now);
  TickEnrollmentsLocked();
}

grpc::ServerWriteReactor<grpc::ByteBuffer>* TrackerService::StreamTargetPose(
    grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* raw) {
  using Rejected = RejectedWriter<grpc::ByteBuffer>;
  // As the typed method: a request that does not parse is UNIMPLEMENTED (what
  // gRPC answers when it cannot deserialise a typed request), before auth.
  v1::StreamTargetPoseRequest request;
  grpc::ByteBuffer copy(*raw);  // Deserialize consumes its buffer
  if (!grpc::SerializationTraits<v1::StreamTargetPoseRequest>::Deserialize(&copy, &request).ok()) {
    return new Rejected(grpc::Status(grpc::StatusCode::UNIMPLEMENTED, ""));
  }
  const v1::StreamTargetPoseRequest* req = &request;
  if (auto denied = Authorize(ctx, Role::kViewer, "StreamTargetPose")) return new Rejected(*denied);
  auto period = MinPeriod(req->max_rate_hz());
  if (!period.ok()) return new Rejected(ToGrpc(period.status()));
  grpc::Status admitted = AdmitStream();
  if (!admitted.ok()) return new Rejected(admitted);
  std::shared_ptr<PoseStream> stream = PoseStream::Create(this, *period, req->include_sources());
  bool shutting_down = false;
  {
    absl::MutexLock lock(&mu_);
    pose_streams_.push_back(stream);
    if (stream->rate_limited()) limited_pose_streams_.push_back(stream);
    ++pose_streams_version_;
    shutting_down = shutting_down_;  // FinishAllStreams ran since AdmitStream
  }
  if (shutting_down) {
    stream->RequestFinish(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server is shutting down"));
  }
  WakeFanOut();
  return stream.get();
}

grpc::ServerWriteReactor<v1::StreamTracksResponse>* TrackerService::StreamTracks(
    grpc::CallbackServerContext* ctx, const v1::StreamTracksRequest* req) {
  if (auto denied = Authorize(ctx, Role::kViewer, "StreamTracks")) {
    return new RejectedWriter<v1::StreamTracksResponse>(*denied);
  }
  auto period = MinPeriod(req->max_rate_hz());
  if (!period.ok()) return new RejectedWriter<v1::StreamTracksResponse>(ToGrpc(period.status()));
  grpc::Status admitted = AdmitStream();
  if (!admitted.ok()) return new RejectedWriter<v1::StreamTracksResponse>(admitted);
  auto* stream = new TracksStream(this, *period, options_.heartbeat);
  {
    absl::MutexLock lock(&mu_);
    tracks_streams_.insert(stream);
  }
  // Registered first, so no change between the snapshot and now is missed.
  stream->SetSnapshot(engine_->Tracks(), engine_->Now());
  stream->MaybeWrite(absl::Now());
  return stream;
}

// ------------------------------------------------------------ Operators

grpc::ServerUnaryReactor* TrackerService::CreateOperator(grpc::CallbackServerContext* ctx,
                                                         const v1::CreateOperatorRequest* req,
                                                         v1::Operator* resp) {
  if (auto denied = Authorize(ctx, Role::kAdmin, "CreateOperator")) return Reply(ctx, *denied);
  absl::Status s = identity::ValidateOperatorId(req->operator_id(), "operator_id");
  if (!s.ok()) return Reply(ctx, ToGrpc(s));
  const std::string& display = req->operator_().display_name();
  const size_t characters = Utf8Length(display);
  if (characters == 0 || characters > 128) {
    return Reply(ctx, Invalid(absl::StrCat("operator.display_name: must be 1-128 characters, got ",
                                           characters)));
  }
  identity::OperatorRecord record{req->operator_id(), display, absl::Now(), {}, {}, {}};
  s = operators_->Create(record);
  if (!s.ok()) return Reply(ctx, ToGrpc(s));
  RefreshGallery();
  ToProto(record, resp);
  return Reply(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* TrackerService::GetOperator(grpc::CallbackServerContext* ctx,
                                                      const v1::GetOperatorRequest* req,
                                                      v1::Operator* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "GetOperator")) return Reply(ctx, *denied);
  auto id = identity::ParseOperatorName(req->name(), "name");
  if (!id.ok()) return Reply(ctx, ToGrpc(id.status()));
  auto record = operators_->Get(*id);
  if (!record.ok()) return Reply(ctx, ToGrpc(record.status()));
  ToProto(*record, resp);
  return Reply(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* TrackerService::ListOperators(grpc::CallbackServerContext* ctx,
                                                        const v1::ListOperatorsRequest* req,
                                                        v1::ListOperatorsResponse* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "ListOperators")) return Reply(ctx, *denied);
  if (req->page_size() < 0 || req->page_size() > kMaxPageSize) {
    return Reply(ctx, Invalid(absl::StrCat("page_size: must be 0-", kMaxPageSize, ", got ",
                                           req->page_size())));
  }
  // The page token is the last id of the previous page.
  std::string after;
  if (!req->page_token().empty()) {
    absl::Status s = identity::ValidateOperatorId(req->page_token(), "page_token");
    if (!s.ok()) return Reply(ctx, Invalid("page_token: not a token from a previous response"));
    after = req->page_token();
  }
  const int limit = req->page_size() == 0 ? kDefaultPageSize : req->page_size();
  auto records = operators_->List(after, limit + 1);
  const bool more = static_cast<int>(records.size()) > limit;
  if (more) records.resize(limit);
  for (const auto& r : records) ToProto(r, resp->add_operators());
  if (more) resp->set_next_page_token(records.back().id);
  return Reply(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* TrackerService::DeleteOperator(grpc::CallbackServerContext* ctx,
                                                         const v1::DeleteOperatorRequest* req,
                                                         google::protobuf::Empty*) {
  if (auto denied = Authorize(ctx, Role::kAdmin, "DeleteOperator")) return Reply(ctx, *denied);
  auto id = identity::ParseOperatorName(req->name(), "name");
  if (!id.ok()) return Reply(ctx, ToGrpc(id.status()));
  absl::Status s = operators_->Delete(*id);
  if (!s.ok()) return Reply(ctx, ToGrpc(s));
  RefreshGallery();  // the tracks forget the operator too
  // Never keep following someone whose record is gone.
  if (engine_->target() == req->name()) engine_->SetTarget("");
  return Reply(ctx, grpc::Status::OK);
}

// ------------------------------------------------------------ Tracks and target

grpc::ServerUnaryReactor* TrackerService::ListTracks(grpc::CallbackServerContext* ctx,
                                                     const v1::ListTracksRequest*,
                                                     v1::ListTracksResponse* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "ListTracks")) return Reply(ctx, *denied);
  for (const TrackEstimate& t : engine_->Tracks()) protoconv::ToProto(t, resp->add_tracks());
  *resp->mutable_measurement_time() = protoconv::ToProto(engine_->Now());
  return Reply(ctx, grpc::Status::OK);
}

v1::Target TrackerService::CurrentTarget() const {
  v1::Target t;
  t.set_operator_(engine_->target());
  if (t.operator_().empty()) {
    t.set_state(v1::TARGET_STATE_NO_TARGET);
  } else if (auto last = engine_->last_target(); last && last->operator_name == t.operator_()) {
    t.set_state(protoconv::ToProto(last->state));
  } else {
    t.set_state(v1::TARGET_STATE_LOST);
  }
  return t;
}

grpc::ServerUnaryReactor* TrackerService::SetTarget(grpc::CallbackServerContext* ctx,
                                                    const v1::SetTargetRequest* req,
                                                    v1::Target* resp) {
  if (auto denied = Authorize(ctx, Role::kController, "SetTarget")) return Reply(ctx, *denied);
  auto id = identity::ParseOperatorName(req->operator_(), "operator");
  if (!id.ok()) return Reply(ctx, ToGrpc(id.status()));
  auto record = operators_->Get(*id);
  if (!record.ok()) return Reply(ctx, ToGrpc(record.status()));
  engine_->SetTarget(req->operator_(), record->face_templates, record->body_templates);
  *resp = CurrentTarget();
  return Reply(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* TrackerService::GetTarget(grpc::CallbackServerContext* ctx,
                                                    const v1::GetTargetRequest*, v1::Target* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "GetTarget")) return Reply(ctx, *denied);
  *resp = CurrentTarget();
  return Reply(ctx, grpc::Status::OK);
}

grpc::ServerUnaryReactor* TrackerService::ClearTarget(grpc::CallbackServerContext* ctx,
                                                      const v1::ClearTargetRequest*,
                                                      v1::Target* resp) {
  if (auto denied = Authorize(ctx, Role::kController, "ClearTarget")) return Reply(ctx, *denied);
  engine_->SetTarget("");
  *resp = CurrentTarget();
  return Reply(ctx, grpc::Status::OK);
}

// ------------------------------------------------------------ Odometry

namespace {

class OdometryReader final : public grpc::ServerReadReactor<v1::OdometrySample> {
 public:
  OdometryReader(Engine* engine, v1::PublishOdometryResponse* resp)
      : engine_(engine), resp_(resp) {
    StartRead(&sample_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client half-closed: done
      resp_->set_accepted(accepted_);
      Finish(grpc::Status::OK);
      return;
    }
    absl::Status s = Validate();
    if (!s.ok()) {
      Finish(ToGrpc(s));
      return;
    }
    Odometry o;
    o.capture_time = protoconv::FromProto(sample_.time());
    o.p_OR = {sample_.position_m().x(), sample_.position_m().y()};
    o.yaw_rad = sample_.yaw_rad();
    o.v_R = {sample_.velocity_mps().x(), sample_.velocity_mps().y()};
    o.yaw_rate_radps = sample_.yaw_rate_radps();
    engine_->PushOdometry(o);
    ++accepted_;
    StartRead(&sample_);
  }

  void OnDone() override { delete this; }

 private:
  absl::Status Validate() const {
    const std::string where = absl::StrCat("sample ", accepted_, ": ");
    if (!sample_.has_time() || (sample_.time().seconds() == 0 && sample_.time().nanos() == 0)) {
      return absl::InvalidArgumentError(where + "time: required");
    }
    if (sample_.time().nanos() < 0 || sample_.time().nanos() > 999999999) {
      return absl::InvalidArgumentError(where + "time.nanos: must be 0-999999999");
    }
    const std::pair<const char*, double> fields[] = {
        {"position_m.x", sample_.position_m().x()}, {"position_m.y", sample_.position_m().y()},
        {"yaw_rad", sample_.yaw_rad()},           {"velocity_mps.x", sample_.velocity_mps().x()},
        {"velocity_mps.y", sample_.velocity_mps().y()},
        {"yaw_rate_radps", sample_.yaw_rate_radps()}};
    for (const auto& [name, value] : fields) {
      if (!std::isfinite(value)) {
        return absl::InvalidArgumentError(absl::StrCat(where, name, ": must be finite"));
      }
    }
    return absl::OkStatus();
  }

  Engine* engine_;
  v1::PublishOdometryResponse* resp_;
  v1::OdometrySample sample_;
  uint64_t accepted_ = 0;
};

v1::SensorStatus::State SensorState(const SensorStatusSnapshot& s, absl::Time now) {
  if (s.driver) {
    switch (s.driver->state) {
      case SourceSensorHealth::State::kDisconnected: return v1::SensorStatus::STATE_DISCONNECTED;
      case SourceSensorHealth::State::kDegraded: return v1::SensorStatus::STATE_DEGRADED;
      case SourceSensorHealth::State::kStreaming: break;  // and the measurements reach us?
    }
  }
  if (!s.counters.last_capture_time || now - *s.counters.last_capture_time > absl::Seconds(3)) {
    return v1::SensorStatus::STATE_DISCONNECTED;
  }
  if (now - *s.counters.last_capture_time > absl::Seconds(1)) return v1::SensorStatus::STATE_DEGRADED;
  return v1::SensorStatus::STATE_STREAMING;
}

}  // namespace

grpc::ServerReadReactor<v1::OdometrySample>* TrackerService::PublishOdometry(
    grpc::CallbackServerContext* ctx, v1::PublishOdometryResponse* resp) {
  if (auto denied = Authorize(ctx, Role::kController, "PublishOdometry")) {
    return new RejectedReader<v1::OdometrySample>(*denied);
  }
  return new OdometryReader(engine_, resp);
}

grpc::ServerUnaryReactor* TrackerService::GetSystemStatus(grpc::CallbackServerContext* ctx,
                                                          const v1::GetSystemStatusRequest*,
                                                          v1::SystemStatus* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "GetSystemStatus")) return Reply(ctx, *denied);
  const EngineStatus status = engine_->Status();
  const absl::Time now = engine_->Now();
  resp->set_version(options_.version);
  resp->set_source(status.source);
  *resp->mutable_start_time() = protoconv::ToProto(status.start_time);
  for (const SensorStatusSnapshot& s : status.sensors) {
    auto* p = resp->add_sensors();
    p->set_id(s.id);
    p->set_state(SensorState(s, now));
    p->set_rate_hz(p->state() == v1::SensorStatus::STATE_DISCONNECTED ? 0.0 : s.rate_hz);
    p->set_measurements(s.counters.measurements);
    p->set_errors(s.counters.errors + (s.driver ? s.driver->errors : 0));
    p->set_rejected(s.counters.rejected);
    if (s.counters.last_capture_time) {
      *p->mutable_last_measurement_time() = protoconv::ToProto(*s.counters.last_capture_time);
    }
    std::string detail = s.driver ? s.driver->detail : "";
    if (s.counters.obstructed > 0) {
      absl::StrAppend(&detail, detail.empty() ? "" : "; ", s.counters.obstructed,
                      " obstructed ranges");
    }
    p->set_detail(detail);
  }
  resp->set_fusion_rejections(status.fusion_rejections);
  resp->set_gated_uwb(status.gated_uwb);
  resp->set_gated_camera(status.gated_camera);
  resp->set_late_measurements(status.late_measurements);
  resp->set_clock_resets(status.clock_resets);
  resp->set_tracks(status.tracks);
  resp->set_poses_published(poses_published());
  {
    absl::MutexLock lock(&mu_);
    resp->set_subscribers(streams_);
  }
  return Reply(ctx, grpc::Status::OK);
}

}  // namespace tether::service
