"""When does the steering loop oscillate? A grid over the servo's dead time, its right-branch
lag and its right-branch gain (the other asymmetries off), for both tracking laws, on the
no-slip plant and the ``shapes`` course.

A run is in a limit cycle when the steering angle oscillates about its own 0.5-s centred
moving average by more than ``THRESHOLD`` rad RMS over the steady window (5 s to arrival):
the symmetric robot's is below 1e-4 rad, so the threshold (0.005 rad, 0.3 deg) separates a
sustained oscillation from a tracking transient.

Run: ``python benchmarks/limit_cycle.py [--law sideslip|paper|both]`` (about 5 minutes a law on
2 cores). Prints the grid as Markdown; writes ``results/benchmarks/limit_cycle.csv``.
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
THRESHOLD = 0.005  # [rad] RMS steering oscillation that counts as a limit cycle
STEADY_START = 5.0
LAWS = {"sideslip": [], "paper": ["controller=paper_fl"]}


def steer_oscillation(result) -> float:
    """RMS [rad] of the steering angle about its 0.5-s centred moving average, steady window."""
    run = result.run
    delta = run.state("delta")[:, 0]
    n = int(round(0.5 / (run.t[1] - run.t[0])))
    smooth = np.convolve(delta, np.ones(n) / n, mode="same")
    end = result.reference.arrival_time
    window = (run.t >= STEADY_START + 0.25) & (run.t <= min(end, run.t[-1] - 0.25))
    moving = window & (np.hypot(run.references[:, 0, 2], run.references[:, 0, 3]) > 0.05)
    return float(np.sqrt(np.mean((delta - smooth)[moving] ** 2)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--law", choices=[*LAWS, "both"], default="both")
    args = parser.parse_args()
    laws = list(LAWS) if args.law == "both" else [args.law]
    rows = []
    for law, dead, lag, gain in itertools.product(laws, DEAD_TIMES, LAGS, GAINS):
        overrides = [*LAWS[law], "obstacles=shapes", f"asymmetry.steer_dead_time={dead}",
                     f"asymmetry.steer_time_constant_right={lag}",
                     f"asymmetry.steer_gain_right={gain}"]  # fmt: skip
        result = experiment(overrides).run()
        osc = steer_oscillation(result)
        rows.append({"law": law, "dead_time": dead, "lag_right": lag, "gain_right": gain,
                     "steer_oscillation": osc, "limit_cycle": osc > THRESHOLD,
                     "rms_error_steady_mm": 1e3 * result.metrics["rms_error_steady"],
                     "a_lat_oscillation": result.metrics["a_lat_oscillation"],
                     "outcome": result.metrics["outcome"]})  # fmt: skip
        print(rows[-1], flush=True)
    frame = pd.DataFrame(rows)
    print(markdown(frame, digits=4))
    for law in laws:
        sub = frame[frame.law == law]
        cyc = sub[sub.limit_cycle]
        print(
            f"\n{law}: limit cycles at dead times {sorted(set(cyc.dead_time))}; "
            f"the shortest with each (lag, gain): "
            f"{cyc.groupby(['lag_right', 'gain_right']).dead_time.min().to_dict()}"
        )
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "limit_cycle.csv", index=False)


if __name__ == "__main__":
    main()
