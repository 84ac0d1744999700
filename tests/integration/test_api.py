"""The unary and small streaming RPCs: operators, target, tracks, odometry,
status, and the error contract (codes and field-naming messages)."""

import math
import re
import time

import grpc
import pytest
from google.protobuf import timestamp_pb2

from helpers import (STATE, TRACKING_STATES, Collector, assert_covariance_pd, free_port,
                     ts_seconds)
from tether_client import (AlreadyExists, InvalidArgument, NotFound, ResourceExhausted,
                           TetherClient, TetherError, tracker_pb2)

SIM_OPERATOR = "operators/sim-operator"
NO_TARGET = STATE.Value("TARGET_STATE_NO_TARGET")
TRACK_ID = re.compile(r"^tracks/[0-9]+$")
pb = tracker_pb2


def rpc_error(fn, *args, **kwargs):
    """The grpc.RpcError that fn(*args) raises (fails if it succeeds)."""
    with pytest.raises(grpc.RpcError) as e:
        result = fn(*args, timeout=5, **kwargs)
        # Server streams report errors on the first read.
        if hasattr(result, "__next__"):
            next(result)
    return e.value


def sample(i, **overrides):
    s = pb.OdometrySample(time=timestamp_pb2.Timestamp(seconds=1_700_000_000 + i, nanos=1000),
                          frame="odom", yaw_rad=0.01 * i)
    s.position_m.x = 0.05 * i
    s.velocity_mps.x = 0.5
    for k, v in overrides.items():
        if k == "time":
            s.ClearField("time") if v is None else s.time.CopyFrom(v)
        else:
            setattr(s, k, v)
    return s


# ---------------------------------------------------------------- INVALID_ARGUMENT

# (description, stub method, request, expected message prefix)
BAD_REQUESTS = [
    ("GetOperator name without prefix", "GetOperator", pb.GetOperatorRequest(name="alice"),
     'name: must look like "operators/{operator_id}"'),
    ("GetOperator empty name", "GetOperator", pb.GetOperatorRequest(), "name: "),
    ("GetOperator bad id in name", "GetOperator", pb.GetOperatorRequest(name="operators/Alice"),
     "name: "),
    ("DeleteOperator bad name", "DeleteOperator", pb.DeleteOperatorRequest(name="people/x"),
     "name: "),
    ("SetTarget bad name", "SetTarget", pb.SetTargetRequest(operator="sim-operator"), "operator: "),
    ("CreateOperator id starting with a digit", "CreateOperator",
     pb.CreateOperatorRequest(operator_id="1alice", operator=pb.Operator(display_name="A")),
     "operator_id: "),
    ("CreateOperator empty id", "CreateOperator",
     pb.CreateOperatorRequest(operator=pb.Operator(display_name="A")), "operator_id: "),
    ("CreateOperator upper-case id", "CreateOperator",
     pb.CreateOperatorRequest(operator_id="aLice", operator=pb.Operator(display_name="A")),
     "operator_id: "),
    ("CreateOperator 64-character id", "CreateOperator",
     pb.CreateOperatorRequest(operator_id="a" * 64, operator=pb.Operator(display_name="A")),
     "operator_id: "),
    ("CreateOperator empty display_name", "CreateOperator",
     pb.CreateOperatorRequest(operator_id="alice"), "operator.display_name: "),
    ("CreateOperator 129-character display_name", "CreateOperator",
     pb.CreateOperatorRequest(operator_id="alice", operator=pb.Operator(display_name="x" * 129)),
     "operator.display_name: "),
    ("ListOperators negative page_size", "ListOperators", pb.ListOperatorsRequest(page_size=-1),
     "page_size: "),
    ("ListOperators page_size over 1000", "ListOperators",
     pb.ListOperatorsRequest(page_size=1001), "page_size: "),
    ("ListOperators forged page_token", "ListOperators",
     pb.ListOperatorsRequest(page_token="not a token!"), "page_token: "),
    ("StreamTargetPose negative max_rate_hz", "StreamTargetPose",
     pb.StreamTargetPoseRequest(max_rate_hz=-1), "max_rate_hz: "),
    ("StreamTargetPose NaN max_rate_hz", "StreamTargetPose",
     pb.StreamTargetPoseRequest(max_rate_hz=math.nan), "max_rate_hz: "),
    ("StreamTargetPose infinite max_rate_hz", "StreamTargetPose",
     pb.StreamTargetPoseRequest(max_rate_hz=math.inf), "max_rate_hz: "),
    ("StreamTracks negative max_rate_hz", "StreamTracks",
     pb.StreamTracksRequest(max_rate_hz=-0.5), "max_rate_hz: "),
]


