#pragma once
// Interacting multiple models (Blom and Bar-Shalom) over constant-velocity
// Kalman filters that differ in their white-acceleration density q (a person
// walking steadily needs a small q, one who starts, stops or turns a large
// one), and optionally standing modes (zero velocity, the position a slow
// random walk: CvFilter::PredictStanding). One mode is a plain CvFilter.
//
// Each cycle: mix the modes' estimates by the Markov switching
// probabilities over dt, predict each mode with its own model, update each with
// the measurement (Joseph form, cv_filter.h), and reweigh the modes by their
// measurement likelihoods. The published estimate is the moment-matched mix;
// an update's log_likelihood is the mixture's, log sum_j mu_j L_j.
// Value type: thread-compatible (copied when the tracker rolls back).

#include <vector>

#include "absl/status/statusor.h"
#include "server/tracking/cv_filter.h"

namespace tether::tracking {

struct MotionMode {
  double accel_psd = 0.3;    // q [m^2/s^3]
  double mean_sojourn_s = 0; // expected time in the mode before switching (0 = never leaves)
  // A standing mode (CvFilter::PredictStanding): zero velocity, the position
  // a random walk of density standing_position_psd [m^2/s]; accel_psd unused.
  bool standing = false;
  double standing_position_psd = 0.0;
  // A standing mode whose sojourn is learnt from the person (> 0): the
  // hazard of starting to walk, 1 / sojourn, has a gamma prior worth this
  // many standing episodes of mean_sojourn_s, updated with the episodes the
  // filter has seen end and the time it has seen the person stand
  // (ImmFilter::sojourn_s). 0 = mean_sojourn_s, fixed.
  double sojourn_prior_episodes = 0.0;
  // A standing mode whose hazard of starting to walk falls with the time
  // stood (> 0): after long_stand_after_s in the current standing episode
  // the sojourn is long_stand_sojourn_s instead of mean_sojourn_s (people
  // who have stood a while tend to go on standing: stop durations are
  // heavy-tailed). 0 = the hazard is constant.
  double long_stand_after_s = 0.0;
  double long_stand_sojourn_s = 0.0;
  // A standing mode the walking modes switch back into out of the camera's
  // view (Predict with quiet_observable false) while the camera's last view
  // confirmed standing (kConfirmedStandingShare): a person seen standing who
  // may have started to walk behind an obstacle may as well have stopped
  // again. false = no switching into it there (what Predict says of every
  // quiet mode).
  bool reentered_out_of_view = false;
  // A quiet mode (every standing one, and a walking one with so small a
  // density that two ranges cannot tell it from walking across the line of
  // sight): only the camera can confirm it (see Predict's quiet_observable).
  bool needs_camera = false;
  bool quiet() const { return standing || needs_camera; }
};

class ImmFilter {
 public:
  // See UpdateRanges: the standing share above which the camera has
  // confirmed that a person stands.
  static constexpr double kConfirmedStandingShare = 0.5;

  ImmFilter() = default;
  // Modes (at least one) start with equal probability.
  ImmFilter(std::vector<MotionMode> modes, const Eigen::Vector2d& p, const Eigen::Matrix2d& cov_p,
            double velocity_sigma_mps);

  // `quiet_observable` = false: no switching into quiet modes over dt
  // (MotionMode::quiet(); their probability can only flow out), except into
  // a standing mode marked reentered_out_of_view while the camera's last
  // view confirmed standing (kConfirmedStandingShare). For a track
  // the camera does not see: two ranges from a short baseline cannot tell a
  // person standing, or walking a smooth line, from one walking across the
  // line of sight, so a walker last seen walking must not fade into a quiet
  // mode there; and a quiet walking mode (needs_camera) empties into the
  // other walking modes at once. Two quiet modes never switch into each
  // other (a person standing starts to walk before walking smoothly).
  void Predict(double dt_s, bool quiet_observable = true);
  // As CvFilter's; the gate applies to the mixed estimate's NIS.
  absl::StatusOr<UpdateResult> UpdatePosition(const Eigen::Vector2d& z, const Eigen::Matrix2d& R,
                                              double gate);
  // `reweigh` = false keeps the mode probabilities as the prediction left
  // them: for measurements blind to the difference between the modes (ranges
  // from a short baseline see a radial manoeuvre, not a tangential one).
  // `quiet_observable` = false leaves the quiet modes' total share as it
  // was (see Predict) and reweighs only the other modes among themselves;
  // except a standing mode the camera confirmed (its probability at the last
  // update with `quiet_observable` at least kConfirmedStandingShare): the
  // ranges weigh it like any mode, so they can tell a hidden person who keeps
  // standing from one who walks off, but never above the share the camera
  // last gave it (the ranges cannot tell standing from walking across the
  // line of sight; see Predict).
  absl::StatusOr<UpdateResult> UpdateRanges(const std::vector<Eigen::Vector2d>& anchors_O,
                                            const Eigen::VectorXd& ranges,
                                            const Eigen::MatrixXd& R, double gate,
                                            bool reweigh = true,
                                            RangeOrder order = RangeOrder::kFirst,
                                            bool quiet_observable = true,
                                            const std::vector<int>& anchor_ids = {});
  absl::StatusOr<double> PositionNis(const Eigen::Vector2d& z, const Eigen::Matrix2d& R) const;
  // The fix's NIS under the mode that explains it best (or the mix, if that
  // is lower), for the camera's association: a person who starts to walk
  // while the standing mode holds nearly all the weight is inside the
  // manoeuvring mode's gate before the mix's, and a gate on the mix alone
  // would shut out the very detections that move the weight.
  absl::StatusOr<double> BestModePositionNis(const Eigen::Vector2d& z,
                                             const Eigen::Matrix2d& R) const;
  absl::StatusOr<double> RangesNis(const std::vector<Eigen::Vector2d>& anchors_O,
                                   const Eigen::VectorXd& ranges, const Eigen::MatrixXd& R,
                                   RangeOrder order = RangeOrder::kFirst,
                                   const std::vector<int>& anchor_ids = {}) const;

