// Against a real tetherd (env TETHERD) on the built-in simulator: unary calls,
// typed errors, deadlines, streams, enrollment and identity.
import assert from "node:assert/strict";
import * as fs from "node:fs";
import * as os from "node:os";
import * as path from "node:path";
import { after, before, describe, test } from "node:test";
import {
  AlreadyExists,
  Cancelled,
  DeadlineExceeded,
  EnrollmentProgress_Stage,
  InvalidArgument,
  NotFound,
  operatorName,
  readRecording,
  Status,
  TargetState,
  TetherClient,
  TetherError,
  Unavailable,
} from "../src/index";
import { asset, assetsSkipReason, freePort, runToken, sleep, startTetherd, Tetherd, tetherdSkipReason } from "./helpers";

const skip = tetherdSkipReason();
const noAssets = assetsSkipReason();

describe("against tetherd", { skip }, () => {
  let server: Tetherd;
  let client: TetherClient;
  const run = runToken();

  before(async () => {
    server = await startTetherd();
    client = await TetherClient.connect(server.target, { deadlineMs: 10_000 });
  });
  after(async () => {
    client?.close();
    await server?.stop();
  });

  test("system status reports the simulator", async () => {
    const s = await client.getSystemStatus();
    assert.equal(s.source, "simulator");
    assert.match(s.version, /^\d+\.\d+/);
    assert.ok(s.startTime instanceof Date);
    assert.equal(typeof s.posesPublished, "number");
    assert.ok(s.sensors.length >= 1);
  });

  test("operator lifecycle with typed errors", async () => {
    const id = `ts-${run}`;
    const name = operatorName(id);
    const op = await client.createOperator(id, "TypeScript Test");
    assert.equal(op.name, name);
    assert.equal(op.displayName, "TypeScript Test");
    assert.equal(op.faceTemplates, 0);
    assert.ok(op.createTime instanceof Date);

    assert.equal((await client.getOperator(name)).displayName, "TypeScript Test");
    await assert.rejects(client.createOperator(id, "Again"), (e: unknown) => {
      assert.ok(e instanceof AlreadyExists);
      assert.ok(e instanceof TetherError);
      assert.equal(e.code, Status.ALREADY_EXISTS);
      assert.equal(e.codeName, "ALREADY_EXISTS");
      assert.equal(e.method, "CreateOperator");
      assert.match(e.details, /already exists/);
      return true;
    });
    await client.deleteOperator(name);
    await assert.rejects(client.getOperator(name), NotFound);
    await assert.rejects(client.deleteOperator(name), NotFound);
  });

  test("invalid arguments name the field", async () => {
    // Each call starts only when its check does: a call started earlier would
    // reject with nobody listening yet (an unhandled rejection fails the run).
    const cases: [() => Promise<unknown>, string][] = [
      [() => client.createOperator("1bad", "X"), "operator_id: "],
      [() => client.createOperator("good-id", ""), "operator.display_name: "],
      [() => client.getOperator("alice"), "name: "],
      [() => client.setTarget("sim-operator"), "operator: "],
      [() => client.listOperators({ pageSize: 1001 }), "page_size: "],
      [() => client.identifyImage(Buffer.from("not an image")), "image: "],
    ];
    for (const [call, prefix] of cases) {
      await assert.rejects(call, (e: unknown) => {
        assert.ok(e instanceof InvalidArgument, String(e));
        assert.ok(e.details.startsWith(prefix), `${e.details} should start with ${prefix}`);
        return true;
      });
    }
  });

  test("listing follows page tokens", async () => {
    const ids = [0, 1, 2].map((i) => `page-${i}-${run}`);
    for (const id of ids) await client.createOperator(id, `Page ${id}`);
    try {
      const first = await client.listOperators({ pageSize: 2 });
      assert.equal(first.operators.length, 2);
      assert.notEqual(first.nextPageToken, "");
      const all = await client.listAllOperators(2);
      const names = all.map((o) => o.name);
      for (const id of ids) assert.ok(names.includes(operatorName(id)));
      assert.ok(names.includes("operators/sim-operator"));
      assert.equal(new Set(names).size, names.length, "no operator twice");
      const iterated: string[] = [];
      for await (const op of client.iterateOperators(1)) iterated.push(op.name);
      assert.deepEqual(iterated.sort(), [...names].sort());
    } finally {
      for (const id of ids) await client.deleteOperator(operatorName(id));
    }
  });

  test("target: get, set, clear", async () => {
    try {
      const cleared = await client.clearTarget();
      assert.equal(cleared.state, TargetState.TARGET_STATE_NO_TARGET);
      assert.equal((await client.getTarget()).operator, "");
      await assert.rejects(client.setTarget("operators/nobody-here"), NotFound);
    } finally {
      const t = await client.setTarget("operators/sim-operator");
      assert.equal(t.operator, "operators/sim-operator");
    }
  });

  test("tracks: list and stream (snapshot first)", async () => {
    const tracks = await client.listTracks();
    assert.ok(tracks.tracks.length >= 1);
    assert.match(tracks.tracks[0].id, /^tracks\/\d+$/);
    const msgs = await client.streamTracks().take(3);
    assert.equal(msgs.length, 3);
    assert.ok(msgs[0].snapshot, "the first message is a snapshot");
    for (let i = 1; i < msgs.length; i++) assert.equal(msgs[i].sequence, msgs[i - 1].sequence + 1);
  });

  test("odometry: accepted count and a bad sample", async () => {
    const t0 = Date.now();
    const res = await client.publishOdometry([
      { time: new Date(t0), frame: "odom", positionM: { x: 0, y: 0 }, velocityMps: { x: 0, y: 0 } },
      { time: new Date(t0 + 20), frame: "odom", positionM: { x: 0, y: 0 }, velocityMps: { x: 0, y: 0 } },
    ]);
    assert.equal(res.accepted, 2);
    await assert.rejects(client.publishOdometry([{ frame: "odom" }]), (e: unknown) => {
      assert.ok(e instanceof InvalidArgument);
      assert.ok(e.details.startsWith("sample 0: time"), e.details);
      return true;
    });
  });

  test("target pose stream: increasing sequences, rate limit, cancel", async () => {
    const stream = client.streamTargetPose({ includeSources: true });
    const poses = await stream.take(10);
    assert.equal(poses.length, 10);
    assert.ok(stream.cancelled);
    for (let i = 1; i < poses.length; i++) assert.ok(poses[i].sequence > poses[i - 1].sequence);
    for (const p of poses) {
      assert.equal(p.frame, "robot");
      const c = p.positionCovarianceM2!;
      assert.ok(c.xx > 0 && c.yy > 0 && c.xx * c.yy - c.xy * c.xy > 0);
    }
    assert.ok(poses.some((p) => p.sources.length > 0), "include_sources gives sources");

    const limited = await client.watchTargetPose({ maxRateHz: 5 }).take(3);
    const steps = limited.slice(1).map((p, i) => p.sequence - limited[i].sequence);
    assert.ok(Math.max(...steps) >= 2, `rate-limited steps ${steps}`);

    // Breaking out of for-await cancels the call.
    const w = client.watchTargetPose();
    let n = 0;
    for await (const _ of w) if (++n === 2) break;
    assert.ok(w.cancelled);
  });

  test("stream errors are typed and not retried", async () => {
    await assert.rejects(client.watchTargetPose({ maxRateHz: -1 }).take(1), (e: unknown) => {
      assert.ok(e instanceof InvalidArgument);
      assert.ok(e.details.startsWith("max_rate_hz: "));
      return true;
    });
    await assert.rejects(client.streamTargetPose({ maxRateHz: -1 }).take(1), InvalidArgument);
  });

  test("deadlines: default, per call, on streams", async () => {
    // Per call: a deadline already past fails at once.
    await assert.rejects(client.getSystemStatus({ deadlineMs: 0 }), DeadlineExceeded);
    await assert.rejects(client.getSystemStatus({ deadline: new Date(Date.now() - 1) }), DeadlineExceeded);
    // The client's default applies to every unary call.
    const impatient = new TetherClient(server.target, { deadlineMs: 0 });
    try {
      await assert.rejects(impatient.listTracks(), DeadlineExceeded);
      // ... and is overridable per call.
      assert.equal((await impatient.getSystemStatus({ deadlineMs: 5000 })).source, "simulator");
    } finally {
      impatient.close();
    }
    // Streams: none by default, one when asked for.
    const t0 = Date.now();
    await assert.rejects(client.watchTargetPose({ deadlineMs: 300 }).take(1_000_000), DeadlineExceeded);
    const took = Date.now() - t0;
    assert.ok(took >= 250 && took < 3000, `deadline after ${took} ms`);
    await assert.rejects(client.streamTargetPose({}, { deadlineMs: 300 }).take(1_000_000), DeadlineExceeded);
  });

  test("abort signal cancels calls", async () => {
    const ac = new AbortController();
    ac.abort();
    await assert.rejects(client.getSystemStatus({ signal: ac.signal }), Cancelled);
    const ac2 = new AbortController();
    const s = client.streamTargetPose({}, { signal: ac2.signal });
    setTimeout(() => ac2.abort(), 100);
    let n = 0;
    for await (const _ of s) n++;
    assert.ok(s.cancelled && n >= 1);
  });

  test("an unreachable server is Unavailable", async () => {
    const port = await freePort();
    const c = new TetherClient(`127.0.0.1:${port}`, { deadlineMs: 2000 });
    try {
      await assert.rejects(c.getSystemStatus(), Unavailable);
      await assert.rejects(TetherClient.connect(`127.0.0.1:${port}`, {}, 300), Unavailable);
      // A watch gives up after maxAttempts.
      const w = c.watchTargetPose({ initialBackoffMs: 10, maxAttempts: 2 });
      const reconnects: number[] = [];
      w.on("reconnecting", (e) => reconnects.push(e.attempt));
      await assert.rejects(w.take(1), Unavailable);
      assert.deepEqual(reconnects, [1, 2]);
    } finally {
      c.close();
    }
  });

  test("live enrollment streams progress, then the server's deadline", async () => {
    const name = operatorName(`live-${run}`);
    await client.createOperator(`live-${run}`, "Live");
    try {
      const progress: EnrollmentProgress_Stage[] = [];
      await assert.rejects(async () => {
        for await (const p of client.enrollOperator(name, 1)) progress.push(p.stage);
      }, DeadlineExceeded);
      assert.ok(progress.length >= 1, "progress before the timeout");
      await assert.rejects(client.enrollOperator("operators/nobody-here", 1).take(), NotFound);
    } finally {
      await client.deleteOperator(name);
    }
  });

  test("enrollment from photos and identification", { skip: noAssets }, async () => {
    const id = `photo-${run}`;
    const name = operatorName(id);
    await client.createOperator(id, "Photo");
    try {
      const obama = asset("images/facerec_obama.jpg");
      const op = await client.uploadEnrollmentImages(name, [obama]);
      assert.equal(op.name, name);
      assert.ok(op.faceTemplates >= 1);
      // All or nothing: a bad second photo names its message and stores nothing.
      await assert.rejects(client.uploadEnrollmentImages(name, [obama, Buffer.from("junk")]), (e: unknown) => {
        assert.ok(e instanceof InvalidArgument);
        assert.match(e.details, /^message 2: image: /);
        return true;
      });
      assert.equal((await client.getOperator(name)).faceTemplates, op.faceTemplates);
      // An async iterable of images works too.
      async function* photos() {
        yield asset("images/facerec_obama3.jpg");
      }
      const more = await client.uploadEnrollmentImages(name, photos());
      assert.ok(more.faceTemplates > op.faceTemplates);

      const two = await client.identifyImage(asset("images/facerec_two_people.jpg"));
      assert.ok(two.people.filter((p) => p.isFace).length >= 2);
      const self = await client.identifyImage(asset("images/facerec_obama3.jpg"));
      assert.ok(self.people.some((p) => p.operator === name), JSON.stringify(self.people));
    } finally {
      await client.deleteOperator(name);
    }
  });

  test("readRecording reads a tetherd --record file", async () => {
    const dir = fs.mkdtempSync(path.join(os.tmpdir(), "tether-ts-rec-"));
    const file = path.join(dir, "run.tlog");
    try {
      const rec = await startTetherd(undefined, ["--record", file]);
      await sleep(700);
      await rec.stop("SIGTERM");
      const records = [...readRecording(file)];
      assert.ok(records[0].header, "the first record is the header");
      assert.equal(records[0].header!.source, "simulator");
      const poses = records.filter((r) => r.targetPose).map((r) => r.targetPose!);
      assert.ok(poses.length >= 5, `${poses.length} target poses`);
      assert.ok(records.some((r) => r.uwb) && records.some((r) => r.groundTruth));
    } finally {
      fs.rmSync(dir, { recursive: true, force: true });
    }
  });
});

// A controller on the robot's own computer: tetherd's Unix socket
// (service.unix_socket) serves the pose stream as its TCP port does.
describe("against tetherd over its Unix socket", { skip }, () => {
  test("target pose stream over unix:PATH", async () => {
    const dir = fs.mkdtempSync(path.join(os.tmpdir(), "tether-ts-unix-"));
    const sock = path.join(dir, "tetherd.sock");
    const config = path.join(dir, "tetherd.yaml");
    fs.writeFileSync(config, `service:\n  unix_socket: ${sock}\n`);
    const server = await startTetherd(undefined, ["--config", config]);
    const client = await TetherClient.connect(`unix:${sock}`, { deadlineMs: 10_000 });
    try {
      assert.equal(fs.statSync(sock).mode & 0o777, 0o660);
      const poses = await client.streamTargetPose().take(5);
      assert.equal(poses.length, 5);
      for (let i = 1; i < poses.length; i++) assert.ok(poses[i].sequence > poses[i - 1].sequence);
      assert.ok(poses.every((p) => p.frame === "robot"));
    } finally {
      client.close();
      await server.stop();
      fs.rmSync(dir, { recursive: true, force: true });
    }
  });
});
