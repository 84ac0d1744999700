"""source: serial with a recorded RGB-D sequence as the camera.

The sequence is built in a temporary folder from a real photo (two people)
with a synthetic depth image: everything at 2.0 m. tetherd plays it as if
live through perception; the people must come out as tracks about 2 m ahead."""

import os
import struct
import time
import zlib

import pytest

from tether_client import tracker_pb2 as pb

PHOTO = "facerec_two_people.jpg"  # 1126 x 661
WIDTH, HEIGHT = 1126, 661
DEPTH_MM = 2000


def POSE_MODEL():
    # The OpenPose-style network finds these upper bodies; HOG needs whole ones.
    return os.path.join(assets_dir(), "models",
                        "tfpose_mobilenet_v2_small_432x368_opencv46-patched.pb")


def assets_dir():
    return os.environ.get("TETHER_ASSETS_DIR") or os.environ.get("TETHER_DEFAULT_ASSETS_DIR", "")


def write_depth_png(path, width, height, value_mm):
    """A 16-bit greyscale PNG, every pixel `value_mm`."""
    row = b"\x00" + struct.pack(">H", value_mm) * width
    raw = row * height

    def chunk(kind, data):
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    png = (b"\x89PNG\r\n\x1a\n"
           + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0))
           + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))
    with open(path, "wb") as f:
        f.write(png)


def write_photo_sequence(root, frames, depth_mm, times=None):
    """An RGB-D sequence folder at `root`: `frames` frames of the test photo
    (links to the asset itself, not copies) over one flat depth image of
    `depth_mm`, and, with `times` (seconds), their capture times. Skips the
    test when the photo or the pose model is absent."""
    photo = os.path.join(assets_dir(), "images", PHOTO)
    for path in (photo, POSE_MODEL()):
        if not os.path.exists(path):
            pytest.skip(f"test asset {path} not found (set TETHER_ASSETS_DIR)")
    (root / "colour").mkdir(parents=True)
    (root / "depth").mkdir()
    write_depth_png(root / "depth.png", WIDTH, HEIGHT, depth_mm)
    for i in range(frames):
        os.symlink(photo, root / "colour" / f"{i:06d}.jpg")
        os.symlink(root / "depth.png", root / "depth" / f"{i:06d}.png")
    if times is not None:
        (root / "times.txt").write_text("".join(f"{t:.3f}\n" for t in times))
    (root / "intrinsics.yaml").write_text(
        f"width: {WIDTH}\nheight: {HEIGHT}\nfx: 600\nfy: 600\ncx: {WIDTH / 2}\ncy: {HEIGHT / 2}\n"
        "depth_scale: 1000\n")
    return root


@pytest.fixture
def sequence(tmp_path):
    return write_photo_sequence(tmp_path / "seq", 4, DEPTH_MM)


def camera_status(client):
    return next(s for s in client.system_status().sensors if s.id == "camera")


def test_recorded_sequence_feeds_perception_and_tracking(start_tetherd, sequence):
    server = start_tetherd(config=f"""
source: serial
serial:
  device: ""
camera_input:
  kind: sequence
  sequence:
    dir: {sequence}
    frame_rate_hz: 5
    loop: true
perception:
  pose:
    kind: openpose
    path: {POSE_MODEL()}
""")
    client = server.client()
    deadline = time.monotonic() + 60  # perception is slow on a loaded 2-core machine
    tracks = []
    while time.monotonic() < deadline:
        tracks = [t for t in client.list_tracks().tracks
                  if t.status == pb.Track.STATUS_CONFIRMED]
        if len(tracks) >= 2:
            break
        time.sleep(0.2)
    status = camera_status(client)
    # Streaming, or degraded between two slow frames; never disconnected.
    assert status.state in (pb.SensorStatus.STATE_STREAMING, pb.SensorStatus.STATE_DEGRADED), status
    assert status.measurements > 0, status
    assert "rgbd-sequence" in status.detail, status.detail
    assert len(tracks) >= 2, (client.list_tracks(), status)
    for t in tracks:
        # Everyone stands 2.0 m from the camera (its depth axis is the robot's x).
        assert 1.6 < t.position_m.x < 2.4, t
        assert abs(t.position_m.y) < 1.5, t
        cov = t.position_covariance_m2
        assert cov.xx > 0 and cov.yy > 0 and cov.xx * cov.yy > cov.xy ** 2, t
    # The two people are side by side, not one track twice.
    ys = sorted(t.position_m.y for t in tracks[:2])
    assert ys[1] - ys[0] > 0.3, tracks


def test_camera_input_errors_name_the_field(start_tetherd, tmp_path):
    server = start_tetherd(config=f"""
source: serial
serial:
  device: ""
camera_input:
  kind: sequence
  sequence:
    dir: {tmp_path}/missing
""", wait=False)
    assert server.wait(20) not in (None, 0)
    logs = server.logs()
    assert "camera_input: " in logs and "missing" in logs, logs
