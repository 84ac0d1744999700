#include "server/service/image_analysis.h"

#include <algorithm>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace tether::service {
namespace {

// Larger uploads are refused before decoding (a 50 MP photo is ~150 MB of pixels).
constexpr int kMaxPixels = 40'000'000;

}  // namespace

absl::StatusOr<cv::Mat> ImageAnalyser::Decode(const std::string& bytes,
                                              const std::string& field) const {
  if (bytes.empty()) return absl::InvalidArgumentError(absl::StrCat(field, ": empty"));
  const cv::Mat raw(1, static_cast<int>(bytes.size()), CV_8U,
                    const_cast<char*>(bytes.data()));
  // The header alone first: refuse huge images without allocating them.
  cv::Mat image;
  try {
    image = cv::imdecode(raw, cv::IMREAD_COLOR);
  } catch (const cv::Exception& e) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": not a JPEG or PNG image (", e.what(), ")"));
  }
  if (image.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, ": not a JPEG or PNG image (", bytes.size(), " bytes that OpenCV cannot decode)"));
  }
  if (static_cast<int64_t>(image.cols) * image.rows > kMaxPixels) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": ", image.cols, "x", image.rows,
                                                   " pixels, more than ", kMaxPixels));
  }
  return image;
}

cv::Rect2f ImageAnalyser::BodyBoxFromFace(const cv::Rect2f& face, const cv::Size& image) {
  const float cx = face.x + 0.5f * face.width;
  cv::Rect2f body(cx - 1.5f * face.width, face.y, 3.0f * face.width, 7.0f * face.height);
  return body & cv::Rect2f(0, 0, static_cast<float>(image.width), static_cast<float>(image.height));
}

absl::StatusOr<ImageFindings> ImageAnalyser::Analyse(const std::string& bytes,
                                                     const std::string& field) {
  auto image = Decode(bytes, field);
  if (!image.ok()) return image.status();
  return AnalyseImage(*image, field);
}

absl::StatusOr<ImageFindings> ImageAnalyser::AnalyseImage(const cv::Mat& bgr,
                                                          const std::string& field) {
  const cv::Mat* image = &bgr;  // decoded by the caller
  absl::MutexLock lock(&mu_);
  auto result = pipeline_->Process(*image);
  if (!result.ok()) {
    return absl::Status(result.status().code(),
                        absl::StrCat(field, ": ", result.status().message()));
  }
  ImageFindings out;
  out.width = image->cols;
  out.height = image->rows;
  for (const auto& p : result->people) {
    out.people.push_back({p.pose.box, p.body_embedding, p.face});
  }
  for (const auto& f : result->faces) {
    out.faces.push_back({f.face.box, f.embedding, f.person, f.sharpness});
  }
  // A face the pose stage missed still has a body below it: describe it by
  // the face's proportions, so a portrait can enroll a body view too.
  perception::BodyEmbedder* body = pipeline_->body_embedder();
  for (size_t i = 0; i < out.faces.size(); ++i) {
    if (out.faces[i].person >= 0 || body == nullptr) continue;
    const cv::Rect2f box = BodyBoxFromFace(out.faces[i].box, image->size());
    auto e = body->Embed(*image, box);
    if (!e.ok()) continue;
    out.faces[i].person = static_cast<int>(out.people.size());
    out.people.push_back({box, *e, static_cast<int>(i)});
  }
  return out;
}

absl::StatusOr<EnrollmentTemplates> ImageAnalyser::EnrollmentFromImage(
    const std::string& bytes, const std::string& field, const EnrollmentQuality& quality) {
  auto image = Decode(bytes, field);
  if (!image.ok()) return image.status();
  auto findings = AnalyseImage(*image, field);
  if (!findings.ok()) return findings.status();
  if (findings->faces.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(field, ": no face found"));
  }
  if (findings->faces.size() > 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        field, ": ", findings->faces.size(),
        " faces found; an enrollment photo must show the operator alone"));
  }
  const FoundFace& face = findings->faces[0];
  if (face.box.height < quality.min_face_px) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: the face is %.0f px high, at least %d px needed", field, face.box.height,
        quality.min_face_px));
  }
  // Sharpness (perception measured it: the variance of the Laplacian over
  // the face): a blurred face gives a template that matches nobody well.
  const double sharpness = face.sharpness;
  if (sharpness < quality.min_sharpness) {
    return absl::InvalidArgumentError(absl::StrFormat(
        "%s: the face is blurred (Laplacian variance %.1f, at least %.1f needed)", field,
        sharpness, quality.min_sharpness));
  }
  if (face.embedding.empty()) {
    return absl::FailedPreconditionError("perception.face_embedder: not configured");
  }
  EnrollmentTemplates out;
  out.face = face.embedding;
  if (face.person >= 0) out.body = findings->people[face.person].body_embedding;
  return out;
}

std::string ImageAnalyser::Describe() const {
  absl::MutexLock lock(&mu_);
  return pipeline_->Describe();
}

}  // namespace tether::service
