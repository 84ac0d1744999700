// UWB tag position from ranges to anchors on the robot (Luchetti et al. 2021,
// section 4.1, eq. 2-10). Derivations: docs/models.md.
//
// Two anchors. Baseline frame: origin at the midpoint m of the anchors, unit
// vector e from the master (anchors[1], range d2) to the generic anchor
// (anchors[0], range d1), n = e rotated +90 deg. The generic anchor sits at
// s = +d3/2, the master at s = -d3/2, and the tag at p = m + s e +/- t n with
//   s = (d2^2 - d1^2) / (2 d3)                                            (eq. 4)
//   t = 1/2 sqrt(Q),  Q = 2(d1^2 + d2^2) - d3^2 - (d1^2 - d2^2)^2 / d3^2   (eq. 5)
// Q is evaluated in the factored (Heron) form
//   Q = (d1 + d2 - d3)(d1 + d2 + d3)(d3 - d1 + d2)(d3 + d1 - d2) / d3^2,
// which is exact where the expanded form cancels catastrophically (near the
// baseline) and whose sign says which triangle inequality fails.
// Noise: ranges (d1, d2, d3) independent, C_d = diag(s1^2, s2^2, s3^2) (eq. 7);
// C_st = J_st_d C_d J_st_d^T (eq. 6), C_R = Rot C_st Rot^T with Rot = [e n]
// (the mirror solution uses [e -n]). Near the baseline (t -> 0) the t-row of
// J_st_d grows as 1/t; SolveTwoAnchors regularises the t-variance and the
// s-t covariance so that they match the exact second moments at t = 0.
//
// Three or more anchors: weighted Gauss-Newton (Levenberg-Marquardt damped) on
// r_i = (|p - a_i| - d_i) / sigma_i, covariance (J^T J)^-1 of the whitened J.

#include "server/models/uwb.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "Eigen/Cholesky"
#include "Eigen/Eigenvalues"
#include "absl/strings/str_cat.h"

namespace tether::models {
namespace {

constexpr double kPi = 3.14159265358979323846;
// Anchors closer than this are the same point: no baseline to solve on.
constexpr double kMinBaselineM = 1e-6;

// s, Q and their exact partials with respect to (d1, d2, d3).
struct BaselineTerms {
  double s = 0.0;
  double q = 0.0;
  Eigen::RowVector3d ds_dd = Eigen::RowVector3d::Zero();
  Eigen::RowVector3d dq_dd = Eigen::RowVector3d::Zero();
};

BaselineTerms ComputeBaselineTerms(double d1, double d2, double d3) {
  BaselineTerms b;
  const double d3_2 = d3 * d3;
  const double a = d1 * d1 - d2 * d2;  // the paper's a2 / a6
  b.s = -a / (2.0 * d3);
  b.q = (d1 + d2 - d3) * (d1 + d2 + d3) * (d3 - d1 + d2) * (d3 + d1 - d2) / d3_2;
  b.ds_dd << -d1 / d3, d2 / d3, a / (2.0 * d3_2);
  b.dq_dd << 4.0 * d1 - 4.0 * d1 * a / d3_2,  //
      4.0 * d2 + 4.0 * d2 * a / d3_2,         //
      -2.0 * d3 + 2.0 * a * a / (d3_2 * d3);
  return b;
}

// n = e rotated +90 deg (counter-clockwise, from +x towards +y).
Eigen::Vector2d RotatePlus90(const Eigen::Vector2d& v) { return {-v.y(), v.x()}; }

// (a^4 + b^4)^(1/4) for a, b >= 0, scaled so that a^4 cannot overflow.
double QuarticBlend(double a, double b) {
  const double hi = std::max(a, b);
  if (!(hi > 0.0)) return 0.0;
  const double ratio = std::min(a, b) / hi;
  return hi * std::sqrt(std::sqrt(1.0 + ratio * ratio * ratio * ratio));
}

absl::Status CheckRange(double range_m, const char* what) {
  if (!std::isfinite(range_m)) {
    return absl::InvalidArgumentError(absl::StrCat(what, " is not finite: ", range_m));
  }
  if (range_m < 0.0) {
    return absl::InvalidArgumentError(absl::StrCat(what, " is negative: ", range_m, " m"));
  }
  if (range_m > kMaxUwbRangeM) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " is beyond ", kMaxUwbRangeM, " m: ", range_m, " m"));
  }
  return absl::OkStatus();
}

