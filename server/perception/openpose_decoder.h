#pragma once
// Decoding an OpenPose-style output (heat-maps and part-affinity fields) into
// people, following the paper (Luchetti et al. 2021, section 3) for the
// keypoints and OpenPose (Cao et al. 2017) for grouping them:
//
// 1. Keypoints. Each part's heat-map is upsampled to the network input
//    resolution (bicubic, as OpenPose does) and thresholded; every
//    8-connected region of above-threshold pixels is one keypoint candidate
//    (a region holding several separate peaks, two people's hands touching,
//    is split between them). The candidate's position is the heat-weighted
//    mean of its pixels and its covariance the heat-weighted covariance, the
//    measure from which the paper derives its ~3 px keypoint sigma. A
//    uniform-cell term (1/12 px^2 per axis) keeps one-pixel regions positive
//    definite. Note that thresholding truncates the blob: for a Gaussian peak
//    of height 1 and covariance S, threshold t keeps the ellipse where the
//    peak exceeds t and the weighted covariance is k(t) S with
//    k(t) = (1 - (1 + u) e^-u) / (1 - e^-u), u = ln(1/t) (0.307 at t = 0.5).
// 2. Limbs. For each of the 19 COCO limbs and each pair of candidates of its
//    two parts, the PAF is sampled at kPafSamples points along the segment
//    and projected on its direction; the pair is a limb when more than 80 %
//    of the samples exceed `paf_threshold` and the mean projection, less a
//    penalty for limbs longer than half the map height, is positive.
//    Candidates are accepted greedily by score, each candidate used once per
//    limb.
// 3. People. Limbs sharing a keypoint are merged into one person (OpenPose's
//    subset assembly); people with fewer than `min_keypoints` keypoints are
//    dropped.
//
// Pure functions of the maps: thread-safe.

#include <array>
#include <vector>

#include "Eigen/Core"
#include "opencv2/core.hpp"
#include "server/perception/types.h"

namespace tether::perception {

inline constexpr int kPafSamples = 10;
inline constexpr int kCocoLimbs = 19;

// A COCO limb: its two parts and the PAF channels (x, y) that point from the
// first part to the second. The layout of human-pose-estimation-0001 and
// tf-pose-estimation (CocoPairs / CocoPairsNetwork).
struct Limb {
  int part_a;
  int part_b;
  int paf_x;
  int paf_y;
};
const std::array<Limb, kCocoLimbs>& CocoLimbs();

// One candidate keypoint from a thresholded heat-map, in the map's pixels.
struct HeatmapCluster {
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  Eigen::Matrix2d cov = Eigen::Matrix2d::Identity();
  double peak = 0.0;  // the largest heat value in the region
  double mass = 0.0;  // the sum of its heat values
  int pixels = 0;
};

// The clusters of one heat-map (CV_32F) above `threshold`, largest peak first.
// Regions with several peaks (local maxima at least `min_peak_distance` px
// apart) are split by assigning each pixel to its nearest peak.
std::vector<HeatmapCluster> ClusterHeatmap(const cv::Mat& heatmap, float threshold,
                                           double min_peak_distance);

struct OpenPoseDecodeOptions {
  float heatmap_threshold = 0.3f;
  float paf_threshold = 0.05f;
  int min_keypoints = 3;
  // Regions' peaks closer than this (in upsampled-map pixels) are one keypoint.
  double min_peak_distance = 6.0;
};

// A person in the coordinates of the upsampled maps (network input pixels).
struct DecodedPerson {
  std::array<int, kCocoParts> cluster{};  // index into clusters[part], or -1
  double score = 0.0;                     // sum of keypoint peaks and limb scores
  int count = 0;                          // keypoints found
};

struct DecodedPoses {
  std::array<std::vector<HeatmapCluster>, kCocoParts> clusters;  // per part
  std::vector<DecodedPerson> people;
};

// `heatmaps`: kCocoParts CV_32F maps (the background channel left out) and
// `pafs`: 38 CV_32F maps, all of the network's output resolution; `upsample`:
// network input pixels per output cell (8 for OpenPose nets). Coordinates of
// the result are in upsampled pixels: output cell (i, j) covers input pixels
// [8i, 8i + 8) and its centre is at 8i + 3.5.
DecodedPoses DecodeOpenPose(const std::vector<cv::Mat>& heatmaps, const std::vector<cv::Mat>& pafs,
                            int upsample, const OpenPoseDecodeOptions& options);

// The OpenPose limb score of a candidate from `a` to `b` (upsampled pixels)
// on PAF maps of output resolution; false when it is not a limb. Exposed for tests.
bool ScoreLimb(const cv::Mat& paf_x, const cv::Mat& paf_y, int upsample, const Eigen::Vector2d& a,
               const Eigen::Vector2d& b, float paf_threshold, double* score);

}  // namespace tether::perception
