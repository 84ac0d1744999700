#!/usr/bin/python3
"""Tests of cpu_per_pose.py: its arithmetic and its choice of runs, on made-up
tether_loadgen results.

  tools/loadgen/cpu_per_pose_test.py
"""

import contextlib
import io
import json
import os
import sys
import tempfile
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import cpu_per_pose  # noqa: E402


def Run(server_pct, loadgen_pct, p99, *, pid, readers=100, connections=100, rate=100.0,
        rate_min=None, gaps=0, stalled=0, cpus="0-1", server_cpus=None, target=None):
    """A tether_loadgen --json result with the fields cpu_per_pose reads."""
    return {
        "target": target or "unix:/tmp/t/tetherd.sock",
        "cpus_allowed": cpus,
        "server_cpus_allowed": server_cpus if server_cpus is not None else cpus,
        "reader_api": "callback",
        "subscribers": readers,
        "connections": connections,
        "stalled": stalled,
        "gaps": gaps,
        "rate_hz": {"mean": rate, "min": rate if rate_min is None else rate_min, "max": rate},
        "latency_measurement_ms": {"p50": p99 / 2, "p99": p99, "max": p99 * 2},
        "server": {"pid": pid, "cpu_pct_mean": server_pct},
        "loadgen_cpu_pct_mean": loadgen_pct,
    }


class ArithmeticTest(unittest.TestCase):
    def test_cpu_count(self):
        self.assertEqual(cpu_per_pose.cpu_count("0-1"), 2)
        self.assertEqual(cpu_per_pose.cpu_count("0,2-3"), 3)
        self.assertEqual(cpu_per_pose.cpu_count("5"), 1)
        self.assertEqual(cpu_per_pose.cpu_count(""), 0)

    def test_machine_time_per_pose(self):
        # 20 % + 30 % of a core at 100 poses a second: 5 ms of CPU per pose,
        # 2.5 ms on two CPUs, 1.25 ms on four.
        self.assertAlmostEqual(cpu_per_pose.machine_ms_per_pose(Run(20, 30, 3, pid=1)), 2.5)
        self.assertAlmostEqual(
            cpu_per_pose.machine_ms_per_pose(Run(20, 30, 3, pid=1, cpus="0-3")), 1.25)
        # Half the poses delivered: twice the CPU per pose.
        self.assertAlmostEqual(
            cpu_per_pose.machine_ms_per_pose(Run(20, 30, 3, pid=1, rate=50)), 5.0)

    def test_line_recovered_exactly(self):
        # p99 = 0.5 + 1.5 x, x = (server + loadgen) / 100 / 100 Hz * 1000 / 2 CPUs.
        runs = []
        for i, total in enumerate([40, 50, 60, 80]):
            x = total / 100 / 100 * 1000 / 2
            runs.append(Run(total / 2, total / 2, 0.5 + 1.5 * x, pid=i))
        (row,) = cpu_per_pose.summarise(runs)
        self.assertEqual(row["n"], 4)
        self.assertAlmostEqual(row["line"][0], 0.5)
        self.assertAlmostEqual(row["line"][1], 1.5)
        self.assertAlmostEqual(row["correlation"], 1.0)
        self.assertAlmostEqual(row["machine_ms"][0], 2.0)
        self.assertAlmostEqual(row["machine_ms"][1], 4.0)
        # The line meets the 100-reader target of 2 ms at x = 1.
        self.assertEqual(row["target_ms"], 2.0)
        self.assertAlmostEqual(row["at_target_ms"], 1.0)
        # Ratios 1.75, 1.7, 1.667, 1.625: the median is between the middle two.
        self.assertAlmostEqual(row["ratio_median"], (1.7 + 0.5 / 3 + 1.5) / 2)
        self.assertAlmostEqual(row["ratio"][0], 1.625)
        self.assertAlmostEqual(row["ratio"][1], 1.75)

    def test_groups_and_targets(self):
        runs = [Run(20, 30, 3, pid=1), Run(20, 30, 3, pid=2, target="127.0.0.1:5"),
                Run(60, 90, 40, pid=3, readers=1000, connections=1)]
        rows = cpu_per_pose.summarise(runs)
        self.assertEqual([(r["readers"], r["connections"], r["transport"]) for r in rows],
                         [(100, 100, "tcp"), (100, 100, "unix"), (1000, 1, "unix")])
        self.assertEqual([r["target_ms"] for r in rows], [2.0, 2.0, 20.0])
        # One run per group: no line to fit.
        self.assertTrue(all(r["line"] is None for r in rows))
        self.assertEqual(cpu_per_pose.summarise(runs, target_ms=5)[2]["target_ms"], 5)


class ChoiceOfRunsTest(unittest.TestCase):
    def test_left_out(self):
        self.assertTrue(cpu_per_pose.usable(Run(20, 30, 3, pid=1)))
        self.assertFalse(cpu_per_pose.usable(Run(20, 30, 3, pid=1, gaps=4)))
        self.assertFalse(cpu_per_pose.usable(Run(20, 30, 3, pid=1, stalled=100)))
        self.assertFalse(cpu_per_pose.usable(Run(20, 30, 3, pid=1, rate_min=90)))
        self.assertFalse(cpu_per_pose.usable(Run(20, 30, 3, pid=1, cpus="1", server_cpus="0")))
        no_measurement = Run(20, 30, 3, pid=1)
        del no_measurement["latency_measurement_ms"]
        self.assertFalse(cpu_per_pose.usable(no_measurement))
        self.assertFalse(cpu_per_pose.usable({"socket_floor": {}}))

    def test_files(self):
        with tempfile.TemporaryDirectory() as d:
            one, many, bad = (os.path.join(d, n) for n in ("one.json", "many.json", "bad.json"))
            with open(one, "w") as f:
                json.dump(Run(20, 30, 3.0, pid=7), f)
            with open(many, "w") as f:  # load_targets.py --json: a list, the same run again
                json.dump([Run(20, 30, 3.0, pid=7), Run(25, 35, 3.5, pid=8),
                           Run(25, 35, 9.0, pid=9, gaps=1)], f)
            with open(bad, "w") as f:
                f.write("[{\"target\": ")
            self.assertEqual([r["server"]["pid"] for r in cpu_per_pose.load([one, many])], [7, 8])
            with self.assertRaises(SystemExit) as e:
                cpu_per_pose.load([bad])
            self.assertIn("bad.json", str(e.exception))
            out = io.StringIO()
            with contextlib.redirect_stdout(out):
                self.assertEqual(cpu_per_pose.main([one, many]), 0)
            self.assertIn("| 100 | 100 | unix | callback | 2 | 2.50-3.00 | 3.00-3.50 |",
                          out.getvalue())
            err = io.StringIO()
            with open(one, "w") as f:
                json.dump(Run(20, 30, 3.0, pid=7, gaps=2), f)
            with contextlib.redirect_stderr(err):
                self.assertEqual(cpu_per_pose.main([one]), 1)
            self.assertIn("no usable run", err.getvalue())


if __name__ == "__main__":
    unittest.main()
