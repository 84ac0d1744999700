#include "server/tracking/assignment.h"

#include <algorithm>
#include <limits>
#include <numeric>
#include <random>

#include "gtest/gtest.h"

namespace tether::tracking {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Minimum total cost over all partial assignments, maximising the number of
// finite pairs first (what the tracker needs), by brute force.
std::pair<int, double> BruteForce(const Eigen::MatrixXd& c) {
  const int rows = static_cast<int>(c.rows()), cols = static_cast<int>(c.cols());
  std::vector<int> perm(std::max(rows, cols));
  std::iota(perm.begin(), perm.end(), 0);
  int best_pairs = -1;
  double best_cost = kInf;
  do {
    int pairs = 0;
    double cost = 0;
    for (int i = 0; i < rows; ++i) {
      if (perm[i] < cols && std::isfinite(c(i, perm[i]))) {
        ++pairs;
        cost += c(i, perm[i]);
      }
    }
    if (pairs > best_pairs || (pairs == best_pairs && cost < best_cost - 1e-12)) {
      best_pairs = pairs;
      best_cost = cost;
    }
  } while (std::next_permutation(perm.begin(), perm.end()));
  return {best_pairs, best_cost};
}

TEST(AssignmentTest, BeatsGreedyOnTheClassicCase) {
  // Greedy takes (0,0)=1 and is left with (1,1)=10; optimal is 2 + 2.
  Eigen::MatrixXd c(2, 2);
  c << 1, 2, 2, 10;
  EXPECT_EQ(SolveAssignment(c), (std::vector<int>{1, 0}));
}

TEST(AssignmentTest, GatedPairsAreNeverAssigned) {
  Eigen::MatrixXd c(2, 3);
  c << kInf, kInf, kInf, 5, kInf, 1;
  const auto a = SolveAssignment(c);
  EXPECT_EQ(a[0], -1);
  EXPECT_EQ(a[1], 2);
  EXPECT_TRUE(SolveAssignment(Eigen::MatrixXd(0, 3)).empty());
  EXPECT_EQ(SolveAssignment(Eigen::MatrixXd(2, 0)), (std::vector<int>{-1, -1}));
}

TEST(AssignmentTest, MatchesBruteForceOnRandomGatedMatrices) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> u(0, 10);
  std::bernoulli_distribution gated(0.3);
  for (int trial = 0; trial < 300; ++trial) {
    const int rows = 1 + trial % 5, cols = 1 + (trial / 5) % 5;
    Eigen::MatrixXd c(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) c(i, j) = gated(rng) ? kInf : u(rng);
    const auto a = SolveAssignment(c);
    int pairs = 0;
    double cost = 0;
    std::vector<bool> used(cols, false);
    for (int i = 0; i < rows; ++i) {
      if (a[i] < 0) continue;
      ASSERT_FALSE(used[a[i]]);
      used[a[i]] = true;
      ASSERT_TRUE(std::isfinite(c(i, a[i])));
      ++pairs;
      cost += c(i, a[i]);
    }
    const auto [best_pairs, best_cost] = BruteForce(c);
    EXPECT_EQ(pairs, best_pairs) << c;
    EXPECT_NEAR(cost, best_cost, 1e-9) << c;
  }
}

}  // namespace
}  // namespace tether::tracking
