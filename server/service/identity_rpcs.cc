// tether.v1.Tracker's enrollment and identity RPCs: live enrollment from the
// camera's detections (EnrollOperator), enrollment from photos
// (UploadEnrollmentImages) and IdentifyImage. docs/identity.md.

#include <algorithm>
#include <deque>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "server/identity/identity_scorer.h"
#include "server/models/similarity.h"
#include "server/perception/types.h"
#include "server/service/status_util.h"
#include "server/service/tracker_service.h"

namespace tether::service {
namespace {

// Uploads carry at most this many photos (each a template).
constexpr int kMaxUploadImages = 64;
// Live capture: a face this similar to the first capture is the same person.
constexpr double kSameFace = 0.5;

identity::Gallery GalleryOf(const std::vector<identity::OperatorRecord>& records) {
  identity::Gallery gallery;
  for (const auto& r : records) {
    gallery.push_back({identity::OperatorName(r.id), r.face_templates, r.body_templates});
  }
  return gallery;
}

std::vector<identity::OperatorRecord> AllOperators(identity::OperatorStoreInterface* store) {
  std::vector<identity::OperatorRecord> all;
  std::string after;
  while (true) {
    auto page = store->List(after, 500);
    if (page.empty()) break;
    after = page.back().id;
    for (auto& r : page) all.push_back(std::move(r));
  }
  return all;
}

// Which side of the person the camera sees, from the keypoints found:
// a face (nose or eyes) is the front; otherwise the back, unless one side's
// shoulder, elbow and hip are all missing (a side view).
enum class View { kFront = 0, kLeft, kBack, kRight };
constexpr const char* kViewNames[] = {"front", "left side", "back", "right side"};

View ViewOf(const PersonDetection& d) {
  bool face = false;
  int left = 0, right = 0;
  using namespace perception;  // the COCO-18 part numbers
  for (const Keypoint& k : d.keypoints) {
    face = face || k.part == kNose || k.part == kREye || k.part == kLEye;
    if (k.part == kRShoulder || k.part == kRElbow || k.part == kRHip) ++right;
    if (k.part == kLShoulder || k.part == kLElbow || k.part == kLHip) ++left;
  }
  if (left == 0 && right > 0) return View::kRight;  // the subject's right side faces us
  if (right == 0 && left > 0) return View::kLeft;
  return face ? View::kFront : View::kBack;
}

double Height(const PersonDetection& d) { return d.box_px[3]; }
Eigen::Vector2d Centre(const PersonDetection& d) {
  return {d.box_px[0] + 0.5 * d.box_px[2], d.box_px[1] + 0.5 * d.box_px[3]};
}

}  // namespace

void TrackerService::RefreshGallery() { engine_->SetGallery(GalleryOf(AllOperators(operators_))); }

// ------------------------------------------------------------ EnrollOperator

// One live enrollment: a state machine fed with every camera frame's
// detections (engine thread), writing progress to the client (one write in
// flight, the newest progress pending).
class EnrollmentSession final : public grpc::ServerWriteReactor<v1::EnrollmentProgress> {
 public:
  EnrollmentSession(TrackerService* service, std::string operator_id, absl::Duration timeout)
      : service_(service), id_(std::move(operator_id)), deadline_(absl::Now() + timeout) {
    v1::EnrollmentProgress p;
    p.set_stage(v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE);
    p.set_message("Look at the camera, alone in view");
    Send(p);
  }

  void OnDetections(const PersonDetections& d) {
    absl::MutexLock lock(&mu_);
    if (finished_) return;
    if (absl::Now() > deadline_) {
      FinishLocked(grpc::Status(
          grpc::StatusCode::DEADLINE_EXCEEDED,
          absl::StrCat("enrollment timed out ", Missing())));
      return;
    }
    switch (stage_) {
      case v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE:
      case v1::EnrollmentProgress::STAGE_CAPTURING_FACE:
        CaptureFace(d);
        break;
      case v1::EnrollmentProgress::STAGE_TURN_SLOWLY:
        CaptureBody(d);
        break;
      default:
        break;
    }
  }

