#!/usr/bin/python3
"""Splits the rows of `tether evaluate --trace` by state and by the operator's motion.

One coverage per scenario averages phases whose covariance can be wrong in
opposite directions (a person standing out of view, one starting to walk in
view). This groups one estimator's scored outputs by the published state
(tracking, uwb_only, ...) and by the operator's true speed relative to the
robot, from the trace's own truth column, over +-0.1 s around the output:

  still      below 0.05 m/s
  starting   0.05-0.4 m/s and faster than 0.2 s before
  stopping   0.05-0.4 m/s and slower than 0.2 s before
  walking    0.4 m/s or more

and prints per group: the outputs (and their share of the scenario's), the
95 % ellipse coverage (e^T P^-1 e <= 5.991) and mean NEES (2 expected), and
along the line of sight from the robot (radial) and across it (tangential)
the RMS error, the RMS of the claimed sd, and their ratio of mean squares
e^2 / P (1 expected; below 1 the covariance is too wide there). The speed is
relative to the robot (the truth is in R), so in `moving_robot` a standing
person the robot drives past counts as moving.

  tools/evaluation/trace_split.py TRACE.csv [TRACE.csv ...]
      [--estimator tracker_ranges] [--scenario NAME ...] [--pool]
      [--json FILE]

Several traces (one per seed) are pooled per scenario; --pool also pools the
scenarios. Decisions 0018 and 0019 have the figures it gave.
"""

import argparse
import collections
import csv
import json
import math
import sys

CHI2_2_95 = 5.991  # chi-square, 2 dof, 95 %
STILL_MPS = 0.05
WALKING_MPS = 0.4
SPEED_HALF_WINDOW_S = 0.1
TREND_LAG_S = 0.2
MOTIONS = ("still", "starting", "stopping", "walking")


def Speed(rows, i, half_window_s):
    """The truth's speed [m/s] over +-half_window_s around rows[i] (sorted by t)."""
    t = rows[i]["t"]
    lo = i
    while lo > 0 and t - rows[lo - 1]["t"] <= half_window_s:
        lo -= 1
    hi = i
    while hi + 1 < len(rows) and rows[hi + 1]["t"] - t <= half_window_s:
        hi += 1
    dt = rows[hi]["t"] - rows[lo]["t"]
    if dt <= 0.0:
        return 0.0
    return math.hypot(rows[hi]["truth"][0] - rows[lo]["truth"][0],
                      rows[hi]["truth"][1] - rows[lo]["truth"][1]) / dt


def Classify(rows):
    """Sets row["motion"] for rows of one run and one estimator, sorted by t."""
    speeds = [Speed(rows, i, SPEED_HALF_WINDOW_S) for i in range(len(rows))]
    j = 0
    for i, r in enumerate(rows):
        while j + 1 < i and rows[i]["t"] - rows[j + 1]["t"] >= TREND_LAG_S:
            j += 1
        v = speeds[i]
        if v < STILL_MPS:
            r["motion"] = "still"
        elif v >= WALKING_MPS:
            r["motion"] = "walking"
        else:
            earlier = speeds[j] if rows[i]["t"] - rows[j]["t"] >= TREND_LAG_S else v
            r["motion"] = "starting" if v >= earlier else "stopping"


def RadialTangential(row):
    """(e_r, e_t, P_rr, P_tt) along and across the line of sight from R's origin."""
    x, y = row["truth"]
    d = math.hypot(x, y)
    ux, uy = (x / d, y / d) if d > 0.0 else (1.0, 0.0)
    tx, ty = -uy, ux
    ex, ey = row["error"]
    pxx, pxy, pyy = row["P"]

    def quad(ax, ay, bx, by):
        return ax * (pxx * bx + pxy * by) + ay * (pxy * bx + pyy * by)

    return (ex * ux + ey * uy, ex * tx + ey * ty, quad(ux, uy, ux, uy), quad(tx, ty, tx, ty))


def Summarise(rows, total):
    n = len(rows)
    rt = [RadialTangential(r) for r in rows]
    mean = lambda values: sum(values) / len(values)
    er2 = mean([a[0] ** 2 for a in rt])
    et2 = mean([a[1] ** 2 for a in rt])
    prr = mean([a[2] for a in rt])
    ptt = mean([a[3] for a in rt])
    return {
        "n": n,
        "share": n / total if total else float("nan"),
        "coverage95": sum(1 for r in rows if r["nees"] <= CHI2_2_95) / n,
        "nees_mean": mean([r["nees"] for r in rows]),
        "radial_rms_error_m": math.sqrt(er2),
        "radial_rms_sd_m": math.sqrt(prr),
        "radial_e2_over_p": er2 / prr if prr > 0.0 else float("nan"),
        "tangential_rms_error_m": math.sqrt(et2),
        "tangential_rms_sd_m": math.sqrt(ptt),
        "tangential_e2_over_p": et2 / ptt if ptt > 0.0 else float("nan"),
    }


