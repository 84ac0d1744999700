"""Reliability: many short-lived subscribers, deadlines, and a camera stall.

- 1000 connect / disconnect cycles in the middle of StreamTargetPose (cancel,
  channel closed under the call, hang-up before the first message): the
  server's memory (VmRSS), file descriptors and threads stay bounded, every
  stream slot is given back, and a new subscriber still gets poses.
- Deadlines: calls whose deadline passes get DEADLINE_EXCEEDED and leave the
  server serving.
- Camera stall (source: serial, a pseudo-terminal UWB board and a recorded
  RGB-D sequence whose times.txt stops delivering frames): the camera turns
  degraded in GetSystemStatus (not disconnected: the camera is there, it just
  sends nothing) and the followed operator drops to UWB only, saying why.

UWB unplug / replug is test_serial.py's. Each test takes well under 60 s.
"""

import os
import re
import threading
import time

import grpc
import pytest

from helpers import Collector
from tether_client import tracker_pb2 as pb
from test_camera_input import POSE_MODEL, write_photo_sequence
from test_serial import board, uwb_status, wait_until  # noqa: F401 (board: a fixture)

CYCLES = 1000
CYCLE_THREADS = 4
# Allowed growth over the 1000 cycles (after a warm-up that lets gRPC size
# its pools): a leak of one descriptor, thread or 64 KiB per cycle is far over.
FD_SLACK = 8
THREAD_SLACK = 8
# Under AddressSanitizer freed memory sits in its quarantine (256 MiB by
# default), so RSS is no measure of a leak there; LeakSanitizer checks at
# tetherd's exit instead (conftest.py fails the test on its report).
RSS_SLACK_KB = 24 * 1024 if not os.environ.get("TETHER_SANITIZER") else 512 * 1024


def proc_status(pid):
    """(VmRSS kB, open fds, threads) of process `pid`."""
    rss = threads = None
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                rss = int(line.split()[1])
            elif line.startswith("Threads:"):
                threads = int(line.split()[1])
    fds = len(os.listdir(f"/proc/{pid}/fd"))
    return rss, fds, threads


def pose_method(channel):
    return channel.unary_stream(
        "/tether.v1.Tracker/StreamTargetPose",
        request_serializer=pb.StreamTargetPoseRequest.SerializeToString,
        response_deserializer=pb.TargetPose.FromString)


def connect_read_disconnect(address, mode, reads=2):
    """One subscriber's life: connect, stream, read `reads` poses, hang up."""
    channel = grpc.insecure_channel(address)
    try:
        call = pose_method(channel)(pb.StreamTargetPoseRequest(include_sources=mode % 2 == 0),
                                    timeout=10)
        if mode == 2:
            return 0  # hang up before the first message: the channel closes under the call
        got = 0
        for _ in call:
            got += 1
            if got >= reads:
                break
        if mode == 0:
            call.cancel()  # a polite cancel; mode 1 just drops the channel
        return got
    finally:
        channel.close()


def run_cycles(address, count, threads):
    errors, received = [], [0]
    lock = threading.Lock()

    def worker(first):
        for i in range(first, count, threads):
            try:
                got = connect_read_disconnect(address, i % 3)
            except grpc.RpcError as e:
                if e.code() == grpc.StatusCode.CANCELLED:
                    continue
                with lock:
                    errors.append(f"cycle {i}: {e.code()}: {e.details()}")
                continue
            with lock:
                received[0] += got

    pool = [threading.Thread(target=worker, args=(k,)) for k in range(threads)]
    for t in pool:
        t.start()
    for t in pool:
        t.join()
    return errors, received[0]


def subscribers(client):
    return client.system_status(timeout_s=5).subscribers


