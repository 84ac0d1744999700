// The three face detector adapters and their decoders (contracts in
// face_detector.h and docs/perception.md).

#include "server/perception/face_detector.h"

#include <algorithm>
#include <cmath>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "opencv2/dnn.hpp"
#include "opencv2/imgproc.hpp"
#include "server/common/status_macros.h"
#include "server/perception/image_util.h"
#include "server/perception/model_loading.h"

namespace tether::perception {
namespace {

constexpr int kYuNetStrides[3] = {8, 16, 32};

constexpr int kBlazeFaceSize = 128;
constexpr int kBlazeFaceAnchors = 896;
constexpr int kBlazeFaceLayer1 = 512;  // 16 x 16 cells x 2 anchors
constexpr int kBlazeFaceLayer2 = 384;  // 8 x 8 cells x 6 anchors

constexpr int kRfbWidth = 320;
constexpr int kRfbHeight = 240;
constexpr int kRfbPriors = 4420;
constexpr int kLandmarkSize = 64;
constexpr int kLandmarkPoints = 68;

float Sigmoid(float x) {
  // MediaPipe clips the logits to +-100 before the sigmoid.
  return 1.0f / (1.0f + std::exp(-std::clamp(x, -100.0f, 100.0f)));
}

// The data of a contiguous float blob, whatever its dims.
const float* Data(const cv::Mat& m) { return m.ptr<float>(); }

// Maps a face from network-input coordinates to the image and clips it.
Face ToImage(const Face& face, const Letterbox& box, cv::Size image_size) {
  Face out = face;
  out.box = ClipToImage(box.ToImage(face.box), image_size);
  for (int i = 0; i < kFaceLandmarks; ++i) out.landmarks[i] = box.ToImage(face.landmarks[i]);
  return out;
}

// --- yunet ---

class YuNetDetector : public FaceDetector {
 public:
  YuNetDetector(cv::dnn::Net net, const config::FaceDetectorConfig& config)
      : net_(std::move(net)),
        input_(config.input_width, config.input_height),
        score_threshold_(static_cast<float>(
            config.score_threshold.value_or(DefaultFaceScoreThreshold(config.kind)))),
        nms_iou_(static_cast<float>(config.nms_iou_threshold)),
        names_(YuNetOutputNames()) {}

  absl::StatusOr<std::vector<Face>> Detect(const cv::Mat& bgr) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "yunet input image"));
    Letterbox box;
    const cv::Mat input = LetterboxInto(bgr, input_, /*centre=*/false, &box);
    net_.setInput(cv::dnn::blobFromImage(input));  // BGR, 0-255, NCHW
    const std::vector<cv::Mat> outputs = ForwardNamed(net_, names_);
    std::vector<Face> faces =
        SuppressOverlaps(DecodeYuNet(outputs, input_, score_threshold_), nms_iou_);
    for (Face& f : faces) f = ToImage(f, box, bgr.size());
    return faces;
  }
  std::string Name() const override { return "yunet"; }

 private:
  cv::dnn::Net net_;
  cv::Size input_;
  float score_threshold_;
  float nms_iou_;
  std::vector<std::string> names_;
};

// --- blazeface ---

std::vector<std::string> BlazeFaceOutputNames() {
  // Logits of both layers, then their regressors.
  return {"Identity:0", "Identity_1:0", "Identity_2:0", "Identity_3:0"};
}

class BlazeFaceDetector : public FaceDetector {
 public:
  BlazeFaceDetector(cv::dnn::Net net, const config::FaceDetectorConfig& config)
      : net_(std::move(net)),
        score_threshold_(static_cast<float>(
            config.score_threshold.value_or(DefaultFaceScoreThreshold(config.kind)))),
        nms_iou_(static_cast<float>(config.nms_iou_threshold)),
        names_(BlazeFaceOutputNames()) {}

