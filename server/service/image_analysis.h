#pragma once
// Perception on uploaded photos (UploadEnrollmentImages, IdentifyImage): one
// perception pipeline behind a mutex (its networks are not thread-safe), and
// the enrollment quality checks. Thread-safe.

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/synchronization/mutex.h"
#include "server/perception/pipeline.h"

namespace tether::service {

struct FoundFace {
  cv::Rect2f box;
  std::vector<float> embedding;  // empty without a face embedder
  int person = -1;               // index into ImageFindings::people, or -1
  double sharpness = 0.0;        // perception::Sharpness of the face box
};
struct FoundPerson {
  cv::Rect2f box;
  std::vector<float> body_embedding;  // empty without a body embedder
  int face = -1;
};
struct ImageFindings {
  int width = 0, height = 0;
  std::vector<FoundFace> faces;
  std::vector<FoundPerson> people;
};

// What one enrollment photo gives.
struct EnrollmentTemplates {
  std::vector<float> face;
  std::vector<float> body;  // empty when no body embedder is configured
};

struct EnrollmentQuality {
  int min_face_px = 40;          // face box height
  double min_sharpness = 20.0;   // variance of the Laplacian over the face
};

class ImageAnalyser {
 public:
  explicit ImageAnalyser(std::unique_ptr<perception::PerceptionPipeline> pipeline)
      : pipeline_(std::move(pipeline)) {}

  // Decodes a JPEG or PNG and finds faces and people. INVALID_ARGUMENT names
  // `field` when the bytes are not an image.
  absl::StatusOr<ImageFindings> Analyse(const std::string& bytes, const std::string& field);

  // The face and body templates of the one person in an enrollment photo:
  // exactly one face, large and sharp enough. Errors name `field`.
  absl::StatusOr<EnrollmentTemplates> EnrollmentFromImage(const std::string& bytes,
                                                          const std::string& field,
                                                          const EnrollmentQuality& quality = {});
  std::string Describe() const;

 private:
  absl::StatusOr<cv::Mat> Decode(const std::string& bytes, const std::string& field) const;
  absl::StatusOr<ImageFindings> AnalyseImage(const cv::Mat& bgr, const std::string& field);
  // Body box for a face without a pose person: the face's proportions
  // (shoulders three face widths, down to seven face heights).
  static cv::Rect2f BodyBoxFromFace(const cv::Rect2f& face, const cv::Size& image);

  mutable absl::Mutex mu_;
  std::unique_ptr<perception::PerceptionPipeline> pipeline_ ABSL_GUARDED_BY(mu_);
};

}  // namespace tether::service
