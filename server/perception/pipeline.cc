#include "server/perception/pipeline.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <tuple>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "server/common/status_macros.h"
#include "server/perception/image_util.h"

namespace tether::perception {
namespace {

using Clock = std::chrono::steady_clock;

double MillisecondsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

absl::Status CheckDepth(const cv::Mat& depth, const cv::Mat& colour,
                        const models::CameraConfig& camera) {
  if (depth.empty()) return absl::OkStatus();
  if (depth.type() != CV_16UC1 && depth.type() != CV_32FC1) {
    return absl::InvalidArgumentError(
        absl::StrCat("depth image must be CV_16UC1 (mm) or CV_32FC1 (m), got type ", depth.type()));
  }
  if (depth.size() != colour.size()) {
    return absl::InvalidArgumentError(absl::StrCat("depth image is ", depth.cols, "x", depth.rows,
                                                   ", the colour image ", colour.cols, "x",
                                                   colour.rows, ": they must be aligned"));
  }
  if (colour.cols != camera.intrinsics.width || colour.rows != camera.intrinsics.height) {
    return absl::InvalidArgumentError(absl::StrCat(
        "image is ", colour.cols, "x", colour.rows, " but the camera intrinsics are for ",
        camera.intrinsics.width, "x", camera.intrinsics.height, " (camera.width/height)"));
  }
  return absl::OkStatus();
}

// Per-axis median (as models::PersonFromKeypoints does on the ground plane).
double Median(std::vector<double> v) {
  const size_t mid = v.size() / 2;
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid), v.end());
  if (v.size() % 2 == 1) return v[mid];
  const double upper = v[mid];
  const double lower = *std::max_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(mid));
  return 0.5 * (lower + upper);
}

// Keypoints further than this plus three sigma from the person's median are
// not the person (a hand "seen through" to the wall): the body extent of
// models::PersonFromKeypoints.
constexpr double kBodyExtentM = 0.5;

// Depth and 3-D for one person: models::PersonFromKeypoints' rule in 3-D
// (the per-axis median, then the mean of the keypoints that agree with it;
// covariance: the common error part whole, the independent part over n), and
// the ground-plane fix from models::PersonFromKeypoints itself.
void Locate(const models::CameraConfig& camera, const cv::Mat& depth, int window_px,
            int min_keypoints, PersonObservation* person) {
  const double rho_px = std::clamp(camera.keypoint_pixel_correlation, 0.0, 1.0);
  const double rho_z = std::clamp(camera.keypoint_depth_correlation, 0.0, 1.0);
  models::CameraConfig common = camera;
  common.sigma_disparity_px = camera.sigma_disparity_px * std::sqrt(rho_z);
  models::CameraConfig independent = camera;
  independent.sigma_disparity_px = camera.sigma_disparity_px * std::sqrt(1.0 - rho_z);

  struct Part {
    Eigen::Vector3d p;
    Eigen::Matrix3d common_cov, independent_cov;
  };
  std::vector<Part> parts;
  std::vector<models::PixelMeasurement> measurements;
  for (const PoseKeypoint& kp : person->pose.keypoints) {
    const float z = SampleDepth(depth, kp.pixel, window_px);
    person->depth_m.push_back(z);
    models::PixelMeasurement m;
    m.pixel = kp.pixel;
    m.depth_m = z;
    m.pixel_cov = kp.cov;
    measurements.push_back(m);
    models::PixelMeasurement part = m;
    part.pixel_cov = kp.cov * rho_px;
    const absl::StatusOr<models::CameraPoint> c = models::BackProject(common, part);
    part.pixel_cov = kp.cov * (1.0 - rho_px);
    const absl::StatusOr<models::CameraPoint> i = models::BackProject(independent, part);
    if (!c.ok() || !i.ok()) continue;  // no depth there, or out of range
    parts.push_back({c->p_C, c->cov_C, i->cov_C});
  }
  if (!parts.empty() && static_cast<int>(parts.size()) >= min_keypoints) {
    std::vector<double> xs, ys, zs;
    for (const Part& p : parts) {
      xs.push_back(p.p.x());
      ys.push_back(p.p.y());
      zs.push_back(p.p.z());
    }
    const Eigen::Vector3d median(Median(xs), Median(ys), Median(zs));
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    Eigen::Matrix3d common_sum = Eigen::Matrix3d::Zero(), independent_sum = common_sum;
    int used = 0;
    for (const Part& p : parts) {
      const double sigma = std::sqrt((p.common_cov + p.independent_cov).trace());
      if ((p.p - median).norm() > kBodyExtentM + 3.0 * sigma) continue;
      sum += p.p;
      common_sum += p.common_cov;
      independent_sum += p.independent_cov;
      ++used;
    }
    if (used >= min_keypoints) {
      const double n = used;
      person->position_C = sum / n;
      // As on the floor: the body's extent around the keypoints' mean.
      person->cov_C = common_sum / n + independent_sum / (n * n) +
                      Eigen::Matrix3d::Identity() * camera.person_sigma_m * camera.person_sigma_m;
    }
  }
  // Seen from one side only: the partial-view term, as the estimators apply
  // it to the same keypoints (tether::PersonFromDetection).
  std::vector<int> labels;
  for (const PoseKeypoint& kp : person->pose.keypoints) labels.push_back(kp.part);
  absl::StatusOr<models::PersonFix> fix =
      models::PersonFromKeypoints(camera, measurements, min_keypoints, IsPartialView(labels));
  if (fix.ok()) person->fix_R = *fix;
}

}  // namespace