  void OnTick() {
    absl::MutexLock lock(&mu_);
    if (!finished_ && absl::Now() > deadline_) {
      FinishLocked(grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED,
                                absl::StrCat("enrollment timed out ", Missing())));
    }
  }

  void OnWriteDone(bool ok) override {
    absl::MutexLock lock(&mu_);
    writing_ = false;
    if (!ok) {
      finished_ = true;
      return;
    }
    if (!pending_.empty()) {
      StartWriteLocked();
    } else if (final_status_) {
      Finish(*final_status_);
    }
  }

  void OnCancel() override {
    absl::MutexLock lock(&mu_);
    if (!finished_) FinishLocked(grpc::Status(grpc::StatusCode::CANCELLED, "enrollment cancelled"));
  }

  void OnDone() override {
    service_->RemoveEnrollment(this);
    delete this;
  }

  // The service is shutting down.
  void Abort() {
    absl::MutexLock lock(&mu_);
    if (!finished_) FinishLocked(grpc::Status(grpc::StatusCode::UNAVAILABLE, "server shutting down"));
  }

 private:
  void CaptureFace(const PersonDetections& d) {
    std::vector<const PersonDetection*> faces;
    for (const auto& p : d.people) {
      if (!p.face_embedding.empty()) faces.push_back(&p);
    }
    const auto& opt = service_->options_;
    if (faces.size() != 1) {
      Say(v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE, 0.0,
          faces.empty() ? "Look at the camera"
                        : absl::StrCat(faces.size(), " faces in view: only the operator should "
                                                     "face the camera"));
      return;
    }
    const PersonDetection& p = *faces[0];
    if (Height(p) < opt.min_person_height_px) {
      Say(v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE, 0.0,
          absl::StrFormat("Come closer (%.0f px tall in the image, %.0f needed)", Height(p),
                          opt.min_person_height_px));
      return;
    }
    // The photo checks (image_analysis.cc), where perception measured them.
    if (p.face_height_px > 0.0 && p.face_height_px < opt.min_face_px) {
      Say(v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE, 0.0,
          absl::StrFormat("Come closer (the face is %.0f px high, %d needed)", p.face_height_px,
                          opt.min_face_px));
      return;
    }
    if (p.face_sharpness >= 0.0 && p.face_sharpness < opt.min_face_sharpness) {
      Say(v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE, 0.0,
          absl::StrFormat("Hold still: the face is blurred (sharpness %.1f, %.1f needed)",
                          p.face_sharpness, opt.min_face_sharpness));
      return;
    }
    if (!face_.empty() && models::CosineSimilarity(p.face_embedding, face_[0]) < kSameFace) {
      face_.clear();  // someone else: start again
    }
    if (!face_.empty() && d.capture_time - last_capture_ < opt.capture_spacing) return;
    face_.push_back(p.face_embedding);
    last_capture_ = d.capture_time;
    last_centre_ = Centre(p);
    if (static_cast<int>(face_.size()) < opt.face_templates) {
      Say(v1::EnrollmentProgress::STAGE_CAPTURING_FACE, Fraction(),
          absl::StrCat("Hold still: face ", face_.size(), " of ", opt.face_templates));
      return;
    }
    Say(v1::EnrollmentProgress::STAGE_TURN_SLOWLY, Fraction(), "Please turn slowly on the spot");
  }

  void CaptureBody(const PersonDetections& d) {
    // Follow the enrolling person: the detection nearest their last box.
    const PersonDetection* best = nullptr;
    double best_d = std::numeric_limits<double>::infinity();
    for (const auto& p : d.people) {
      const double dist = (Centre(p) - last_centre_).norm();
      if (dist < best_d) {
        best_d = dist;
        best = &p;
      }
    }
    if (best == nullptr || best->body_embedding.empty()) return;
    const auto& opt = service_->options_;
    // Another person close by could be mistaken for them.
    if (best_d > 0.5 * Height(*best)) return;
    last_centre_ = Centre(*best);
    if (d.capture_time - last_capture_ < opt.capture_spacing) return;
    const View view = ViewOf(*best);
    body_.push_back(best->body_embedding);
    views_[static_cast<int>(view)] = true;
    last_capture_ = d.capture_time;
    const int seen = static_cast<int>(std::count(views_, views_ + 4, true));
    if (static_cast<int>(body_.size()) >= opt.body_templates && seen >= 3) {
      Commit();
      return;
    }
    Say(v1::EnrollmentProgress::STAGE_TURN_SLOWLY, Fraction(),
        absl::StrCat("Please turn slowly on the spot (", kViewNames[static_cast<int>(view)],
                     " captured; ", Missing(), ")"));
  }

