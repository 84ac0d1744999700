#!/usr/bin/python3
"""Does the cucudasluv LOS range bias follow the ground-reflection geometry?

docs/uwb-calibration.md: a range-only offset model leaves 5-12 cm of bias on
an anchor height it was not fitted on. The ground-reflected ray travels
delta = sqrt(d^2 + (ha + ht)^2) - sqrt(d^2 + (ha - ht)^2) further than the
direct one (ha, ht the anchor and tag heights), and a reflection that close
behind the direct path shifts the DW1000's leading-edge estimate. This script
fits the per-file mean bias (measured - truth) with least squares on features
of the measured range d and of log(delta), leaving one anchor height out at a
time, and prints how many held-out distances end within 2 cm.

  tools/uwb/height_aware_bias.py [ASSETS_DIR]   (default $TETHER_ASSETS_DIR or ../shared/assets)

Standard library only; deterministic.
"""
import csv
import glob
import math
import os
import re
import statistics
import sys

TAG_HEIGHT_M = 1.0  # the data set's tag stands at 100 cm


def load(assets):
    base = os.path.join(assets, "uwb", "cucudasluv_static", "LOS")
    rows = []
    for path in sorted(glob.glob(os.path.join(base, "height_*cm", "*m.csv"))):
        h_cm = float(re.search(r"height_([\d.]+)cm", path).group(1))
        d = float(os.path.basename(path)[:-len("m.csv")])
        truth = math.hypot(d, (h_cm - 100.0) / 100.0)
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if not header:
                continue
            col = header.index("Distance")
            ranges = []
            for row in reader:  # the 6 summary lines have 2 fields and are skipped
                if len(row) == len(header):
                    try:
                        ranges.append(float(row[col]))
                    except ValueError:
                        pass
        if ranges:
            ha = h_cm / 100.0
            delta = math.hypot(d, ha + TAG_HEIGHT_M) - math.hypot(d, ha - TAG_HEIGHT_M)
            rows.append({"h": h_cm, "d": d, "m": statistics.fmean(ranges),
                         "bias": statistics.fmean(ranges) - truth, "delta": delta})
    return rows


def solve(X, y):
    """Least squares by the normal equations (a handful of columns)."""
    n = len(X[0])
    A = [[sum(r[i] * r[j] for r in X) for j in range(n)] for i in range(n)]
    b = [sum(r[i] * v for r, v in zip(X, y)) for i in range(n)]
    for i in range(n):
        p = max(range(i, n), key=lambda k: abs(A[k][i]))
        A[i], A[p], b[i], b[p] = A[p], A[i], b[p], b[i]
        for k in range(i + 1, n):
            f = A[k][i] / A[i][i]
            A[k] = [a - f * c for a, c in zip(A[k], A[i])]
            b[k] -= f * b[i]
    w = [0.0] * n
    for i in reversed(range(n)):
        w[i] = (b[i] - sum(A[i][c] * w[c] for c in range(i + 1, n))) / A[i][i]
    return w


MODELS = {
    "range only: cubic in d": lambda r: [1, r["m"] / 60, (r["m"] / 60) ** 2, (r["m"] / 60) ** 3],
    "geometry: quadratic in log(delta) + d": lambda r: [1, math.log(r["delta"]),
                                                        math.log(r["delta"]) ** 2, r["m"] / 60],
    "geometry: cubic in log(delta) + d": lambda r: [1, math.log(r["delta"]),
                                                    math.log(r["delta"]) ** 2,
                                                    math.log(r["delta"]) ** 3, r["m"] / 60],
}


def main():
    assets = sys.argv[1] if len(sys.argv) > 1 else os.environ.get(
        "TETHER_ASSETS_DIR", os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "assets"))
    rows = load(assets)
    if not rows:
        sys.exit(f"height_aware_bias: no cucudasluv LOS files under {assets}")
    heights = sorted({r["h"] for r in rows})
    print(f"{len(rows)} LOS files, anchor heights {heights} cm, tag {TAG_HEIGHT_M * 100:.0f} cm")
    print("| model | held-out height | fitted on | mean abs bias after [cm] | max [cm] | within 2 cm |")
    print("|---|---|---|---|---|---|")
    for name, features in MODELS.items():
        for held in heights:
            train = [r for r in rows if r["h"] != held]
            test = [r for r in rows if r["h"] == held]
            w = solve([features(r) for r in train], [r["bias"] for r in train])
            err = [abs(r["bias"] - sum(a * b for a, b in zip(w, features(r)))) * 100 for r in test]
            fitted = ", ".join(f"{h:.1f}" for h in heights if h != held)
            print(f"| {name} | {held:.1f} cm | {fitted} cm | {statistics.fmean(err):.2f} | "
                  f"{max(err):.1f} | {sum(e <= 2.0 for e in err)} / {len(err)} |")


if __name__ == "__main__":
    main()
