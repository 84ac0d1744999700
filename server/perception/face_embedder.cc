#include "server/perception/face_embedder.h"

#include <cmath>
#include <utility>

#include "Eigen/Dense"
#include "absl/status/status.h"
#include "opencv2/dnn.hpp"
#include "opencv2/imgproc.hpp"
#include "server/common/status_macros.h"
#include "server/perception/image_util.h"
#include "server/perception/model_loading.h"

namespace tether::perception {
namespace {

class ArcFaceEmbedder : public FaceEmbedder {
 public:
  explicit ArcFaceEmbedder(cv::dnn::Net net) : net_(std::move(net)) {}

  absl::StatusOr<std::vector<float>> Embed(const cv::Mat& bgr,
                                           const FaceLandmarks& landmarks) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "face embedder input image"));
    const cv::Mat crop = AlignFace(bgr, landmarks);
    net_.setInput(cv::dnn::blobFromImage(crop, 1.0 / 128.0, cv::Size(), cv::Scalar(127, 127, 127),
                                         /*swapRB=*/true));
    const cv::Mat out = net_.forward("output");
    std::vector<float> embedding(out.ptr<float>(), out.ptr<float>() + kFaceEmbeddingSize);
    if (!L2Normalize(embedding)) {
      return absl::InternalError("face embedding is zero or not finite");
    }
    return embedding;
  }
  std::string Name() const override { return "arcface"; }

 private:
  cv::dnn::Net net_;
};

}  // namespace

const FaceLandmarks& ArcFaceTemplate() {
  static const FaceLandmarks kTemplate = {
      cv::Point2f(38.2946f, 51.6963f), cv::Point2f(73.5318f, 51.5014f),
      cv::Point2f(56.0252f, 71.7366f), cv::Point2f(41.5493f, 92.3655f),
      cv::Point2f(70.7299f, 92.2041f)};
  return kTemplate;
}

cv::Matx23d EstimateSimilarity(const FaceLandmarks& from, const FaceLandmarks& to) {
  // Each point gives two rows: x' = a x - b y + tx, y' = b x + a y + ty.
  Eigen::Matrix<double, 2 * kFaceLandmarks, 4> A;
  Eigen::Matrix<double, 2 * kFaceLandmarks, 1> y;
  for (int i = 0; i < kFaceLandmarks; ++i) {
    const double px = from[i].x;
    const double py = from[i].y;
    A.row(2 * i) << px, -py, 1.0, 0.0;
    A.row(2 * i + 1) << py, px, 0.0, 1.0;
    y(2 * i) = to[i].x;
    y(2 * i + 1) = to[i].y;
  }
  // Column-pivoting QR: stays well-defined when the landmarks collapse.
  const Eigen::Vector4d p = A.colPivHouseholderQr().solve(y);
  return cv::Matx23d(p(0), -p(1), p(2),  //
                     p(1), p(0), p(3));
}

cv::Mat AlignFace(const cv::Mat& bgr, const FaceLandmarks& landmarks) {
  const cv::Matx23d M = EstimateSimilarity(landmarks, ArcFaceTemplate());
  cv::Mat crop;
  cv::warpAffine(bgr, crop, M, cv::Size(kFaceCropSize, kFaceCropSize), cv::INTER_LINEAR,
                 cv::BORDER_CONSTANT, cv::Scalar(0, 0, 0));
  return crop;
}

bool L2Normalize(std::vector<float>& v) {
  double sum = 0.0;
  for (float x : v) sum += static_cast<double>(x) * x;
  if (!(sum > 0.0) || !std::isfinite(sum)) return false;
  const float inv = static_cast<float>(1.0 / std::sqrt(sum));
  for (float& x : v) x *= inv;
  return true;
}

absl::StatusOr<std::unique_ptr<FaceEmbedder>> CreateFaceEmbedder(
    const config::FaceEmbedderConfig& config, const std::string& models_dir) {
  if (config.kind == config::FaceEmbedderKind::kNone) return std::unique_ptr<FaceEmbedder>();
  const ModelSource source{"perception.face_embedder.path",
                           ResolveModelPath(models_dir, config.path, "fr_feature.onnx")};
  ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
  const int dims[4] = {1, 3, kFaceCropSize, kFaceCropSize};
  RETURN_IF_ERROR(CheckForward(source, "an arcface 112x112 face embedding model", net,
                               cv::Mat(4, dims, CV_32F, cv::Scalar(0)),
                               {{"output", {1, kFaceEmbeddingSize}}}));
  return std::unique_ptr<FaceEmbedder>(new ArcFaceEmbedder(std::move(net)));
}

}  // namespace tether::perception