absl::Status CheckSigma(double sigma_m, const char* what) {
  if (!std::isfinite(sigma_m) || !(sigma_m > 0.0)) {
    return absl::InvalidArgumentError(
        absl::StrCat(what, " must be finite and positive, got ", sigma_m));
  }
  return absl::OkStatus();
}

bool IsObstructed(const ObstructionRule& rule, const RangeDiagnostics& diag) {
  const auto& fp = diag.first_path_power_dbm;
  const auto& rx = diag.rx_power_dbm;
  if (rule.max_power_gap_db && fp && rx && *rx - *fp > *rule.max_power_gap_db) return true;
  if (rule.min_first_path_power_dbm && fp && *fp < *rule.min_first_path_power_dbm) return true;
  if (rule.max_cir_rise_time_ns && diag.cir_rise_time_ns &&
      *diag.cir_rise_time_ns > *rule.max_cir_rise_time_ns) {
    return true;
  }
  return false;
}

// The fix is precise in range and poor in bearing: given the fix p at range r
// from the baseline midpoint m, the tag lies on (about) the same circle at a
// bearing off by delta ~ N(0, sigma_theta^2), sigma_theta = sigma_t / r with
// sigma_t the tangential standard deviation. Then, in the fix's radial and
// tangential directions,
//   tag - p = r (cos delta - 1) u_r + r sin delta u_t,
// and the radial part, which the linearisation drops, has the second moment
//   r^2 E[(1 - cos delta)^2] = r^2 (3/2 - 2 exp(-sigma_theta^2 / 2)
//                                   + exp(-2 sigma_theta^2) / 2)
// (E[cos k delta] = exp(-k^2 sigma_theta^2 / 2)), 3 sigma_t^4 / (4 r^2) for
// small sigma_theta; its cross moment with the tangential part is zero by
// symmetry. Added along u_r. For a fix 4 m away with a 1 m tangential sigma
// the bend alone puts the tag 12 cm inside the fix on average (r (1 -
// exp(-sigma_theta^2 / 2))), against a first-order radial sigma of a few cm.
void AddRangeCircleCurvature(const Eigen::Vector2d& m, Gaussian2* fix) {
  const Eigen::Vector2d d = fix->mean - m;
  const double r = d.norm();
  if (!(r > kMinBaselineM)) return;
  const Eigen::Vector2d u_r = d / r;
  const Eigen::Vector2d u_t = RotatePlus90(u_r);
  const double var_theta = u_t.dot(fix->cov * u_t) / (r * r);
  const double bend = r * r *
                      (1.5 - 2.0 * std::exp(-0.5 * var_theta) + 0.5 * std::exp(-2.0 * var_theta));
  if (!(bend > 0.0)) return;  // rounding at tiny var_theta
  fix->cov = SymmetricPart(fix->cov + bend * u_r * u_r.transpose());
}

}  // namespace

double RangeOffsetModel::Offset(double measured_m) const {
  if (!polynomial.empty()) {
    // Horner: c0 + d (c1 + d (c2 + ...)).
    double acc = 0.0;
    for (auto it = polynomial.rbegin(); it != polynomial.rend(); ++it) acc = acc * measured_m + *it;
    return acc;
  }
  if (table.empty()) return 0.0;
  if (measured_m <= table.front().first) return table.front().second;
  if (measured_m >= table.back().first) return table.back().second;
  // First knot strictly above the distance; its predecessor is at or below it.
  const auto hi = std::upper_bound(
      table.begin(), table.end(), measured_m,
      [](double d, const std::pair<double, double>& knot) { return d < knot.first; });
  const auto lo = hi - 1;
  const double span = hi->first - lo->first;
  if (!(span > 0.0)) return hi->second;  // duplicate knot: a step
  const double w = (measured_m - lo->first) / span;
  return (1.0 - w) * lo->second + w * hi->second;
}

UwbConfig UwbConfig::PaperDefault(double d3_m) {
  UwbConfig config;
  UwbAnchor generic;
  generic.id = "generic";
  generic.p_RA = Eigen::Vector2d(0.0, -0.5 * d3_m);
  generic.sigma_m = 0.05;
  UwbAnchor master;
  master.id = "master";
  master.p_RA = Eigen::Vector2d(0.0, 0.5 * d3_m);
  master.sigma_m = 0.05;
  config.anchors = {generic, master};
  config.baseline_sigma_m = 0.01;
  return config;
}

