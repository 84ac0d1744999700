#!/usr/bin/python3
"""Runs the load targets of the performance issue (#8) and judges each run.

    /usr/bin/python3 tools/loadgen/load_targets.py [--build build] [--rounds 3]
        [--duration_s 20] [--stalled_duration_s 60] [--markdown FILE] [--json FILE]

Each round starts a fresh tetherd per run (tether_loadgen --spawn_server,
tools/loadgen/sim100hz.yaml: 100 Hz, an instant simulated radio, decisions/0024)
and runs, in this order (the stalled pair's order flips every round):

  100-own      100 readers, each on its own connection, Unix socket
  100-stalled  the same plus 100 stalled subscribers in a frozen process
  100-own-tcp  100 readers on their own TCP loopback connections
  100-shared   100 readers on one connection
  1000-own     1000 readers on their own connections (Unix socket,
               completion-queue readers)
  1000-shared  1000 readers on one connection

After each run on connections of their own (100-own-tcp, 1000-own; for
100-own, before the stalled pair, which stays back to back) it runs
tether_socket_floor with as many connections of the same kind for the same
window: the same fan-out over bare sockets between two processes, no
gRPC, no tetherd (publish -> receipt; --no-floor skips it). It shows what
the machine allowed in those minutes.

It judges the runs against the targets: p99 measurement_time -> receipt <= 2 ms
(100 readers) or <= 20 ms (1000), no gaps, and for each stalled pair (same
window) a p99 change under 20 % and server RSS growth under 50 MB. With each
run it shows both processes' CPU per pose (server plus readers, in ms): the
work the machine's cores share out for one pose, which the 100-reader p99
tracks. The table it prints (and writes with --markdown) is what
docs/performance.md records.
Exit status 0 when every run completed (whatever the verdicts), 1 otherwise.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))

# name -> (readers, extra tether_loadgen arguments, p99 target [ms])
RUNS = {
    "100-own": (100, ["--spawn_listen", "unix"], 2.0),
    "100-stalled": (100, ["--spawn_listen", "unix", "--stalled", "100", "--stalled_frozen"], None),
    "100-own-tcp": (100, ["--spawn_listen", "tcp"], 2.0),
    "100-shared": (100, ["--spawn_listen", "unix", "--channels", "1"], 2.0),
    "1000-own": (1000, ["--spawn_listen", "unix", "--reader_api", "cq"], 20.0),
    "1000-shared": (1000, ["--spawn_listen", "unix", "--channels", "1"], 20.0),
}
# name -> tether_socket_floor --transport, for the runs on their own connections
FLOOR_TRANSPORT = {"100-own": "unix", "100-own-tcp": "tcp", "1000-own": "unix"}
STALLED_P99_CHANGE = 0.20
STALLED_RSS_GROWTH_MB = 50.0


def run_one(args, name, duration_s, scale):
    readers, extra, _ = RUNS[name]
    readers = max(1, int(round(readers * scale)))
    extra = list(extra)
    if "--stalled" in extra:
        i = extra.index("--stalled") + 1
        extra[i] = str(max(1, int(round(int(extra[i]) * scale))))
    loadgen = args.loadgen or os.path.join(args.build, "tools", "loadgen", "tether_loadgen")
    tetherd = args.tetherd or os.path.join(args.build, "server", "main", "tetherd")
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    cmd = [loadgen, "--spawn_server", tetherd, "--spawn_config", args.config,
           "--subscribers", str(readers), "--warmup_s", str(args.warmup_s),
           "--duration_s", str(duration_s), "--json", out] + extra
    started = time.strftime("%H:%M:%S", time.gmtime())
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    result = None
    if proc.returncode == 0:
        try:
            with open(out) as f:
                result = json.load(f)
        except (OSError, ValueError) as e:
            print(f"load_targets: {name}: cannot read {out}: {e}", file=sys.stderr)
    os.unlink(out)
    if result is None:
        print(f"load_targets: {name} failed (exit {proc.returncode}):\n{proc.stdout}",
              file=sys.stderr)
        return None
    result["name"] = name
    result["started_utc"] = started
    result["window_s"] = duration_s
    return result


def run_floor(args, name, duration_s, scale):
    """tether_socket_floor for run `name`'s connections: its JSON, or None."""
    readers = max(1, int(round(RUNS[name][0] * scale)))
    floor = args.socket_floor or os.path.join(args.build, "tools", "loadgen",
                                              "tether_socket_floor")
    cmd = [floor, "--connections", str(readers), "--transport", FLOOR_TRANSPORT[name],
           "--warmup_s", str(min(args.warmup_s, 1.0)), "--duration_s", str(duration_s),
           "--json", "-"]
    proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True)
    if proc.returncode == 0:
        for line in proc.stdout.splitlines():
            if line.startswith("{"):
                try:
                    return json.loads(line)
                except ValueError:
                    break
    print(f"load_targets: the socket floor for {name} failed (exit {proc.returncode}):\n"
          f"{proc.stdout}", file=sys.stderr)
    return None


