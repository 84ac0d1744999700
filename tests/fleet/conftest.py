"""Fixtures for the fleet tests: a real PostgreSQL server (Debian's
postgresql, started here on 127.0.0.1 and a free port; as root it runs as
`nobody`, since PostgreSQL refuses root) and tetherd processes that share it
as their operator registry, each with its own local SQLite cache.

Environment: as tests/integration (TETHERD, TETHER_BUILD_DIR, PYTHONPATH,
TETHER_SOURCE_DIR, TETHER_DEFAULT_ASSETS_DIR), plus TETHER_PG_BIN (the
directory with initdb and pg_ctl; default: the newest /usr/lib/postgresql/*/bin).
"""

import glob
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile

import pytest

_HERE = os.path.dirname(os.path.abspath(__file__))
_INTEGRATION = os.path.join(os.path.dirname(_HERE), "integration")
if _INTEGRATION not in sys.path:
    sys.path.insert(0, _INTEGRATION)

# The integration suite's Tetherd class, loaded under its own name so its
# fixtures do not clash with this directory's conftest.
_spec = importlib.util.spec_from_file_location("tether_integration_conftest",
                                               os.path.join(_INTEGRATION, "conftest.py"))
_integration = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_integration)
Tetherd = _integration.Tetherd
pytest_runtest_makereport = _integration.pytest_runtest_makereport
fail_on_sanitizer_reports = _integration.fail_on_sanitizer_reports

from helpers import free_port  # noqa: E402


def _pg_bin():
    if os.environ.get("TETHER_PG_BIN"):
        return os.environ["TETHER_PG_BIN"]
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return os.path.dirname(found[-1])
    initdb = shutil.which("initdb")
    return os.path.dirname(initdb) if initdb else ""


class PostgresServer:
    """A throwaway cluster: start(), stop() (fast shutdown), start() again on
    the same port, psql(sql)."""

    def __init__(self):
        self.bin = _pg_bin()
        if not self.bin or not os.path.exists(os.path.join(self.bin, "pg_ctl")):
            pytest.skip("PostgreSQL server binaries not found (Debian: apt-get install "
                        "postgresql; or set TETHER_PG_BIN)")
        self.dir = tempfile.mkdtemp(prefix="tether-fleet-pg-")
        self.prefix = []
        if os.geteuid() == 0:
            if not os.path.exists("/usr/bin/setpriv"):
                pytest.skip("running as root and setpriv (util-linux) is missing")
            os.chown(self.dir, 65534, 65534)
            self.prefix = ["/usr/bin/setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]
        os.chmod(self.dir, 0o700)
        self.data = os.path.join(self.dir, "data")
        self.port = free_port()
        self._run(["initdb", "-D", self.data, "-U", "tether", "-A", "trust", "-E", "UTF8",
                   "--locale=C.UTF-8", "--no-sync"])
        self.running = False

    @property
    def conninfo(self):
        return f"host=127.0.0.1 port={self.port} user=tether dbname=postgres"

    def _run(self, argv):
        cmd = self.prefix + [os.path.join(self.bin, argv[0])] + argv[1:]
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, timeout=120)
        if proc.returncode != 0:
            log = ""
            try:
                with open(os.path.join(self.dir, "server.log")) as f:
                    log = f.read()[-4000:]
            except OSError:
                pass
            raise RuntimeError(f"{' '.join(argv)} failed:\n{proc.stdout.decode()}\n{log}")
        return proc.stdout.decode()

    def start(self):
        opts = (f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1 -c fsync=off "
                "-c synchronous_commit=off")
        self._run(["pg_ctl", "-D", self.data, "-l", os.path.join(self.dir, "server.log"),
                   "-w", "-t", "60", "-o", opts, "start"])
        self.running = True

    def stop(self):
        self._run(["pg_ctl", "-D", self.data, "-m", "fast", "-w", "-t", "60", "stop"])
        self.running = False

    def psql(self, sql):
        return self._run(["psql", "-X", "-q", "-A", "-t", "-v", "ON_ERROR_STOP=1",
                          "-h", "127.0.0.1", "-p", str(self.port), "-U", "tether",
                          "-d", "postgres", "-c", sql]).strip()

    def close(self):
        if self.running:
            try:
                self.stop()
            except Exception:  # noqa: BLE001 - best effort at teardown
                pass
        shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture
def postgres():
    server = PostgresServer()
    server.start()
    yield server
    server.close()


def robot_config(conninfo, cache_path):
    """A tetherd configuration on the built-in simulator with the fleet store.

    The keys are the ones proposed in docs/decisions/0007 (operator_store)."""
    return (
        "operator_store:\n"
        "  kind: postgres\n"
        "  postgres:\n"
        f"    conninfo: \"{conninfo}\"\n"
        f"    cache: {cache_path}\n"
    )


@pytest.fixture
def start_robot(request, tmp_path, postgres):
    """start_robot(name) -> a started Tetherd whose store is the shared registry."""
    servers = []
    request.node._tetherd_servers = servers

    def start(name, wait=True):
        config = robot_config(postgres.conninfo, str(tmp_path / f"{name}-cache.db"))
        server = Tetherd(str(tmp_path), name, config=config)
        servers.append(server)
        return server.start(wait=wait)

    yield start
    for server in servers:
        server.stop()
    fail_on_sanitizer_reports(servers)
