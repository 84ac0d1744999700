#include "server/uwb_analysis/cir_features.h"

#include <cmath>
#include <random>

#include "gtest/gtest.h"

namespace tether::uwb_analysis {
namespace {

constexpr double kTapNs = 1.0016;

// 1016 taps: a weak first path at 700 and the strongest path 10 taps later.
std::vector<std::complex<double>> TwoPathCir(double noise_sigma, unsigned seed = 3) {
  std::vector<std::complex<double>> cir(1016, {0.0, 0.0});
  std::mt19937 rng(seed);
  std::normal_distribution<double> n(0.0, noise_sigma);
  if (noise_sigma > 0) {
    for (auto& c : cir) c = {n(rng), n(rng)};
  }
  cir[700] += std::complex<double>(0.3, 0.0);
  cir[710] += std::complex<double>(0.0, -1.0);
  return cir;
}

TEST(CirFeaturesTest, KnownFirstPathAndPeak) {
  const auto cir = TwoPathCir(0.0);
  for (const std::optional<double> fp : {std::optional<double>(700.0), std::optional<double>()}) {
    SCOPED_TRACE(fp ? "hardware first path" : "leading-edge search");
    absl::StatusOr<CirFeatures> f = ComputeCirFeatures(cir, fp);
    ASSERT_TRUE(f.ok()) << f.status();
    EXPECT_DOUBLE_EQ(f->first_path_index, 700.0);
    EXPECT_EQ(f->first_path_from_hardware, fp.has_value());
    EXPECT_EQ(f->peak_index, 710);
    EXPECT_DOUBLE_EQ(f->peak_magnitude, 1.0);
    EXPECT_DOUBLE_EQ(f->first_path_magnitude, 0.3);
    EXPECT_NEAR(f->rise_time_ns, 10 * kTapNs, 1e-12);
    // Power 0.09 at delay 0 and 1 at 10 taps.
    const double tau = 10 * kTapNs;
    const double mean = tau / 1.09;
    const double rms = std::sqrt((0.09 * mean * mean + (tau - mean) * (tau - mean)) / 1.09);
    EXPECT_NEAR(f->mean_excess_delay_ns, mean, 1e-12);
    EXPECT_NEAR(f->rms_delay_spread_ns, rms, 1e-12);
    // Kurtosis of the 100 window magnitudes: 0.3, 1.0 and 98 zeros.
    const double m = 1.3 / 100;
    const double m2 = ((0.3 - m) * (0.3 - m) + (1 - m) * (1 - m) + 98 * m * m) / 100;
    const double m4 =
        (std::pow(0.3 - m, 4) + std::pow(1 - m, 4) + 98 * std::pow(m, 4)) / 100;
    EXPECT_NEAR(f->kurtosis, m4 / (m2 * m2), 1e-9);
  }
}

TEST(CirFeaturesTest, FractionalHardwareIndex) {
  absl::StatusOr<CirFeatures> f = ComputeCirFeatures(TwoPathCir(0.0), 699.5);
  ASSERT_TRUE(f.ok());
  EXPECT_NEAR(f->rise_time_ns, 10.5 * kTapNs, 1e-12);
}

TEST(CirFeaturesTest, NoisyCir) {
  absl::StatusOr<CirFeatures> f = ComputeCirFeatures(TwoPathCir(0.02), std::nullopt);
  ASSERT_TRUE(f.ok()) << f.status();
  EXPECT_DOUBLE_EQ(f->first_path_index, 700.0);
  EXPECT_EQ(f->peak_index, 710);
  EXPECT_NEAR(f->rise_time_ns, 10 * kTapNs, 1e-12);
  EXPECT_NEAR(f->noise_rms, 0.02 * std::sqrt(2.0), 0.003);  // |complex Gaussian| RMS
  EXPECT_NEAR(f->mean_excess_delay_ns, 10 * kTapNs / 1.09, 1.5);  // + the noise above its mean
}

TEST(CirFeaturesTest, MultipathLowersKurtosis) {
  // One clean path against the same energy spread over ten paths.
  std::vector<std::complex<double>> one(1016), many(1016);
  one[700] = 1.0;
  for (int k = 0; k < 10; ++k) many[700 + 3 * k] = 1.0 / std::sqrt(10.0);
  const absl::StatusOr<CirFeatures> a = ComputeCirFeatures(one, 700.0);
  const absl::StatusOr<CirFeatures> b = ComputeCirFeatures(many, 700.0);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_GT(a->kurtosis, 3 * b->kurtosis);
  EXPECT_DOUBLE_EQ(a->rms_delay_spread_ns, 0.0);
  EXPECT_GT(b->rms_delay_spread_ns, 5.0);
}

TEST(CirFeaturesTest, Errors) {
  EXPECT_FALSE(ComputeCirFeatures(std::vector<std::complex<double>>(8), 1.0).ok());
  EXPECT_FALSE(ComputeCirFeatures(TwoPathCir(0.0), 1016.0).ok());
  EXPECT_FALSE(ComputeCirFeatures(TwoPathCir(0.0), -1.0).ok());
  EXPECT_FALSE(ComputeCirFeatures(std::vector<std::complex<double>>(1016), std::nullopt).ok());
  auto bad = TwoPathCir(0.0);
  bad[5] = {NAN, 0.0};
  EXPECT_FALSE(ComputeCirFeatures(bad, 700.0).ok());
}

}  // namespace
}  // namespace tether::uwb_analysis
