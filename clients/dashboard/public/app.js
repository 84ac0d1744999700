// The dashboard page: one panel per robot, fed by server-sent events from
// /events (see server.js), with operator management through /api/robots/...
'use strict';

(function () {
  const G = window.TetherGeometry;
  const SVG_NS = 'http://www.w3.org/2000/svg';
  const W = 560;
  const H = 560;
  const ORIGIN_X = W / 2;
  const ORIGIN_Y = H * 0.72;          // the robot; more room ahead than behind
  const ZOOM = 130;                   // the zoom inset (the paper's figure 12 (b)) [px]
  const ZOOM_HALF_M = [0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1, 1.5, 2];
  const RANGES_M = [4, 6, 8, 10, 12, 16, 20, 30, 40];  // metres ahead of the robot
  const SOURCE_STALE_MS = 500;        // a sensor estimate this much older than the pose is drawn faded
  const MAX_ERRORS = 5;
  const ACTIVE_STATES = new Set(['TARGET_STATE_TRACKING', 'TARGET_STATE_UWB_ONLY', 'TARGET_STATE_CAMERA_ONLY',
    'TARGET_STATE_COASTING', 'TARGET_STATE_REACQUIRING']);

  const panels = new Map();
  const root = document.getElementById('robots');
  const live = document.getElementById('live');

  // ------------------------------------------------------------ DOM helpers

  function el(tag, attrs, ...children) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === 'class') e.className = v;
      else if (k === 'text') e.textContent = v;
      else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
      else if (v !== undefined && v !== null) e.setAttribute(k, v);
    }
    for (const c of children) if (c !== null && c !== undefined) e.append(c);
    return e;
  }

  function svg(tag, attrs, ...children) {
    const e = document.createElementNS(SVG_NS, tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === 'text') e.textContent = v;
      else e.setAttribute(k, v);
    }
    for (const c of children) if (c) e.append(c);
    return e;
  }

  function fmt(v, digits) {
    return Number.isFinite(v) ? v.toFixed(digits === undefined ? 2 : digits) : '–';
  }

  function shortState(s) {
    return (s || '').replace(/^TARGET_STATE_|^STATE_|^STATUS_/, '').toLowerCase().replace(/_/g, ' ');
  }

  function shortOperator(name) {
    return name ? name.replace(/^operators\//, '') : '';
  }

  function age(ms) {
    if (!Number.isFinite(ms)) return '–';
    if (ms < 1000) return `${Math.round(ms)} ms`;
    if (ms < 120000) return `${(ms / 1000).toFixed(1)} s`;
    return `${Math.round(ms / 60000)} min`;
  }

  // ------------------------------------------------------------ API calls

  async function api(method, url, body) {
    const init = {method, headers: {}};
    if (body !== undefined) {
      init.headers['Content-Type'] = 'application/json';
      init.body = JSON.stringify(body);
    }
    let res;
    try {
      res = await fetch(url, init);
    } catch (e) {
      throw {code: 'UNAVAILABLE', message: `dashboard server: ${e.message}`};
    }
    let data = null;
    try {
      data = await res.json();
    } catch {
      data = null;
    }
    if (!res.ok) throw (data && data.error) || {code: `HTTP_${res.status}`, message: res.statusText};
    return data;
  }

  function readFileBase64(file) {
    return new Promise((resolve, reject) => {
      const r = new FileReader();
      r.onload = () => resolve(String(r.result).replace(/^data:[^,]*,/, ''));
      r.onerror = () => reject(r.error);
      r.readAsDataURL(file);
    });
  }

  // ------------------------------------------------------------ latency at the page

  class Window {
    constructor(ms) {
      this.ms = ms;
      this.s = [];
    }
    add(now, v) {
      if (!Number.isFinite(v)) return;
      this.s.push([now, v]);
      while (this.s.length && now - this.s[0][0] > this.ms) this.s.shift();
    }
    summary() {
      if (!this.s.length) return null;
      let sum = 0;
      let max = -Infinity;
      for (const [, v] of this.s) {
        sum += v;
        max = Math.max(max, v);
      }
      return {last_ms: this.s[this.s.length - 1][1], mean_ms: sum / this.s.length, max_ms: max};
    }
  }

  // ------------------------------------------------------------ one robot's panel

  class Panel {
    constructor(snapshot) {
      this.name = snapshot.name;
      this.address = snapshot.address;
      this.rangeM = RANGES_M[1];
      this.poseData = null;
      this.tracks = [];
      this.status = null;
      this.target = null;
      this.operators = null;
      this.pageLatency = new Window(2000);
      this.build();
      this.update(snapshot);
    }

    base() {
      return `/api/robots/${encodeURIComponent(this.name)}`;
    }

    build() {
      this.linkBadge = el('span', {class: 'badge link', 'data-state': 'connecting', text: 'connecting'});
      this.linkDetail = el('span', {class: 'link-detail'});
      this.errors = el('div', {class: 'errors'});
      this.svg = this.buildSvg();
      this.targetCard = el('dl', {class: 'kv target-info'});
      this.latencyBody = el('tbody');
      this.sensorsBody = el('tbody');
      this.systemLine = el('div', {class: 'muted system'});
      this.tracksBody = el('tbody');
      this.operatorsBody = el('tbody');
      this.enrollStatus = el('span', {class: 'enroll-status'});
      const enroll = el('form', {class: 'enroll', onsubmit: (e) => {
        e.preventDefault();
        this.enroll(enroll);
      }},
      el('input', {type: 'text', name: 'operator_id', placeholder: 'operator id (a-z0-9-)', required: ''}),
      el('input', {type: 'text', name: 'display_name', placeholder: 'display name', required: ''}),
      el('input', {type: 'file', name: 'photos', accept: 'image/jpeg,image/png', multiple: '',
        title: 'one or more photos, each showing only the operator\'s face; none: create only'}),
      el('button', {type: 'submit', text: 'Enroll from photos'}),
      this.enrollStatus);
      this.section = el('section', {class: 'robot offline', 'data-robot': this.name},
        el('header', {},
          el('h2', {text: this.name}),
          el('span', {class: 'addr', text: this.address}),
          this.linkBadge,
          this.linkDetail),
        this.errors,
        el('div', {class: 'body'},
          el('div', {class: 'view'}, this.svg),
          el('div', {class: 'side'},
            el('div', {class: 'card target'}, el('h3', {text: 'Followed operator'}), this.targetCard,
              el('div', {}, el('button', {type: 'button', class: 'clear-target', text: 'Clear target',
                onclick: () => this.clearTarget()}))),
            el('div', {class: 'card latency'}, el('h3', {text: 'Latency (target pose, last 2 s)'}),
              el('table', {}, el('thead', {}, el('tr', {},
                el('th', {text: ''}), el('th', {class: 'num', text: 'last'}),
                el('th', {class: 'num', text: 'mean'}), el('th', {class: 'num', text: 'max'}))),
              this.latencyBody)),
            el('div', {class: 'card sensors wide'}, el('h3', {text: 'Sensors'}),
              el('table', {}, el('thead', {}, el('tr', {},
                ...['sensor', 'state', 'rate [Hz]', 'measurements', 'errors', 'rejected', 'last', 'detail']
                  .map((t, i) => el('th', {class: i >= 2 && i <= 6 ? 'num' : '', text: t})))),
              this.sensorsBody),
              this.systemLine),
            el('div', {class: 'card tracks wide'}, el('h3', {text: 'Tracks'}),
              el('table', {}, el('thead', {}, el('tr', {},
                ...['track', 'status', 'identity', 'confidence', 'x [m]', 'y [m]', 'speed [m/s]', 'UWB']
                  .map((t, i) => el('th', {class: i >= 3 && i <= 6 ? 'num' : '', text: t})))),
              this.tracksBody)),
            el('div', {class: 'card operators wide'}, el('h3', {text: 'Operators'}),
              el('table', {class: 'ops'}, el('thead', {}, el('tr', {},
                ...['operator', 'display name', 'face templates', 'body templates', ''].map((t, i) =>
                  el('th', {class: i === 2 || i === 3 ? 'num' : '', text: t})))),
              this.operatorsBody),
              enroll))));
      root.append(this.section);
    }

    // ---------------------------------------------------------- the top view

    buildSvg() {
      const s = svg('svg', {class: 'topview', viewBox: `0 0 ${W} ${H}`, width: W, height: H,
        role: 'img', 'aria-label': `top view of ${this.name}`});
      const defs = svg('defs', {},
        svg('marker', {id: `arrow-${this.name}`, viewBox: '0 0 10 10', refX: 9, refY: 5, markerWidth: 6,
          markerHeight: 6, orient: 'auto-start-reverse'}, svg('path', {d: 'M0,0 L10,5 L0,10 z', fill: '#2c3e50'})));
      s.append(defs);
      this.gridLayer = svg('g', {class: 'grid'});
      this.trackCovLayer = svg('g', {class: 'track-covs'});
      this.estLayer = svg('g', {class: 'estimates'});
      this.trackLayer = svg('g', {class: 'tracks'});
      this.robotLayer = svg('g', {class: 'robot-icon'});
      s.append(this.gridLayer, this.trackCovLayer, this.robotLayer, this.trackLayer, this.estLayer);
      this.est = {};
      for (const kind of ['uwb', 'camera', 'fused']) {
        const e = svg('ellipse', {class: `est ${kind}`, 'data-kind': kind, 'data-visible': 'false',
          visibility: 'hidden', cx: 0, cy: 0, rx: 0, ry: 0});
        const m = svg('circle', {class: `mean ${kind}`, 'data-kind': kind, r: kind === 'fused' ? 2.5 : 2,
          visibility: 'hidden', cx: 0, cy: 0});
        const t = svg('title');
        e.append(t);
        this.est[kind] = {ellipse: e, mean: m, title: t};
        this.estLayer.append(e);
      }
      for (const kind of ['uwb', 'camera', 'fused']) this.estLayer.append(this.est[kind].mean);
      this.noData = svg('text', {class: 'nodata', x: W / 2, y: 40, 'text-anchor': 'middle', text: ''});
      s.append(this.noData);
      s.append(this.buildLegend());
      this.scaleLayer = svg('g', {class: 'scale'});
      s.append(this.scaleLayer);
      s.append(this.buildZoom());
      this.drawGrid();
      return s;
    }

    buildLegend() {
      const g = svg('g', {class: 'legend', transform: 'translate(8,8)'});
      const rows = [
        ['ellipse', 'uwb', 'UWB 95 %'],
        ['ellipse', 'camera', 'camera 95 %'],
        ['ellipse', 'fused', 'fused 95 %'],
        ['track', 'followed', 'followed track'],
        ['track', 'identified', 'identified track'],
        ['track', '', 'unknown track'],
      ];
      g.append(svg('rect', {class: 'bg', x: 0, y: 0, width: 150, height: 14 + rows.length * 17 + 16, rx: 4}));
      rows.forEach(([shape, cls, label], i) => {
        const y = 14 + i * 17;
        if (shape === 'ellipse') {
          g.append(svg('ellipse', {class: cls, cx: 18, cy: y, rx: 11, ry: 5.5}));
        } else {
          g.append(svg('circle', {class: `trk ${cls}`, cx: 18, cy: y, r: 5}));
        }
        g.append(svg('text', {x: 36, y: y + 4, text: label}));
      });
      g.append(svg('text', {x: 8, y: 14 + rows.length * 17 + 6, class: 'muted',
        text: 'dashed: rejected or stale'}));
      return g;
    }

    view() {
      return G.makeView(ORIGIN_X, ORIGIN_Y, ORIGIN_Y / this.rangeM);
    }

    // The zoom inset: the three ellipses around the fused estimate, at a
    // scale where the fused one is readable (the paper's figure 12 (b)).
    buildZoom() {
      const x0 = W - ZOOM - 8;
      const y0 = H - ZOOM - 8;
      const clipId = `zoom-clip-${this.name}`;
      const g = svg('g', {class: 'zoom', transform: `translate(${x0},${y0})`});
      g.append(svg('defs', {}, svg('clipPath', {id: clipId}, svg('rect', {x: 0, y: 0, width: ZOOM, height: ZOOM}))));
      g.append(svg('rect', {class: 'bg', x: 0, y: 0, width: ZOOM, height: ZOOM, rx: 3}));
      this.zoomGrid = svg('g', {class: 'zoom-grid', 'clip-path': `url(#${clipId})`});
      this.zoomEst = svg('g', {class: 'zoom-est', 'clip-path': `url(#${clipId})`});
      this.zoomLabel = svg('text', {class: 'zoom-label', x: 4, y: ZOOM - 5, text: ''});
      this.zoomTitle = svg('text', {class: 'zoom-label', x: 4, y: 12, text: 'zoom on the target'});
      g.append(this.zoomGrid, this.zoomEst, this.zoomTitle, this.zoomLabel);
      this.zoomEll = {};
      for (const kind of ['uwb', 'camera', 'fused']) {
        const e = svg('ellipse', {class: `zoom-est ${kind}`, 'data-kind': kind, visibility: 'hidden'});
        this.zoomEll[kind] = e;
        this.zoomEst.append(e);
      }
      this.zoomHalfM = null;
      return g;
    }

    drawZoom(estimates) {
      const fused = estimates.fused;
      if (!fused) {
        for (const e of Object.values(this.zoomEll)) e.setAttribute('visibility', 'hidden');
        this.zoomGrid.replaceChildren();
        this.zoomLabel.textContent = 'no fused estimate';
        return;
      }
      const fe = G.ellipseFromCovariance(fused.cov);
      let need = fe ? 2.5 * fe.semi_major : 0.05;
      const cam = estimates.camera;
      const ce = cam && !cam.stale && G.ellipseFromCovariance(cam.cov);
      if (ce) need = Math.max(need, ce.semi_major + Math.hypot(cam.pos.x - fused.pos.x, cam.pos.y - fused.pos.y));
      const half = ZOOM_HALF_M.find((h) => h >= need) || ZOOM_HALF_M[ZOOM_HALF_M.length - 1];
      const scale = (ZOOM / 2) / half;
      const v = {
        scale,
        toScreen: (x, y) => [ZOOM / 2 - (y - fused.pos.y) * scale, ZOOM / 2 - (x - fused.pos.x) * scale],
      };
      if (half !== this.zoomHalfM) {
        this.zoomHalfM = half;
        this.zoomGrid.replaceChildren();
        this.zoomGridStep = half <= 0.1 ? 0.02 : half <= 0.3 ? 0.05 : half <= 1 ? 0.1 : 0.5;
      }
      // The grid moves with the target: lines at multiples of the step in R.
      const step = this.zoomGridStep;
      const lines = [];
      for (let x = Math.ceil((fused.pos.x - half) / step) * step; x <= fused.pos.x + half; x += step) {
        const [, py] = v.toScreen(x, fused.pos.y);
        lines.push(svg('line', {x1: 0, x2: ZOOM, y1: py.toFixed(1), y2: py.toFixed(1)}));
      }
      for (let y = Math.ceil((fused.pos.y - half) / step) * step; y <= fused.pos.y + half; y += step) {
        const [px] = v.toScreen(fused.pos.x, y);
        lines.push(svg('line', {x1: px.toFixed(1), x2: px.toFixed(1), y1: 0, y2: ZOOM}));
      }
      this.zoomGrid.replaceChildren(...lines);
      for (const kind of ['uwb', 'camera', 'fused']) {
        const est = estimates[kind];
        const e = this.zoomEll[kind];
        const ell = est && G.ellipseFromCovariance(est.cov);
        if (!ell) {
          e.setAttribute('visibility', 'hidden');
          continue;
        }
        const [cx, cy] = v.toScreen(est.pos.x, est.pos.y);
        e.setAttribute('cx', cx.toFixed(2));
        e.setAttribute('cy', cy.toFixed(2));
        e.setAttribute('rx', Math.max(ell.semi_major * scale, 0.5).toFixed(2));
        e.setAttribute('ry', Math.max(ell.semi_minor * scale, 0.5).toFixed(2));
        e.setAttribute('transform', `rotate(${G.screenAngleDeg(ell.angle_rad).toFixed(2)} ${cx.toFixed(2)} ${cy.toFixed(2)})`);
        e.setAttribute('class', `zoom-est ${kind} ${est.classes || ''}`.trim());
        e.setAttribute('visibility', 'visible');
      }
      this.zoomLabel.textContent = `±${half} m (grid ${step * 100} cm)`;
    }

    drawGrid() {
      const v = this.view();
      this.gridLayer.replaceChildren();
      this.robotLayer.replaceChildren();
      this.scaleLayer.replaceChildren();
      const step = this.rangeM <= 12 ? 1 : this.rangeM <= 20 ? 2 : 5;
      const major = step * (this.rangeM <= 12 ? 2 : 5);
      const [xMax] = v.toWorld(0, 0);
      const [xMin] = v.toWorld(0, H);
      const yMax = v.toWorld(0, 0)[1];
      const yMin = v.toWorld(W, 0)[1];
      for (let x = Math.ceil(xMin / step) * step; x <= xMax; x += step) {
        const [, py] = v.toScreen(x, 0);
        const cls = x === 0 ? 'axis' : (Math.abs(x % major) < 1e-9 ? 'major' : '');
        this.gridLayer.append(svg('line', {x1: 0, x2: W, y1: py, y2: py, class: cls}));
        if (x !== 0 && Math.abs(x % major) < 1e-9) {
          this.gridLayer.append(svg('text', {x: ORIGIN_X + 4, y: py - 3, text: `x ${x} m`}));
        }
      }
      for (let y = Math.ceil(yMin / step) * step; y <= yMax; y += step) {
        const [px] = v.toScreen(0, y);
        const cls = y === 0 ? 'axis' : (Math.abs(y % major) < 1e-9 ? 'major' : '');
        this.gridLayer.append(svg('line', {x1: px, x2: px, y1: 0, y2: H, class: cls}));
        if (y !== 0 && Math.abs(y % major) < 1e-9) {
          this.gridLayer.append(svg('text', {x: px + 3, y: ORIGIN_Y + 12, text: `y ${y} m`}));
        }
      }
      // The robot: a 0.6 m x 0.5 m body at the origin of R, pointing along +x (up).
      const s = v.scale;
      const bw = Math.max(0.5 * s, 14);
      const bl = Math.max(0.6 * s, 16);
      const [ox, oy] = v.toScreen(0, 0);
      this.robotLayer.append(svg('rect', {x: ox - bw / 2, y: oy - bl / 2, width: bw, height: bl, rx: 3}));
      this.robotLayer.append(svg('path', {d: `M${ox},${oy - bl / 2 + 3} L${ox + bw / 3},${oy + bl / 6} L${ox - bw / 3},${oy + bl / 6} z`}));
      const axLen = Math.max(1 * s, 36);
      const marker = `url(#arrow-${this.name})`;
      this.robotLayer.append(svg('line', {class: 'ax', x1: ox, y1: oy, x2: ox, y2: oy - axLen, 'marker-end': marker}));
      this.robotLayer.append(svg('line', {class: 'ax', x1: ox, y1: oy, x2: ox - axLen, y2: oy, 'marker-end': marker}));
      this.robotLayer.append(svg('text', {x: ox + 5, y: oy - axLen + 4, text: 'x'}));
      this.robotLayer.append(svg('text', {x: ox - axLen - 2, y: oy - 6, text: 'y'}));
      // Scale bar.
      const barM = major;
      this.scaleLayer.append(svg('line', {x1: 12, x2: 12 + barM * s, y1: H - 14, y2: H - 14}));
      this.scaleLayer.append(svg('text', {x: 12, y: H - 20, text: `${barM} m (grid ${step} m)`}));
    }

    // Picks the range so that everything drawn fits, with hysteresis.
    fitRange(points) {
      let need = 0;
      const back = (H - ORIGIN_Y) / ORIGIN_Y;   // metres behind per metre ahead
      const side = (W / 2) / ORIGIN_Y;          // metres to each side per metre ahead
      for (const [x, y, r] of points) {
        if (!Number.isFinite(x) || !Number.isFinite(y)) continue;
        const pad = Math.min(r || 0, 5) + 0.5;
        need = Math.max(need, x + pad, (-x + pad) / back, (Math.abs(y) + pad) / side);
      }
      let range = RANGES_M.find((r) => r >= need) || RANGES_M[RANGES_M.length - 1];
      const i = RANGES_M.indexOf(this.rangeM);
      if (range < this.rangeM && i > 0 && need > 0.8 * RANGES_M[i - 1]) range = this.rangeM;
      if (range !== this.rangeM) {
        this.rangeM = range;
        this.drawGrid();
      }
    }

    setEllipse(kind, estimate, classes, tip) {
      const e = this.est[kind];
      const ell = estimate && G.ellipseFromCovariance(estimate.cov);
      if (!estimate || !ell || !estimate.pos) {
        e.ellipse.setAttribute('visibility', 'hidden');
        e.ellipse.setAttribute('data-visible', 'false');
        e.mean.setAttribute('visibility', 'hidden');
        return;
      }
      const v = this.view();
      const [cx, cy] = v.toScreen(estimate.pos.x, estimate.pos.y);
      const deg = G.screenAngleDeg(ell.angle_rad);
      const attrs = {
        cx: cx.toFixed(2), cy: cy.toFixed(2),
        rx: Math.max(ell.semi_major * v.scale, 1).toFixed(2), ry: Math.max(ell.semi_minor * v.scale, 1).toFixed(2),
        transform: `rotate(${deg.toFixed(2)} ${cx.toFixed(2)} ${cy.toFixed(2)})`,
        visibility: 'visible', 'data-visible': 'true',
        'data-x': estimate.pos.x.toFixed(4), 'data-y': estimate.pos.y.toFixed(4),
        'data-semi-major': ell.semi_major.toFixed(4), 'data-semi-minor': ell.semi_minor.toFixed(4),
        'data-angle-rad': ell.angle_rad.toFixed(4),
      };
      for (const [k, val] of Object.entries(attrs)) e.ellipse.setAttribute(k, val);
      e.ellipse.setAttribute('class', `est ${kind} ${classes || ''}`.trim());
      e.mean.setAttribute('cx', cx.toFixed(2));
      e.mean.setAttribute('cy', cy.toFixed(2));
      e.mean.setAttribute('visibility', 'visible');
      e.title.textContent = `${tip}: (${fmt(estimate.pos.x)}, ${fmt(estimate.pos.y)}) m, 95 % semi-axes ` +
        `${fmt(ell.semi_major, 3)} x ${fmt(ell.semi_minor, 3)} m at ${fmt(ell.angle_rad * 180 / Math.PI, 0)} deg`;
    }

    drawTopView() {
      const pd = this.poseData;
      const pose = pd && pd.pose;
      const active = pose && ACTIVE_STATES.has(pose.state);
      const points = [];
      const sources = (pd && pd.sources) || {};
      for (const t of this.tracks) {
        const e = G.ellipseFromCovariance(t.position_covariance_m2);
        points.push([t.position_m.x, t.position_m.y, e ? e.semi_major : 0]);
      }
      for (const s of Object.values(sources)) {
        const e = G.ellipseFromCovariance(s.position_covariance_m2);
        points.push([s.position_m.x, s.position_m.y, e ? e.semi_major : 0]);
      }
      if (active) points.push([pose.position_m.x, pose.position_m.y, 0]);
      this.fitRange(points);

      const v = this.view();
      const m = pose && pose.measurement_time_ms;
      const estimates = {};
      for (const [kind, sensor] of [['uwb', 'SENSOR_UWB'], ['camera', 'SENSOR_CAMERA']]) {
        const s = sources[sensor];
        if (!s) {
          this.setEllipse(kind, null);
          continue;
        }
        const stale = Number.isFinite(m) && Number.isFinite(s.measurement_time_ms) && m - s.measurement_time_ms > SOURCE_STALE_MS;
        const cls = [s.used ? '' : 'rejected', stale ? 'stale' : ''].join(' ').trim();
        estimates[kind] = {pos: s.position_m, cov: s.position_covariance_m2, classes: cls, stale};
        this.setEllipse(kind, estimates[kind], cls,
          `${kind}${s.used ? '' : ' (rejected by the gate)'}${s.obstructed ? ' (obstructed)' : ''}`);
      }
      if (active) estimates.fused = {pos: pose.position_m, cov: pose.position_covariance_m2, classes: ''};
      this.setEllipse('fused', estimates.fused || null, '', 'fused');
      this.drawZoom(estimates);
      if (!pose) this.noData.textContent = 'no target pose';
      else if (!active) this.noData.textContent = `target: ${shortState(pose.state)}`;
      else this.noData.textContent = '';

      // Tracks.
      const followedTrack = pose && pose.track;
      const followedOperator = pose && pose.operator;
      const seen = new Set();
      this.trackNodes = this.trackNodes || new Map();
      for (const t of this.tracks) {
        seen.add(t.id);
        let node = this.trackNodes.get(t.id);
        if (!node) {
          node = {
            g: svg('g', {class: 'track', 'data-track-id': t.id}),
            cov: svg('ellipse', {class: 'track-cov', 'data-track-id': t.id}),
          };
          node.body = svg('circle', {class: 'body', r: 6});
          node.vel = svg('line', {class: 'vel', x1: 0, y1: 0, x2: 0, y2: 0});
          node.label = svg('text', {x: 9, y: -8});
          node.title = svg('title');
          node.g.append(node.vel, node.body, node.label, node.title);
          this.trackNodes.set(t.id, node);
          this.trackLayer.append(node.g);
          this.trackCovLayer.append(node.cov);
        }
        const [px, py] = v.toScreen(t.position_m.x, t.position_m.y);
        const followed = (followedTrack && t.id === followedTrack) ||
          (!followedTrack && followedOperator && t.operator === followedOperator);
        const cls = ['track', shortState(t.status), t.operator ? 'identified' : 'unknown', followed ? 'followed' : '']
          .join(' ').trim();
        node.g.setAttribute('class', cls);
        node.g.setAttribute('transform', `translate(${px.toFixed(2)},${py.toFixed(2)})`);
        node.g.setAttribute('data-x', t.position_m.x.toFixed(4));
        node.g.setAttribute('data-y', t.position_m.y.toFixed(4));
        node.g.setAttribute('data-operator', t.operator || '');
        const vel = t.velocity_mps || {x: 0, y: 0};
        node.vel.setAttribute('x2', (-vel.y * v.scale).toFixed(2));
        node.vel.setAttribute('y2', (-vel.x * v.scale).toFixed(2));
        node.vel.setAttribute('marker-end', `url(#arrow-${this.name})`);
        const who = t.operator ? shortOperator(t.operator) : 'unknown';
        node.label.textContent = `${t.id.replace(/^tracks\//, '#')} ${who} ${fmt(t.identity_confidence)}`;
        node.title.textContent = `${t.id} ${shortState(t.status)}: ${who}, confidence ${fmt(t.identity_confidence, 3)}` +
          `${t.has_uwb ? ', UWB tag' : ''}`;
        const ell = G.ellipseFromCovariance(t.position_covariance_m2);
        if (ell) {
          node.cov.setAttribute('cx', px.toFixed(2));
          node.cov.setAttribute('cy', py.toFixed(2));
          node.cov.setAttribute('rx', Math.max(ell.semi_major * v.scale, 0.5).toFixed(2));
          node.cov.setAttribute('ry', Math.max(ell.semi_minor * v.scale, 0.5).toFixed(2));
          node.cov.setAttribute('transform', `rotate(${G.screenAngleDeg(ell.angle_rad).toFixed(2)} ${px.toFixed(2)} ${py.toFixed(2)})`);
        }
      }
      for (const [id, node] of this.trackNodes) {
        if (!seen.has(id)) {
          node.g.remove();
          node.cov.remove();
          this.trackNodes.delete(id);
        }
      }
    }

    // ---------------------------------------------------------- side cards

    drawTarget() {
      const pd = this.poseData;
      const pose = pd && pd.pose;
      const target = this.target || (pose ? {operator: pose.operator, state: pose.state} : null);
      const rows = [];
      const add = (k, v, cls) => rows.push(el('dt', {text: k}), el('dd', {class: cls || ''}, v));
      const state = (pose && pose.state) || (target && target.state) || '';
      add('operator', el('span', {class: 'operator-name', text: target && target.operator ? target.operator : '(none)'}));
      add('state', el('span', {class: 'badge target-state', 'data-state': state, text: state || '–'}));
      const reason = pd && pd.last_reason;
      add('state reason', el('span', {class: 'state-reason',
        text: reason ? `${reason.text}${pose && Number.isFinite(reason.time_ms) && Number.isFinite(pose.measurement_time_ms)
          ? ` (${age(pose.measurement_time_ms - reason.time_ms)} ago)` : ''}` : '–'}));
      if (pose) {
        add('identity confidence', fmt(pose.identity_confidence, 3));
        if (ACTIVE_STATES.has(pose.state)) {
          const e = G.ellipseFromCovariance(pose.position_covariance_m2);
          add('position', `x ${fmt(pose.position_m.x)} m, y ${fmt(pose.position_m.y)} m`);
          add('95 % ellipse', e ? `${fmt(e.semi_major, 3)} x ${fmt(e.semi_minor, 3)} m` : '–');
          if (pose.has_velocity) add('velocity', `${fmt(pose.velocity_mps.x)}, ${fmt(pose.velocity_mps.y)} m/s`);
        }
        add('track', pose.track || '–');
        const seq = pd.sequence || {};
        add('sequence', `${pose.sequence}${seq.gaps ? ` (stream limited to 25 Hz: ${seq.gaps} skipped)` : ''}`);
        if (pose.frame && pose.frame !== 'robot') add('frame', `unexpected frame "${pose.frame}"`, 'error');
      }
      this.targetCard.replaceChildren(...rows);
    }

    drawLatency() {
      const pd = this.poseData;
      const lat = (pd && pd.latency) || {};
      const rows = [
        ['publish − measurement', lat.pose_publish],
        ['dashboard receipt − measurement', lat.pose_receipt],
        ['dashboard receipt − publish', lat.pose_transport],
        ['page receipt − measurement', this.pageLatency.summary()],
        ['tracks: publish − measurement', lat.tracks_publish],
        ['tracks: dashboard receipt − measurement', lat.tracks_receipt],
      ];
      const keys = ['pose_publish', 'pose_receipt', 'pose_transport', 'page', 'tracks_publish', 'tracks_receipt'];
      this.latencyBody.replaceChildren(...rows.map(([label, s], i) => el('tr', {'data-latency': keys[i]},
        el('td', {text: label}),
        el('td', {class: 'num last', text: s ? `${fmt(s.last_ms, 1)} ms` : '–'}),
        el('td', {class: 'num', text: s ? `${fmt(s.mean_ms, 1)} ms` : '–'}),
        el('td', {class: 'num', text: s ? `${fmt(s.max_ms, 1)} ms` : '–'}))));
    }

    drawStatus() {
      const st = this.status;
      if (!st) {
        this.sensorsBody.replaceChildren(el('tr', {}, el('td', {colspan: 8, class: 'muted', text: 'no status yet'})));
        this.systemLine.textContent = '';
        return;
      }
      const now = Date.now();
      this.sensorsBody.replaceChildren(...(st.sensors || []).map((s) => el('tr', {'data-sensor': s.id},
        el('td', {class: 'mono', text: s.id}),
        el('td', {}, el('span', {class: 'badge state', 'data-state': s.state, text: shortState(s.state)})),
        el('td', {class: 'num rate', text: fmt(s.rate_hz, 1)}),
        el('td', {class: 'num', text: s.measurements}),
        el('td', {class: 'num errors', text: s.errors}),
        el('td', {class: 'num', text: s.rejected}),
        el('td', {class: 'num', text: s.last_measurement_time_ms ? `${age(now - s.last_measurement_time_ms)} ago` : '–'}),
        el('td', {class: 'muted', text: s.detail || ''}))));
      const up = st.start_time_ms ? age(now - st.start_time_ms) : '–';
      this.systemLine.textContent = `tetherd ${st.version} · source ${st.source} · up ${up} · ` +
        `${st.poses_published} poses · ${st.subscribers} subscribers · ${st.tracks} tracks · ` +
        `fusion rejections ${st.fusion_rejections} · gated UWB ${st.gated_uwb}, camera ${st.gated_camera} · ` +
        `late ${st.late_measurements}` + (Number(st.clock_resets) ? ` · clock resets ${st.clock_resets}` : '');
    }

    drawTracks() {
      const followed = this.poseData && this.poseData.pose && this.poseData.pose.track;
      const tracks = [...this.tracks].sort((a, b) => Number(a.id.split('/')[1]) - Number(b.id.split('/')[1]));
      if (!tracks.length) {
        this.tracksBody.replaceChildren(el('tr', {}, el('td', {colspan: 8, class: 'muted', text: 'no tracks'})));
        return;
      }
      this.tracksBody.replaceChildren(...tracks.map((t) => el('tr', {'data-track-id': t.id,
        class: t.id === followed ? 'followed' : ''},
      el('td', {class: 'mono', text: t.id}),
      el('td', {text: shortState(t.status)}),
      el('td', {class: 'identity', text: t.operator || 'unknown'}),
      el('td', {class: 'num confidence', text: fmt(t.identity_confidence, 3)}),
      el('td', {class: 'num', text: fmt(t.position_m.x)}),
      el('td', {class: 'num', text: fmt(t.position_m.y)}),
      el('td', {class: 'num', text: fmt(Math.hypot(t.velocity_mps.x, t.velocity_mps.y))}),
      el('td', {text: t.has_uwb ? 'yes' : ''}))));
    }

    drawOperators() {
      const ops = this.operators;
      if (!ops) {
        this.operatorsKey = null;
        this.operatorsBody.replaceChildren(el('tr', {}, el('td', {colspan: 5, class: 'muted', text: 'loading…'})));
        return;
      }
      const followed = this.target && this.target.operator;
      const key = JSON.stringify([ops, followed]);
      if (key === this.operatorsKey) return;  // unchanged: keep the rows (and a click in progress)
      this.operatorsKey = key;
      this.operatorsBody.replaceChildren(...ops.map((op) => el('tr', {'data-operator': op.name,
        class: op.name === followed ? 'followed' : ''},
      el('td', {class: 'mono', text: op.name}),
      el('td', {text: op.display_name}),
      el('td', {class: 'num face-templates', text: String(op.face_templates)}),
      el('td', {class: 'num body-templates', text: String(op.body_templates)}),
      el('td', {},
        el('button', {type: 'button', class: 'follow', text: op.name === followed ? 'following' : 'Follow',
          onclick: () => this.setTarget(op.name)}),
        ' ',
        el('button', {type: 'button', class: 'add-photos', text: 'Add photos',
          onclick: () => this.pickPhotos(op.name)}),
        ' ',
        el('button', {type: 'button', class: 'delete danger', text: 'Delete',
          onclick: () => this.deleteOperator(op.name)})))));
    }

    // More photos for an existing operator (UploadEnrollmentImages).
    pickPhotos(name) {
      const input = el('input', {type: 'file', accept: 'image/jpeg,image/png', multiple: '', class: 'photo-picker',
        hidden: ''});
      input.addEventListener('change', async () => {
        const files = [...input.files];
        input.remove();
        if (!files.length) return;
        this.enrollStatus.textContent = `uploading ${files.length} photo(s) for ${name}…`;
        const result = await this.run(`add photos to ${name}`, async () => {
          const images = await Promise.all(files.map(async (f) => ({name: f.name, data: await readFileBase64(f)})));
          return api('POST', `${this.base()}/operators/${encodeURIComponent(shortOperator(name))}/images`, {images});
        });
        this.enrollStatus.textContent = result
          ? `${result.name}: ${result.face_templates} face, ${result.body_templates} body templates`
          : 'upload failed (see above)';
        if (result) await this.refreshOperators();
      });
      this.section.append(input);
      input.click();
    }

    drawLink(link) {
      this.link = link;
      const state = link.connected ? 'connected' : (link.last_error ? 'disconnected' : 'connecting');
      this.linkBadge.dataset.state = state;
      this.linkBadge.textContent = state;
      this.section.classList.toggle('offline', !link.connected);
      if (!link.connected && link.last_error) {
        const retry = link.next_retry_ms ? Math.max(0, link.next_retry_ms - Date.now()) : null;
        this.linkDetail.textContent = `${link.last_error.code}: ${link.last_error.message}` +
          (retry !== null ? ` — retrying in ${age(retry)}` : '');
      } else {
        this.linkDetail.textContent = link.reconnects ? `reconnected ${link.reconnects}×` : '';
      }
    }

    // ---------------------------------------------------------- actions

    showError(what, err) {
      const code = (err && err.code) || 'UNKNOWN';
      const message = (err && err.message) || String(err);
      const e = el('div', {class: 'error', 'data-code': code},
        el('span', {class: 'code', text: code}),
        el('span', {class: 'message', text: message}),
        el('span', {class: 'what', text: `(${what})`}),
        el('button', {type: 'button', title: 'dismiss', text: '×', onclick: () => e.remove()}));
      this.errors.prepend(e);
      while (this.errors.children.length > MAX_ERRORS) this.errors.lastChild.remove();
    }

    async run(what, fn) {
      try {
        return await fn();
      } catch (err) {
        this.showError(what, err);
        return undefined;
      }
    }

    async enroll(form) {
      const id = form.elements.operator_id.value.trim();
      const displayName = form.elements.display_name.value.trim();
      const files = [...form.elements.photos.files];
      this.enrollStatus.textContent = files.length ? `enrolling ${id}…` : `creating ${id}…`;
      const result = await this.run(files.length ? `enroll ${id}` : `create ${id}`, async () => {
        // Without photos: only CreateOperator (add photos later, or enroll live).
        if (!files.length) {
          return api('POST', `${this.base()}/operators`, {operator_id: id, display_name: displayName});
        }
        const images = await Promise.all(files.map(async (f) => ({name: f.name, data: await readFileBase64(f)})));
        return api('POST', `${this.base()}/enroll`, {operator_id: id, display_name: displayName, images});
      });
      if (result) {
        this.enrollStatus.textContent = files.length
          ? `enrolled ${result.name}: ${result.face_templates} face, ${result.body_templates} body templates`
          : `created ${result.name} without templates: add photos to enroll`;
        form.reset();
        await this.refreshOperators();
      } else {
        this.enrollStatus.textContent = 'enrollment failed (see above)';
      }
    }

    async refreshOperators() {
      const res = await this.run('list operators', () => api('GET', `${this.base()}/operators`));
      if (res) {
        this.operators = res.operators;
        this.drawOperators();
      }
    }

    async deleteOperator(name) {
      const id = shortOperator(name);
      const ok = await this.run(`delete ${name}`, () =>
        api('DELETE', `${this.base()}/operators/${encodeURIComponent(id)}`));
      if (ok) await this.refreshOperators();
    }

    async setTarget(name) {
      const t = await this.run(`follow ${name}`, () => api('PUT', `${this.base()}/target`, {operator: name}));
      if (t) this.onTarget(t);
    }

    async clearTarget() {
      const t = await this.run('clear target', () => api('DELETE', `${this.base()}/target`));
      if (t) this.onTarget(t);
    }

    // ---------------------------------------------------------- updates

    onPose(data) {
      this.poseData = data;
      const m = data.pose && data.pose.measurement_time_ms;
      if (Number.isFinite(m)) this.pageLatency.add(Date.now(), Date.now() - m);
      this.scheduleDraw();
    }

    onTracks(data) {
      this.tracks = data.tracks || [];
      this.scheduleDraw();
    }

    onTarget(t) {
      const changed = !this.target || this.target.operator !== t.operator;
      this.target = t;
      if (changed) this.drawOperators();
      this.scheduleDraw();
    }

    scheduleDraw() {
      if (this.drawPending) return;
      this.drawPending = true;
      requestAnimationFrame(() => {
        this.drawPending = false;
        this.drawTopView();
        this.drawTarget();
        this.drawLatency();
        this.drawTracks();
      });
    }

    update(snap) {
      if (snap.link) this.drawLink(snap.link);
      if (snap.pose) this.poseData = snap.pose;
      if (snap.tracks) this.tracks = snap.tracks.tracks || [];
      this.status = snap.status;
      this.target = snap.target;
      this.operators = snap.operators;
      this.drawStatus();
      this.drawOperators();
      this.drawTopView();
      this.drawTarget();
      this.drawLatency();
      this.drawTracks();
    }
  }

  // ------------------------------------------------------------ events

  function connect() {
    const es = new EventSource('events');
    const on = (event, fn) => es.addEventListener(event, (e) => {
      const msg = JSON.parse(e.data);
      const p = panels.get(msg.robot);
      if (p) fn(p, msg.data);
    });
    es.addEventListener('init', (e) => {
      const {robots} = JSON.parse(e.data);
      for (const snap of robots) {
        const p = panels.get(snap.name);
        if (p) p.update(snap);
        else panels.set(snap.name, new Panel(snap));
      }
      live.dataset.state = 'connected';
      live.textContent = 'live';
    });
    on('pose', (p, d) => p.onPose(d));
    on('tracks', (p, d) => p.onTracks(d));
    on('status', (p, d) => {
      p.status = d;
      p.drawStatus();
    });
    on('target', (p, d) => p.onTarget(d));
    on('operators', (p, d) => {
      p.operators = d;
      p.drawOperators();
    });
    on('link', (p, d) => p.drawLink(d));
    es.onerror = () => {
      live.dataset.state = 'disconnected';
      live.textContent = 'dashboard server unreachable; retrying';
    };
  }

  // Keep the "retrying in" countdowns moving.
  setInterval(() => {
    for (const p of panels.values()) if (p.link && !p.link.connected) p.drawLink(p.link);
  }, 500);

  connect();
}());
