// Server streams as async iterables, and the reconnecting watch on top of them.
import { EventEmitter } from "node:events";
import type { ClientReadableStream, StatusObject } from "@grpc/grpc-js";
import { status as Status } from "@grpc/grpc-js";
import { DeadlineExceeded, TetherError, toTetherError } from "./errors";

/**
 * One server stream (one call): iterate it with `for await`; `cancel()` (or
 * leaving the loop) ends it, after which iteration simply stops. When the
 * server ends the stream with an error, iteration throws the TetherError.
 *
 * Flow control: at most `highWaterMark` messages are buffered; beyond that the
 * stream pauses reading, so a slow consumer makes the server conflate (for
 * StreamTargetPose: the newest pose, a sequence gap) instead of queueing.
 */
export class Stream<T> implements AsyncIterableIterator<T> {
  readonly method: string;
  private readonly call: ClientReadableStream<T>;
  private readonly queue: T[] = [];
  private readonly highWaterMark: number;
  private waiter: { resolve: (r: IteratorResult<T>) => void; reject: (e: unknown) => void } | null = null;
  private error: TetherError | null = null;
  private status: StatusObject | null = null;
  private ended = false;
  private finished = false;
  private _cancelled = false;
  private paused = false;

  constructor(call: ClientReadableStream<T>, method: string, highWaterMark = 4) {
    this.call = call;
    this.method = method;
    this.highWaterMark = Math.max(1, highWaterMark);
    call.on("data", (message: T) => this.onData(message));
    call.on("error", (err: unknown) => {
      if (!(this._cancelled && (err as { code?: number }).code === Status.CANCELLED)) {
        this.error = toTetherError(err, method);
      }
      this.check();
    });
    call.on("status", (s: StatusObject) => {
      this.status = s;
      this.check();
    });
    call.on("end", () => {
      this.ended = true;
      this.check();
    });
    call.on("close", () => {
      this.ended = true;
      this.check();
    });
  }

  /** True once cancel() was called. */
  get cancelled(): boolean {
    return this._cancelled;
  }

  /** The final status, once the server sent it. */
  get finalStatus(): StatusObject | null {
    return this.status;
  }

  /** Ends the call; iteration then stops (pending next() resolves done). */
  cancel(): void {
    if (this._cancelled || this.finished) return;
    this._cancelled = true;
    this.queue.length = 0;
    this.call.cancel();
    this.finish();
  }

  [Symbol.asyncIterator](): AsyncIterableIterator<T> {
    return this;
  }

  next(): Promise<IteratorResult<T>> {
    if (this.queue.length > 0) {
      const value = this.queue.shift() as T;
      this.maybeResume();
      return Promise.resolve({ value, done: false });
    }
    if (this.finished) {
      if (this.error && !this._cancelled) {
        const e = this.error;
        this.error = null; // throw once; later calls report done
        return Promise.reject(e);
      }
      return Promise.resolve({ value: undefined, done: true });
    }
    if (this.waiter) return Promise.reject(new Error("Stream: next() called while another next() is pending"));
    this.maybeResume();
    return new Promise((resolve, reject) => {
      this.waiter = { resolve, reject };
    });
  }

  /** Called when a `for await` loop is left early: cancels the call. */
  return(): Promise<IteratorResult<T>> {
    this.cancel();
    return Promise.resolve({ value: undefined, done: true });
  }

  /** Collects up to `count` messages (all of them when omitted), then cancels. */
  async take(count = Infinity): Promise<T[]> {
    const out: T[] = [];
    if (count <= 0) {
      this.cancel();
      return out;
    }
    for await (const m of this) {
      out.push(m);
      if (out.length >= count) break;
    }
    return out;
  }

  private onData(message: T): void {
    if (this._cancelled) return;
    if (this.waiter) {
      const w = this.waiter;
      this.waiter = null;
      w.resolve({ value: message, done: false });
      return;
    }
    this.queue.push(message);
    if (this.queue.length >= this.highWaterMark && !this.paused) {
      this.paused = true;
      this.call.pause();
    }
  }