def test_invalid_arguments_name_the_field(client):
    failures = []
    for what, method, request, prefix in BAD_REQUESTS:
        e = rpc_error(getattr(client.stub, method), request)
        if e.code() != grpc.StatusCode.INVALID_ARGUMENT or not e.details().startswith(prefix):
            failures.append(f"{what}: got {e.code().name} {e.details()!r}, want INVALID_ARGUMENT "
                            f"{prefix!r}...")
    assert not failures, "\n".join(failures)
    # Nothing was created by the rejected requests.
    assert [o.name for o in client.list_operators()] == [SIM_OPERATOR]


def test_client_raises_typed_errors_with_the_server_message(client):
    with pytest.raises(InvalidArgument) as e:
        client.list_operators(page_size=-5)
    assert e.value.code == grpc.StatusCode.INVALID_ARGUMENT
    assert e.value.message.startswith("page_size: ")
    assert e.value.method == "ListOperators"
    with pytest.raises(InvalidArgument) as e:
        next(iter(client.stream_target_pose(max_rate_hz=-1)))
    assert e.value.message.startswith("max_rate_hz: ")
    assert isinstance(e.value, TetherError)


def test_bad_odometry_samples_are_rejected_with_their_index(client):
    e = rpc_error(client.stub.PublishOdometry, iter([sample(0, time=None)]))
    assert e.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert e.details().startswith("sample 0: time: "), e.details()

    e = rpc_error(client.stub.PublishOdometry,
                  iter([sample(0), sample(1), sample(2, yaw_rad=math.nan), sample(3)]))
    assert e.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert e.details().startswith("sample 2: yaw_rad: "), e.details()

    bad_velocity = sample(0)
    bad_velocity.velocity_mps.y = math.inf
    with pytest.raises(InvalidArgument) as ce:
        client.publish_odometry([bad_velocity])
    assert ce.value.message.startswith("sample 0: velocity_mps.y: "), ce.value.message


def test_publish_odometry_accepts_valid_samples(client):
    assert client.publish_odometry(sample(i) for i in range(25)) == 25
    assert client.publish_odometry([]) == 0


# ---------------------------------------------------------------- operators

def test_operator_crud_and_not_found(client):
    before = time.time()
    alice = client.create_operator("alice", "Alice Rossi")
    assert alice.name == "operators/alice"
    assert alice.display_name == "Alice Rossi"
    assert before - 5 <= ts_seconds(alice.create_time) <= time.time() + 5
    assert alice.face_templates == 0 and alice.body_templates == 0

    assert client.get_operator("alice") == alice
    assert client.get_operator("operators/alice") == alice
    with pytest.raises(AlreadyExists) as e:
        client.create_operator("alice", "Another Alice")
    assert "alice" in e.value.message
    with pytest.raises(AlreadyExists):
        client.create_operator("sim-operator", "Impostor")
    assert client.get_operator("alice").display_name == "Alice Rossi"

    assert {o.name for o in client.list_operators()} == {SIM_OPERATOR, "operators/alice"}
    client.delete_operator("alice")
    for call in (client.get_operator, client.delete_operator, client.set_target):
        with pytest.raises(NotFound) as e:
            call("alice")
        assert "alice" in e.value.message, e.value.message
    assert [o.name for o in client.list_operators()] == [SIM_OPERATOR]


def test_display_name_limit_counts_characters_not_bytes(client):
    name = "é" * 100
    assert client.create_operator("eve", name).display_name == name


def test_list_operators_pages(client):
    ids = [f"op-{c}" for c in "edcba"]  # created out of order
    for i in ids:
        client.create_operator(i, f"Operator {i}")
    everyone = sorted(["sim-operator"] + ids)

    pages, token = [], ""
    while True:
        page = client.stub.ListOperators(pb.ListOperatorsRequest(page_size=2, page_token=token),
                                         timeout=5)
        pages.append([o.name.split("/", 1)[1] for o in page.operators])
        token = page.next_page_token
        if not token:
            break
        assert len(pages) < 10, "paging does not end"
    assert [len(p) for p in pages] == [2, 2, 2], pages
    assert sorted(sum(pages, [])) == everyone, pages

    assert sorted(o.name.split("/", 1)[1] for o in client.list_operators(page_size=2)) == everyone
    first = client.stub.ListOperators(pb.ListOperatorsRequest(page_size=5), timeout=5)
    assert len(first.operators) == 5 and first.next_page_token
    one_page = client.stub.ListOperators(pb.ListOperatorsRequest(), timeout=5)
    assert len(one_page.operators) == 6 and one_page.next_page_token == ""


