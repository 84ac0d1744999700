"""Typed errors for tether.v1 calls.

Every failed call raises a TetherError subclass chosen by the gRPC status
code; `message` is the server's own text (for INVALID_ARGUMENT it starts with
the offending field, e.g. "page_size: must be 0-1000, got -1").
"""

import grpc


class TetherError(Exception):
    """A failed tether.v1 call: `code` (grpc.StatusCode), `message`, `method`."""

    def __init__(self, code, message, method=""):
        self.code = code
        self.message = message or ""
        self.method = method
        where = f"{method}: " if method else ""
        super().__init__(f"{where}{code.name}: {self.message}")


class InvalidArgument(TetherError):
    """A request field is wrong; the message starts with the field's name."""


class NotFound(TetherError):
    """Unknown operator or track."""


class AlreadyExists(TetherError):
    """Duplicate operator id."""


class FailedPrecondition(TetherError):
    """The server cannot do this in its current state."""


class ResourceExhausted(TetherError):
    """Too many streams, or a message over the server's size limit."""


class Unavailable(TetherError):
    """Server unreachable or shutting down: retry later."""


class DeadlineExceeded(TetherError):
    """The call took longer than the client's deadline."""


class Unimplemented(TetherError):
    """The RPC is not available in this server build."""


class Cancelled(TetherError):
    """The call was cancelled."""


class Unauthenticated(TetherError):
    """No valid credentials (e.g. a missing or wrong bearer token)."""


class PermissionDenied(TetherError):
    """The credentials are valid but do not allow this call."""


_BY_CODE = {
    grpc.StatusCode.INVALID_ARGUMENT: InvalidArgument,
    grpc.StatusCode.NOT_FOUND: NotFound,
    grpc.StatusCode.ALREADY_EXISTS: AlreadyExists,
    grpc.StatusCode.FAILED_PRECONDITION: FailedPrecondition,
    grpc.StatusCode.RESOURCE_EXHAUSTED: ResourceExhausted,
    grpc.StatusCode.UNAVAILABLE: Unavailable,
    grpc.StatusCode.DEADLINE_EXCEEDED: DeadlineExceeded,
    grpc.StatusCode.UNIMPLEMENTED: Unimplemented,
    grpc.StatusCode.CANCELLED: Cancelled,
    grpc.StatusCode.UNAUTHENTICATED: Unauthenticated,
    grpc.StatusCode.PERMISSION_DENIED: PermissionDenied,
}


def error_class(code):
    """The TetherError subclass raised for a grpc.StatusCode (or its name)."""
    if isinstance(code, str):
        code = grpc.StatusCode[code]
    return _BY_CODE.get(code, TetherError)


def from_rpc_error(error, method=""):
    """The TetherError for a grpc.RpcError (which is also a grpc.Call)."""
    code = error.code() if hasattr(error, "code") else grpc.StatusCode.UNKNOWN
    details = error.details() if hasattr(error, "details") else str(error)
    return _BY_CODE.get(code, TetherError)(code, details, method)
