"""Shared helpers for the tether_client tests (fixtures: conftest.py).

Environment (set by clients/python/CMakeLists.txt; set it yourself to run
pytest directly):
  PYTHONPATH                 <build>/python:<src>/clients/python
  TETHERD                    the tetherd binary (tests that need it skip without it)
  TETHER_SOURCE_DIR          tetherd's working directory (default: the source tree)
  TETHER_ASSETS_DIR / TETHER_DEFAULT_ASSETS_DIR   the shared photos
"""

import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
CLIENT_DIR = os.path.dirname(HERE)                       # clients/python
SOURCE_DIR = os.path.normpath(os.path.join(CLIENT_DIR, "..", ".."))
if CLIENT_DIR not in sys.path:
    sys.path.insert(0, CLIENT_DIR)

try:
    import tether_client  # noqa: F401
    STUBS_ERROR = None
except ImportError as e:  # the generated stubs are missing
    STUBS_ERROR = str(e)

TETHERD = os.environ.get("TETHERD", "")
START_TIMEOUT_S = 20.0
ASSETS = (os.environ.get("TETHER_ASSETS_DIR") or os.environ.get("TETHER_DEFAULT_ASSETS_DIR")
          or os.path.join(SOURCE_DIR, "..", "shared", "assets"))
IMAGES = os.path.join(ASSETS, "images")
CASES = os.path.join(SOURCE_DIR, "clients", "conformance", "cases.json")


def require_stubs():
    """Skips the calling test module when tether_client cannot be imported
    (the generated stubs are not built or not on PYTHONPATH)."""
    if STUBS_ERROR:
        pytest.skip(f"tether_client cannot be imported ({STUBS_ERROR}): build the python_stubs "
                    "target and put <build>/python on PYTHONPATH", allow_module_level=True)


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def photo_path(name):
    path = os.path.join(IMAGES, name)
    if not os.path.isfile(path):
        pytest.skip(f"test photo {path} is absent (set TETHER_ASSETS_DIR to the shared assets)")
    return path


def require_tetherd():
    if not TETHERD:
        pytest.skip("TETHERD is not set: point it at the tetherd binary to run this test")
    if not os.path.isfile(TETHERD):
        pytest.skip(f"TETHERD={TETHERD} does not exist (build the tetherd target)")
    return TETHERD


class Tetherd:
    """One tetherd on the simulator; start() again restarts it on the same port."""

    def __init__(self, tmp_dir, name, config=None):
        self.binary = require_tetherd()
        self.tmp_dir = tmp_dir
        self.name = name
        self.config_path = None
        if config:
            self.config_path = os.path.join(tmp_dir, f"{name}.yaml")
            with open(self.config_path, "w") as f:
                f.write(config)
        self.port = None
        self.proc = None
        self.lines = []
        self.starts = 0

    @property
    def address(self):
        return f"127.0.0.1:{self.port}"

    def start(self, same_port=False):
        for attempt in range(3):
            if not same_port or self.port is None:
                self.port = free_port()
            if self._spawn():
                return self
            if same_port or "cannot serve" not in self.logs():
                break
        pytest.fail(f"tetherd {self.name} did not start serving on {self.address}:\n"
                    + self.logs())

    def _spawn(self):
        self.starts += 1
        self.lines = []
        serving = threading.Event()
        self._stderr_path = os.path.join(self.tmp_dir, f"{self.name}.{self.starts}.stderr")
        self._stderr = open(self._stderr_path, "wb")
        cmd = [self.binary, "--listen", self.address]
        if self.config_path:
            cmd += ["--config", self.config_path]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=self._stderr,
                                     cwd=os.environ.get("TETHER_SOURCE_DIR") or SOURCE_DIR)
        proc = self.proc

        def read():
            for raw in proc.stdout:
                line = raw.decode(errors="replace").rstrip("\n")
                self.lines.append(line)
                if "serving" in line:
                    serving.set()
        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            if serving.wait(0.05):
                return True
            if proc.poll() is not None:
                self._reader.join(2)
                if serving.is_set():
                    return True
                self._close()
                return False
        self.kill()
        return False

    def logs(self):
        text = "\n".join(self.lines)
        try:
            with open(self._stderr_path, "rb") as f:
                text += "\n--- stderr\n" + f.read().decode(errors="replace")[-8000:]
        except (OSError, AttributeError):
            pass
        return text

    def _close(self):
        self._reader.join(2)
        self.proc.stdout.close()
        self._stderr.close()

    def stop(self, sig=signal.SIGTERM, timeout_s=5.0):
        """Stops the process with `sig` and waits for it (SIGKILL after timeout_s)."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.send_signal(sig)
        try:
            self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._close()

    def kill(self):
        self.stop(signal.SIGKILL)


def cli_env(extra=None):
    env = dict(os.environ)
    paths = [CLIENT_DIR] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    # Where this process found the generated stubs (e.g. via TETHER_PYTHON_STUBS).
    stubs_module = sys.modules.get("tether.v1.tracker_pb2")
    if stubs_module is not None:
        paths.append(os.path.dirname(os.path.dirname(os.path.dirname(stubs_module.__file__))))
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("TETHER_TOKEN", None)
    env.update(extra or {})
    return env


def run_cli(*args, env=None, timeout_s=60.0):
    """Runs python3 -m tether_client ARGS; returns the CompletedProcess (text)."""
    return subprocess.run([sys.executable, "-m", "tether_client", *args], env=cli_env(env),
                          capture_output=True, text=True, timeout=timeout_s)


def popen_cli(*args, env=None):
    return subprocess.Popen([sys.executable, "-m", "tether_client", *args], env=cli_env(env),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
