'use strict';
// One robot (one tetherd) as seen by the dashboard: the gRPC client, its
// streams and polls, and the latest state the page needs.
//
// RobotLink keeps StreamTargetPose (include_sources) and StreamTracks open and
// polls GetSystemStatus, GetTarget and ListOperators. When a stream ends or a
// poll fails (the robot went away, restarted, or is not up yet) it is retried
// with exponential backoff and jitter (250 ms doubling to 5 s); the first
// message received resets the backoff. A stream that stays silent longer than
// the watchdog is cancelled and reopened, so a half-open connection does not
// freeze the page.
//
// Events (EventEmitter): 'pose', 'tracks', 'status', 'target', 'operators',
// 'link'; each with this robot's name and the part of snapshot() it changed.
// Node is single-threaded: nothing here needs locking.

const EventEmitter = require('node:events');
const grpc = require('@grpc/grpc-js');

// Wall-clock time [ms] with sub-millisecond resolution (Date.now() is whole
// milliseconds, too coarse for a latency of a few ms): the monotonic clock
// from an anchor, re-anchored when the wall clock is stepped (> 50 ms apart).
let clockOffsetMs = performance.timeOrigin;
function nowMs() {
  const t = clockOffsetMs + performance.now();
  const wall = Date.now();
  if (Math.abs(t - wall) > 50) {
    clockOffsetMs = wall - performance.now();
    return wall;
  }
  return t;
}

const BACKOFF_INITIAL_MS = 250;
const BACKOFF_MAX_MS = 5000;
const STREAM_WATCHDOG_MS = 10000;
const STATUS_POLL_MS = 1000;
const OPERATORS_POLL_MS = 5000;
const UNARY_DEADLINE_MS = 5000;
const UPLOAD_DEADLINE_MS = 120000;
const LATENCY_WINDOW_MS = 2000;
// A per-sensor estimate older than this (against the newest pose) is dropped.
const SOURCE_MAX_AGE_MS = 2000;
// Pose and track updates go to the browser at most this often (latest wins).
const PUSH_INTERVAL_MS = 100;

// google.protobuf.Timestamp {seconds: '123', nanos: 4} -> milliseconds (number).
function timestampMs(ts) {
  if (!ts) return null;
  const s = Number(ts.seconds || 0);
  const n = Number(ts.nanos || 0);
  if (s === 0 && n === 0) return null;
  return s * 1e3 + n / 1e6;
}

// Copies a message, turning every Timestamp into milliseconds since the epoch
// under the same field name with "_ms" appended (measurement_time ->
// measurement_time_ms).
function normalize(value) {
  if (Array.isArray(value)) return value.map(normalize);
  if (value === null || typeof value !== 'object') return value;
  if (Buffer.isBuffer(value)) return undefined;
  const out = {};
  for (const [key, v] of Object.entries(value)) {
    if (v && typeof v === 'object' && !Array.isArray(v) && 'seconds' in v && 'nanos' in v &&
        Object.keys(v).length === 2) {
      out[`${key}_ms`] = timestampMs(v);
    } else {
      out[key] = normalize(v);
    }
  }
  return out;
}

// Sliding-window latency statistics [ms].
class LatencyWindow {
  constructor(windowMs) {
    this.windowMs = windowMs;
    this.samples = [];  // [receipt time, value]
  }
  add(now, value) {
    if (!Number.isFinite(value)) return;
    this.samples.push([now, value]);
    while (this.samples.length && now - this.samples[0][0] > this.windowMs) this.samples.shift();
  }
  summary() {
    if (!this.samples.length) return null;
    let sum = 0;
    let max = -Infinity;
    for (const [, v] of this.samples) {
      sum += v;
      if (v > max) max = v;
    }
    return {
      last_ms: this.samples[this.samples.length - 1][1],
      mean_ms: sum / this.samples.length,
      max_ms: max,
      samples: this.samples.length,
    };
  }
}

function grpcCodeName(code) {
  for (const [name, value] of Object.entries(grpc.status)) {
    if (value === code) return name;
  }
  return `CODE_${code}`;
}

// A gRPC error as the page shows it: {code: 'INVALID_ARGUMENT', message}.
function describeError(err) {
  if (err && typeof err.code === 'number') {
    // grpc-js appends an empty "Resolution note: " to connection errors.
    const message = String(err.details || err.message || '').replace(/\s*Resolution note:\s*$/, '');
    return {code: grpcCodeName(err.code), message};
  }
  return {code: 'UNKNOWN', message: String((err && err.message) || err)};
}