  void Commit() {
    absl::Status s = service_->operators_->AddTemplates(id_, face_, body_, {});
    if (!s.ok()) {
      FinishLocked(ToGrpc(s));
      return;
    }
    service_->RefreshGallery();
    auto record = service_->operators_->Get(id_);
    v1::EnrollmentProgress p;
    p.set_stage(v1::EnrollmentProgress::STAGE_DONE);
    p.set_fraction_done(1.0);
    p.set_message(absl::StrCat("Enrolled: ", face_.size(), " face and ", body_.size(),
                               " body templates"));
    if (record.ok()) ToProto(*record, p.mutable_operator_());
    stage_ = v1::EnrollmentProgress::STAGE_DONE;
    Send(p);
    FinishLocked(grpc::Status::OK);
  }

  double Fraction() const {
    const auto& opt = service_->options_;
    const double total = opt.face_templates + opt.body_templates;
    return std::min(1.0, (static_cast<double>(face_.size()) +
                          std::min<double>(body_.size(), opt.body_templates)) / total);
  }

  std::string Missing() const {
    std::vector<std::string> missing;
    for (int v = 0; v < 4; ++v) {
      if (!views_[v]) missing.push_back(kViewNames[v]);
    }
    return absl::StrCat("(", face_.size(), " face and ", body_.size(),
                        " body templates; views not yet seen: ",
                        missing.empty() ? "none" : absl::StrJoin(missing, ", "), ")");
  }

  void Say(v1::EnrollmentProgress::Stage stage, double fraction, const std::string& message) {
    if (stage == stage_ && message == last_message_) return;
    stage_ = stage;
    last_message_ = message;
    v1::EnrollmentProgress p;
    p.set_stage(stage);
    p.set_fraction_done(fraction);
    p.set_message(message);
    Send(p);
  }

  void Send(const v1::EnrollmentProgress& p) ABSL_NO_THREAD_SAFETY_ANALYSIS {
    // Progress is advisory: keep the newest few, the final one always.
    pending_.push_back(p);
    while (pending_.size() > 4) pending_.pop_front();
    if (!writing_) StartWriteLocked();
  }

  void StartWriteLocked() ABSL_NO_THREAD_SAFETY_ANALYSIS {
    current_ = pending_.front();
    pending_.pop_front();
    writing_ = true;
    StartWrite(&current_);
  }

  void FinishLocked(const grpc::Status& s) ABSL_NO_THREAD_SAFETY_ANALYSIS {
    finished_ = true;
    if (writing_ || !pending_.empty()) {
      final_status_ = s;  // after the last progress message
      if (!writing_) StartWriteLocked();
      return;
    }
    Finish(s);
  }

  TrackerService* service_;
  const std::string id_;
  const absl::Time deadline_;
  absl::Mutex mu_;
  bool finished_ = false;
  bool writing_ = false;
  std::optional<grpc::Status> final_status_;
  std::deque<v1::EnrollmentProgress> pending_;
  v1::EnrollmentProgress current_;
  v1::EnrollmentProgress::Stage stage_ = v1::EnrollmentProgress::STAGE_LOOKING_FOR_FACE;
  std::string last_message_;
  std::vector<std::vector<float>> face_, body_;
  bool views_[4] = {false, false, false, false};
  absl::Time last_capture_ = absl::InfinitePast();
  Eigen::Vector2d last_centre_ = Eigen::Vector2d::Zero();
};

void TrackerService::RemoveEnrollment(EnrollmentSession* s) {
  absl::MutexLock lock(&mu_);
  enrollments_.erase(s);
  --streams_;
}

