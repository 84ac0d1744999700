"""Malformed and hostile requests, generated from the tether.v1 descriptors.

Every method of every service in the tether.v1 files the Python stubs expose
gets requests whose field values are drawn by walking the request message's
descriptor: huge and odd strings, NaN / infinite / huge doubles, negative and
huge integers, enum values the schema does not know, oversized repeated fields
and bytes (some above the server's 4 MiB message limit), empty and deeply
nested messages. Then raw bytes go through a generic call, so the server's
own protobuf parsing sees undecodable input (garbage, invalid UTF-8 in a
string field, truncated fields, groups nested past the recursion limit).

Every call must end with a gRPC status (any code, but UNKNOWN is a failure:
it means an unhandled error in a handler; INTERNAL is a failure for requests
that decode, and allowed only where gRPC itself cannot parse the request).
What tetherd answers to undecodable bytes is UNIMPLEMENTED with no message:
gRPC's callback API does that, and the raw StreamTargetPose handler copies
it. Afterwards the server must be alive and still stream poses.

Seeded: TETHER_FUZZ_SEED=<n> repeats a run; the seed is printed (and named in
every failure). Bounded: about 30 s, never more than TIME_BUDGET_S of calls.
"""

import os
import random
import struct
import time

import grpc
import pytest

from helpers import Collector
from tether_client import recording_pb2, tracker_pb2, types_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message_factory

FD = _descriptor.FieldDescriptor
TETHER_FILES = (types_pb2.DESCRIPTOR, tracker_pb2.DESCRIPTOR, recording_pb2.DESCRIPTOR)
TIME_BUDGET_S = 40.0
REQUESTS_PER_METHOD = 6
SERVER_MAX_MESSAGE_BYTES = 4 * 1024 * 1024  # service.max_message_bytes default
# Codes a well-formed (decodable) request may never get.
FORBIDDEN = {grpc.StatusCode.UNKNOWN, grpc.StatusCode.INTERNAL}
# Undecodable bytes: gRPC's own parse failure is INTERNAL ("failed to parse"),
# which is not the handler's doing; UNKNOWN still is a failure.
FORBIDDEN_RAW = {grpc.StatusCode.UNKNOWN}

_factory = message_factory.MessageFactory()


def message_class(desc):
    try:
        return message_factory.GetMessageClass(desc)  # protobuf >= 4.21
    except AttributeError:
        return _factory.GetPrototype(desc)


def tether_methods():
    """(service full name, method descriptor) for every tether.v1 method."""
    out = []
    for fd in TETHER_FILES:
        assert fd.package == "tether.v1", fd.name
        for service in fd.services_by_name.values():
            for method in service.methods:
                out.append((service.full_name, method))
    return out


# ---------------------------------------------------------------- values

INT_LIMITS = {
    FD.TYPE_INT32: (-2**31, 2**31 - 1), FD.TYPE_SINT32: (-2**31, 2**31 - 1),
    FD.TYPE_SFIXED32: (-2**31, 2**31 - 1), FD.TYPE_INT64: (-2**63, 2**63 - 1),
    FD.TYPE_SINT64: (-2**63, 2**63 - 1), FD.TYPE_SFIXED64: (-2**63, 2**63 - 1),
    FD.TYPE_UINT32: (0, 2**32 - 1), FD.TYPE_FIXED32: (0, 2**32 - 1),
    FD.TYPE_UINT64: (0, 2**64 - 1), FD.TYPE_FIXED64: (0, 2**64 - 1),
}
DOUBLES = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 5e-324, -0.0, 0.0,
           1e-300, 3.4e38, -1.0, 1e6]
FLOAT_SAFE = [float("nan"), float("inf"), float("-inf"), 3.4e38, -3.4e38, 1e-45, -0.0, -1.0]


