#!/usr/bin/python3
"""Runs every client's conformance runner against one tetherd.

    run_conformance.py --cases cases.json \\
        --runner "python=/usr/bin/python3 -m tether_client.conformance" \\
        --runner "typescript=node /path/conformance.js" [--assets DIR]

Starts ONE tetherd ($TETHERD, or --tetherd; working directory
$TETHER_SOURCE_DIR, or --source-dir, default the source tree) on the built-in
simulator on a free port, waits for its "serving" line, then runs each runner
in turn with "--target ADDR --cases FILE --assets DIR" appended. Every line a
runner prints is echoed prefixed with its language. A runner fails when it
exits non-zero, prints a FAIL line, or lacks a PASS or SKIP line for some
case of the file; the driver exits 1 if any runner failed (or tetherd died),
0 otherwise, after a summary.
"""

import argparse
import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE_DIR = os.path.normpath(os.path.join(HERE, "..", ".."))
START_TIMEOUT_S = 30.0
LINE = re.compile(r"^(PASS|FAIL|SKIP) (\S+)(?:: (.*))?$")


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Tetherd:
    def __init__(self, binary, cwd, log_path):
        self.binary = binary
        self.cwd = cwd
        self.log_path = log_path
        self.proc = None
        self.address = None
        self.lines = []
        self._serving = threading.Event()

    def start(self, attempts=3):
        for _ in range(attempts):
            self.address = f"127.0.0.1:{free_port()}"
            self.lines = []
            self._serving.clear()
            self._log = open(self.log_path, "wb")
            self.proc = subprocess.Popen([self.binary, "--listen", self.address],
                                         cwd=self.cwd, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.PIPE, stderr=self._log)
            reader = threading.Thread(target=self._read, daemon=True)
            reader.start()
            deadline = time.monotonic() + START_TIMEOUT_S
            while time.monotonic() < deadline and not self._serving.is_set():
                if self.proc.poll() is not None:
                    reader.join(2)
                    break
                self._serving.wait(0.05)
            if self._serving.is_set():
                return True
            self.stop()
            if "cannot serve" not in self.logs():  # not a lost race for the port
                return False
        return False

    def _read(self):
        for raw in self.proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            self.lines.append(line)
            if "serving" in line:
                self._serving.set()

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def logs(self):
        text = "\n".join(self.lines)
        try:
            with open(self.log_path, "rb") as f:
                text += "\n" + f.read().decode(errors="replace")[-8000:]
        except OSError:
            pass
        return text

    def stop(self):
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self._log.close()
        return self.proc.returncode


def parse_runner(spec):
    lang, sep, command = spec.partition("=")
    if not sep or not lang.strip() or not command.strip():
        raise argparse.ArgumentTypeError(f"--runner wants LANG=COMMAND, got {spec!r}")
    return lang.strip(), command.strip()


