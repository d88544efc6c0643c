"""When does the steering loop oscillate? A grid over the servo's dead time, its right-branch
lag and its right-branch gain (the other asymmetries off), for both tracking laws, on both
plants and the ``shapes`` course.

A run is in a limit cycle when its ``a_lat_oscillation`` (the RMS of the body-lateral
acceleration about its 0.5-s centred moving average over the steady window, 5 s to arrival)
exceeds ``THRESHOLD`` = 0.1 m/s^2: ten times the symmetric robot's (0.006 m/s^2 with the
sideslip law, 0.010 with the paper's), and below the 0.5-1.6 m/s^2 of the runs that visibly
oscillate (the largest steady run below it: 0.068 m/s^2). The steering angle's RMS about its
0.1-s and 0.5-s moving averages is listed too.

Run: ``python benchmarks/limit_cycle.py [--law sideslip|paper|both] [--plant
kinematic|dynamic|both]`` (about two minutes for all on 2 cores once the kernels are
compiled). Prints the grid as Markdown; writes
``results/benchmarks/limit_cycle.csv``.
"""

from __future__ import annotations

import argparse
import itertools
import os
from pathlib import Path

import numpy as np
import pandas as pd
from presets import experiment, markdown

DEAD_TIMES = (0.0, 0.02, 0.04, 0.05, 0.06, 0.07, 0.08, 0.1)  # [s]
LAGS = (0.01, 0.05, 0.1)  # [s] right-branch time constant
GAINS = (1.0, 0.85, 0.7)  # right-branch gain
THRESHOLD = 0.1  # [m/s^2] a_lat_oscillation that counts as a limit cycle
STEADY_START = 5.0
LAWS = {"sideslip": [], "paper": ["controller=paper_fl"]}
PLANTS = ("kinematic", "dynamic")


def steer_oscillation(result, width: float = 0.5) -> float:
    """RMS [rad] of the steering angle about its ``width``-s centred moving average over the
    steady window, while the reference moves."""
    run = result.run
    delta = run.state("delta")[:, 0]
    n = int(round(width / (run.t[1] - run.t[0])))
    smooth = np.convolve(delta, np.ones(n) / n, mode="same")
    end = result.reference.arrival_time
    window = (run.t >= STEADY_START + 0.25) & (run.t <= min(end, run.t[-1] - 0.25))
    moving = window & (np.hypot(run.references[:, 0, 2], run.references[:, 0, 3]) > 0.05)
    return float(np.sqrt(np.mean((delta - smooth)[moving] ** 2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--law", choices=[*LAWS, "both"], default="both")
    parser.add_argument("--plant", choices=[*PLANTS, "both"], default="both")
    args = parser.parse_args()
    laws = list(LAWS) if args.law == "both" else [args.law]
    plants = list(PLANTS) if args.plant == "both" else [args.plant]
    rows = []
    for plant, law, dead, lag, gain in itertools.product(plants, laws, DEAD_TIMES, LAGS, GAINS):
        overrides = [
            *LAWS[law],
            f"plant={plant}",
            "obstacles=shapes",
            f"asymmetry.steer_dead_time={dead}",
            f"asymmetry.steer_time_constant_right={lag}",
            f"asymmetry.steer_gain_right={gain}",
        ]
        result = experiment(overrides).run()
        osc = steer_oscillation(result)
        rows.append(
            {
                "plant": plant,
                "law": law,
                "dead_time": dead,
                "lag_right": lag,
                "gain_right": gain,
                "steer_oscillation": osc,
                "limit_cycle": result.metrics["a_lat_oscillation"] > THRESHOLD,
                "steer_oscillation_fast": steer_oscillation(result, 0.1),
                "rms_error_steady_mm": 1e3 * result.metrics["rms_error_steady"],
                "a_lat_oscillation": result.metrics["a_lat_oscillation"],
                "outcome": result.metrics["outcome"],
            }
        )
        print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    print(markdown(frame, digits=4))
    for plant, law in itertools.product(plants, laws):
        sub = frame[(frame.law == law) & (frame.plant == plant)]
        cyc = sub[sub.limit_cycle]
        print(
            f"\n{plant}, {law}: limit cycles at dead times {sorted(set(cyc.dead_time))}; "
            f"the shortest with each (lag, gain): "
            f"{cyc.groupby(['lag_right', 'gain_right']).dead_time.min().to_dict()}"
        )
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "limit_cycle.csv", index=False)


if __name__ == "__main__":
    main()