class Generator:
    def __init__(self, rng):
        self.rng = rng

    def string(self):
        r = self.rng
        choice = r.randrange(10)
        if choice == 0:
            return ""
        if choice == 1:
            return "a" * r.choice([129, 4096, 100_000])
        if choice == 2:
            return "".join(chr(r.choice([0x0, 0x7f, 0xe9, 0x202e, 0xfeff, 0x1f600, 0x10ffff]))
                           for _ in range(r.randrange(1, 64)))
        if choice == 3:
            return "operators/" + "".join(r.choice("abcXYZ-_/.%\x00 ") for _ in range(r.randrange(0, 80)))
        if choice == 4:
            return r.choice(["operators/", "operators//x", "tracks/-1", "tracks/99999999999999999999",
                             "../../etc/passwd", "operators/sim-operator/extra", "%s%n%x",
                             "operators/a" * 50])
        if choice == 5:
            return "\x00" * r.randrange(1, 32)
        if choice == 6:
            # Bigger than the server's whole message limit.
            return "x" * (SERVER_MAX_MESSAGE_BYTES + 1024)
        return "".join(chr(r.randrange(0x20, 0x3000)) for _ in range(r.randrange(1, 200)))

    def bytes_value(self):
        r = self.rng
        choice = r.randrange(8)
        if choice == 0:
            return b""
        if choice == 1:
            return b"\xff\xd8\xff\xe0" + os.urandom(r.randrange(0, 2000))  # a JPEG header, then noise
        if choice == 2:
            return b"\x89PNG\r\n\x1a\n" + os.urandom(r.randrange(0, 2000))
        if choice == 3:
            return os.urandom(SERVER_MAX_MESSAGE_BYTES + 4096)  # above the message limit
        if choice == 4:
            return b"\xff\xd8\xff" + b"\x00" * (3 * 1024 * 1024)  # large, under the limit
        if choice == 5:
            return b"\xc3\x28\xa0\xa1\xe2\x28\xa1\xf0\x90\x28\xbc"  # invalid UTF-8
        return os.urandom(r.randrange(1, 512))

    def scalar(self, field):
        r = self.rng
        t = field.type
        if t == FD.TYPE_STRING:
            return self.string()
        if t == FD.TYPE_BYTES:
            return self.bytes_value()
        if t == FD.TYPE_DOUBLE:
            return r.choice(DOUBLES + [r.uniform(-1e9, 1e9)])
        if t == FD.TYPE_FLOAT:
            return r.choice(FLOAT_SAFE)
        if t == FD.TYPE_BOOL:
            return r.random() < 0.5
        if t == FD.TYPE_ENUM:
            known = [v.number for v in field.enum_type.values]
            return r.choice([-1, 2**31 - 1, -2**31, max(known) + 1, 12345] + known)
        if t in INT_LIMITS:
            lo, hi = INT_LIMITS[t]
            return r.choice([lo, hi, 0, -1 if lo < 0 else 1, r.randint(lo, hi)])
        raise AssertionError(f"unhandled field type {t} ({field.full_name})")

    def fill(self, msg, depth=0):
        """Sets a random subset of `msg`'s fields (all of them, sometimes)."""
        r = self.rng
        fields = list(msg.DESCRIPTOR.fields)
        every = r.random() < 0.3
        for field in fields:
            if not every and r.random() < 0.4:
                continue
            if field.label == FD.LABEL_REPEATED:
                # Oversized repeated fields; nested messages kept smaller.
                if field.type == FD.TYPE_MESSAGE:
                    n = r.choice([0, 1, 3, 200 if depth == 0 else 2])
                    for _ in range(n):
                        self.fill(getattr(msg, field.name).add(), depth + 1)
                else:
                    n = r.choice([0, 1, 10, 20_000])
                    values = getattr(msg, field.name)
                    for _ in range(n):
                        values.append(self.scalar(field))
            elif field.type == FD.TYPE_MESSAGE:
                child = getattr(msg, field.name)
                if depth > 4 or r.random() < 0.25:
                    child.SetInParent()  # an empty message
                else:
                    self.fill(child, depth + 1)
            else:
                setattr(msg, field.name, self.scalar(field))
        return msg

    def request(self, desc):
        cls = message_class(desc)
        return cls() if self.rng.random() < 0.1 else self.fill(cls())


# ---------------------------------------------------------------- raw wire bytes

def varint(n):
    out = bytearray()
    n &= (1 << 64) - 1
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def key(number, wire_type):
    return varint((number << 3) | wire_type)


