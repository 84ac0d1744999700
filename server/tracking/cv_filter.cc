#include "server/tracking/cv_filter.h"

#include <cmath>

#include "Eigen/Cholesky"
#include "absl/strings/str_cat.h"
#include "server/models/gaussian.h"

namespace tether::tracking {

CvFilter::CvFilter(const Eigen::Vector2d& p, const Eigen::Matrix2d& cov_p,
                   double velocity_sigma_mps) {
  x_.head<2>() = p;
  x_.tail<2>().setZero();
  P_.setZero();
  P_.topLeftCorner<2, 2>() = cov_p;
  P_.bottomRightCorner<2, 2>() =
      Eigen::Matrix2d::Identity() * velocity_sigma_mps * velocity_sigma_mps;
}

void CvFilter::Predict(double dt_s, double accel_psd) {
  if (!(dt_s > 0)) return;
  Matrix4 F = Matrix4::Identity();
  F(0, 2) = F(1, 3) = dt_s;
  const double dt2 = dt_s * dt_s, dt3 = dt2 * dt_s;
  Matrix4 Q = Matrix4::Zero();
  Q(0, 0) = Q(1, 1) = accel_psd * dt3 / 3.0;
  Q(0, 2) = Q(2, 0) = Q(1, 3) = Q(3, 1) = accel_psd * dt2 / 2.0;
  Q(2, 2) = Q(3, 3) = accel_psd * dt_s;
  x_ = F * x_;
  // F P F^T by blocks (F = [I dt I; 0 I], P = [A B; B^T C]): A + dt (B + B^T)
  // + dt^2 C, B + dt C, C; a fraction of two full 4x4 products.
  const Eigen::Matrix2d A = P_.topLeftCorner<2, 2>(), B = P_.topRightCorner<2, 2>(),
                        C = P_.bottomRightCorner<2, 2>();
  const Eigen::Matrix2d B_new = B + dt_s * C;
  P_.topLeftCorner<2, 2>() = A + dt_s * (B + B.transpose()) + dt2 * C;
  P_.topRightCorner<2, 2>() = B_new;
  P_.bottomLeftCorner<2, 2>() = B_new.transpose();
  P_ += Q;
  P_ = models::SymmetricPart(P_);
  PredictBiases(F, dt_s);
}

void CvFilter::PredictStanding(double dt_s, double position_psd) {
  if (!(dt_s > 0)) return;
  x_.tail<2>().setZero();
  const Eigen::Matrix2d pp = P_.topLeftCorner<2, 2>();
  P_.setZero();
  P_.topLeftCorner<2, 2>() = pp + position_psd * dt_s * Eigen::Matrix2d::Identity();
  P_ = models::SymmetricPart(P_);
  Matrix4 F = Matrix4::Zero();
  F(0, 0) = F(1, 1) = 1.0;
  PredictBiases(F, dt_s);
}

void CvFilter::PredictBiases(const Matrix4& F, double dt_s) {
  if (active_biases_ == 0) return;
  // The biases are not moved by F: their cross-covariance is F P_xb, and each
  // active one walks.
  Pxb_ = F * Pxb_;
  for (int i = 0; i < kMaxRangeBiases; ++i) {
    if (range_bias_active(i)) Pbb_(i, i) += bias_psd_ * dt_s;
  }
}

void CvFilter::StartRangeBias(int anchor, double sigma_m, double bias_psd) {
  if (anchor < 0 || anchor >= kMaxRangeBiases || range_bias_active(anchor)) return;
  active_biases_ |= 1u << anchor;
  bias_psd_ = bias_psd;
  b_(anchor) = 0.0;
  Pxb_.col(anchor).setZero();
  Pbb_.row(anchor).setZero();
  Pbb_.col(anchor).setZero();
  Pbb_(anchor, anchor) = sigma_m * sigma_m;
}

void CvFilter::EndRangeBias(int anchor) {
  if (!range_bias_active(anchor)) return;
  active_biases_ &= ~(1u << anchor);
  b_(anchor) = 0.0;
  Pxb_.col(anchor).setZero();
  Pbb_.row(anchor).setZero();
  Pbb_.col(anchor).setZero();
}

Vector8 CvFilter::augmented_x() const {
  Vector8 x;
  x << x_, b_;
  return x;
}

Matrix8 CvFilter::augmented_P() const {
  Matrix8 P;
  P << P_, Pxb_, Pxb_.transpose(), Pbb_;
  return P;
}

void CvFilter::SetAugmented(const Vector8& x, const Matrix8& P) {
  const Matrix8 Ps = 0.5 * (P + P.transpose());
  x_ = x.head<4>();
  P_ = Ps.topLeftCorner<4, 4>();
  b_ = x.tail<4>();
  Pxb_ = Ps.topRightCorner<4, 4>();
  Pbb_ = Ps.bottomRightCorner<4, 4>();
  // Inactive slots stay exactly zero.
  for (int i = 0; i < kMaxRangeBiases; ++i) {
    if (range_bias_active(i)) continue;
    b_(i) = 0.0;
    Pxb_.col(i).setZero();
    Pbb_.row(i).setZero();
    Pbb_.col(i).setZero();
  }
}

CvFilter CvFilter::FromAugmented(const Vector8& x, const Matrix8& P, unsigned active_biases,
                                 double bias_psd) {
  CvFilter f;
  f.active_biases_ = active_biases & ((1u << kMaxRangeBiases) - 1u);
  f.bias_psd_ = bias_psd;
  f.SetAugmented(x, P);
  return f;
}

namespace {

// Factors S into `llt` and scores the innovation against it: NIS and
// log N(innovation; 0, S). An error when S is not positive definite.
template <typename VectorNu, typename MatrixS>
absl::StatusOr<UpdateResult> ScoreInnovation(const VectorNu& innovation, const MatrixS& S,
                                             Eigen::LLT<MatrixS>* llt) {
  llt->compute(S);
  if (llt->info() != Eigen::Success || !S.allFinite()) {
    return absl::InvalidArgumentError("innovation covariance is not positive definite");
  }
  UpdateResult result;
  result.dof = static_cast<int>(innovation.size());
  result.nis = innovation.dot(llt->solve(innovation));
  // log det S = 2 sum log L_ii; the factor's diagonal, read in place.
  const double log_det = 2.0 * llt->matrixLLT().diagonal().array().log().sum();
  constexpr double kLog2Pi = 1.8378770664093453;
  result.log_likelihood =
      -0.5 * (result.nis + log_det + static_cast<double>(result.dof) * kLog2Pi);
  return result;
}

}  // namespace

template <int M>
absl::StatusOr<UpdateResult> CvFilter::UpdateMotion(const Eigen::Matrix<double, M, 1>& innovation,
                                                    const Eigen::Matrix<double, M, 4>& H,
                                                    const Eigen::Matrix<double, M, M>& R,
                                                    double gate) {
  using MatrixM = Eigen::Matrix<double, M, M>;
  Eigen::LLT<MatrixM> llt;
  absl::StatusOr<UpdateResult> scored =
      ScoreInnovation(innovation, MatrixM(H * P_ * H.transpose() + R), &llt);
  if (!scored.ok() || !(scored->nis <= gate)) return scored;  // gated (also catches NaN)
  UpdateResult result = *scored;
  // K = P H^T S^-1, from S K^T = H P (S symmetric); column by column, as
  // Eigen's solve for a matrix right-hand side is its general blocked one.
  Eigen::Matrix<double, M, 4> Kt = H * P_;
  for (int c = 0; c < 4; ++c) Kt.col(c) = llt.solve(Kt.col(c));
  const Eigen::Matrix<double, 4, M> K = Kt.transpose();
  x_ += K * innovation;
  const Matrix4 I_KH = Matrix4::Identity() - K * H;
  P_ = I_KH * P_ * I_KH.transpose() + K * R * K.transpose();
  P_ = models::SymmetricPart(P_);
  result.applied = true;
  return result;
}

absl::StatusOr<UpdateResult> CvFilter::Update(const Eigen::VectorXd& innovation,
                                              const Eigen::MatrixXd& H, const Eigen::MatrixXd& R,
                                              double gate, const Eigen::MatrixXd& Hb) {
  if (active_biases_ == 0) {
    switch (innovation.size()) {
      case 1: return UpdateMotion<1>(innovation, H, R, gate);
      case 2: return UpdateMotion<2>(innovation, H, R, gate);
      case 3: return UpdateMotion<3>(innovation, H, R, gate);
      case 4: return UpdateMotion<4>(innovation, H, R, gate);
      default: return UpdateMotion<Eigen::Dynamic>(innovation, H, R, gate);
    }
  }
  // A range bias is active: the update runs on the augmented state.
  Eigen::MatrixXd Ha = Eigen::MatrixXd::Zero(H.rows(), 8);
  Ha.leftCols(4) = H;
  if (Hb.size() != 0) Ha.rightCols(kMaxRangeBiases) = Hb;
  const Matrix8 Pa = augmented_P();
  Eigen::LLT<Eigen::MatrixXd> llt;
  absl::StatusOr<UpdateResult> scored =
      ScoreInnovation(innovation, Eigen::MatrixXd(Ha * Pa * Ha.transpose() + R), &llt);
  if (!scored.ok() || !(scored->nis <= gate)) return scored;  // gated (also catches NaN)
  UpdateResult result = *scored;
  const Eigen::MatrixXd K = llt.solve(Ha * Pa).transpose();
  const Vector8 xa = augmented_x() + K * innovation;
  const Matrix8 I_KH = Matrix8::Identity() - K * Ha;
  SetAugmented(xa, I_KH * Pa * I_KH.transpose() + K * R * K.transpose());
  result.applied = true;
  return result;
}

CvFilter CvFilter::FromState(const Vector4& x, const Matrix4& P) {
  CvFilter f;
  f.x_ = x;
  f.P_ = 0.5 * (P + P.transpose());
  return f;
}

absl::StatusOr<UpdateResult> CvFilter::UpdatePosition(const Eigen::Vector2d& z,
                                                      const Eigen::Matrix2d& R, double gate) {
  Eigen::Matrix<double, 2, 4> H = Eigen::Matrix<double, 2, 4>::Zero();
  H(0, 0) = H(1, 1) = 1.0;
  if (active_biases_ == 0) return UpdateMotion<2>(z - position(), H, R, gate);
  return Update(z - position(), H, R, gate);
}

absl::StatusOr<double> CvFilter::PositionNis(const Eigen::Vector2d& z,
                                             const Eigen::Matrix2d& R) const {
  const Eigen::Matrix2d S = position_cov() + R;
  Eigen::LLT<Eigen::Matrix2d> llt(S);
  if (llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("innovation covariance is not positive definite");
  }
  const Eigen::Vector2d nu = z - position();
  return nu.dot(llt.solve(nu));
}

// Range innovation, Jacobians and (second order) the innovation covariance's
// extra term at the current state.
absl::Status CvFilter::RangeModel(const std::vector<Eigen::Vector2d>& anchors,
                                  const Eigen::VectorXd& ranges, RangeOrder order,
                                  const std::vector<int>& anchor_ids,
                                  Eigen::VectorXd* innovation, Eigen::MatrixXd* H,
                                  Eigen::MatrixXd* Hb, Eigen::MatrixXd* R_extra) const {
  const int n = static_cast<int>(anchors.size());
  if (n == 0 || ranges.size() != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("ranges: ", ranges.size(), " ranges for ", n, " anchors"));
  }
  if (!anchor_ids.empty() && static_cast<int>(anchor_ids.size()) != n) {
    return absl::InvalidArgumentError(
        absl::StrCat("ranges: ", anchor_ids.size(), " anchor ids for ", n, " ranges"));
  }
  innovation->resize(n);
  *H = Eigen::MatrixXd::Zero(n, 4);
  *Hb = Eigen::MatrixXd();
  if (active_biases_ != 0) *Hb = Eigen::MatrixXd::Zero(n, kMaxRangeBiases);
  *R_extra = Eigen::MatrixXd::Zero(n, n);
  const Eigen::Matrix2d Ppp = P_.topLeftCorner<2, 2>();
  std::vector<Eigen::Matrix2d> GP(n);  // G_i P_pp
  for (int i = 0; i < n; ++i) {
    const Eigen::Vector2d d = x_.head<2>() - anchors[i];
    const double r = d.norm();
    if (!(r > 1e-6)) return absl::InvalidArgumentError("prediction sits on an anchor");
    const Eigen::Vector2d u = d / r;
    double predicted = r;
    if (order == RangeOrder::kSecond) {
      GP[i] = (Eigen::Matrix2d::Identity() - u * u.transpose()) * Ppp / r;
      predicted += 0.5 * GP[i].trace();
    }
    if (!anchor_ids.empty() && range_bias_active(anchor_ids[i])) {
      predicted += b_(anchor_ids[i]);
      (*Hb)(i, anchor_ids[i]) = 1.0;
    }
    (*innovation)(i) = ranges(i) - predicted;
    H->block<1, 2>(i, 0) = u.transpose();
  }
  if (order == RangeOrder::kSecond) {
    for (int i = 0; i < n; ++i) {
      for (int j = 0; j < n; ++j) (*R_extra)(i, j) = 0.5 * (GP[i] * GP[j]).trace();
    }
  }
  return absl::OkStatus();
}

