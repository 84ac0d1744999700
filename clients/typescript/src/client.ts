// TetherClient: a promise-based client for tether.v1.Tracker over @grpc/grpc-js,
// with typed messages generated from proto/ by ts-proto.
import * as fs from "node:fs";
import * as grpc from "@grpc/grpc-js";
import { status as Status } from "@grpc/grpc-js";
import {
  ClearTargetRequest,
  CreateOperatorRequest,
  DeleteOperatorRequest,
  EnrollmentProgress,
  EnrollOperatorRequest,
  GetOperatorRequest,
  GetSystemStatusRequest,
  GetTargetRequest,
  IdentifyImageRequest,
  IdentifyImageResponse,
  ListOperatorsRequest,
  ListOperatorsResponse,
  ListTracksRequest,
  ListTracksResponse,
  OdometrySample,
  Operator,
  PublishOdometryResponse,
  SetTargetRequest,
  StreamTargetPoseRequest,
  StreamTracksRequest,
  StreamTracksResponse,
  SystemStatus,
  Target,
  TargetPose,
  TrackerClient,
  UploadEnrollmentImagesRequest,
} from "../generated/tether/v1/tracker";
import { Cancelled, TetherError, toTetherError, Unavailable } from "./errors";
import { ReconnectOptions, Stream, Watch } from "./stream";

export const OPERATOR_PREFIX = "operators/";

/** "alice" -> "operators/alice" (a name already prefixed is returned as is).
 *  The client's methods take resource names verbatim, so that the server's
 *  validation ("name: must look like ...") reaches the caller unchanged. */
export function operatorName(idOrName: string): string {
  return idOrName.startsWith(OPERATOR_PREFIX) ? idOrName : OPERATOR_PREFIX + idOrName;
}

/** TLS for the channel. PEM contents (`ca`, `cert`, `key`) or file paths
 *  (`caFile`, `certFile`, `keyFile`); a client certificate and key together
 *  turn on mutual TLS. Without a CA, the system's roots are used. */
export interface TlsOptions {
  ca?: Buffer | string;
  caFile?: string;
  cert?: Buffer | string;
  certFile?: string;
  key?: Buffer | string;
  keyFile?: string;
  /** Verify the server's certificate against this name instead of the target's host. */
  serverName?: string;
}

export interface TetherClientOptions {
  /** TLS (true: system roots, no client certificate). Default: plaintext. */
  tls?: boolean | TlsOptions;
  /** Bearer token: every call carries `authorization: Bearer <token>`. */
  token?: string;
  /** Extra metadata sent with every call. */
  metadata?: Record<string, string>;
  /** Deadline of every unary and client-streaming call [ms]. Default 10000.
   *  Server streams have none unless given per call. */
  deadlineMs?: number;
  /** Defaults for watchTargetPose / watchTracks reconnects. */
  reconnect?: ReconnectOptions;
  /** grpc-js channel options (override the client's defaults). */
  channelOptions?: grpc.ChannelOptions;
  /** Use these channel credentials instead of building them from `tls`. */
  credentials?: grpc.ChannelCredentials;
}

/** Per-call options. */
export interface CallOptions {
  /** This call's deadline [ms from now]; overrides the client's default. */
  deadlineMs?: number;
  /** An absolute deadline (wins over deadlineMs). */
  deadline?: Date;
  /** Cancels the call (it then fails with Cancelled). */
  signal?: AbortSignal;
  /** Extra metadata for this call. */
  metadata?: Record<string, string>;
}

export interface ListOperatorsOptions {
  /** 0 = the server's default (100); at most 1000. */
  pageSize?: number;
  pageToken?: string;
}

export interface StreamTargetPoseOptions {
  /** Upper bound on the rate [Hz]; 0 = every update. */
  maxRateHz?: number;
  /** Include the per-sensor estimates behind each pose. */
  includeSources?: boolean;
}

export interface WatchOptions extends ReconnectOptions {
  /** Bounds the whole watch, across reconnects [ms]. Default: none. */
  deadlineMs?: number;
  /** Extra metadata for each subscription. */
  metadata?: Record<string, string>;
}

type Images = Iterable<Uint8Array> | AsyncIterable<Uint8Array>;
type Samples = Iterable<Partial<OdometrySample>> | AsyncIterable<Partial<OdometrySample>>;
type Callback<T> = (err: grpc.ServiceError | null, res?: T) => void;