class Backoff {
  constructor() {
    this.attempt = 0;
  }
  reset() {
    this.attempt = 0;
  }
  nextDelayMs() {
    const base = Math.min(BACKOFF_MAX_MS, BACKOFF_INITIAL_MS * 2 ** this.attempt);
    this.attempt += 1;
    return Math.round(base * (0.8 + 0.4 * Math.random()));
  }
}

class RobotLink extends EventEmitter {
  // name: the panel's name; address: HOST:PORT of tetherd; TrackerClient: the
  // generated client constructor (tether.v1.Tracker).
  constructor(name, address, TrackerClient) {
    super();
    this.name = name;
    this.address = address;
    this.client = new TrackerClient(address, grpc.credentials.createInsecure(), {
      'grpc.initial_reconnect_backoff_ms': BACKOFF_INITIAL_MS,
      'grpc.max_reconnect_backoff_ms': BACKOFF_MAX_MS,
      'grpc.max_receive_message_length': 16 * 1024 * 1024,
    });
    this.stopped = true;
    this.timers = new Set();
    this.streams = {};
    this.reset();
  }

  reset() {
    this.link = {
      connected: false,
      streams: {pose: 'idle', tracks: 'idle', status: 'idle'},
      last_error: null,
      next_retry_ms: null,
      connected_since_ms: null,
      reconnects: 0,
    };
    this.pose = null;
    this.sources = {};  // 'SENSOR_UWB' / 'SENSOR_CAMERA' -> newest SourceEstimate
    this.lastReason = null;
    this.tracks = new Map();
    this.tracksTime = null;
    this.status = null;
    this.target = null;
    this.operators = null;
    this.latency = {
      pose_publish: new LatencyWindow(LATENCY_WINDOW_MS),  // publish - measurement
      pose_receipt: new LatencyWindow(LATENCY_WINDOW_MS),  // dashboard receipt - measurement
      pose_transport: new LatencyWindow(LATENCY_WINDOW_MS),  // dashboard receipt - publish
      tracks_publish: new LatencyWindow(LATENCY_WINDOW_MS),
      tracks_receipt: new LatencyWindow(LATENCY_WINDOW_MS),
    };
    this.poseSeq = {last: null, gaps: 0, received: 0};
    this.pending = {pose: false, tracks: false};
  }

  start() {
    if (!this.stopped) return;
    this.stopped = false;
    this.openPoseStream();
    this.openTracksStream();
    this.pollStatus();
    this.pollOperators();
    this.refreshTarget();
    this.every(PUSH_INTERVAL_MS, () => this.flush());
  }

  stop() {
    this.stopped = true;
    for (const t of this.timers) {
      clearTimeout(t);
      clearInterval(t);
    }
    this.timers.clear();
    for (const s of Object.values(this.streams)) {
      if (s && s.call) s.call.cancel();
    }
    this.streams = {};
    this.client.close();
  }

  later(ms, fn) {
    const t = setTimeout(() => {
      this.timers.delete(t);
      if (!this.stopped) fn();
    }, ms);
    this.timers.add(t);
    return t;
  }

  every(ms, fn) {
    const t = setInterval(() => {
      if (!this.stopped) fn();
    }, ms);
    this.timers.add(t);
  }

  // ------------------------------------------------------------ link state

  setStream(kind, state, err) {
    this.link.streams[kind] = state;
    if (err) this.link.last_error = {...describeError(err), time_ms: Date.now(), on: kind};
    const connected = Object.values(this.link.streams).every((s) => s === 'up');
    if (connected && !this.link.connected) {
      this.link.connected_since_ms = Date.now();
      this.link.next_retry_ms = null;
    }
    if (!connected && this.link.connected) this.link.reconnects += 1;
    this.link.connected = connected;
    this.emit('link', this.link);
  }

  scheduleRetry(kind, backoff, fn) {
    const delay = backoff.nextDelayMs();
    this.link.next_retry_ms = Date.now() + delay;
    this.emit('link', this.link);
    this.later(delay, fn);
  }