def test_connect_disconnect_cycles_leak_nothing(tetherd):
    client = tetherd.client()
    client.wait_ready(10)
    pid = tetherd.proc.pid
    # Warm-up: gRPC's pools and the first-call allocations.
    errors, _ = run_cycles(tetherd.address, 60, CYCLE_THREADS)
    assert not errors, errors[:5]
    assert wait_until(lambda: subscribers(client) == 0, 5), subscribers(client)
    time.sleep(0.5)
    rss0, fds0, threads0 = proc_status(pid)

    start = time.monotonic()
    errors, received = run_cycles(tetherd.address, CYCLES, CYCLE_THREADS)
    elapsed = time.monotonic() - start
    assert tetherd.proc.poll() is None, f"tetherd exited with {tetherd.proc.returncode}"
    assert not errors, f"{len(errors)} cycles failed: {errors[:5]}"
    # Two thirds of the cycles read 2 poses each.
    assert received >= CYCLES * 2 // 3 * 2 * 0.95, received
    # Every stream slot comes back (a leak would also exhaust max_streams: 256).
    assert wait_until(lambda: subscribers(client) == 0, 5), \
        f"{subscribers(client)} subscribers left after every client hung up"

    def settled():
        rss, fds, threads = proc_status(pid)
        return (fds <= fds0 + FD_SLACK and threads <= threads0 + THREAD_SLACK
                and rss <= rss0 + RSS_SLACK_KB)

    wait_until(settled, 5)
    rss1, fds1, threads1 = proc_status(pid)
    print(f"\n{CYCLES} cycles in {elapsed:.1f} s: VmRSS {rss0} -> {rss1} kB, "
          f"fds {fds0} -> {fds1}, threads {threads0} -> {threads1}")
    assert fds1 <= fds0 + FD_SLACK, f"open fds grew {fds0} -> {fds1}"
    assert threads1 <= threads0 + THREAD_SLACK, f"threads grew {threads0} -> {threads1}"
    assert rss1 <= rss0 + RSS_SLACK_KB, f"VmRSS grew {rss0} -> {rss1} kB"

    # A new subscriber still gets poses, at the simulator's rate.
    poses = Collector(client.stream_target_pose())
    try:
        assert poses.wait_for(25, 5), f"{len(poses.items)} poses in 5 s, error {poses.error}"
    finally:
        poses.stop()
    seq = [m.sequence for m in poses.messages()]
    assert seq == sorted(seq), seq


def test_short_deadlines_expire_and_the_server_carries_on(tetherd):
    client = tetherd.client()
    client.wait_ready(10)
    channel = tetherd.channel()
    status = channel.unary_unary(
        "/tether.v1.Tracker/GetSystemStatus",
        request_serializer=pb.GetSystemStatusRequest.SerializeToString,
        response_deserializer=pb.SystemStatus.FromString)
    # Deadlines of 1 ns and 1 us on a unary call are a race between the
    # client's deadline timer and a loopback reply, and on a warm channel the
    # reply often wins (14 of 20 came back OK in one run; a CI run once had
    # the test's single 1 ns call succeed). What holds: every call ends with
    # its reply or DEADLINE_EXCEEDED, never another error.
    codes = []
    for timeout in (1e-9, 1e-6) * 10:
        try:
            status(pb.GetSystemStatusRequest(), timeout=timeout)
            codes.append(grpc.StatusCode.OK)
        except grpc.RpcError as e:
            codes.append(e.code())
    assert set(codes) <= {grpc.StatusCode.DEADLINE_EXCEEDED, grpc.StatusCode.OK}, codes
    # A stream never ends by itself: with those deadlines it must expire.
    for timeout in (1e-9, 1e-6):
        with pytest.raises(grpc.RpcError) as e:
            for _ in pose_method(channel)(pb.StreamTargetPoseRequest(), timeout=timeout):
                pass
        assert e.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED, e.value
    # A stream's deadline ends it mid-flight, after some poses.
    call = pose_method(channel)(pb.StreamTargetPoseRequest(), timeout=0.3)
    got = 0
    with pytest.raises(grpc.RpcError) as e:
        for _ in call:
            got += 1
    assert e.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED, e.value
    assert got >= 3, f"only {got} poses in 0.3 s"
    # Many streams whose deadlines expire together.
    calls = [pose_method(channel)(pb.StreamTargetPoseRequest(include_sources=True), timeout=0.2)
             for _ in range(50)]
    for c in calls:
        with pytest.raises(grpc.RpcError) as e:
            for _ in c:
                pass
        assert e.value.code() == grpc.StatusCode.DEADLINE_EXCEEDED, e.value
    # The server is fine: every slot back, normal calls, poses.
    assert wait_until(lambda: subscribers(client) == 0, 5), subscribers(client)
    assert client.system_status(timeout_s=5).source == "simulator"
    poses = Collector(client.stream_target_pose())
    try:
        assert poses.wait_for(10, 5), f"{len(poses.items)} poses, error {poses.error}"
    finally:
        poses.stop()


# ---------------------------------------------------------------- camera stall