const DEFAULT_CHANNEL_OPTIONS: grpc.ChannelOptions = {
  // Reconnect promptly after the server comes back (grpc-js' own default grows to 120 s).
  "grpc.initial_reconnect_backoff_ms": 200,
  "grpc.max_reconnect_backoff_ms": 5000,
};

function readPem(value: Buffer | string | undefined, file: string | undefined, what: string): Buffer | null {
  if (value !== undefined) return Buffer.isBuffer(value) ? value : Buffer.from(value);
  if (file !== undefined) {
    try {
      return fs.readFileSync(file);
    } catch (e) {
      throw new Error(`tls.${what}File: cannot read ${file}: ${(e as Error).message}`);
    }
  }
  return null;
}

/** Builds channel credentials: plaintext, or TLS with optional mutual TLS. */
export function makeCredentials(tls: boolean | TlsOptions | undefined): grpc.ChannelCredentials {
  if (!tls) return grpc.credentials.createInsecure();
  const t: TlsOptions = tls === true ? {} : tls;
  const ca = readPem(t.ca, t.caFile, "ca");
  const cert = readPem(t.cert, t.certFile, "cert");
  const key = readPem(t.key, t.keyFile, "key");
  if ((cert === null) !== (key === null)) {
    throw new Error("tls: a client certificate needs its key (cert/certFile with key/keyFile)");
  }
  return grpc.credentials.createSsl(ca, key, cert);
}

/** A client for one tetherd. Unary calls reject with TetherError subclasses. */
export class TetherClient {
  readonly target: string;
  /** The generated grpc-js client, for anything this class does not wrap. */
  readonly raw: TrackerClient;
  readonly deadlineMs: number;
  private readonly baseMetadata: Record<string, string>;
  private readonly reconnectDefaults: ReconnectOptions;
  private readonly watches = new Set<Watch<unknown>>();

  constructor(target = "127.0.0.1:50051", options: TetherClientOptions = {}) {
    this.target = target;
    this.deadlineMs = options.deadlineMs ?? 10_000;
    this.reconnectDefaults = options.reconnect ?? {};
    this.baseMetadata = { ...(options.metadata ?? {}) };
    if (options.token !== undefined) {
      if (!options.token || /[\r\n]/.test(options.token)) throw new Error("token: must be a non-empty single line");
      this.baseMetadata["authorization"] = `Bearer ${options.token}`;
    }
    const channelOptions: grpc.ChannelOptions = { ...DEFAULT_CHANNEL_OPTIONS };
    const tls = options.tls;
    if (tls && typeof tls === "object" && tls.serverName) {
      channelOptions["grpc.ssl_target_name_override"] = tls.serverName;
      channelOptions["grpc.default_authority"] = tls.serverName;
    }
    Object.assign(channelOptions, options.channelOptions ?? {});
    const credentials = options.credentials ?? makeCredentials(tls);
    this.raw = new TrackerClient(target, credentials, channelOptions);
  }

  /** Creates a client and waits until its channel is connected (Unavailable otherwise). */
  static async connect(target: string, options: TetherClientOptions = {}, timeoutMs?: number): Promise<TetherClient> {
    const client = new TetherClient(target, options);
    try {
      await client.waitForReady(timeoutMs);
    } catch (e) {
      client.close();
      throw e;
    }
    return client;
  }

  /** Resolves once the channel is connected; rejects with Unavailable after timeoutMs. */
  waitForReady(timeoutMs = this.deadlineMs): Promise<void> {
    return new Promise((resolve, reject) => {
      this.raw.waitForReady(new Date(Date.now() + timeoutMs), (err) => {
        if (err) reject(new Unavailable(Status.UNAVAILABLE, `cannot connect to ${this.target}: ${err.message}`, "waitForReady"));
        else resolve();
      });
    });
  }

  /** Cancels open watches and closes the channel. */
  close(): void {
    for (const w of this.watches) w.cancel();
    this.watches.clear();
    this.raw.close();
  }

  // ---------------------------------------------------------------- operators

  /** Creates "operators/{operatorId}". */
  createOperator(operatorId: string, displayName: string, opts?: CallOptions): Promise<Operator> {
    const req = CreateOperatorRequest.fromPartial({ operatorId, operator: { displayName } });
    return this.unary<Operator>("CreateOperator", opts, (md, o, cb) => this.raw.createOperator(req, md, o, cb));
  }