def run_runner(lang, command, tetherd, cases_file, assets, case_names, timeout_s):
    """Runs one runner; returns a list of problems (empty: it passed)."""
    argv = shlex.split(command) + ["--target", tetherd.address, "--cases", cases_file,
                                   "--assets", assets]
    prefix = f"[{lang}]"
    print(f"{prefix} $ {' '.join(shlex.quote(a) for a in argv)}", flush=True)
    verdicts = {}
    problems = []
    try:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
    except OSError as e:
        return [f"cannot start: {e}"]
    timer = threading.Timer(timeout_s, proc.kill)
    timer.start()
    try:
        for raw in proc.stdout:
            line = raw.decode(errors="replace").rstrip("\n")
            print(f"{prefix} {line}", flush=True)
            m = LINE.match(line)
            if m:
                verdicts.setdefault(m.group(2), []).append(m.group(1))
        rc = proc.wait()
    finally:
        timer.cancel()
        proc.stdout.close()
    if rc != 0:
        problems.append(f"exited with {rc}" + (f" (killed after {timeout_s:.0f} s)"
                                                if rc == -signal.SIGKILL else ""))
    missing = []
    for name in case_names:
        got = verdicts.get(name, [])
        if "FAIL" in got:
            problems.append(f"FAIL {name}")
        elif not got:
            missing.append(name)
        elif len(got) > 1:
            problems.append(f"{len(got)} lines for {name}")
    if missing:
        problems.append(f"no PASS/SKIP line for {len(missing)} of {len(case_names)} cases: "
                        + ", ".join(missing))
    unknown = sorted(set(verdicts) - set(case_names))
    if unknown:
        problems.append(f"lines for cases not in the file: {', '.join(unknown)}")
    if not tetherd.alive():
        problems.append("tetherd died during this runner")
    return problems


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", default=os.path.join(HERE, "cases.json"), metavar="FILE")
    parser.add_argument("--runner", action="append", type=parse_runner, default=[],
                        metavar="LANG=COMMAND", help="a runner command (repeatable)")
    parser.add_argument("--assets", default=None, metavar="DIR",
                        help="shared assets (default $TETHER_ASSETS_DIR, "
                             "$TETHER_DEFAULT_ASSETS_DIR, or ../shared/assets)")
    parser.add_argument("--tetherd", default=os.environ.get("TETHERD"),
                        help="the tetherd binary (default $TETHERD)")
    parser.add_argument("--source-dir", default=os.environ.get("TETHER_SOURCE_DIR") or SOURCE_DIR,
                        help="tetherd's working directory (default $TETHER_SOURCE_DIR or the "
                             "source tree)")
    parser.add_argument("--runner-timeout-s", type=float, default=300.0)
    args = parser.parse_args(argv)

    if not args.runner:
        parser.error("give at least one --runner LANG=COMMAND")
    if not args.tetherd or not os.path.isfile(args.tetherd):
        print(f"error: tetherd not found ({args.tetherd!r}): set TETHERD or --tetherd",
              file=sys.stderr)
        return 2
    try:
        with open(args.cases) as f:
            case_names = [c["name"] for c in json.load(f)["cases"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"error: cannot read the cases from {args.cases}: {e}", file=sys.stderr)
        return 2
    if len(set(case_names)) != len(case_names):
        print(f"error: duplicate case names in {args.cases}", file=sys.stderr)
        return 2
    cases_file = os.path.abspath(args.cases)
    assets = os.path.abspath(args.assets or os.environ.get("TETHER_ASSETS_DIR")
                             or os.environ.get("TETHER_DEFAULT_ASSETS_DIR")
                             or os.path.join(SOURCE_DIR, "..", "shared", "assets"))
    if not os.path.isdir(assets):
        print(f"note: the shared assets are absent ({assets}): cases that need them skip",
              flush=True)

    log_path = os.path.join(os.environ.get("TMPDIR", "/tmp"),
                            f"tether-conformance-{os.getpid()}.tetherd.log")
    tetherd = Tetherd(args.tetherd, args.source_dir, log_path)
    if not tetherd.start():
        print("error: tetherd did not start serving:\n" + tetherd.logs(), file=sys.stderr)
        return 1
    print(f"tetherd serving on {tetherd.address}: {len(case_names)} cases, runners "
          + ", ".join(lang for lang, _ in args.runner), flush=True)
    results = {}
    try:
        for lang, command in args.runner:
            results[lang] = run_runner(lang, command, tetherd, cases_file, assets, case_names,
                                       args.runner_timeout_s)
            if not tetherd.alive():
                break
    finally:
        alive = tetherd.alive()
        rc = tetherd.stop()
    failed = False
    print("summary:")
    for lang, _ in args.runner:
        problems = results.get(lang)
        if problems is None:
            print(f"  {lang}: not run (tetherd died)")
            failed = True
        elif problems:
            print(f"  {lang}: FAILED: {'; '.join(problems)}")
            failed = True
        else:
            print(f"  {lang}: ok")
    if not alive:
        print(f"tetherd died (exit {rc}):\n{tetherd.logs()}")
        failed = True
    else:
        try:
            os.remove(log_path)
        except OSError:
            pass
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
