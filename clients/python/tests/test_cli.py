"""python3 -m tether_client against a real tetherd: subprocesses for every
subcommand, in-process main() for the many small error cases (each process
start costs about 0.4 s on 2 cores)."""

import json
import secrets
from types import SimpleNamespace

import pytest

from client_helpers import free_port, photo_path, require_stubs, run_cli

require_stubs()

from tether_client import cli  # noqa: E402


def run_main(capsys, *args):
    """cli.main(args) in this process, as a CompletedProcess-like object."""
    status = cli.main(list(args))
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=status, stdout=out, stderr=err)


def ok(result):
    assert result.returncode == 0, f"exit {result.returncode}: {result.stderr}"
    return [json.loads(line) for line in result.stdout.splitlines()]


def failed(result, status, code, message_part=""):
    assert result.returncode == status, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, f"want one error line, got: {result.stderr!r}"
    assert lines[0].startswith(f"error: {code}: "), lines[0]
    assert message_part in lines[0], lines[0]
    return lines[0]


def unique(prefix):
    return f"{prefix}-{secrets.token_hex(3)}"


def test_watch_prints_count_poses_as_json_lines(tetherd):
    poses = ok(run_cli("watch", "--target", tetherd.address, "--count", "5"))
    assert len(poses) == 5
    seqs = [int(p["sequence"]) for p in poses]
    assert seqs == sorted(seqs) and len(set(seqs)) == 5
    for p in poses:
        assert p["frame"] == "robot"
        assert p["operator"] == "operators/sim-operator"
        assert p["state"].startswith("TARGET_STATE_")
        assert p["sources"] == []


def test_watch_rate_limit_and_sources(tetherd):
    poses = ok(run_cli("watch", "--target", tetherd.address, "--count", "3",
                       "--max-rate-hz", "5", "--sources"))
    assert len(poses) == 3
    seqs = [int(p["sequence"]) for p in poses]
    assert max(b - a for a, b in zip(seqs, seqs[1:])) >= 2
    assert any(s["sensor"] == "SENSOR_UWB" for p in poses for s in p["sources"])


def test_watch_bad_rate_is_an_rpc_error(tetherd):
    failed(run_cli("watch", "--target", tetherd.address, "--count", "1", "--max-rate-hz", "-1"),
           1, "INVALID_ARGUMENT", "max_rate_hz: ")


def test_tracks_list_and_watch(tetherd):
    tracks = ok(run_cli("tracks", "--target", tetherd.address))
    assert tracks and all(t["id"].startswith("tracks/") for t in tracks)
    events = ok(run_cli("tracks", "--watch", "--count", "2", "--target", tetherd.address))
    assert len(events) == 2
    assert "snapshot" in events[0]
    assert [int(e["sequence"]) for e in events] == [1, 2]


def test_operators_create_get_list_delete(tetherd, capsys):
    a = tetherd.address
    op_id = unique("cli")
    created = ok(run_cli("operators", "create", op_id, "CLI Person", "--target", a))
    assert created == [{**created[0], "name": f"operators/{op_id}", "display_name": "CLI Person",
                        "face_templates": 0, "body_templates": 0}]
    # A name works as well as an id.
    got = ok(run_cli("operators", "get", f"operators/{op_id}", "--target", a))
    assert got[0]["name"] == f"operators/{op_id}"
    names = [o["name"] for o in ok(run_cli("operators", "list", "--page-size", "1",
                                           "--target", a))]
    assert f"operators/{op_id}" in names and "operators/sim-operator" in names
    failed(run_main(capsys, "operators", "create", op_id, "--target", a), 1, "ALREADY_EXISTS")
    assert ok(run_cli("operators", "delete", op_id, "--target", a)) == []
    failed(run_cli("operators", "get", op_id, "--target", a), 1, "NOT_FOUND", op_id)
    failed(run_main(capsys, "operators", "delete", op_id, "--target", a), 1, "NOT_FOUND")


def test_operators_create_default_display_name_and_bad_id(tetherd, client, capsys):
    a = tetherd.address
    op_id = unique("plain")
    assert ok(run_main(capsys, "operators", "create", op_id, "--target", a))[0][
        "display_name"] == op_id
    client.delete_operator(op_id)
    failed(run_main(capsys, "operators", "create", "1bad", "--target", a), 1,
           "INVALID_ARGUMENT", "operator_id: ")


def test_status(tetherd):
    status = ok(run_cli("status", "--target", tetherd.address))
    assert len(status) == 1
    assert status[0]["source"] == "simulator"
    assert {s["id"] for s in status[0]["sensors"]} >= {"uwb", "camera"}


