// TLS, mutual TLS and the bearer token against a small grpc-js Tracker server
// whose handlers check the metadata (certificates made with the openssl CLI).
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import * as fs from "node:fs";
import * as os from "node:os";
import * as path from "node:path";
import { after, before, describe, test } from "node:test";
import * as grpc from "@grpc/grpc-js";
import {
  DeadlineExceeded,
  errorClassFor,
  makeError,
  PermissionDenied,
  Status,
  TargetPose,
  TargetState,
  TetherClient,
  TetherError,
  TrackerServer,
  TrackerService,
  Unauthenticated,
  Unavailable,
  CODE_NAMES,
  toTetherError,
} from "../src/index";

function hasOpenssl(): boolean {
  try {
    execFileSync("openssl", ["version"], { stdio: "ignore" });
    return true;
  } catch {
    return false;
  }
}
const skip = hasOpenssl() ? false : "the openssl CLI is not installed (needed to make test certificates)";

const TOKEN = "s3cret-token";
const READONLY_TOKEN = "read-only";

interface Pki {
  dir: string;
  ca: string;
  serverCert: string;
  serverKey: string;
  clientCert: string;
  clientKey: string;
}

function makePki(): Pki {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), "tether-ts-tls-"));
  const f = (n: string) => path.join(dir, n);
  const ssl = (...args: string[]) => execFileSync("openssl", args, { cwd: dir, stdio: ["ignore", "ignore", "pipe"] });
  // A self-signed CA, then a server certificate (localhost, 127.0.0.1) and a client certificate signed by it.
  ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=Tether Test CA",
    "-keyout", f("ca.key"), "-out", f("ca.crt"));
  fs.writeFileSync(f("server.ext"), "subjectAltName=DNS:localhost,IP:127.0.0.1\nextendedKeyUsage=serverAuth\n");
  ssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost", "-keyout", f("server.key"), "-out", f("server.csr"));
  ssl("x509", "-req", "-in", f("server.csr"), "-CA", f("ca.crt"), "-CAkey", f("ca.key"), "-CAcreateserial",
    "-days", "2", "-extfile", f("server.ext"), "-out", f("server.crt"));
  fs.writeFileSync(f("client.ext"), "extendedKeyUsage=clientAuth\n");
  ssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=tether-test-client", "-keyout", f("client.key"), "-out", f("client.csr"));
  ssl("x509", "-req", "-in", f("client.csr"), "-CA", f("ca.crt"), "-CAkey", f("ca.key"), "-CAcreateserial",
    "-days", "2", "-extfile", f("client.ext"), "-out", f("client.crt"));
  return { dir, ca: f("ca.crt"), serverCert: f("server.crt"), serverKey: f("server.key"),
    clientCert: f("client.crt"), clientKey: f("client.key") };
}

/** UNAUTHENTICATED without the right bearer token; PERMISSION_DENIED for the read-only one on writes. */
function authorize(md: grpc.Metadata, write = false): grpc.ServiceError | null {
  const auth = md.get("authorization");
  const err = (code: Status, details: string) =>
    Object.assign(new Error(details), { code, details, metadata: new grpc.Metadata() }) as grpc.ServiceError;
  if (auth.length !== 1) return err(Status.UNAUTHENTICATED, "missing authorization metadata");
  if (auth[0] === `Bearer ${READONLY_TOKEN}`) return write ? err(Status.PERMISSION_DENIED, "read-only token") : null;
  if (auth[0] !== `Bearer ${TOKEN}`) return err(Status.UNAUTHENTICATED, `bad token ${String(auth[0])}`);
  return null;
}

function pose(sequence: number): TargetPose {
  return TargetPose.fromPartial({
    sequence, frame: "robot", state: TargetState.TARGET_STATE_TRACKING, operator: "operators/test",
    positionM: { x: 1, y: 2 }, positionCovarianceM2: { xx: 0.1, xy: 0, yy: 0.1 },
  });
}

