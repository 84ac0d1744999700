"""StreamTargetPose against the built-in simulator: rate, content, rate
limiting, cancellation and slow subscribers."""

import statistics
import time

from helpers import (STATE, TRACKING_STATES, Collector, assert_covariance_pd, max_gap,
                     open_stalled_pose_stream, ts_seconds, window)
from tether_client import tracker_pb2

SIM_OPERATOR = "operators/sim-operator"
UWB_RATE_HZ = 50.0  # the simulator's default UWB rate: one pose per UWB update
SENSOR = tracker_pb2.SourceEstimate.Sensor
# The largest sequence step a client that reads continuously may see (10 updates
# = 200 ms: scheduling hiccups on a loaded 2-core machine, not a stall).
READING_CLIENT_MAX_GAP = 10


def collect(stream, seconds, settle_s=0.5):
    """Reads `stream` for settle_s + seconds; returns (messages in the measured
    window, all messages, collector)."""
    c = Collector(stream)
    t0 = time.monotonic()
    time.sleep(settle_s + seconds)
    c.stop()
    assert c.error is None, f"stream ended with {c.error}"
    return window(c.items, t0 + settle_s, t0 + settle_s + seconds), c.messages(), c


def test_poses_arrive_at_uwb_rate_and_are_well_formed(client):
    measured, poses, _ = collect(client.stream_target_pose(), 3.0)
    rate = len(measured) / 3.0
    assert abs(rate - UWB_RATE_HZ) <= 0.1 * UWB_RATE_HZ, \
        f"{rate:.1f} Hz, want {UWB_RATE_HZ} +/- 10 %"

    seqs = [p.sequence for p in poses]
    assert all(b > a for a, b in zip(seqs, seqs[1:])), f"sequence not strictly increasing: {seqs}"
    # A client that keeps up sees (nearly) every update; a loaded machine may
    # delay a read by a few updates, which the server conflates.
    assert len(seqs) >= 0.9 * (seqs[-1] - seqs[0] + 1), "a reading client missed > 10 % of updates"
    assert max_gap(seqs) <= READING_CLIENT_MAX_GAP, f"a reading client saw a gap of {max_gap(seqs)}"

    now = time.time()
    states = set()
    last_measurement = 0.0
    for p in poses:
        what = f"pose {p.sequence}"
        assert p.frame == "robot", what
        assert p.operator == SIM_OPERATOR, what
        assert_covariance_pd(p.position_covariance_m2, what)
        if p.has_velocity:
            v = p.velocity_covariance_m2ps2
            assert v.xx >= 0 and v.yy >= 0 and v.xx * v.yy - v.xy ** 2 >= -1e-12, what
        measured_at, published_at = ts_seconds(p.measurement_time), ts_seconds(p.publish_time)
        assert measured_at > 0, f"{what}: no measurement_time"
        latency = published_at - measured_at
        assert latency >= 0, f"{what}: measured {measured_at} after published {published_at}"
        assert latency < 0.5, f"{what}: {latency:.3f} s latency"
        assert abs(published_at - now) < 10, f"{what}: publish_time far from the wall clock"
        assert measured_at >= last_measurement, f"{what}: measurement_time went backwards"
        last_measurement = measured_at
        assert 0 <= p.identity_confidence <= 1, what
        assert len(p.sources) == 0, f"{what}: sources without include_sources"
        states.add(p.state)
    assert states <= TRACKING_STATES, f"unexpected states {states}"
    assert STATE.Value("TARGET_STATE_TRACKING") in states, f"never TRACKING: {states}"


def test_include_sources_gives_valid_per_sensor_estimates(client):
    _, poses, _ = collect(client.stream_target_pose(include_sources=True), 2.0)
    assert len(poses) > 50
    tracking = 0
    for p in poses:
        what = f"pose {p.sequence} ({STATE.Name(p.state)})"
        by_sensor = {s.sensor: s for s in p.sources}
        assert len(by_sensor) == len(p.sources), f"{what}: a sensor appears twice"
        assert SENSOR.Value("SENSOR_UWB") in by_sensor, f"{what}: no UWB estimate"
        for s in p.sources:
            assert s.sensor in (SENSOR.Value("SENSOR_UWB"), SENSOR.Value("SENSOR_CAMERA")), what
            assert_covariance_pd(s.position_covariance_m2, f"{what} {SENSOR.Name(s.sensor)}")
            assert ts_seconds(s.measurement_time) <= ts_seconds(p.measurement_time) + 1e-9, what
            assert s.mahalanobis_squared >= 0, what
        if p.state == STATE.Value("TARGET_STATE_TRACKING"):
            tracking += 1
            camera = by_sensor.get(SENSOR.Value("SENSOR_CAMERA"))
            assert camera is not None, f"{what}: TRACKING without a camera estimate"
            assert camera.used and by_sensor[SENSOR.Value("SENSOR_UWB")].used, \
                f"{what}: TRACKING but a source was not fused"
    assert tracking > 0, "never TRACKING in 2 s"


