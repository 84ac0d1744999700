#pragma once
// Who is this? One identity score per (track, operator) from the cues the
// paper uses: face similarity (eq. 1), body similarity against the gallery of
// views captured while the operator turned, and agreement with the operator's
// UWB tag. docs/identity.md has the model and the calibration on real photos.
//
// Each cue is evidence in log-odds: slope * (cosine - threshold) for face and
// body (config.identity), a fixed amount for UWB agreement. A single image is
// scored by its own evidence; a track accumulates evidence over frames with a
// half-life, and takes an operator's name with hysteresis: at accept_score,
// kept until the score falls below release_score. Below, the track is unknown.

#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/time/time.h"
#include "server/config/config.h"

namespace tether::identity {

// One enrolled operator's templates, for matching (L2-normalised embeddings).
struct GalleryEntry {
  std::string name;  // "operators/{id}"
  std::vector<std::vector<float>> face_templates;
  std::vector<std::vector<float>> body_templates;
};
using Gallery = std::vector<GalleryEntry>;

// What one detection offers (either may be empty).
struct Cues {
  std::vector<float> face_embedding;
  std::vector<float> body_embedding;
};

// The best cosine similarity of `embedding` to any of `templates`; nullopt
// when either is empty or the sizes differ.
std::optional<double> BestCosine(const std::vector<float>& embedding,
                                 const std::vector<std::vector<float>>& templates);

// Log-odds that a detection with these cosines shows the operator.
double EvidenceLogOdds(const config::IdentityConfig& config, std::optional<double> face_cosine,
                       std::optional<double> body_cosine, bool uwb_agrees);

double Logistic(double log_odds);

struct Match {
  std::string operator_name;  // "" = unknown
  double score = 0.0;         // of the best operator, in [0, 1]
  std::string best_operator;  // the best candidate even when unknown ("" = empty gallery)
  std::optional<double> face_cosine, body_cosine;  // the best operator's
};

// The best operator for one detection's own evidence (IdentifyImage,
// enrollment checks): unknown below accept_score.
Match MatchOnce(const config::IdentityConfig& config, const Gallery& gallery, const Cues& cues);

// Evidence over time for one track. Copyable (the tracker rolls state back).
class TrackIdentity {
 public:
  // Adds one detection's evidence at time t. `uwb_operator` is the operator
  // whose tag agrees with the track now ("" = none).
  void Observe(const config::IdentityConfig& config, const Gallery& gallery, absl::Time t,
               const Cues& cues, const std::string& uwb_operator);
  // The operator this track is ("" = unknown) and the score behind it (of
  // the best candidate when unknown).
  const std::string& operator_name() const { return current_; }
  double score() const { return score_; }
  double face_score() const { return face_score_; }  // last best face cosine
  double body_score() const { return body_score_; }  // last best body cosine

 private:
  std::map<std::string, double> log_odds_;  // per operator name
  std::optional<absl::Time> last_;
  std::string current_;
  double score_ = 0.0;
  double face_score_ = -1.0, body_score_ = -1.0;
};

}  // namespace tether::identity
