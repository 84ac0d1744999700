"""Channels to tetherd: plaintext or TLS (optionally mutual TLS), with an
optional bearer token sent as `authorization: Bearer <token>` metadata on
every call (an interceptor, so raw `client.stub` calls carry it too).
"""

import collections

import grpc


def _read(path, what):
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise ValueError(f"cannot read the {what} file {path!r}: {e.strerror}") from None


def tls_credentials(ca_file=None, cert_file=None, key_file=None):
    """grpc.ChannelCredentials for TLS.

    ca_file: PEM bundle of the CA(s) that signed the server's certificate
    (None: the system's roots). cert_file and key_file: the client's PEM
    certificate chain and private key for mutual TLS (both or neither).
    """
    if (cert_file is None) != (key_file is None):
        raise ValueError("mutual TLS needs both a client certificate and its key")
    return grpc.ssl_channel_credentials(
        root_certificates=_read(ca_file, "CA") if ca_file else None,
        private_key=_read(key_file, "client key") if key_file else None,
        certificate_chain=_read(cert_file, "client certificate") if cert_file else None)


class _CallDetails(
        collections.namedtuple("_CallDetails", ("method", "timeout", "metadata", "credentials",
                                                "wait_for_ready", "compression")),
        grpc.ClientCallDetails):
    pass


class _MetadataInterceptor(grpc.UnaryUnaryClientInterceptor, grpc.UnaryStreamClientInterceptor,
                           grpc.StreamUnaryClientInterceptor,
                           grpc.StreamStreamClientInterceptor):
    """Adds fixed metadata (e.g. the bearer token) to every call."""

    def __init__(self, metadata):
        self._metadata = tuple(metadata)

    def _details(self, d):
        metadata = list(d.metadata or ()) + [m for m in self._metadata
                                              if m[0] not in {k for k, _ in (d.metadata or ())}]
        return _CallDetails(d.method, d.timeout, metadata, d.credentials,
                            getattr(d, "wait_for_ready", None), getattr(d, "compression", None))

    def intercept_unary_unary(self, continuation, client_call_details, request):
        return continuation(self._details(client_call_details), request)

    def intercept_unary_stream(self, continuation, client_call_details, request):
        return continuation(self._details(client_call_details), request)

    def intercept_stream_unary(self, continuation, client_call_details, request_iterator):
        return continuation(self._details(client_call_details), request_iterator)

    def intercept_stream_stream(self, continuation, client_call_details, request_iterator):
        return continuation(self._details(client_call_details), request_iterator)


def make_channel(target, tls=None, ca_file=None, cert_file=None, key_file=None, token=None,
                 server_name=None, options=()):
    """A grpc.Channel to `target` ("host:port").

    TLS is used when `tls` is true or any of ca_file/cert_file/key_file is
    given (tls=False with one of them is an error). `server_name` overrides
    the name checked against the server's certificate (default: the target's
    host). `token`: sent as "authorization: Bearer <token>" on every call; on
    a plaintext channel it travels in clear, so use TLS off localhost.
    """
    wants_tls = bool(ca_file or cert_file or key_file)
    if tls is False and wants_tls:
        raise ValueError("tls=False contradicts ca_file/cert_file/key_file")
    options = list(options or ())
    if server_name:
        options.append(("grpc.ssl_target_name_override", server_name))
    if tls or wants_tls:
        channel = grpc.secure_channel(target, tls_credentials(ca_file, cert_file, key_file),
                                      options=options)
    else:
        channel = grpc.insecure_channel(target, options=options)
    if token:
        if any(c in token for c in "\r\n"):
            raise ValueError("the token must be one line")
        channel = grpc.intercept_channel(
            channel, _MetadataInterceptor([("authorization", f"Bearer {token}")]))
    return channel