absl::StatusOr<UpdateResult> CvFilter::UpdateRanges(const std::vector<Eigen::Vector2d>& anchors_O,
                                                    const Eigen::VectorXd& ranges,
                                                    const Eigen::MatrixXd& R, double gate,
                                                    RangeOrder order,
                                                    const std::vector<int>& anchor_ids) {
  if (R.rows() != ranges.size() || R.cols() != ranges.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ranges: covariance is ", R.rows(), "x",
                                                   R.cols(), " for ", ranges.size(), " ranges"));
  }
  Eigen::VectorXd nu;
  Eigen::MatrixXd H, Hb, R_extra;
  absl::Status s = RangeModel(anchors_O, ranges, order, anchor_ids, &nu, &H, &Hb, &R_extra);
  if (!s.ok()) return s;
  return Update(nu, H, R + R_extra, gate, Hb);
}

absl::StatusOr<UpdateResult> CvFilter::UpdateMeanRange(
    const std::vector<Eigen::Vector2d>& anchors_O, double mean_range, double variance,
    double gate) {
  if (anchors_O.empty()) return absl::InvalidArgumentError("ranges: no anchors");
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(1, 4);
  double h = 0.0;
  for (const Eigen::Vector2d& a : anchors_O) {
    const Eigen::Vector2d d = position() - a;
    const double r = d.norm();
    if (!(r > 1e-6)) return absl::InvalidArgumentError("prediction sits on an anchor");
    h += r / anchors_O.size();
    H.block<1, 2>(0, 0) += d.transpose() / (r * anchors_O.size());
  }
  Eigen::VectorXd nu(1);
  nu(0) = mean_range - h;
  Eigen::MatrixXd R(1, 1);
  R(0, 0) = variance;
  return Update(nu, H, R, gate);
}