  // A server stream with backoff and a watchdog. onData returns nothing.
  openStream(kind, method, request, onData) {
    const state = this.streams[kind] || {backoff: new Backoff()};
    this.streams[kind] = state;
    const call = this.client[method](request);
    state.call = call;
    state.lastData = Date.now();
    this.setStream(kind, 'connecting');
    let ended = false;
    const watchdog = setInterval(() => {
      if (Date.now() - state.lastData > STREAM_WATCHDOG_MS) {
        call.cancel();
      }
    }, 1000);
    this.timers.add(watchdog);
    const finish = (err) => {
      if (ended) return;
      ended = true;
      clearInterval(watchdog);
      this.timers.delete(watchdog);
      if (this.stopped) return;
      const e = err || {code: grpc.status.UNAVAILABLE, details: `${method} ended`};
      if (e.code === grpc.status.CANCELLED && Date.now() - state.lastData > STREAM_WATCHDOG_MS) {
        e.details = `${method}: no message for ${STREAM_WATCHDOG_MS / 1000} s`;
      }
      this.setStream(kind, 'down', e);
      this.onStreamDown(kind);
      this.scheduleRetry(kind, state.backoff, () => this.openStream(kind, method, request, onData));
    };
    call.on('data', (msg) => {
      const now = nowMs();
      state.lastData = Date.now();
      if (this.link.streams[kind] !== 'up') {
        state.backoff.reset();
        this.setStream(kind, 'up');
      }
      onData(msg, now);
    });
    call.on('error', finish);
    call.on('end', () => finish(null));
    call.on('status', (st) => {
      if (st.code !== grpc.status.OK) finish({code: st.code, details: st.details});
    });
  }

  // What a stream showed is no longer true once it is down: clear it, so the
  // page does not draw a frozen pose or tracks of a robot that went away.
  onStreamDown(kind) {
    if (kind === 'pose') {
      this.pose = null;
      this.sources = {};
      this.poseSeq.last = null;
      this.emit('pose', this.posePayload());
    } else if (kind === 'tracks') {
      this.tracks = new Map();
      this.emit('tracks', this.tracksPayload());
    }
  }

  // ------------------------------------------------------------ target pose

  openPoseStream() {
    this.openStream('pose', 'StreamTargetPose', {include_sources: true, max_rate_hz: 25},
                    (msg, now) => this.onPose(msg, now));
  }

  onPose(raw, now) {
    const pose = normalize(raw);
    const m = pose.measurement_time_ms;
    const p = pose.publish_time_ms;
    if (m !== null && p !== null) this.latency.pose_publish.add(now, p - m);
    if (m !== null) this.latency.pose_receipt.add(now, now - m);
    if (p !== null) this.latency.pose_transport.add(now, now - p);
    const seq = Number(pose.sequence);
    if (this.poseSeq.last !== null && seq > this.poseSeq.last + 1) this.poseSeq.gaps += seq - this.poseSeq.last - 1;
    this.poseSeq.last = seq;
    this.poseSeq.received += 1;
    for (const s of pose.sources || []) this.sources[s.sensor] = s;
    for (const [sensor, s] of Object.entries(this.sources)) {
      if (m !== null && s.measurement_time_ms !== null && m - s.measurement_time_ms > SOURCE_MAX_AGE_MS) {
        delete this.sources[sensor];
      }
    }
    if (pose.state === 'TARGET_STATE_NO_TARGET') this.sources = {};
    if (pose.state_reason) {
      if (!this.lastReason || this.lastReason.text !== pose.state_reason || this.lastReason.state !== pose.state) {
        this.lastReason = {text: pose.state_reason, state: pose.state, time_ms: m};
      }
    }
    if (!this.target || this.target.operator !== pose.operator || this.target.state !== pose.state) {
      this.target = {operator: pose.operator, state: pose.state};
      this.emit('target', this.target);
    }
    this.pose = pose;
    this.pending.pose = true;
  }

  // ------------------------------------------------------------ tracks

  openTracksStream() {
    this.openStream('tracks', 'StreamTracks', {max_rate_hz: 0}, (msg, now) => this.onTracks(msg, now));
  }

  onTracks(raw, now) {
    const msg = normalize(raw);
    const p = msg.publish_time_ms;
    if (msg.event === 'snapshot') {
      this.tracks = new Map();
      for (const t of msg.snapshot.tracks || []) this.tracks.set(t.id, t);
      this.tracksTime = msg.snapshot.measurement_time_ms;
    } else if (msg.event === 'update') {
      const t = msg.update;
      if (t.status === 'STATUS_DELETED') this.tracks.delete(t.id);
      else this.tracks.set(t.id, t);
      if (t.measurement_time_ms !== null) {
        this.tracksTime = t.measurement_time_ms;
        if (p !== null) this.latency.tracks_publish.add(now, p - t.measurement_time_ms);
        this.latency.tracks_receipt.add(now, now - t.measurement_time_ms);
      }
    } else {
      return;  // heartbeat
    }
    this.pending.tracks = true;
  }

