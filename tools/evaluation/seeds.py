#!/usr/bin/python3
"""Runs `tether evaluate` over several seeds and summarises the tracker.

One seed is one draw of the simulator's noise and people; a figure that moves
with the seed (a track leaving on the UWB mirror side, a coverage at the edge
of its band) needs several. For each scenario this prints, per seed, the
range-update tracker's total RMSE over all outputs and its 95 % ellipse
coverage, then how many seeds have the coverage in [0.93, 0.97], how many
have an RMSE above --flip_m (a track on the mirror side for seconds) and the
identity switches onto a bystander summed over the seeds (CLEAR MOT count,
decisions/0013; the nearest-label count after the slash), and on how many
seeds the paper's per-frame fusion fails to beat each sensor on both axes,
and the coverage pooled over every seed's outputs.

One 60 s run's coverage has a sampling spread of its own (the errors are
correlated in time). --oracle_scale measures it: it scales each scenario's
covariances by the one factor that puts the pooled coverage at exactly 0.95
(from the runs' --trace rows) and counts the seeds then in the band, i.e.
what a covariance of the right size on average would score per seed.

  tools/evaluation/seeds.py [--tether build/server/main/tether] [--seeds 12]
      [--scenario NAME ...] [--config FILE] [--json FILE] [--oracle_scale]
"""

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile

CHI2_2_95 = 5.991  # chi-square, 2 dof, 95 %


def OracleScale(per_seed):
    """The factor k on the covariances (NEES / k) that puts the pooled
    coverage at 0.95, and each seed's coverage under it."""
    pooled = sorted(v for seed in per_seed for v in seed)
    k = pooled[min(int(0.95 * len(pooled)), len(pooled) - 1)] / CHI2_2_95
    coverage = [sum(1 for v in seed if v / k <= CHI2_2_95) / len(seed) for seed in per_seed]
    return {"factor": k, "coverage95": coverage,
            "in_band": sum(1 for c in coverage if 0.93 <= c <= 0.97)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tether", default="build/server/main/tether")
    ap.add_argument("--seeds", type=int, default=12, help="seeds 1..N")
    ap.add_argument("--scenario", action="append", default=[])
    ap.add_argument("--config", help="configuration file for tether evaluate")
    ap.add_argument("--flip_m", type=float, default=0.5,
                    help="an RMSE above this counts as a mirror flip")
    ap.add_argument("--json", help="also write the figures as JSON")
    ap.add_argument("--oracle_scale", action="store_true",
                    help="also count the seeds in the band with each scenario's covariances "
                         "scaled to a pooled coverage of 0.95")
    args = ap.parse_args()
    if args.seeds < 1:
        print("seeds.py: --seeds must be >= 1", file=sys.stderr)
        return 2

    # scenario -> list of (seed, rmse, coverage, switches, nearest-label switches,
    # per-frame fusion beats both sensors)
    rows = {}
    pooled = {}  # scenario -> [outputs scored, outputs inside the ellipse]
    nees = {}    # scenario -> per seed, the tracker's NEES per output (--oracle_scale)
    trace = None
    if args.oracle_scale:
        fd, trace = tempfile.mkstemp(suffix=".csv")
        os.close(fd)
    for seed in range(1, args.seeds + 1):
        cmd = [args.tether, "evaluate", "--seed", str(seed)]
        if trace:
            cmd += ["--trace", trace]
        for s in args.scenario:
            cmd += ["--scenario", s]
        if args.config:
            cmd += ["--config", args.config]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            print(f"seeds.py: {' '.join(cmd)} failed ({run.returncode}):\n{run.stderr}",
                  file=sys.stderr)
            return 1
        for line in run.stdout.splitlines():
            if not line.startswith("{"):
                continue
            d = json.loads(line)
            tr = d["tracker"]["ranges"]
            ident = tr["identity"]
            p = pooled.setdefault(d["scenario"], [0, 0.0])
            p[0] += tr["nees"]["n"]
            p[1] += tr["nees"]["n"] * tr["nees"]["coverage95"]
            rows.setdefault(d["scenario"], []).append(
                (seed, tr["all"]["total_m"], tr["nees"]["coverage95"], ident["switches"],
                 ident["nearest_label_switches"], d["targets"]["fusion_beats_sensors"]))
        if trace:
            per_scenario = {}
            with open(trace, newline="") as f:
                for r in csv.DictReader(f):
                    if r["estimator"] == "tracker_ranges" and r["nees"] not in ("", "nan"):
                        per_scenario.setdefault(r["scenario"], []).append(float(r["nees"]))
            for scenario, values in per_scenario.items():
                nees.setdefault(scenario, []).append(values)
    if trace:
        os.remove(trace)

    print(f"Range-update tracker, seeds 1-{args.seeds}: total RMSE over all outputs [m] / "
          "95 % coverage")
    summary = {}
    for scenario, values in rows.items():
        in_band = sum(1 for v in values if 0.93 <= v[2] <= 0.97)
        flips = sum(1 for v in values if v[1] > args.flip_m)
        switches = sum(v[3] for v in values)
        nearest = sum(v[4] for v in values)
        fusion_fails = sum(1 for v in values if v[5] is False)
        cells = " ".join(f"{v[1]:.3f}/{v[2]:.3f}" for v in values)
        n, inside = pooled[scenario]
        pooled_coverage = inside / n if n > 0 else float("nan")
        print(f"{scenario:14s} {cells}  | in band {in_band}/{len(values)}, "
              f"pooled {pooled_coverage:.3f}, "
              f"RMSE > {args.flip_m} m: {flips}, switches {switches}/{nearest}, "
              f"fusion fails {fusion_fails}")
        summary[scenario] = {
            "seeds": [v[0] for v in values],
            "rmse_m": [v[1] for v in values],
            "coverage95": [v[2] for v in values],
            "switches": [v[3] for v in values],
            "nearest_label_switches": [v[4] for v in values],
            "coverage_in_band": in_band,
            "flips": flips,
            "fusion_beats_sensors": [v[5] for v in values],
            "fusion_fails": fusion_fails,
            "pooled_coverage95": pooled_coverage,
        }
        if scenario in nees:
            summary[scenario]["oracle_scale"] = OracleScale(nees[scenario])
    if nees:
        print("Covariances scaled per scenario to a pooled coverage of 0.95: the factor, "
              "the seeds' coverage range and how many are in [0.93, 0.97]")
        for scenario in rows:
            o = summary[scenario].get("oracle_scale")
            if o:
                print(f"{scenario:14s} x{o['factor']:.2f}  {min(o['coverage95']):.3f}-"
                      f"{max(o['coverage95']):.3f}  in band {o['in_band']}/{len(o['coverage95'])}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(summary, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
