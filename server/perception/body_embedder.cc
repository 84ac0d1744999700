#include "server/perception/body_embedder.h"

#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "opencv2/dnn.hpp"
#include "opencv2/imgproc.hpp"
#include "server/common/status_macros.h"
#include "server/perception/face_embedder.h"
#include "server/perception/image_util.h"
#include "server/perception/model_loading.h"

namespace tether::perception {
namespace {

constexpr int kOsnetWidth = 128;
constexpr int kOsnetHeight = 256;

// Histogram crop size and the HSV split between chromatic and grey pixels.
constexpr int kHistWidth = 64;
constexpr int kHistHeight = 128;
constexpr int kHueBins = 8;
constexpr int kSatBins = 4;
constexpr int kGreyBins = 8;
// Below these (OpenCV 8-bit HSV: S, V in 0-255) the hue is noise.
constexpr int kMinSaturation = 40;
constexpr int kMinValue = 40;

absl::StatusOr<cv::Rect> PixelBox(const cv::Mat& bgr, const cv::Rect2f& box) {
  const cv::Rect2f clipped = ClipToImage(box, bgr.size());
  const cv::Rect pixels(
      static_cast<int>(std::floor(clipped.x)), static_cast<int>(std::floor(clipped.y)),
      static_cast<int>(std::ceil(clipped.width)), static_cast<int>(std::ceil(clipped.height)));
  const cv::Rect inside = pixels & cv::Rect(0, 0, bgr.cols, bgr.rows);
  if (inside.width < 2 || inside.height < 2) {
    return absl::InvalidArgumentError(absl::StrCat("person box (", box.x, ", ", box.y, ", ",
                                                   box.width, " x ", box.height,
                                                   ") leaves no pixels inside the image"));
  }
  return inside;
}

class OsnetEmbedder : public BodyEmbedder {
 public:
  explicit OsnetEmbedder(cv::dnn::Net net) : net_(std::move(net)) {}

  absl::StatusOr<std::vector<float>> Embed(const cv::Mat& bgr, const cv::Rect2f& box) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "body embedder input image"));
    ASSIGN_OR_RETURN(const cv::Rect roi, PixelBox(bgr, box));
    cv::Mat resized;
    cv::resize(bgr(roi), resized, cv::Size(kOsnetWidth, kOsnetHeight), 0, 0, cv::INTER_LINEAR);
    // blobFromImage subtracts the mean and scales by one factor; the per-channel
    // std needs its own pass (RGB order after the swap).
    cv::Mat blob = cv::dnn::blobFromImage(resized, 1.0 / 255.0, cv::Size(),
                                          cv::Scalar(0.485 * 255, 0.456 * 255, 0.406 * 255),
                                          /*swapRB=*/true);
    const double stds[3] = {0.229, 0.224, 0.225};
    for (int c = 0; c < 3; ++c) {
      cv::Mat plane(kOsnetHeight, kOsnetWidth, CV_32F, blob.ptr<float>(0, c));
      plane /= stds[c];
    }
    net_.setInput(blob);
    const cv::Mat out = net_.forward("output");
    std::vector<float> embedding(out.ptr<float>(), out.ptr<float>() + kOsnetEmbeddingSize);
    if (!L2Normalize(embedding)) return absl::InternalError("body embedding is zero or not finite");
    return embedding;
  }
  std::string Name() const override { return "osnet"; }

 private:
  cv::dnn::Net net_;
};

class HistogramEmbedder : public BodyEmbedder {
 public:
  absl::StatusOr<std::vector<float>> Embed(const cv::Mat& bgr, const cv::Rect2f& box) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "body embedder input image"));
    ASSIGN_OR_RETURN(const cv::Rect roi, PixelBox(bgr, box));
    return StripeHistogram(bgr(roi));
  }
  std::string Name() const override { return "histogram"; }
};

}  // namespace

std::vector<float> StripeHistogram(const cv::Mat& bgr_crop) {
  cv::Mat resized;
  cv::resize(bgr_crop, resized, cv::Size(kHistWidth, kHistHeight), 0, 0, cv::INTER_AREA);
  cv::Mat hsv;
  cv::cvtColor(resized, hsv, cv::COLOR_BGR2HSV);  // H in 0-179
  std::vector<float> out(kHistogramStripes * kHistogramBinsPerStripe, 0.0f);
  for (int y = 0; y < kHistHeight; ++y) {
    const int stripe = y * kHistogramStripes / kHistHeight;
    float* bins = out.data() + stripe * kHistogramBinsPerStripe;
    const cv::Vec3b* row = hsv.ptr<cv::Vec3b>(y);
    for (int x = 0; x < kHistWidth; ++x) {
      const int h = row[x][0], s = row[x][1], v = row[x][2];
      if (s >= kMinSaturation && v >= kMinValue) {
        const int hb = std::min(h * kHueBins / 180, kHueBins - 1);
        const int sb =
            std::min((s - kMinSaturation) * kSatBins / (256 - kMinSaturation), kSatBins - 1);
        bins[hb * kSatBins + sb] += 1.0f;
      } else {
        bins[kHueBins * kSatBins + std::min(v * kGreyBins / 256, kGreyBins - 1)] += 1.0f;
      }
    }
  }
  // Each stripe weighs the same whatever its size; the square root (Hellinger
  // kernel) keeps a few dominant bins from deciding the cosine alone.
  for (int s = 0; s < kHistogramStripes; ++s) {
    float* bins = out.data() + s * kHistogramBinsPerStripe;
    float sum = 0.0f;
    for (int i = 0; i < kHistogramBinsPerStripe; ++i) sum += bins[i];
    for (int i = 0; i < kHistogramBinsPerStripe; ++i) {
      bins[i] = sum > 0.0f ? std::sqrt(bins[i] / sum) : 0.0f;
    }
  }
  L2Normalize(out);
  return out;
}

absl::StatusOr<std::unique_ptr<BodyEmbedder>> CreateBodyEmbedder(
    const config::BodyEmbedderConfig& config, const std::string& models_dir) {
  switch (config.kind) {
    case config::BodyEmbedderKind::kNone:
      return std::unique_ptr<BodyEmbedder>();
    case config::BodyEmbedderKind::kHistogram:
      return std::unique_ptr<BodyEmbedder>(new HistogramEmbedder());
    case config::BodyEmbedderKind::kOsnet: {
      const ModelSource source{
          "perception.body_embedder.path",
          ResolveModelPath(models_dir, config.path, "osnet_x0_25_msmt17.onnx")};
      ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
      const int dims[4] = {1, 3, kOsnetHeight, kOsnetWidth};
      RETURN_IF_ERROR(CheckForward(source, "an osnet 256x128 person re-identification model", net,
                                   cv::Mat(4, dims, CV_32F, cv::Scalar(0)),
                                   {{"output", {1, kOsnetEmbeddingSize}}}));
      return std::unique_ptr<BodyEmbedder>(new OsnetEmbedder(std::move(net)));
    }
  }
  return absl::InvalidArgumentError("perception.body_embedder.kind: unknown kind");
}

}  // namespace tether::perception
