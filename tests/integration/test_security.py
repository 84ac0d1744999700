"""TLS, mutual TLS, bearer-token roles, and the loopback rule (docs/security.md)."""

import os
import signal
import stat
import subprocess

import grpc
import pytest

from tether_client import TetherClient, errors, tracker_pb2 as pb

TOKENS = {"viewer": "viewer-token-0123456789", "controller": "controller-token-0123456789",
          "admin": "admin-token-0123456789"}

# Every RPC, the least role it needs, and a request for it.
RPCS = [
    ("CreateOperator", "admin", "unary", pb.CreateOperatorRequest(
        operator_id="sec-op", operator=pb.Operator(display_name="S"))),
    ("GetOperator", "viewer", "unary", pb.GetOperatorRequest(name="operators/sim-operator")),
    ("ListOperators", "viewer", "unary", pb.ListOperatorsRequest()),
    ("DeleteOperator", "admin", "unary", pb.DeleteOperatorRequest(name="operators/nobody")),
    ("EnrollOperator", "admin", "server_stream", pb.EnrollOperatorRequest(
        name="operators/nobody")),
    ("UploadEnrollmentImages", "admin", "client_stream", [
        pb.UploadEnrollmentImagesRequest(name="operators/nobody")]),
    ("IdentifyImage", "viewer", "unary", pb.IdentifyImageRequest(image=b"x")),
    ("ListTracks", "viewer", "unary", pb.ListTracksRequest()),
    ("StreamTracks", "viewer", "server_stream", pb.StreamTracksRequest()),
    ("SetTarget", "controller", "unary", pb.SetTargetRequest(operator="operators/sim-operator")),
    ("GetTarget", "viewer", "unary", pb.GetTargetRequest()),
    ("ClearTarget", "controller", "unary", pb.ClearTargetRequest()),
    ("StreamTargetPose", "viewer", "server_stream", pb.StreamTargetPoseRequest()),
    ("PublishOdometry", "controller", "client_stream", []),
    ("GetSystemStatus", "viewer", "unary", pb.GetSystemStatusRequest()),
]
LEVEL = {"viewer": 0, "controller": 1, "admin": 2}


def openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=tether test CA",
            "-keyout", "ca.key", "-out", "ca.crt", cwd=d)
    for name, san in (("server", "IP:127.0.0.1,DNS:localhost"), ("client", "DNS:agv-7")):
        openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", f"/CN={name}",
                "-keyout", f"{name}.key", "-out", f"{name}.csr", cwd=d)
        (d / f"{name}.ext").write_text(f"subjectAltName={san}\n")
        openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
                "-CAcreateserial", "-days", "2", "-extfile", f"{name}.ext", "-out", f"{name}.crt",
                cwd=d)
    tokens = d / "tokens"
    tokens.write_text("# role token\n" + "".join(f"{r} {t}\n" for r, t in TOKENS.items()))
    os.chmod(tokens, 0o600)
    return d


def secure_config(pki, mutual=False):
    ca_line = f"\n    client_ca_file: {pki / 'ca.crt'}" if mutual else ""
    return f"""
service:
  tls:
    cert_file: {pki / 'server.crt'}
    key_file: {pki / 'server.key'}{ca_line}
  tokens_file: {pki / 'tokens'}
"""


def call(stub, method, kind, request):
    fn = getattr(stub, method)
    if kind == "unary":
        return fn(request, timeout=5)
    if kind == "server_stream":
        stream = fn(request, timeout=5)
        try:
            return next(stream)
        finally:
            stream.cancel()
    return fn(iter(request), timeout=5)


def code_of(stub, method, kind, request):
    try:
        call(stub, method, kind, request)
        return grpc.StatusCode.OK
    except grpc.RpcError as e:
        return e.code()