async function startServer(creds: grpc.ServerCredentials): Promise<{ server: grpc.Server; port: number }> {
  const server = new grpc.Server();
  const unimplemented = (_call: unknown, cb: (e: grpc.ServiceError) => void) =>
    cb(Object.assign(new Error("not in the test server"), { code: Status.UNIMPLEMENTED, details: "not in the test server", metadata: new grpc.Metadata() }));
  const impl: TrackerServer = {
    createOperator: unimplemented,
    getOperator: unimplemented,
    listOperators: unimplemented,
    deleteOperator: unimplemented,
    enrollOperator: (call) => call.destroy(new Error("unimplemented")),
    uploadEnrollmentImages: unimplemented,
    identifyImage: unimplemented,
    listTracks: unimplemented,
    streamTracks: (call) => call.destroy(new Error("unimplemented")),
    getTarget: unimplemented,
    clearTarget: unimplemented,
    getSystemStatus: (call, cb) => {
      const e = authorize(call.metadata);
      if (e) return cb(e);
      // Echo the client certificate's subject when there is one (mutual TLS).
      const peer = (call as unknown as { getAuthContext?: () => { sslPeerCertificate?: { subject?: { CN?: string } } } })
        .getAuthContext?.();
      cb(null, { version: "test", source: peer?.sslPeerCertificate?.subject?.CN ?? "no-client-cert", sensors: [],
        posesPublished: 0, subscribers: 0, fusionRejections: 0, gatedUwb: 0, gatedCamera: 0,
        lateMeasurements: 0, tracks: 0, clockResets: 0, startTime: undefined });
    },
    setTarget: (call, cb) => {
      const e = authorize(call.metadata, true);
      if (e) return cb(e);
      cb(null, { operator: call.request.operator, state: TargetState.TARGET_STATE_SEARCHING });
    },
    streamTargetPose: (call) => {
      const e = authorize(call.metadata);
      if (e) {
        call.emit("error", e);
        return;
      }
      let seq = 1;
      const timer = setInterval(() => call.write(pose(seq++)), 10);
      call.on("cancelled", () => clearInterval(timer));
      call.on("close", () => clearInterval(timer));
    },
    publishOdometry: (call, cb) => {
      const e = authorize(call.metadata, true);
      if (e) {
        call.on("data", () => undefined);
        return cb(e);
      }
      let n = 0;
      call.on("data", () => n++);
      call.on("end", () => cb(null, { accepted: n }));
    },
  };
  server.addService(TrackerService, impl);
  const port = await new Promise<number>((resolve, reject) =>
    server.bindAsync("127.0.0.1:0", creds, (err, p) => (err ? reject(err) : resolve(p))));
  return { server, port };
}