  /** `name` is a resource name, "operators/{id}" (see operatorName()). */
  getOperator(name: string, opts?: CallOptions): Promise<Operator> {
    const req = GetOperatorRequest.fromPartial({ name });
    return this.unary<Operator>("GetOperator", opts, (md, o, cb) => this.raw.getOperator(req, md, o, cb));
  }

  /** One page; pass `nextPageToken` back as `pageToken` until it is "". */
  listOperators(page: ListOperatorsOptions = {}, opts?: CallOptions): Promise<ListOperatorsResponse> {
    const req = ListOperatorsRequest.fromPartial({ pageSize: page.pageSize ?? 0, pageToken: page.pageToken ?? "" });
    return this.unary<ListOperatorsResponse>("ListOperators", opts, (md, o, cb) => this.raw.listOperators(req, md, o, cb));
  }

  /** Every operator, fetching pages of `pageSize` (0 = server default). */
  async *iterateOperators(pageSize = 0, opts?: CallOptions): AsyncGenerator<Operator> {
    let pageToken = "";
    do {
      const page = await this.listOperators({ pageSize, pageToken }, opts);
      yield* page.operators;
      pageToken = page.nextPageToken;
    } while (pageToken);
  }

  /** Every operator as an array (follows nextPageToken). */
  async listAllOperators(pageSize = 0, opts?: CallOptions): Promise<Operator[]> {
    const out: Operator[] = [];
    for await (const op of this.iterateOperators(pageSize, opts)) out.push(op);
    return out;
  }

  /** Erases the operator and their biometric templates. */
  async deleteOperator(name: string, opts?: CallOptions): Promise<void> {
    const req = DeleteOperatorRequest.fromPartial({ name });
    await this.unary<unknown>("DeleteOperator", opts, (md, o, cb) => this.raw.deleteOperator(req, md, o, cb));
  }

  // ---------------------------------------------------------------- enrollment, identity

  /** Live enrollment in front of the robot's camera: progress messages ending
   *  with STAGE_DONE (or an error: DeadlineExceeded after `timeoutS`). No client
   *  deadline unless given in `opts`. */
  enrollOperator(name: string, timeoutS = 0, opts?: CallOptions): Stream<EnrollmentProgress> {
    const req = EnrollOperatorRequest.fromPartial({ name, timeoutS });
    return this.serverStream("EnrollOperator", opts, (md, o) => this.raw.enrollOperator(req, md, o));
  }

  /** Enrolls from photos (JPEG/PNG bytes), all or nothing. */
  uploadEnrollmentImages(name: string, images: Images, opts?: CallOptions): Promise<Operator> {
    async function* messages(): AsyncGenerator<UploadEnrollmentImagesRequest> {
      yield UploadEnrollmentImagesRequest.fromPartial({ name });
      for await (const image of images) yield UploadEnrollmentImagesRequest.fromPartial({ image: toBuffer(image) });
    }
    return this.clientStream<UploadEnrollmentImagesRequest, Operator>("UploadEnrollmentImages", opts, messages(),
      (md, o, cb) => this.raw.uploadEnrollmentImages(md, o, cb));
  }

  /** Faces and people in a photo, each with the best operator (or "" when unknown). */
  identifyImage(image: Uint8Array, opts?: CallOptions): Promise<IdentifyImageResponse> {
    const req = IdentifyImageRequest.fromPartial({ image: toBuffer(image) });
    return this.unary<IdentifyImageResponse>("IdentifyImage", opts, (md, o, cb) => this.raw.identifyImage(req, md, o, cb));
  }

  // ---------------------------------------------------------------- tracks

  listTracks(opts?: CallOptions): Promise<ListTracksResponse> {
    const req = ListTracksRequest.fromPartial({});
    return this.unary<ListTracksResponse>("ListTracks", opts, (md, o, cb) => this.raw.listTracks(req, md, o, cb));
  }

  /** One StreamTracks subscription (snapshot, updates, heartbeats); no reconnect. */
  streamTracks(maxRateHz = 0, opts?: CallOptions): Stream<StreamTracksResponse> {
    const req = StreamTracksRequest.fromPartial({ maxRateHz });
    return this.serverStream("StreamTracks", opts, (md, o) => this.raw.streamTracks(req, md, o));
  }