  private maybeResume(): void {
    if (this.paused && this.queue.length < this.highWaterMark) {
      this.paused = false;
      this.call.resume();
    }
  }

  private check(): void {
    if (this.finished) return;
    // Done once the status is in and the buffered messages were delivered
    // ('end'), or as soon as an error arrives with nothing left to deliver.
    if (this.status && (this.ended || this.call.readableEnded)) this.finish();
    else if (this.error && this.status && this.queue.length === 0 && this.call.readableLength === 0) this.finish();
  }

  private finish(): void {
    if (this.finished) return;
    this.finished = true;
    if (this.waiter && this.queue.length === 0) {
      const w = this.waiter;
      this.waiter = null;
      if (this.error && !this._cancelled) {
        const e = this.error;
        this.error = null;
        w.reject(e);
      } else {
        w.resolve({ value: undefined, done: true });
      }
    }
  }
}

/** How a watch reconnects: exponential backoff with jitter. */
export interface ReconnectOptions {
  /** First delay before resubscribing [ms]. Default 100. */
  initialBackoffMs?: number;
  /** Upper bound of the delay [ms]. Default 5000. */
  maxBackoffMs?: number;
  /** Growth factor per consecutive failure. Default 2. */
  multiplier?: number;
  /** Random spread, as a fraction of the delay (0.2 = ±20 %). Default 0.2. */
  jitter?: number;
  /** Give up after this many consecutive failed attempts (the error is then
   *  thrown by the iteration). Default Infinity. A received message resets the count. */
  maxAttempts?: number;
  /** Status codes that trigger a resubscribe. Default [UNAVAILABLE]. A clean end of
   *  the stream (status OK) is always followed by a resubscribe. */
  retryOn?: Status[];
}

export interface ReconnectEvent {
  /** Consecutive failed attempts so far (1 for the first retry). */
  attempt: number;
  /** The delay before the next subscribe [ms]. */
  delayMs: number;
  /** Why the previous stream ended (null: it ended cleanly). */
  error: TetherError | null;
}

/**
 * A server stream that resubscribes on its own: `for await (const m of watch)`
 * yields messages across reconnects; `cancel()` ends it.
 *
 * Events: "connected" (the first message of each subscription arrived; arg:
 * the number of subscriptions so far), "reconnecting" (ReconnectEvent), "end"
 * (once: cancelled or failed; arg: the error or null). "error" is NOT used (fatal errors are thrown by the iteration, so an
 * unhandled "error" event cannot crash the process).
 *
 * Errors that are not retried (by default everything but UNAVAILABLE, e.g.
 * INVALID_ARGUMENT, DEADLINE_EXCEEDED) end the iteration with that error.
 * `deadlineMs` bounds the whole watch, across reconnects.
 */
export interface Watch<T> {
  on(event: "connected", listener: (subscriptions: number) => void): this;
  on(event: "reconnecting", listener: (event: ReconnectEvent) => void): this;
  on(event: "end", listener: (error: TetherError | null) => void): this;
  once(event: "connected", listener: (subscriptions: number) => void): this;
  once(event: "reconnecting", listener: (event: ReconnectEvent) => void): this;
  once(event: "end", listener: (error: TetherError | null) => void): this;
}

// eslint-disable-next-line @typescript-eslint/no-unsafe-declaration-merging
export class Watch<T> extends EventEmitter implements AsyncIterableIterator<T> {
  private readonly open: (deadline: Date | undefined) => Stream<T>;
  private readonly opts: Required<ReconnectOptions>;
  private readonly deadline: Date | undefined;
  private readonly method: string;
  private current: Stream<T> | null = null;
  private sleepTimer: NodeJS.Timeout | null = null;
  private wake: (() => void) | null = null;
  private _cancelled = false;
  private done = false;
  private ended = false;
  private attempt = 0;
  private gotMessage = false;
  private subscriptions = 0;
  private readonly random: () => number;

