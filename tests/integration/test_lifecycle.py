"""Health checking and graceful shutdown."""

import os
import time

import grpc
import pytest

from helpers import Collector, open_stalled_pose_stream
from tether_client import Unavailable
from tether_testing_protos.health.v1 import health_pb2, health_pb2_grpc

SERVING = health_pb2.HealthCheckResponse.SERVING
NOT_SERVING = health_pb2.HealthCheckResponse.NOT_SERVING


def test_health_reports_serving(tetherd):
    health = health_pb2_grpc.HealthStub(tetherd.channel())
    r = health.Check(health_pb2.HealthCheckRequest(service=""), timeout=5)
    assert r.status == SERVING, r
    with pytest.raises(grpc.RpcError) as e:
        health.Check(health_pb2.HealthCheckRequest(service="no.such.Service"), timeout=5)
    assert e.value.code() == grpc.StatusCode.NOT_FOUND


def test_health_reports_serving_per_service(tetherd):
    health = health_pb2_grpc.HealthStub(tetherd.channel())
    r = health.Check(health_pb2.HealthCheckRequest(service="tether.v1.Tracker"), timeout=5)
    assert r.status == SERVING, r


def _health_after_shutdown_began(channel):
    """NOT_SERVING, or None when the server no longer answers."""
    try:
        return health_pb2_grpc.HealthStub(channel).Check(
            health_pb2.HealthCheckRequest(service=""), timeout=1).status
    except grpc.RpcError as e:
        assert e.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED,
                            grpc.StatusCode.CANCELLED), e
        return None


# Under a sanitizer build (TETHER_SANITIZER, docs/decisions/0009) everything is
# several times slower and LeakSanitizer scans the heap at exit: the time
# limits below stretch by this factor; what must happen does not change.
TIME_FACTOR = 10.0 if os.environ.get("TETHER_SANITIZER") else 1.0


def test_sigterm_ends_streams_with_unavailable_and_exits_quickly(tetherd, client):
    streams = [Collector(client.stream_target_pose()),
               Collector(client.stream_target_pose(max_rate_hz=5)),
               Collector(client.stream_tracks())]
    for s in streams:
        assert s.wait_for(1, 3), "no messages before shutdown"
    # A subscriber that stopped reading must not hold the shutdown up.
    stalled = open_stalled_pose_stream(tetherd)
    watch = Collector(health_pb2_grpc.HealthStub(tetherd.channel()).Watch(
        health_pb2.HealthCheckRequest(service="")))
    assert watch.wait_for(1, 3) and watch.messages()[0].status == SERVING
    time.sleep(1.0)  # the stalled stream's window fills

    health_channel = tetherd.channel()
    grpc.channel_ready_future(health_channel).result(timeout=5)
    t0 = time.monotonic()
    tetherd.signal()
    for s in streams:
        assert s.ended.wait(2.5 * TIME_FACTOR), "a stream did not end after SIGTERM"
    ended_s = time.monotonic() - t0
    health = _health_after_shutdown_began(health_channel)
    rc = tetherd.wait(max(0.1, 2.0 * TIME_FACTOR - (time.monotonic() - t0)))
    exit_s = time.monotonic() - t0
    assert rc is not None, f"tetherd still running {2.0 * TIME_FACTOR:g} s after SIGTERM"
    assert rc == 0, f"exit code {rc}"
    assert health in (NOT_SERVING, None), f"health {health} after SIGTERM"
    assert any("shutting down" in line for line in tetherd.stdout_lines)

    for s in streams:
        assert isinstance(s.error, Unavailable), f"stream ended with {s.error!r}, want UNAVAILABLE"
        assert "shutting down" in s.error.message
    assert ended_s < 1.5 * TIME_FACTOR, f"streams took {ended_s:.2f} s to end"
    assert exit_s < 2.0 * TIME_FACTOR

    # The health watcher saw the change (or the server went away first).
    assert watch.ended.wait(2)
    statuses = [m.status for m in watch.messages()]
    assert statuses[0] == SERVING and statuses[-1] == NOT_SERVING, f"health watch saw {statuses}"
    # The stalled stream ended with UNAVAILABLE too (grpc's "Cancelling all
    # calls" at the end of the server's 1 s shutdown grace period).
    with pytest.raises(grpc.RpcError) as e:
        for _ in stalled:
            pass
    assert e.value.code() == grpc.StatusCode.UNAVAILABLE, e.value


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
NO_CPU_LATENCY_LIMIT = 2000000000  # the kernel's value when nobody holds a request


def _cpu_latency_limit_us():
    with open(CPU_LATENCY_DEVICE, "rb") as f:
        return int.from_bytes(f.read(4), "little", signed=True)


def test_cpu_wakeup_latency_is_held_while_serving_and_dropped_at_exit(start_tetherd):
    """service.cpu_wakeup_latency_us: the kernel's limit is at most the
    request while tetherd runs, and the request goes with the process."""
    if not os.access(CPU_LATENCY_DEVICE, os.R_OK | os.W_OK):
        pytest.skip(f"{CPU_LATENCY_DEVICE} is not readable and writable here (root only by default)")
    before = _cpu_latency_limit_us()
    server = start_tetherd(config="service:\n  cpu_wakeup_latency_us: 7\n")
    assert _cpu_latency_limit_us() <= 7
    assert "service.cpu_wakeup_latency_us: CPUs wake within 7 us" in server.logs(), server.logs()
    server.stop()
    if before == NO_CPU_LATENCY_LIMIT:  # nobody else held one; otherwise theirs stays
        deadline = time.monotonic() + 5
        while _cpu_latency_limit_us() != NO_CPU_LATENCY_LIMIT and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _cpu_latency_limit_us() == NO_CPU_LATENCY_LIMIT