absl::StatusOr<CorrectedRange> CorrectRange(const UwbAnchor& anchor, const ObstructionRule& rule,
                                            const UwbRange& range) {
  if (absl::Status s = CheckRange(range.range_m, "UWB range"); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(s.message(), " (anchor '", anchor.id, "')"));
  }
  if (absl::Status s = CheckSigma(anchor.sigma_m, "anchor sigma_m"); !s.ok()) {
    return absl::InvalidArgumentError(absl::StrCat(s.message(), " (anchor '", anchor.id, "')"));
  }
  const double offset = anchor.offset.Offset(range.range_m);
  if (!std::isfinite(offset)) {
    return absl::InvalidArgumentError(absl::StrCat("offset model of anchor '", anchor.id,
                                                   "' is not finite at ", range.range_m, " m"));
  }
  CorrectedRange out;
  // A corrected range below zero is an offset model outside its calibrated
  // span (the paper calibrated from 1 m); a distance cannot be negative.
  out.range_m = std::max(0.0, range.range_m - offset);
  out.sigma_m = anchor.sigma_m;
  out.obstructed = IsObstructed(rule, range.diagnostics);
  if (out.obstructed) {
    switch (rule.policy) {
      case ObstructionPolicy::kDrop:
        out.dropped = true;
        break;
      case ObstructionPolicy::kInflate:
        if (!std::isfinite(rule.inflate_factor) || !(rule.inflate_factor >= 1.0)) {
          return absl::InvalidArgumentError(absl::StrCat(
              "obstruction inflate_factor must be finite and >= 1, got ", rule.inflate_factor));
        }
        if (!std::isfinite(rule.nlos_bias_m) || !(rule.nlos_bias_m >= 0.0)) {
          return absl::InvalidArgumentError(absl::StrCat(
              "obstruction nlos_bias_m must be finite and >= 0, got ", rule.nlos_bias_m));
        }
        out.sigma_m *= rule.inflate_factor;
        out.range_m = std::max(0.0, out.range_m - rule.nlos_bias_m);
        break;
    }
  }
  return out;
}

Eigen::Matrix<double, 2, 3> BaselineJacobian(double d1, double d2, double d3) {
  const BaselineTerms b = ComputeBaselineTerms(d1, d2, d3);
  Eigen::Matrix<double, 2, 3> J_st_d;
  J_st_d.row(0) = b.ds_dd;
  if (b.q > 0.0) {
    // t = sqrt(Q) / 2  =>  dt/dd = dQ/dd / (4 sqrt(Q)).
    J_st_d.row(1) = b.dq_dd / (4.0 * std::sqrt(b.q));
  } else {
    J_st_d.row(1).setConstant(std::numeric_limits<double>::quiet_NaN());
  }
  return J_st_d;
}

