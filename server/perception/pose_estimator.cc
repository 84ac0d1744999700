#include "server/perception/pose_estimator.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "opencv2/dnn.hpp"
#include "opencv2/imgproc.hpp"
#include "opencv2/objdetect.hpp"
#include "server/common/status_macros.h"
#include "server/perception/image_util.h"
#include "server/perception/model_loading.h"
#include "server/perception/openpose_decoder.h"

namespace tether::perception {
namespace {

constexpr int kOpenPoseChannels = 57;
constexpr int kOpenPoseStride = 8;
constexpr int kOpenPoseOutWidth = kOpenPoseInputWidth / kOpenPoseStride;    // 54
constexpr int kOpenPoseOutHeight = kOpenPoseInputHeight / kOpenPoseStride;  // 46
constexpr int kPafOffset = 19;
constexpr char kOpenPoseOutput[] = "Openpose/concat_stage7";
// Border added around the image for the HOG detector, as a fraction of its size.
constexpr double kHogPadding = 0.15;
// Scale step of the HOG pyramid: OpenCV's 1.05 costs twice the levels for
// little gain on people who fill a good part of the frame.
constexpr double kHogPyramidStep = 1.1;

class OpenPoseEstimator : public PoseEstimator {
 public:
  OpenPoseEstimator(cv::dnn::Net net, const config::PoseEstimatorConfig& config)
      : net_(std::move(net)) {
    options_.heatmap_threshold = static_cast<float>(config.heatmap_threshold);
    options_.paf_threshold = static_cast<float>(config.paf_threshold);
    options_.min_keypoints = config.min_keypoints;
  }

  absl::StatusOr<std::vector<PoseDetection>> Estimate(const cv::Mat& bgr) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "openpose input image"));
    net_.setInput(cv::dnn::blobFromImage(bgr, 1.0,
                                         cv::Size(kOpenPoseInputWidth, kOpenPoseInputHeight),
                                         cv::Scalar(), /*swapRB=*/false));
    cv::Mat out = net_.forward(kOpenPoseOutput);
    // Views of the channels (no copies).
    std::vector<cv::Mat> heatmaps, pafs;
    for (int c = 0; c < kOpenPoseChannels; ++c) {
      cv::Mat channel(kOpenPoseOutHeight, kOpenPoseOutWidth, CV_32F, out.ptr<float>(0, c));
      if (c < kCocoParts) heatmaps.push_back(channel);
      if (c >= kPafOffset) pafs.push_back(channel);
    }
    const DecodedPoses decoded = DecodeOpenPose(heatmaps, pafs, kOpenPoseStride, options_);

    // Network input pixels -> image pixels (the image was stretched).
    const double sx = static_cast<double>(bgr.cols) / kOpenPoseInputWidth;
    const double sy = static_cast<double>(bgr.rows) / kOpenPoseInputHeight;
    const Eigen::Matrix2d S = Eigen::Vector2d(sx, sy).asDiagonal();
    std::vector<PoseDetection> people;
    for (const DecodedPerson& found : decoded.people) {
      PoseDetection person;
      for (int part = 0; part < kCocoParts; ++part) {
        const int index = found.cluster[part];
        if (index < 0) continue;
        const HeatmapCluster& c = decoded.clusters[part][index];
        PoseKeypoint kp;
        kp.part = part;
        kp.pixel = Eigen::Vector2d((c.mean.x() + 0.5) * sx - 0.5, (c.mean.y() + 0.5) * sy - 0.5);
        kp.cov = S * c.cov * S;
        kp.score = c.peak;
        person.keypoints.push_back(kp);
      }
      person.score = found.score / std::max(found.count, 1);
      person.box = BodyBoxFromKeypoints(person.keypoints, bgr.size());
      people.push_back(std::move(person));
    }
    return people;
  }
  std::string Name() const override { return "openpose"; }

 private:
  cv::dnn::Net net_;
  OpenPoseDecodeOptions options_;
};