absl::StatusOr<std::unique_ptr<PerceptionPipeline>> PerceptionPipeline::Create(
    const config::PerceptionConfig& config, const models::CameraConfig& camera) {
  std::unique_ptr<PerceptionPipeline> p(new PerceptionPipeline());
  p->config_ = config;
  p->camera_ = camera;
  ASSIGN_OR_RETURN(p->face_detector_, CreateFaceDetector(config.face_detector, config.models_dir));
  ASSIGN_OR_RETURN(p->face_embedder_, CreateFaceEmbedder(config.face_embedder, config.models_dir));
  ASSIGN_OR_RETURN(p->pose_, CreatePoseEstimator(config.pose, config.models_dir));
  ASSIGN_OR_RETURN(p->body_embedder_, CreateBodyEmbedder(config.body_embedder, config.models_dir));
  return p;
}

std::string PerceptionPipeline::Describe() const {
  auto name = [](const auto& stage) { return stage ? stage->Name() : std::string("none"); };
  return absl::StrCat("face_detector=", name(face_detector_),
                      " face_embedder=", name(face_embedder_), " pose=", name(pose_),
                      " body_embedder=", name(body_embedder_));
}

absl::StatusOr<PerceptionResult> PerceptionPipeline::Process(const cv::Mat& colour,
                                                             const cv::Mat& depth) {
  const Clock::time_point start = Clock::now();
  RETURN_IF_ERROR(CheckBgrImage(colour, "colour image"));
  RETURN_IF_ERROR(CheckDepth(depth, colour, camera_));
  PerceptionResult result;

  Clock::time_point t = Clock::now();
  std::vector<Face> faces;
  if (face_detector_) {
    ASSIGN_OR_RETURN(faces, face_detector_->Detect(colour));
  }
  result.latency.face_detect_ms = MillisecondsSince(t);

  t = Clock::now();
  for (const Face& f : faces) {
    FaceObservation obs;
    obs.face = f;
    obs.sharpness = Sharpness(colour, f.box);
    if (face_embedder_) {
      ASSIGN_OR_RETURN(obs.embedding, face_embedder_->Embed(colour, f.landmarks));
    }
    result.faces.push_back(std::move(obs));
  }
  result.latency.face_embed_ms = MillisecondsSince(t);

  t = Clock::now();
  std::vector<PoseDetection> poses;
  if (pose_) {
    ASSIGN_OR_RETURN(poses, pose_->Estimate(colour));
  }
  result.latency.pose_ms = MillisecondsSince(t);

  const std::vector<int> owner = AssociateFaces(faces, poses);
  for (PoseDetection& pose : poses) {
    PersonObservation person;
    person.pose = std::move(pose);
    result.people.push_back(std::move(person));
  }
  for (size_t i = 0; i < owner.size(); ++i) {
    result.faces[i].person = owner[i];
    if (owner[i] >= 0) result.people[owner[i]].face = static_cast<int>(i);
  }

  t = Clock::now();
  if (body_embedder_) {
    for (PersonObservation& person : result.people) {
      absl::StatusOr<std::vector<float>> e = body_embedder_->Embed(colour, person.pose.box);
      // A box with no pixels in the image has nothing to describe.
      if (e.ok())
        person.body_embedding = *std::move(e);
      else if (!absl::IsInvalidArgument(e.status()))
        return e.status();
    }
  }
  result.latency.body_embed_ms = MillisecondsSince(t);

  if (!depth.empty()) {
    for (PersonObservation& person : result.people) {
      Locate(camera_, depth, config_.depth_window_px, std::max(1, config_.pose.min_keypoints),
             &person);
    }
  }
  result.latency.total_ms = MillisecondsSince(start);
  return result;
}

