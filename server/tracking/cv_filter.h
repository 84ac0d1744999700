#pragma once
// Constant-velocity Kalman filter for one person on the floor, in the
// odometry frame O.
//
// State x = [p_x, p_y, v_x, v_y] (m, m/s). Process model: white acceleration
// with spectral density q [m^2/s^3] on each axis:
//   F = [I dt I; 0 I],  Q = q [dt^3/3 I, dt^2/2 I; dt^2/2 I, dt I].
// Measurements:
//   - a position fix z (camera person fix, or the UWB closed form) with
//     covariance R: H = [I 0];
//   - UWB ranges to anchors a_i (their positions in O at capture time):
//     h_i(x) = |p - a_i|, linearised at the prediction (EKF),
//     H_i = [(p - a_i)^T / |p - a_i|, 0, 0];
//     to second order (RangeOrder::kSecond, the Gaussian second-order filter)
//     the range's bend across the line of sight enters too: with the Hessian
//     G_i = (I - u_i u_i^T) / r_i of |p - a_i| at the prediction,
//     E[h_i] = r_i + tr(G_i P_pp) / 2 and the innovation covariance gains
//     tr(G_i P_pp G_j P_pp) / 2. It matters where the position is uncertain
//     across the ray (UWB alone): there a first-order update reads the bend as
//     a radial error and grows too confident.
//   - range biases (decisions/0016): while anchor i's ranges are flagged as
//     obstructed, its range carries an unknown additive bias b_i (the
//     episode's NLOS excess beyond the mean CorrectRange removed), estimated
//     with the motion: the state grows to [p, v, b] with b_i ~ N(0, sigma^2)
//     uncorrelated at the episode's start, a random walk of density
//     bias_psd [m^2/s] after, h_i(x) = |p - a_i| + b_i. A range flagged for
//     seconds is one bias draw plus noise, not independent errors: as a
//     state the bias is paid for once, and it is learnt from the position the
//     filter had when the episode began. The episode's end marginalises b_i
//     out (its row and column are dropped). Without an active bias the
//     filter is the 4-state one, operation for operation.
// Every update is in Joseph form, P = (I - K H) P (I - K H)^T + K R K^T, and
// symmetrised, so P stays symmetric positive semi-definite.
// Value type: thread-compatible.

#include <vector>

#include "Eigen/Core"
#include "absl/status/statusor.h"

namespace tether::tracking {

using Vector4 = Eigen::Matrix<double, 4, 1>;
using Matrix4 = Eigen::Matrix<double, 4, 4>;
// The state with the range biases: [p_x, p_y, v_x, v_y, b_0 .. b_3].
using Vector8 = Eigen::Matrix<double, 8, 1>;
using Matrix8 = Eigen::Matrix<double, 8, 8>;
inline constexpr int kMaxRangeBiases = 4;

enum class RangeOrder { kFirst, kSecond };

struct UpdateResult {
  double nis = 0.0;  // normalised innovation squared, chi-square with `dof` if consistent
  int dof = 0;
  // log N(innovation; 0, S): the measurement's likelihood under this filter
  // (an interacting-multiple-model mix weighs its modes by it).
  double log_likelihood = 0.0;
  bool applied = false;  // false when gated out
};

class CvFilter {
 public:
  CvFilter() = default;
  CvFilter(const Eigen::Vector2d& p, const Eigen::Matrix2d& cov_p, double velocity_sigma_mps);
  // A filter with this state and covariance (P symmetric PSD).
  static CvFilter FromState(const Vector4& x, const Matrix4& P);
  // The same with range biases: the slots set in `active_biases` (bit i for
  // anchor i) are taken from x and P, the others zeroed.
  static CvFilter FromAugmented(const Vector8& x, const Matrix8& P, unsigned active_biases,
                                double bias_psd);

  // Starts a range bias for anchor `anchor` (0 .. kMaxRangeBiases - 1):
  // b = 0 with standard deviation sigma_m, uncorrelated with the rest, then
  // a random walk of density bias_psd [m^2/s] (shared by all biases). An
  // active bias is left as it is.
  void StartRangeBias(int anchor, double sigma_m, double bias_psd);
  // Ends it: b_anchor is marginalised out.
  void EndRangeBias(int anchor);

  // Propagates by dt >= 0 seconds.
  void Predict(double dt_s, double accel_psd);
  // Propagates by dt >= 0 seconds as a person standing still: the velocity
  // is zero (mean and covariance), the position a random walk with density
  // position_psd [m^2/s] (postural sway, shifting weight):
  //   F = [I 0; 0 0],  Q = [position_psd dt I, 0; 0, 0].
  void PredictStanding(double dt_s, double position_psd);

  // Position update. Skipped (applied = false) when the innovation's NIS
  // exceeds `gate` (pass infinity to disable). Errors on a non-PD covariance.
  absl::StatusOr<UpdateResult> UpdatePosition(const Eigen::Vector2d& z, const Eigen::Matrix2d& R,
                                              double gate);

