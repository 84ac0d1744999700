#pragma once
// Face embedding (perception.face_embedder, kind arcface): the face is aligned
// to the five-point ArcFace template of a 112x112 crop by a least-squares
// similarity transform, then fr_feature.onnx maps it to 512 numbers.
//
// Contract of fr_feature.onnx (faceplugin-face-recognition-js@0.0.1): input
// NCHW [1,3,112,112], RGB, (x - 127) / 128 (the package's own preprocessing);
// output "output" [1,512]. The embedding is L2-normalised here, so the cosine
// similarity (models::CosineSimilarity) of two embeddings is their dot product.
//
// Not thread-safe (one network per embedder).

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "server/config/config.h"
#include "server/perception/types.h"

namespace tether::perception {

inline constexpr int kFaceCropSize = 112;
inline constexpr int kFaceEmbeddingSize = 512;

// The ArcFace (insightface) reference landmarks in the 112x112 crop.
const FaceLandmarks& ArcFaceTemplate();

// The similarity transform (rotation, uniform scale, translation; no
// reflection) that maps `from` onto `to` with the least sum of squared
// distances: dst = [a -b; b a] src + t, solved as a linear least-squares
// problem in (a, b, tx, ty). Returned as a 2x3 matrix for cv::warpAffine.
cv::Matx23d EstimateSimilarity(const FaceLandmarks& from, const FaceLandmarks& to);

// The 112x112 BGR crop with the face's landmarks on the ArcFace template.
cv::Mat AlignFace(const cv::Mat& bgr, const FaceLandmarks& landmarks);

class FaceEmbedder {
 public:
  virtual ~FaceEmbedder() = default;
  // The L2-normalised embedding of the face with these landmarks in `bgr`.
  virtual absl::StatusOr<std::vector<float>> Embed(const cv::Mat& bgr,
                                                   const FaceLandmarks& landmarks) = 0;
  virtual std::string Name() const = 0;
};

// Loads and checks the configured embedder. Null (and OK) for kind none.
absl::StatusOr<std::unique_ptr<FaceEmbedder>> CreateFaceEmbedder(
    const config::FaceEmbedderConfig& config, const std::string& models_dir);

// Scales `v` to unit length; false (and `v` unchanged) when it is zero or not finite.
bool L2Normalize(std::vector<float>& v);

}  // namespace tether::perception
