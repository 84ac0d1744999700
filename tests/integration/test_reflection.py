"""Server reflection, standing in for grpcurl (which is not packaged here):
list the services, fetch their descriptors, and call every kind of RPC
(unary, server streaming, client streaming; reflection itself is bidi) with
messages built from those descriptors only — no .proto files, no stubs."""

import grpc
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from tether_client import tracker_pb2
from tether_testing_protos.reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

TRACKER = "tether.v1.Tracker"
HEALTH = "grpc.health.v1.Health"
REFLECTION = "grpc.reflection.v1alpha.ServerReflection"


def _reflect(channel, requests):
    """One ServerReflectionInfo stream: the responses, one per request."""
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    responses = list(stub.ServerReflectionInfo(iter(requests), timeout=10))
    assert len(responses) == len(requests)
    for r in responses:
        assert not r.HasField("error_response"), r.error_response
    return responses


def _message_class(pool, full_name):
    desc = pool.FindMessageTypeByName(full_name)
    if hasattr(message_factory, "GetMessageClass"):  # protobuf >= 4.22
        return message_factory.GetMessageClass(desc)
    return message_factory.MessageFactory(pool).GetPrototype(desc)


def _pool_from(file_protos):
    """A DescriptorPool holding `file_protos` (name -> FileDescriptorProto),
    added in dependency order."""
    pool = descriptor_pool.DescriptorPool()
    added = set()
    pending = dict(file_protos)
    while pending:
        ready = [n for n, f in pending.items() if all(d in added for d in f.dependency)]
        missing = [(n, list(f.dependency)) for n, f in pending.items()]
        assert ready, f"unresolvable imports: {missing}"
        for name in ready:
            pool.Add(pending.pop(name))
            added.add(name)
    return pool


def _fetch_pool(channel):
    listed = _reflect(channel, [reflection_pb2.ServerReflectionRequest(list_services="")])[0]
    services = [s.name for s in listed.list_services_response.service]
    assert TRACKER in services and HEALTH in services, services

    responses = _reflect(channel, [
        reflection_pb2.ServerReflectionRequest(file_containing_symbol=s) for s in services])
    files = {}
    for service, r in zip(services, responses):
        blobs = r.file_descriptor_response.file_descriptor_proto
        assert blobs, f"no file descriptors for {service}"
        for blob in blobs:
            f = descriptor_pb2.FileDescriptorProto.FromString(blob)
            files[f.name] = f
    return services, _pool_from(files)


def _method(channel, pool, service, name):
    """A generic grpc callable for service/name, its request class and its kind."""
    m = pool.FindServiceByName(service).methods_by_name[name]
    path = f"/{service}/{name}"
    request_class = _message_class(pool, m.input_type.full_name)
    response_class = _message_class(pool, m.output_type.full_name)
    kind = {(False, False): "unary_unary", (False, True): "unary_stream",
            (True, False): "stream_unary", (True, True): "stream_stream"}[
                (m.client_streaming, m.server_streaming)]
    return getattr(channel, kind)(
        path, request_serializer=lambda msg: msg.SerializeToString(),
        response_deserializer=response_class.FromString), request_class, kind


def test_reflection_lists_services_and_serves_the_whole_api(tetherd):
    channel = tetherd.channel()
    services, pool = _fetch_pool(channel)
    assert REFLECTION in services, services
    for s in services:
        assert pool.FindServiceByName(s) is not None
    # The reflected Tracker is the one in proto/: same methods, same kinds.
    reflected = pool.FindServiceByName(TRACKER)
    source = tracker_pb2.DESCRIPTOR.services_by_name["Tracker"]
    assert sorted(m.name for m in reflected.methods) == sorted(m.name for m in source.methods)
    for m in source.methods:
        r = reflected.methods_by_name[m.name]
        assert (r.client_streaming, r.server_streaming) == (m.client_streaming, m.server_streaming)
        assert r.input_type.full_name == m.input_type.full_name
        assert r.output_type.full_name == m.output_type.full_name


def test_every_rpc_kind_callable_from_reflected_descriptors_only(tetherd):
    channel = tetherd.channel()
    _, pool = _fetch_pool(channel)

    # Unary.
    call, request, kind = _method(channel, pool, TRACKER, "GetSystemStatus")
    assert kind == "unary_unary"
    status = call(request(), timeout=5)
    assert status.version and status.source == "simulator", status

    # Server streaming, with a request field set by name.
    call, request, kind = _method(channel, pool, TRACKER, "StreamTargetPose")
    assert kind == "unary_stream"
    req = request()
    req.max_rate_hz = 10
    stream = call(req)
    poses = []
    for pose in stream:
        poses.append(pose)
        if len(poses) == 3:
            break
    stream.cancel()
    assert all(p.frame == "robot" and p.operator == "operators/sim-operator" for p in poses)
    assert all(b.sequence > a.sequence for a, b in zip(poses, poses[1:]))

    # Client streaming, with a nested message (google.protobuf.Timestamp).
    call, request, kind = _method(channel, pool, TRACKER, "PublishOdometry")
    assert kind == "stream_unary"
    samples = []
    for i in range(3):
        s = request()
        s.time.seconds = 1_700_000_000 + i
        s.frame = "odom"
        s.position_m.x = 0.1 * i
        samples.append(s)
    assert call(iter(samples), timeout=5).accepted == 3

    # The standard health service, also from its reflected descriptor.
    call, request, _ = _method(channel, pool, HEALTH, "Check")
    response = call(request(service=""), timeout=5)
    assert response.DESCRIPTOR.fields_by_name["status"].enum_type.values_by_number[
        response.status].name == "SERVING"

    # Errors carry the same codes through generic calls.
    call, request, _ = _method(channel, pool, TRACKER, "GetOperator")
    try:
        call(request(name="operators/nobody"), timeout=5)
        raise AssertionError("GetOperator of an unknown operator succeeded")
    except grpc.RpcError as e:
        assert e.code() == grpc.StatusCode.NOT_FOUND
