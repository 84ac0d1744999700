"""The conformance runner (python3 -m tether_client.conformance) and the
driver (clients/conformance/run_conformance.py) against a real tetherd."""

import json
import os
import subprocess
import sys

import pytest

from client_helpers import CASES, SOURCE_DIR, cli_env, require_stubs, require_tetherd

require_stubs()

DRIVER = os.path.join(SOURCE_DIR, "clients", "conformance", "run_conformance.py")
RUNNER = f"{sys.executable} -m tether_client.conformance"


def run_runner(target, cases, *extra):
    return subprocess.run([sys.executable, "-m", "tether_client.conformance", "--target", target,
                           "--cases", cases, *extra], env=cli_env(), capture_output=True,
                          text=True, timeout=120)


def verdicts(stdout):
    return {line.split(" ", 1)[1].split(":")[0]: line.split(" ", 1)[0]
            for line in stdout.splitlines()}


def write_cases(tmp_path, cases):
    path = tmp_path / "cases.json"
    path.write_text(json.dumps({"format": "test", "cases": cases}))
    return str(path)


def test_every_shared_case_passes_or_skips(tetherd):
    result = run_runner(tetherd.address, CASES)
    with open(CASES) as f:
        names = [c["name"] for c in json.load(f)["cases"]]
    got = verdicts(result.stdout)
    assert result.returncode == 0, result.stdout + result.stderr
    assert set(got) == set(names), result.stdout
    assert all(v in ("PASS", "SKIP") for v in got.values()), result.stdout
    assert list(got) == names  # one line per case, in file order


def test_wrong_expectations_fail_with_a_reason(tetherd, tmp_path):
    """The checks are not vacuous: every kind of wrong expectation FAILs."""
    cases = [
        {"name": "wrong_field", "steps": [
            {"op": "system_status", "expect": {"ok": True, "fields": {"source": "serial"}}}]},
        {"name": "wrong_code", "steps": [
            {"op": "get_operator", "args": {"name": "operators/nobody-${run}"},
             "expect": {"error": "ALREADY_EXISTS"}}]},
        {"name": "wrong_prefix", "steps": [
            {"op": "list_operators", "args": {"page_size": -1},
             "expect": {"error": "INVALID_ARGUMENT", "message_starts_with": "page_token: "}}]},
        {"name": "succeeds_but_error_expected", "steps": [
            {"op": "get_target", "expect": {"error": "NOT_FOUND"}}]},
        {"name": "missing_operator", "steps": [
            {"op": "list_operators", "expect": {"ok": True,
                                                "contains_operator": "operators/nobody-${run}"}}]},
        {"name": "too_many_messages", "steps": [
            {"op": "watch_target_pose", "args": {"count": 2},
             "expect": {"ok": True, "min_messages": 3}}]},
        {"name": "unknown_expectation", "steps": [
            {"op": "system_status", "expect": {"ok": True, "shiny": True}}]},
        {"name": "unknown_op", "steps": [{"op": "fly", "expect": {"ok": True}}]},
        {"name": "missing_asset", "requires_assets": True, "steps": [
            {"op": "identify_image", "args": {"image_asset": "images/no-such-photo.jpg"},
             "expect": {"ok": True}}]},
        {"name": "enum_field", "steps": [
            {"op": "get_target", "expect": {"ok": True, "fields": {
                "state": "TARGET_STATE_UNSPECIFIED"}}}]},
    ]
    result = run_runner(tetherd.address, write_cases(tmp_path, cases), "--assets",
                        str(tmp_path))
    assert result.returncode == 1, result.stdout + result.stderr
    got = verdicts(result.stdout)
    assert got.pop("missing_asset") == "SKIP"
    assert set(got.values()) == {"FAIL"}, result.stdout
    lines = result.stdout.splitlines()
    assert "FAIL wrong_field: step 0 (system_status): source = 'simulator', want 'serial'" in lines
    assert any(line.startswith("FAIL wrong_code: step 0 (get_operator): failed with NOT_FOUND")
               for line in lines), lines
    assert any("unknown expectation 'shiny'" in line for line in lines), lines


def test_driver_runs_every_runner_and_checks_the_lines(tmp_path):
    require_tetherd()
    cases = write_cases(tmp_path, [
        {"name": "status", "steps": [{"op": "system_status", "expect": {"ok": True}}]},
        {"name": "tracks", "steps": [{"op": "list_tracks", "expect": {"ok": True}}]},
    ])
    env = cli_env({"TETHER_SOURCE_DIR": os.environ.get("TETHER_SOURCE_DIR") or SOURCE_DIR})
    run = lambda *runners: subprocess.run(  # noqa: E731
        [sys.executable, DRIVER, "--cases", cases]
        + [a for r in runners for a in ("--runner", r)], env=env, capture_output=True,
        text=True, timeout=120)
    good = run(f"python={RUNNER}", f"again={RUNNER}")
    assert good.returncode == 0, good.stdout + good.stderr
    assert "[python] PASS status" in good.stdout and "[again] PASS tracks" in good.stdout
    assert "python: ok" in good.stdout and "again: ok" in good.stdout
    # A runner that misses a case, or exits non-zero, fails the run.
    bad = run(f"python={RUNNER} --only status", "broken=/bin/false")
    assert bad.returncode == 1, bad.stdout + bad.stderr
    assert "python: FAILED: no PASS/SKIP line for 1 of 2 cases: tracks" in bad.stdout
    assert "broken: FAILED: exited with 1" in bad.stdout


def test_driver_without_tetherd_is_a_usage_error(tmp_path):
    env = cli_env()
    env.pop("TETHERD", None)
    result = subprocess.run([sys.executable, DRIVER, "--runner", f"python={RUNNER}"], env=env,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "tetherd not found" in result.stderr


@pytest.mark.parametrize("spec", ["python", "=cmd", "python="])
def test_driver_rejects_bad_runner_specs(spec):
    result = subprocess.run([sys.executable, DRIVER, "--runner", spec], env=cli_env(),
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert "LANG=COMMAND" in result.stderr
