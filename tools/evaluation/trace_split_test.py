#!/usr/bin/python3
"""Tests of trace_split.py: its arithmetic on a made-up trace, and on a real
`tether evaluate --trace` run against the coverage `tether evaluate` itself
reports.

  tools/evaluation/trace_split_test.py [--tether build/server/main/tether]
"""

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import trace_split  # noqa: E402

TETHER = "build/server/main/tether"
HEADER = ["scenario", "estimator", "t_s", "state", "truth_x_m", "truth_y_m", "error_x_m",
          "error_y_m", "p_xx", "p_xy", "p_yy", "nees"]


def WriteTrace(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for r in rows:
            w.writerow(r)


def Nees(ex, ey, pxx, pxy, pyy):
    det = pxx * pyy - pxy * pxy
    return (pyy * ex * ex - 2 * pxy * ex * ey + pxx * ey * ey) / det


class SyntheticTraceTest(unittest.TestCase):
    def setUp(self):
        fd, self.path = tempfile.mkstemp(suffix=".csv")
        os.close(fd)

    def tearDown(self):
        os.remove(self.path)

    def Row(self, t, x, y, ex, ey, pxx=0.01, pxy=0.0, pyy=0.04, state="tracking"):
        return ["s", "tracker_ranges", f"{t:.2f}", state, x, y, ex, ey, pxx, pxy, pyy,
                Nees(ex, ey, pxx, pxy, pyy)]

    def testMotionClasses(self):
        # Still for 2 s at (3, 0), then accelerating along +y at 0.5 m/s^2 up
        # to 1 m/s, walking at 1 m/s, then decelerating to a stop.
        rows, y, v = [], 0.0, 0.0
        for i in range(0, 600):
            t = i * 0.02
            a = 0.0
            if 2.0 <= t < 4.0:
                a = 0.5
            elif 8.0 <= t < 10.0:
                a = -0.5
            v = max(0.0, v + a * 0.02)
            y += v * 0.02
            rows.append(self.Row(t, 3.0, y, 0.0, 0.0))
        WriteTrace(self.path, rows)
        out = trace_split.Load([self.path], "tracker_ranges", set())["s"]
        motion = {round(r["t"], 2): r["motion"] for r in out}
        self.assertEqual(motion[1.0], "still")
        self.assertEqual(motion[2.5], "starting")  # 0.25 m/s and rising
        self.assertEqual(motion[6.0], "walking")
        self.assertEqual(motion[9.5], "stopping")  # 0.25 m/s and falling
        self.assertEqual(motion[11.5], "still")

    def testRadialTangentialRatiosAndCoverage(self):
        # Truth straight ahead on x (radial = x): radial errors +-0.1 against
        # P_xx 0.01 (e^2/P 1), tangential +-0.1 against P_yy 0.04 (0.25).
        # NEES 1 + 0.25 = 1.25 < 5.991 for all; then one row far outside.
        rows = [self.Row(i * 0.02, 3.0, 0.0, 0.1 * (-1) ** i, 0.1 * (-1) ** (i // 2))
                for i in range(99)]
        rows.append(self.Row(1.98, 3.0, 0.0, 0.5, 0.0))  # NEES 25
        WriteTrace(self.path, rows)
        out = trace_split.Load([self.path], "tracker_ranges", set())["s"]
        s = trace_split.Summarise(out, len(out))
        self.assertEqual(s["n"], 100)
        self.assertAlmostEqual(s["coverage95"], 0.99)
        self.assertAlmostEqual(s["radial_e2_over_p"], (99 * 0.01 + 0.25) / 100 / 0.01)
        self.assertAlmostEqual(s["tangential_e2_over_p"], 0.01 * 99 / 100 / 0.04)
        self.assertAlmostEqual(s["nees_mean"], (99 * 1.25 + 25.0) / 100)

    def testAxesFollowTheLineOfSight(self):
        # Truth at 45 deg: an error along (1, 1)/sqrt(2) is radial only.
        e = 0.1 / math.sqrt(2.0)
        WriteTrace(self.path, [self.Row(0.0, 2.0, 2.0, e, e, 0.02, 0.0, 0.02)])
        out = trace_split.Load([self.path], "tracker_ranges", set())["s"]
        er, et, prr, ptt = trace_split.RadialTangential(out[0])
        self.assertAlmostEqual(er, 0.1)
        self.assertAlmostEqual(et, 0.0)
        self.assertAlmostEqual(prr, 0.02)
        self.assertAlmostEqual(ptt, 0.02)

    def testBadInputNamesTheLine(self):
        rows = [self.Row(0.0, 3.0, 0.0, 0.0, 0.0), self.Row(0.02, 3.0, 0.0, 0.0, 0.0)]
        rows[1][4] = "three"
        WriteTrace(self.path, rows)
        with self.assertRaisesRegex(ValueError, r":3: could not convert"):
            trace_split.Load([self.path], "tracker_ranges", set())
        with open(self.path, "w") as f:
            f.write("a,b\n1,2\n")
        with self.assertRaisesRegex(ValueError, "not a `tether evaluate --trace` file"):
            trace_split.Load([self.path], "tracker_ranges", set())


class RealTraceTest(unittest.TestCase):
    def testPooledCoverageIsTheEvaluatorsOwn(self):
        with tempfile.TemporaryDirectory() as d:
            trace = os.path.join(d, "trace.csv")
            out = os.path.join(d, "split.json")
            run = subprocess.run([TETHER, "evaluate", "--scenario", "obstruction", "--duration",
                                  "15", "--trace", trace], capture_output=True, text=True)
            self.assertEqual(run.returncode, 0, run.stderr)
            report = json.loads(run.stdout.splitlines()[0])
            run = subprocess.run([sys.executable, os.path.join(HERE, "trace_split.py"), trace,
                                  "--json", out], capture_output=True, text=True)
            self.assertEqual(run.returncode, 0, run.stderr)
            with open(out) as f:
                split = json.load(f)["obstruction"]
            nees = report["tracker"]["ranges"]["nees"]
            self.assertEqual(split["all"]["n"], nees["n"])
            self.assertAlmostEqual(split["all"]["coverage95"], nees["coverage95"], places=6)
            # The groups partition the outputs.
            groups = [g for state, by in split.items() if state != "all" for g in by.values()]
            self.assertEqual(sum(g["n"] for g in groups), nees["n"])
            self.assertAlmostEqual(sum(g["share"] for g in groups), 1.0)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--tether", default=TETHER)
    args, rest = ap.parse_known_args()
    TETHER = args.tether
    unittest.main(argv=[sys.argv[0]] + rest)
