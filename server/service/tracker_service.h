#pragma once
// tether.v1.Tracker on gRPC's callback API: no thread per stream.
//
// Pose publication (decisions/0008): the engine thread converts each estimate
// to a TargetPose once and serialises it once (with and without `sources`)
// into grpc::ByteBuffers that every StreamTargetPose subscriber shares (a raw
// callback method: the bytes on the wire are exactly the typed message's).
// It puts the pose into a ring of the kPoseStreamQueue newest poses (a short
// lock) and wakes the fan-out thread, which starts a write on every idle
// stream from a snapshot of the stream list. A stream with a write in flight
// takes its next pose from the ring in its own OnWriteDone (gRPC's threads).
// So each subscriber reads the shared ring through its own cursor: one that
// falls up to kPoseStreamQueue poses behind loses none; one further behind
// skips to the newest pose (a sequence gap), so a stalled subscriber holds at
// most one pose (its write in flight) and never delays the engine or other
// subscribers. Rate-limited streams (max_rate_hz) always take the newest
// pose; the fan-out thread ticks only those.
// StreamTracks conflates per track on the engine thread.
//
// Thread-safe: RPC handlers run on gRPC threads, observer calls on the engine
// thread.

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/synchronization/mutex.h"
#include "grpcpp/support/byte_buffer.h"
#include "server/engine/engine.h"
#include "server/service/auth.h"
#include "server/service/rate_limiter.h"
#include "server/identity/operator_store.h"
#include "server/service/image_analysis.h"
#include "tether/v1/tracker.grpc.pb.h"

