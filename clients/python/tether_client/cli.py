"""Command line for tetherd: python3 -m tether_client COMMAND [options]

commands:
  watch                     print the target pose, one JSON object per line
                            (reconnects with backoff when the server goes away)
  tracks                    print the live tracks, one JSON object per line
                            (--watch: the StreamTracks events instead)
  operators list            print every operator, one JSON object per line
  operators create ID [DISPLAY_NAME]
  operators get ID
  operators delete ID
  enroll ID PHOTO...        enroll from photos (creates the operator if needed)
  enroll ID --live          enroll live in front of the robot's camera
  identify PHOTO            who is in this photo
  status                    the system status

Every command takes --target HOST:PORT (default 127.0.0.1:50051) and, for
TLS, --ca FILE (the server's CA), --cert FILE --key FILE (mutual TLS); and
--token TOKEN (default: $TETHER_TOKEN), sent as "authorization: Bearer".
IDs may be given as "alice" or "operators/alice".

Output is JSON (proto field names, default values included). Errors print one
line "error: CODE: message" on stderr; the exit status is 1 for a failed call,
2 for a usage error (bad arguments, unreadable files).
"""

import argparse
import json
import os
import sys

import grpc
from google.protobuf import json_format

from . import errors
from ._stubs import tracker_pb2
from .client import TetherClient
from .stream import Backoff

EXIT_OK, EXIT_RPC, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad arguments or unreadable local files: exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(f"{message} (see {self.prog} --help)")


def _json(message):
    return json.dumps(json_format.MessageToDict(message, preserving_proto_field_name=True,
                                                including_default_value_fields=True),
                      separators=(",", ":"))


def _print(text):
    print(text, flush=True)


def _read_file(path, what):
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as e:
        raise UsageError(f"cannot read the {what} {path!r}: {e.strerror}") from None


def _connection_options(parser):
    g = parser.add_argument_group("connection")
    g.add_argument("--target", default="127.0.0.1:50051", metavar="HOST:PORT",
                   help="tetherd's address (default %(default)s)")
    g.add_argument("--ca", metavar="FILE", help="PEM CA certificate(s) of the server: use TLS")
    g.add_argument("--cert", metavar="FILE", help="client certificate (PEM) for mutual TLS")
    g.add_argument("--key", metavar="FILE", help="client private key (PEM) for mutual TLS")
    g.add_argument("--tls", action="store_true",
                   help="use TLS with the system's CA roots (implied by --ca/--cert/--key)")
    g.add_argument("--server-name", metavar="NAME",
                   help="the name to check the server's certificate against "
                        "(default: the target's host)")
    g.add_argument("--token", default=None,
                   help="bearer token sent on every call (default: $TETHER_TOKEN)")
    g.add_argument("--timeout-s", type=float, default=None, metavar="S",
                   help="deadline of each call in seconds (default 5; 60 for enroll and "
                        "identify)")


def _stream_options(parser, what):
    parser.add_argument("--count", type=int, default=0, metavar="N",
                        help=f"exit 0 after N {what} (default 0: run until interrupted)")
    parser.add_argument("--max-rate-hz", type=float, default=0.0, metavar="HZ",
                        help="at most this many messages per second (0: every update)")
    parser.add_argument("--no-reconnect", action="store_true",
                        help="fail when the stream breaks instead of resubscribing")
    parser.add_argument("--retries", type=int, default=None, metavar="N",
                        help="give up after N consecutive failed reconnects (default: never)")


