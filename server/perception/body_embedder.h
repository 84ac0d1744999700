#pragma once
// Body appearance embedding (perception.body_embedder) of a person's box:
//
//   osnet      osnet_x0_25_msmt17.onnx (torchreid OSNet x0.25, MSMT17). Input
//              "images" NCHW [1,3,256,128] (H x W), RGB, x/255 then ImageNet
//              mean (0.485, 0.456, 0.406) and std (0.229, 0.224, 0.225); the
//              box is stretched to 128x256. Output "output" [1,512].
//   histogram  no model: the box is resized to 64x128 and cut into
//              kHistogramStripes horizontal stripes (head to feet); each stripe
//              gives an HSV histogram (8 hue x 4 saturation bins over pixels
//              with enough saturation and value, plus 8 value bins for the
//              grey ones), each stripe's histogram normalised to sum 1, the
//              concatenation square-rooted (Hellinger) and L2-normalised. Cheap
//              and model-free, but colour only: see docs/perception.md for how
//              much worse it separates people than osnet.
//
// Both give L2-normalised vectors, compared with models::CosineSimilarity.
// Not thread-safe.

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "server/config/config.h"

namespace tether::perception {

inline constexpr int kOsnetEmbeddingSize = 512;
inline constexpr int kHistogramStripes = 6;
inline constexpr int kHistogramBinsPerStripe = 8 * 4 + 8;

class BodyEmbedder {
 public:
  virtual ~BodyEmbedder() = default;
  // The L2-normalised embedding of the person inside `box` of `bgr` (the box
  // is clipped to the image; InvalidArgument when nothing is left).
  virtual absl::StatusOr<std::vector<float>> Embed(const cv::Mat& bgr, const cv::Rect2f& box) = 0;
  virtual std::string Name() const = 0;
};

// Loads and checks the configured embedder. Null (and OK) for kind none.
absl::StatusOr<std::unique_ptr<BodyEmbedder>> CreateBodyEmbedder(
    const config::BodyEmbedderConfig& config, const std::string& models_dir);

// The histogram descriptor of a BGR crop (exposed for tests).
std::vector<float> StripeHistogram(const cv::Mat& bgr_crop);

}  // namespace tether::perception
