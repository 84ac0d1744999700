#include "server/identity/identity_scorer.h"

#include <cmath>

#include "gtest/gtest.h"

namespace tether::identity {
namespace {

std::vector<float> Unit(std::vector<float> v) {
  double n = 0.0;
  for (float x : v) n += x * x;
  for (float& x : v) x = static_cast<float>(x / std::sqrt(n));
  return v;
}

// A unit vector at cosine c to e0 (in the e0-e1 plane).
std::vector<float> AtCosine(double c) {
  return {static_cast<float>(c), static_cast<float>(std::sqrt(1.0 - c * c)), 0.0f};
}

Gallery TwoOperators() {
  return {{"operators/ada", {Unit({1, 0, 0})}, {Unit({0, 0, 1})}},
          {"operators/bob", {Unit({0, 0, 1})}, {Unit({1, 0, 0})}}};
}

TEST(IdentityScorerTest, BestCosineOverTheGallery) {
  EXPECT_FALSE(BestCosine({}, {Unit({1, 0, 0})}).has_value());
  EXPECT_FALSE(BestCosine({1, 0, 0}, {}).has_value());
  EXPECT_FALSE(BestCosine({1, 0}, {Unit({1, 0, 0})}).has_value());  // size mismatch
  auto c = BestCosine(AtCosine(0.6), {Unit({0, 0, 1}), Unit({1, 0, 0})});
  ASSERT_TRUE(c.has_value());
  EXPECT_NEAR(*c, 0.6, 1e-6);
}

TEST(IdentityScorerTest, EvidenceIsLogOddsAroundTheThresholds) {
  config::IdentityConfig config;
  EXPECT_DOUBLE_EQ(EvidenceLogOdds(config, config.face_threshold, std::nullopt, false), 0.0);
  EXPECT_DOUBLE_EQ(EvidenceLogOdds(config, std::nullopt, config.body_threshold + 0.1, false),
                   config.body_slope * 0.1);
  EXPECT_DOUBLE_EQ(EvidenceLogOdds(config, std::nullopt, std::nullopt, true),
                   config.uwb_log_odds);
  // Bounded: a body crop can say only so much.
  EXPECT_DOUBLE_EQ(EvidenceLogOdds(config, std::nullopt, -1.0, false), -config.body_max_log_odds);
  EXPECT_DOUBLE_EQ(EvidenceLogOdds(config, 1.0, std::nullopt, false),
                   std::min(config.face_max_log_odds,
                            config.face_slope * (1.0 - config.face_threshold)));
  EXPECT_NEAR(Logistic(0.0), 0.5, 1e-15);
  EXPECT_NEAR(Logistic(std::log(4.0)), 0.8, 1e-12);
}

TEST(IdentityScorerTest, MatchOnceNamesTheOperatorOrUnknown) {
  config::IdentityConfig config;
  const Gallery gallery = TwoOperators();
  Cues cues;
  cues.face_embedding = AtCosine(0.7);  // ada's face at 0.7, bob's at 0
  Match m = MatchOnce(config, gallery, cues);
  EXPECT_EQ(m.operator_name, "operators/ada");
  EXPECT_GT(m.score, config.accept_score);
  ASSERT_TRUE(m.face_cosine.has_value());
  EXPECT_NEAR(*m.face_cosine, 0.7, 1e-6);
  // A stranger: below the threshold for everyone.
  cues.face_embedding = Unit({0, 1, 0});
  m = MatchOnce(config, gallery, cues);
  EXPECT_EQ(m.operator_name, "");
  EXPECT_LT(m.score, 0.5);
  EXPECT_FALSE(m.best_operator.empty());
  // Nothing to compare.
  m = MatchOnce(config, gallery, Cues{});
  EXPECT_EQ(m.operator_name, "");
  EXPECT_TRUE(m.best_operator.empty());
}

TEST(IdentityScorerTest, TrackAccumulatesEvidenceWithHysteresis) {
  config::IdentityConfig config;
  config.body_threshold = 0.55;  // weak evidence at 0.6, negative at 0.5
  config.body_slope = 10.0;
  const Gallery gallery = TwoOperators();
  TrackIdentity track;
  absl::Time t = absl::UnixEpoch();
  // Weak body evidence for ada (just above its threshold) builds up over frames.
  Cues weak;
  weak.body_embedding = {0.0f, static_cast<float>(std::sqrt(1 - 0.6 * 0.6)), 0.6f};
  int frames = 0;
  while (track.operator_name().empty() && frames < 100) {
    track.Observe(config, gallery, t, weak, "");
    t += absl::Milliseconds(66);
    ++frames;
  }
  EXPECT_EQ(track.operator_name(), "operators/ada");
  EXPECT_GT(frames, 1);  // not from one weak frame
  EXPECT_GE(track.score(), config.accept_score);
  // Slightly negative evidence: the score sinks but the name is kept while
  // it stays above the release level.
  Cues doubtful;
  doubtful.body_embedding = {0.0f, static_cast<float>(std::sqrt(1 - 0.5 * 0.5)), 0.5f};
  track.Observe(config, gallery, t, doubtful, "");
  EXPECT_EQ(track.operator_name(), "operators/ada");
  EXPECT_LT(track.score(), config.accept_score + 0.2);
  // Strong contrary evidence: released.
  Cues other;
  other.body_embedding = Unit({0, 1, 0});  // cosine 0 to both
  for (int i = 0; i < 30 && !track.operator_name().empty(); ++i) {
    t += absl::Milliseconds(66);
    track.Observe(config, gallery, t, other, "");
  }
  EXPECT_EQ(track.operator_name(), "");
}

TEST(IdentityScorerTest, UwbAgreementCountsAndErasedOperatorsAreForgotten) {
  config::IdentityConfig config;
  Gallery gallery = TwoOperators();
  TrackIdentity track;
  absl::Time t = absl::UnixEpoch();
  for (int i = 0; i < 5; ++i) {
    track.Observe(config, gallery, t, Cues{}, "operators/bob");
    t += absl::Milliseconds(66);
  }
  EXPECT_EQ(track.operator_name(), "operators/bob");
  gallery.erase(gallery.begin() + 1);  // bob deleted
  track.Observe(config, gallery, t, Cues{}, "");
  EXPECT_EQ(track.operator_name(), "");
}

}  // namespace
}  // namespace tether::identity