  absl::StatusOr<std::vector<Face>> Detect(const cv::Mat& bgr) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "blazeface input image"));
    Letterbox box;
    const cv::Mat square =
        LetterboxInto(bgr, cv::Size(kBlazeFaceSize, kBlazeFaceSize), /*centre=*/true, &box);
    cv::Mat rgb;
    cv::cvtColor(square, rgb, cv::COLOR_BGR2RGB);
    // NHWC [1,128,128,3]: the HWC float image is already in that memory order.
    const int dims[4] = {1, kBlazeFaceSize, kBlazeFaceSize, 3};
    cv::Mat blob(4, dims, CV_32F);
    cv::Mat hwc(kBlazeFaceSize, kBlazeFaceSize, CV_32FC3, blob.ptr<float>());
    rgb.convertTo(hwc, CV_32FC3, 1.0 / 127.5, -1.0);
    net_.setInput(blob);
    const std::vector<cv::Mat> out = ForwardNamed(net_, names_);
    cv::Mat logits;
    cv::vconcat(out[0].reshape(1, kBlazeFaceLayer1), out[1].reshape(1, kBlazeFaceLayer2), logits);
    cv::Mat regressors;
    cv::vconcat(out[2].reshape(1, kBlazeFaceLayer1), out[3].reshape(1, kBlazeFaceLayer2),
                regressors);
    std::vector<Face> faces = SuppressOverlaps(
        DecodeBlazeFace(logits, regressors, kBlazeFaceSize, score_threshold_), nms_iou_);
    for (Face& f : faces) f = ToImage(f, box, bgr.size());
    return faces;
  }
  std::string Name() const override { return "blazeface"; }

 private:
  cv::dnn::Net net_;
  float score_threshold_;
  float nms_iou_;
  std::vector<std::string> names_;
};

// --- rfb320 + 68-point landmarks ---

class Rfb320Detector : public FaceDetector {
 public:
  Rfb320Detector(cv::dnn::Net net, cv::dnn::Net landmarks, const config::FaceDetectorConfig& config)
      : net_(std::move(net)),
        landmarks_(std::move(landmarks)),
        score_threshold_(static_cast<float>(
            config.score_threshold.value_or(DefaultFaceScoreThreshold(config.kind)))),
        nms_iou_(static_cast<float>(config.nms_iou_threshold)) {}

  absl::StatusOr<std::vector<Face>> Detect(const cv::Mat& bgr) override {
    RETURN_IF_ERROR(CheckBgrImage(bgr, "rfb320 input image"));
    net_.setInput(cv::dnn::blobFromImage(bgr, 1.0 / 128.0, cv::Size(kRfbWidth, kRfbHeight),
                                         cv::Scalar(127, 127, 127), /*swapRB=*/true));
    const std::vector<cv::Mat> out = ForwardNamed(net_, {"scores", "boxes"});
    std::vector<Face> faces =
        SuppressOverlaps(DecodeRfb320(out[0].reshape(1, kRfbPriors), out[1].reshape(1, kRfbPriors),
                                      score_threshold_),
                         nms_iou_);
    cv::Mat grey;
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    for (Face& f : faces) {
      f.box = ClipToImage(cv::Rect2f(f.box.x * bgr.cols, f.box.y * bgr.rows, f.box.width * bgr.cols,
                                     f.box.height * bgr.rows),
                          bgr.size());
      f.landmarks = Landmarks(grey, f.box);
    }
    return faces;
  }
  std::string Name() const override { return "rfb320"; }

 private:
  // The landmark network sees a square crop as tall as the box, centred on it
  // (the crop fr_landmark.onnx's own pipeline makes), in grey / 256.
  FaceLandmarks Landmarks(const cv::Mat& grey, const cv::Rect2f& box) {
    const float side = std::max(box.height, 1.0f);
    const cv::Point2f centre(box.x + 0.5f * box.width, box.y + 0.5f * box.height);
    const cv::Rect crop_rect(static_cast<int>(std::lround(centre.x - 0.5f * side)),
                             static_cast<int>(std::lround(centre.y - 0.5f * side)),
                             static_cast<int>(std::lround(side)),
                             static_cast<int>(std::lround(side)));
    cv::Mat crop;
    cv::resize(CropWithBorder(grey, crop_rect), crop, cv::Size(kLandmarkSize, kLandmarkSize), 0, 0,
               cv::INTER_AREA);
    landmarks_.setInput(cv::dnn::blobFromImage(crop, 1.0 / 256.0));
    const cv::Mat out = landmarks_.forward("output");
    const float* p = Data(out);
    std::vector<cv::Point2f> points(kLandmarkPoints);
    for (int i = 0; i < kLandmarkPoints; ++i) {
      points[i] = cv::Point2f(crop_rect.x + p[2 * i] * crop_rect.width,
                              crop_rect.y + p[2 * i + 1] * crop_rect.height);
    }
    return SixtyEightToFiveLandmarks(points);
  }

