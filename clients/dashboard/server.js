#!/usr/bin/env node
'use strict';
// The Tether dashboard: one web page for one or more tetherd robots.
//
//   node clients/dashboard/server.js --robot r1=127.0.0.1:50051 [--robot r2=HOST:PORT ...]
//                                    [--port 8080] [--host 127.0.0.1] [--config FILE]
//                                    [--proto-dir DIR]
//
// Subscribes to each robot over gRPC (lib/robot.js) and pushes what it sees to
// the browser with server-sent events (GET /events); the page (public/) calls
// the JSON API below for operator management and target selection. See
// README.md.

const fs = require('node:fs');
const http = require('node:http');
const path = require('node:path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');
const {RobotLink, describeError} = require('./lib/robot');

const PUBLIC_DIR = path.join(__dirname, 'public');
const MAX_BODY_BYTES = 48 * 1024 * 1024;  // photos arrive base64-encoded in JSON
const SSE_MAX_BUFFERED = 1024 * 1024;     // a slow page skips pose/track updates past this
const ROBOT_NAME = /^[A-Za-z0-9_.-]{1,64}$/;

const USAGE = `usage: node server.js --robot NAME=HOST:PORT [--robot ...] [--port 8080] [--host 127.0.0.1]
                      [--config FILE] [--proto-dir DIR]
  --robot NAME=HOST:PORT  a tetherd to show (repeat for more robots)
  --config FILE           JSON: {"robots": [{"name": "r1", "address": "HOST:PORT"}], "port": 8080, "host": "127.0.0.1"}
  --port N                HTTP port (0 = any free port; default 8080)
  --host ADDR             HTTP address to listen on (default 127.0.0.1)
  --proto-dir DIR         where tether/v1/tracker.proto is (default: the repository's proto/)
environment: TETHER_DASHBOARD_ROBOTS="r1=HOST:PORT,r2=HOST:PORT", TETHER_DASHBOARD_PORT,
             TETHER_DASHBOARD_HOST, TETHER_PROTO_DIR`;

class UsageError extends Error {}

function parseRobot(spec) {
  const eq = spec.indexOf('=');
  if (eq <= 0) throw new UsageError(`--robot ${spec}: expected NAME=HOST:PORT`);
  const name = spec.slice(0, eq);
  const address = spec.slice(eq + 1);
  if (!ROBOT_NAME.test(name)) throw new UsageError(`--robot ${spec}: NAME must be 1-64 of [A-Za-z0-9_.-]`);
  if (!/^.+:\d{1,5}$/.test(address)) throw new UsageError(`--robot ${spec}: address must be HOST:PORT`);
  return {name, address};
}

function parseArgs(argv, env) {
  const opts = {
    robots: [],
    port: env.TETHER_DASHBOARD_PORT !== undefined ? Number(env.TETHER_DASHBOARD_PORT) : 8080,
    host: env.TETHER_DASHBOARD_HOST || '127.0.0.1',
    protoDir: env.TETHER_PROTO_DIR || path.resolve(__dirname, '..', '..', 'proto'),
  };
  let config = null;
  const given = new Set();
  const value = (i, flag) => {
    if (i >= argv.length) throw new UsageError(`${flag} needs a value`);
    return argv[i];
  };
  for (let i = 0; i < argv.length; i++) {
    let arg = argv[i];
    let inline = null;
    if (arg.startsWith('--') && arg.includes('=') && !arg.startsWith('--robot=')) {
      [arg, inline] = [arg.slice(0, arg.indexOf('=')), arg.slice(arg.indexOf('=') + 1)];
    } else if (arg.startsWith('--robot=')) {
      [arg, inline] = ['--robot', arg.slice('--robot='.length)];
    }
    const next = () => (inline !== null ? inline : value(++i, arg));
    given.add(arg);
    switch (arg) {
      case '--robot': opts.robots.push(parseRobot(next())); break;
      case '--port': opts.port = Number(next()); break;
      case '--host': opts.host = next(); break;
      case '--config': config = next(); break;
      case '--proto-dir': opts.protoDir = next(); break;
      case '-h':
      case '--help': opts.help = true; break;
      default: throw new UsageError(`unknown argument: ${argv[i]}`);
    }
  }
  if (config) {
    let parsed;
    try {
      parsed = JSON.parse(fs.readFileSync(config, 'utf8'));
    } catch (e) {
      throw new UsageError(`--config ${config}: ${e.message}`);
    }
    for (const r of parsed.robots || []) {
      opts.robots.push(parseRobot(`${r.name}=${r.address}`));
    }
    if (parsed.port !== undefined && !given.has('--port')) opts.port = Number(parsed.port);
    if (parsed.host !== undefined && !given.has('--host')) opts.host = parsed.host;
  }
  if (!opts.robots.length && env.TETHER_DASHBOARD_ROBOTS) {
    for (const spec of env.TETHER_DASHBOARD_ROBOTS.split(',').map((s) => s.trim()).filter(Boolean)) {
      opts.robots.push(parseRobot(spec));
    }
  }
  if (opts.help) return opts;
  if (!Number.isInteger(opts.port) || opts.port < 0 || opts.port > 65535) {
    throw new UsageError('--port must be an integer 0-65535');
  }
  if (!opts.robots.length) throw new UsageError('no robots: give --robot NAME=HOST:PORT');
  const names = new Set();
  for (const r of opts.robots) {
    if (names.has(r.name)) throw new UsageError(`robot ${r.name} given twice`);
    names.add(r.name);
  }
  return opts;
}

