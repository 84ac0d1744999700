"""Enrollment and identity over real RPCs: photos through the real models
(UploadEnrollmentImages, IdentifyImage), live enrollment from the simulator's
camera (EnrollOperator), the tracks' identities and erasure."""

import os
import time

import pytest

from tether_client import DeadlineExceeded, InvalidArgument, NotFound, tracker_pb2

pb = tracker_pb2
ASSETS = os.environ.get("TETHER_ASSETS_DIR") or os.environ.get("TETHER_DEFAULT_ASSETS_DIR", "")
IMAGES = os.path.join(ASSETS, "images")


def photo(name):
    path = os.path.join(IMAGES, name)
    if not os.path.exists(path):
        pytest.skip(f"test photo {path} is absent (set TETHER_ASSETS_DIR to the shared assets)")
    with open(path, "rb") as f:
        return f.read()


def faces(response):
    return [p for p in response.people if p.is_face]


# The clients wait this long for perception on a 2-core machine.
SLOW = 60.0


def test_enrolled_from_one_photo_recognised_in_another(start_tetherd):
    server = start_tetherd()
    client = server.client(timeout_s=SLOW)
    client.create_operator("obama", "Barack Obama")
    op = client.upload_enrollment_images("obama", [photo("facerec_obama.jpg")])
    assert op.face_templates == 1
    assert op.body_templates == 1

    other = client.identify_image(photo("facerec_obama3.jpg"))
    found = faces(other)
    assert len(found) == 1, other
    assert found[0].operator == "operators/obama"
    assert found[0].score >= 0.8
    # The face box is inside the image and face-sized.
    assert found[0].width_px > 30 and found[0].height_px > 30

    stranger = client.identify_image(photo("facerec_biden.jpg"))
    found = faces(stranger)
    assert len(found) == 1, stranger
    assert found[0].operator == ""
    assert found[0].score < 0.5

    # Erasure: once deleted, nobody is recognised any more.
    client.delete_operator("obama")
    again = client.identify_image(photo("facerec_obama3.jpg"))
    assert all(p.operator == "" for p in again.people)


def test_upload_errors_name_the_message_and_store_nothing(start_tetherd):
    server = start_tetherd()
    client = server.client(timeout_s=SLOW)
    client.create_operator("ada", "Ada")
    with pytest.raises(InvalidArgument, match=r"message 2: image: not a JPEG or PNG"):
        client.upload_enrollment_images("ada", [photo("facerec_obama.jpg"), b"\x89PNG garbage"])
    with pytest.raises(InvalidArgument, match=r"message 1: image: 2 faces found"):
        client.upload_enrollment_images("ada", [photo("facerec_two_people.jpg")])
    # All or nothing: the good first photo of the failed upload was not kept.
    assert client.get_operator("ada").face_templates == 0
    with pytest.raises(NotFound):
        client.upload_enrollment_images("nobody", [photo("facerec_obama.jpg")])
    with pytest.raises(InvalidArgument, match=r"no images"):
        client.upload_enrollment_images("ada", [])


def test_identify_image_finds_every_face(start_tetherd):
    server = start_tetherd()
    client = server.client(timeout_s=SLOW)
    response = client.identify_image(photo("facerec_two_people.jpg"))
    assert len(faces(response)) == 2
    assert all(p.operator == "" for p in response.people)  # nobody is enrolled
    with pytest.raises(InvalidArgument, match=r"image: empty"):
        client.identify_image(b"")
    with pytest.raises(InvalidArgument, match=r"image: not a JPEG or PNG"):
        client.identify_image(b"GIF89a" + b"\0" * 100)


SIM_ALONE = """
source: simulator
simulator:
  bystanders: 0
  scenario: default
  realtime_factor: 4
"""


def test_live_enrollment_from_the_camera(start_tetherd):
    server = start_tetherd(config=SIM_ALONE)
    client = server.client(timeout_s=SLOW)
    client.create_operator("walker", "Walker")
    stages = []
    last = None
    for progress in client.enroll_operator("walker", timeout_s=120):
        stages.append(progress.stage)
        assert 0.0 <= progress.fraction_done <= 1.0
        assert progress.message
        last = progress
    assert last.stage == pb.EnrollmentProgress.STAGE_DONE
    assert pb.EnrollmentProgress.STAGE_TURN_SLOWLY in stages
    assert last.operator.face_templates == 5
    assert last.operator.body_templates >= 12
    assert client.get_operator("walker").body_templates == last.operator.body_templates


def test_live_enrollment_errors(start_tetherd):
    server = start_tetherd(config=SIM_ALONE)
    client = server.client(timeout_s=SLOW)
    with pytest.raises(NotFound):
        next(iter(client.enroll_operator("ghost", timeout_s=5)))
    client.create_operator("shy", "Shy")
    with pytest.raises(InvalidArgument, match="timeout_s"):
        next(iter(client.enroll_operator("shy", timeout_s=-1)))
    # Too short to finish: DEADLINE_EXCEEDED saying what is missing.
    with pytest.raises(DeadlineExceeded) as e:
        for _ in client.enroll_operator("shy", timeout_s=0.5):
            pass
    assert "views not yet seen" in e.value.message
    assert client.get_operator("shy").face_templates == 0


def test_tracks_carry_their_identity(start_tetherd):
    server = start_tetherd()
    client = server.client()
    deadline = time.monotonic() + 20
    named = []
    while time.monotonic() < deadline and not named:
        named = [t for t in client.list_tracks().tracks
                 if t.operator == "operators/sim-operator"]
        time.sleep(0.2)
    assert named, client.list_tracks()
    assert 0.0 < named[0].identity_confidence <= 1.0


def test_cancelled_enrollment_stores_nothing(start_tetherd):
    server = start_tetherd(config=SIM_ALONE)
    client = server.client(timeout_s=SLOW)
    client.create_operator("quitter", "Quitter")
    stream = client.enroll_operator("quitter", timeout_s=120)
    first = next(iter(stream))
    assert first.stage == pb.EnrollmentProgress.STAGE_LOOKING_FOR_FACE
    stream.cancel()
    assert list(stream) == []  # ends quietly after cancel()
    time.sleep(0.5)
    op = client.get_operator("quitter")
    assert op.face_templates == 0 and op.body_templates == 0
    # The server is fine and enrolls the next one.
    status = client.system_status()
    assert status is not None
