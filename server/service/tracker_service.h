#pragma once
// tether.v1.Tracker on gRPC's callback API: no thread per stream.
//
// Publication: every StreamTargetPose subscriber has one slot holding the
// newest pose and at most one write in flight. The engine thread converts each
// estimate to a message once and offers it to every slot; a slot whose write
// is still in flight just replaces its pending message, so a slow or stalled
// subscriber sees sequence gaps, never a growing queue, and never delays the
// engine or other subscribers. StreamTracks works the same way, conflating
// per track.
//
// Thread-safe: RPC handlers run on gRPC threads, observer calls on the engine
// thread.

#include <optional>
#include <memory>
#include <set>
#include <string>

#include "absl/synchronization/mutex.h"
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
};

class PoseStream;
class TracksStream;
class EnrollmentSession;

class TrackerService final : public v1::Tracker::CallbackService, public EngineObserver {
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
  grpc::ServerWriteReactor<v1::TargetPose>* StreamTargetPose(
      grpc::CallbackServerContext* ctx, const v1::StreamTargetPoseRequest* req) override;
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

  Engine* engine_;
  identity::OperatorStoreInterface* operators_;
  const ServiceOptions options_;
  ImageAnalyser* images_;
  RateLimiter heavy_rpcs_;

  mutable absl::Mutex mu_;
  bool shutting_down_ ABSL_GUARDED_BY(mu_) = false;
  int streams_ ABSL_GUARDED_BY(mu_) = 0;  // admitted, not yet done
  std::set<PoseStream*> pose_streams_ ABSL_GUARDED_BY(mu_);
  std::set<TracksStream*> tracks_streams_ ABSL_GUARDED_BY(mu_);
  std::set<EnrollmentSession*> enrollments_ ABSL_GUARDED_BY(mu_);
  uint64_t poses_published_ ABSL_GUARDED_BY(mu_) = 0;
};

}  // namespace tether::service