def print_floor(r, name, floor):
    if floor is not None:
        print(f"round {r + 1} {name:12s} socket floor p99 [ms] (CPU [%]) {floor_cell(floor)}",
              flush=True)


def judge(run, target_ms):
    """The verdict of one run against its p99 and gap targets."""
    p99 = run["latency_measurement_ms"]["p99"]
    ok = (p99 is not None and p99 <= target_ms and run["gaps"] == 0 and
          run["streams_failed"] == 0 and run["readers_without_poses"] == 0)
    return ok


def cpu_per_pose_ms(run):
    """Both processes' CPU per pose [ms]: server plus load generator, over the
    poses each reader got. On one machine the readers share the server's cores,
    so a pose's fan-out is done when that much work is; 'The p99 is the cores'
    work per pose' in docs/performance.md compares the two."""
    rate = run["rate_hz"]["mean"]
    if not rate or run["server"]["cpu_pct_mean"] is None:
        return None
    return (run["server"]["cpu_pct_mean"] + run["loadgen_cpu_pct_mean"]) / 100.0 * 1000.0 / rate


def fmt(x, digits=3):
    return "-" if x is None else f"{x:.{digits}f}"


def floor_cell(floor):
    """The socket floor's p99 and its two processes' CPU, or '-'."""
    if floor is None:
        return "-"
    cpu = floor["writer_cpu_percent"] + floor["reader_cpu_percent"]
    return f"{fmt(floor['latency_ms']['p99'])} ({fmt(cpu, 1)})"


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--build", default=os.path.join(ROOT, "build"), help="CMake build tree")
    p.add_argument("--loadgen", default="", help="tether_loadgen binary (default: in --build)")
    p.add_argument("--tetherd", default="", help="tetherd binary (default: in --build)")
    p.add_argument("--socket_floor", default="",
                   help="tether_socket_floor binary (default: in --build)")
    p.add_argument("--floor", default=True, action=argparse.BooleanOptionalAction,
                   help="after each run on own connections, the bare-socket floor")
    p.add_argument("--config", default=os.path.join(HERE, "sim100hz.yaml"),
                   help="tetherd --config for every run")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--duration_s", type=float, default=20.0, help="window of the other runs")
    p.add_argument("--stalled_duration_s", type=float, default=60.0,
                   help="window of the stalled pair (the memory target is over 60 s)")
    p.add_argument("--warmup_s", type=float, default=3.0)
    p.add_argument("--scale", type=float, default=1.0,
                   help="multiply every reader and stalled count (a smoke test uses 0.05)")
    p.add_argument("--only", default="", help="comma-separated run names (default: all)")
    p.add_argument("--markdown", default="", help="also write the table to this file")
    p.add_argument("--json", default="", help="also write every run's results to this file")
    args = p.parse_args()

    names = [n for n in RUNS if not args.only or n in args.only.split(",")]
    unknown = [n for n in args.only.split(",") if n and n not in RUNS]
    if unknown:
        p.error(f"--only: unknown run(s) {', '.join(unknown)}; known: {', '.join(RUNS)}")
    if args.rounds < 1:
        p.error("--rounds must be >= 1")

    runs, failures = [], 0
    for r in range(args.rounds):
        order = list(names)
        if r % 2 == 1 and "100-own" in order and "100-stalled" in order:
            a, b = order.index("100-own"), order.index("100-stalled")
            order[a], order[b] = order[b], order[a]
        pair = [n for n in order if n in ("100-own", "100-stalled")]
        pair_floor = None
        for name in order:
            paired = name in ("100-own", "100-stalled") and "100-stalled" in names
            duration = args.stalled_duration_s if paired else args.duration_s
            # The floor of a run comes right after it; for the stalled pair,
            # before the pair, which stays back to back.
            floor = None
            if args.floor and paired and name == pair[0] and "100-own" in pair:
                pair_floor = run_floor(args, "100-own", duration, args.scale)
                failures += pair_floor is None
                print_floor(r, "100-own", pair_floor)
            run = run_one(args, name, duration, args.scale)
            if run is None:
                failures += 1
                continue
            run["round"] = r + 1
            runs.append(run)
            lm = run["latency_measurement_ms"]
            print(f"round {r + 1} {name:12s} {run['started_utc']} p99 {fmt(lm['p99'])} ms, "
                  f"gaps {run['gaps']}, server {fmt(run['server']['cpu_pct_mean'], 1)} %",
                  flush=True)
            if name == "100-own" and paired:
                floor = pair_floor
            elif args.floor and name in FLOOR_TRANSPORT:
                floor = run_floor(args, name, duration, args.scale)
                failures += floor is None
                print_floor(r, name, floor)
            if floor is not None:
                run["socket_floor"] = floor

    lines = [
        "| round | run | UTC | window [s] | readers (+stalled) | rate min [Hz] | gaps | "
        "meas. -> receipt p50 / p99 / max [ms] | publish -> receipt p99 [ms] | "
        "server CPU [%] | CPU per pose, server + readers [ms] | server RSS growth [MB] | "
        "wake-up two CPUs [us] | socket floor p99 [ms] (CPU [%]) | verdict |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    by_round = {}
    for run in runs:
        by_round.setdefault(run["round"], {})[run["name"]] = run
    met = {}
    for run in runs:
        target = RUNS[run["name"]][2]
        lm, srv = run["latency_measurement_ms"], run["server"]
        growth = (None if srv["rss_mb_end"] is None or srv["rss_mb_start"] is None
                  else srv["rss_mb_end"] - srv["rss_mb_start"])
        if target is not None:
            ok = judge(run, target)
            verdict = f"p99 <= {target:g} ms, no gaps: {'met' if ok else 'missed'}"
            met.setdefault(run["name"], []).append(ok)
        else:
            base = by_round[run["round"]].get("100-own")
            if base is None or base["latency_measurement_ms"]["p99"] in (None, 0):
                verdict = "no 100-own run to compare"
            else:
                b99 = base["latency_measurement_ms"]["p99"]
                change = lm["p99"] / b99 - 1.0
                ok = (abs(change) < STALLED_P99_CHANGE and growth is not None and
                      growth < STALLED_RSS_GROWTH_MB and run["gaps"] == 0)
                verdict = (f"others' p99 {change * 100:+.0f} %, RSS {growth:+.1f} MB: "
                           f"{'met' if ok else 'missed'}")
                met.setdefault(run["name"], []).append(ok)
        lines.append(
            f"| {run['round']} | {run['name']} | {run['started_utc']} | {run['window_s']:g} | "
            f"{run['subscribers']}" + (f" (+{run['stalled']})" if run["stalled"] else "") +
            f" | {fmt(run['rate_hz']['min'], 2)} | {run['gaps']} | "
            f"{fmt(lm['p50'])} / {fmt(lm['p99'])} / {fmt(lm['max'])} | "
            f"{fmt(run['latency_publish_ms']['p99'])} | {fmt(srv['cpu_pct_mean'], 1)} | "
            f"{fmt(cpu_per_pose_ms(run), 2)} | {fmt(growth, 1)} | "
            f"{fmt(run['wake_round_trip_us']['two_cpus'], 1)} | "
            f"{floor_cell(run.get('socket_floor'))} | {verdict} |")
    lines.append("")
    cpus = len(os.sched_getaffinity(0))
    for name in names:
        if name in met:
            line = f"* {name}: met in {sum(met[name])} of {len(met[name])} runs"
            # How the p99 compares with the time the machine's cores need for
            # one pose's work (about 1 for 100 readers on their own connections).
            ratios = [r["latency_measurement_ms"]["p99"] / (cpu_per_pose_ms(r) / cpus)
                      for r in runs if r["name"] == name and cpu_per_pose_ms(r)
                      and r["latency_measurement_ms"]["p99"] is not None]
            if ratios:
                line += (f"; p99 / (CPU per pose / {cpus} CPUs) "
                         f"{fmt(min(ratios), 2)}-{fmt(max(ratios), 2)}")
            lines.append(line)
    table = "\n".join(lines) + "\n"
    print()
    print(table, end="")
    if args.markdown:
        with open(args.markdown, "w") as f:
            f.write(table)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(runs, f, indent=1)
    if failures:
        print(f"load_targets: {failures} run(s) failed", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