absl::StatusOr<TwoAnchorFix> SolveTwoAnchors(const UwbConfig& config, double d1_m, double d2_m,
                                             double sigma1_m, double sigma2_m) {
  if (config.anchors.size() < 2) {
    return absl::InvalidArgumentError(
        absl::StrCat("two-anchor fix needs two anchors, got ", config.anchors.size()));
  }
  const Eigen::Vector2d& a_generic = config.anchors[0].p_RA;
  const Eigen::Vector2d& a_master = config.anchors[1].p_RA;
  if (!a_generic.allFinite() || !a_master.allFinite()) {
    return absl::InvalidArgumentError("anchor position is not finite");
  }
  const Eigen::Vector2d baseline = a_generic - a_master;
  const double d3 = baseline.norm();
  if (!(d3 >= kMinBaselineM)) {
    return absl::InvalidArgumentError(absl::StrCat("zero baseline: anchors '", config.anchors[0].id,
                                                   "' and '", config.anchors[1].id, "' are ", d3,
                                                   " m apart"));
  }
  if (absl::Status s = CheckRange(d1_m, "range d1"); !s.ok()) return s;
  if (absl::Status s = CheckRange(d2_m, "range d2"); !s.ok()) return s;
  if (d1_m == 0.0 || d2_m == 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("zero range (d1 = ", d1_m, " m, d2 = ", d2_m, " m)"));
  }
  if (absl::Status s = CheckSigma(sigma1_m, "sigma1"); !s.ok()) return s;
  if (absl::Status s = CheckSigma(sigma2_m, "sigma2"); !s.ok()) return s;
  const double sigma3_m = config.baseline_sigma_m;
  if (!std::isfinite(sigma3_m) || sigma3_m < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("baseline_sigma_m must be finite and >= 0, got ", sigma3_m));
  }
  const double tolerance = config.infeasibility_tolerance_sigma;
  if (!std::isfinite(tolerance) || tolerance < 0.0) {
    return absl::InvalidArgumentError(
        absl::StrCat("infeasibility_tolerance_sigma must be finite and >= 0, got ", tolerance));
  }

  const BaselineTerms b = ComputeBaselineTerms(d1_m, d2_m, d3);
  const Eigen::Vector3d sigma_d(sigma1_m, sigma2_m, sigma3_m);
  // Linearised standard deviation of Q itself: Q is smooth through zero even
  // though t = sqrt(Q)/2 is not.
  const double sigma_q = b.dq_dd.transpose().cwiseProduct(sigma_d).norm();

  if (!std::isfinite(b.q) || !std::isfinite(sigma_q)) {
    return absl::InvalidArgumentError(
        absl::StrCat("ranges too large to represent (d1 = ", d1_m, " m, d2 = ", d2_m, " m)"));
  }
  double q = b.q;
  if (q < 0.0) {
    if (q >= -tolerance * sigma_q) {
      q = 0.0;  // within noise of tangent circles: the tag is on the baseline
    } else if (d1_m + d2_m < d3) {
      return absl::InvalidArgumentError(
          absl::StrCat("circles do not meet: d1 + d2 < d3 (", d1_m, " + ", d2_m, " < ", d3, " m)"));
    } else {
      return absl::InvalidArgumentError(absl::StrCat("circles do not meet: |d1 - d2| > d3 (|", d1_m,
                                                     " - ", d2_m, "| > ", d3, " m)"));
    }
  }
  const double t = 0.5 * std::sqrt(q);

  // Regularise the t-row, which grows as 1/t near the baseline (docs/models.md).
  // With Q ~ N(Q0, sigma_Q^2) (Q is smooth in d even where t = sqrt(Q)/2 is
  // not), the covariance should hold the second moments of the error about
  // the truth. At Q0 = 0, for Z ~ N(0, 1):
  //   E[t^2]        = sigma_Q E[Z; Z > 0] / 4 = sigma_Q / (4 sqrt(2 pi)),
  //   E[(s - s0) t] = Cov(s, Q) E[1 / (4 sqrt(Q)); Q > 0]                (Stein)
  //                 = Cov(s, Q) / (8 t_x),  t_x = sqrt(pi) 2^(1/4) / Gamma(1/4) sqrt(sigma_Q).
  // The linearised forms are sigma_Q^2 / (64 t^2) and Cov(s, Q) / (8 t).
  // t-row: t -> t_reg = (t^4 + t_f^4)^(1/4) with t_f = (2 pi)^(1/4) / 4 sqrt(sigma_Q)
  // (= 0.3958 sqrt(sigma_Q)) reproduces E[t^2] at t = 0 and changes sigma by
  // t_f^4 / (4 t^4) relative far away. Scaling the t-row keeps the
  // far-field correlation, which at endfire is |rho| ~ 0.99: the 95 % ellipse
  // is then a sliver that covers as little as 11 % of the errors. The exact
  // cross moment at t = 0 is t_f / t_x = 0.68 of the t-row-scaled one, so
  // inside the near zone (t < 2 t_f) the cross term is blended towards it with
  // a C1 weight that is exactly 0 beyond 2 t_f (far field untouched); coverage
  // near the baseline rises to ~80 %. |rho| only shrinks, so C stays PSD.
  static const double kTfGain = 0.25 * std::pow(2.0 * kPi, 0.25);
  static const double kTxGain = std::sqrt(kPi) * std::pow(2.0, 0.25) / std::tgamma(0.25);
  const double t_f = kTfGain * std::sqrt(sigma_q);
  const double t_reg = QuarticBlend(t, t_f);
  if (!(t_reg > 0.0)) {
    return absl::InvalidArgumentError("degenerate two-anchor geometry (t and sigma_Q are zero)");
  }
  const double u = t / t_f;  // sigma_Q > 0 whenever d1, d2 > 0, so t_f > 0
  const double near_weight = u < 2.0 ? (1.0 - 0.25 * u * u) * (1.0 - 0.25 * u * u) : 0.0;
  const double cross_scale = 1.0 - (1.0 - kTfGain / kTxGain) * near_weight;

  const Eigen::Vector3d var_d = sigma_d.cwiseAbs2();
  // s-row exact; dt/dd = dQ/dd / (4 sqrt(Q)) with sqrt(Q) = 2 t_reg.
  const double var_s = b.ds_dd.cwiseAbs2().dot(var_d);
  const double var_t = b.dq_dd.cwiseAbs2().dot(var_d) / (64.0 * t_reg * t_reg);
  const double cov_st = cross_scale * b.ds_dd.cwiseProduct(b.dq_dd).dot(var_d) / (8.0 * t_reg);
  Eigen::Matrix2d C_st;
  C_st << var_s, cov_st, cov_st, var_t;

  const Eigen::Vector2d e = baseline / d3;
  const Eigen::Vector2d n = RotatePlus90(e);
  const Eigen::Vector2d m = 0.5 * (a_generic + a_master);
  // Rotation from the baseline frame B (s, t) to R; the mirror solution flips
  // t, hence the sign of the t-row of J.
  Eigen::Matrix2d R_RB_front;
  R_RB_front << e, n;
  Eigen::Matrix2d R_RB_back;
  R_RB_back << e, -n;

  TwoAnchorFix fix;
  fix.front.mean = m + b.s * e + t * n;
  fix.front.cov = SymmetricPart(R_RB_front * C_st * R_RB_front.transpose());
  fix.back.mean = m + b.s * e - t * n;
  fix.back.cov = SymmetricPart(R_RB_back * C_st * R_RB_back.transpose());
  fix.near_baseline = t < 2.0 * t_f;
  if (config.range_circle_curvature) {
    AddRangeCircleCurvature(m, &fix.front);
    AddRangeCircleCurvature(m, &fix.back);
  }
  if (!fix.front.mean.allFinite() || !fix.front.cov.allFinite()) {
    // Only reachable with absurd magnitudes (squares overflowing).
    return absl::InvalidArgumentError(
        absl::StrCat("two-anchor fix not representable (d1 = ", d1_m, " m, d2 = ", d2_m, " m)"));
  }
  return fix;
}