  /** StreamTracks that resubscribes with backoff (each subscription starts with a fresh snapshot). */
  watchTracks(maxRateHz = 0, options: WatchOptions = {}): Watch<StreamTracksResponse> {
    const req = StreamTracksRequest.fromPartial({ maxRateHz });
    return this.watch("StreamTracks", options, (md, o) => this.raw.streamTracks(req, md, o));
  }

  // ---------------------------------------------------------------- target

  /** Follow `operator` ("operators/{id}" of an existing operator). */
  setTarget(operator: string, opts?: CallOptions): Promise<Target> {
    const req = SetTargetRequest.fromPartial({ operator });
    return this.unary<Target>("SetTarget", opts, (md, o, cb) => this.raw.setTarget(req, md, o, cb));
  }

  getTarget(opts?: CallOptions): Promise<Target> {
    const req = GetTargetRequest.fromPartial({});
    return this.unary<Target>("GetTarget", opts, (md, o, cb) => this.raw.getTarget(req, md, o, cb));
  }

  clearTarget(opts?: CallOptions): Promise<Target> {
    const req = ClearTargetRequest.fromPartial({});
    return this.unary<Target>("ClearTarget", opts, (md, o, cb) => this.raw.clearTarget(req, md, o, cb));
  }

  /** One StreamTargetPose subscription, without reconnect (see watchTargetPose). */
  streamTargetPose(options: StreamTargetPoseOptions = {}, opts?: CallOptions): Stream<TargetPose> {
    const req = StreamTargetPoseRequest.fromPartial(options);
    return this.serverStream("StreamTargetPose", opts, (md, o) => this.raw.streamTargetPose(req, md, o));
  }

  /**
   * The target pose stream with automatic reconnect: when the stream fails
   * with UNAVAILABLE (server restarting, network down) or ends, it is
   * reopened with the same request after an exponential backoff. Other errors
   * (e.g. InvalidArgument, DeadlineExceeded) end the iteration.
   *
   *   const watch = client.watchTargetPose({ maxRateHz: 10 });
   *   watch.on("reconnecting", (e) => console.warn("reconnecting", e.attempt, e.error?.message));
   *   for await (const pose of watch) { ... }   // watch.cancel() or break to stop
   */
  watchTargetPose(options: StreamTargetPoseOptions & WatchOptions = {}): Watch<TargetPose> {
    const req = StreamTargetPoseRequest.fromPartial({
      maxRateHz: options.maxRateHz ?? 0,
      includeSources: options.includeSources ?? false,
    });
    return this.watch("StreamTargetPose", options, (md, o) => this.raw.streamTargetPose(req, md, o));
  }

  // ---------------------------------------------------------------- odometry, status

  /** Streams the robot's odometry; resolves with the number of samples accepted. */
  publishOdometry(samples: Samples, opts?: CallOptions): Promise<PublishOdometryResponse> {
    async function* messages(): AsyncGenerator<OdometrySample> {
      for await (const s of samples) yield OdometrySample.fromPartial(s);
    }
    return this.clientStream<OdometrySample, PublishOdometryResponse>("PublishOdometry", opts, messages(),
      (md, o, cb) => this.raw.publishOdometry(md, o, cb));
  }

  getSystemStatus(opts?: CallOptions): Promise<SystemStatus> {
    const req = GetSystemStatusRequest.fromPartial({});
    return this.unary<SystemStatus>("GetSystemStatus", opts, (md, o, cb) => this.raw.getSystemStatus(req, md, o, cb));
  }

  // ---------------------------------------------------------------- plumbing

  private metadata(extra?: Record<string, string>): grpc.Metadata {
    const md = new grpc.Metadata();
    for (const [k, v] of Object.entries(this.baseMetadata)) md.set(k, v);
    for (const [k, v] of Object.entries(extra ?? {})) md.set(k, v);
    return md;
  }

  private deadlineFor(opts: CallOptions | undefined, dflt: number | undefined): Date | undefined {
    if (opts?.deadline) return opts.deadline;
    const ms = opts?.deadlineMs ?? dflt;
    return ms === undefined || !Number.isFinite(ms) ? undefined : new Date(Date.now() + ms);
  }

