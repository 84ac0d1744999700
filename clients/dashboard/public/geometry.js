// Confidence ellipses and the robot-frame top view's projection. Shared by
// the page (window.TetherGeometry) and the unit tests (require).
//
// A 2-D Gaussian with covariance P = [[xx, xy], [xy, yy]] has the confidence
// region (p - mu)^T P^-1 (p - mu) <= k^2, where k^2 is the chi-square quantile
// with 2 degrees of freedom. That quantile is exact in closed form,
// k^2 = -2 ln(1 - p): 5.991 for p = 0.95 (k = 2.4477, the paper's figure 12).
// With P's eigenvalues lambda1 >= lambda2 (closed form for a symmetric 2x2),
// the ellipse's semi-axes are k sqrt(lambda1) and k sqrt(lambda2), and the
// major axis makes the angle 0.5 atan2(2 xy, xx - yy) with +x, measured towards
// +y, in (-pi/2, pi/2] (0 for a circle).
//
// Top view: the robot frame R has x forward and y left (metres). On the screen
// forward is up and left is left, so a point (x, y) is drawn at
// (cx - y s, cy - x s) for a scale s [px/m], and a direction at angle theta
// from +x towards +y is drawn at the SVG angle atan2(-cos theta, -sin theta)
// (clockwise from the screen's +x, since the screen's y points down).
(function (root, factory) {
  if (typeof module === 'object' && module.exports) module.exports = factory();
  else root.TetherGeometry = factory();
}(typeof self !== 'undefined' ? self : this, function () {
  'use strict';

  function chiSquare2Quantile(p) {
    return -2 * Math.log(1 - p);
  }

  const CHI2_2DOF_95 = chiSquare2Quantile(0.95);  // 5.991464547107979

  // cov: {xx, xy, yy} [m^2]. Returns {semi_major, semi_minor, angle_rad} [m],
  // or null when cov is not a finite, symmetric positive semi-definite matrix.
  function ellipseFromCovariance(cov, chi2) {
    const k2 = chi2 === undefined ? CHI2_2DOF_95 : chi2;
    if (!cov) return null;
    const a = Number(cov.xx);
    const b = Number(cov.xy);
    const c = Number(cov.yy);
    if (![a, b, c].every(Number.isFinite)) return null;
    const mean = (a + c) / 2;
    const d = Math.hypot((a - c) / 2, b);
    const l1 = mean + d;
    let l2 = mean - d;
    const tol = 1e-12 * Math.max(Math.abs(l1), 1e-300);
    if (l1 < 0 || l2 < -tol) return null;
    if (l2 < 0) l2 = 0;
    const angle = (b === 0 && a === c) ? 0 : 0.5 * Math.atan2(2 * b, a - c);
    return {semi_major: Math.sqrt(k2 * l1), semi_minor: Math.sqrt(k2 * l2), angle_rad: angle};
  }

  // The projection of the top view: origin (robot) at pixel (cx, cy), scale
  // [px/m].
  function makeView(cx, cy, scale) {
    return {
      cx, cy, scale,
      toScreen(x, y) {
        return [cx - y * scale, cy - x * scale];
      },
      toWorld(px, py) {
        return [(cy - py) / scale, (cx - px) / scale];
      },
    };
  }

  // SVG rotate() angle [deg] of a direction at angle theta [rad] in R.
  function screenAngleDeg(thetaRad) {
    return Math.atan2(-Math.cos(thetaRad), -Math.sin(thetaRad)) * 180 / Math.PI;
  }

  return {chiSquare2Quantile, CHI2_2DOF_95, ellipseFromCovariance, makeView, screenAngleDeg};
}));
