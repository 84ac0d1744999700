#pragma once
// Face detection: faces with a box, five landmarks and a score, from one of
// three networks selected by perception.face_detector.kind. Contracts (what
// each network takes and gives; docs/perception.md has the details):
//
//   yunet      face_detection_yunet_2026may.onnx (opencv_zoo, 2023 outputs).
//              Input NCHW [1,3,H,W], BGR, 0-255 (no normalisation), H and W
//              multiples of 32 (config input_width x input_height; the image
//              is letterboxed into it, top-left, scale kept). Outputs per
//              stride s in {8,16,32}, N = (W/s)(H/s) cells row-major:
//              cls_s, obj_s [1,N,1] (probabilities), bbox_s [1,N,4] (dx, dy,
//              log w, log h in stride units), kps_s [1,N,10] (5 x (dx, dy)).
//              score = sqrt(clamp(cls) * clamp(obj)).
//   blazeface  face_detection_front_128x128_barracuda.onnx (MediaPipe
//              BlazeFace, short range). Input NHWC [1,128,128,3], RGB scaled
//              to [-1,1] (x/127.5 - 1); the image is letterboxed (centred) to a
//              square. Outputs: logits [1,512,1] and [1,384,1], regressors
//              [1,512,16] and [1,384,16] for 896 SSD anchors (16x16 cells x 2
//              at stride 8, then 8x8 x 6 at stride 16, all of unit size);
//              regressors = box centre offset, w, h, then 6 keypoints (right
//              eye, left eye, nose tip, mouth centre, right ear, left ear of
//              the subject), all in input pixels relative to the anchor centre.
//              Short range: at 848x480 it sees faces closer than about 0.6-1 m.
//   rfb320     fr_detect.onnx (Ultra-Light-Fast RFB-320). Input NCHW
//              [1,3,240,320], RGB, (x - 127) / 128, the image stretched to
//              320x240. Outputs scores [1,4420,2] (softmax background, face)
//              and boxes [1,4420,4] (x1, y1, x2, y2 normalised to [0,1]; this
//              export has the SSD decode over its 4420 priors built in). No
//              landmarks: fr_landmark.onnx (input [1,1,64,64] grey / 256 of
//              the square face crop, output [1,136] = 68 (x, y) normalised to
//              the crop) gives 68 points, reduced to 5 (eye centres from the
//              four eyelid points, nose tip, each mouth corner as the mean of
//              the outer and inner corner).
//
// Detectors are not thread-safe (the network holds per-call buffers); use one
// per thread.

#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "opencv2/core.hpp"
#include "server/config/config.h"
#include "server/perception/types.h"

namespace tether::perception {

class FaceDetector {
 public:
  virtual ~FaceDetector() = default;
  // Faces in a BGR image (CV_8UC3), best score first, after non-maximum
  // suppression, boxes clipped to the image. InvalidArgument for an empty or
  // non-BGR image.
  virtual absl::StatusOr<std::vector<Face>> Detect(const cv::Mat& bgr) = 0;
  virtual std::string Name() const = 0;
};

// Loads and checks the configured detector (one dummy forward pass). Null
// (and OK) when kind is none. Errors name the configuration field and path.
absl::StatusOr<std::unique_ptr<FaceDetector>> CreateFaceDetector(
    const config::FaceDetectorConfig& config, const std::string& models_dir);

// The file a kind loads when `path` is empty.
std::string DefaultFaceDetectorFile(config::FaceDetectorKind kind);
// The score threshold a kind uses when none is configured: the detectors'
// scores are not on one scale (real faces in the test photos score 0.85-0.95
// with yunet and blazeface, above 0.99 with rfb320, whose false positives
// reach 0.64).
double DefaultFaceScoreThreshold(config::FaceDetectorKind kind);

// --- Decoding, exposed for tests. Coordinates are in network-input pixels. ---

// Greedy non-maximum suppression: keeps the best-scoring face and drops every
// other whose intersection over union with a kept one exceeds `iou_threshold`.
// Returns the kept faces, best first.
std::vector<Face> SuppressOverlaps(std::vector<Face> faces, float iou_threshold);
float IntersectionOverUnion(const cv::Rect2f& a, const cv::Rect2f& b);

// YuNet: `outputs` in the order cls_8, cls_16, cls_32, obj_8, obj_16, obj_32,
// bbox_8, bbox_16, bbox_32, kps_8, kps_16, kps_32 for an input of `input` size.
std::vector<std::string> YuNetOutputNames();
std::vector<Face> DecodeYuNet(const std::vector<cv::Mat>& outputs, cv::Size input,
                              float score_threshold);

// BlazeFace: the 896 anchor centres, normalised to [0,1].
std::vector<cv::Point2f> BlazeFaceAnchors();
// `logits` [896] and `regressors` [896 x 16] (both layers concatenated in
// anchor order); `input_size` 128.
std::vector<Face> DecodeBlazeFace(const cv::Mat& logits, const cv::Mat& regressors, int input_size,
                                  float score_threshold);
// The six BlazeFace keypoints to the five ArcFace landmarks: eyes and nose
// as they are; the mouth corners placed on either side of the mouth centre
// along the eye line, half a mouth width away, the mouth width being the
// ArcFace template's ratio to the eye distance (29.18 / 35.24).
FaceLandmarks BlazeFaceToFiveLandmarks(const std::array<cv::Point2f, 6>& keypoints);

// RFB-320: the 4420 SSD priors (cx, cy, w, h normalised) of the 320x240
// network: strides 8, 16, 32, 64 with min sizes {10,16,24}, {32,48}, {64,96},
// {128,192,256} px, cells row-major, sizes innermost. This export decodes its
// boxes in the graph, so the priors serve to check the output layout.
std::vector<cv::Rect2f> Rfb320Priors();
// `scores` [4420 x 2], `boxes` [4420 x 4] normalised corners; faces in
// normalised coordinates (landmarks unset).
std::vector<Face> DecodeRfb320(const cv::Mat& scores, const cv::Mat& boxes, float score_threshold);
// 68 iBUG points (x, y) to the five ArcFace landmarks.
FaceLandmarks SixtyEightToFiveLandmarks(const std::vector<cv::Point2f>& points68);

}  // namespace tether::perception
