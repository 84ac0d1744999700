#pragma once
// The perception pipeline: one colour frame (and the aligned depth, when
// there is one) to people with keypoints, a 3-D position with its covariance,
// their face and its embedding, and their body embedding, with the latency of
// each stage. The paper's section 3 with this project's models
// (docs/perception.md).
//
// Per frame: face detection -> face embedding (every face) -> pose ->
// association of faces with people -> body embedding (every person) -> depth
// and back-projection through the camera model (models/camera.h).
//
// A face belongs to the person whose head region holds the face box's centre:
// the box around the person's nose, eyes and ears widened by a quarter of
// the shoulder width on each side; without those, a shoulder-wide square
// above the neck; without a neck, the top quarter of the body box. Each face
// goes to at most one person and each person gets at most one face (the
// nearest to the head centre first).
//
// Not thread-safe: one pipeline per thread (PerceptionWorker runs one on its
// own thread).

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "opencv2/core.hpp"
#include "server/config/config.h"
#include "server/measurements/measurements.h"
#include "server/models/camera.h"
#include "server/perception/body_embedder.h"
#include "server/perception/face_detector.h"
#include "server/perception/face_embedder.h"
#include "server/perception/pose_estimator.h"
#include "server/perception/types.h"

namespace tether::perception {

// Wall-clock time of each stage of one frame [ms]. A stage that is not
// configured takes 0.
struct StageLatency {
  double face_detect_ms = 0.0;
  double face_embed_ms = 0.0;
  double pose_ms = 0.0;
  double body_embed_ms = 0.0;
  double total_ms = 0.0;
};

struct FaceObservation {
  Face face;
  std::vector<float> embedding;  // L2-normalised; empty without a face embedder
  double sharpness = 0.0;        // Sharpness() of the face box (image_util.h)
  int person = -1;               // index into PerceptionResult::people, or -1
};

struct PersonObservation {
  PoseDetection pose;                 // keypoints (image pixels, covariances) and box
  std::vector<float> depth_m;         // per pose.keypoints entry; 0 = no valid depth
  int face = -1;                      // index into PerceptionResult::faces, or -1
  std::vector<float> body_embedding;  // L2-normalised; empty without a body embedder
  // From depth (absent without a depth image or with too few valid keypoints):
  // the position in the camera frame C by models::PersonFromKeypoints' rule
  // in 3-D (per-axis median of the back-projected keypoints, then the mean of
  // those within the body's extent of it; covariance: the correlated part of
  // the keypoint errors whole, the independent part averaged, plus the body
  // extent camera.person_sigma_m), and the person fix on the ground plane in R
  // from models::PersonFromKeypoints.
  std::optional<Eigen::Vector3d> position_C;
  Eigen::Matrix3d cov_C = Eigen::Matrix3d::Zero();
  std::optional<models::PersonFix> fix_R;
};

struct PerceptionResult {
  std::vector<PersonObservation> people;
  std::vector<FaceObservation> faces;
  StageLatency latency;
};

// A frame for the pipeline. `depth` is empty, CV_16U in millimetres (0 =
// invalid, as RealSense gives it) or CV_32F in metres (0 or NaN = invalid),
// aligned to `colour` and of its size.
struct Frame {
  uint64_t frame = 0;
  absl::Time capture_time;
  cv::Mat colour;  // BGR, CV_8UC3
  cv::Mat depth;
};

class PerceptionPipeline {
 public:
  // Builds the pipeline: loads and checks every configured model. Errors name
  // the configuration field and the model path (see CreateFaceDetector etc.).
  static absl::StatusOr<std::unique_ptr<PerceptionPipeline>> Create(
      const config::PerceptionConfig& config, const models::CameraConfig& camera);

  // Runs every configured stage on one frame. InvalidArgument when the colour
  // image is not BGR, or the depth image has the wrong type or size, or its
  // size does not match the camera intrinsics (3-D needs them to agree).
  absl::StatusOr<PerceptionResult> Process(const cv::Mat& colour, const cv::Mat& depth = cv::Mat());

  // Names of the stages' adapters ("none" when not configured).
  std::string Describe() const;

  // The stages, for tools (may be null).
  FaceDetector* face_detector() { return face_detector_.get(); }
  FaceEmbedder* face_embedder() { return face_embedder_.get(); }
  PoseEstimator* pose_estimator() { return pose_.get(); }
  BodyEmbedder* body_embedder() { return body_embedder_.get(); }

 private:
  PerceptionPipeline() = default;

  config::PerceptionConfig config_;
  models::CameraConfig camera_;
  std::unique_ptr<FaceDetector> face_detector_;
  std::unique_ptr<FaceEmbedder> face_embedder_;
  std::unique_ptr<PoseEstimator> pose_;
  std::unique_ptr<BodyEmbedder> body_embedder_;
};

// Assigns faces to people by the head-region rule above; returns, per face,
// the person index or -1. Exposed for tests.
std::vector<int> AssociateFaces(const std::vector<Face>& faces,
                                const std::vector<PoseDetection>& people);

// The head region of a person (rule above).
cv::Rect2f HeadRegion(const PoseDetection& person);

// The median of the valid depths [m] in a square window of `window_px` around
// `pixel`; 0 when there is none. `depth` as in Frame.
float SampleDepth(const cv::Mat& depth, const Eigen::Vector2d& pixel, int window_px);

// The result as the engine's measurement (keypoints with depth and pixel
// covariance, box, embeddings).
PersonDetections ToPersonDetections(const PerceptionResult& result, absl::Time capture_time,
                                    uint64_t frame);

}  // namespace tether::perception
