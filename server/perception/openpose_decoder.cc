#include "server/perception/openpose_decoder.h"

#include <algorithm>
#include <cmath>
#include <tuple>

#include "opencv2/imgproc.hpp"
#include "server/models/gaussian.h"

namespace tether::perception {
namespace {

// Variance of a uniform distribution over one pixel: keeps the covariance of
// a region that is a single pixel positive definite.
constexpr double kPixelVariance = 1.0 / 12.0;

// A sample counts towards a limb in OpenPose when more than this fraction of
// the samples along it agree with the field.
constexpr double kPafMinAgreeingFraction = 0.8;

// Ear-shoulder limbs (the last two) only attach to people found already: they
// duplicate the head's connection to the body.
constexpr int kLimbsThatStartPeople = 17;

// Bilinear sample of a CV_32F map at (x, y) in its own pixels, clamped to the map.
float Sample(const cv::Mat& m, double x, double y) {
  x = std::clamp(x, 0.0, static_cast<double>(m.cols - 1));
  y = std::clamp(y, 0.0, static_cast<double>(m.rows - 1));
  const int x0 = static_cast<int>(x);
  const int y0 = static_cast<int>(y);
  const int x1 = std::min(x0 + 1, m.cols - 1);
  const int y1 = std::min(y0 + 1, m.rows - 1);
  const double fx = x - x0;
  const double fy = y - y0;
  const float* r0 = m.ptr<float>(y0);
  const float* r1 = m.ptr<float>(y1);
  return static_cast<float>((1 - fy) * ((1 - fx) * r0[x0] + fx * r0[x1]) +
                            fy * ((1 - fx) * r1[x0] + fx * r1[x1]));
}

struct Connection {
  double score;
  int a;
  int b;
};

}  // namespace

const std::array<Limb, kCocoLimbs>& CocoLimbs() {
  static const std::array<Limb, kCocoLimbs> kLimbs = {{
      {kNeck, kRShoulder, 12, 13}, {kNeck, kLShoulder, 20, 21},   {kRShoulder, kRElbow, 14, 15},
      {kRElbow, kRWrist, 16, 17},  {kLShoulder, kLElbow, 22, 23}, {kLElbow, kLWrist, 24, 25},
      {kNeck, kRHip, 0, 1},        {kRHip, kRKnee, 2, 3},         {kRKnee, kRAnkle, 4, 5},
      {kNeck, kLHip, 6, 7},        {kLHip, kLKnee, 8, 9},         {kLKnee, kLAnkle, 10, 11},
      {kNeck, kNose, 28, 29},      {kNose, kREye, 30, 31},        {kREye, kREar, 34, 35},
      {kNose, kLEye, 32, 33},      {kLEye, kLEar, 36, 37},        {kRShoulder, kREar, 18, 19},
      {kLShoulder, kLEar, 26, 27},
  }};
  return kLimbs;
}

std::vector<HeatmapCluster> ClusterHeatmap(const cv::Mat& heatmap, float threshold,
                                           double min_peak_distance) {
  CV_Assert(heatmap.type() == CV_32F);
  cv::Mat mask = heatmap > threshold;
  cv::Mat labels;
  const int n_labels = cv::connectedComponents(mask, labels, 8, CV_32S);
  if (n_labels <= 1) return {};

  // Peaks: pixels that are the maximum within min_peak_distance.
  const int radius = std::max(1, static_cast<int>(std::ceil(min_peak_distance)));
  cv::Mat dilated;
  cv::dilate(heatmap, dilated,
             cv::getStructuringElement(cv::MORPH_RECT, cv::Size(2 * radius + 1, 2 * radius + 1)));

  // Per region: its pixels and its peaks.
  struct Region {
    std::vector<cv::Point> pixels;
    std::vector<cv::Point> peaks;
  };
  std::vector<Region> regions(n_labels);
  for (int y = 0; y < heatmap.rows; ++y) {
    const int* l = labels.ptr<int>(y);
    const float* h = heatmap.ptr<float>(y);
    const float* d = dilated.ptr<float>(y);
    for (int x = 0; x < heatmap.cols; ++x) {
      if (l[x] == 0) continue;
      regions[l[x]].pixels.emplace_back(x, y);
      if (h[x] >= d[x]) regions[l[x]].peaks.emplace_back(x, y);
    }
  }

  std::vector<HeatmapCluster> clusters;
  const double min_d2 = min_peak_distance * min_peak_distance;
  for (int label = 1; label < n_labels; ++label) {
    Region& region = regions[label];
    // Highest peaks first; a peak near a higher one (a plateau, a ripple of the
    // upsampling) is the same keypoint.
    std::sort(region.peaks.begin(), region.peaks.end(),
              [&](const cv::Point& a, const cv::Point& b) {
                return heatmap.at<float>(a) > heatmap.at<float>(b);
              });
    std::vector<cv::Point> peaks;
    for (const cv::Point& p : region.peaks) {
      const bool near = std::any_of(peaks.begin(), peaks.end(), [&](const cv::Point& q) {
        const cv::Point d = p - q;
        return d.x * d.x + d.y * d.y < min_d2;
      });
      if (!near) peaks.push_back(p);
    }
    if (peaks.empty()) peaks.push_back(region.pixels.front());  // cannot happen; be safe

    // Heat-weighted first and second moments per peak.
    const size_t k = peaks.size();
    std::vector<double> w_sum(k, 0.0), peak_value(k, 0.0);
    std::vector<Eigen::Vector2d> m1(k, Eigen::Vector2d::Zero());
    std::vector<Eigen::Matrix2d> m2(k, Eigen::Matrix2d::Zero());
    std::vector<int> count(k, 0);
    for (const cv::Point& p : region.pixels) {
      size_t owner = 0;
      if (k > 1) {
        double best = 1e300;
        for (size_t i = 0; i < k; ++i) {
          const cv::Point d = p - peaks[i];
          const double d2 = static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y;
          if (d2 < best) {
            best = d2;
            owner = i;
          }
        }
      }
      const double w = heatmap.at<float>(p);
      const Eigen::Vector2d xy(p.x, p.y);
      w_sum[owner] += w;
      m1[owner] += w * xy;
      m2[owner] += w * xy * xy.transpose();
      peak_value[owner] = std::max(peak_value[owner], w);
      ++count[owner];
    }
    for (size_t i = 0; i < k; ++i) {
      if (!(w_sum[i] > 0.0)) continue;
      HeatmapCluster c;
      c.mean = m1[i] / w_sum[i];
      c.cov = m2[i] / w_sum[i] - c.mean * c.mean.transpose();
      c.cov = models::SymmetricPart(c.cov) + kPixelVariance * Eigen::Matrix2d::Identity();
      c.peak = peak_value[i];
      c.mass = w_sum[i];
      c.pixels = count[i];
      clusters.push_back(c);
    }
  }
  std::sort(clusters.begin(), clusters.end(),
            [](const HeatmapCluster& a, const HeatmapCluster& b) { return a.peak > b.peak; });
  return clusters;
}

bool ScoreLimb(const cv::Mat& paf_x, const cv::Mat& paf_y, int upsample, const Eigen::Vector2d& a,
               const Eigen::Vector2d& b, float paf_threshold, double* score) {
  const Eigen::Vector2d d = b - a;
  const double length = d.norm();
  if (!(length > 1e-6)) return false;
  const Eigen::Vector2d u = d / length;
  int agreeing = 0;
  double sum = 0.0;
  for (int i = 0; i < kPafSamples; ++i) {
    const Eigen::Vector2d p = a + d * (static_cast<double>(i) / (kPafSamples - 1));
    // Upsampled pixel -> output cell (the inverse of the cell-centre mapping).
    const double x = (p.x() + 0.5) / upsample - 0.5;
    const double y = (p.y() + 0.5) / upsample - 0.5;
    const double projection = Sample(paf_x, x, y) * u.x() + Sample(paf_y, x, y) * u.y();
    if (projection > paf_threshold) ++agreeing;
    sum += projection;
  }
  // OpenPose's prior against limbs longer than half the image height.
  const double height = static_cast<double>(paf_x.rows) * upsample;
  const double value = sum / kPafSamples + std::min(0.5 * height / length - 1.0, 0.0);
  if (agreeing <= kPafMinAgreeingFraction * kPafSamples || !(value > 0.0)) return false;
  *score = value;
  return true;
}

DecodedPoses DecodeOpenPose(const std::vector<cv::Mat>& heatmaps, const std::vector<cv::Mat>& pafs,
                            int upsample, const OpenPoseDecodeOptions& options) {
  CV_Assert(heatmaps.size() >= static_cast<size_t>(kCocoParts) && pafs.size() == 38);
  DecodedPoses result;
  for (int part = 0; part < kCocoParts; ++part) {
    cv::Mat up;
    cv::resize(heatmaps[part], up, cv::Size(), upsample, upsample, cv::INTER_CUBIC);
    result.clusters[part] =
        ClusterHeatmap(up, options.heatmap_threshold, options.min_peak_distance);
  }

  std::vector<DecodedPerson>& people = result.people;
  const std::array<Limb, kCocoLimbs>& limbs = CocoLimbs();
  for (int k = 0; k < kCocoLimbs; ++k) {
    const Limb& limb = limbs[k];
    const std::vector<HeatmapCluster>& as = result.clusters[limb.part_a];
    const std::vector<HeatmapCluster>& bs = result.clusters[limb.part_b];
    if (as.empty() || bs.empty()) continue;
    std::vector<Connection> candidates;
    for (int i = 0; i < static_cast<int>(as.size()); ++i) {
      for (int j = 0; j < static_cast<int>(bs.size()); ++j) {
        double score = 0.0;
        if (ScoreLimb(pafs[limb.paf_x], pafs[limb.paf_y], upsample, as[i].mean, bs[j].mean,
                      options.paf_threshold, &score)) {
          candidates.push_back({score, i, j});
        }
      }
    }
    // Greedy: best limbs first, each candidate keypoint in at most one limb.
    std::sort(candidates.begin(), candidates.end(),
              [](const Connection& x, const Connection& y) { return x.score > y.score; });
    std::vector<bool> used_a(as.size(), false), used_b(bs.size(), false);
    for (const Connection& c : candidates) {
      if (used_a[c.a] || used_b[c.b]) continue;
      used_a[c.a] = used_b[c.b] = true;

      // Which people hold either end already.
      std::vector<size_t> found;
      for (size_t p = 0; p < people.size() && found.size() < 2; ++p) {
        if (people[p].cluster[limb.part_a] == c.a || people[p].cluster[limb.part_b] == c.b) {
          found.push_back(p);
        }
      }
      if (found.size() == 1) {
        DecodedPerson& person = people[found[0]];
        if (person.cluster[limb.part_b] == -1) {
          person.cluster[limb.part_b] = c.b;
          person.count += 1;
          person.score += bs[c.b].peak + c.score;
        } else if (person.cluster[limb.part_a] == -1) {
          person.cluster[limb.part_a] = c.a;
          person.count += 1;
          person.score += as[c.a].peak + c.score;
        }
      } else if (found.size() == 2) {
        DecodedPerson& first = people[found[0]];
        DecodedPerson& second = people[found[1]];
        bool disjoint = true;
        for (int part = 0; part < kCocoParts; ++part) {
          if (first.cluster[part] >= 0 && second.cluster[part] >= 0) disjoint = false;
        }
        if (disjoint) {
          // The limb joins two partial people found from different ends.
          for (int part = 0; part < kCocoParts; ++part) {
            if (second.cluster[part] >= 0) first.cluster[part] = second.cluster[part];
          }
          first.count += second.count;
          first.score += second.score + c.score;
          people.erase(people.begin() + static_cast<std::ptrdiff_t>(found[1]));
        }
      } else if (k < kLimbsThatStartPeople) {
        DecodedPerson person;
        person.cluster.fill(-1);
        person.cluster[limb.part_a] = c.a;
        person.cluster[limb.part_b] = c.b;
        person.count = 2;
        person.score = as[c.a].peak + bs[c.b].peak + c.score;
        people.push_back(person);
      }
    }
  }
  people.erase(
      std::remove_if(people.begin(), people.end(),
                     [&](const DecodedPerson& p) { return p.count < options.min_keypoints; }),
      people.end());
  std::sort(people.begin(), people.end(),
            [](const DecodedPerson& a, const DecodedPerson& b) { return a.score > b.score; });
  return result;
}

}  // namespace tether::perception