def test_max_rate_hz_limits_the_rate_with_sequence_gaps(client):
    measured, poses, _ = collect(client.stream_target_pose(max_rate_hz=5), 3.0)
    rate = len(measured) / 3.0
    assert 4.0 <= rate <= 5.5, f"{rate:.2f} Hz with max_rate_hz=5"
    gaps = [b - a for a, b in zip([p.sequence for p in poses], [p.sequence for p in poses][1:])]
    assert min(gaps) >= 5, f"poses closer than the rate limit allows: gaps {gaps}"
    mean_gap = statistics.mean(gaps)
    assert 8 <= mean_gap <= 12.5, f"mean sequence gap {mean_gap}, want ~10"


def test_cancel_then_reconnect(tetherd, client):
    first = Collector(client.stream_target_pose())
    assert first.wait_for(5, 3), "no poses on the first stream"
    last_seq = first.stop()[-1].sequence
    assert first.error is None, f"cancel() surfaced as {first.error}"

    second = Collector(client.stream_target_pose())
    assert second.wait_for(5, 3), "no poses after reconnecting"
    assert second.messages()[0].sequence > last_seq

    # A client that vanishes (channel closed, no cancel) frees its slot too.
    other = tetherd.client()
    gone = Collector(other.stream_target_pose())
    assert gone.wait_for(2, 3)
    assert client.system_status().subscribers == 2
    other.close()
    deadline = time.monotonic() + 3
    while client.system_status().subscribers != 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert client.system_status().subscribers == 1, "the closed client's stream was not released"
    second.stop()


def test_stalled_subscribers_do_not_slow_a_fast_one(tetherd, client):
    stalled = [open_stalled_pose_stream(tetherd) for _ in range(2)]  # not read until the end
    time.sleep(1.0)  # let their windows fill
    assert client.system_status().subscribers == 2

    measured, poses, _ = collect(client.stream_target_pose(include_sources=True), 3.0)
    rate = len(measured) / 3.0
    assert rate >= 0.9 * UWB_RATE_HZ, f"fast subscriber got {rate:.1f} Hz next to stalled ones"
    seqs = [p.sequence for p in poses]
    assert len(seqs) >= 0.9 * (seqs[-1] - seqs[0] + 1), "the fast one missed > 10 % of updates"
    assert max_gap(seqs) <= READING_CLIENT_MAX_GAP, f"fast subscriber saw a gap of {max_gap(seqs)}"

    # The stalled streams were really stalled and conflated: reading one now
    # gives the few poses buffered before it stalled, then a jump to the newest.
    reader = Collector(stalled[0])
    assert reader.wait_for(30, 5), "the stalled stream does not resume"
    late = reader.stop()
    jump = max_gap([p.sequence for p in late])
    assert jump >= 100, f"largest gap {jump}: the stream was not stalled (or was queued)"
    for call in stalled:
        call.cancel()


def test_a_reader_that_pauses_briefly_gets_every_pose_in_order(tetherd):
    # A small window (1 KB, about three lean poses), so a pause of 10 poses
    # leaves the rest waiting in the server, within the 16 a stream may fall
    # behind: the server writes that backlog out, in order, when the reader
    # resumes, and loses none.
    stream = open_stalled_pose_stream(tetherd, include_sources=False)
    poses = [next(stream) for _ in range(10)]
    time.sleep(10 / UWB_RATE_HZ)
    resumed = time.monotonic()
    received = []
    for _ in range(30):
        poses.append(next(stream))
        received.append(time.monotonic())
    stream.cancel()
    seqs = [p.sequence for p in poses]
    assert all(b == a + 1 for a, b in zip(seqs, seqs[1:])), f"gaps or reorders: {seqs}"
    # The backlog came at once: at this rate 8 poses would take 140 ms.
    burst = sum(1 for t in received if t - resumed < 0.05)
    assert burst >= 8, f"only {burst} poses within 50 ms of resuming: no backlog was written out"