  // EKF range update on N ranges (N = ranges.size(), 1..4): anchors in O,
  // ranges and their covariance R (N x N, to include the correlated anchor
  // spacing uncertainty). Error when the prediction sits on an anchor.
  // `anchor_ids` (empty, or one per range) names each range's anchor: the
  // range of an anchor with an active bias is modelled as |p - a| + b.
  absl::StatusOr<UpdateResult> UpdateRanges(const std::vector<Eigen::Vector2d>& anchors_O,
                                            const Eigen::VectorXd& ranges,
                                            const Eigen::MatrixXd& R, double gate,
                                            RangeOrder order = RangeOrder::kFirst,
                                            const std::vector<int>& anchor_ids = {});

  // EKF update on the mean of ranges to several anchors, (1/N) sum |p - a_i|,
  // with variance `variance`: the range information without the bearing
  // information of their differences (used near the anchor baseline, where
  // the difference saturates and its linearisation is biased).
  absl::StatusOr<UpdateResult> UpdateMeanRange(const std::vector<Eigen::Vector2d>& anchors_O,
                                               double mean_range, double variance, double gate);

  // NIS of a position fix or of ranges without updating (for association).
  absl::StatusOr<double> PositionNis(const Eigen::Vector2d& z, const Eigen::Matrix2d& R) const;
  absl::StatusOr<double> RangesNis(const std::vector<Eigen::Vector2d>& anchors_O,
                                   const Eigen::VectorXd& ranges, const Eigen::MatrixXd& R,
                                   RangeOrder order = RangeOrder::kFirst,
                                   const std::vector<int>& anchor_ids = {}) const;

  // Bit i set: anchor i's range bias is active.
  unsigned active_biases() const { return active_biases_; }
  bool range_bias_active(int anchor) const {
    return anchor >= 0 && anchor < kMaxRangeBiases && (active_biases_ >> anchor) & 1u;
  }
  double range_bias(int anchor) const { return b_(anchor); }
  double range_bias_variance(int anchor) const { return Pbb_(anchor, anchor); }
  double bias_psd() const { return bias_psd_; }
  Vector8 augmented_x() const;
  Matrix8 augmented_P() const;

  const Vector4& x() const { return x_; }
  const Matrix4& P() const { return P_; }
  Eigen::Vector2d position() const { return x_.head<2>(); }
  Eigen::Matrix2d position_cov() const { return P_.topLeftCorner<2, 2>(); }
  Eigen::Vector2d velocity() const { return x_.tail<2>(); }
  Eigen::Matrix2d velocity_cov() const { return P_.bottomRightCorner<2, 2>(); }

 private:
  // Generic Joseph-form update with measurement Jacobian H (m x 4) on the
  // motion state and Hb (m x kMaxRangeBiases, or empty: zero) on the biases.
  // Without an active bias it runs UpdateMotion on fixed-size matrices.
  absl::StatusOr<UpdateResult> Update(const Eigen::VectorXd& innovation, const Eigen::MatrixXd& H,
                                      const Eigen::MatrixXd& R, double gate,
                                      const Eigen::MatrixXd& Hb = Eigen::MatrixXd());
  // The Joseph-form update of the motion state alone (no bias active) with M
  // measurements: fixed-size matrices for M = 1..4 (the tracker's hot path:
  // a position fix, or the ranges to 1-4 anchors), Eigen::Dynamic otherwise.
  template <int M>
  absl::StatusOr<UpdateResult> UpdateMotion(const Eigen::Matrix<double, M, 1>& innovation,
                                            const Eigen::Matrix<double, M, 4>& H,
                                            const Eigen::Matrix<double, M, M>& R, double gate);
  // The range model at this state: innovation, Jacobians, extra covariance.
  absl::Status RangeModel(const std::vector<Eigen::Vector2d>& anchors,
                          const Eigen::VectorXd& ranges, RangeOrder order,
                          const std::vector<int>& anchor_ids, Eigen::VectorXd* innovation,
                          Eigen::MatrixXd* H, Eigen::MatrixXd* Hb,
                          Eigen::MatrixXd* R_extra) const;
  void SetAugmented(const Vector8& x, const Matrix8& P);
  // The biases' part of a prediction whose motion transition was F.
  void PredictBiases(const Matrix4& F, double dt_s);

  Vector4 x_ = Vector4::Zero();
  Matrix4 P_ = Matrix4::Identity();
  // Range biases (zero while inactive): mean, cross-covariance with the
  // motion state, covariance.
  unsigned active_biases_ = 0;
  double bias_psd_ = 0.0;
  Vector4 b_ = Vector4::Zero();
  Matrix4 Pxb_ = Matrix4::Zero();
  Matrix4 Pbb_ = Matrix4::Zero();
};

}  // namespace tether::tracking
