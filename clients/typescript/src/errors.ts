// Typed errors: every failed call rejects (or a stream throws) with a
// TetherError subclass chosen by the gRPC status code.
//
//   try { await client.getOperator("operators/nobody"); }
//   catch (e) { if (e instanceof NotFound) ... ; e.code, e.codeName, e.details, e.method }
import { Metadata, status as Status } from "@grpc/grpc-js";

export { Status };

/** The gRPC status code names, as in the conformance cases ("NOT_FOUND", ...). */
export const CODE_NAMES: Readonly<Record<number, string>> = Object.freeze({
  [Status.OK]: "OK",
  [Status.CANCELLED]: "CANCELLED",
  [Status.UNKNOWN]: "UNKNOWN",
  [Status.INVALID_ARGUMENT]: "INVALID_ARGUMENT",
  [Status.DEADLINE_EXCEEDED]: "DEADLINE_EXCEEDED",
  [Status.NOT_FOUND]: "NOT_FOUND",
  [Status.ALREADY_EXISTS]: "ALREADY_EXISTS",
  [Status.PERMISSION_DENIED]: "PERMISSION_DENIED",
  [Status.RESOURCE_EXHAUSTED]: "RESOURCE_EXHAUSTED",
  [Status.FAILED_PRECONDITION]: "FAILED_PRECONDITION",
  [Status.ABORTED]: "ABORTED",
  [Status.OUT_OF_RANGE]: "OUT_OF_RANGE",
  [Status.UNIMPLEMENTED]: "UNIMPLEMENTED",
  [Status.INTERNAL]: "INTERNAL",
  [Status.UNAVAILABLE]: "UNAVAILABLE",
  [Status.DATA_LOSS]: "DATA_LOSS",
  [Status.UNAUTHENTICATED]: "UNAUTHENTICATED",
});

/** A failed call: `code` (grpc status number), `codeName` ("NOT_FOUND"),
 *  `details` (the server's message), `method` ("GetOperator"). */
export class TetherError extends Error {
  readonly code: Status;
  readonly codeName: string;
  /** The server's status message, e.g. `operator "alice" not found`. */
  readonly details: string;
  /** The RPC's name, e.g. "GetOperator". */
  readonly method: string;
  /** Trailing metadata sent with the status, when any. */
  readonly metadata?: Metadata;

  constructor(code: Status, details: string, method = "", metadata?: Metadata) {
    const codeName = CODE_NAMES[code] ?? `CODE_${code}`;
    super(`${method ? method + ": " : ""}${codeName}: ${details}`);
    this.name = new.target.name;
    this.code = code;
    this.codeName = codeName;
    this.details = details;
    this.method = method;
    this.metadata = metadata;
  }
}

export class Cancelled extends TetherError {}
export class Unknown extends TetherError {}
export class InvalidArgument extends TetherError {}
export class DeadlineExceeded extends TetherError {}
export class NotFound extends TetherError {}
export class AlreadyExists extends TetherError {}
export class PermissionDenied extends TetherError {}
export class ResourceExhausted extends TetherError {}
export class FailedPrecondition extends TetherError {}
export class Aborted extends TetherError {}
export class OutOfRange extends TetherError {}
export class Unimplemented extends TetherError {}
export class Internal extends TetherError {}
export class Unavailable extends TetherError {}
export class DataLoss extends TetherError {}
export class Unauthenticated extends TetherError {}

type ErrorClass = new (code: Status, details: string, method?: string, metadata?: Metadata) => TetherError;

const CLASSES: Partial<Record<Status, ErrorClass>> = {
  [Status.CANCELLED]: Cancelled,
  [Status.UNKNOWN]: Unknown,
  [Status.INVALID_ARGUMENT]: InvalidArgument,
  [Status.DEADLINE_EXCEEDED]: DeadlineExceeded,
  [Status.NOT_FOUND]: NotFound,
  [Status.ALREADY_EXISTS]: AlreadyExists,
  [Status.PERMISSION_DENIED]: PermissionDenied,
  [Status.RESOURCE_EXHAUSTED]: ResourceExhausted,
  [Status.FAILED_PRECONDITION]: FailedPrecondition,
  [Status.ABORTED]: Aborted,
  [Status.OUT_OF_RANGE]: OutOfRange,
  [Status.UNIMPLEMENTED]: Unimplemented,
  [Status.INTERNAL]: Internal,
  [Status.UNAVAILABLE]: Unavailable,
  [Status.DATA_LOSS]: DataLoss,
  [Status.UNAUTHENTICATED]: Unauthenticated,
};

/** The TetherError subclass for a status code (TetherError itself for others). */
export function errorClassFor(code: Status): ErrorClass {
  return CLASSES[code] ?? TetherError;
}

/** Builds the typed error for a status. */
export function makeError(code: Status, details: string, method = "", metadata?: Metadata): TetherError {
  const Cls = errorClassFor(code);
  return new Cls(code, details, method, metadata);
}

/** Converts what grpc-js reports (a ServiceError / StatusObject) into a TetherError;
 *  a TetherError passes through; anything else becomes Unknown. */
export function toTetherError(err: unknown, method = ""): TetherError {
  if (err instanceof TetherError) return err;
  const e = err as { code?: unknown; details?: unknown; message?: unknown; metadata?: unknown } | null;
  if (e && typeof e.code === "number" && e.code in CODE_NAMES && e.code !== Status.OK) {
    const details = typeof e.details === "string" ? e.details : String(e.message ?? "");
    const metadata = e.metadata instanceof Metadata ? e.metadata : undefined;
    return makeError(e.code as Status, details, method, metadata);
  }
  const message = err instanceof Error ? err.message : String(err);
  return new Unknown(Status.UNKNOWN, message, method);
}