absl::StatusOr<Gaussian2> SolveMultiAnchor(const std::vector<UwbAnchor>& anchors,
                                           const std::vector<CorrectedRange>& ranges,
                                           const std::optional<Eigen::Vector2d>& initial) {
  if (anchors.size() != ranges.size()) {
    return absl::InvalidArgumentError(absl::StrCat("multi-anchor fix: ", anchors.size(),
                                                   " anchors but ", ranges.size(), " ranges"));
  }
  // Usable (not dropped) ranges, whitened: residual (|p - a| - d) / sigma.
  std::vector<Eigen::Vector2d> a;
  std::vector<double> d;
  std::vector<double> w;  // 1 / sigma
  a.reserve(ranges.size());
  d.reserve(ranges.size());
  w.reserve(ranges.size());
  for (size_t i = 0; i < ranges.size(); ++i) {
    if (ranges[i].dropped) continue;
    if (!anchors[i].p_RA.allFinite()) {
      return absl::InvalidArgumentError(
          absl::StrCat("anchor '", anchors[i].id, "' position is not finite"));
    }
    if (absl::Status s = CheckRange(ranges[i].range_m, "range"); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(s.message(), " (anchor '", anchors[i].id, "')"));
    }
    if (absl::Status s = CheckSigma(ranges[i].sigma_m, "range sigma"); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat(s.message(), " (anchor '", anchors[i].id, "')"));
    }
    a.push_back(anchors[i].p_RA);
    d.push_back(ranges[i].range_m);
    w.push_back(1.0 / ranges[i].sigma_m);
  }
  const size_t count = a.size();
  if (count < 3) {
    return absl::InvalidArgumentError(
        absl::StrCat("multi-anchor fix needs at least 3 usable ranges, got ", count));
  }

  // Anchor geometry: collinear anchors leave the side of their line undetermined.
  Eigen::Vector2d centroid = Eigen::Vector2d::Zero();
  for (const auto& ai : a) centroid += ai;
  centroid /= static_cast<double>(count);
  Eigen::Matrix2d scatter = Eigen::Matrix2d::Zero();
  for (const auto& ai : a) scatter += (ai - centroid) * (ai - centroid).transpose();
  const Eigen::Vector2d scatter_eig =
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(scatter, Eigen::EigenvaluesOnly).eigenvalues();
  const bool collinear = !(scatter_eig(0) > 1e-12 * scatter_eig(1));

  Eigen::Vector2d p;
  if (initial.has_value()) {
    if (!initial->allFinite()) return absl::InvalidArgumentError("initial position is not finite");
    p = *initial;
  } else {
    if (collinear) {
      return absl::InvalidArgumentError(
          "anchors are collinear: the side of their line is ambiguous; pass an initial position");
    }
    // |p - a_i|^2 = d_i^2 minus the same for a_0 is linear in p:
    //   2 (a_i - a_0)^T p = d_0^2 - d_i^2 + |a_i|^2 - |a_0|^2.
    Eigen::Matrix2d AtA = Eigen::Matrix2d::Zero();
    Eigen::Vector2d Atb = Eigen::Vector2d::Zero();
    for (size_t i = 1; i < count; ++i) {
      const Eigen::Vector2d row = 2.0 * (a[i] - a[0]);
      const double rhs = d[0] * d[0] - d[i] * d[i] + a[i].squaredNorm() - a[0].squaredNorm();
      AtA += row * row.transpose();
      Atb += row * rhs;
    }
    p = AtA.ldlt().solve(Atb);
  }

  // Whitened residuals and Jacobian rows at p.
  auto evaluate = [&](const Eigen::Vector2d& x, Eigen::Matrix2d* H, Eigen::Vector2d* g) {
    double cost = 0.0;
    if (H) H->setZero();
    if (g) g->setZero();
    for (size_t i = 0; i < count; ++i) {
      const Eigen::Vector2d delta = x - a[i];
      const double range = delta.norm();
      const double r = (range - d[i]) * w[i];
      cost += r * r;
      // At an anchor the range has no gradient; that row contributes nothing.
      if (range > 0.0 && (H || g)) {
        const Eigen::Vector2d J_row = delta * (w[i] / range);
        if (H) *H += J_row * J_row.transpose();
        if (g) *g += J_row * r;
      }
    }
    return cost;
  };

  // Levenberg-Marquardt: Gauss-Newton steps with diagonal damping that is
  // raised when a step fails to reduce the cost.
  constexpr int kMaxIterations = 100;
  constexpr double kStepTolM = 1e-10;
  double lambda = 1e-6;
  bool converged = false;
  Eigen::Matrix2d H;
  Eigen::Vector2d g;
  double cost = evaluate(p, &H, &g);
  for (int iter = 0; iter < kMaxIterations && !converged; ++iter) {
    Eigen::Matrix2d A = H;
    A.diagonal() += lambda * H.diagonal().cwiseMax(1e-12);
    const Eigen::LDLT<Eigen::Matrix2d> ldlt(A);
    const Eigen::Vector2d step = ldlt.solve(-g);
    if (ldlt.info() != Eigen::Success || !step.allFinite()) {
      lambda *= 10.0;
      if (lambda > 1e12) break;
      continue;
    }
    if (step.norm() <= kStepTolM * (1.0 + p.norm())) {
      converged = true;
      break;
    }
    const Eigen::Vector2d p_new = p + step;
    const double cost_new = evaluate(p_new, nullptr, nullptr);
    if (cost_new <= cost) {
      p = p_new;
      cost = evaluate(p, &H, &g);
      lambda = std::max(lambda / 10.0, 1e-12);
    } else {
      lambda *= 10.0;
      if (lambda > 1e12) {
        // No descent from here: accept when the gradient vanishes (a minimum
        // that round-off keeps us from stepping within).
        converged = g.norm() <= 1e-9 * (1.0 + std::sqrt(cost)) * std::sqrt(H.trace());
        break;
      }
    }
  }
  if (!converged) {
    return absl::InternalError(absl::StrCat("multi-anchor Gauss-Newton did not converge (cost ",
                                            cost, " at ", p.x(), ", ", p.y(), ")"));
  }

  // Covariance (J^T R^-1 J)^-1 = H^-1 at the solution, by LDLT.
  const Eigen::LDLT<Eigen::Matrix2d> ldlt(H);
  const Eigen::Vector2d D = ldlt.vectorD();
  if (ldlt.info() != Eigen::Success || !(D.minCoeff() > 1e-12 * D.maxCoeff())) {
    return absl::InvalidArgumentError(
        "multi-anchor geometry is singular (tag on the line through the anchors?)");
  }
  Gaussian2 out;
  out.mean = p;
  out.cov = SymmetricPart(ldlt.solve(Eigen::Matrix2d::Identity()));
  if (!out.mean.allFinite() || !out.cov.allFinite()) {
    return absl::InternalError("multi-anchor fix is not finite");
  }
  return out;
}

}  // namespace tether::models