  private unary<Res>(
    method: string,
    opts: CallOptions | undefined,
    start: (md: grpc.Metadata, o: Partial<grpc.CallOptions>, cb: Callback<Res>) => grpc.ClientUnaryCall,
  ): Promise<Res> {
    return new Promise<Res>((resolve, reject) => {
      if (opts?.signal?.aborted) {
        reject(new Cancelled(Status.CANCELLED, "cancelled before the call started", method));
        return;
      }
      const deadline = this.deadlineFor(opts, this.deadlineMs);
      let call: grpc.ClientUnaryCall;
      try {
        call = start(this.metadata(opts?.metadata), deadline ? { deadline } : {}, (err, res) => {
          opts?.signal?.removeEventListener("abort", onAbort);
          if (err) reject(toTetherError(err, method));
          else resolve(res as Res);
        });
      } catch (e) {
        reject(toTetherError(e, method));
        return;
      }
      const onAbort = () => call.cancel();
      opts?.signal?.addEventListener("abort", onAbort, { once: true });
    });
  }

  private clientStream<Req, Res>(
    method: string,
    opts: CallOptions | undefined,
    messages: AsyncIterable<Req>,
    start: (md: grpc.Metadata, o: Partial<grpc.CallOptions>, cb: Callback<Res>) => grpc.ClientWritableStream<Req>,
  ): Promise<Res> {
    return new Promise<Res>((resolve, reject) => {
      if (opts?.signal?.aborted) {
        reject(new Cancelled(Status.CANCELLED, "cancelled before the call started", method));
        return;
      }
      const deadline = this.deadlineFor(opts, this.deadlineMs);
      let settled = false;
      let sourceError: unknown = null;
      const call = start(this.metadata(opts?.metadata), deadline ? { deadline } : {}, (err, res) => {
        settled = true;
        opts?.signal?.removeEventListener("abort", onAbort);
        if (sourceError !== null) reject(sourceError);
        else if (err) reject(toTetherError(err, method));
        else resolve(res as Res);
      });
      const onAbort = () => call.cancel();
      opts?.signal?.addEventListener("abort", onAbort, { once: true });
      call.on("error", () => undefined); // reported through the callback
      (async () => {
        try {
          for await (const m of messages) {
            if (settled) return; // the server already answered (e.g. rejected message 1)
            if (!call.write(m)) {
              await new Promise<void>((r) => {
                const done = () => {
                  call.off("drain", done);
                  call.off("close", done);
                  r();
                };
                call.on("drain", done);
                call.on("close", done);
              });
            }
          }
          if (!settled) call.end();
        } catch (e) {
          // The caller's iterable failed: abandon the call and report that error.
          sourceError = e;
          call.cancel();
        }
      })();
    });
  }

  private serverStream<Res>(
    method: string,
    opts: CallOptions | undefined,
    start: (md: grpc.Metadata, o: Partial<grpc.CallOptions>) => grpc.ClientReadableStream<Res>,
  ): Stream<Res> {
    const deadline = this.deadlineFor(opts, undefined);
    const stream = new Stream<Res>(start(this.metadata(opts?.metadata), deadline ? { deadline } : {}), method);
    if (opts?.signal) {
      if (opts.signal.aborted) stream.cancel();
      else opts.signal.addEventListener("abort", () => stream.cancel(), { once: true });
    }
    return stream;
  }

  private watch<Res>(
    method: string,
    options: WatchOptions,
    start: (md: grpc.Metadata, o: Partial<grpc.CallOptions>) => grpc.ClientReadableStream<Res>,
  ): Watch<Res> {
    const reconnect: ReconnectOptions = { ...this.reconnectDefaults };
    for (const k of ["initialBackoffMs", "maxBackoffMs", "multiplier", "jitter", "maxAttempts", "retryOn"] as const) {
      if (options[k] !== undefined) (reconnect as Record<string, unknown>)[k] = options[k];
    }
    const w: Watch<Res> = new Watch<Res>(method, (deadline) =>
      new Stream<Res>(start(this.metadata(options.metadata), deadline ? { deadline } : {}), method),
    { ...reconnect, deadlineMs: options.deadlineMs });
    const ws = this.watches as Set<Watch<unknown>>;
    ws.add(w as Watch<unknown>);
    w.once("end", () => ws.delete(w as Watch<unknown>));
    return w;
  }
}

function toBuffer(b: Uint8Array): Buffer {
  return Buffer.isBuffer(b) ? b : Buffer.from(b.buffer, b.byteOffset, b.byteLength);
}

export { TetherError };
