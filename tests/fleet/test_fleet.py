"""Two tetherd processes on one PostgreSQL operator registry: an enrollment
on one robot is identified by the other within a second, a deletion is gone
everywhere, and both survive the database restarting in the middle."""

import os
import time

import pytest

from tether_client import NotFound, Unavailable

ASSETS = os.environ.get("TETHER_ASSETS_DIR") or os.environ.get("TETHER_DEFAULT_ASSETS_DIR", "")
IMAGES = os.path.join(ASSETS, "images")
# Perception for one photo on a loaded 2-core machine.
SLOW = 60.0
# The fleet store's promise: a change is on every robot within this.
PROPAGATION_S = 1.0


def photo(name):
    path = os.path.join(IMAGES, name)
    if not os.path.exists(path):
        pytest.skip(f"test photo {path} is absent (set TETHER_ASSETS_DIR to the shared assets)")
    with open(path, "rb") as f:
        return f.read()


def wait_until(predicate, timeout_s):
    """Seconds until predicate() was true, or None after timeout_s."""
    start = time.monotonic()
    while time.monotonic() - start < timeout_s:
        if predicate():
            return time.monotonic() - start
        time.sleep(0.01)
    return None


def has_operator(client, operator_id):
    try:
        client.get_operator(operator_id)
        return True
    except NotFound:
        return False


def identified(client, image):
    return [p.operator for p in client.identify_image(image).people if p.is_face]


def test_enroll_on_one_identify_on_the_other(start_robot):
    a = start_robot("robot-a").client(timeout_s=SLOW)
    b = start_robot("robot-b").client(timeout_s=SLOW)
    a.create_operator("obama", "Barack Obama")
    op = a.upload_enrollment_images("obama", [photo("facerec_obama.jpg")])
    assert op.face_templates == 1
    latency = wait_until(lambda: has_operator(b, "obama"), 5.0)
    assert latency is not None, "the enrollment never reached robot-b"
    assert latency < PROPAGATION_S, f"robot-b saw the enrollment after {latency:.3f} s"
    # The templates came with it: robot-b identifies the operator in a photo.
    assert b.get_operator("obama").face_templates == 1
    assert identified(b, photo("facerec_obama.jpg")) == ["operators/obama"]


def test_delete_on_one_is_gone_on_the_other(start_robot):
    a = start_robot("robot-a").client(timeout_s=SLOW)
    b = start_robot("robot-b").client(timeout_s=SLOW)
    a.create_operator("obama", "Barack Obama")
    a.upload_enrollment_images("obama", [photo("facerec_obama.jpg")])
    assert wait_until(lambda: has_operator(b, "obama"), 5.0) is not None
    b.delete_operator("obama")
    latency = wait_until(lambda: not has_operator(a, "obama"), 5.0)
    assert latency is not None, "the deletion never reached robot-a"
    assert latency < PROPAGATION_S, f"robot-a saw the deletion after {latency:.3f} s"
    for client in (a, b):
        assert all(o == "" for o in identified(client, photo("facerec_obama.jpg")))


def test_database_restart_in_the_middle(start_robot, postgres):
    a = start_robot("robot-a").client(timeout_s=SLOW)
    b = start_robot("robot-b").client(timeout_s=SLOW)
    a.create_operator("obama", "Barack Obama")
    a.upload_enrollment_images("obama", [photo("facerec_obama.jpg")])
    assert wait_until(lambda: has_operator(b, "obama"), 5.0) is not None

    postgres.stop()
    # The robots keep identifying from their caches; enrollment needs the registry.
    assert identified(b, photo("facerec_obama.jpg")) == ["operators/obama"]
    with pytest.raises(Unavailable, match="unreachable"):
        a.create_operator("biden", "Joe Biden")

    # A deletion made at the registry while the robots were cut off wins.
    postgres.start()
    postgres.psql("DELETE FROM tether.operators WHERE id = 'obama';"
                  " INSERT INTO tether.changes(seq, operator_id, op)"
                  " SELECT coalesce(max(seq), 0) + 1, 'obama', 'delete' FROM tether.changes")
    for client in (a, b):
        assert wait_until(lambda: not has_operator(client, "obama"), 5.0) is not None
    # And writes work again.
    a.create_operator("biden", "Joe Biden")
    assert wait_until(lambda: has_operator(b, "biden"), 5.0) is not None


def test_robot_starts_while_the_database_is_down(start_robot, postgres):
    a = start_robot("robot-a").client(timeout_s=SLOW)
    a.create_operator("obama", "Barack Obama")
    a.upload_enrollment_images("obama", [photo("facerec_obama.jpg")])
    postgres.stop()
    # A second robot that already had the operator cached... here a fresh
    # one: it starts and serves (an empty cache) without the registry.
    b_server = start_robot("robot-b")
    b = b_server.client(timeout_s=SLOW)
    assert not has_operator(b, "obama")
    postgres.start()
    assert wait_until(lambda: has_operator(b, "obama"), 5.0) is not None
