"""Python client for the Tether service (tether.v1).

The generated stubs (tether.v1.*_pb2) come from the CMake build (target
`python_stubs`, written to <build>/python); see _stubs.py for how they are
found.
"""

from ._stubs import recording_pb2, tracker_pb2, types_pb2  # noqa: F401
from .client import Stream, TetherClient, operator_name  # noqa: F401
from .errors import (  # noqa: F401
    AlreadyExists,
    Cancelled,
    DeadlineExceeded,
    FailedPrecondition,
    InvalidArgument,
    NotFound,
    ResourceExhausted,
    TetherError,
    Unavailable,
    Unimplemented,
)
from .recording import read_recording  # noqa: F401

__all__ = [
    "TetherClient", "Stream", "operator_name", "read_recording",
    "TetherError", "InvalidArgument", "NotFound", "AlreadyExists", "FailedPrecondition",
    "ResourceExhausted", "Unavailable", "DeadlineExceeded", "Unimplemented", "Cancelled",
    "tracker_pb2", "types_pb2", "recording_pb2",
]