# ---------------------------------------------------------------- target

def _first_pose(stream, predicate, timeout_s=3.0):
    c = Collector(stream)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for i, p in enumerate(c.messages()):
            if predicate(p):
                return c, i
        time.sleep(0.02)
    c.stop()
    raise AssertionError(f"no matching pose within {timeout_s} s: "
                         f"{[STATE.Name(p.state) for p in c.messages()[-5:]]}")


def test_set_get_clear_target(client):
    target = client.get_target()
    assert target.operator == SIM_OPERATOR
    assert target.state in TRACKING_STATES | {STATE.Value("TARGET_STATE_LOST")}, target

    cleared = client.clear_target()
    assert cleared.operator == "" and cleared.state == NO_TARGET, cleared
    assert client.get_target() == cleared

    # Poses keep flowing, saying there is no target.
    poses, i = _first_pose(client.stream_target_pose(), lambda p: p.state == NO_TARGET)
    assert poses.wait_for(i + 10, 2)
    after = poses.stop()[i:]
    assert all(p.state == NO_TARGET for p in after), [STATE.Name(p.state) for p in after]

    # Following again: the simulated operator is tracked again.
    t = client.set_target("sim-operator")
    assert t.operator == SIM_OPERATOR
    poses, _ = _first_pose(client.stream_target_pose(),
                           lambda p: p.state in TRACKING_STATES and p.operator == SIM_OPERATOR)
    poses.stop()
    assert client.get_target().operator == SIM_OPERATOR

    # Someone who is not in the scene can be chosen; they are not tracked.
    client.create_operator("bob", "Bob")
    t = client.set_target("operators/bob")
    assert t.operator == "operators/bob" and t.state != NO_TARGET, t

    # Deleting the followed operator stops following them.
    client.delete_operator("bob")
    t = client.get_target()
    assert t.operator == "" and t.state == NO_TARGET, t


# ---------------------------------------------------------------- tracks

def _check_track(t, what):
    assert TRACK_ID.match(t.id), f"{what}: track id {t.id!r}"
    assert t.status != pb.Track.STATUS_UNSPECIFIED, what
    if t.status != pb.Track.STATUS_DELETED:
        assert t.frame == "robot", what
        assert_covariance_pd(t.position_covariance_m2, f"{what} {t.id}")
    assert 0 <= t.identity_confidence <= 1, what


def test_list_tracks(client):
    deadline = time.monotonic() + 3
    tracks = client.list_tracks()
    while not tracks.tracks and time.monotonic() < deadline:
        time.sleep(0.1)
        tracks = client.list_tracks()
    assert tracks.tracks, "no tracks after 3 s of simulation"
    assert ts_seconds(tracks.measurement_time) > 0
    for t in tracks.tracks:
        _check_track(t, "ListTracks")
    assert len({t.id for t in tracks.tracks}) == len(tracks.tracks)


def test_stream_tracks_snapshot_then_updates(client):
    time.sleep(1.0)  # people in view
    c = Collector(client.stream_tracks())
    time.sleep(2.5)
    messages = c.stop()
    assert c.error is None, c.error
    assert messages and messages[0].WhichOneof("event") == "snapshot", messages[:1]
    for t in messages[0].snapshot.tracks:
        _check_track(t, "snapshot")
    assert [m.sequence for m in messages] == list(range(1, len(messages) + 1))
    kinds = [m.WhichOneof("event") for m in messages[1:]]
    assert set(kinds) <= {"update", "heartbeat"}, set(kinds)
    updates = [m.update for m in messages[1:] if m.HasField("update")]
    assert len(updates) >= 10, f"{len(updates)} track updates in 2.5 s"
    for t in updates:
        _check_track(t, "update")
    assert all(ts_seconds(m.publish_time) > 0 for m in messages)


