"""Fixtures for the integration tests: the real tetherd on a free port.

Environment (set by tests/CMakeLists.txt; set it yourself to run pytest
directly):
  TETHERD           path of the tetherd binary
  TETHER_BUILD_DIR  the build directory (stubs in <build>/python)
  TETHER_CLI        path of the `tether` tool (optional)
  PYTHONPATH        <build>/python:<src>/clients/python
  TETHER_SANITIZER  set by the sanitizer presets (asan, tsan): tetherd must
                    then exit 0 after SIGTERM (LeakSanitizer reports at exit)
"""

import os
import re
import signal
import subprocess
import sys
import threading
import time

import grpc
import pytest

BUILD_DIR = os.environ.get("TETHER_BUILD_DIR", "")
if BUILD_DIR:
    _stubs = os.path.join(BUILD_DIR, "python")
    if _stubs not in sys.path:
        sys.path.insert(0, _stubs)

from helpers import free_port  # noqa: E402
from tether_client import TetherClient  # noqa: E402


def _default_binary(name):
    env = {"tetherd": "TETHERD", "tether": "TETHER_CLI"}[name]
    if os.environ.get(env):
        return os.environ[env]
    if BUILD_DIR:
        return os.path.join(BUILD_DIR, "server", "main", name)
    return ""


TETHERD = _default_binary("tetherd")
TETHER_CLI = _default_binary("tether")

# How long tetherd may take to print its "serving" line (a loaded 2-core
# machine running a sanitizer build is slow).
START_TIMEOUT_S = 20.0

# The sanitizer presets (CMakePresets.json, docs/decisions/0009) set this:
# tetherd is built with ASan+UBSan or TSan.
SANITIZER = os.environ.get("TETHER_SANITIZER", "")
# How long tetherd may take to exit after SIGTERM before it is killed (under
# ASan, LeakSanitizer's scan at exit takes a few seconds).
STOP_TIMEOUT_S = 60.0 if SANITIZER else 5.0
# A report by any sanitizer on tetherd's stderr.
SANITIZER_REPORT = re.compile(r"(ERROR|WARNING|SUMMARY): \w*Sanitizer")


