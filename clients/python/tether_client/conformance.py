"""Conformance runner: runs the shared cases (clients/conformance/cases.json)
through TetherClient's public API against a running tetherd.

    python3 -m tether_client.conformance --target HOST:PORT --cases FILE [--assets DIR]

Prints one line per case, "PASS <name>", "FAIL <name>: <reason>" or
"SKIP <name>: <reason>", and exits 1 if any case failed (2 for usage errors).
The case format is described in clients/conformance/README.md.
"""

import argparse
import base64
import json
import math
import os
import secrets
import sys

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message

from . import errors
from .client import TetherClient

_HERE = os.path.dirname(os.path.abspath(__file__))
_SOURCE_DIR = os.path.normpath(os.path.join(_HERE, "..", "..", ".."))

# Without deadline_s, a stream still gives up after this long (a case must end).
STREAM_SAFETY_DEADLINE_S = 30.0
# Unary calls: perception on photos is slow on small machines.
UNARY_DEADLINE_S = 60.0


class CaseFailed(Exception):
    pass


class CaseSkipped(Exception):
    pass


def default_assets_dir():
    return (os.environ.get("TETHER_ASSETS_DIR") or os.environ.get("TETHER_DEFAULT_ASSETS_DIR")
            or os.path.join(_SOURCE_DIR, "..", "shared", "assets"))


def substitute(value, run):
    """Replaces ${run} in every string of a JSON value."""
    if isinstance(value, str):
        return value.replace("${run}", run)
    if isinstance(value, list):
        return [substitute(v, run) for v in value]
    if isinstance(value, dict):
        return {k: substitute(v, run) for k, v in value.items()}
    return value


def _one_line(text):
    return " ".join(str(text).split())


# ---------------------------------------------------------------- operations


class Runner:
    def __init__(self, client, assets_dir):
        self.client = client
        self.assets_dir = assets_dir

    def asset(self, rel):
        path = os.path.join(self.assets_dir, rel)
        if not os.path.isfile(path):
            raise CaseSkipped(f"asset {path} is absent (set TETHER_ASSETS_DIR or --assets to the "
                              "shared assets)")
        with open(path, "rb") as f:
            return f.read()

    def image(self, args):
        if "image_base64" in args:
            return base64.b64decode(args.pop("image_base64"))
        if "image_asset" in args:
            return self.asset(args.pop("image_asset"))
        raise CaseFailed("identify_image needs image_base64 or image_asset")

    def images(self, args):
        return [self.asset(rel) for rel in args.pop("image_assets", [])]

    def call(self, op, args):
        """Runs one operation; returns its response (a message, or a list of
        messages for list_operators and streams)."""
        args = dict(args)
        deadline = args.pop("deadline_s", None)
        c = self.client
        unary = {"timeout_s": deadline if deadline is not None else UNARY_DEADLINE_S}
        if op == "system_status":
            result = lambda: c.system_status(**unary)  # noqa: E731
        elif op == "list_operators":
            page_size = args.pop("page_size", 0)
            result = lambda: c.list_operators(page_size, **unary)  # noqa: E731
        elif op == "create_operator":
            operator_id, display_name = args.pop("operator_id"), args.pop("display_name")
            result = lambda: c.create_operator(operator_id, display_name, **unary)  # noqa: E731
        elif op in ("get_operator", "delete_operator"):
            name = args.pop("name")
            method = getattr(c, op)
            result = lambda: method(name=name, **unary)  # noqa: E731
        elif op == "set_target":
            operator = args.pop("operator")
            result = lambda: c.set_target(operator=operator, **unary)  # noqa: E731
        elif op == "get_target":
            result = lambda: c.get_target(**unary)  # noqa: E731
        elif op == "clear_target":
            result = lambda: c.clear_target(**unary)  # noqa: E731
        elif op == "list_tracks":
            result = lambda: c.list_tracks(**unary)  # noqa: E731
        elif op == "watch_target_pose":
            count = args.pop("count", 1)
            rate, sources = args.pop("max_rate_hz", 0), args.pop("include_sources", False)
            timeout = deadline if deadline is not None else STREAM_SAFETY_DEADLINE_S

            def result():
                poses = []
                with c.stream_target_pose(max_rate_hz=rate, include_sources=sources,
                                          timeout_s=timeout) as stream:
                    for pose in stream:
                        poses.append(pose)
                        if len(poses) >= count:
                            break
                return poses
        elif op == "identify_image":
            image = self.image(args)
            result = lambda: c.identify_image(image, **unary)  # noqa: E731
        elif op == "upload_enrollment_images":
            name, images = args.pop("name"), self.images(args)
            result = lambda: c.upload_enrollment_images(name=name, images=images,  # noqa: E731
                                                        **unary)
        else:
            raise CaseFailed(f"unknown op {op!r}")
        if args:
            raise CaseFailed(f"{op}: unknown args {sorted(args)}")
        return result()