def Row(scenario, state, motion, s):
    return (f"{scenario:14s} {state:12s} {motion:9s} {s['n']:6d} {s['share']:6.3f} "
            f"{s['coverage95']:6.3f} {s['nees_mean']:6.2f}  "
            f"{s['radial_e2_over_p']:8.2f} {s['tangential_e2_over_p']:5.2f}  "
            f"{s['radial_rms_error_m']:9.3f} / {s['radial_rms_sd_m']:.3f}  "
            f"{s['tangential_rms_error_m']:5.3f} / {s['tangential_rms_sd_m']:.3f}")


def Load(paths, estimator, scenarios):
    """scenario -> rows of the estimator, each run classified on its own."""
    out = collections.defaultdict(list)
    for path in paths:
        runs = collections.defaultdict(list)
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            missing = {"scenario", "estimator", "t_s", "state", "truth_x_m", "truth_y_m",
                       "error_x_m", "error_y_m", "p_xx", "p_xy", "p_yy", "nees"} - set(
                           reader.fieldnames or [])
            if missing:
                raise ValueError(f"{path}: not a `tether evaluate --trace` file "
                                 f"(no column {', '.join(sorted(missing))})")
            for line, r in enumerate(reader, start=2):
                if r["estimator"] != estimator or (scenarios and r["scenario"] not in scenarios):
                    continue
                try:
                    row = {
                        "t": float(r["t_s"]),
                        "state": r["state"],
                        "truth": (float(r["truth_x_m"]), float(r["truth_y_m"])),
                        "error": (float(r["error_x_m"]), float(r["error_y_m"])),
                        "P": (float(r["p_xx"]), float(r["p_xy"]), float(r["p_yy"])),
                        "nees": float(r["nees"]),
                    }
                except ValueError as e:
                    raise ValueError(f"{path}:{line}: {e}") from None
                if not all(math.isfinite(v) for v in (row["nees"], *row["P"], *row["error"])):
                    continue  # a covariance that would not invert: not scored
                runs[r["scenario"]].append(row)
        for scenario, rows in runs.items():
            rows.sort(key=lambda r: r["t"])
            Classify(rows)
            out[scenario].extend(rows)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trace", nargs="+", help="CSV from tether evaluate --trace")
    ap.add_argument("--estimator", default="tracker_ranges",
                    help="per_frame, tracker_ranges (default) or tracker_closed_form")
    ap.add_argument("--scenario", action="append", default=[])
    ap.add_argument("--pool", action="store_true", help="also pool all scenarios")
    ap.add_argument("--json", help="also write the figures as JSON")
    args = ap.parse_args()
    try:
        per_scenario = Load(args.trace, args.estimator, set(args.scenario))
    except (OSError, ValueError) as e:
        print(f"trace_split.py: {e}", file=sys.stderr)
        return 1
    if not per_scenario:
        print(f"trace_split.py: no scored rows of estimator {args.estimator}", file=sys.stderr)
        return 1
    groups = dict(per_scenario)
    if args.pool and len(per_scenario) > 1:
        groups["(all)"] = [r for rows in per_scenario.values() for r in rows]
    print(f"{args.estimator}: by state and the operator's speed relative to the robot; "
          "radial / tangential to the line of sight")
    print(f"{'scenario':14s} {'state':12s} {'motion':9s} {'n':>6s} {'share':>6s} "
          f"{'cov95':>6s} {'NEES':>6s}  {'e2/P rad':>8s} {'tan':>5s}  "
          f"{'rms err / sd rad [m]':>20s}  {'tan [m]':>13s}")
    summary = {}
    for scenario, rows in groups.items():
        by = collections.defaultdict(list)
        for r in rows:
            by[(r["state"], r["motion"])].append(r)
        summary[scenario] = {"all": Summarise(rows, len(rows))}
        keys = sorted(by, key=lambda k: (k[0], MOTIONS.index(k[1])))
        for state, motion in keys:
            s = Summarise(by[(state, motion)], len(rows))
            summary[scenario].setdefault(state, {})[motion] = s
            print(Row(scenario, state, motion, s))
        print(Row(scenario, "(all)", "", summary[scenario]["all"]))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
