"""Minimal command line: python3 -m tether_client {watch,status} [--target HOST:PORT]

    watch   print target poses as JSON lines (--count N, --max-rate-hz X, --sources)
    status  print GetSystemStatus as JSON
"""

import argparse
import json
import sys

from google.protobuf import json_format

from .client import TetherClient
from .errors import TetherError


def _json(message):
    return json.dumps(json_format.MessageToDict(message, preserving_proto_field_name=True),
                      separators=(",", ":"))


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python3 -m tether_client", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    watch = sub.add_parser("watch", help="print target poses as JSON lines")
    watch.add_argument("--count", type=int, default=0, help="stop after N poses (0 = forever)")
    watch.add_argument("--max-rate-hz", type=float, default=0.0)
    watch.add_argument("--sources", action="store_true", help="include per-sensor estimates")
    status = sub.add_parser("status", help="print the system status as JSON")
    for p in (watch, status):
        p.add_argument("--target", default="127.0.0.1:50051", help="HOST:PORT of tetherd")
        p.add_argument("--timeout-s", type=float, default=5.0)
    args = parser.parse_args(argv)

    try:
        with TetherClient(args.target, timeout_s=args.timeout_s) as client:
            if args.command == "status":
                print(_json(client.system_status()))
                return 0
            n = 0
            with client.stream_target_pose(max_rate_hz=args.max_rate_hz,
                                           include_sources=args.sources) as stream:
                for pose in stream:
                    print(_json(pose), flush=True)
                    n += 1
                    if args.count and n >= args.count:
                        break
            return 0
    except TetherError as e:
        print(f"tether_client: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