absl::StatusOr<double> CvFilter::RangesNis(const std::vector<Eigen::Vector2d>& anchors_O,
                                           const Eigen::VectorXd& ranges,
                                           const Eigen::MatrixXd& R, RangeOrder order,
                                           const std::vector<int>& anchor_ids) const {
  if (R.rows() != ranges.size() || R.cols() != ranges.size()) {
    return absl::InvalidArgumentError(absl::StrCat("ranges: covariance is ", R.rows(), "x",
                                                   R.cols(), " for ", ranges.size(), " ranges"));
  }
  Eigen::VectorXd nu;
  Eigen::MatrixXd H, Hb, R_extra;
  absl::Status s = RangeModel(anchors_O, ranges, order, anchor_ids, &nu, &H, &Hb, &R_extra);
  if (!s.ok()) return s;
  Eigen::MatrixXd S = H * P_ * H.transpose() + R + R_extra;
  if (Hb.size() != 0) {
    S += H * Pxb_ * Hb.transpose() + Hb * Pxb_.transpose() * H.transpose() +
         Hb * Pbb_ * Hb.transpose();
  }
  Eigen::LLT<Eigen::MatrixXd> llt(S);
  if (llt.info() != Eigen::Success) {
    return absl::InvalidArgumentError("innovation covariance is not positive definite");
  }
  return nu.dot(llt.solve(nu));
}

}  // namespace tether::tracking