def build_parser():
    parser = _Parser(prog="python3 -m tether_client", description=__doc__,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("watch", help="print the target pose as JSON lines")
    _stream_options(p, "poses")
    p.add_argument("--sources", action="store_true", help="include the per-sensor estimates")
    _connection_options(p)

    p = sub.add_parser("tracks", help="print the live tracks as JSON lines")
    p.add_argument("--watch", action="store_true",
                   help="stream the StreamTracks events (snapshot, updates, heartbeats)")
    _stream_options(p, "events (with --watch)")
    _connection_options(p)

    p = sub.add_parser("operators", help="list, create, get or delete operators")
    actions = p.add_subparsers(dest="action", metavar="ACTION", parser_class=_Parser)
    actions.required = True
    a = actions.add_parser("list", help="every operator, one JSON per line")
    a.add_argument("--page-size", type=int, default=0, help="page size (0: server default)")
    _connection_options(a)
    a = actions.add_parser("create", help="create an operator")
    a.add_argument("id", help='operator id, e.g. "alice": [a-z0-9-], starting with a letter')
    a.add_argument("display_name", nargs="?", help="display name (default: the id)")
    _connection_options(a)
    for name, text in (("get", "one operator"), ("delete", "erase an operator and templates")):
        a = actions.add_parser(name, help=text)
        a.add_argument("id", help='"alice" or "operators/alice"')
        _connection_options(a)

    p = sub.add_parser("enroll", help="enroll an operator from photos or live")
    p.add_argument("id", help='"alice" or "operators/alice"; created when missing')
    p.add_argument("photos", nargs="*", metavar="PHOTO", help="JPEG or PNG files, one face each")
    p.add_argument("--live", action="store_true",
                   help="enroll in front of the robot's camera; prints the progress")
    p.add_argument("--display-name", help="display name when creating (default: the id)")
    p.add_argument("--enroll-timeout-s", type=float, default=0.0, metavar="S",
                   help="--live: how long the server tries (0: its default, 60 s)")
    _connection_options(p)

    p = sub.add_parser("identify", help="who is in a photo")
    p.add_argument("photo", metavar="PHOTO", help="a JPEG or PNG file")
    _connection_options(p)

    p = sub.add_parser("status", help="the system status")
    _connection_options(p)
    return parser


def _client(args, default_timeout_s=5.0):
    token = args.token if args.token is not None else os.environ.get("TETHER_TOKEN") or None
    if args.timeout_s is not None and args.timeout_s <= 0:
        raise UsageError("--timeout-s must be > 0")
    try:
        return TetherClient(args.target,
                            timeout_s=args.timeout_s if args.timeout_s else default_timeout_s,
                            tls=args.tls or None, ca_file=args.ca, cert_file=args.cert,
                            key_file=args.key, token=token, server_name=args.server_name)
    except ValueError as e:
        raise UsageError(str(e)) from None


def _say_reconnect(command):
    def report(attempt, error, delay_s):
        print(f"{command}: {error.code.name}: {_one_line(error.message)}; resubscribing in "
              f"{delay_s:.2f} s (attempt {attempt})", file=sys.stderr, flush=True)
    return report


def _check_stream_args(args):
    if args.count < 0:
        raise UsageError("--count must be >= 0")
    if args.retries is not None and args.retries < 0:
        raise UsageError("--retries must be >= 0")


def _run_stream(client, args, open_stream):
    backoff = None
    if args.retries is not None:
        b = client.backoff
        backoff = Backoff(b.initial_s, b.max_s, b.multiplier, b.jitter, args.retries)
    n = 0
    with open_stream(reconnect=not args.no_reconnect, backoff=backoff,
                     on_reconnect=_say_reconnect(args.command)) as stream:
        for message in stream:
            _print(_json(message))
            n += 1
            if args.count and n >= args.count:
                break
    return EXIT_OK


def _watch(args):
    _check_stream_args(args)
    with _client(args) as client:
        return _run_stream(client, args, lambda **kw: client.stream_target_pose(
            max_rate_hz=args.max_rate_hz, include_sources=args.sources, **kw))


def _tracks(args):
    _check_stream_args(args)
    with _client(args) as client:
        if args.watch:
            return _run_stream(client, args, lambda **kw: client.stream_tracks(
                max_rate_hz=args.max_rate_hz, **kw))
        for track in client.list_tracks().tracks:
            _print(_json(track))
    return EXIT_OK


def _operators(args):
    with _client(args) as client:
        if args.action == "list":
            for op in client.iter_operators(page_size=args.page_size):
                _print(_json(op))
        elif args.action == "create":
            _print(_json(client.create_operator(args.id, args.display_name or args.id)))
        elif args.action == "get":
            _print(_json(client.get_operator(args.id)))
        elif args.action == "delete":
            client.delete_operator(args.id)
        return EXIT_OK


def _ensure_operator(client, id_or_name, display_name):
    try:
        return client.get_operator(id_or_name)
    except errors.NotFound:
        operator_id = id_or_name.split("/", 1)[1] if "/" in id_or_name else id_or_name
        return client.create_operator(operator_id, display_name or operator_id)


def _enroll(args):
    if args.live == bool(args.photos):
        raise UsageError("enroll needs either PHOTO files or --live (not both)")
    photos = [_read_file(p, "photo") for p in args.photos]
    with _client(args, default_timeout_s=60.0) as client:
        _ensure_operator(client, args.id, args.display_name)
        if not args.live:
            _print(_json(client.upload_enrollment_images(args.id, photos)))
            return EXIT_OK
        with client.enroll_operator(args.id, timeout_s=args.enroll_timeout_s) as stream:
            for progress in stream:
                _print(_json(progress))
                if progress.stage == tracker_pb2.EnrollmentProgress.STAGE_DONE:
                    return EXIT_OK
        raise errors.TetherError(grpc.StatusCode.UNKNOWN,
                                 "the enrollment stream ended before STAGE_DONE", "EnrollOperator")


def _identify(args):
    image = _read_file(args.photo, "photo")
    with _client(args, default_timeout_s=60.0) as client:
        _print(_json(client.identify_image(image)))
    return EXIT_OK


def _status(args):
    with _client(args) as client:
        _print(_json(client.system_status()))
    return EXIT_OK


_COMMANDS = {"watch": _watch, "tracks": _tracks, "operators": _operators, "enroll": _enroll,
             "identify": _identify, "status": _status}


def _one_line(text):
    return " ".join(str(text).split())


def _fail(code, message, status):
    print(f"error: {code}: {_one_line(message)}", file=sys.stderr, flush=True)
    return status


def main(argv=None):
    try:
        parser = build_parser()
        args, extra = parser.parse_known_args(argv)
        # "enroll ID --display-name X a.jpg": photos after an option.
        if extra and args.command == "enroll" and not any(e.startswith("-") for e in extra):
            args.photos += extra
        elif extra:
            parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return _COMMANDS[args.command](args)
    except UsageError as e:
        return _fail("USAGE", e, EXIT_USAGE)
    except errors.TetherError as e:
        return _fail(e.code.name, e.message, EXIT_RPC)
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader went away (e.g. `| head`): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_RPC