describe("TLS and bearer token", { skip }, () => {
  let pki: Pki;
  let tls: { server: grpc.Server; port: number };
  let mtls: { server: grpc.Server; port: number };

  before(async () => {
    pki = makePki();
    const ca = fs.readFileSync(pki.ca);
    const keyCert = [{ cert_chain: fs.readFileSync(pki.serverCert), private_key: fs.readFileSync(pki.serverKey) }];
    tls = await startServer(grpc.ServerCredentials.createSsl(null, keyCert, false));
    mtls = await startServer(grpc.ServerCredentials.createSsl(ca, keyCert, true));
  });
  after(() => {
    tls?.server.forceShutdown();
    mtls?.server.forceShutdown();
    if (pki) fs.rmSync(pki.dir, { recursive: true, force: true });
  });

  test("TLS with a CA file and the token on unary, server- and client-streaming calls", async () => {
    const c = new TetherClient(`localhost:${tls.port}`, { tls: { caFile: pki.ca }, token: TOKEN, deadlineMs: 5000 });
    try {
      const s = await c.getSystemStatus();
      assert.equal(s.version, "test");
      assert.equal(s.source, "no-client-cert");
      assert.equal((await c.setTarget("operators/test")).operator, "operators/test");
      const poses = await c.watchTargetPose().take(3);
      assert.deepEqual(poses.map((p) => p.sequence), [1, 2, 3]);
      const odo = await c.publishOdometry([{ time: new Date(), frame: "odom" }, { time: new Date(), frame: "odom" }]);
      assert.equal(odo.accepted, 2);
    } finally {
      c.close();
    }
  });

  test("an IP target verifies against the certificate's IP SAN; serverName overrides", async () => {
    const c = new TetherClient(`127.0.0.1:${tls.port}`, { tls: { ca: fs.readFileSync(pki.ca) }, token: TOKEN });
    const c2 = new TetherClient(`127.0.0.1:${tls.port}`, { tls: { caFile: pki.ca, serverName: "localhost" }, token: TOKEN });
    try {
      assert.equal((await c.getSystemStatus()).version, "test");
      assert.equal((await c2.getSystemStatus()).version, "test");
    } finally {
      c.close();
      c2.close();
    }
  });

  test("a missing or wrong token is Unauthenticated, a read-only one PermissionDenied", async () => {
    const none = new TetherClient(`localhost:${tls.port}`, { tls: { caFile: pki.ca }, deadlineMs: 5000 });
    const wrong = new TetherClient(`localhost:${tls.port}`, { tls: { caFile: pki.ca }, token: "nope", deadlineMs: 5000 });
    const ro = new TetherClient(`localhost:${tls.port}`, { tls: { caFile: pki.ca }, token: READONLY_TOKEN, deadlineMs: 5000 });
    try {
      await assert.rejects(none.getSystemStatus(), Unauthenticated);
      await assert.rejects(wrong.getSystemStatus(), (e: unknown) => {
        assert.ok(e instanceof Unauthenticated);
        assert.equal(e.codeName, "UNAUTHENTICATED");
        assert.match(e.details, /bad token Bearer nope/);
        return true;
      });
      // Not retried: a watch ends with the typed error.
      await assert.rejects(wrong.watchTargetPose().take(1), Unauthenticated);
      assert.equal((await ro.getSystemStatus()).version, "test");
      await assert.rejects(ro.setTarget("operators/test"), PermissionDenied);
      await assert.rejects(ro.publishOdometry([{ time: new Date() }]), PermissionDenied);
    } finally {
      none.close();
      wrong.close();
      ro.close();
    }
  });

  test("an untrusted server certificate is refused", async () => {
    // Without the test CA (system roots only) the handshake fails: Unavailable.
    const c = new TetherClient(`localhost:${tls.port}`, { tls: true, token: TOKEN, deadlineMs: 3000 });
    const plain = new TetherClient(`localhost:${tls.port}`, { token: TOKEN, deadlineMs: 3000 });
    try {
      await assert.rejects(c.getSystemStatus(), (e: unknown) => e instanceof Unavailable || e instanceof DeadlineExceeded);
      await assert.rejects(plain.getSystemStatus(), (e: unknown) => e instanceof TetherError);
    } finally {
      c.close();
      plain.close();
    }
  });

  test("mutual TLS: the client certificate is presented and required", async () => {
    const c = new TetherClient(`localhost:${mtls.port}`, {
      tls: { caFile: pki.ca, certFile: pki.clientCert, keyFile: pki.clientKey }, token: TOKEN, deadlineMs: 5000,
    });
    const noCert = new TetherClient(`localhost:${mtls.port}`, { tls: { caFile: pki.ca }, token: TOKEN, deadlineMs: 3000 });
    try {
      const s = await c.getSystemStatus();
      assert.equal(s.source, "tether-test-client");
      await assert.rejects(noCert.getSystemStatus(), (e: unknown) => e instanceof Unavailable || e instanceof DeadlineExceeded);
    } finally {
      c.close();
      noCert.close();
    }
    assert.throws(() => new TetherClient("localhost:1", { tls: { certFile: pki.clientCert } }), /needs its key/);
    assert.throws(() => new TetherClient("localhost:1", { tls: { caFile: path.join(pki.dir, "missing.crt") } }), /cannot read/);
    assert.throws(() => new TetherClient("localhost:1", { token: "two\nlines" }), /single line/);
  });
});

describe("error classes", () => {
  test("one subclass per status code, with code, codeName, details and method", () => {
    for (const [code, name] of Object.entries(CODE_NAMES)) {
      const c = Number(code) as Status;
      if (c === Status.OK) continue;
      const e = makeError(c, "details here", "SomeMethod");
      assert.ok(e instanceof TetherError);
      assert.ok(e instanceof errorClassFor(c));
      assert.notEqual(errorClassFor(c), TetherError, `${name} has its own class`);
      assert.equal(e.codeName, name);
      assert.equal(e.details, "details here");
      assert.equal(e.method, "SomeMethod");
      assert.equal(e.message, `SomeMethod: ${name}: details here`);
    }
    const fromGrpc = toTetherError({ code: Status.NOT_FOUND, details: "x", metadata: new grpc.Metadata() }, "GetOperator");
    assert.equal(fromGrpc.constructor.name, "NotFound");
    assert.equal(toTetherError(new Error("boom")).codeName, "UNKNOWN");
  });
});
