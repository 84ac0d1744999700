#include "server/tracking/imm_filter.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "server/models/gaussian.h"

namespace tether::tracking {
namespace {

// A mode never falls below this probability, so it can take over again at
// once (the usual floor against numerical lock-out).
constexpr double kMinModeProbability = 1e-4;

// The moment-matched mix of filters with weights w: mean sum_i w_i x_i and
// covariance sum_i w_i (P_i + (x_i - x)(x_i - x)^T), of the motion state
// (N = 4) or of the state with the range biases (N = 8).
template <int N>
void MomentMatch(const std::vector<CvFilter>& filters, const std::vector<double>& w,
                 Eigen::Matrix<double, N, 1>* x, Eigen::Matrix<double, N, N>* P) {
  using Vector = Eigen::Matrix<double, N, 1>;
  using Matrix = Eigen::Matrix<double, N, N>;
  auto state = [&](size_t i) -> Vector {
    if constexpr (N == 4) {
      return filters[i].x();
    } else {
      return filters[i].augmented_x();
    }
  };
  auto cov = [&](size_t i) -> Matrix {
    if constexpr (N == 4) {
      return filters[i].P();
    } else {
      return filters[i].augmented_P();
    }
  };
  x->setZero();
  for (size_t i = 0; i < filters.size(); ++i) *x += w[i] * state(i);
  P->setZero();
  for (size_t i = 0; i < filters.size(); ++i) {
    const Vector d = state(i) - *x;
    *P += w[i] * (cov(i) + d * d.transpose());
  }
}

}  // namespace

ImmFilter::ImmFilter(std::vector<MotionMode> modes, const Eigen::Vector2d& p,
                     const Eigen::Matrix2d& cov_p, double velocity_sigma_mps)
    : modes_(std::move(modes)) {
  if (modes_.empty()) modes_.push_back(MotionMode());
  for (size_t i = 0; i < modes_.size(); ++i) filters_.emplace_back(p, cov_p, velocity_sigma_mps);
  mu_.assign(modes_.size(), 1.0 / static_cast<double>(modes_.size()));
  camera_mu_ = mu_;
  Combine();
}

void ImmFilter::Predict(double dt_s, bool quiet_observable) {
  const size_t n = modes_.size();
  if (n > 1 && dt_s > 0.0) {
    // Switching over dt: leave mode i with probability 1 - exp(-dt / sojourn),
    // spread evenly over the other modes (the other moving ones only when
    // the quiet ones are not observable).
    std::vector<std::vector<double>> pi(n, std::vector<double>(n, 0.0));
    const bool confirmed = !quiet_observable && CameraConfirmedStanding();
    for (size_t i = 0; i < n; ++i) {
      std::vector<size_t> targets;
      for (size_t j = 0; j < n; ++j) {
        // No switch between two quiet modes: a person standing starts to
        // walk, and one walking smoothly changes pace, before the other.
        if (j == i || (modes_[i].quiet() && modes_[j].quiet())) continue;
        if (quiet_observable || !modes_[j].quiet() ||
            (confirmed && modes_[j].standing && modes_[j].reentered_out_of_view)) {
          targets.push_back(j);
        }
      }
      const double sojourn = sojourn_s(i);
      double leave =
          sojourn > 0.0 && !targets.empty() ? 1.0 - std::exp(-dt_s / sojourn) : 0.0;
      // A walking mode that only the camera can confirm does not outlast it.
      if (!quiet_observable && modes_[i].needs_camera && !targets.empty()) leave = 1.0;
      pi[i][i] = 1.0 - leave;
      for (size_t j : targets) pi[i][j] = leave / static_cast<double>(targets.size());
    }
    // Mixing: c_j = sum_i pi_ij mu_i, mu_i|j = pi_ij mu_i / c_j.
    std::vector<double> c(n, 0.0);
    for (size_t j = 0; j < n; ++j) {
      for (size_t i = 0; i < n; ++i) c[j] += pi[i][j] * mu_[i];
    }
    std::vector<CvFilter> mixed;
    mixed.reserve(n);
    // All modes share the active range biases (Start/EndRangeBias).
    const unsigned biases = filters_[0].active_biases();
    for (size_t j = 0; j < n; ++j) {
      if (!(c[j] > 0.0)) {  // nothing flows into mode j: it keeps its state
        mixed.push_back(filters_[j]);
        continue;
      }
      std::vector<double> w(n);
      for (size_t i = 0; i < n; ++i) w[i] = pi[i][j] * mu_[i] / c[j];
      if (biases != 0) {
        Vector8 x0;
        Matrix8 P0;
        MomentMatch(filters_, w, &x0, &P0);
        mixed.push_back(CvFilter::FromAugmented(x0, P0, biases, filters_[0].bias_psd()));
      } else {
        Vector4 x0;
        Matrix4 P0;
        MomentMatch(filters_, w, &x0, &P0);
        mixed.push_back(CvFilter::FromState(x0, P0));
      }
    }
    filters_ = std::move(mixed);
    mu_ = c;
  }
  if (in_standing_episode_ && dt_s > 0.0) {
    standing_exposure_s_ += dt_s;
    episode_elapsed_s_ += dt_s;
  }
  for (size_t j = 0; j < n; ++j) {
    if (modes_[j].standing) {
      filters_[j].PredictStanding(dt_s, modes_[j].standing_position_psd);
    } else {
      filters_[j].Predict(dt_s, modes_[j].accel_psd);
    }
  }
  Combine();
}

template <typename UpdateFn>
absl::StatusOr<UpdateResult> ImmFilter::UpdateModes(UpdateFn update, bool reweigh,
                                                    bool quiet_observable) {
  const size_t n = modes_.size();
  std::vector<CvFilter> updated = filters_;
  std::vector<double> log_l(n, 0.0);
  for (size_t j = 0; j < n; ++j) {
    auto r = update(updated[j]);
    if (!r.ok()) return r.status();
    log_l[j] = r->log_likelihood;
  }
  filters_ = std::move(updated);
  // The mixture's likelihood, sum_j mu_j L_j, with the predicted mode
  // probabilities.
  const double top_l = *std::max_element(log_l.begin(), log_l.end());
  double mixture = 0.0;
  for (size_t j = 0; j < n; ++j) mixture += mu_[j] * std::exp(log_l[j] - top_l);
  if (n > 1 && reweigh) {
    std::vector<double> weigh = log_l;
    // Out of the camera's view, a standing share the camera confirmed is
    // weighed on its own likelihood and capped below (see UpdateRanges).
    bool standing_confirmed = false;
    if (!quiet_observable) {
      standing_confirmed = CameraConfirmedStanding();
      // The other quiet modes keep their share: each weighed by the other
      // modes' mean likelihood.
      const double top_w = *std::max_element(weigh.begin(), weigh.end());
      double moving_mu = 0.0, moving_l = 0.0;
      for (size_t j = 0; j < n; ++j) {
        if (modes_[j].quiet()) continue;
        moving_mu += mu_[j];
        moving_l += mu_[j] * std::exp(weigh[j] - top_w);
      }
      if (moving_mu > 0.0 && moving_l > 0.0) {
        for (size_t j = 0; j < n; ++j) {
          if (modes_[j].quiet() && !(standing_confirmed && modes_[j].standing)) {
            weigh[j] = top_w + std::log(moving_l / moving_mu);
          }
        }
      }
    }
    const double top = *std::max_element(weigh.begin(), weigh.end());
    double sum = 0.0;
    for (size_t j = 0; j < n; ++j) {
      mu_[j] *= std::exp(weigh[j] - top);
      sum += mu_[j];
    }
    for (double& m : mu_) m = std::max(m / sum, kMinModeProbability);
    sum = 0.0;
    for (double m : mu_) sum += m;
    for (double& m : mu_) m /= sum;
    if (standing_confirmed) {
      // What the cap takes from a standing mode goes to the walking modes
      // (not quiet), in proportion.
      double excess = 0.0, moving = 0.0;
      for (size_t j = 0; j < n; ++j) {
        if (modes_[j].standing && mu_[j] > camera_mu_[j]) {
          excess += mu_[j] - camera_mu_[j];
          mu_[j] = camera_mu_[j];
        } else if (!modes_[j].quiet()) {
          moving += mu_[j];
        }
      }
      if (excess > 0.0 && moving > 0.0) {
        for (size_t j = 0; j < n; ++j) {
          if (!modes_[j].quiet()) mu_[j] *= 1.0 + excess / moving;
        }
      }
    }
  }
  if (quiet_observable) camera_mu_ = mu_;
  if (n > 1 && reweigh) {
    const double standing = StandingShare(mu_);
    if (!in_standing_episode_ && standing >= kStandingEpisodeStart) {
      in_standing_episode_ = true;
      episode_elapsed_s_ = 0.0;
    } else if (in_standing_episode_ && standing < kStandingEpisodeEnd) {
      in_standing_episode_ = false;
      ++standing_episodes_ended_;
    }
  }
  Combine();
  UpdateResult result;
  result.applied = true;
  result.log_likelihood = top_l + std::log(mixture);
  return result;
}

absl::StatusOr<UpdateResult> ImmFilter::UpdatePosition(const Eigen::Vector2d& z,
                                                       const Eigen::Matrix2d& R, double gate) {
  auto nis = PositionNis(z, R);
  if (!nis.ok()) return nis.status();
  if (!(*nis <= gate)) return UpdateResult{*nis, 2, 0.0, false};
  auto r = UpdateModes([&](CvFilter& f) {
    return f.UpdatePosition(z, R, std::numeric_limits<double>::infinity());
  });
  if (r.ok()) {
    r->nis = *nis;
    r->dof = 2;
  }
  return r;
}

absl::StatusOr<UpdateResult> ImmFilter::UpdateRanges(const std::vector<Eigen::Vector2d>& anchors_O,
                                                     const Eigen::VectorXd& ranges,
                                                     const Eigen::MatrixXd& R, double gate,
                                                     bool reweigh, RangeOrder order,
                                                     bool quiet_observable,
                                                     const std::vector<int>& anchor_ids) {
  auto nis = RangesNis(anchors_O, ranges, R, order, anchor_ids);
  if (!nis.ok()) return nis.status();
  const int dof = static_cast<int>(ranges.size());
  if (!(*nis <= gate)) return UpdateResult{*nis, dof, 0.0, false};
  auto r = UpdateModes(
      [&](CvFilter& f) {
        return f.UpdateRanges(anchors_O, ranges, R, std::numeric_limits<double>::infinity(),
                              order, anchor_ids);
      },
      reweigh, quiet_observable);
  if (r.ok()) {
    r->nis = *nis;
    r->dof = dof;
  }
  return r;
}

absl::StatusOr<double> ImmFilter::PositionNis(const Eigen::Vector2d& z,
                                              const Eigen::Matrix2d& R) const {
  return CvFilter::FromState(x_, P_).PositionNis(z, R);
}

absl::StatusOr<double> ImmFilter::BestModePositionNis(const Eigen::Vector2d& z,
                                                      const Eigen::Matrix2d& R) const {
  absl::StatusOr<double> best = PositionNis(z, R);
  if (!best.ok()) return best;
  for (const CvFilter& f : filters_) {
    absl::StatusOr<double> nis = f.PositionNis(z, R);
    if (nis.ok()) best = std::min(*best, *nis);
  }
  return best;
}

absl::StatusOr<double> ImmFilter::RangesNis(const std::vector<Eigen::Vector2d>& anchors_O,
                                            const Eigen::VectorXd& ranges,
                                            const Eigen::MatrixXd& R, RangeOrder order,
                                            const std::vector<int>& anchor_ids) const {
  const unsigned biases = filters_.empty() ? 0u : filters_[0].active_biases();
  if (biases != 0) {
    return CvFilter::FromAugmented(augmented_x_, augmented_P_, biases, filters_[0].bias_psd())
        .RangesNis(anchors_O, ranges, R, order, anchor_ids);
  }
  return CvFilter::FromState(x_, P_).RangesNis(anchors_O, ranges, R, order);
}

void ImmFilter::StartRangeBias(int anchor, double sigma_m, double bias_psd) {
  for (CvFilter& f : filters_) f.StartRangeBias(anchor, sigma_m, bias_psd);
  Combine();
}

void ImmFilter::EndRangeBias(int anchor) {
  for (CvFilter& f : filters_) f.EndRangeBias(anchor);
  Combine();
}

unsigned ImmFilter::active_biases() const {
  return filters_.empty() ? 0u : filters_[0].active_biases();
}

double ImmFilter::StandingShare(const std::vector<double>& mu) const {
  double share = 0.0;
  for (size_t j = 0; j < modes_.size() && j < mu.size(); ++j) {
    if (modes_[j].standing) share += mu[j];
  }
  return share;
}

bool ImmFilter::CameraConfirmedStanding() const {
  return camera_mu_.size() == modes_.size() && StandingShare(camera_mu_) >= kConfirmedStandingShare;
}

double ImmFilter::sojourn_s(size_t j) const {
  const MotionMode& m = modes_[j];
  if (m.standing && m.long_stand_after_s > 0.0 && in_standing_episode_ &&
      episode_elapsed_s_ >= m.long_stand_after_s) {
    return m.long_stand_sojourn_s;
  }
  if (!m.standing || !(m.sojourn_prior_episodes > 0.0)) return m.mean_sojourn_s;
  return (m.sojourn_prior_episodes * m.mean_sojourn_s + standing_exposure_s_) /
         (m.sojourn_prior_episodes + static_cast<double>(standing_episodes_ended_));
}

ImmFilter ImmFilter::Reflected(const Eigen::Vector2d& point, const Eigen::Vector2d& normal) const {
  const Eigen::Vector2d n = normal.normalized();
  const Eigen::Matrix2d M = Eigen::Matrix2d::Identity() - 2.0 * n * n.transpose();
  // Positions reflected; velocities and range biases kept (a range is the
  // same from both mirror images).
  Matrix8 T = Matrix8::Identity();
  T.topLeftCorner<2, 2>() = M;
  Vector8 offset = Vector8::Zero();
  offset.head<2>() = 2.0 * n * n.dot(point);  // p' = M p + 2 n n^T point
  ImmFilter out = *this;
  for (CvFilter& f : out.filters_) {
    if (f.active_biases() != 0) {
      f = CvFilter::FromAugmented(T * f.augmented_x() + offset,
                                  T * f.augmented_P() * T.transpose(), f.active_biases(),
                                  f.bias_psd());
    } else {
      const Matrix4 T4 = T.topLeftCorner<4, 4>();
      f = CvFilter::FromState(T4 * f.x() + offset.head<4>(), T4 * f.P() * T4.transpose());
    }
  }
  out.Combine();
  return out;
}

void ImmFilter::Combine() {
  MomentMatch(filters_, mu_, &x_, &P_);
  P_ = models::SymmetricPart(P_);
  if (active_biases() == 0) return;
  MomentMatch(filters_, mu_, &augmented_x_, &augmented_P_);
  augmented_P_ = models::SymmetricPart(augmented_P_);
}

}  // namespace tether::tracking
