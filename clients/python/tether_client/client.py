"""TetherClient: a small synchronous client for tether.v1.Tracker.

    from tether_client import TetherClient
    with TetherClient("127.0.0.1:50051") as client:
        for pose in client.stream_target_pose(max_rate_hz=10, reconnect=True):
            print(pose.sequence, pose.position_m.x, pose.position_m.y)

Every unary (and client-streaming) call has a deadline: the client's
`timeout_s`, or the call's own `timeout_s=` argument. Server streams have none
unless given one. Errors are raised as tether_client.TetherError subclasses.
Thread-safe as gRPC channels are: one client may be shared by threads.
"""

import grpc

from . import errors
from ._stubs import tracker_pb2, tracker_pb2_grpc
from .channel import make_channel
from .stream import Backoff, ReconnectingStream, Stream

OPERATOR_PREFIX = "operators/"


def operator_name(id_or_name):
    """"alice" or "operators/alice" -> "operators/alice"."""
    if id_or_name.startswith(OPERATOR_PREFIX):
        return id_or_name
    return OPERATOR_PREFIX + id_or_name


def _name(id_or_name, name, what="id_or_name"):
    """The resource name to send: `name` verbatim when given, else
    operator_name(id_or_name)."""
    if name is not None:
        return name
    if id_or_name is None:
        raise TypeError(f"an operator {what} (or name=) is required")
    return operator_name(id_or_name)


