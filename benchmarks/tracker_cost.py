"""What each tracker costs per robot-step: the compiled closed loop (``run_closed_loop``, no
series recorded, the evaluation not timed) of ``--robots`` robots on the shapes course, every
tracker at its shipped keys, timed in one process (compiled code warm; the best of
``--repeats``), as a ratio to the default flatness law's time; MPPI's also per sampled
model period.

Run: ``python benchmarks/tracker_cost.py [--duration 20] [--repeats 5]`` (under a minute
once compiled). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd
from presets import experiment, markdown

from ackermann.core.closed_loop import run_closed_loop

TRACKERS = ("feedback_linearization", "paper_fl", "pure_pursuit", "stanley", "lqr", "mppi")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--robots", type=int, default=16)
    args = parser.parse_args()
    rows = []
    for preset in TRACKERS:
        e = experiment([f"controller={preset}", f"sim.duration={args.duration}"])
        refs = np.repeat(e.references(), args.robots, axis=0)
        x0 = np.repeat(e.initial_state(), args.robots, axis=0)

        def loop() -> float:
            t0 = time.perf_counter()
            run_closed_loop(e.plant, e.law, x0, refs, record=())  # noqa: B023
            return time.perf_counter() - t0

        loop()  # compiled and warm
        best = min(loop() for _ in range(args.repeats))
        robot_steps = args.robots * (refs.shape[1] - 1)
        rows.append({"controller": preset, "ns_per_robot_step": 1e9 * best / robot_steps})
    table = pd.DataFrame(rows)
    table["vs_flatness"] = table.ns_per_robot_step / table.ns_per_robot_step.iloc[0]
    mppi = e.law.gains.tracker_settings
    per_sample = table.ns_per_robot_step.iloc[-1] / (mppi.samples * mppi.horizon)
    print(
        f"{args.robots} robots x {refs.shape[1] - 1} steps, shapes course, best of {args.repeats}\n"
    )
    print(markdown(table, digits=2))
    print(f"\nmppi: {per_sample:.1f} ns per sampled model period ({mppi.samples} x {mppi.horizon})")


if __name__ == "__main__":
    main()