namespace tether::service {

struct ServiceOptions {
  int max_streams = 256;
  config::IdentityConfig identity;
  // Live enrollment (EnrollOperator).
  int face_templates = 5;        // face captures
  int body_templates = 12;       // body captures over the turn
  absl::Duration capture_spacing = absl::Milliseconds(200);
  absl::Duration enroll_timeout = absl::Seconds(60);
  double min_person_height_px = 120;  // a person this tall in the image is close enough
  int min_face_px = 40;               // face box height, as for photos
  double min_face_sharpness = 20.0;   // variance of the Laplacian at 112x112, as for photos
  std::string version = TETHER_VERSION;
  // Bearer tokens and their roles (auth.h); default: every call allowed.
  TokenAuthorizer auth;
  // IdentifyImage and UploadEnrollmentImages together (perception per image):
  // calls a second and burst, server-wide; 0 = unlimited.
  double heavy_rpc_rate_hz = 10.0;
  double heavy_rpc_burst = 30.0;
  absl::Duration heartbeat = absl::Seconds(1);
  // Threads that start the pose streams' writes, claiming the streams of
  // each pose one by one (a write costs the fan-out ~12 us, so 100 streams
  // take ~1.3 ms on one thread). On 2 cores two of them lowered the p99 by
  // 15-40 % from 100 to 1000 subscribers against one, and three another
  // 1-22 % against two; four were worse at 1000 (docs/performance.md).
  int fanout_threads = 3;
};

// How many poses a StreamTargetPose subscriber may fall behind before it sees
// a sequence gap (160 ms at 100 Hz, 320 ms at the simulator's default 50 Hz):
// its bounded queue. The poses are shared by all subscribers (one ring), so
// the bound costs no memory per stream; what it costs is staleness: a reader
// that cannot keep up gets poses up to this many behind before it skips to the
// newest (use max_rate_hz instead). 4 was too few on a loaded 2-core machine
// (docs/performance.md, load section).
inline constexpr uint64_t kPoseStreamQueue = 16;

// One published pose, serialised once for every subscriber. Immutable.
struct EncodedPose {
  uint64_t index = 0;     // publication counter (1, 2, ...), not the pose's sequence
  grpc::ByteBuffer full;  // the TargetPose with its sources (include_sources)
  grpc::ByteBuffer lean;  // the same without sources
};

class PoseStream;
class TracksStream;
class EnrollmentSession;

// StreamTargetPose is a raw method (it writes the shared bytes); every other
// method is typed.
class TrackerService final
    : public v1::Tracker::WithRawCallbackMethod_StreamTargetPose<v1::Tracker::CallbackService>,
      public EngineObserver {
 public:
  // `images` runs perception on uploaded photos; null = the image RPCs are
  // FAILED_PRECONDITION (no perception configured).
  TrackerService(Engine* engine, identity::OperatorStoreInterface* operators,
                 ServiceOptions options, ImageAnalyser* images = nullptr);
  ~TrackerService() override;

  // Ends every open stream with UNAVAILABLE and refuses new ones (shutdown).
  void FinishAllStreams();
  int stream_count() const;

  // EngineObserver (engine thread).
  void OnTarget(const TargetEstimate& estimate) override;
  void OnTrackChanges(const std::vector<TrackEstimate>& changes) override;
  void OnTick(absl::Time now) override;
  void OnDetections(const PersonDetections& detections) override;

  // The caller's token against the role `method` needs: the error to reply
  // with, or nothing when the call may go on.
  // RESOURCE_EXHAUSTED when the heavy RPCs' rate limit is used up.
  std::optional<grpc::Status> AdmitHeavy(const char* method);
  std::optional<grpc::Status> Authorize(grpc::CallbackServerContext* ctx, Role needed,
                                        const char* method) const {
    grpc::Status s = options_.auth.Check(*ctx, needed, method);
    if (s.ok()) return std::nullopt;
    return s;
  }

  // Sends every enrolled operator's templates to the engine (the tracks'
  // identities). Called at start and after every change to the store.
  void RefreshGallery();

  // tether.v1.Tracker
  grpc::ServerUnaryReactor* CreateOperator(grpc::CallbackServerContext* ctx,
                                           const v1::CreateOperatorRequest* req,
                                           v1::Operator* resp) override;
  grpc::ServerUnaryReactor* GetOperator(grpc::CallbackServerContext* ctx,
                                        const v1::GetOperatorRequest* req,
                                        v1::Operator* resp) override;
  grpc::ServerUnaryReactor* ListOperators(grpc::CallbackServerContext* ctx,
                                          const v1::ListOperatorsRequest* req,
                                          v1::ListOperatorsResponse* resp) override;
  grpc::ServerUnaryReactor* DeleteOperator(grpc::CallbackServerContext* ctx,
                                           const v1::DeleteOperatorRequest* req,
                                           google::protobuf::Empty* resp) override;
  grpc::ServerWriteReactor<v1::EnrollmentProgress>* EnrollOperator(
      grpc::CallbackServerContext* ctx, const v1::EnrollOperatorRequest* req) override;
  grpc::ServerReadReactor<v1::UploadEnrollmentImagesRequest>* UploadEnrollmentImages(
      grpc::CallbackServerContext* ctx, v1::Operator* resp) override;
  grpc::ServerUnaryReactor* IdentifyImage(grpc::CallbackServerContext* ctx,
                                          const v1::IdentifyImageRequest* req,
                                          v1::IdentifyImageResponse* resp) override;
  grpc::ServerUnaryReactor* ListTracks(grpc::CallbackServerContext* ctx,
                                       const v1::ListTracksRequest* req,
                                       v1::ListTracksResponse* resp) override;
  grpc::ServerWriteReactor<v1::StreamTracksResponse>* StreamTracks(
      grpc::CallbackServerContext* ctx, const v1::StreamTracksRequest* req) override;
  grpc::ServerUnaryReactor* SetTarget(grpc::CallbackServerContext* ctx,
                                      const v1::SetTargetRequest* req, v1::Target* resp) override;
  grpc::ServerUnaryReactor* GetTarget(grpc::CallbackServerContext* ctx,
                                      const v1::GetTargetRequest* req, v1::Target* resp) override;
  grpc::ServerUnaryReactor* ClearTarget(grpc::CallbackServerContext* ctx,
                                        const v1::ClearTargetRequest* req,
                                        v1::Target* resp) override;
  // The request is a serialised StreamTargetPoseRequest; the responses are
  // serialised TargetPoses.
  grpc::ServerWriteReactor<grpc::ByteBuffer>* StreamTargetPose(
      grpc::CallbackServerContext* ctx, const grpc::ByteBuffer* req) override;
  grpc::ServerReadReactor<v1::OdometrySample>* PublishOdometry(
      grpc::CallbackServerContext* ctx, v1::PublishOdometryResponse* resp) override;
  grpc::ServerUnaryReactor* GetSystemStatus(grpc::CallbackServerContext* ctx,
                                            const v1::GetSystemStatusRequest* req,
                                            v1::SystemStatus* resp) override;

 private:
  friend class PoseStream;
  friend class TracksStream;
  friend class EnrollmentSession;
  void RemoveEnrollment(EnrollmentSession* s);
  // Live enrollments' timeouts and shutdown (identity_rpcs.cc).
  void TickEnrollmentsLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);
  void AbortEnrollmentsLocked() ABSL_EXCLUSIVE_LOCKS_REQUIRED(mu_);