class TetherClient:
    """Client for one tetherd at `target` ("host:port").

    timeout_s: the default deadline of every unary and client-streaming call
      (each method also takes `timeout_s=` to override it for that call;
      None there means the default, not "no deadline").
    tls, ca_file, cert_file, key_file, server_name: TLS (see
      channel.make_channel): ca_file is the PEM CA bundle that signed the
      server's certificate, cert_file/key_file the client's certificate and
      key for mutual TLS. Any of them turns TLS on; tls=True alone uses the
      system's roots.
    token: a bearer token, sent as "authorization: Bearer <token>" metadata
      on every call (raw `client.stub` calls included).
    backoff: the Backoff used by reconnecting streams (reconnect=True); the
      channel's own reconnection delays follow it too.
    channel: a preconfigured grpc.Channel to use instead (target, TLS, token
      and options are then ignored; the caller closes it).
    options: extra gRPC channel arguments.
    """

    def __init__(self, target="127.0.0.1:50051", timeout_s=5.0, channel=None, options=None, *,
                 tls=None, ca_file=None, cert_file=None, key_file=None, token=None,
                 server_name=None, backoff=None):
        if timeout_s is not None and timeout_s <= 0:
            raise ValueError("timeout_s must be > 0 (or None for no default deadline)")
        self.target = target
        self.timeout_s = timeout_s
        self.backoff = backoff or Backoff()
        self._owns_channel = channel is None
        if channel is None:
            channel = make_channel(
                target, tls=tls, ca_file=ca_file, cert_file=cert_file, key_file=key_file,
                token=token, server_name=server_name,
                options=self.backoff.channel_options() + list(options or ()))
        self._channel = channel
        self.stub = tracker_pb2_grpc.TrackerStub(self._channel)

    @property
    def channel(self):
        return self._channel

    def close(self):
        if self._owns_channel:
            self._channel.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def wait_ready(self, timeout_s=None):
        """Blocks until the channel is connected (or raises Unavailable)."""
        try:
            grpc.channel_ready_future(self._channel).result(
                timeout=self.timeout_s if timeout_s is None else timeout_s)
        except grpc.FutureTimeoutError:
            raise errors.Unavailable(grpc.StatusCode.UNAVAILABLE,
                                     f"cannot connect to {self.target}") from None

    # ---------------------------------------------------------------- helpers

    def _timeout(self, timeout_s):
        return self.timeout_s if timeout_s is None else timeout_s

    def _unary(self, method, request, timeout_s=None):
        """A unary (or client-streaming, with an iterator) call with a deadline."""
        try:
            return getattr(self.stub, method)(request, timeout=self._timeout(timeout_s))
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e, method) from None

    def _stream(self, method, request, timeout_s=None, reconnect=False, backoff=None,
                on_reconnect=None):
        rpc = getattr(self.stub, method)
        if not reconnect:
            return Stream(rpc(request, timeout=timeout_s), method)
        return ReconnectingStream(lambda remaining_s: rpc(request, timeout=remaining_s), method,
                                  backoff=backoff or self.backoff, deadline_s=timeout_s,
                                  on_reconnect=on_reconnect, channel=self._channel)

    # ---------------------------------------------------------------- operators

    def create_operator(self, operator_id, display_name, *, timeout_s=None):
        """Creates "operators/{operator_id}"; returns the Operator."""
        return self._unary("CreateOperator", tracker_pb2.CreateOperatorRequest(
            operator_id=operator_id, operator=tracker_pb2.Operator(display_name=display_name)),
            timeout_s)

    def get_operator(self, id_or_name=None, *, name=None, timeout_s=None):
        """The Operator. id_or_name: "alice" or "operators/alice"; name=: a
        resource name sent exactly as given."""
        return self._unary("GetOperator",
                           tracker_pb2.GetOperatorRequest(name=_name(id_or_name, name)), timeout_s)

    def list_operators_page(self, page_size=0, page_token="", *, timeout_s=None):
        """One ListOperatorsResponse page (operators, next_page_token)."""
        return self._unary("ListOperators", tracker_pb2.ListOperatorsRequest(
            page_size=page_size, page_token=page_token), timeout_s)

    def iter_operators(self, page_size=0, *, timeout_s=None):
        """Every operator, fetching pages of `page_size` (0 = server default);
        timeout_s is the deadline of each page's call."""
        token = ""
        while True:
            page = self.list_operators_page(page_size, token, timeout_s=timeout_s)
            yield from page.operators
            token = page.next_page_token
            if not token:
                return

    def list_operators(self, page_size=0, *, timeout_s=None):
        """Every operator as a list (follows next_page_token)."""
        return list(self.iter_operators(page_size, timeout_s=timeout_s))

    def delete_operator(self, id_or_name=None, *, name=None, timeout_s=None):
        """Erases the operator and their templates."""
        self._unary("DeleteOperator",
                    tracker_pb2.DeleteOperatorRequest(name=_name(id_or_name, name)), timeout_s)

    # ---------------------------------------------------------------- enrollment, identity

    def enroll_operator(self, id_or_name=None, timeout_s=0, *, name=None, deadline_s=None):
        """Live enrollment from the camera: a Stream of EnrollmentProgress,
        ending with STAGE_DONE (or an error such as DEADLINE_EXCEEDED).

        timeout_s is the request's field: how long the server tries
        (0 = its default, 60 s). deadline_s is this client's deadline on the
        stream (None: none; the server's timeout ends it)."""
        return self._stream("EnrollOperator", tracker_pb2.EnrollOperatorRequest(
            name=_name(id_or_name, name), timeout_s=timeout_s), timeout_s=deadline_s)

    def upload_enrollment_images(self, id_or_name=None, images=(), *, name=None,
                                 timeout_s=None):
        """Enrolls from photos (an iterable of JPEG/PNG bytes), all or none;
        returns the Operator with its template counts. Perception is slow on
        small machines: give a generous timeout_s for many photos."""
        resource = _name(id_or_name, name)

        def requests():
            yield tracker_pb2.UploadEnrollmentImagesRequest(name=resource)
            for image in images:
                yield tracker_pb2.UploadEnrollmentImagesRequest(image=image)
        return self._unary("UploadEnrollmentImages", requests(), timeout_s)

    def identify_image(self, image, *, timeout_s=None):
        """IdentifyImageResponse: every face and person in a JPEG/PNG, with
        the best operator and score ("" = unknown)."""
        return self._unary("IdentifyImage", tracker_pb2.IdentifyImageRequest(image=image),
                           timeout_s)

    # ---------------------------------------------------------------- target

    def set_target(self, id_or_name=None, *, operator=None, timeout_s=None):
        """Follows this operator; returns the Target. operator=: a resource
        name sent exactly as given."""
        return self._unary("SetTarget", tracker_pb2.SetTargetRequest(
            operator=_name(id_or_name, operator)), timeout_s)

    def get_target(self, *, timeout_s=None):
        return self._unary("GetTarget", tracker_pb2.GetTargetRequest(), timeout_s)

    def clear_target(self, *, timeout_s=None):
        return self._unary("ClearTarget", tracker_pb2.ClearTargetRequest(), timeout_s)

    def stream_target_pose(self, max_rate_hz=0, include_sources=False, *, timeout_s=None,
                           reconnect=False, backoff=None, on_reconnect=None):
        """A stream of TargetPose; max_rate_hz 0 = every engine update.

        timeout_s: a deadline on the whole stream (None: none).
        reconnect=True: a ReconnectingStream that resubscribes with the same
        request, with exponential backoff (`backoff`, default the client's),
        when the stream fails with UNAVAILABLE (server restarting, shutting
        down or unreachable); other errors still raise.
        on_reconnect(attempt, error, delay_s) is called before each wait."""
        return self._stream("StreamTargetPose", tracker_pb2.StreamTargetPoseRequest(
            max_rate_hz=max_rate_hz, include_sources=include_sources), timeout_s,
            reconnect, backoff, on_reconnect)

    # ---------------------------------------------------------------- tracks

    def list_tracks(self, *, timeout_s=None):
        """ListTracksResponse: every live track and its measurement time."""
        return self._unary("ListTracks", tracker_pb2.ListTracksRequest(), timeout_s)

    def stream_tracks(self, max_rate_hz=0, *, timeout_s=None, reconnect=False, backoff=None,
                      on_reconnect=None):
        """A stream of StreamTracksResponse: a snapshot, updates, heartbeats
        (after a reconnect: a fresh snapshot). Arguments as stream_target_pose."""
        return self._stream("StreamTracks",
                            tracker_pb2.StreamTracksRequest(max_rate_hz=max_rate_hz), timeout_s,
                            reconnect, backoff, on_reconnect)

    # ---------------------------------------------------------------- odometry, status

    def publish_odometry(self, samples, *, timeout_s=None):
        """Sends OdometrySample messages (an iterable); returns the accepted
        count. The deadline covers the whole upload."""
        return self._unary("PublishOdometry", iter(samples), timeout_s).accepted

    def system_status(self, *, timeout_s=None):
        return self._unary("GetSystemStatus", tracker_pb2.GetSystemStatusRequest(), timeout_s)
