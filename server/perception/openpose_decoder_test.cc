// The OpenPose decoder on synthetic maps: a Gaussian blob gives the right
// mean and (truncated) covariance, touching blobs are split, a part-affinity
// field connects the keypoints it points between and nothing else.

#include "server/perception/openpose_decoder.h"

#include <cmath>
#include <vector>

#include "Eigen/LU"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "opencv2/imgproc.hpp"

namespace tether::perception {
namespace {

// Adds peak * exp(-0.5 d^T S^-1 d) to `map` (CV_32F), taking the maximum.
void AddBlob(cv::Mat& map, const Eigen::Vector2d& centre, const Eigen::Matrix2d& S, double peak) {
  const Eigen::Matrix2d inv = S.inverse();
  for (int y = 0; y < map.rows; ++y) {
    for (int x = 0; x < map.cols; ++x) {
      const Eigen::Vector2d d = Eigen::Vector2d(x, y) - centre;
      const float v = static_cast<float>(peak * std::exp(-0.5 * d.dot(inv * d)));
      map.at<float>(y, x) = std::max(map.at<float>(y, x), v);
    }
  }
}

// The heat-weighted covariance of a unit-peak Gaussian truncated at level t,
// as a fraction of its covariance: k(t) = (1 - (1 + u) e^-u) / (1 - e^-u), u = ln(1/t).
double TruncationFactor(double t) {
  const double u = std::log(1.0 / t);
  return (1.0 - (1.0 + u) * std::exp(-u)) / (1.0 - std::exp(-u));
}

TEST(ClusterHeatmapTest, GaussianBlobGivesMeanAndTruncatedCovariance) {
  // Anisotropic and rotated: sigmas 6 and 3.5 px, 30 degrees.
  const double a = 30.0 * 3.14159265358979 / 180.0;
  Eigen::Matrix2d R;
  R << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
  const Eigen::Matrix2d S = R * Eigen::Vector2d(36.0, 12.25).asDiagonal() * R.transpose();
  const Eigen::Vector2d centre(40.3, 31.7);  // sub-pixel
  for (float t : {0.5f, 0.3f, 0.1f}) {
    cv::Mat map = cv::Mat::zeros(64, 80, CV_32F);
    AddBlob(map, centre, S, 1.0);
    const std::vector<HeatmapCluster> clusters = ClusterHeatmap(map, t, 6.0);
    ASSERT_EQ(clusters.size(), 1u) << t;
    const HeatmapCluster& c = clusters[0];
    // The threshold cuts the region on whole pixels: a sub-pixel bias.
    EXPECT_NEAR(c.mean.x(), centre.x(), 0.1) << t;
    EXPECT_NEAR(c.mean.y(), centre.y(), 0.1) << t;
    EXPECT_NEAR(c.peak, 1.0, 0.02);
    // The weighted covariance of the thresholded blob is k(t) S (plus the
    // 1/12 px^2 cell term); the threshold shrinks it (the paper's t = 0.5
    // gives 0.31 S).
    const Eigen::Matrix2d expected = TruncationFactor(t) * S + Eigen::Matrix2d::Identity() / 12.0;
    EXPECT_LT((c.cov - expected).norm() / expected.norm(), 0.03) << "t = " << t << "\ngot\n"
                                                                 << c.cov << "\nexpected\n"
                                                                 << expected;
    EXPECT_TRUE(c.cov.isApprox(c.cov.transpose()));
    EXPECT_GT(c.cov.determinant(), 0.0);
  }
  EXPECT_NEAR(TruncationFactor(0.5), 0.307, 1e-3);
}

TEST(ClusterHeatmapTest, BelowThresholdGivesNothing) {
  cv::Mat map = cv::Mat::zeros(32, 32, CV_32F);
  AddBlob(map, {16, 16}, Eigen::Matrix2d::Identity() * 4.0, 0.4);
  EXPECT_TRUE(ClusterHeatmap(map, 0.5f, 6.0).empty());
  EXPECT_EQ(ClusterHeatmap(map, 0.3f, 6.0).size(), 1u);
}

TEST(ClusterHeatmapTest, SinglePixelRegionIsPositiveDefinite) {
  cv::Mat map = cv::Mat::zeros(16, 16, CV_32F);
  map.at<float>(5, 7) = 0.9f;
  const std::vector<HeatmapCluster> clusters = ClusterHeatmap(map, 0.5f, 6.0);
  ASSERT_EQ(clusters.size(), 1u);
  EXPECT_EQ(clusters[0].pixels, 1);
  EXPECT_DOUBLE_EQ(clusters[0].mean.x(), 7.0);
  EXPECT_DOUBLE_EQ(clusters[0].mean.y(), 5.0);
  EXPECT_NEAR(clusters[0].cov(0, 0), 1.0 / 12.0, 1e-12);
  EXPECT_GT(clusters[0].cov.determinant(), 0.0);
}

TEST(ClusterHeatmapTest, SeparateBlobsAreSeparateKeypoints) {
  cv::Mat map = cv::Mat::zeros(64, 96, CV_32F);
  AddBlob(map, {20, 30}, Eigen::Matrix2d::Identity() * 9.0, 0.9);
  AddBlob(map, {70, 30}, Eigen::Matrix2d::Identity() * 9.0, 0.7);
  const std::vector<HeatmapCluster> clusters = ClusterHeatmap(map, 0.3f, 6.0);
  ASSERT_EQ(clusters.size(), 2u);
  EXPECT_NEAR(clusters[0].mean.x(), 20.0, 0.05);  // the higher peak first
  EXPECT_NEAR(clusters[1].mean.x(), 70.0, 0.05);
}

TEST(ClusterHeatmapTest, TouchingBlobsAreSplitAtTheirPeaks) {
  // Two blobs 10 px apart with sigma 4: one connected region above 0.3.
  cv::Mat map = cv::Mat::zeros(48, 64, CV_32F);
  AddBlob(map, {25, 24}, Eigen::Matrix2d::Identity() * 16.0, 1.0);
  AddBlob(map, {35, 24}, Eigen::Matrix2d::Identity() * 16.0, 1.0);
  cv::Mat labels;
  ASSERT_EQ(cv::connectedComponents(map > 0.3f, labels), 2);  // background + one region
  const std::vector<HeatmapCluster> clusters = ClusterHeatmap(map, 0.3f, 6.0);
  ASSERT_EQ(clusters.size(), 2u);
  const double x0 = std::min(clusters[0].mean.x(), clusters[1].mean.x());
  const double x1 = std::max(clusters[0].mean.x(), clusters[1].mean.x());
  // Each half is cut at the midline, which pulls its mean a little inwards.
  EXPECT_NEAR(x0, 25.0, 1.0);
  EXPECT_NEAR(x1, 35.0, 1.0);
  EXPECT_NEAR(clusters[0].mean.y(), 24.0, 0.05);
}

// PAF maps of output resolution with a unit field along the segment a -> b
// (output cells), `width` cells either side.
void AddLimbField(cv::Mat& fx, cv::Mat& fy, Eigen::Vector2d a, Eigen::Vector2d b, double width) {
  const Eigen::Vector2d d = b - a;
  const Eigen::Vector2d u = d.normalized();
  for (int y = 0; y < fx.rows; ++y) {
    for (int x = 0; x < fx.cols; ++x) {
      const Eigen::Vector2d p = Eigen::Vector2d(x, y) - a;
      const double along = p.dot(u);
      const double across = std::abs(p.x() * u.y() - p.y() * u.x());
      if (along >= -1.0 && along <= d.norm() + 1.0 && across <= width) {
        fx.at<float>(y, x) = static_cast<float>(u.x());
        fy.at<float>(y, x) = static_cast<float>(u.y());
      }
    }
  }
}

// Output cell -> upsampled pixel (cell centre), upsample 8.
Eigen::Vector2d Up(const Eigen::Vector2d& cell) { return 8.0 * cell + Eigen::Vector2d(3.5, 3.5); }

TEST(ScoreLimbTest, FieldAlongTheLimbScoresOneAndOnlyThatWay) {
  cv::Mat fx = cv::Mat::zeros(46, 54, CV_32F), fy = cv::Mat::zeros(46, 54, CV_32F);
  const Eigen::Vector2d a(10, 20), b(22, 14);
  AddLimbField(fx, fy, a, b, 1.0);
  double score = 0.0;
  ASSERT_TRUE(ScoreLimb(fx, fy, 8, Up(a), Up(b), 0.05f, &score));
  EXPECT_NEAR(score, 1.0, 0.05);
  // Against the field: no limb.
  EXPECT_FALSE(ScoreLimb(fx, fy, 8, Up(b), Up(a), 0.05f, &score));
  // To a point off the field: no limb.
  EXPECT_FALSE(ScoreLimb(fx, fy, 8, Up(a), Up({10, 40}), 0.05f, &score));
}

TEST(DecodeOpenPoseTest, PafsGroupKeypointsIntoTheRightPeople) {
  constexpr int kH = 46, kW = 54;
  std::vector<cv::Mat> heat(kCocoParts + 1), paf(38);
  for (cv::Mat& m : heat) m = cv::Mat::zeros(kH, kW, CV_32F);
  for (cv::Mat& m : paf) m = cv::Mat::zeros(kH, kW, CV_32F);
  // Two people side by side (output cells): nose above neck, shoulders either side.
  struct Body {
    Eigen::Vector2d nose, neck, r_shoulder, l_shoulder;
  };
  const Body bodies[2] = {{{12, 8}, {12, 14}, {7, 15}, {17, 15}},
                          {{38, 10}, {38, 16}, {33, 17}, {43, 17}}};
  const Eigen::Matrix2d S = Eigen::Matrix2d::Identity() * 0.8;  // cells^2
  for (const Body& b : bodies) {
    AddBlob(heat[kNose], b.nose, S, 0.9);
    AddBlob(heat[kNeck], b.neck, S, 0.8);
    AddBlob(heat[kRShoulder], b.r_shoulder, S, 0.7);
    AddBlob(heat[kLShoulder], b.l_shoulder, S, 0.7);
    for (const Limb& limb : CocoLimbs()) {
      const Eigen::Vector2d* from = nullptr;
      const Eigen::Vector2d* to = nullptr;
      auto at = [&](int part) -> const Eigen::Vector2d* {
        switch (part) {
          case kNose:
            return &b.nose;
          case kNeck:
            return &b.neck;
          case kRShoulder:
            return &b.r_shoulder;
          case kLShoulder:
            return &b.l_shoulder;
          default:
            return nullptr;
        }
      };
      from = at(limb.part_a);
      to = at(limb.part_b);
      if (from && to) AddLimbField(paf[limb.paf_x], paf[limb.paf_y], *from, *to, 1.0);
    }
  }
  OpenPoseDecodeOptions options;
  options.heatmap_threshold = 0.3f;
  const DecodedPoses decoded = DecodeOpenPose(heat, paf, 8, options);
  ASSERT_EQ(decoded.people.size(), 2u);
  for (const Body& b : bodies) {
    // Find the person whose nose is this body's.
    const DecodedPerson* match = nullptr;
    for (const DecodedPerson& p : decoded.people) {
      if (p.cluster[kNose] < 0) continue;
      const Eigen::Vector2d nose = decoded.clusters[kNose][p.cluster[kNose]].mean;
      if ((nose - Up(b.nose)).norm() < 2.0) match = &p;
    }
    ASSERT_NE(match, nullptr);
    EXPECT_EQ(match->count, 4);
    for (auto [part, where] : {std::pair{kNeck, b.neck}, std::pair{kRShoulder, b.r_shoulder},
                               std::pair{kLShoulder, b.l_shoulder}}) {
      ASSERT_GE(match->cluster[part], 0) << CocoPartName(part);
      const Eigen::Vector2d got = decoded.clusters[part][match->cluster[part]].mean;
      EXPECT_LT((got - Up(where)).norm(), 2.0) << CocoPartName(part) << " " << got.transpose();
    }
  }
}

TEST(DecodeOpenPoseTest, KeypointsWithoutAFieldAreNotAPerson) {
  constexpr int kH = 46, kW = 54;
  std::vector<cv::Mat> heat(kCocoParts + 1), paf(38);
  for (cv::Mat& m : heat) m = cv::Mat::zeros(kH, kW, CV_32F);
  for (cv::Mat& m : paf) m = cv::Mat::zeros(kH, kW, CV_32F);
  AddBlob(heat[kNose], {12, 8}, Eigen::Matrix2d::Identity(), 0.9);
  AddBlob(heat[kNeck], {12, 14}, Eigen::Matrix2d::Identity(), 0.9);
  AddBlob(heat[kRShoulder], {7, 15}, Eigen::Matrix2d::Identity(), 0.9);
  const DecodedPoses decoded = DecodeOpenPose(heat, paf, 8, OpenPoseDecodeOptions());
  EXPECT_EQ(decoded.clusters[kNose].size(), 1u);
  EXPECT_TRUE(decoded.people.empty());
}

}  // namespace
}  // namespace tether::perception