  cv::dnn::Net net_;
  cv::dnn::Net landmarks_;
  float score_threshold_;
  float nms_iou_;
};

}  // namespace

double DefaultFaceScoreThreshold(config::FaceDetectorKind kind) {
  switch (kind) {
    case config::FaceDetectorKind::kYuNet:
      return 0.6;  // opencv_zoo's default
    case config::FaceDetectorKind::kBlazeFace:
      return 0.75;  // the Unity package's default
    case config::FaceDetectorKind::kRfb320:
      return 0.9;
    case config::FaceDetectorKind::kNone:
      break;
  }
  return 0.5;
}

std::string DefaultFaceDetectorFile(config::FaceDetectorKind kind) {
  switch (kind) {
    case config::FaceDetectorKind::kYuNet:
      return "face_detection_yunet_2026may.onnx";
    case config::FaceDetectorKind::kBlazeFace:
      return "face_detection_front_128x128_barracuda.onnx";
    case config::FaceDetectorKind::kRfb320:
      return "fr_detect.onnx";
    case config::FaceDetectorKind::kNone:
      break;
  }
  return "";
}

float IntersectionOverUnion(const cv::Rect2f& a, const cv::Rect2f& b) {
  const float inter = (a & b).area();
  const float uni = a.area() + b.area() - inter;
  return uni > 0.0f ? inter / uni : 0.0f;
}

std::vector<Face> SuppressOverlaps(std::vector<Face> faces, float iou_threshold) {
  std::stable_sort(faces.begin(), faces.end(),
                   [](const Face& a, const Face& b) { return a.score > b.score; });
  std::vector<Face> kept;
  for (const Face& f : faces) {
    const bool overlaps = std::any_of(kept.begin(), kept.end(), [&](const Face& k) {
      return IntersectionOverUnion(k.box, f.box) > iou_threshold;
    });
    if (!overlaps) kept.push_back(f);
  }
  return kept;
}

std::vector<std::string> YuNetOutputNames() {
  std::vector<std::string> names;
  for (const char* prefix : {"cls_", "obj_", "bbox_", "kps_"}) {
    for (int s : kYuNetStrides) names.push_back(absl::StrCat(prefix, s));
  }
  return names;
}

std::vector<Face> DecodeYuNet(const std::vector<cv::Mat>& outputs, cv::Size input,
                              float score_threshold) {
  std::vector<Face> faces;
  for (int i = 0; i < 3; ++i) {
    const int stride = kYuNetStrides[i];
    const int cols = input.width / stride;
    const int rows = input.height / stride;
    const float* cls = Data(outputs[i]);
    const float* obj = Data(outputs[3 + i]);
    const float* bbox = Data(outputs[6 + i]);
    const float* kps = Data(outputs[9 + i]);
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        const int idx = r * cols + c;
        const float score =
            std::sqrt(std::clamp(cls[idx], 0.0f, 1.0f) * std::clamp(obj[idx], 0.0f, 1.0f));
        if (score < score_threshold) continue;
        // Centre offset and log size, in stride units, from the cell's corner.
        const float cx = (c + bbox[4 * idx + 0]) * stride;
        const float cy = (r + bbox[4 * idx + 1]) * stride;
        const float w = std::exp(bbox[4 * idx + 2]) * stride;
        const float h = std::exp(bbox[4 * idx + 3]) * stride;
        Face f;
        f.box = cv::Rect2f(cx - 0.5f * w, cy - 0.5f * h, w, h);
        for (int k = 0; k < kFaceLandmarks; ++k) {
          f.landmarks[k] = cv::Point2f((c + kps[10 * idx + 2 * k]) * stride,
                                       (r + kps[10 * idx + 2 * k + 1]) * stride);
        }
        f.score = score;
        faces.push_back(f);
      }
    }
  }
  return faces;
}