function loadTracker(protoDir) {
  const file = path.join(protoDir, 'tether', 'v1', 'tracker.proto');
  if (!fs.existsSync(file)) throw new UsageError(`${file} not found (--proto-dir)`);
  const def = protoLoader.loadSync('tether/v1/tracker.proto', {
    includeDirs: [protoDir],
    keepCase: true,  // field names as in the .proto, both ways
    longs: String,
    enums: String,
    defaults: true,
    oneofs: true,
  });
  return grpc.loadPackageDefinition(def).tether.v1.Tracker;
}

// ------------------------------------------------------------ HTTP helpers

const HTTP_FROM_GRPC = {
  INVALID_ARGUMENT: 400, FAILED_PRECONDITION: 400, OUT_OF_RANGE: 400, NOT_FOUND: 404,
  ALREADY_EXISTS: 409, ABORTED: 409, PERMISSION_DENIED: 403, UNAUTHENTICATED: 401,
  RESOURCE_EXHAUSTED: 429, UNIMPLEMENTED: 501, UNAVAILABLE: 503, DEADLINE_EXCEEDED: 504,
  CANCELLED: 499,
};

class HttpError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}

function sendJson(res, status, body) {
  const data = JSON.stringify(body);
  res.writeHead(status, {
    'Content-Type': 'application/json; charset=utf-8',
    'Content-Length': Buffer.byteLength(data),
    'Cache-Control': 'no-store',
  });
  res.end(data);
}

function sendError(res, err) {
  if (err instanceof HttpError) {
    sendJson(res, err.status, {error: {code: err.code, message: err.message}});
    return;
  }
  const e = describeError(err);
  sendJson(res, HTTP_FROM_GRPC[e.code] || 502, {error: e});
}

function readJson(req) {
  return new Promise((resolve, reject) => {
    // Only JSON: a cross-site form cannot send it without a CORS preflight,
    // which this server never grants.
    const type = (req.headers['content-type'] || '').split(';')[0].trim();
    if (type !== 'application/json') {
      reject(new HttpError(415, 'INVALID_ARGUMENT', 'request body must be application/json'));
      req.resume();
      return;
    }
    const chunks = [];
    let size = 0;
    let failed = false;
    req.on('data', (c) => {
      if (failed) return;
      size += c.length;
      if (size > MAX_BODY_BYTES) {
        failed = true;
        reject(new HttpError(413, 'RESOURCE_EXHAUSTED', `request body over ${MAX_BODY_BYTES} bytes`));
        return;
      }
      chunks.push(c);
    });
    req.on('end', () => {
      if (failed) return;
      try {
        resolve(size ? JSON.parse(Buffer.concat(chunks).toString('utf8')) : {});
      } catch (e) {
        reject(new HttpError(400, 'INVALID_ARGUMENT', `request body: ${e.message}`));
      }
    });
    req.on('error', reject);
  });
}