cv::Rect2f HeadRegion(const PoseDetection& person) {
  const PoseKeypoint* shoulder_r = person.Find(kRShoulder);
  const PoseKeypoint* shoulder_l = person.Find(kLShoulder);
  const PoseKeypoint* nose = person.Find(kNose);
  const PoseKeypoint* neck = person.Find(kNeck);
  double s = 0.0;  // body scale
  if (shoulder_r && shoulder_l) s = (shoulder_r->pixel - shoulder_l->pixel).norm();
  if (s <= 0.0 && nose && neck) s = 2.0 * (nose->pixel - neck->pixel).norm();

  double x0 = std::numeric_limits<double>::max(), y0 = x0;
  double x1 = std::numeric_limits<double>::lowest(), y1 = x1;
  int head_parts = 0;
  for (int part : {kNose, kREye, kLEye, kREar, kLEar}) {
    if (const PoseKeypoint* kp = person.Find(part)) {
      x0 = std::min(x0, kp->pixel.x());
      x1 = std::max(x1, kp->pixel.x());
      y0 = std::min(y0, kp->pixel.y());
      y1 = std::max(y1, kp->pixel.y());
      ++head_parts;
    }
  }
  if (head_parts > 0) {
    if (s <= 0.0) s = 2.0 * std::max({x1 - x0, y1 - y0, 8.0});
    const double margin = 0.25 * s;
    return cv::Rect2f(static_cast<float>(x0 - margin), static_cast<float>(y0 - margin),
                      static_cast<float>(x1 - x0 + 2 * margin),
                      static_cast<float>(y1 - y0 + 2 * margin));
  }
  if (neck && s > 0.0) {
    // The head sits about one shoulder width above the neck.
    return cv::Rect2f(static_cast<float>(neck->pixel.x() - 0.5 * s),
                      static_cast<float>(neck->pixel.y() - s), static_cast<float>(s),
                      static_cast<float>(s));
  }
  const cv::Rect2f& b = person.box;
  return cv::Rect2f(b.x, b.y, b.width, 0.25f * b.height);
}

std::vector<int> AssociateFaces(const std::vector<Face>& faces,
                                const std::vector<PoseDetection>& people) {
  std::vector<std::tuple<double, int, int>> pairs;  // distance, face, person
  for (int p = 0; p < static_cast<int>(people.size()); ++p) {
    const cv::Rect2f head = HeadRegion(people[p]);
    const cv::Point2f head_centre(head.x + 0.5f * head.width, head.y + 0.5f * head.height);
    for (int f = 0; f < static_cast<int>(faces.size()); ++f) {
      const cv::Rect2f& box = faces[f].box;
      const cv::Point2f centre(box.x + 0.5f * box.width, box.y + 0.5f * box.height);
      if (!head.contains(centre)) continue;
      const cv::Point2f d = centre - head_centre;
      pairs.emplace_back(std::hypot(d.x, d.y), f, p);
    }
  }
  std::sort(pairs.begin(), pairs.end());
  std::vector<int> owner(faces.size(), -1);
  std::vector<bool> taken(people.size(), false);
  for (const auto& [distance, f, p] : pairs) {
    if (owner[f] >= 0 || taken[p]) continue;
    owner[f] = p;
    taken[p] = true;
  }
  return owner;
}

float SampleDepth(const cv::Mat& depth, const Eigen::Vector2d& pixel, int window_px) {
  if (depth.empty() || !pixel.allFinite()) return 0.0f;
  const int half = std::max(0, window_px / 2);
  const int cx = static_cast<int>(std::lround(pixel.x()));
  const int cy = static_cast<int>(std::lround(pixel.y()));
  std::vector<float> values;
  for (int y = std::max(0, cy - half); y <= std::min(depth.rows - 1, cy + half); ++y) {
    for (int x = std::max(0, cx - half); x <= std::min(depth.cols - 1, cx + half); ++x) {
      float z = 0.0f;
      if (depth.type() == CV_16UC1) {
        z = 0.001f * depth.at<uint16_t>(y, x);
      } else {
        z = depth.at<float>(y, x);
      }
      if (std::isfinite(z) && z > 0.0f) values.push_back(z);
    }
  }
  if (values.empty()) return 0.0f;
  // The median ignores the background a window at a silhouette's edge catches.
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + static_cast<std::ptrdiff_t>(mid), values.end());
  return values[mid];
}

PersonDetections ToPersonDetections(const PerceptionResult& result, absl::Time capture_time,
                                    uint64_t frame) {
  PersonDetections out;
  out.capture_time = capture_time;
  out.frame = frame;
  for (const PersonObservation& person : result.people) {
    PersonDetection d;
    for (size_t i = 0; i < person.pose.keypoints.size(); ++i) {
      const PoseKeypoint& kp = person.pose.keypoints[i];
      Keypoint k;
      k.part = kp.part;
      k.score = kp.score;
      k.measurement.pixel = kp.pixel;
      k.measurement.depth_m = i < person.depth_m.size() ? person.depth_m[i] : 0.0;
      k.measurement.pixel_cov = kp.cov;
      d.keypoints.push_back(k);
    }
    const cv::Rect2f& b = person.pose.box;
    d.box_px = Eigen::Vector4d(b.x, b.y, b.width, b.height);
    d.score = person.pose.score;
    if (person.face >= 0) {
      const FaceObservation& face = result.faces[person.face];
      d.face_embedding = face.embedding;
      d.face_height_px = face.face.box.height;
      d.face_sharpness = face.sharpness;
    }
    d.body_embedding = person.body_embedding;
    out.people.push_back(std::move(d));
  }
  return out;
}

}  // namespace tether::perception
