"""TetherClient: a small synchronous client for tether.v1.Tracker.

    from tether_client import TetherClient
    with TetherClient("127.0.0.1:50051") as client:
        for pose in client.stream_target_pose(max_rate_hz=10):
            print(pose.sequence, pose.position_m.x, pose.position_m.y)

Unary calls have a deadline (timeout_s); streams have none. Errors are raised
as tether_client.TetherError subclasses. Thread-safe as gRPC channels are: one
client may be shared by threads.
"""

import grpc

from . import errors
from ._stubs import tracker_pb2, tracker_pb2_grpc

OPERATOR_PREFIX = "operators/"


def operator_name(id_or_name):
    """"alice" or "operators/alice" -> "operators/alice"."""
    if id_or_name.startswith(OPERATOR_PREFIX):
        return id_or_name
    return OPERATOR_PREFIX + id_or_name


class Stream:
    """A server stream: iterate it for messages; cancel() ends it.

    Iteration raises TetherError when the server ends the stream with an error
    (e.g. Unavailable on shutdown) and simply stops after cancel().
    """

    def __init__(self, call, method):
        self._call = call
        self._method = method
        self._cancelled = False

    def __iter__(self):
        return self

    def __next__(self):
        try:
            return next(self._call)
        except grpc.RpcError as e:
            if self._cancelled and e.code() == grpc.StatusCode.CANCELLED:
                raise StopIteration from None
            raise errors.from_rpc_error(e, self._method) from None

    def cancel(self):
        self._cancelled = True
        self._call.cancel()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.cancel()
        return False


class TetherClient:
    """Client for one tetherd at `target` ("host:port"), plaintext.

    `timeout_s` is the deadline of every unary call. `channel` may be given to
    use a preconfigured grpc.Channel instead (target is then ignored).
    """

    def __init__(self, target="127.0.0.1:50051", timeout_s=5.0, channel=None, options=None):
        self.target = target
        self.timeout_s = timeout_s
        self._owns_channel = channel is None
        self._channel = channel or grpc.insecure_channel(target, options=options or ())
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

    def _unary(self, method, request):
        try:
            return getattr(self.stub, method)(request, timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e, method) from None

    def _stream(self, method, request):
        return Stream(getattr(self.stub, method)(request), method)

    # ---------------------------------------------------------------- operators

    def create_operator(self, operator_id, display_name):
        """Creates "operators/{operator_id}"; returns the Operator."""
        return self._unary("CreateOperator", tracker_pb2.CreateOperatorRequest(
            operator_id=operator_id, operator=tracker_pb2.Operator(display_name=display_name)))

    def get_operator(self, id_or_name):
        return self._unary("GetOperator",
                           tracker_pb2.GetOperatorRequest(name=operator_name(id_or_name)))

    def iter_operators(self, page_size=0):
        """Every operator, fetching pages of `page_size` (0 = server default)."""
        token = ""
        while True:
            page = self._unary("ListOperators", tracker_pb2.ListOperatorsRequest(
                page_size=page_size, page_token=token))
            yield from page.operators
            token = page.next_page_token
            if not token:
                return

    def list_operators(self, page_size=0):
        """Every operator as a list (follows next_page_token)."""
        return list(self.iter_operators(page_size))

    def delete_operator(self, id_or_name):
        self._unary("DeleteOperator",
                    tracker_pb2.DeleteOperatorRequest(name=operator_name(id_or_name)))

    # ---------------------------------------------------------------- enrollment, identity

    def enroll_operator(self, id_or_name, timeout_s=0):
        """Live enrollment from the camera: a Stream of EnrollmentProgress,
        ending with STAGE_DONE (or an error such as DEADLINE_EXCEEDED)."""
        return self._stream("EnrollOperator", tracker_pb2.EnrollOperatorRequest(
            name=operator_name(id_or_name), timeout_s=timeout_s))

    def upload_enrollment_images(self, id_or_name, images):
        """Enrolls from photos (an iterable of JPEG/PNG bytes), all or none;
        returns the Operator with its template counts."""
        def requests():
            yield tracker_pb2.UploadEnrollmentImagesRequest(name=operator_name(id_or_name))
            for image in images:
                yield tracker_pb2.UploadEnrollmentImagesRequest(image=image)
        try:
            return self.stub.UploadEnrollmentImages(requests(), timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e, "UploadEnrollmentImages") from None

    def identify_image(self, image):
        """IdentifyImageResponse: every face and person in a JPEG/PNG, with
        the best operator and score ("" = unknown)."""
        return self._unary("IdentifyImage", tracker_pb2.IdentifyImageRequest(image=image))

    # ---------------------------------------------------------------- target

    def set_target(self, id_or_name):
        """Follows this operator; returns the Target."""
        return self._unary("SetTarget",
                           tracker_pb2.SetTargetRequest(operator=operator_name(id_or_name)))

    def get_target(self):
        return self._unary("GetTarget", tracker_pb2.GetTargetRequest())

    def clear_target(self):
        return self._unary("ClearTarget", tracker_pb2.ClearTargetRequest())

    def stream_target_pose(self, max_rate_hz=0, include_sources=False):
        """A Stream of TargetPose; max_rate_hz 0 = every engine update."""
        return self._stream("StreamTargetPose", tracker_pb2.StreamTargetPoseRequest(
            max_rate_hz=max_rate_hz, include_sources=include_sources))

    # ---------------------------------------------------------------- tracks

    def list_tracks(self):
        """ListTracksResponse: every live track and its measurement time."""
        return self._unary("ListTracks", tracker_pb2.ListTracksRequest())

    def stream_tracks(self, max_rate_hz=0):
        """A Stream of StreamTracksResponse: a snapshot, updates, heartbeats."""
        return self._stream("StreamTracks",
                            tracker_pb2.StreamTracksRequest(max_rate_hz=max_rate_hz))

    # ---------------------------------------------------------------- odometry, status

    def publish_odometry(self, samples):
        """Sends OdometrySample messages (an iterable); returns the accepted count."""
        try:
            response = self.stub.PublishOdometry(iter(samples), timeout=self.timeout_s)
        except grpc.RpcError as e:
            raise errors.from_rpc_error(e, "PublishOdometry") from None
        return response.accepted

    def system_status(self):
        return self._unary("GetSystemStatus", tracker_pb2.GetSystemStatusRequest())