  // Reserves a stream slot, or RESOURCE_EXHAUSTED / UNAVAILABLE.
  grpc::Status AdmitStream();
  void RemovePoseStream(PoseStream* s);
  void RemoveTracksStream(TracksStream* s);
  v1::Target CurrentTarget() const;

  // The pose a stream that has sent publication `after` writes next, or null
  // when there is none yet: the newest (newest_only), else the one after
  // `after` but at most kPoseStreamQueue behind the newest.
  std::shared_ptr<const EncodedPose> NextPose(uint64_t after, bool newest_only) const;
  uint64_t poses_published() const;
  // The fan-out threads: wake idle pose streams on every new pose, tick the
  // rate-limited ones (thread `worker` of `workers` ticks streams worker,
  // worker + workers, ...).
  void FanOut(size_t worker, size_t workers);
  void WakeFanOut();
  using PoseStreamList = std::vector<std::shared_ptr<PoseStream>>;
  // One pose's walk over the streams, shared by the fan-out threads: each
  // claims the next stream from `next` until none is left, so a thread the
  // scheduler holds back leaves its streams to the others instead of
  // delaying them (a fixed split of the streams did, and lost poses when the
  // machine was saturated: docs/performance.md).
  struct PoseWalk {
    PoseWalk(uint64_t pose_index, std::shared_ptr<const PoseStreamList> stream_list)
        : pose(pose_index), streams(std::move(stream_list)) {}
    const uint64_t pose;
    const std::shared_ptr<const PoseStreamList> streams;
    std::atomic<size_t> next{0};
  };

  Engine* engine_;
  identity::OperatorStoreInterface* operators_;
  const ServiceOptions options_;
  ImageAnalyser* images_;
  RateLimiter heavy_rpcs_;

  mutable absl::Mutex mu_;
  bool shutting_down_ ABSL_GUARDED_BY(mu_) = false;
  int streams_ ABSL_GUARDED_BY(mu_) = 0;  // admitted, not yet done
  // Every open pose stream (and the rate-limited ones again); the fan-out
  // thread copies them when pose_streams_version_ has moved.
  PoseStreamList pose_streams_ ABSL_GUARDED_BY(mu_);
  PoseStreamList limited_pose_streams_ ABSL_GUARDED_BY(mu_);
  uint64_t pose_streams_version_ ABSL_GUARDED_BY(mu_) = 0;
  // pose_streams_ as of pose_streams_snapshot_version_, shared by the walks.
  std::shared_ptr<const PoseStreamList> pose_streams_snapshot_ ABSL_GUARDED_BY(mu_);
  uint64_t pose_streams_snapshot_version_ ABSL_GUARDED_BY(mu_) = 0;
  std::set<TracksStream*> tracks_streams_ ABSL_GUARDED_BY(mu_);
  std::set<EnrollmentSession*> enrollments_ ABSL_GUARDED_BY(mu_);

  // The kPoseStreamQueue newest poses; pose `i` is at ring_[i % kPoseStreamQueue].
  mutable absl::Mutex poses_mu_;  // taken under a stream's lock, never the other way
  std::array<std::shared_ptr<const EncodedPose>, kPoseStreamQueue> ring_ ABSL_GUARDED_BY(poses_mu_);
  uint64_t poses_published_ ABSL_GUARDED_BY(poses_mu_) = 0;

  absl::Mutex fanout_mu_;
  absl::CondVar fanout_cv_;
  uint64_t fanout_wakes_ ABSL_GUARDED_BY(fanout_mu_) = 0;  // new poses and stream list changes
  bool fanout_stop_ ABSL_GUARDED_BY(fanout_mu_) = false;
  std::shared_ptr<PoseWalk> walk_ ABSL_GUARDED_BY(fanout_mu_);  // the newest pose's
  std::vector<std::thread> fanout_threads_;  // last: started when everything above exists
};

}  // namespace tether::service
