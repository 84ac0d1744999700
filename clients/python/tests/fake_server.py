"""A small in-process tether.v1.Tracker server for the TLS, token and
deadline tests (tetherd's own TLS and tokens are tested with tetherd).

It serves GetSystemStatus, StreamTargetPose, UploadEnrollmentImages and
ListOperators, records the metadata of every call, and, when `token` is
set, fails calls without "authorization: Bearer <token>" with
UNAUTHENTICATED. `delay_s` makes each unary call that slow.
"""

import os
import subprocess
import threading
import time
from concurrent import futures

import grpc

from tether_client import tracker_pb2
from tether_client._stubs import tracker_pb2_grpc


class Servicer(tracker_pb2_grpc.TrackerServicer):
    def __init__(self, token=None, delay_s=0.0):
        self.token = token
        self.delay_s = delay_s
        self.calls = []  # (method, {metadata}, peer identities)
        self.lock = threading.Lock()

    def _check(self, method, context):
        metadata = dict(context.invocation_metadata())
        with self.lock:
            self.calls.append((method, metadata, context.peer_identities()))
        if self.token is not None and metadata.get("authorization") != f"Bearer {self.token}":
            context.abort(grpc.StatusCode.UNAUTHENTICATED, "missing or wrong bearer token")

    def GetSystemStatus(self, request, context):
        self._check("GetSystemStatus", context)
        time.sleep(self.delay_s)
        return tracker_pb2.SystemStatus(version="fake", source="fake")

    def ListOperators(self, request, context):
        self._check("ListOperators", context)
        time.sleep(self.delay_s)
        return tracker_pb2.ListOperatorsResponse(
            operators=[tracker_pb2.Operator(name="operators/fake", display_name="Fake")])

    def StreamTargetPose(self, request, context):
        self._check("StreamTargetPose", context)
        sequence = 0
        while context.is_active():
            sequence += 1
            yield tracker_pb2.TargetPose(sequence=sequence, frame="robot")
            time.sleep(0.01)

    def UploadEnrollmentImages(self, request_iterator, context):
        self._check("UploadEnrollmentImages", context)
        requests = list(request_iterator)
        return tracker_pb2.Operator(name=requests[0].name, face_templates=len(requests) - 1)


class FakeServer:
    def __init__(self, servicer, credentials=None):
        self.servicer = servicer
        self.server = grpc.server(futures.ThreadPoolExecutor(max_workers=8))
        tracker_pb2_grpc.add_TrackerServicer_to_server(servicer, self.server)
        if credentials is None:
            self.port = self.server.add_insecure_port("127.0.0.1:0")
        else:
            self.port = self.server.add_secure_port("127.0.0.1:0", credentials)
        self.address = f"127.0.0.1:{self.port}"
        self.server.start()

    def stop(self):
        self.server.stop(grace=None)

    def metadata(self, method):
        return [m for name, m, _ in self.servicer.calls if name == method]


class Certificates:
    """A CA, a server certificate (localhost, 127.0.0.1) and a client
    certificate made with the openssl command line; and an unrelated CA."""

    def __init__(self, directory):
        self.dir = directory
        self.ca, self.ca_key = self._ca("ca", "Tether test CA")
        self.other_ca, _ = self._ca("other-ca", "Some other CA")
        self.server, self.server_key = self._leaf(
            "server", "localhost", "subjectAltName=DNS:localhost,IP:127.0.0.1\n"
                                   "extendedKeyUsage=serverAuth\n")
        self.client, self.client_key = self._leaf("client", "test-client",
                                                  "extendedKeyUsage=clientAuth\n")

    def path(self, name):
        return os.path.join(self.dir, name)

    def _openssl(self, *args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=self.dir)

    def _ca(self, name, cn):
        self._openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                      "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2",
                      "-subj", f"/CN={cn}", "-addext", "basicConstraints=critical,CA:TRUE",
                      "-addext", "keyUsage=critical,keyCertSign,cRLSign")
        return self.path(f"{name}.pem"), self.path(f"{name}.key")

    def _leaf(self, name, cn, extensions):
        with open(self.path(f"{name}.ext"), "w") as f:
            f.write(extensions)
        self._openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                      "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}")
        self._openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                      "-CAcreateserial", "-out", f"{name}.pem", "-days", "2",
                      "-extfile", f"{name}.ext")
        return self.path(f"{name}.pem"), self.path(f"{name}.key")

    def read(self, path):
        with open(path, "rb") as f:
            return f.read()

    def server_credentials(self, require_client_auth=False):
        return grpc.ssl_server_credentials(
            [(self.read(self.server_key), self.read(self.server))],
            root_certificates=self.read(self.ca) if require_client_auth else None,
            require_client_auth=require_client_auth)