# ---------------------------------------------------------------- expectations


def _field(message, path):
    """(value, descriptor) of a dotted field path on a message."""
    value, descriptor = message, None
    for part in path.split("."):
        if not isinstance(value, Message):
            raise CaseFailed(f"field {path!r}: {part!r} is not inside a message")
        descriptor = value.DESCRIPTOR.fields_by_name.get(part)
        if descriptor is None:
            raise CaseFailed(f"field {path!r}: {value.DESCRIPTOR.full_name} has no {part!r}")
        value = getattr(value, part)
    return value, descriptor


def _equal(actual, descriptor, expected):
    if descriptor is not None and descriptor.type == FieldDescriptor.TYPE_ENUM \
            and isinstance(expected, str):
        value = descriptor.enum_type.values_by_number.get(actual)
        return value is not None and value.name == expected
    if isinstance(actual, Message):
        if not isinstance(expected, dict):
            return False
        for key, want in expected.items():
            value, d = _field(actual, key)
            if not _equal(value, d, want):
                return False
        return True
    if isinstance(expected, bool) or isinstance(actual, bool):
        return isinstance(actual, bool) and isinstance(expected, bool) and actual == expected
    if isinstance(expected, (int, float)) and isinstance(actual, (int, float)):
        return math.isclose(actual, expected, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(expected, str) and isinstance(actual, int) and expected.lstrip("-").isdigit():
        return actual == int(expected)  # 64-bit integers as JSON strings
    return actual == expected


def _shown(value, descriptor):
    if descriptor is not None and descriptor.type == FieldDescriptor.TYPE_ENUM:
        v = descriptor.enum_type.values_by_number.get(value)
        return v.name if v else str(value)
    if isinstance(value, Message):
        return "{" + _one_line(value) + "}"
    return repr(value)


def _check_fields(message, fields, where=""):
    if not isinstance(message, Message):
        raise CaseFailed(f"fields: the response is not one message{where}")
    for path, want in fields.items():
        value, descriptor = _field(message, path)
        if not _equal(value, descriptor, want):
            raise CaseFailed(f"{path} = {_shown(value, descriptor)}, want {want!r}{where}")


def _messages(response, key):
    if not isinstance(response, list):
        raise CaseFailed(f"{key}: the operation is not a stream")
    return response


def check_ok(response, expect):
    """Raises CaseFailed unless the response meets every expectation."""
    for key, want in expect.items():
        if key == "ok":
            if want is not True:
                raise CaseFailed(f"ok: {want!r} (use error: CODE for failures)")
        elif key == "fields":
            _check_fields(response, want)
        elif key == "fields_every":
            for i, m in enumerate(_messages(response, key)):
                _check_fields(m, want, f" (message {i})")
        elif key == "contains_operator":
            if not isinstance(response, list):
                raise CaseFailed("contains_operator: not a list of operators")
            names = [op.name for op in response]
            if want not in names:
                raise CaseFailed(f"{want} not among the {len(names)} operators {names[:10]}")
        elif key == "min_tracks":
            if len(response.tracks) < want:
                raise CaseFailed(f"{len(response.tracks)} tracks, want at least {want}")
        elif key == "min_faces":
            faces = sum(1 for p in response.people if p.is_face)
            if faces < want:
                raise CaseFailed(f"{faces} faces, want at least {want}")
        elif key == "min_face_templates":
            if response.face_templates < want:
                raise CaseFailed(f"{response.face_templates} face templates, want at least "
                                 f"{want}")
        elif key == "min_messages":
            n = len(_messages(response, key))
            if n < want:
                raise CaseFailed(f"{n} messages, want at least {want}")
        elif key == "increasing":
            values = [_field(m, want)[0] for m in _messages(response, key)]
            for i in range(1, len(values)):
                if not values[i] > values[i - 1]:
                    raise CaseFailed(f"{want} not strictly increasing: {values[i - 1]} then "
                                     f"{values[i]} (messages {i - 1}, {i})")
        elif key == "min_sequence_step":
            seqs = [m.sequence for m in _messages(response, key)]
            steps = [b - a for a, b in zip(seqs, seqs[1:])]
            if not steps or max(steps) < want:
                raise CaseFailed(f"sequence steps {steps}, want one of at least {want}")
        elif key == "covariance_positive_definite":
            if want:
                # A pose without a position (searching, lost) has no covariance.
                messages = _messages(response, key)
                positioned = [(i, m) for i, m in enumerate(messages) if m.HasField("position_m")]
                if not positioned:
                    raise CaseFailed(f"none of the {len(messages)} messages has a position")
                for i, m in positioned:
                    c = m.position_covariance_m2
                    if not (c.xx > 0 and c.yy > 0 and c.xx * c.yy - c.xy * c.xy > 0):
                        raise CaseFailed(f"position_covariance_m2 of message {i} is not positive "
                                         f"definite: xx={c.xx} xy={c.xy} yy={c.yy}")
        elif key in ("error", "message_starts_with"):
            pass
        else:
            raise CaseFailed(f"unknown expectation {key!r}")


def check_error(error, expect):
    want = expect["error"]
    if error.code.name != want:
        raise CaseFailed(f"failed with {error.code.name}: {_one_line(error.message)}; want {want}")
    cls = errors.error_class(want)
    if not isinstance(error, cls):
        raise CaseFailed(f"{want} surfaced as {type(error).__name__}, want {cls.__name__}")
    prefix = expect.get("message_starts_with")
    if prefix is not None and not error.message.startswith(prefix):
        raise CaseFailed(f"message {error.message!r} does not start with {prefix!r}")
    unknown = set(expect) - {"error", "message_starts_with"}
    if unknown:
        raise CaseFailed(f"expectations {sorted(unknown)} do not apply to an error")


def run_case(runner, case, run):
    """("PASS"|"FAIL"|"SKIP", reason or None)."""
    case = substitute(case, run)
    steps = case.get("steps", [])
    if not steps:
        return "FAIL", "no steps"
    if case.get("requires_assets") and not os.path.isdir(runner.assets_dir):
        return "SKIP", (f"the shared assets are absent ({runner.assets_dir}; set "
                        "TETHER_ASSETS_DIR or --assets)")
    for i, step in enumerate(steps):
        op = step.get("op", "?")
        expect = step.get("expect", {"ok": True})
        where = f"step {i} ({op})"
        try:
            try:
                response = runner.call(op, step.get("args", {}))
            except errors.TetherError as e:
                if "error" not in expect:
                    raise CaseFailed(f"failed with {e.code.name}: {_one_line(e.message)}") \
                        from None
                check_error(e, expect)
                continue
            if "error" in expect:
                raise CaseFailed(f"succeeded, want {expect['error']}")
            check_ok(response, expect)
        except CaseFailed as e:
            return "FAIL", f"{where}: {_one_line(e)}"
        except CaseSkipped as e:
            return "SKIP", f"{where}: {_one_line(e)}"
        except Exception as e:  # noqa: BLE001 - a runner bug must not hide the other cases
            return "FAIL", f"{where}: runner error {type(e).__name__}: {_one_line(e)}"
    return "PASS", None


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m tether_client.conformance",
                                     description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--target", required=True, metavar="HOST:PORT")
    parser.add_argument("--cases", required=True, metavar="FILE")
    parser.add_argument("--assets", default=None, metavar="DIR",
                        help="the shared assets (default: $TETHER_ASSETS_DIR, "
                             "$TETHER_DEFAULT_ASSETS_DIR, or ../shared/assets)")
    parser.add_argument("--only", action="append", metavar="NAME", help="run only this case")
    args = parser.parse_args(argv)
    try:
        with open(args.cases) as f:
            cases = json.load(f)["cases"]
    except (OSError, ValueError, KeyError) as e:
        print(f"error: USAGE: cannot read the cases from {args.cases}: {e}", file=sys.stderr)
        return 2
    run = "py" + secrets.token_hex(4)
    assets = args.assets or default_assets_dir()
    failed = 0
    with TetherClient(args.target, timeout_s=UNARY_DEADLINE_S) as client:
        runner = Runner(client, assets)
        for case in cases:
            name = case.get("name", "?")
            if args.only and name not in args.only:
                continue
            verdict, reason = run_case(runner, case, run)
            print(f"{verdict} {name}" + (f": {reason}" if reason else ""), flush=True)
            failed += verdict == "FAIL"
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
