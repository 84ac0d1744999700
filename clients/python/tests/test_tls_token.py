"""TLS, mutual TLS and bearer tokens against a small Python gRPC server with
certificates made by the openssl command line in the test."""

import shutil

import pytest

from client_helpers import require_stubs, run_cli

require_stubs()

from fake_server import Certificates, FakeServer, Servicer  # noqa: E402
from tether_client import TetherClient, Unauthenticated, Unavailable  # noqa: E402

TOKEN = "s3cret-token"

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None,
                                reason="the openssl command line is not installed")


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    return Certificates(str(tmp_path_factory.mktemp("certs")))


@pytest.fixture
def tls_server(certs):
    server = FakeServer(Servicer(token=TOKEN), certs.server_credentials())
    yield server
    server.stop()


@pytest.fixture
def mtls_server(certs):
    server = FakeServer(Servicer(token=TOKEN), certs.server_credentials(require_client_auth=True))
    yield server
    server.stop()


def test_tls_with_token_on_every_kind_of_call(tls_server, certs):
    with TetherClient(tls_server.address, ca_file=certs.ca, token=TOKEN, timeout_s=5) as client:
        assert client.system_status().version == "fake"                       # unary
        assert [o.name for o in client.list_operators()] == ["operators/fake"]
        op = client.upload_enrollment_images("alice", [b"a", b"b"])          # client stream
        assert (op.name, op.face_templates) == ("operators/alice", 2)
        with client.stream_target_pose() as poses:                           # server stream
            assert next(poses).sequence == 1
        # The raw stub goes through the same channel, so it carries the token too.
        from tether_client import tracker_pb2
        client.stub.GetSystemStatus(tracker_pb2.GetSystemStatusRequest(), timeout=5)
    calls = tls_server.servicer.calls
    assert {m for m, _, _ in calls} == {"GetSystemStatus", "ListOperators",
                                        "UploadEnrollmentImages", "StreamTargetPose"}
    assert all(md.get("authorization") == f"Bearer {TOKEN}" for _, md, _ in calls)


def test_missing_or_wrong_token_is_unauthenticated(tls_server, certs):
    for token in (None, "wrong"):
        with TetherClient(tls_server.address, ca_file=certs.ca, token=token) as client:
            with pytest.raises(Unauthenticated, match="bearer token") as e:
                client.system_status()
            assert e.value.code.name == "UNAUTHENTICATED"
            with pytest.raises(Unauthenticated):
                next(client.stream_target_pose(reconnect=True))  # not retried


def test_tls_refuses_an_untrusted_server_and_plaintext(tls_server, certs):
    with TetherClient(tls_server.address, ca_file=certs.other_ca, token=TOKEN,
                      timeout_s=3) as client:
        with pytest.raises(Unavailable):
            client.system_status()
    with TetherClient(tls_server.address, token=TOKEN, timeout_s=3) as client:  # plaintext
        with pytest.raises(Unavailable):
            client.system_status()
    assert tls_server.servicer.calls == []


def test_server_name_override(certs):
    server = FakeServer(Servicer(), certs.server_credentials())
    target = f"[::ffff:127.0.0.1]:{server.port}"  # not a name in the certificate
    try:
        with TetherClient(target, ca_file=certs.ca, timeout_s=3) as client:
            with pytest.raises(Unavailable):
                client.system_status()
        with TetherClient(target, ca_file=certs.ca, server_name="localhost",
                          timeout_s=3) as client:
            assert client.system_status().source == "fake"
    finally:
        server.stop()


def test_mutual_tls(mtls_server, certs):
    with TetherClient(mtls_server.address, ca_file=certs.ca, cert_file=certs.client,
                      key_file=certs.client_key, token=TOKEN, timeout_s=5) as client:
        assert client.system_status().version == "fake"
    identities = mtls_server.servicer.calls[-1][2]
    assert identities and b"test-client" in b"".join(identities)
    with TetherClient(mtls_server.address, ca_file=certs.ca, token=TOKEN, timeout_s=3) as client:
        with pytest.raises(Unavailable):  # no client certificate: the handshake fails
            client.system_status()


def test_bad_tls_arguments_are_value_errors(certs):
    with pytest.raises(ValueError, match="both"):
        TetherClient("127.0.0.1:1", ca_file=certs.ca, cert_file=certs.client)
    with pytest.raises(ValueError, match="cannot read the CA"):
        TetherClient("127.0.0.1:1", ca_file="/nonexistent/ca.pem")
    with pytest.raises(ValueError, match="contradicts"):
        TetherClient("127.0.0.1:1", tls=False, ca_file=certs.ca)
    with pytest.raises(ValueError, match="one line"):
        TetherClient("127.0.0.1:1", token="a\nb")


def test_token_on_a_plaintext_channel():
    server = FakeServer(Servicer(token=TOKEN))
    try:
        with TetherClient(server.address, token=TOKEN, timeout_s=5) as client:
            assert client.system_status().version == "fake"
    finally:
        server.stop()


def test_cli_tls_token_and_env(mtls_server, certs):
    a = ["--target", mtls_server.address, "--ca", certs.ca, "--cert", certs.client,
         "--key", certs.client_key]
    result = run_cli("status", *a, "--token", TOKEN)
    assert result.returncode == 0, result.stderr
    assert '"version":"fake"' in result.stdout
    # TETHER_TOKEN when --token is not given.
    result = run_cli("operators", "list", *a, env={"TETHER_TOKEN": TOKEN})
    assert result.returncode == 0, result.stderr
    assert '"name":"operators/fake"' in result.stdout
    result = run_cli("status", *a, "--token", "wrong", env={"TETHER_TOKEN": TOKEN})
    assert result.returncode == 1
    assert result.stderr.strip() == "error: UNAUTHENTICATED: missing or wrong bearer token"
    seen = [md.get("authorization") for _, md, _ in mtls_server.servicer.calls]
    assert seen == [f"Bearer {TOKEN}", f"Bearer {TOKEN}", "Bearer wrong"]