  // Range biases (cv_filter.h), started and ended in every mode at once.
  void StartRangeBias(int anchor, double sigma_m, double bias_psd);
  void EndRangeBias(int anchor);
  unsigned active_biases() const;
  bool range_bias_active(int anchor) const {
    return anchor >= 0 && anchor < kMaxRangeBiases && (active_biases() >> anchor) & 1u;
  }
  // The mix's bias estimate and variance for anchor `anchor` (active).
  double range_bias(int anchor) const { return augmented_x_(4 + anchor); }
  double range_bias_variance(int anchor) const { return augmented_P_(4 + anchor, 4 + anchor); }

  // The same filter with every mode's position reflected across the line
  // through `point` with unit normal `normal`, velocities kept: the
  // hypothesis that the person is at the mirror image on the other side of
  // that line, moving as predicted (tracker.h, the UWB mirror).
  ImmFilter Reflected(const Eigen::Vector2d& point, const Eigen::Vector2d& normal) const;

  // The moment-matched mix of the modes.
  const Vector4& x() const { return x_; }
  const Matrix4& P() const { return P_; }
  Eigen::Vector2d position() const { return x_.head<2>(); }
  Eigen::Matrix2d position_cov() const { return P_.topLeftCorner<2, 2>(); }
  Eigen::Vector2d velocity() const { return x_.tail<2>(); }
  Eigen::Matrix2d velocity_cov() const { return P_.bottomRightCorner<2, 2>(); }
  const std::vector<double>& mode_probabilities() const { return mu_; }

  // The standing episodes the filter has seen (MotionMode::
  // sojourn_prior_episodes): one starts when the standing modes' share
  // reaches kStandingEpisodeStart and ends (is counted) when it falls below
  // kStandingEpisodeEnd, on updates that reweigh the modes; its time counts
  // as exposure from start to end. The learnt sojourn of standing mode j is
  // the posterior mean of 1 / hazard:
  //   (prior_episodes * mean_sojourn_s + exposure_s) / (prior_episodes + ended)
  // so a person who has stood long (now or before) is expected to go on
  // standing longer, one who stops briefly to walk on soon.
  static constexpr double kStandingEpisodeStart = 0.7;
  static constexpr double kStandingEpisodeEnd = 0.3;
  int standing_episodes_ended() const { return standing_episodes_ended_; }
  double standing_exposure_s() const { return standing_exposure_s_; }
  bool in_standing_episode() const { return in_standing_episode_; }
  // The mean sojourn Predict uses for mode j: its fixed one, or the learnt
  // one, or, late in a standing episode, long_stand_sojourn_s.
  double sojourn_s(size_t j) const;

 private:
  template <typename UpdateFn>
  absl::StatusOr<UpdateResult> UpdateModes(UpdateFn update, bool reweigh = true,
                                           bool quiet_observable = true);
  void Combine();
  // The standing modes' total in `mu` (mode probabilities in modes_' order).
  double StandingShare(const std::vector<double>& mu) const;
  // Whether the camera's last view (camera_mu_) confirmed standing.
  bool CameraConfirmedStanding() const;

  std::vector<MotionMode> modes_;
  std::vector<CvFilter> filters_;
  std::vector<double> mu_;
  // mu_ after the last update with quiet_observable (the camera's view).
  std::vector<double> camera_mu_;
  // Standing episodes (see sojourn_s).
  bool in_standing_episode_ = false;
  int standing_episodes_ended_ = 0;
  double standing_exposure_s_ = 0.0;
  double episode_elapsed_s_ = 0.0;  // time in the current standing episode
  Vector4 x_ = Vector4::Zero();
  Matrix4 P_ = Matrix4::Identity();
  // The mix with its range biases, while any is active.
  Vector8 augmented_x_ = Vector8::Zero();
  Matrix8 augmented_P_ = Matrix8::Zero();
};

}  // namespace tether::tracking