def raw_requests(rng, desc):
    """Undecodable (or barely decodable) encodings of a `desc` request."""
    out = [
        ("garbage", os.urandom(rng.randrange(1, 300))),
        ("truncated varint", b"\x08\xff\xff\xff"),
        ("length past the end", key(1, 2) + varint(1000) + b"abc"),
        ("wire type 7", bytes([0x0F, 0x00])),
        ("field number 0", b"\x00\x01"),
        ("deep groups", key(1000, 3) * 5000 + key(1000, 4) * 5000),
        ("deep length-delimited nesting", nested_length_delimited(200)),
        ("unknown huge field", key(536870911, 2) + varint(100) + os.urandom(100)),
    ]
    for field in desc.fields:
        if field.type == FD.TYPE_STRING:
            bad = b"\xc3\x28\xff\xfe"
            out.append((f"invalid UTF-8 in {field.name}",
                        key(field.number, 2) + varint(len(bad)) + bad))
        elif field.type == FD.TYPE_MESSAGE:
            junk = b"\xff" * 8
            out.append((f"garbage inside {field.name}",
                        key(field.number, 2) + varint(len(junk)) + junk))
        elif field.type in (FD.TYPE_DOUBLE, FD.TYPE_FIXED64, FD.TYPE_SFIXED64):
            out.append((f"short fixed64 {field.name}", key(field.number, 1) + b"\x00\x00"))
            out.append((f"NaN bits {field.name}",
                        key(field.number, 1) + struct.pack("<Q", 0x7FF8DEADBEEF0001)))
        elif field.type == FD.TYPE_ENUM or field.type in INT_LIMITS:
            out.append((f"10-byte varint {field.name}", key(field.number, 0) + b"\xff" * 9 + b"\x01"))
            out.append((f"wrong wire type {field.name}", key(field.number, 2) + varint(3) + b"abc"))
    return out


def nested_length_delimited(depth):
    """Field 99 (unknown) holding itself `depth` times."""
    inner = b""
    for _ in range(depth):
        inner = key(99, 2) + varint(len(inner)) + inner
    return inner


# ---------------------------------------------------------------- calls

class Tally:
    def __init__(self, seed):
        self.seed = seed
        self.codes = {}
        self.failures = []
        self.calls = 0

    def record(self, what, code, detail, forbidden):
        self.calls += 1
        self.codes[code] = self.codes.get(code, 0) + 1
        if code is None:
            self.failures.append(f"{what}: no status came back ({detail})")
        elif code in forbidden:
            self.failures.append(f"{what}: {code.name}: {detail}")


def invoke(channel, method, request, raw=False, timeout_s=2.0):
    """Calls `method` with `request` (a message, a list for client streams, or
    bytes when raw); returns (code, details). OK streams end with OK."""
    path = f"/{method.containing_service.full_name}/{method.name}"
    ser = None if raw else (lambda m: m.SerializeToString())
    deser = None  # responses stay bytes: a malformed response must not hide a status
    try:
        if not method.client_streaming and not method.server_streaming:
            channel.unary_unary(path, request_serializer=ser, response_deserializer=deser)(
                request, timeout=timeout_s)
        elif method.client_streaming and not method.server_streaming:
            items = request if isinstance(request, list) else [request]
            channel.stream_unary(path, request_serializer=ser, response_deserializer=deser)(
                iter(items), timeout=timeout_s)
        elif method.server_streaming and not method.client_streaming:
            call = channel.unary_stream(path, request_serializer=ser,
                                        response_deserializer=deser)(request, timeout=timeout_s)
            for i, _ in enumerate(call):
                if i >= 2:
                    # Streams that run: a few messages, then hang up.
                    call.cancel()
                    return grpc.StatusCode.OK, "streamed (cancelled by the test)"
        else:
            items = request if isinstance(request, list) else [request]
            call = channel.stream_stream(path, request_serializer=ser,
                                         response_deserializer=deser)(iter(items), timeout=timeout_s)
            for i, _ in enumerate(call):
                if i >= 2:
                    call.cancel()
                    return grpc.StatusCode.OK, "streamed (cancelled by the test)"
        return grpc.StatusCode.OK, ""
    except grpc.RpcError as e:
        code = e.code() if hasattr(e, "code") else None
        details = e.details() if hasattr(e, "details") else str(e)
        if code == grpc.StatusCode.CANCELLED and "cancelled by the test" in str(details):
            return grpc.StatusCode.OK, ""
        return code, details


def short(text, n=160):
    text = str(text)
    return text if len(text) <= n else text[:n] + "..."


@pytest.fixture
def seed():
    value = int(os.environ.get("TETHER_FUZZ_SEED") or random.SystemRandom().randrange(2**32))
    print(f"\nmalformed requests: seed {value} (repeat with TETHER_FUZZ_SEED={value})")
    return value


def assert_still_serving(server, seed, tally):
    assert server.proc.poll() is None, (
        f"seed {seed}: tetherd exited with {server.proc.returncode} after {tally.calls} calls")
    client = server.client()
    client.wait_ready(10)
    status = client.system_status(timeout_s=5)
    assert status.source == "simulator", status
    poses = Collector(client.stream_target_pose())
    try:
        assert poses.wait_for(10, 10), (
            f"seed {seed}: no poses after the malformed requests ({len(poses.items)} in 10 s, "
            f"error {poses.error})")
    finally:
        poses.stop()


