"""Finds the generated tether.v1 stubs (built by CMake, never committed).

The build writes them to <build>/python (target `python_stubs`). They are
found, in order, on sys.path (e.g. PYTHONPATH=<build>/python), in the
directory named by $TETHER_PYTHON_STUBS, or in the default preset's build
directory next to this source tree (<repo>/build/python).
"""

import importlib
import os
import sys

_HERE = os.path.dirname(os.path.abspath(__file__))
_REPO = os.path.normpath(os.path.join(_HERE, "..", "..", ".."))


def _candidates():
    env = os.environ.get("TETHER_PYTHON_STUBS")
    if env:
        yield env
    yield os.path.join(_REPO, "build", "python")


def _import_stubs():
    try:
        return _load()
    except ImportError as first_error:
        for directory in _candidates():
            if os.path.isfile(os.path.join(directory, "tether", "v1", "tracker_pb2.py")):
                if directory not in sys.path:
                    sys.path.insert(0, directory)
                return _load()
        raise ImportError(
            "tether_client: the generated tether.v1 Python stubs were not found. Build them "
            "(cmake --build <build> --target python_stubs) and put <build>/python on "
            "PYTHONPATH or in TETHER_PYTHON_STUBS.") from first_error


def _load():
    names = ("types_pb2", "tracker_pb2", "tracker_pb2_grpc", "recording_pb2")
    return tuple(importlib.import_module("tether.v1." + n) for n in names)


types_pb2, tracker_pb2, tracker_pb2_grpc, recording_pb2 = _import_stubs()