def test_every_rpc_checks_the_token_and_its_role(start_tetherd, pki):
    server = start_tetherd(config=secure_config(pki))
    clients = {role: server.client(ca_file=str(pki / "ca.crt"), token=TOKENS[role])
               for role in TOKENS}
    anonymous = server.client(ca_file=str(pki / "ca.crt"))
    forged = server.client(ca_file=str(pki / "ca.crt"), token="not-a-real-token-at-all")
    failures = []
    for method, needed, kind, request in RPCS:
        for who, client in (("no token", anonymous), ("unknown token", forged)):
            code = code_of(client.stub, method, kind, request)
            if code != grpc.StatusCode.UNAUTHENTICATED:
                failures.append(f"{method} with {who}: {code.name}, want UNAUTHENTICATED")
        for role, client in clients.items():
            code = code_of(client.stub, method, kind, request)
            allowed = LEVEL[role] >= LEVEL[needed]
            if allowed and code in (grpc.StatusCode.UNAUTHENTICATED,
                                    grpc.StatusCode.PERMISSION_DENIED):
                failures.append(f"{method} as {role}: {code.name}, want it allowed")
            if not allowed and code != grpc.StatusCode.PERMISSION_DENIED:
                failures.append(f"{method} as {role}: {code.name}, want PERMISSION_DENIED")
    assert not failures, "\n".join(failures)
    # The message says what is needed; no token ever reaches the log.
    with pytest.raises(grpc.RpcError) as e:
        clients["viewer"].stub.SetTarget(pb.SetTargetRequest(operator="operators/sim-operator"),
                                         timeout=5)
    assert "needs the controller role" in e.value.details(), e.value.details()
    server.stop()
    logs = server.logs()
    for token in list(TOKENS.values()) + ["not-a-real-token-at-all"]:
        assert token not in logs


def test_tls_client_streams_poses_and_plaintext_is_refused(start_tetherd, pki):
    server = start_tetherd(config=secure_config(pki))
    client = server.client(ca_file=str(pki / "ca.crt"), token=TOKENS["viewer"])
    stream = client.stream_target_pose()
    pose = next(iter(stream))
    stream.cancel()
    assert pose.frame == "robot"
    plain = grpc.insecure_channel(server.address)
    with pytest.raises(grpc.RpcError) as e:
        plain.unary_unary("/tether.v1.Tracker/GetSystemStatus",
                          request_serializer=pb.GetSystemStatusRequest.SerializeToString,
                          response_deserializer=pb.SystemStatus.FromString)(
            pb.GetSystemStatusRequest(), timeout=2)
    assert e.value.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
    plain.close()


def test_mutual_tls_needs_a_client_certificate(start_tetherd, pki):
    server = start_tetherd(config=secure_config(pki, mutual=True))
    with_cert = server.client(ca_file=str(pki / "ca.crt"), cert_file=str(pki / "client.crt"),
                              key_file=str(pki / "client.key"), token=TOKENS["viewer"])
    assert with_cert.system_status().version
    without = TetherClient(server.address, ca_file=str(pki / "ca.crt"), token=TOKENS["viewer"],
                           timeout_s=3)
    with pytest.raises(Exception) as e:
        without.system_status()
    assert "UNAVAILABLE" in str(e.value) or "DEADLINE" in str(e.value), e.value
    without.close()


def test_without_tls_only_loopback_unless_told(start_tetherd, tmp_path):
    refused = start_tetherd(args=["--listen", "0.0.0.0:0"], wait=False)
    # --listen overrides the fixture's own address: the command line's last wins.
    assert refused.wait(20) not in (None, 0)
    assert "service.listen: 0.0.0.0:0 is reachable from other hosts and TLS is off" in \
        refused.logs(), refused.logs()


