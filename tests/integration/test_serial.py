"""source: serial — tetherd on a scripted UWB board behind a pseudo-terminal.

The board is a pty master; tetherd opens a symlink to its slave side, so
"unplug" closes the master and "replug" points the link at a fresh pty (as a
USB board that re-enumerates)."""

import math
import os
import threading
import time

import pytest

from helpers import Collector
from tether_client import tracker_pb2 as pb

# The default anchors: generic at y = -0.3 m (d1), master at y = +0.3 m (d2).
ANCHORS = ((0.0, -0.3), (0.0, 0.3))


def ranges(x, y):
    return tuple(math.hypot(x - ax, y - ay) for ax, ay in ANCHORS)


class Board:
    """A CSV-protocol board streaming a tag at (x, y) at `rate_hz`."""

    def __init__(self, link, x=2.0, y=0.5, rate_hz=50.0):
        self.link, self.x, self.y, self.period = link, x, y, 1.0 / rate_hz
        self.master = None
        self.sequence = 0
        self.extra = []  # raw lines to inject
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.plug()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def plug(self):
        master, slave = os.openpty()
        name = os.ttyname(slave)
        os.close(slave)
        if os.path.lexists(self.link):
            os.remove(self.link)
        os.symlink(name, self.link)
        with self._lock:
            self.master = master

    def unplug(self):
        with self._lock:
            if self.master is not None:
                os.write(self.master, b"99999,2.0")  # cut off mid-line
                os.close(self.master)
                self.master = None
        os.remove(self.link)

    def inject(self, raw):
        with self._lock:
            self.extra.append(raw)

    def _run(self):
        while not self._stop.is_set():
            d1, d2 = ranges(self.x, self.y)
            with self._lock:
                if self.master is not None:
                    self.sequence += 1
                    out = b"".join(self.extra) + f"{self.sequence},{d1:.4f},{d2:.4f}\n".encode()
                    self.extra.clear()
                    try:
                        os.write(self.master, out)
                    except OSError:
                        pass
            time.sleep(self.period)

    def close(self):
        self._stop.set()
        self._thread.join(2)
        if self.master is not None:
            os.close(self.master)


@pytest.fixture
def board(tmp_path):
    b = Board(str(tmp_path / "ttyUWB"))
    yield b
    b.close()


def serial_config(link):
    return f"""
source: serial
serial:
  device: {link}
  protocol: csv
  latency_ms: 5
  stall_timeout_ms: 300
"""


def uwb_status(client):
    return next(s for s in client.system_status().sensors if s.id == "uwb")


def wait_until(predicate, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    return predicate()


def test_serial_board_streams_poses_and_survives_unplug(start_tetherd, board):
    server = start_tetherd(config=serial_config(board.link))
    client = server.client()
    assert client.system_status().source == "serial"
    assert wait_until(lambda: uwb_status(client).state == pb.SensorStatus.STATE_STREAMING), \
        uwb_status(client)
    status = uwb_status(client)
    assert 35 <= status.rate_hz <= 65, status

    client.create_operator("tagged", "Tag Wearer")
    client.set_target("tagged")
    poses = Collector(client.stream_target_pose(include_sources=True))
    assert poses.wait_for(20, 5), "no poses from the serial source"
    p = poses.messages()[-1]
    # The tag at (2.0, 0.5): UWB alone (no camera here).
    assert p.state == pb.TARGET_STATE_UWB_ONLY, p
    assert abs(p.position_m.x - 2.0) < 0.3 and abs(p.position_m.y - 0.5) < 0.5, p.position_m
    assert p.position_covariance_m2.xx > 0 and p.position_covariance_m2.yy > 0

    # Garbage on the line is counted, not fatal.
    before = uwb_status(client).errors
    board.inject(b"garbage\x00\xff\n1,nan,2\n" + b"9" * 5000 + b"\n")
    assert wait_until(lambda: uwb_status(client).errors >= before + 3), uwb_status(client)

    board.unplug()
    gone = wait_until(lambda: (s := uwb_status(client)).state == pb.SensorStatus.STATE_DISCONNECTED
                      and s)
    assert gone, uwb_status(client)
    assert "connected 1 times" in gone.detail, gone.detail
    # Without UWB (and no camera) the target coasts, then is lost.
    assert wait_until(lambda: client.get_target().state in
                      (pb.TARGET_STATE_COASTING, pb.TARGET_STATE_LOST)), client.get_target()

    board.plug()
    back = wait_until(lambda: (s := uwb_status(client)).state == pb.SensorStatus.STATE_STREAMING
                      and s)
    assert back, uwb_status(client)
    assert "connected 2 times" in back.detail, back.detail
    n = len(poses.messages())
    assert poses.wait_for(n + 20, 5), "poses did not resume after the replug"
    assert poses.messages()[-1].state == pb.TARGET_STATE_UWB_ONLY
    poses.stop()


def test_serial_config_errors_name_the_field(start_tetherd, tmp_path):
    server = start_tetherd(config="source: serial\nserial:\n  baud: 12345\n  protocol: ascii\n",
                           wait=False)
    assert server.wait(10) not in (None, 0)
    logs = server.logs()
    assert "serial.baud: must be a standard rate" in logs, logs
    assert "serial.protocol" in logs, logs
