"""Shared helpers for the integration tests."""

import socket
import threading
import time

import grpc

from tether_client import TetherError, tracker_pb2

STATE = tracker_pb2.TargetState
TRACKING_STATES = {STATE.Value(n) for n in (
    "TARGET_STATE_TRACKING", "TARGET_STATE_UWB_ONLY", "TARGET_STATE_CAMERA_ONLY",
    "TARGET_STATE_COASTING", "TARGET_STATE_REACQUIRING")}


def free_port():
    """A TCP port that was free a moment ago (tetherd does not report port 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def ts_seconds(ts):
    """google.protobuf.Timestamp -> float seconds."""
    return ts.seconds + ts.nanos * 1e-9


class Collector:
    """Reads a stream on a thread: `items` gets (monotonic receive time, message).

    Stop it with stop() (cancels the stream); `error` holds the exception that
    ended the stream, if any, and `ended` is set when it ended.
    """

    def __init__(self, stream, limit=None):
        self.stream = stream
        self.items = []
        self.error = None
        self.ended = threading.Event()
        self._limit = limit
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        try:
            for message in self.stream:
                self.items.append((time.monotonic(), message))
                if self._limit is not None and len(self.items) >= self._limit:
                    break
        except (TetherError, grpc.RpcError) as e:
            self.error = e
        finally:
            self.ended.set()

    def messages(self):
        return [m for _, m in self.items]

    def wait_for(self, count, timeout_s):
        """True once `count` messages arrived (False after timeout_s)."""
        deadline = time.monotonic() + timeout_s
        while len(self.items) < count and time.monotonic() < deadline and not self.ended.is_set():
            time.sleep(0.01)
        return len(self.items) >= count

    def stop(self):
        self.stream.cancel()
        self._thread.join(timeout=5)
        assert not self._thread.is_alive(), "the stream did not end after cancel()"
        return self.messages()


def window(items, start, end):
    """Messages received in [start, end) (monotonic seconds)."""
    return [m for t, m in items if start <= t < end]


def assert_covariance_pd(cov, what):
    assert cov.xx > 0, f"{what}: xx = {cov.xx} must be > 0"
    assert cov.yy > 0, f"{what}: yy = {cov.yy} must be > 0"
    det = cov.xx * cov.yy - cov.xy * cov.xy
    assert det > 0, f"{what}: det = {det} (xx {cov.xx}, xy {cov.xy}, yy {cov.yy}) must be > 0"


def max_gap(sequences):
    """The largest step between consecutive sequence numbers."""
    return max((b - a for a, b in zip(sequences, sequences[1:])), default=0)


# Small HTTP/2 windows (and no BDP probing, which would grow them), so a client
# that does not read stalls its stream after a few messages: the server's
# write stays in flight.
STALLED_CHANNEL_OPTIONS = [("grpc.http2.lookahead_bytes", 1024), ("grpc.http2.bdp_probe", 0)]


def open_stalled_pose_stream(server, include_sources=True):
    """A StreamTargetPose call (by default with sources: big messages) on a
    small-window channel, that nobody reads until the caller iterates it."""
    channel = server.channel(STALLED_CHANNEL_OPTIONS)
    return channel.unary_stream(
        "/tether.v1.Tracker/StreamTargetPose",
        request_serializer=tracker_pb2.StreamTargetPoseRequest.SerializeToString,
        response_deserializer=tracker_pb2.TargetPose.FromString)(
            tracker_pb2.StreamTargetPoseRequest(include_sources=include_sources))
