'use strict';
// Unit tests: the 95 % ellipse against closed forms, the top view's
// projection, and the command line. No tetherd and no browser needed.

const test = require('node:test');
const assert = require('node:assert/strict');
const G = require('../public/geometry.js');
const {parseArgs, UsageError} = require('../server.js');
const {normalize, LatencyWindow} = require('../lib/robot.js');

const close = (a, b, tol = 1e-9) => assert.ok(Math.abs(a - b) <= tol, `${a} != ${b} (tol ${tol})`);

test('chi-square(2) 95 % quantile is -2 ln 0.05 = 5.991', () => {
  close(G.CHI2_2DOF_95, 5.991464547107979, 1e-12);
  close(Math.sqrt(G.CHI2_2DOF_95), 2.4477, 1e-4);  // the paper's k
});

test('diagonal covariance: axes along x or y', () => {
  const k = Math.sqrt(G.CHI2_2DOF_95);
  let e = G.ellipseFromCovariance({xx: 4, xy: 0, yy: 1});
  close(e.semi_major, 2 * k);
  close(e.semi_minor, 1 * k);
  close(e.angle_rad, 0);
  e = G.ellipseFromCovariance({xx: 1, xy: 0, yy: 9});
  close(e.semi_major, 3 * k);
  close(e.semi_minor, k);
  close(e.angle_rad, Math.PI / 2);
});

test('circle: angle 0', () => {
  const e = G.ellipseFromCovariance({xx: 0.25, xy: 0, yy: 0.25});
  close(e.semi_major, e.semi_minor);
  close(e.angle_rad, 0);
});

test('rotated covariance R diag(l1, l2) R^T gives back l1, l2 and the angle', () => {
  for (const deg of [-80, -45, -10, 0, 30, 60, 89]) {
    const t = deg * Math.PI / 180;
    const [l1, l2] = [0.3, 0.02];
    const c = Math.cos(t);
    const s = Math.sin(t);
    const cov = {xx: l1 * c * c + l2 * s * s, xy: (l1 - l2) * c * s, yy: l1 * s * s + l2 * c * c};
    const e = G.ellipseFromCovariance(cov, 1);
    close(e.semi_major, Math.sqrt(l1), 1e-12);
    close(e.semi_minor, Math.sqrt(l2), 1e-12);
    close(e.angle_rad, t, 1e-12);
  }
});

test('the major axis is an eigenvector: P v = lambda1 v', () => {
  const cov = {xx: 0.045, xy: -0.081, yy: 0.151};  // the UWB example in docs/api.md
  const e = G.ellipseFromCovariance(cov, 1);
  const v = [Math.cos(e.angle_rad), Math.sin(e.angle_rad)];
  const l1 = e.semi_major ** 2;
  close(cov.xx * v[0] + cov.xy * v[1], l1 * v[0], 1e-12);
  close(cov.xy * v[0] + cov.yy * v[1], l1 * v[1], 1e-12);
  close(e.semi_major ** 2 + e.semi_minor ** 2, cov.xx + cov.yy, 1e-12);  // trace
  close(e.semi_major ** 2 * e.semi_minor ** 2, cov.xx * cov.yy - cov.xy ** 2, 1e-12);  // determinant
});

test('invalid covariances give no ellipse', () => {
  assert.equal(G.ellipseFromCovariance(null), null);
  assert.equal(G.ellipseFromCovariance({xx: NaN, xy: 0, yy: 1}), null);
  assert.equal(G.ellipseFromCovariance({xx: 1, xy: 2, yy: 1}), null);  // indefinite
  assert.equal(G.ellipseFromCovariance({xx: -1, xy: 0, yy: -1}), null);
  const singular = G.ellipseFromCovariance({xx: 1, xy: 1, yy: 1});
  close(singular.semi_minor, 0);
});

test('top view: x forward is up, y left is left', () => {
  const v = G.makeView(100, 200, 10);
  assert.deepEqual(v.toScreen(0, 0), [100, 200]);
  assert.deepEqual(v.toScreen(1, 0), [100, 190]);  // forward: up
  assert.deepEqual(v.toScreen(0, 1), [90, 200]);   // left: left
  assert.deepEqual(v.toWorld(90, 190), [1, 1]);
  close(G.screenAngleDeg(0), -90);                  // +x axis points up on the screen
  close(Math.abs(G.screenAngleDeg(Math.PI / 2)), 180);  // +y axis points left
  close(G.screenAngleDeg(Math.PI / 4), -135);
});

test('command line: --robot repeated, config, environment', () => {
  const o = parseArgs(['--robot', 'r1=127.0.0.1:50051', '--robot=r2=10.0.0.2:50051', '--port', '0'], {});
  assert.deepEqual(o.robots, [{name: 'r1', address: '127.0.0.1:50051'}, {name: 'r2', address: '10.0.0.2:50051'}]);
  assert.equal(o.port, 0);
  assert.equal(o.host, '127.0.0.1');
  const e = parseArgs([], {TETHER_DASHBOARD_ROBOTS: 'a=h:1, b=h:2', TETHER_DASHBOARD_PORT: '9000'});
  assert.deepEqual(e.robots.map((r) => r.name), ['a', 'b']);
  assert.equal(e.port, 9000);
  assert.throws(() => parseArgs([], {}), UsageError);
  assert.throws(() => parseArgs(['--robot', 'nohost'], {}), UsageError);
  assert.throws(() => parseArgs(['--robot', 'r1=h:1', '--robot', 'r1=h:2'], {}), UsageError);
  assert.throws(() => parseArgs(['--robot', 'r1=h:1', '--bogus'], {}), UsageError);
  assert.throws(() => parseArgs(['--robot', 'r1=h:1', '--port', 'x'], {}), UsageError);
});

test('timestamps become milliseconds', () => {
  const n = normalize({measurement_time: {seconds: '1797206911', nanos: 667450011}, a: [{t: {seconds: '1', nanos: 0}}]});
  close(n.measurement_time_ms, 1797206911667.450011, 1e-3);
  assert.equal(n.a[0].t_ms, 1000);
});

test('latency window keeps the last 2 s', () => {
  const w = new LatencyWindow(2000);
  w.add(0, 10);
  w.add(1000, 30);
  assert.deepEqual(w.summary(), {last_ms: 30, mean_ms: 20, max_ms: 30, samples: 2});
  w.add(2500, 5);
  assert.deepEqual(w.summary(), {last_ms: 5, mean_ms: 17.5, max_ms: 30, samples: 2});
});