def test_unix_socket_serves_with_its_mode_and_is_not_taken_over(start_tetherd, tmp_path):
    """unix:PATH: the socket file has service.unix_socket_mode, a client
    streams poses through it, a second tetherd on the same path is refused
    (gRPC would unlink the live socket), and one left by a killed tetherd is
    replaced."""
    path = tmp_path / "tetherd.sock"
    listen = ["--listen", f"unix:{path}"]
    first = start_tetherd(args=listen)
    assert stat.S_ISSOCK(os.stat(path).st_mode)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o660
    with TetherClient(f"unix:{path}") as c:
        c.wait_ready()
        stream = c.stream_target_pose(timeout_s=10)
        seqs = [next(stream).sequence for _ in range(5)]
        stream.cancel()
    assert seqs == sorted(seqs) and len(set(seqs)) == 5

    second = start_tetherd(args=listen, wait=False)
    assert second.wait(20) not in (None, 0)
    assert f"service.listen: unix:{path}: another process is listening on it" in \
        second.logs(), second.logs()
    assert stat.S_ISSOCK(os.stat(path).st_mode)  # the first one's, untouched
    with TetherClient(f"unix:{path}") as c:
        c.wait_ready(timeout_s=5)

    first.signal(signal.SIGKILL)
    assert first.wait(10) is not None
    assert path.exists()  # a stale socket: nobody listens
    third = start_tetherd(args=listen, config='service:\n  unix_socket_mode: "0600"\n')
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    with TetherClient(f"unix:{path}") as c:
        c.wait_ready(timeout_s=5)
        assert c.system_status().source
    third.stop()
    assert not path.exists()  # removed on a clean shutdown


def test_unix_socket_next_to_tls_with_tokens(start_tetherd, pki, tmp_path):
    """service.unix_socket: a plaintext Unix-socket listener next to the TLS
    port; the tokens' roles hold on both."""
    path = tmp_path / "local.sock"
    server = start_tetherd(config=secure_config(pki) + f"  unix_socket: {path}\n")
    assert f"and unix:{path} (mode 0660)" in server.logs(), server.logs()
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o660
    with TetherClient(f"unix:{path}", token=TOKENS["viewer"]) as viewer:
        assert viewer.system_status().source
        with pytest.raises(errors.PermissionDenied):
            viewer.set_target("operators/sim-operator")
    with TetherClient(f"unix:{path}") as anonymous:
        with pytest.raises(errors.Unauthenticated):
            anonymous.system_status()
    tls = server.client(ca_file=str(pki / "ca.crt"), token=TOKENS["viewer"])
    assert tls.system_status().source
    server.stop()
    assert not path.exists()


def test_unix_socket_that_cannot_be_served_fails_start_up(start_tetherd, tmp_path):
    missing = tmp_path / "no-such-dir" / "tetherd.sock"
    server = start_tetherd(config=f"service:\n  unix_socket: {missing}\n", wait=False)
    assert server.wait(20) not in (None, 0)
    assert f"service.unix_socket: unix:{missing}: the directory {missing.parent} does not exist" in \
        server.logs(), server.logs()
    # Binding fails after the checks (no socket may be made in /proc): both addresses named.
    server = start_tetherd(config="service:\n  unix_socket: /proc/tether-test.sock\n", wait=False)
    assert server.wait(20) not in (None, 0)
    assert "service.listen, service.unix_socket: cannot serve on" in server.logs(), server.logs()


def test_tokens_file_must_be_private(start_tetherd, tmp_path):
    tokens = tmp_path / "tokens"
    tokens.write_text("admin admin-token-0123456789\n")
    os.chmod(tokens, 0o644)
    server = start_tetherd(config=f"service:\n  tokens_file: {tokens}\n", wait=False)
    assert server.wait(20) not in (None, 0)
    assert "readable by group or others" in server.logs(), server.logs()


def test_heavy_rpcs_are_rate_limited(start_tetherd):
    server = start_tetherd(config="service:\n  heavy_rpc_rate_hz: 0.5\n  heavy_rpc_burst: 2\n")
    client = server.client()
    codes = []
    for _ in range(4):
        try:
            client.stub.IdentifyImage(pb.IdentifyImageRequest(image=b"not an image"), timeout=5)
            codes.append(grpc.StatusCode.OK)
        except grpc.RpcError as e:
            codes.append(e.code())
            last = e
    # Two calls are admitted (and rejected for their bad image); then the bucket is empty.
    assert codes[:2] == [grpc.StatusCode.INVALID_ARGUMENT] * 2, codes
    assert codes[2:] == [grpc.StatusCode.RESOURCE_EXHAUSTED] * 2, codes
    assert "rate limit" in last.details() and "heavy_rpc_rate_hz" in last.details()
    # Other RPCs are not limited.
    for _ in range(20):
        client.system_status()