def test_enroll_from_photos_creates_then_adds_and_identify_finds_them(tetherd, client):
    a = tetherd.address
    op_id = unique("obama")
    first = ok(run_cli("enroll", op_id, "--display-name", "Barack Obama",
                       photo_path("facerec_obama.jpg"), "--target", a))
    assert first[0]["name"] == f"operators/{op_id}"
    assert first[0]["display_name"] == "Barack Obama"
    assert first[0]["face_templates"] == 1
    # The operator exists now: a second enroll adds to the templates.
    second = ok(run_cli("enroll", op_id, photo_path("facerec_obama3.jpg"), "--target", a))
    assert second[0]["face_templates"] == 2
    people = ok(run_cli("identify", photo_path("facerec_obama3.jpg"), "--target", a))[0]["people"]
    faces = [p for p in people if p["is_face"]]
    assert len(faces) == 1 and faces[0]["operator"] == f"operators/{op_id}", people
    client.delete_operator(op_id)


def test_enroll_rejects_a_photo_with_two_faces(tetherd, client, capsys):
    op_id = unique("two")
    failed(run_main(capsys, "enroll", op_id, photo_path("facerec_two_people.jpg"), "--target",
                    tetherd.address), 1, "INVALID_ARGUMENT", "message 1: image: 2 faces found")
    # Created before the upload failed; nothing was stored.
    assert client.get_operator(op_id).face_templates == 0
    client.delete_operator(op_id)


def test_identify_garbage_is_invalid_argument(tetherd, tmp_path, capsys):
    garbage = tmp_path / "garbage.jpg"
    garbage.write_bytes(b"not an image")
    failed(run_main(capsys, "identify", str(garbage), "--target", tetherd.address), 1,
           "INVALID_ARGUMENT", "image: ")


def test_enroll_live_streams_progress_until_the_server_times_out(tetherd, client):
    a = tetherd.address
    op_id = unique("live")
    result = run_cli("enroll", op_id, "--live", "--enroll-timeout-s", "0.5", "--target", a)
    failed(result, 1, "DEADLINE_EXCEEDED", "views not yet seen")
    progress = [json.loads(line) for line in result.stdout.splitlines()]
    assert progress and progress[0]["stage"] == "STAGE_LOOKING_FOR_FACE"
    assert all(p["message"] for p in progress)
    assert client.get_operator(op_id).face_templates == 0
    client.delete_operator(op_id)


def test_usage_errors_exit_2_with_one_line(capsys):
    failed(run_cli("bogus"), 2, "USAGE", "invalid choice")
    failed(run_cli("enroll", "alice", "/nonexistent.jpg"), 2, "USAGE", "/nonexistent.jpg")
    m = lambda *args: run_main(capsys, *args)  # noqa: E731
    failed(m(), 2, "USAGE")
    failed(m("operators"), 2, "USAGE")
    failed(m("operators", "get"), 2, "USAGE", "id")
    failed(m("status", "extra"), 2, "USAGE", "unrecognized arguments: extra")
    failed(m("watch", "--count", "x"), 2, "USAGE", "--count")
    failed(m("watch", "--count", "-1"), 2, "USAGE", "--count")
    failed(m("watch", "--timeout-s", "0"), 2, "USAGE", "--timeout-s")
    failed(m("enroll", "alice"), 2, "USAGE", "PHOTO files or --live")
    failed(m("enroll", "alice", "--live", "/tmp/x.jpg"), 2, "USAGE", "PHOTO files or --live")
    failed(m("identify", "/nonexistent.jpg"), 2, "USAGE", "cannot read the photo")
    failed(m("status", "--cert", "/nonexistent.pem"), 2, "USAGE", "both")
    failed(m("status", "--ca", "/nonexistent.pem"), 2, "USAGE", "cannot read the CA")


def test_help_exits_0(capsys):
    result = run_cli("--help")
    assert result.returncode == 0
    for command in ("watch", "tracks", "operators", "enroll", "identify", "status", "--token"):
        assert command in result.stdout
    with pytest.raises(SystemExit) as e:
        cli.main(["watch", "--help"])
    assert e.value.code == 0
    assert "--token" in capsys.readouterr().out


def test_unreachable_server_is_unavailable_exit_1(capsys):
    target = f"127.0.0.1:{free_port()}"
    failed(run_cli("status", "--target", target, "--timeout-s", "2"), 1, "UNAVAILABLE")
    failed(run_main(capsys, "watch", "--target", target, "--no-reconnect", "--count", "1"), 1,
           "UNAVAILABLE")
    # Reconnecting, but only twice: then the error.
    result = run_main(capsys, "watch", "--target", target, "--retries", "2", "--count", "1")
    assert result.stderr.count("resubscribing in") == 2, result.stderr
    assert result.stderr.splitlines()[-1].startswith("error: UNAVAILABLE: ")
    assert result.returncode == 1
