"""Python client for the Tether service (tether.v1).

The generated stubs (tether.v1.*_pb2) come from the CMake build (target
`python_stubs`, written to <build>/python); see _stubs.py for how they are
found.
"""

from ._stubs import recording_pb2, tracker_pb2, types_pb2  # noqa: F401
from .channel import make_channel, tls_credentials  # noqa: F401
from .client import TetherClient, operator_name  # noqa: F401
from .errors import (  # noqa: F401
    AlreadyExists,
    Cancelled,
    DeadlineExceeded,
    FailedPrecondition,
    InvalidArgument,
    NotFound,
    PermissionDenied,
    ResourceExhausted,
    TetherError,
    Unauthenticated,
    Unavailable,
    Unimplemented,
    error_class,
)
from .recording import read_recording  # noqa: F401
from .stream import Backoff, ReconnectingStream, Stream  # noqa: F401

__all__ = [
    "TetherClient", "Stream", "ReconnectingStream", "Backoff", "operator_name",
    "make_channel", "tls_credentials", "read_recording",
    "TetherError", "InvalidArgument", "NotFound", "AlreadyExists", "FailedPrecondition",
    "ResourceExhausted", "Unavailable", "DeadlineExceeded", "Unimplemented", "Cancelled",
    "Unauthenticated", "PermissionDenied", "error_class",
    "tracker_pb2", "types_pb2", "recording_pb2",
]