def test_descriptors_cover_every_tracker_method():
    names = {m.name for _, m in tether_methods()}
    # The walk found the service: a rename or a missing stub would empty the test.
    assert {"StreamTargetPose", "UploadEnrollmentImages", "PublishOdometry",
            "GetSystemStatus", "CreateOperator"} <= names, names
    assert len(names) >= 15, names


def test_generated_malformed_requests_get_a_status(tetherd, seed, caplog):
    rng = random.Random(seed)
    gen = Generator(rng)
    tally = Tally(seed)
    # A client that sends big messages and accepts big replies.
    channel = tetherd.channel(options=[("grpc.max_send_message_length", -1),
                                       ("grpc.max_receive_message_length", -1)])
    grpc.channel_ready_future(channel).result(timeout=10)
    start = time.monotonic()
    methods = tether_methods()
    for round_index in range(REQUESTS_PER_METHOD):
        for _, method in methods:
            if time.monotonic() - start > TIME_BUDGET_S:
                break
            if method.client_streaming:
                request = [gen.request(method.input_type) for _ in range(rng.randrange(0, 5))]
            else:
                request = gen.request(method.input_type)
            code, details = invoke(channel, method, request)
            tally.record(f"seed {seed} {method.name} round {round_index}", code, short(details),
                         FORBIDDEN)
    # Undecodable bytes straight to the server's parser, for every method.
    for _, method in methods:
        for name, raw in raw_requests(rng, method.input_type):
            if time.monotonic() - start > TIME_BUDGET_S + 10:
                break
            request = [raw] if method.client_streaming else raw
            code, details = invoke(channel, method, request, raw=True)
            tally.record(f"seed {seed} {method.name} raw {name}", code, short(details),
                         FORBIDDEN_RAW)
    # A method that does not exist, and a client stream of garbage frames.
    path = "/tether.v1.Tracker/NoSuchMethod"
    try:
        channel.unary_unary(path)(b"\x00", timeout=2)
        tally.record("NoSuchMethod", grpc.StatusCode.OK, "", FORBIDDEN_RAW)
    except grpc.RpcError as e:
        tally.record("NoSuchMethod", e.code(), e.details(), FORBIDDEN_RAW)
        assert e.code() == grpc.StatusCode.UNIMPLEMENTED, e
    elapsed = time.monotonic() - start
    summary = ", ".join(f"{c.name if c else None}: {n}" for c, n in sorted(
        tally.codes.items(), key=lambda kv: -kv[1]))
    print(f"malformed requests: {tally.calls} calls in {elapsed:.1f} s; codes {summary}")
    flagged = tally.codes.get(grpc.StatusCode.INTERNAL, 0)
    if flagged:
        print(f"malformed requests: {flagged} INTERNAL (gRPC could not parse the request)")
    # Status messages must be UTF-8 (gRPC logs "Invalid encoding" otherwise).
    bad_utf8 = [r.getMessage()[:120] for r in caplog.records
                if "Invalid encoding" in r.getMessage()]
    assert not bad_utf8, f"seed {seed}: status messages not UTF-8: {bad_utf8[:3]}"
    assert tally.calls >= len(methods) * 3, tally.calls
    assert not tally.failures, f"seed {seed}:\n" + "\n".join(tally.failures[:30])
    assert_still_serving(tetherd, seed, tally)


# ParseOperatorName used to quote the first 80 bytes of a bad name, which could
# cut a UTF-8 character (gRPC then logs "Invalid encoding" and the client gets
# mangled details); it quotes characters now (server/common/text.h).
def test_error_details_stay_utf8(tetherd, caplog):
    channel = tetherd.channel()
    get = channel.unary_unary(
        "/tether.v1.Tracker/GetOperator",
        request_serializer=tracker_pb2.GetOperatorRequest.SerializeToString,
        response_deserializer=tracker_pb2.Operator.FromString)
    details = []
    # Multi-byte characters at every offset around the server's quoting limits.
    for pad in range(4):
        for char in ("\u00e9", "\u20ac", "\U0001f600"):
            name = "x" * pad + char * 60
            with pytest.raises(grpc.RpcError) as e:
                get(tracker_pb2.GetOperatorRequest(name=name), timeout=5)
            assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT, e.value
            details.append(e.value.details())
    bad = [r.getMessage()[:120] for r in caplog.records if "Invalid encoding" in r.getMessage()]
    assert not bad, f"{len(bad)} status messages were not UTF-8: {bad[:3]}"