std::vector<cv::Point2f> BlazeFaceAnchors() {
  std::vector<cv::Point2f> anchors;
  anchors.reserve(kBlazeFaceAnchors);
  // (cells per row, anchors per cell): stride 8 then stride 16 at 128 px.
  for (const auto& [cells, per_cell] : {std::pair{16, 2}, std::pair{8, 6}}) {
    for (int y = 0; y < cells; ++y) {
      for (int x = 0; x < cells; ++x) {
        for (int a = 0; a < per_cell; ++a) {
          anchors.emplace_back((x + 0.5f) / cells, (y + 0.5f) / cells);
        }
      }
    }
  }
  return anchors;
}

FaceLandmarks BlazeFaceToFiveLandmarks(const std::array<cv::Point2f, 6>& kp) {
  // ArcFace template: mouth width 70.73 - 41.55 = 29.18 px, eye distance
  // 73.53 - 38.29 = 35.24 px.
  constexpr float kMouthToEyeWidth = 29.18f / 35.24f;
  const cv::Point2f eye_line = kp[1] - kp[0];
  const cv::Point2f half_mouth = 0.5f * kMouthToEyeWidth * eye_line;
  return {kp[0], kp[1], kp[2], kp[3] - half_mouth, kp[3] + half_mouth};
}

std::vector<Face> DecodeBlazeFace(const cv::Mat& logits, const cv::Mat& regressors, int input_size,
                                  float score_threshold) {
  static const std::vector<cv::Point2f> anchors = BlazeFaceAnchors();
  std::vector<Face> faces;
  const float* s = Data(logits);
  const float size = static_cast<float>(input_size);
  for (int i = 0; i < kBlazeFaceAnchors; ++i) {
    const float score = Sigmoid(s[i]);
    if (score < score_threshold) continue;
    const float* r = regressors.ptr<float>(i);
    // Offsets are in input pixels from the anchor centre.
    const cv::Point2f anchor = anchors[i] * size;
    const cv::Point2f centre = anchor + cv::Point2f(r[0], r[1]);
    Face f;
    f.box = cv::Rect2f(centre.x - 0.5f * r[2], centre.y - 0.5f * r[3], r[2], r[3]);
    std::array<cv::Point2f, 6> kp;
    for (int k = 0; k < 6; ++k) kp[k] = anchor + cv::Point2f(r[4 + 2 * k], r[5 + 2 * k]);
    f.landmarks = BlazeFaceToFiveLandmarks(kp);
    f.score = score;
    faces.push_back(f);
  }
  return faces;
}

std::vector<cv::Rect2f> Rfb320Priors() {
  const int steps[4] = {8, 16, 32, 64};
  const std::vector<std::vector<float>> min_sizes = {
      {10, 16, 24}, {32, 48}, {64, 96}, {128, 192, 256}};
  std::vector<cv::Rect2f> priors;
  priors.reserve(kRfbPriors);
  for (int k = 0; k < 4; ++k) {
    const int cols = (kRfbWidth + steps[k] - 1) / steps[k];  // ceil
    const int rows = (kRfbHeight + steps[k] - 1) / steps[k];
    for (int r = 0; r < rows; ++r) {
      for (int c = 0; c < cols; ++c) {
        for (float m : min_sizes[k]) {
          // Stored as (cx, cy, w, h) in the Rect's fields.
          priors.emplace_back((c + 0.5f) * steps[k] / kRfbWidth, (r + 0.5f) * steps[k] / kRfbHeight,
                              m / kRfbWidth, m / kRfbHeight);
        }
      }
    }
  }
  return priors;
}

std::vector<Face> DecodeRfb320(const cv::Mat& scores, const cv::Mat& boxes, float score_threshold) {
  std::vector<Face> faces;
  for (int i = 0; i < scores.rows; ++i) {
    const float score = scores.at<float>(i, 1);
    if (score < score_threshold) continue;
    const float* b = boxes.ptr<float>(i);
    Face f;
    f.box = cv::Rect2f(b[0], b[1], b[2] - b[0], b[3] - b[1]);
    if (!(f.box.width > 0.0f && f.box.height > 0.0f)) continue;
    f.score = score;
    faces.push_back(f);
  }
  return faces;
}

FaceLandmarks SixtyEightToFiveLandmarks(const std::vector<cv::Point2f>& p) {
  // iBUG 68: 36-41 the eye on the image's left, 42-47 the other; the eyelid
  // points (not the corners) average to the pupil. 30 nose tip; 48/60 and
  // 54/64 the outer/inner mouth corners.
  const cv::Point2f eye0 = 0.25f * (p[37] + p[38] + p[40] + p[41]);
  const cv::Point2f eye1 = 0.25f * (p[43] + p[44] + p[46] + p[47]);
  return {eye0, eye1, p[30], 0.5f * (p[48] + p[60]), 0.5f * (p[54] + p[64])};
}