def test_stream_tracks_heartbeats_when_idle(start_tetherd):
    # A 1 s simulation: then nothing changes and the stream only heartbeats.
    server = start_tetherd(config="simulator: {duration_s: 1, seed: 3}\n")
    client = server.client()
    c = Collector(client.stream_tracks())
    time.sleep(4.0)
    messages = c.stop()
    assert messages[0].HasField("snapshot")
    beats = [(t, m) for t, m in c.items if m.HasField("heartbeat")]
    assert len(beats) >= 2, [m.WhichOneof("event") for m in messages]
    spacing = [b[0] - a[0] for a, b in zip(beats, beats[1:])]
    assert all(0.7 <= s <= 1.5 for s in spacing), f"heartbeat spacing {spacing}, want ~1 s"
    first_beat = messages.index(beats[0][1])
    assert all(m.HasField("heartbeat") for m in messages[first_beat:])


# ---------------------------------------------------------------- status

def test_system_status(client):
    streams = [Collector(client.stream_target_pose()), Collector(client.stream_tracks())]
    for s in streams:
        assert s.wait_for(1, 3)
    time.sleep(max(0.0, 3.0 - (time.monotonic() - streams[0].items[0][0])))
    status = client.system_status()
    assert status.version and status.source == "simulator"
    assert 0 < ts_seconds(status.start_time) <= time.time() + 1
    assert status.subscribers == 2
    assert status.poses_published > 0
    sensors = {s.id: s for s in status.sensors}
    assert {"uwb", "camera"} <= set(sensors), list(sensors)
    for s in sensors.values():
        assert s.state == pb.SensorStatus.STATE_STREAMING, s
        assert s.measurements > 0 and ts_seconds(s.last_measurement_time) > 0, s
    assert abs(sensors["uwb"].rate_hz - 50) <= 5, sensors["uwb"]
    assert abs(sensors["camera"].rate_hz - 15) <= 3, sensors["camera"]
    for s in streams:
        s.stop()


# ---------------------------------------------------------------- limits and UNIMPLEMENTED

def test_too_many_streams(start_tetherd):
    server = start_tetherd(config="service: {max_streams: 3}\n")
    client = server.client()
    open_streams = [Collector(client.stream_target_pose()), Collector(client.stream_target_pose()),
                    Collector(client.stream_tracks())]
    for s in open_streams:
        assert s.wait_for(1, 3), "an admitted stream got nothing"
    for extra in (client.stream_target_pose, client.stream_tracks):
        with pytest.raises(ResourceExhausted) as e:
            next(iter(extra()))
        assert e.value.message.startswith("too many streams"), e.value.message
    # Unary calls are not limited.
    assert client.system_status().subscribers == 3

    # A finished stream frees its slot.
    open_streams.pop().stop()
    deadline = time.monotonic() + 3
    while True:
        try:
            replacement = Collector(client.stream_target_pose())
            if replacement.wait_for(1, 2):
                break
        except ResourceExhausted:
            pass
        assert time.monotonic() < deadline, "the cancelled stream's slot was never freed"
        time.sleep(0.1)
    for s in open_streams + [replacement]:
        s.stop()


def test_oversized_message(start_tetherd):
    server = start_tetherd(config="service: {max_message_bytes: 65536}\n")
    client = server.client()
    with pytest.raises(ResourceExhausted):
        client.create_operator("big", "x" * 100_000)
    # The connection and the server are fine afterwards.
    assert client.create_operator("small", "Small").name == "operators/small"
    with pytest.raises(NotFound):
        client.get_operator("big")


def test_identity_rpcs_reject_truncated_images(client):
    e = rpc_error(client.stub.IdentifyImage, pb.IdentifyImageRequest(image=b"\xff\xd8\xff"))
    assert e.code() == grpc.StatusCode.INVALID_ARGUMENT, e
    assert e.details().startswith("image: not a JPEG or PNG"), e
    e = rpc_error(client.stub.UploadEnrollmentImages, iter([
        pb.UploadEnrollmentImagesRequest(name=SIM_OPERATOR),
        pb.UploadEnrollmentImagesRequest(image=b"\x89PNG")]))
    assert e.code() == grpc.StatusCode.INVALID_ARGUMENT, e
    assert e.details().startswith("message 1: image: not a JPEG or PNG"), e


def test_unreachable_server_is_unavailable():
    with TetherClient(f"127.0.0.1:{free_port()}", timeout_s=1) as c:
        with pytest.raises(TetherError) as e:
            c.get_target()
    assert e.value.code in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