class Tetherd:
    """One tetherd process: started by start(), stopped by the fixture."""

    def __init__(self, tmp_dir, name, config=None, args=()):
        self.tmp_dir = tmp_dir
        self.name = name
        self.config_path = None
        if config is not None:
            self.config_path = os.path.join(tmp_dir, f"{name}.yaml")
            with open(self.config_path, "w") as f:
                f.write(config)
        self.args = list(args)
        self.port = None
        self.address = None
        self.proc = None
        self.stdout_lines = []
        self.stderr_path = os.path.join(tmp_dir, f"{name}.stderr")
        self._serving = threading.Event()
        self._clients = []
        # Exit code after stop()'s SIGTERM (None: it had exited by itself).
        self.stop_returncode = None

    def command(self, listen=True):
        cmd = [TETHERD]
        if self.config_path:
            cmd += ["--config", self.config_path]
        if listen:
            cmd += ["--listen", self.address]
        return cmd + self.args

    def start(self, wait=True, attempts=3):
        if not TETHERD or not os.path.exists(TETHERD):
            pytest.fail(f"tetherd not found at {TETHERD!r}: set TETHERD or TETHER_BUILD_DIR")
        for attempt in range(attempts):
            self._spawn()
            if not wait:
                return self
            if self.wait_serving(retry_bind_error=attempt < attempts - 1):
                return self
            # Someone took the free port between our check and tetherd's bind.
            self._close_pipes()
        return self

    def _spawn(self):
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.stdout_lines = []
        self._serving.clear()
        self._stderr = open(self.stderr_path, "wb")
        # In the source tree: the default configuration finds models/ there.
        self.proc = subprocess.Popen(self.command(), stdout=subprocess.PIPE,
                                     stderr=self._stderr, stdin=subprocess.DEVNULL,
                                     cwd=os.environ.get("TETHER_SOURCE_DIR") or None)
        self._reader = threading.Thread(target=self._read_stdout, daemon=True)
        self._reader.start()

    def _read_stdout(self):
        for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            self.stdout_lines.append(line)
            if "serving" in line:
                self._serving.set()

    def wait_serving(self, timeout_s=START_TIMEOUT_S, retry_bind_error=False):
        """True once tetherd printed its "serving" line; otherwise fails the
        test (or returns False for a lost port race when retry_bind_error)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._serving.wait(0.05):
                return True
            if self.proc.poll() is not None:
                self._reader.join(timeout=2)  # it may have printed the line and finished
                if self._serving.is_set():
                    return True
                if retry_bind_error and "cannot serve" in self.logs():
                    return False
                pytest.fail(f"tetherd exited with {self.proc.returncode} before serving:\n"
                            + self.logs())
        pytest.fail(f"tetherd printed no 'serving' line within {timeout_s} s:\n" + self.logs())

    def client(self, **kwargs):
        c = TetherClient(self.address, **kwargs)
        self._clients.append(c)
        return c

    def channel(self, options=()):
        ch = grpc.insecure_channel(self.address, options=list(options))
        self._clients.append(ch)
        return ch

    def signal(self, sig=signal.SIGTERM):
        self.proc.send_signal(sig)

    def wait(self, timeout_s):
        """The exit code, or None if still running after timeout_s."""
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def logs(self):
        text = ""
        if self.stdout_lines:
            text += "--- stdout\n" + "\n".join(self.stdout_lines) + "\n"
        try:
            with open(self.stderr_path, "rb") as f:
                err = f.read().decode(errors="replace")
        except OSError:
            err = ""
        if err:
            # The tail: the interesting part of a long log.
            text += "--- stderr\n" + err[-20000:]
        return text

    def stop(self):
        for c in self._clients:
            try:
                c.close()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            self.stop_returncode = self.wait(STOP_TIMEOUT_S)
            if self.stop_returncode is None:
                self.proc.kill()
                self.proc.wait()
                self.stop_returncode = "killed: still running %g s after SIGTERM" % STOP_TIMEOUT_S
        self._close_pipes()

    def sanitizer_problem(self):
        """Why this (stopped) tetherd fails a sanitizer run, or None: a
        sanitizer report on its stderr (checked in every build), or, in a
        sanitizer build, an exit other than 0 after stop()'s SIGTERM (leaks are
        only reported by a clean exit)."""
        if self.proc is None:
            return None
        try:
            with open(self.stderr_path, "rb") as f:
                err = f.read().decode(errors="replace")
        except OSError:
            err = ""
        if SANITIZER_REPORT.search(err):
            return "a sanitizer report on its stderr"
        if SANITIZER and self.stop_returncode not in (None, 0):
            return f"exit {self.stop_returncode} after SIGTERM (want 0 in a {SANITIZER} build)"
        return None

    def _close_pipes(self):
        self._reader.join(timeout=2)
        self.proc.stdout.close()
        self._stderr.close()


def fail_on_sanitizer_reports(servers):
    """At a fixture's teardown, after every server's stop(): fails the test
    when a tetherd had a sanitizer report (tests/sanitizers/README.md)."""
    problems = [(server, server.sanitizer_problem()) for server in servers]
    problems = [(server, why) for server, why in problems if why]
    if problems:
        pytest.fail("\n".join(f"tetherd {server.name}: {why}\n{server.logs()}"
                              for server, why in problems), pytrace=False)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Attaches every tetherd's output to a failed test's report."""
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        for server in getattr(item, "_tetherd_servers", []):
            report.sections.append((f"tetherd {server.name} ({server.address})", server.logs()))


@pytest.fixture
def start_tetherd(request, tmp_path):
    """start_tetherd(config=None, args=(), wait=True) -> a started Tetherd."""
    servers = []
    request.node._tetherd_servers = servers

    def start(config=None, args=(), wait=True):
        server = Tetherd(str(tmp_path), f"tetherd{len(servers)}", config=config, args=args)
        servers.append(server)
        return server.start(wait=wait)

    yield start
    for server in servers:
        server.stop()
    fail_on_sanitizer_reports(servers)


@pytest.fixture
def tetherd(start_tetherd):
    """A fresh tetherd running the built-in simulator."""
    return start_tetherd()


@pytest.fixture
def tether_cli():
    """Path of the `tether` tool; skips the test when it is not built."""
    if not TETHER_CLI or not os.path.exists(TETHER_CLI):
        pytest.skip(f"the tether tool is not built ({TETHER_CLI!r})")
    return TETHER_CLI


@pytest.fixture
def client(tetherd):
    """A TetherClient connected to the fresh simulator tetherd."""
    c = tetherd.client()
    c.wait_ready()
    return c