class HogPoseEstimator : public PoseEstimator {
 public:
  explicit HogPoseEstimator(double image_scale) : image_scale_(image_scale) {
    hog_.setSVMDetector(cv::HOGDescriptor::getDefaultPeopleDetector());
  }

  absl::StatusOr<std::vector<PoseDetection>> Estimate(const cv::Mat& bgr) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "hog input image"));
    cv::Mat scaled;
    if (image_scale_ == 1.0) {
      scaled = bgr;
    } else {
      cv::resize(bgr, scaled, cv::Size(), image_scale_, image_scale_,
                 image_scale_ < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
    }
    // The detector's window holds a person with a margin of 1/8 of its height
    // above and below: without a border, someone filling the frame's height
    // (the operator at 2 m) would fit no window.
    const int pad_y = static_cast<int>(std::lround(kHogPadding * scaled.rows));
    const int pad_x = static_cast<int>(std::lround(kHogPadding * scaled.cols));
    cv::Mat padded;
    cv::copyMakeBorder(scaled, padded, pad_y, pad_y, pad_x, pad_x, cv::BORDER_REPLICATE);
    std::vector<cv::Rect> boxes;
    std::vector<double> weights;
    hog_.detectMultiScale(padded, boxes, weights, /*hitThreshold=*/0.0, cv::Size(8, 8), cv::Size(),
                          kHogPyramidStep, /*groupThreshold=*/2.0);
    std::vector<PoseDetection> people;
    for (size_t i = 0; i < boxes.size(); ++i) {
      const cv::Rect2f box((boxes[i].x - pad_x) / image_scale_, (boxes[i].y - pad_y) / image_scale_,
                           boxes[i].width / image_scale_, boxes[i].height / image_scale_);
      PoseDetection person;
      person.score = i < weights.size() ? weights[i] : 0.0;
      person.keypoints = KeypointsFromPersonBox(box, person.score);
      person.box = ClipToImage(box, bgr.size());
      people.push_back(std::move(person));
    }
    std::sort(people.begin(), people.end(),
              [](const PoseDetection& a, const PoseDetection& b) { return a.score > b.score; });
    return people;
  }
  std::string Name() const override { return "hog"; }

 private:
  double image_scale_;
  cv::HOGDescriptor hog_;
};

}  // namespace

cv::Rect2f BodyBoxFromKeypoints(const std::vector<PoseKeypoint>& keypoints, cv::Size image_size) {
  if (keypoints.empty()) return {};
  double x0 = 1e300, y0 = 1e300, x1 = -1e300, y1 = -1e300;
  const PoseKeypoint* parts[kCocoParts] = {};
  for (const PoseKeypoint& kp : keypoints) {
    x0 = std::min(x0, kp.pixel.x());
    x1 = std::max(x1, kp.pixel.x());
    y0 = std::min(y0, kp.pixel.y());
    y1 = std::max(y1, kp.pixel.y());
    if (kp.part >= 0 && kp.part < kCocoParts) parts[kp.part] = &kp;
  }
  // Body scale: the shoulder width, else twice the nose-neck distance, else
  // half the keypoints' extent.
  double s = 0.0;
  if (parts[kRShoulder] && parts[kLShoulder]) {
    s = (parts[kRShoulder]->pixel - parts[kLShoulder]->pixel).norm();
  } else if (parts[kNose] && parts[kNeck]) {
    s = 2.0 * (parts[kNose]->pixel - parts[kNeck]->pixel).norm();
  }
  if (s <= 0.0) s = 0.5 * std::max(x1 - x0, y1 - y0);
  s = std::max(s, 8.0);
  x0 -= 0.5 * s;
  x1 += 0.5 * s;
  y0 -= 0.5 * s;
  y1 += 0.25 * s;
  const bool legs = parts[kRAnkle] || parts[kLAnkle] || parts[kRKnee] || parts[kLKnee];
  if (!legs && parts[kNeck]) y1 = std::max(y1, parts[kNeck]->pixel.y() + 3.2 * s);
  return ClipToImage(cv::Rect2f(static_cast<float>(x0), static_cast<float>(y0),
                                static_cast<float>(x1 - x0), static_cast<float>(y1 - y0)),
                     image_size);
}