void TrackerService::TickEnrollmentsLocked() {
  for (EnrollmentSession* s : enrollments_) s->OnTick();
}

void TrackerService::AbortEnrollmentsLocked() {
  for (EnrollmentSession* s : enrollments_) s->Abort();
}

void TrackerService::OnDetections(const PersonDetections& detections) {
  absl::MutexLock lock(&mu_);
  for (EnrollmentSession* s : enrollments_) s->OnDetections(detections);
}

grpc::ServerWriteReactor<v1::EnrollmentProgress>* TrackerService::EnrollOperator(
    grpc::CallbackServerContext* ctx, const v1::EnrollOperatorRequest* req) {
  if (auto denied = Authorize(ctx, Role::kAdmin, "EnrollOperator")) {
    return new RejectedWriter<v1::EnrollmentProgress>(*denied);
  }
  using Rejected = RejectedWriter<v1::EnrollmentProgress>;
  auto id = identity::ParseOperatorName(req->name(), "name");
  if (!id.ok()) return new Rejected(ToGrpc(id.status()));
  if (!std::isfinite(req->timeout_s()) || req->timeout_s() < 0 || req->timeout_s() > 600) {
    return new Rejected(
        Invalid(absl::StrCat("timeout_s: must be 0-600 (0 = 60 s), got ", req->timeout_s())));
  }
  if (auto record = operators_->Get(*id); !record.ok()) return new Rejected(ToGrpc(record.status()));
  grpc::Status admit = AdmitStream();
  if (!admit.ok()) return new Rejected(admit);
  const absl::Duration timeout =
      req->timeout_s() > 0 ? absl::Seconds(req->timeout_s()) : options_.enroll_timeout;
  auto* session = new EnrollmentSession(this, *id, timeout);
  absl::MutexLock lock(&mu_);
  enrollments_.insert(session);
  return session;
}

// ------------------------------------------------------------ UploadEnrollmentImages

namespace {

class UploadReader final : public grpc::ServerReadReactor<v1::UploadEnrollmentImagesRequest> {
 public:
  UploadReader(TrackerService* service, identity::OperatorStoreInterface* store,
               ImageAnalyser* images, bool store_images, v1::Operator* resp)
      : service_(service), store_(store), images_(images), store_images_(store_images),
        resp_(resp) {
    StartRead(&message_);
  }

  void OnReadDone(bool ok) override {
    if (!ok) {  // the client half-closed: commit everything at once
      Finish(Commit());
      return;
    }
    grpc::Status s = Take();
    if (!s.ok()) {
      Finish(s);  // nothing was stored
      return;
    }
    ++index_;
    StartRead(&message_);
  }

  void OnDone() override { delete this; }

 private:
  grpc::Status Take() {
    if (index_ == 0) {
      if (message_.content_case() != v1::UploadEnrollmentImagesRequest::kName) {
        return Invalid("message 0: name: required first (\"operators/{operator_id}\")");
      }
      auto id = identity::ParseOperatorName(message_.name(), "message 0: name");
      if (!id.ok()) return ToGrpc(id.status());
      if (auto r = store_->Get(*id); !r.ok()) return ToGrpc(r.status());
      id_ = *id;
      return grpc::Status::OK;
    }
    const std::string field = absl::StrCat("message ", index_, ": image");
    if (message_.content_case() != v1::UploadEnrollmentImagesRequest::kImage) {
      return Invalid(absl::StrCat("message ", index_, ": expected an image after the name"));
    }
    if (index_ > kMaxUploadImages) {
      return Invalid(absl::StrCat(field, ": at most ", kMaxUploadImages, " images per upload"));
    }
    auto t = images_->EnrollmentFromImage(message_.image(), field);
    if (!t.ok()) return ToGrpc(t.status());
    face_.push_back(t->face);
    if (!t->body.empty()) body_.push_back(t->body);
    if (store_images_) images_kept_.push_back(message_.image());
    return grpc::Status::OK;
  }

