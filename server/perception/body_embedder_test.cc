// Body embeddings on the real photos: osnet separates the same person from a
// different one; the histogram fallback is measured on the same pairs
// (docs/perception.md has the numbers).
//
// The assets hold no second photo of anyone in the same clothes: the "same"
// pairs are the upper-body crops of facerec_two_people.jpg (itself made of
// crops of facerec_obama3.jpg and facerec_biden.jpg) against the full-body
// originals, so they test robustness to the crop and the scale, not
// re-identification across time. The "different" pairs are hard: two men in
// dark suits in the same room.

#include "server/perception/body_embedder.h"

#include <iostream>
#include <map>
#include <string>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/models/similarity.h"
#include "server/perception/test_util.h"

namespace tether::perception {
namespace {

using testing::LoadPhoto;

// Hand-drawn person boxes (left, top, width, height) in the photos.
struct Crop {
  const char* name;
  const char* photo;
  cv::Rect2f box;
};
const Crop kCrops[] = {
    {"two_people_obama", "facerec_two_people.jpg", {14, 0, 542, 661}},
    {"two_people_biden", "facerec_two_people.jpg", {584, 0, 535, 661}},
    {"obama3", "facerec_obama3.jpg", {233, 219, 992, 2114}},
    {"biden", "facerec_biden.jpg", {28, 96, 942, 2108}},
    {"obama", "facerec_obama.jpg", {50, 28, 788, 1109}},
    {"epfl_pedestrian", "reid_epfl_campus_001_00.jpg", {0, 0, 128, 256}},
};

// Same person: upper-body crop against the full-body photo it came from.
const std::pair<const char*, const char*> kSame[] = {
    {"two_people_obama", "obama3"},
    {"two_people_biden", "biden"},
};
const std::pair<const char*, const char*> kDifferent[] = {
    {"two_people_obama", "biden"}, {"two_people_biden", "obama3"},
    {"obama3", "biden"},           {"two_people_obama", "two_people_biden"},
    {"obama3", "epfl_pedestrian"}, {"biden", "epfl_pedestrian"},
};

struct Separation {
  double min_same = 1.0;
  double max_different = -1.0;
};

Separation Measure(BodyEmbedder& embedder) {
  std::map<std::string, std::vector<float>> e;
  for (const Crop& c : kCrops) {
    const cv::Mat image = LoadPhoto(c.photo);
    EXPECT_FALSE(image.empty()) << c.photo;
    absl::StatusOr<std::vector<float>> v = embedder.Embed(image, c.box);
    EXPECT_TRUE(v.ok()) << v.status();
    if (v.ok()) e[c.name] = *v;
  }
  Separation s;
  for (const auto& [a, b] : kSame) {
    const double c = models::CosineSimilarity(e[a], e[b]);
    std::cout << embedder.Name() << " body cosine same " << a << " vs " << b << ": " << c << "\n";
    s.min_same = std::min(s.min_same, c);
  }
  for (const auto& [a, b] : kDifferent) {
    const double c = models::CosineSimilarity(e[a], e[b]);
    std::cout << embedder.Name() << " body cosine different " << a << " vs " << b << ": " << c
              << "\n";
    s.max_different = std::max(s.max_different, c);
  }
  std::cout << embedder.Name()
            << " separation (min same - max different): " << s.min_same - s.max_different << "\n";
  return s;
}

bool PhotosPresent() {
  for (const Crop& c : kCrops) {
    if (!FileExists(AssetImage(c.photo))) return false;
  }
  return true;
}

TEST(BodyEmbedderTest, OsnetSeparatesSameFromDifferent) {
  const std::string model = AssetModel("osnet_x0_25_msmt17.onnx");
  TETHER_SKIP_IF_MISSING(model);
  if (!PhotosPresent()) GTEST_SKIP() << "photos missing under " << AssetsDir();
  config::BodyEmbedderConfig config;
  config.kind = config::BodyEmbedderKind::kOsnet;
  config.path = model;
  absl::StatusOr<std::unique_ptr<BodyEmbedder>> embedder = CreateBodyEmbedder(config, "");
  ASSERT_TRUE(embedder.ok()) << embedder.status();
  const Separation s = Measure(**embedder);
  EXPECT_GT(s.min_same, s.max_different);
}

TEST(BodyEmbedderTest, HistogramIsMeasuredOnTheSamePairs) {
  if (!PhotosPresent()) GTEST_SKIP() << "photos missing under " << AssetsDir();
  config::BodyEmbedderConfig config;
  config.kind = config::BodyEmbedderKind::kHistogram;
  absl::StatusOr<std::unique_ptr<BodyEmbedder>> embedder = CreateBodyEmbedder(config, "");
  ASSERT_TRUE(embedder.ok()) << embedder.status();
  const Separation s = Measure(**embedder);
  // Colour only: it tells the EPFL pedestrian from the suits, and the same
  // suit in two photos scores high.
  EXPECT_GT(s.min_same, 0.5);
}

TEST(StripeHistogramTest, IsNormalisedAndTellsColoursApart) {
  cv::Mat red(128, 64, CV_8UC3, cv::Scalar(0, 0, 200));
  cv::Mat blue(128, 64, CV_8UC3, cv::Scalar(200, 0, 0));
  cv::Mat red_top_blue_bottom = red.clone();
  blue(cv::Rect(0, 64, 64, 64)).copyTo(red_top_blue_bottom(cv::Rect(0, 64, 64, 64)));
  const std::vector<float> r = StripeHistogram(red);
  const std::vector<float> b = StripeHistogram(blue);
  const std::vector<float> rb = StripeHistogram(red_top_blue_bottom);
  ASSERT_EQ(r.size(), static_cast<size_t>(kHistogramStripes * kHistogramBinsPerStripe));
  double norm = 0.0;
  for (float x : r) norm += x * x;
  EXPECT_NEAR(norm, 1.0, 1e-5);
  EXPECT_NEAR(models::CosineSimilarity(r, r), 1.0, 1e-6);
  EXPECT_NEAR(models::CosineSimilarity(r, b), 0.0, 1e-6);  // no shared bin
  // Half the stripes agree with each.
  EXPECT_NEAR(models::CosineSimilarity(r, rb), 0.5, 1e-6);
  EXPECT_NEAR(models::CosineSimilarity(b, rb), 0.5, 1e-6);
}

TEST(BodyEmbedderTest, BoxOutsideTheImageIsAnError) {
  config::BodyEmbedderConfig config;
  config.kind = config::BodyEmbedderKind::kHistogram;
  absl::StatusOr<std::unique_ptr<BodyEmbedder>> embedder = CreateBodyEmbedder(config, "");
  ASSERT_TRUE(embedder.ok());
  const cv::Mat image(100, 100, CV_8UC3, cv::Scalar(50, 50, 50));
  EXPECT_FALSE((*embedder)->Embed(image, cv::Rect2f(200, 200, 50, 50)).ok());
  EXPECT_TRUE((*embedder)->Embed(image, cv::Rect2f(80, 80, 50, 50)).ok());
}

}  // namespace
}  // namespace tether::perception
