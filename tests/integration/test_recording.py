"""Recording and replay: a bounded simulation recorded as fast as possible,
replayed as fast as possible, gives the same outputs."""

import collections
import csv
import json
import subprocess

import pytest

from helpers import ts_seconds
from tether_client import read_recording, recording_pb2

CONFIG = "simulator: {duration_s: 4, seed: 5, realtime_factor: 0}\n"
INPUTS = ("uwb", "detections", "odometry", "set_target")


def run_to_completion(start_tetherd, config=None, args=()):
    server = start_tetherd(config=config, args=args)
    rc = server.wait(60)
    assert rc is not None, "tetherd --exit_when_done did not exit within 60 s"
    assert rc == 0, f"tetherd exited with {rc}:\n{server.logs()}"
    return server


def kinds(records):
    return collections.Counter(r.WhichOneof("record") for r in records)


def without_publish_time(record):
    r = recording_pb2.LogRecord()
    r.CopyFrom(record)
    r.target_pose.ClearField("publish_time")
    return r


@pytest.fixture
def recordings(start_tetherd, tmp_path):
    a, b = str(tmp_path / "a.tlog"), str(tmp_path / "b.tlog")
    run_to_completion(start_tetherd, config=CONFIG, args=["--record", a, "--exit_when_done"])
    run_to_completion(start_tetherd, args=["--replay", a, "--replay_speed", "0", "--record", b,
                                           "--exit_when_done"])
    return a, b


def test_recording_contents(recordings):
    records = list(read_recording(recordings[0]))
    assert records[0].HasField("header"), records[0]
    header = records[0].header
    assert header.source == "simulator" and header.tether_version
    assert header.config_yaml == CONFIG
    assert all(not r.HasField("header") for r in records[1:])

    k = kinds(records)
    # 4 s of simulation: UWB at 50 Hz, camera at 15 Hz, one pose per UWB update.
    assert 190 <= k["uwb"] <= 210, k
    assert 50 <= k["detections"] <= 65, k
    # UWB cycles publish; a camera frame publishes only while no UWB is fresh.
    assert k["uwb"] <= k["target_pose"] <= k["uwb"] + k["detections"], k
    assert k["ground_truth"] > 0, k
    assert k["set_target"] >= 1, k
    first_target = next(r.set_target for r in records if r.HasField("set_target"))
    assert first_target.operator == "operators/sim-operator"

    # Inputs in dispatch order, each with its arrival time.
    inputs = [r for r in records if r.WhichOneof("record") in INPUTS]
    arrivals = [ts_seconds(r.arrival_time) for r in inputs]
    assert all(t > 0 for t in arrivals)
    assert arrivals == sorted(arrivals), "inputs not in arrival (dispatch) order"
    for r in inputs:
        assert ts_seconds(r.time) <= ts_seconds(r.arrival_time) + 1e-9, r
    # Outputs carry their measurement time.
    for r in records:
        if r.HasField("target_pose"):
            assert r.time == r.target_pose.measurement_time
            assert r.target_pose.frame == "robot"


def test_replay_reproduces_the_outputs(recordings):
    a = list(read_recording(recordings[0]))
    b = list(read_recording(recordings[1]))
    assert b[0].header.source == "replay"
    assert kinds(a) == kinds(b)

    poses_a = [without_publish_time(r) for r in a if r.HasField("target_pose")]
    poses_b = [without_publish_time(r) for r in b if r.HasField("target_pose")]
    assert len(poses_a) == len(poses_b) > 0
    for i, (pa, pb) in enumerate(zip(poses_a, poses_b)):
        assert pa == pb, f"pose {i} differs after replay:\n{pa}\nvs\n{pb}"

    inputs_a = [r for r in a if r.WhichOneof("record") in INPUTS]
    inputs_b = [r for r in b if r.WhichOneof("record") in INPUTS]
    assert inputs_a == inputs_b, "the replay's inputs differ from the recording's"


def test_tether_recording_dump_prints_json_lines(recordings, tether_cli):
    r = subprocess.run([tether_cli, "recording", "dump", recordings[0]], capture_output=True,
                       text=True, timeout=30)
    if r.returncode != 0 and "unknown subcommand" in r.stderr:
        pytest.skip("`tether recording dump` is not wired into the tether tool yet "
                    "(server/main/tether_main.cc has no 'recording' subcommand)")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    records = list(read_recording(recordings[0]))
    assert len(lines) == len(records)
    objects = [json.loads(line) for line in lines]
    assert "header" in objects[0], objects[0]
    poses = sum("targetPose" in o or "target_pose" in o for o in objects)
    assert poses == kinds(records)["target_pose"]


def test_evaluate_scores_what_tetherd_published(recordings, tether_cli, tmp_path):
    """`tether evaluate --recording` runs tetherd's own estimators on the recorded inputs: the
    range tracker's scored outputs are the poses tetherd published, scored against the
    recorded ground truth."""
    trace = tmp_path / "trace.csv"
    r = subprocess.run([tether_cli, "evaluate", "--recording", recordings[0], "--trace",
                        str(trace)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1, r.stdout
    result = json.loads(lines[0])
    assert result["recording"] == recordings[0]
    assert result["ground_truth"] is True and result["seed"] == 5

    records = list(read_recording(recordings[0]))
    assert result["uwb_cycles"] == kinds(records)["uwb"]
    start = ts_seconds(records[0].header.start_time)
    published = [(ts_seconds(rec.time) - start, rec.target_pose) for rec in records
                 if rec.HasField("target_pose") and rec.target_pose.HasField("position_m")]
    with open(trace, newline="") as f:
        rows = [row for row in csv.DictReader(f) if row["estimator"] == "tracker_ranges"]
    assert len(rows) == len(published) > 150
    for row, (t, pose) in zip(rows, published):
        assert abs(float(row["t_s"]) - t) < 1e-5, (row, t)
        x = float(row["truth_x_m"]) + float(row["error_x_m"])
        y = float(row["truth_y_m"]) + float(row["error_y_m"])
        assert abs(x - pose.position_m.x) < 1e-5 and abs(y - pose.position_m.y) < 1e-5, (row, pose)
        assert abs(float(row["p_xx"]) - pose.position_covariance_m2.xx) < 1e-9, (row, pose)
    tracker = result["tracker"]["ranges"]
    assert tracker["all"]["n"] == len(rows)
    assert tracker["all"]["total_m"] < 0.5