# The sequence: FRAMES frames 0.2 s apart, then one more STALL_S later. The
# feed plays it at its own pace, so after the first FRAMES the camera is
# connected but silent: a stall, not the end of the recording.
FRAMES = 40
FRAME_PERIOD_S = 0.2
STALL_S = 3600.0
# The photo's two people stand 2.0 m ahead (synthetic depth), at y = -1.0 and
# y = +0.5: the board's tag (test_serial.Board, at (2.0, 0.5)) is on the second.


@pytest.fixture
def stalling_sequence(tmp_path):
    times = [i * FRAME_PERIOD_S for i in range(FRAMES)] + [(FRAMES - 1) * FRAME_PERIOD_S + STALL_S]
    return write_photo_sequence(tmp_path / "stall", FRAMES + 1, 2000, times)


def camera_status(client):
    """The camera's SensorStatus, or None before the camera has reported
    (its feed starts once perception has loaded its models)."""
    return next((s for s in client.system_status().sensors if s.id == "camera"), None)


def frames_read(status):
    """The feed's "N frames read" from the camera's status detail."""
    m = re.search(r"(\d+) frames read", status.detail) if status is not None else None
    return int(m.group(1)) if m else -1


# A sanitizer build of tetherd (TETHER_SANITIZER) loads and runs slower: the
# waits stretch by this factor, the behaviour checked does not change.
TIME_FACTOR = 3.0 if os.environ.get("TETHER_SANITIZER") else 1.0


def test_camera_stall_degrades_to_uwb_only(start_tetherd, stalling_sequence, board):
    start = time.monotonic()
    server = start_tetherd(config=f"""
source: serial
serial:
  device: {board.link}
  protocol: csv
  latency_ms: 5
  stall_timeout_ms: 300
camera_input:
  kind: sequence
  sequence:
    dir: {stalling_sequence}
perception:
  pose:
    kind: openpose
    path: {POSE_MODEL()}
""")
    client = server.client()
    client.create_operator("tagged", "Tag Wearer")
    client.set_target("tagged")
    poses = Collector(client.stream_target_pose(include_sources=True))
    try:
        # The camera plays its FRAMES frames (perception turns them into
        # detections), then stalls: the feed waits for a frame due in an hour.
        assert wait_until(lambda: frames_read(camera_status(client)) >= FRAMES,
                          30 * TIME_FACTOR), camera_status(client)
        stalled_at = time.monotonic()
        before = camera_status(client)
        assert before.measurements > 0, f"no detections reached the engine: {before}"
        assert "the recording ended" not in before.detail, before.detail

        # Degraded within the driver's 2 s (plus perception's last frames)...
        degraded = wait_until(
            lambda: (s := camera_status(client)).state == pb.SensorStatus.STATE_DEGRADED and s,
            6 * TIME_FACTOR)
        assert degraded, camera_status(client)
        # ... and it stays degraded, not disconnected, well past the 3 s after
        # which a sensor the driver knew nothing about would count as gone.
        time.sleep(max(0.0, stalled_at + 4.0 - time.monotonic()))
        for _ in range(3):
            s = camera_status(client)
            assert s.state == pb.SensorStatus.STATE_DEGRADED, s
            assert frames_read(s) == FRAMES, s.detail  # still stalled, not ended or looping
            time.sleep(0.5)
        assert uwb_status(client).state == pb.SensorStatus.STATE_STREAMING, uwb_status(client)

        # The operator is followed by UWB alone, and the stream says so.
        n = len(poses.messages())
        assert poses.wait_for(n + 25, 5), "poses stopped during the camera stall"
        recent = poses.messages()[n:]
        assert all(m.state == pb.TARGET_STATE_UWB_ONLY for m in recent), \
            sorted({pb.TargetState.Name(m.state) for m in recent})
        assert all(not any(src.sensor == pb.SourceEstimate.SENSOR_CAMERA for src in m.sources)
                   for m in recent), recent[-1]
        assert "camera" in recent[-1].state_reason, recent[-1].state_reason
        p = recent[-1]
        assert abs(p.position_m.x - board.x) < 0.3 and abs(p.position_m.y - board.y) < 0.5, p
        target = client.get_target()
        assert target.state == pb.TARGET_STATE_UWB_ONLY, target
        # The camera's person (not the operator) was deleted: nothing updates it.
        assert wait_until(lambda: all(t.has_uwb for t in client.list_tracks().tracks), 5), \
            client.list_tracks()
    finally:
        poses.stop()
    assert time.monotonic() - start < 60 * TIME_FACTOR