function decodeImages(images) {
  if (!Array.isArray(images) || images.length === 0) {
    throw new HttpError(400, 'INVALID_ARGUMENT', 'images: at least one photo is required');
  }
  return images.map((img, i) => {
    const data = typeof img === 'string' ? img : img && img.data;
    if (typeof data !== 'string' || !data.length) {
      throw new HttpError(400, 'INVALID_ARGUMENT', `images[${i}]: expected base64 data`);
    }
    return Buffer.from(data.replace(/^data:[^,]*,/, ''), 'base64');
  });
}

const STATIC_TYPES = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.svg': 'image/svg+xml',
};

function serveStatic(res, urlPath) {
  const rel = urlPath === '/' ? 'index.html' : urlPath.slice(1);
  const file = path.join(PUBLIC_DIR, path.normalize(rel));
  if (!file.startsWith(PUBLIC_DIR + path.sep) || !STATIC_TYPES[path.extname(file)]) return false;
  let data;
  try {
    data = fs.readFileSync(file);
  } catch {
    return false;
  }
  res.writeHead(200, {
    'Content-Type': STATIC_TYPES[path.extname(file)],
    'Content-Length': data.length,
    'Cache-Control': 'no-cache',
    'X-Content-Type-Options': 'nosniff',
  });
  res.end(data);
  return true;
}

// ------------------------------------------------------------ the dashboard

class Dashboard {
  constructor(robots, TrackerClient) {
    this.links = new Map();
    this.clients = new Set();
    for (const {name, address} of robots) {
      const link = new RobotLink(name, address, TrackerClient);
      for (const event of ['pose', 'tracks', 'status', 'target', 'operators', 'link']) {
        link.on(event, (data) => this.broadcast(event, {robot: name, data}, event === 'pose' || event === 'tracks'));
      }
      this.links.set(name, link);
    }
  }

  start() {
    for (const link of this.links.values()) link.start();
    this.keepalive = setInterval(() => {
      for (const res of this.clients) res.write(': keepalive\n\n');
    }, 15000);
  }

  stop() {
    clearInterval(this.keepalive);
    for (const link of this.links.values()) link.stop();
    for (const res of this.clients) res.end();
  }

  broadcast(event, payload, droppable) {
    if (!this.clients.size) return;
    const frame = `event: ${event}\ndata: ${JSON.stringify(payload)}\n\n`;
    for (const res of this.clients) {
      if (droppable && res.writableLength > SSE_MAX_BUFFERED) continue;
      res.write(frame);
    }
  }

  openEvents(req, res) {
    res.writeHead(200, {
      'Content-Type': 'text/event-stream; charset=utf-8',
      'Cache-Control': 'no-store',
      Connection: 'keep-alive',
      'X-Accel-Buffering': 'no',
    });
    res.write('retry: 1000\n\n');
    const robots = [...this.links.values()].map((l) => l.snapshot());
    res.write(`event: init\ndata: ${JSON.stringify({robots})}\n\n`);
    this.clients.add(res);
    req.on('close', () => this.clients.delete(res));
  }

  robot(name) {
    const link = this.links.get(name);
    if (!link) throw new HttpError(404, 'NOT_FOUND', `no robot named ${name}`);
    return link;
  }