std::vector<PoseKeypoint> KeypointsFromPersonBox(const cv::Rect2f& box, double score) {
  // The default detector's 64x128 window holds a person 96 px tall, centred:
  // the stature H = 0.75 h starts 0.125 h below the box top. Fractions of H
  // from the head top (Drillis and Contini): nose 0.09, neck 0.16, shoulders
  // 0.18, hip joints 0.47; shoulder width 0.26 H, hip joints 0.16 H apart.
  struct Place {
    int part;
    double dx;  // from the box centre, in box heights (+ = image right)
    double dy;  // from the box top, in box heights
  };
  constexpr double kTop = 0.125;
  constexpr double kH = 0.75;
  const Place places[] = {
      {kNose, 0.0, kTop + 0.09 * kH},
      {kNeck, 0.0, kTop + 0.16 * kH},
      {kRShoulder, -0.13 * kH, kTop + 0.18 * kH},
      {kLShoulder, 0.13 * kH, kTop + 0.18 * kH},
      {kRHip, -0.08 * kH, kTop + 0.47 * kH},
      {kLHip, 0.08 * kH, kTop + 0.47 * kH},
  };
  const double cx = box.x + 0.5 * box.width;
  const double sigma = kHogKeypointSigmaFraction * box.height;
  const double confidence = 1.0 / (1.0 + std::exp(-score));  // SVM margin -> (0, 1)
  std::vector<PoseKeypoint> keypoints;
  for (const Place& p : places) {
    PoseKeypoint kp;
    kp.part = p.part;
    kp.pixel = Eigen::Vector2d(cx + p.dx * box.height, box.y + p.dy * box.height);
    kp.cov = Eigen::Matrix2d::Identity() * sigma * sigma;
    kp.score = confidence;
    keypoints.push_back(kp);
  }
  std::sort(keypoints.begin(), keypoints.end(),
            [](const PoseKeypoint& a, const PoseKeypoint& b) { return a.part < b.part; });
  return keypoints;
}

absl::StatusOr<std::unique_ptr<PoseEstimator>> CreatePoseEstimator(
    const config::PoseEstimatorConfig& config, const std::string& models_dir) {
  switch (config.kind) {
    case config::PoseEstimatorKind::kNone:
      return std::unique_ptr<PoseEstimator>();
    case config::PoseEstimatorKind::kHog:
      if (!(config.hog_image_scale > 0.0)) {
        return absl::InvalidArgumentError(absl::StrCat(
            "perception.pose.hog_image_scale: must be > 0, got ", config.hog_image_scale));
      }
      return std::unique_ptr<PoseEstimator>(new HogPoseEstimator(config.hog_image_scale));
    case config::PoseEstimatorKind::kOpenPose: {
      const ModelSource source{
          "perception.pose.path",
          ResolveModelPath(models_dir, config.path,
                           "tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb")};
      ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
      const int dims[4] = {1, 3, kOpenPoseInputHeight, kOpenPoseInputWidth};
      RETURN_IF_ERROR(CheckForward(
          source, "an openpose 432x368 pose network (output Openpose/concat_stage7)", net,
          cv::Mat(4, dims, CV_32F, cv::Scalar(0)),
          {{kOpenPoseOutput, {1, kOpenPoseChannels, kOpenPoseOutHeight, kOpenPoseOutWidth}}}));
      return std::unique_ptr<PoseEstimator>(new OpenPoseEstimator(std::move(net), config));
    }
  }
  return absl::InvalidArgumentError("perception.pose.kind: unknown kind");
}

}  // namespace tether::perception