absl::StatusOr<std::unique_ptr<FaceDetector>> CreateFaceDetector(
    const config::FaceDetectorConfig& config, const std::string& models_dir) {
  const ModelSource source{
      "perception.face_detector.path",
      ResolveModelPath(models_dir, config.path, DefaultFaceDetectorFile(config.kind))};
  switch (config.kind) {
    case config::FaceDetectorKind::kNone:
      return std::unique_ptr<FaceDetector>();
    case config::FaceDetectorKind::kYuNet: {
      if (config.input_width % 32 != 0 || config.input_height % 32 != 0 ||
          config.input_width <= 0 || config.input_height <= 0) {
        return absl::InvalidArgumentError(absl::StrCat(
            "perception.face_detector.input_width/input_height: yunet needs positive multiples "
            "of 32, got ",
            config.input_width, "x", config.input_height));
      }
      ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
      std::vector<OutputSpec> expected;
      const std::vector<std::string> names = YuNetOutputNames();
      const int channels[4] = {1, 1, 4, 10};
      for (int kind = 0; kind < 4; ++kind) {
        for (int i = 0; i < 3; ++i) {
          const int n =
              (config.input_width / kYuNetStrides[i]) * (config.input_height / kYuNetStrides[i]);
          expected.push_back({names[kind * 3 + i], {1, n, channels[kind]}});
        }
      }
      const int dims[4] = {1, 3, config.input_height, config.input_width};
      RETURN_IF_ERROR(CheckForward(source, "a yunet face detector", net,
                                   cv::Mat(4, dims, CV_32F, cv::Scalar(0)), expected));
      return std::unique_ptr<FaceDetector>(new YuNetDetector(std::move(net), config));
    }
    case config::FaceDetectorKind::kBlazeFace: {
      ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
      const std::vector<std::string> names = BlazeFaceOutputNames();
      const int dims[4] = {1, kBlazeFaceSize, kBlazeFaceSize, 3};
      RETURN_IF_ERROR(CheckForward(source, "a blazeface (front, 128x128) face detector", net,
                                   cv::Mat(4, dims, CV_32F, cv::Scalar(0)),
                                   {{names[0], {1, kBlazeFaceLayer1, 1}},
                                    {names[1], {1, kBlazeFaceLayer2, 1}},
                                    {names[2], {1, kBlazeFaceLayer1, 16}},
                                    {names[3], {1, kBlazeFaceLayer2, 16}}}));
      return std::unique_ptr<FaceDetector>(new BlazeFaceDetector(std::move(net), config));
    }
    case config::FaceDetectorKind::kRfb320: {
      ASSIGN_OR_RETURN(cv::dnn::Net net, ReadNetwork(source));
      const int dims[4] = {1, 3, kRfbHeight, kRfbWidth};
      RETURN_IF_ERROR(CheckForward(
          source, "an rfb320 face detector", net, cv::Mat(4, dims, CV_32F, cv::Scalar(0)),
          {{"scores", {1, kRfbPriors, 2}}, {"boxes", {1, kRfbPriors, 4}}}));
      const ModelSource landmark_source{
          "perception.face_detector.landmark_path",
          ResolveModelPath(models_dir, config.landmark_path, "fr_landmark.onnx")};
      ASSIGN_OR_RETURN(cv::dnn::Net landmarks, ReadNetwork(landmark_source));
      const int landmark_dims[4] = {1, 1, kLandmarkSize, kLandmarkSize};
      RETURN_IF_ERROR(CheckForward(landmark_source, "a 68-point face landmark model", landmarks,
                                   cv::Mat(4, landmark_dims, CV_32F, cv::Scalar(0)),
                                   {{"output", {1, 2 * kLandmarkPoints}}}));
      return std::unique_ptr<FaceDetector>(
          new Rfb320Detector(std::move(net), std::move(landmarks), config));
    }
  }
  return absl::InvalidArgumentError("perception.face_detector.kind: unknown kind");
}

}  // namespace tether::perception
