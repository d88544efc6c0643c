"""What each tracker costs per run: the closed loop of one robot on the shapes course, every
tracker at its shipped keys, timed in one process (compiled code warm; the best of
``--repeats``), as a ratio to the default flatness law's time.

Run: ``python benchmarks/tracker_cost.py [--duration 20] [--repeats 5]`` (under a minute
once compiled). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time

import pandas as pd
from presets import experiment, markdown

TRACKERS = ("feedback_linearization", "paper_fl", "pure_pursuit", "stanley", "lqr", "mppi")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rows = []
    for preset in TRACKERS:
        e = experiment([f"controller={preset}", f"sim.duration={args.duration}"])
        e.run()  # compiled and warm
        best = min(_timed(e) for _ in range(args.repeats))
        rows.append({"controller": preset, "run_s": best})
    table = pd.DataFrame(rows)
    table["vs_flatness"] = table.run_s / table.run_s.iloc[0]
    steps = round(args.duration / 0.01)
    print(f"one robot, {steps} control steps, shapes course, best of {args.repeats}\n")
    print(markdown(table, digits=3))


def _timed(e) -> float:
    t0 = time.perf_counter()
    e.run()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
