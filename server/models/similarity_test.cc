#include "server/models/similarity.h"

#include <cmath>
#include <vector>

#include "gtest/gtest.h"

namespace tether::models {
namespace {

TEST(CosineSimilarityTest, MatchesEquationOne) {
  const std::vector<float> a = {1, 2, 3}, b = {-2, 0.5f, 4};
  // (1*-2 + 2*0.5 + 3*4) / (sqrt(14) sqrt(20.25))
  EXPECT_NEAR(CosineSimilarity(a, b), 11.0 / (std::sqrt(14.0) * 4.5), 1e-7);
  EXPECT_NEAR(CosineSimilarity(a, a), 1.0, 1e-7);
  const std::vector<float> minus_a = {-1, -2, -3};
  EXPECT_NEAR(CosineSimilarity(a, minus_a), -1.0, 1e-7);
  // Scale does not matter.
  const std::vector<float> ten_a = {10, 20, 30};
  EXPECT_NEAR(CosineSimilarity(ten_a, b), CosineSimilarity(a, b), 1e-7);
}

TEST(CosineSimilarityTest, NothingToCompareIsNoMatch) {
  const std::vector<float> a = {1, 2}, zero = {0, 0}, longer = {1, 2, 3};
  EXPECT_EQ(CosineSimilarity({}, {}), -1.0);
  EXPECT_EQ(CosineSimilarity(a, zero), -1.0);
  EXPECT_EQ(CosineSimilarity(a, longer), -1.0);
}

}  // namespace
}  // namespace tether::models
