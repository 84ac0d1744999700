// The reconnecting pose watch against a real tetherd that is killed and
// restarted on the same port mid-stream.
import assert from "node:assert/strict";
import { describe, test } from "node:test";
import { ReconnectEvent, TargetPose, TetherClient, Unavailable } from "../src/index";
import { sleep, startTetherd, Tetherd, tetherdSkipReason } from "./helpers";

const skip = tetherdSkipReason();

/** Pulls poses from `it` into `into` until `until()` holds or `timeoutMs` passes. */
async function pullUntil(it: AsyncIterator<TargetPose>, into: TargetPose[], until: () => boolean, timeoutMs: number) {
  const deadline = Date.now() + timeoutMs;
  while (!until()) {
    if (Date.now() > deadline) throw new Error(`timed out after ${timeoutMs} ms (${into.length} poses)`);
    const r = await it.next();
    if (r.done) throw new Error("the watch ended");
    into.push(r.value);
  }
}

describe("reconnect", { skip }, () => {
  test("the pose watch survives tetherd being killed and restarted on the same port", async () => {
    let server: Tetherd | null = await startTetherd();
    const port = server.port;
    const client = new TetherClient(server.target);
    const watch = client.watchTargetPose({ maxRateHz: 20, initialBackoffMs: 50, maxBackoffMs: 400 });
    const events: ReconnectEvent[] = [];
    const connected: number[] = [];
    watch.on("reconnecting", (e: ReconnectEvent) => events.push(e));
    watch.on("connected", (n: number) => connected.push(n));
    const it = watch[Symbol.asyncIterator]();
    const poses: TargetPose[] = [];
    try {
      await pullUntil(it, poses, () => poses.length >= 5, 10_000);

      // 1. SIGKILL: the connection drops without a status.
      await server.stop("SIGKILL");
      server = null;
      // Keep pulling while the server is down: the watch retries with backoff.
      const pulling = pullUntil(it, poses, () => connected.length >= 2, 20_000);
      pulling.catch(() => undefined); // awaited below
      await sleep(800);
      assert.ok(events.length >= 1, "reconnect attempts while the server is down");
      assert.ok(events.every((e) => e.error === null || e.error instanceof Unavailable), String(events.map((e) => e.error)));
      assert.ok(events.every((e) => e.delayMs <= 400 * 1.2 + 1), "backoff is capped");
      server = await startTetherd(port);
      await pulling;
      let n = poses.length;
      await pullUntil(it, poses, () => poses.length >= n + 3, 10_000);
      assert.ok(watch.subscribeCount >= 2);

      // 2. SIGTERM: the server ends the stream with UNAVAILABLE "server is shutting down".
      const before = events.length;
      await server.stop("SIGTERM");
      server = null;
      const pulling2 = pullUntil(it, poses, () => connected.length >= 3, 20_000);
      pulling2.catch(() => undefined); // awaited below
      await sleep(300);
      server = await startTetherd(port);
      await pulling2;
      n = poses.length;
      await pullUntil(it, poses, () => poses.length >= n + 3, 10_000);
      const mine = events.slice(before);
      assert.ok(mine.length >= 1, "reconnected after SIGTERM");
      assert.ok(mine.every((e) => e.error === null || e.error instanceof Unavailable), String(mine.map((e) => e.error)));
    } finally {
      watch.cancel();
      client.close();
      await server?.stop();
    }
    const done = await it.next();
    assert.equal(done.done, true, "a cancelled watch ends");
  });
});
