#!/usr/bin/python3
"""How the load runs' p99 follows the CPU that one pose costs.

    /usr/bin/python3 tools/loadgen/cpu_per_pose.py RESULTS.json [...] [--target_ms T]

Reads tether_loadgen --json results (one object, or the list load_targets.py
--json writes) and groups the runs by configuration: readers, connections,
transport, reader API. For each run, both processes' CPU per pose (server
plus load generator, over the poses each reader got) divided by the CPUs they
shared is the time the machine needs for one pose's work; with every reader
on this machine, the last reader of a pose cannot have it sooner. Per group
it prints that time against the p99 measurement_time -> receipt: their range,
the ratio p99 / time, the correlation and the least-squares line, and where
the line reaches the target p99 (--target_ms; by default the issue's, 2 ms up
to 100 readers and 20 ms above). Runs with stalled subscribers, gaps or a reader
below 99 % of the mean rate are left out (their CPU is not only the readers'),
and so are runs that pinned the two processes apart (they share no CPU).
docs/performance.md ("The p99 follows the CPU per pose") holds the figures.
"""

import argparse
import json
import statistics
import sys


def cpu_count(cpus_allowed):
    """The number of CPUs in a Cpus_allowed_list such as '0-1' or '0,2-3'."""
    n = 0
    for part in cpus_allowed.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        n += (int(hi) - int(lo) + 1) if hi else 1
    return n


def machine_ms_per_pose(run):
    """Both processes' CPU per pose [ms] over the CPUs they shared, or None."""
    rate = run["rate_hz"]["mean"]
    server = run["server"]["cpu_pct_mean"]
    if not rate or server is None:
        return None
    cpus = cpu_count(run.get("cpus_allowed") or "") or 1
    return (server + run["loadgen_cpu_pct_mean"]) / 100.0 / rate * 1000.0 / cpus


def usable(run):
    """Whether a run's CPU is the readers' and the server's only."""
    return (isinstance(run, dict) and "loadgen_cpu_pct_mean" in run and
            "latency_measurement_ms" in run and
            run.get("stalled", 0) == 0 and run["gaps"] == 0 and
            run.get("cpus_allowed") == run.get("server_cpus_allowed") and
            run["rate_hz"]["mean"] > 0 and
            run["rate_hz"]["min"] >= 0.99 * run["rate_hz"]["mean"] and
            run["latency_measurement_ms"]["p99"] is not None and
            machine_ms_per_pose(run) is not None)


def group_key(run):
    transport = "unix" if run["target"].startswith("unix:") else "tcp"
    return (run["subscribers"], run["connections"], transport, run["reader_api"])


def load(paths):
    """Every usable run in the files, each once (a run is its server's pid and p99)."""
    runs, seen = [], set()
    for path in paths:
        try:
            with open(path) as f:
                data = json.load(f)
        except (OSError, ValueError) as e:
            raise SystemExit(f"cpu_per_pose: {path}: {e}")
        for run in data if isinstance(data, list) else [data]:
            if not usable(run):
                continue
            key = (run["server"].get("pid"), run["latency_measurement_ms"]["p99"])
            if key in seen:
                continue
            seen.add(key)
            runs.append(run)
    return runs


def target_for(readers, target_ms):
    """The p99 target for that many readers: --target_ms, or the issue's."""
    if target_ms is not None:
        return target_ms
    return 2.0 if readers <= 100 else 20.0


def summarise(runs, target_ms=None):
    """Per configuration: n, ranges, ratio, correlation, the line and its crossing."""
    groups = {}
    for run in runs:
        groups.setdefault(group_key(run), []).append(run)
    out = []
    for key in sorted(groups):
        xs = [machine_ms_per_pose(r) for r in groups[key]]
        ys = [r["latency_measurement_ms"]["p99"] for r in groups[key]]
        ratios = [y / x for x, y in zip(xs, ys)]
        row = {"readers": key[0], "connections": key[1], "transport": key[2],
               "reader_api": key[3], "n": len(xs), "machine_ms": (min(xs), max(xs)),
               "p99_ms": (min(ys), max(ys)), "ratio_median": statistics.median(ratios),
               "ratio": (min(ratios), max(ratios)), "correlation": None, "line": None,
               "target_ms": target_for(key[0], target_ms), "at_target_ms": None}
        if len(xs) >= 3 and len(set(xs)) > 1 and len(set(ys)) > 1:
            row["correlation"] = statistics.correlation(xs, ys)
            fit = statistics.linear_regression(xs, ys)
            row["line"] = (fit.intercept, fit.slope)
            if fit.slope > 0:
                row["at_target_ms"] = (row["target_ms"] - fit.intercept) / fit.slope
        out.append(row)
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("results", nargs="+", help="tether_loadgen or load_targets.py JSON files")
    p.add_argument("--target_ms", type=float, default=None,
                   help="the p99 at which to read the fitted line (default: 2 ms up to 100 "
                   "readers, 20 ms above)")
    args = p.parse_args(argv)
    runs = load(args.results)
    if not runs:
        print("cpu_per_pose: no usable run (each needs no stalled subscribers and no gaps)",
              file=sys.stderr)
        return 1
    print("| readers | connections | transport | readers' API | runs | CPU per pose / CPUs [ms] "
          "| p99 [ms] | p99 / (CPU per pose / CPUs), median (range) | correlation "
          "| least squares p99 = a + b x | x where the line meets the target [ms] |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    f = lambda x, d=2: "-" if x is None else f"{x:.{d}f}"  # noqa: E731
    for r in summarise(runs, args.target_ms):
        line = "-" if r["line"] is None else f"{r['line'][0]:+.2f} + {r['line'][1]:.2f} x"
        print(f"| {r['readers']} | {r['connections']} | {r['transport']} | {r['reader_api']} "
              f"| {r['n']} | {f(r['machine_ms'][0])}-{f(r['machine_ms'][1])} "
              f"| {f(r['p99_ms'][0])}-{f(r['p99_ms'][1])} "
              f"| {f(r['ratio_median'])} ({f(r['ratio'][0])}-{f(r['ratio'][1])}) "
              f"| {f(r['correlation'])} | {line} "
              f"| {f(r['at_target_ms'])} (p99 {r['target_ms']:g}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