  // ------------------------------------------------------------ polls

  pollStatus() {
    const state = this.streams.status || {backoff: new Backoff()};
    this.streams.status = state;
    this.client.GetSystemStatus({}, {deadline: Date.now() + UNARY_DEADLINE_MS}, (err, res) => {
      if (this.stopped) return;
      if (err) {
        this.setStream('status', 'down', err);
        this.scheduleRetry('status', state.backoff, () => this.pollStatus());
        return;
      }
      const wasDown = this.link.streams.status !== 'up';
      state.backoff.reset();
      this.status = normalize(res);
      this.status.received_ms = Date.now();
      if (wasDown) {
        this.setStream('status', 'up');
        // Reconnected: the operators and target may have changed meanwhile.
        this.pollOperators(true);
        this.refreshTarget();
      }
      this.emit('status', this.status);
      this.later(STATUS_POLL_MS, () => this.pollStatus());
    });
  }

  pollOperators(once) {
    this.listOperators().then(
      (ops) => {
        this.operators = ops;
        this.emit('operators', ops);
      },
      () => {},  // the link state already shows the robot is away
    ).finally(() => {
      if (!once) this.later(OPERATORS_POLL_MS, () => this.pollOperators());
    });
  }

  refreshTarget() {
    this.unary('GetTarget', {}).then((t) => {
      this.target = t;
      this.emit('target', t);
    }, () => {});
  }

  flush() {
    if (this.pending.pose) {
      this.pending.pose = false;
      this.emit('pose', this.posePayload());
    }
    if (this.pending.tracks) {
      this.pending.tracks = false;
      this.emit('tracks', this.tracksPayload());
    }
  }

  // ------------------------------------------------------------ payloads

  latencySummary() {
    const out = {};
    for (const [k, w] of Object.entries(this.latency)) out[k] = w.summary();
    return out;
  }

  posePayload() {
    return {
      pose: this.pose,
      sources: this.sources,
      last_reason: this.lastReason,
      latency: this.latencySummary(),
      sequence: this.poseSeq,
      received_ms: Date.now(),
    };
  }

  tracksPayload() {
    return {tracks: [...this.tracks.values()], measurement_time_ms: this.tracksTime};
  }

  snapshot() {
    return {
      name: this.name,
      address: this.address,
      link: this.link,
      pose: this.pose ? this.posePayload() : null,
      tracks: this.tracksPayload(),
      status: this.status,
      target: this.target,
      operators: this.operators,
    };
  }

  // ------------------------------------------------------------ RPCs for the HTTP API

  unary(method, request, deadlineMs = UNARY_DEADLINE_MS) {
    return new Promise((resolve, reject) => {
      this.client[method](request, {deadline: Date.now() + deadlineMs}, (err, res) => {
        if (err) reject(err);
        else resolve(normalize(res));
      });
    });
  }

  async listOperators() {
    const all = [];
    let token = '';
    for (let page = 0; page < 100; page++) {
      const res = await this.unary('ListOperators', {page_size: 1000, page_token: token});
      all.push(...res.operators);
      token = res.next_page_token;
      if (!token) break;
    }
    return all;
  }

  async refreshOperators() {
    const ops = await this.listOperators();
    this.operators = ops;
    this.emit('operators', ops);
    return ops;
  }

  createOperator(operatorId, displayName) {
    return this.unary('CreateOperator', {operator_id: operatorId, operator: {display_name: displayName}});
  }

  deleteOperator(name) {
    return this.unary('DeleteOperator', {name});
  }

  // images: array of Buffers (JPEG or PNG).
  uploadEnrollmentImages(name, images) {
    return new Promise((resolve, reject) => {
      const call = this.client.UploadEnrollmentImages({deadline: Date.now() + UPLOAD_DEADLINE_MS}, (err, res) => {
        if (err) reject(err);
        else resolve(normalize(res));
      });
      call.write({name});
      for (const image of images) call.write({image});
      call.end();
    });
  }

  async setTarget(operator) {
    const t = await this.unary('SetTarget', {operator});
    this.target = t;
    this.emit('target', t);
    return t;
  }

  async clearTarget() {
    const t = await this.unary('ClearTarget', {});
    this.target = t;
    this.emit('target', t);
    return t;
  }
}

module.exports = {RobotLink, describeError, grpcCodeName, normalize, timestampMs, LatencyWindow};
