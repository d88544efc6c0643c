"""Tuning speed: ``ackermann tune`` over 64 training robots x 50 trials (the target: at most
10 minutes on a 2-core machine), with 200 held-out robots.

Run: ``python benchmarks/bench_tune.py [--trials 50] [--robots 64] [--holdout 200]
[EXTRA OVERRIDES]``. It runs the command a user types, in a fresh process, into a temporary
results root:

    ackermann tune --search controller.kp='tag(log,interval(1,20))'
        --search controller.kd='tag(log,interval(1,20))'
        --search controller.k_steer='tag(log,interval(2,20))'
        'asymmetry.steer_gain_right=interval(0.8,1)'
        'asymmetry.steer_misalignment_deg=interval(-2,2)'

(the shipped course, obstacles=shapes, 100 s closed loops, the kinematic plant), and reports
its wall time, the time of the trials (``seconds`` of trials.csv: the first includes any
kernel compilation) and of the rest (start-up, the draw, planning, the held-out runs, the
files). Run it once before to time it with the kernels compiled.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SEARCH = [
    "--search",
    "controller.kp=tag(log,interval(1,20))",
    "--search",
    "controller.kd=tag(log,interval(1,20))",
    "--search",
    "controller.k_steer=tag(log,interval(2,20))",
]
POPULATION = [
    "asymmetry.steer_gain_right=interval(0.8,1)",
    "asymmetry.steer_misalignment_deg=interval(-2,2)",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--robots", type=int, default=64)
    parser.add_argument("--holdout", type=int, default=200)
    args, extra = parser.parse_known_args()
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, ACKERMANN_RESULTS=tmp)
        command = [
            sys.executable,
            "-m",
            "ackermann.cli.app",
            "tune",
            *SEARCH,
            *POPULATION,
            "--trials",
            str(args.trials),
            "--robots",
            str(args.robots),
            "--holdout",
            str(args.holdout),
            *extra,
        ]
        t0 = time.perf_counter()
        subprocess.run(command, check=True, env=env)
        wall = time.perf_counter() - t0
        (run_dir,) = (Path(tmp) / "tune").iterdir()
        with (run_dir / "trials.csv").open() as fh:
            seconds = [float(r["seconds"]) for r in csv.DictReader(fh)]
    print(
        f"\nackermann tune, {args.robots} robots x {args.trials} trials, {args.holdout} "
        f"held out, {os.cpu_count()} cores: {wall:.1f} s wall"
    )
    print(
        f"  trials: {sum(seconds):.1f} s (first {seconds[0]:.2f} s, then median "
        f"{sorted(seconds[1:])[len(seconds[1:]) // 2] if seconds[1:] else 0:.2f} s a trial)"
    )
    print(
        f"  the rest (start-up, draw and planning, held-out runs, files): "
        f"{wall - sum(seconds):.1f} s"
    )


if __name__ == "__main__":
    main()