  constructor(
    method: string,
    open: (deadline: Date | undefined) => Stream<T>,
    options: ReconnectOptions & { deadlineMs?: number; random?: () => number } = {},
  ) {
    super();
    this.method = method;
    this.open = open;
    this.random = options.random ?? Math.random;
    this.opts = {
      initialBackoffMs: options.initialBackoffMs ?? 100,
      maxBackoffMs: options.maxBackoffMs ?? 5000,
      multiplier: options.multiplier ?? 2,
      jitter: options.jitter ?? 0.2,
      maxAttempts: options.maxAttempts ?? Infinity,
      retryOn: options.retryOn ?? [Status.UNAVAILABLE],
    };
    this.deadline = options.deadlineMs !== undefined ? new Date(Date.now() + options.deadlineMs) : undefined;
  }

  get cancelled(): boolean {
    return this._cancelled;
  }

  /** How many times the stream was opened. */
  get subscribeCount(): number {
    return this.subscriptions;
  }

  cancel(): void {
    if (this._cancelled) return;
    this._cancelled = true;
    this.current?.cancel();
    if (this.sleepTimer) clearTimeout(this.sleepTimer);
    this.wake?.();
    this.end(null);
  }

  private end(err: TetherError | null): void {
    if (this.ended) return;
    this.ended = true;
    this.emit("end", err);
  }

  [Symbol.asyncIterator](): AsyncIterableIterator<T> {
    return this;
  }

  return(): Promise<IteratorResult<T>> {
    this.cancel();
    return Promise.resolve({ value: undefined, done: true });
  }

  /** Collects up to `count` messages, then cancels. */
  async take(count: number): Promise<T[]> {
    const out: T[] = [];
    if (count <= 0) {
      this.cancel();
      return out;
    }
    for await (const m of this) {
      out.push(m);
      if (out.length >= count) break;
    }
    return out;
  }

  async next(): Promise<IteratorResult<T>> {
    for (;;) {
      if (this._cancelled || this.done) return { value: undefined, done: true };
      if (!this.current) {
        this.subscriptions++;
        this.gotMessage = false;
        this.current = this.open(this.deadline);
      }
      let err: TetherError | null = null;
      try {
        const r = await this.current.next();
        if (!r.done) {
          if (!this.gotMessage) {
            this.gotMessage = true;
            this.attempt = 0;
            this.emit("connected", this.subscriptions);
          }
          return r;
        }
      } catch (e) {
        err = toTetherError(e, this.method);
      }
      this.current = null;
      if (this._cancelled) return { value: undefined, done: true };
      if (err && !this.opts.retryOn.includes(err.code)) return this.fail(err);
      this.attempt++;
      if (this.attempt > this.opts.maxAttempts) return this.fail(err ?? toTetherError({ code: Status.UNAVAILABLE, details: "stream ended" }, this.method));
      const delayMs = this.backoff(this.attempt);
      if (this.deadline && Date.now() + delayMs >= this.deadline.getTime()) {
        return this.fail(new DeadlineExceeded(Status.DEADLINE_EXCEEDED, "Deadline exceeded while reconnecting", this.method));
      }
      this.emit("reconnecting", { attempt: this.attempt, delayMs, error: err } satisfies ReconnectEvent);
      await this.sleep(delayMs);
    }
  }

  private fail(err: TetherError): never {
    this.done = true;
    this.end(err);
    throw err;
  }

  private backoff(attempt: number): number {
    const base = Math.min(this.opts.maxBackoffMs, this.opts.initialBackoffMs * Math.pow(this.opts.multiplier, attempt - 1));
    const spread = base * this.opts.jitter * (2 * this.random() - 1);
    return Math.max(0, Math.round(base + spread));
  }

  private sleep(ms: number): Promise<void> {
    return new Promise((resolve) => {
      this.wake = () => {
        this.wake = null;
        this.sleepTimer = null;
        resolve();
      };
      this.sleepTimer = setTimeout(() => this.wake?.(), ms);
    });
  }
}