  grpc::Status Commit() {
    if (id_.empty()) return Invalid("message 0: name: required");
    if (face_.empty()) return Invalid("no images: send at least one photo after the name");
    absl::Status s = store_->AddTemplates(id_, face_, body_, images_kept_);
    if (!s.ok()) return ToGrpc(s);
    service_->RefreshGallery();
    auto r = store_->Get(id_);
    if (!r.ok()) return ToGrpc(r.status());
    ToProto(*r, resp_);
    return grpc::Status::OK;
  }

  TrackerService* service_;
  identity::OperatorStoreInterface* store_;
  ImageAnalyser* images_;
  const bool store_images_;
  v1::Operator* resp_;
  v1::UploadEnrollmentImagesRequest message_;
  std::vector<std::string> images_kept_;
  int index_ = 0;
  std::string id_;
  std::vector<std::vector<float>> face_, body_;
};

}  // namespace

grpc::ServerReadReactor<v1::UploadEnrollmentImagesRequest>* TrackerService::UploadEnrollmentImages(
    grpc::CallbackServerContext* ctx, v1::Operator* resp) {
  if (auto denied = Authorize(ctx, Role::kAdmin, "UploadEnrollmentImages")) {
    return new RejectedReader<v1::UploadEnrollmentImagesRequest>(*denied);
  }
  using Rejected = RejectedReader<v1::UploadEnrollmentImagesRequest>;
  if (auto busy = AdmitHeavy("UploadEnrollmentImages")) return new Rejected(*busy);
  if (images_ == nullptr) {
    return new Rejected(grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                                     "perception is not configured on this server"));
  }
  return new UploadReader(this, operators_, images_, options_.identity.store_images, resp);
}

// ------------------------------------------------------------ IdentifyImage

std::optional<grpc::Status> TrackerService::AdmitHeavy(const char* method) {
  if (heavy_rpcs_.TryAcquire(absl::Now())) return std::nullopt;
  return grpc::Status(grpc::StatusCode::RESOURCE_EXHAUSTED,
                      absl::StrCat(method, ": rate limit of ", heavy_rpcs_.rate_hz(),
                                   " image calls a second reached (service.heavy_rpc_rate_hz); "
                                   "retry later"));
}

grpc::ServerUnaryReactor* TrackerService::IdentifyImage(grpc::CallbackServerContext* ctx,
                                                        const v1::IdentifyImageRequest* req,
                                                        v1::IdentifyImageResponse* resp) {
  if (auto denied = Authorize(ctx, Role::kViewer, "IdentifyImage")) return Reply(ctx, *denied);
  if (auto busy = AdmitHeavy("IdentifyImage")) return Reply(ctx, *busy);
  if (images_ == nullptr) {
    return Reply(ctx, grpc::Status(grpc::StatusCode::FAILED_PRECONDITION,
                                   "perception is not configured on this server"));
  }
  auto findings = images_->Analyse(req->image(), "image");
  if (!findings.ok()) return Reply(ctx, ToGrpc(findings.status()));
  const identity::Gallery gallery = GalleryOf(AllOperators(operators_));
  auto add = [&](const cv::Rect2f& box, const identity::Cues& cues, bool is_face) {
    v1::IdentifiedPerson* p = resp->add_people();
    p->set_left_px(box.x);
    p->set_top_px(box.y);
    p->set_width_px(box.width);
    p->set_height_px(box.height);
    p->set_is_face(is_face);
    const identity::Match m = identity::MatchOnce(options_.identity, gallery, cues);
    p->set_operator_(m.operator_name);
    p->set_score(m.score);
  };
  // Each face with its own evidence (and its person's body, when known);
  // each person without a face by body alone.
  for (const FoundFace& f : findings->faces) {
    identity::Cues cues;
    cues.face_embedding = f.embedding;
    if (f.person >= 0) cues.body_embedding = findings->people[f.person].body_embedding;
    add(f.box, cues, true);
  }
  for (const FoundPerson& p : findings->people) {
    identity::Cues cues;
    cues.body_embedding = p.body_embedding;
    if (p.face >= 0) cues.face_embedding = findings->faces[p.face].embedding;
    add(p.box, cues, false);
  }
  return Reply(ctx, grpc::Status::OK);
}

}  // namespace tether::service
