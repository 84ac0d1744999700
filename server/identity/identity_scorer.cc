#include "server/identity/identity_scorer.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "server/models/similarity.h"

namespace tether::identity {
namespace {

// Accumulated evidence saturates here: a long-seen track can still change
// its mind within a few seconds of contrary evidence.
constexpr double kMaxLogOdds = 8.0;

}  // namespace

std::optional<double> BestCosine(const std::vector<float>& embedding,
                                 const std::vector<std::vector<float>>& templates) {
  if (embedding.empty()) return std::nullopt;
  std::optional<double> best;
  for (const auto& t : templates) {
    if (t.size() != embedding.size()) continue;
    const double c = models::CosineSimilarity(embedding, t);
    if (!best || c > *best) best = c;
  }
  return best;
}

double EvidenceLogOdds(const config::IdentityConfig& config, std::optional<double> face_cosine,
                       std::optional<double> body_cosine, bool uwb_agrees) {
  auto bounded = [](double v, double max) { return std::clamp(v, -max, max); };
  double l = 0.0;
  if (face_cosine) {
    l += bounded(config.face_slope * (*face_cosine - config.face_threshold),
                 config.face_max_log_odds);
  }
  if (body_cosine) {
    l += bounded(config.body_slope * (*body_cosine - config.body_threshold),
                 config.body_max_log_odds);
  }
  if (uwb_agrees) l += config.uwb_log_odds;
  return l;
}

double Logistic(double log_odds) { return 1.0 / (1.0 + std::exp(-log_odds)); }

Match MatchOnce(const config::IdentityConfig& config, const Gallery& gallery, const Cues& cues) {
  Match best;
  double best_l = -std::numeric_limits<double>::infinity();
  for (const GalleryEntry& entry : gallery) {
    const auto face = BestCosine(cues.face_embedding, entry.face_templates);
    const auto body = BestCosine(cues.body_embedding, entry.body_templates);
    if (!face && !body) continue;
    const double l = EvidenceLogOdds(config, face, body, false);
    if (l > best_l) {
      best_l = l;
      best.best_operator = entry.name;
      best.score = Logistic(l);
      best.face_cosine = face;
      best.body_cosine = body;
    }
  }
  if (!best.best_operator.empty() && best.score >= config.accept_score) {
    best.operator_name = best.best_operator;
  }
  return best;
}

void TrackIdentity::Observe(const config::IdentityConfig& config, const Gallery& gallery,
                            absl::Time t, const Cues& cues, const std::string& uwb_operator) {
  if (last_) {
    const double dt = std::max(0.0, absl::ToDoubleSeconds(t - *last_));
    const double keep = std::exp2(-dt / config.memory_s);
    for (auto& [name, l] : log_odds_) l *= keep;
  }
  last_ = t;
  face_score_ = body_score_ = -1.0;
  for (const GalleryEntry& entry : gallery) {
    const auto face = BestCosine(cues.face_embedding, entry.face_templates);
    const auto body = BestCosine(cues.body_embedding, entry.body_templates);
    const bool uwb = entry.name == uwb_operator;
    if (!face && !body && !uwb) continue;
    double& l = log_odds_[entry.name];
    l = std::clamp(l + EvidenceLogOdds(config, face, body, uwb), -kMaxLogOdds, kMaxLogOdds);
    if (face) face_score_ = std::max(face_score_, *face);
    if (body) body_score_ = std::max(body_score_, *body);
  }
  // Operators no longer enrolled lose their evidence (erasure).
  for (auto it = log_odds_.begin(); it != log_odds_.end();) {
    const bool enrolled = std::any_of(gallery.begin(), gallery.end(),
                                      [&](const GalleryEntry& e) { return e.name == it->first; });
    it = enrolled ? std::next(it) : log_odds_.erase(it);
  }
  std::string best;
  double best_l = -std::numeric_limits<double>::infinity();
  for (const auto& [name, l] : log_odds_) {
    if (l > best_l) {
      best_l = l;
      best = name;
    }
  }
  const double best_score = best.empty() ? 0.0 : Logistic(best_l);
  // Hysteresis: keep the current name while its own score stays above the
  // release level and no other operator is accepted.
  if (!current_.empty()) {
    auto it = log_odds_.find(current_);
    const double current_score = it == log_odds_.end() ? 0.0 : Logistic(it->second);
    const bool other_accepted = best != current_ && best_score >= config.accept_score;
    if (current_score >= config.release_score && !other_accepted) {
      score_ = current_score;
      return;
    }
    current_.clear();
  }
  if (best_score >= config.accept_score) current_ = best;
  score_ = best_score;
}

}  // namespace tether::identity