  async handle(req, res) {
    const url = new URL(req.url, 'http://dashboard');
    let parts;
    try {
      parts = url.pathname.split('/').filter(Boolean).map(decodeURIComponent);
    } catch {
      throw new HttpError(400, 'INVALID_ARGUMENT', `malformed path ${url.pathname}`);
    }
    const method = req.method;
    if (method === 'GET' && url.pathname === '/events') return this.openEvents(req, res);
    if (method === 'GET' && url.pathname === '/healthz') return sendJson(res, 200, {ok: true});
    if (method === 'GET' && url.pathname === '/favicon.ico') {
      res.writeHead(204);
      return res.end();
    }
    if (parts[0] !== 'api') {
      if (method === 'GET' && serveStatic(res, url.pathname)) return undefined;
      throw new HttpError(404, 'NOT_FOUND', `${url.pathname} not found`);
    }
    // /api/robots[/NAME/...]
    if (parts[1] !== 'robots') throw new HttpError(404, 'NOT_FOUND', `${url.pathname} not found`);
    if (parts.length === 2 && method === 'GET') {
      return sendJson(res, 200, {robots: [...this.links.values()].map((l) => l.snapshot())});
    }
    const link = this.robot(parts[2]);
    const rest = parts.slice(3);
    if (rest.length > 3) throw new HttpError(404, 'NOT_FOUND', `${url.pathname} not found`);
    const route = `${method} ${rest[0] || ''}${rest.length > 1 ? '/:id' : ''}${rest.length > 2 ? '/' + rest[2] : ''}`;
    const operatorName = rest[1] ? `operators/${rest[1]}` : null;
    switch (route) {
      case 'GET ':
        return sendJson(res, 200, link.snapshot());
      case 'GET operators':
        return sendJson(res, 200, {operators: await link.refreshOperators()});
      case 'POST operators': {
        const body = await readJson(req);
        const op = await link.createOperator(String(body.operator_id ?? ''), String(body.display_name ?? ''));
        link.refreshOperators().catch(() => {});
        return sendJson(res, 200, op);
      }
      case 'POST operators/:id/images': {
        const body = await readJson(req);
        const op = await link.uploadEnrollmentImages(operatorName, decodeImages(body.images));
        link.refreshOperators().catch(() => {});
        return sendJson(res, 200, op);
      }
      case 'DELETE operators/:id': {
        await link.deleteOperator(operatorName);
        link.refreshOperators().catch(() => {});
        return sendJson(res, 200, {deleted: operatorName});
      }
      case 'POST enroll': {
        // CreateOperator then UploadEnrollmentImages; the upload is all or
        // nothing, so an operator created here is deleted again if it fails.
        const body = await readJson(req);
        const images = decodeImages(body.images);
        const op = await link.createOperator(String(body.operator_id ?? ''), String(body.display_name ?? ''));
        try {
          const enrolled = await link.uploadEnrollmentImages(op.name, images);
          return sendJson(res, 200, enrolled);
        } catch (err) {
          await link.deleteOperator(op.name).catch(() => {});
          throw err;
        } finally {
          link.refreshOperators().catch(() => {});
        }
      }
      case 'GET target':
        return sendJson(res, 200, await link.unary('GetTarget', {}));
      case 'PUT target': {
        const body = await readJson(req);
        return sendJson(res, 200, await link.setTarget(String(body.operator ?? '')));
      }
      case 'DELETE target':
        return sendJson(res, 200, await link.clearTarget());
      default:
        throw new HttpError(404, 'NOT_FOUND', `${method} ${url.pathname} not found`);
    }
  }
}

function main() {
  let opts;
  let TrackerClient;
  try {
    opts = parseArgs(process.argv.slice(2), process.env);
    if (opts.help) {
      console.log(USAGE);
      return;
    }
    TrackerClient = loadTracker(opts.protoDir);
  } catch (e) {
    if (!(e instanceof UsageError)) throw e;
    console.error(`dashboard: ${e.message}\n${USAGE}`);
    process.exitCode = 2;
    return;
  }
  const dashboard = new Dashboard(opts.robots, TrackerClient);
  const server = http.createServer((req, res) => {
    dashboard.handle(req, res).catch((err) => {
      if (!res.headersSent) sendError(res, err);
      else res.end();
    });
  });
  server.on('error', (e) => {
    console.error(`dashboard: ${e.message}`);
    process.exit(1);
  });
  server.listen(opts.port, opts.host, () => {
    const {port} = server.address();
    const host = opts.host.includes(':') ? `[${opts.host}]` : opts.host;
    dashboard.start();
    console.log(`dashboard: listening on http://${host}:${port}/ for ${opts.robots
      .map((r) => `${r.name}=${r.address}`).join(', ')}`);
  });
  const shutdown = () => {
    dashboard.stop();
    server.close(() => process.exit(0));
    setTimeout(() => process.exit(0), 1000).unref();
  };
  process.on('SIGINT', shutdown);
  process.on('SIGTERM', shutdown);
}

module.exports = {parseArgs, UsageError};

if (require.main === module) main();
