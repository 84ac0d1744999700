"""Deadlines: the client's default on every unary call, overridable per
call; and stream deadlines. A slow fake server makes them deterministic;
the real tetherd checks the same through the wire."""

import time

import pytest

from client_helpers import require_stubs

require_stubs()

from fake_server import FakeServer, Servicer  # noqa: E402
from tether_client import DeadlineExceeded, TetherClient  # noqa: E402


@pytest.fixture
def slow_server():
    server = FakeServer(Servicer(delay_s=1.0))
    yield server
    server.stop()


def test_default_deadline_applies_to_every_unary_call(slow_server):
    with TetherClient(slow_server.address, timeout_s=0.2) as client:
        for call in (client.system_status, client.list_operators):
            start = time.monotonic()
            with pytest.raises(DeadlineExceeded) as e:
                call()
            assert time.monotonic() - start < 0.9
            assert e.value.code.name == "DEADLINE_EXCEEDED"
            assert e.value.method in ("GetSystemStatus", "ListOperators")


def test_per_call_deadline_overrides_the_default(slow_server):
    with TetherClient(slow_server.address, timeout_s=0.2) as client:
        assert client.system_status(timeout_s=5).version == "fake"
    with TetherClient(slow_server.address, timeout_s=30) as client:
        with pytest.raises(DeadlineExceeded):
            client.system_status(timeout_s=0.2)


def test_deadline_on_a_server_stream(slow_server):
    with TetherClient(slow_server.address) as client:
        start = time.monotonic()
        with pytest.raises(DeadlineExceeded):
            for _ in client.stream_target_pose(timeout_s=0.3):
                pass
        assert 0.25 < time.monotonic() - start < 3


def test_timeout_must_be_positive():
    with pytest.raises(ValueError):
        TetherClient("127.0.0.1:1", timeout_s=0)


def test_real_tetherd_deadlines(client):
    # A client-streaming call whose client is slower than the deadline.
    def slow_samples():
        time.sleep(2.0)
        yield from ()
    start = time.monotonic()
    with pytest.raises(DeadlineExceeded):
        client.publish_odometry(slow_samples(), timeout_s=0.3)
    assert time.monotonic() - start < 1.8
    # The same client, with its default, is fine.
    assert client.list_tracks().tracks is not None
    poses = 0
    with pytest.raises(DeadlineExceeded):
        for _ in client.stream_target_pose(timeout_s=0.3):
            poses += 1
    assert poses > 0
    # The live enrollment stream takes a client deadline of its own
    # (timeout_s there is the server's enrollment timeout).
    client.create_operator("deadline-probe", "Deadline probe")
    try:
        with pytest.raises(DeadlineExceeded) as e:
            for _ in client.enroll_operator("deadline-probe", timeout_s=60, deadline_s=0.3):
                pass
        # The client's deadline ended it, not the server's enrollment timeout.
        assert "views not yet seen" not in e.value.message
    finally:
        client.delete_operator("deadline-probe")
