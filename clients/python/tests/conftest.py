"""Fixtures for the tether_client tests (helpers and environment:
client_helpers.py)."""

import pytest

from client_helpers import Tetherd


@pytest.fixture
def start_tetherd(tmp_path):
    servers = []

    def start(config=None):
        server = Tetherd(str(tmp_path), f"tetherd{len(servers)}", config)
        servers.append(server)
        return server.start()
    yield start
    for server in servers:
        server.stop()


@pytest.fixture(scope="session")
def tetherd(tmp_path_factory):
    """A tetherd on the default simulator shared by the tests that only need
    one (they leave it following operators/sim-operator)."""
    server = Tetherd(str(tmp_path_factory.mktemp("tetherd")), "shared")
    server.start()
    yield server
    server.stop()


@pytest.fixture
def client(tetherd):
    from tether_client import TetherClient
    with TetherClient(tetherd.address, timeout_s=30.0) as c:
        c.wait_ready(10)
        yield c


