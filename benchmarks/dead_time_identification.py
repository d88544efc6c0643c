"""How well the ``identified`` dead-time predictor finds the servo's dead time, with the
typical sensors' noise (``sensors=typical``: 0.003 rad on the steering angle), and what the
predictors do to the tracking error.

Run: ``python benchmarks/dead_time_identification.py [--quick]`` (a few minutes; ``--quick``
fewer seeds). For each robot (``asymmetry=symmetric`` and ``asymmetric``), true dead time
and seed, the closed loop of ``ackermann simulate obstacles=shapes sensors=typical
predictor=identified asymmetry.steer_dead_time=D seed=S`` is run, and the bank's estimate at
every step is replayed from what the loop measured (``identify_dead_time``: the loop's own
estimate, the same computation on the same inputs). Reported over the course after
``SETTLE`` seconds: the median and rms error of the estimate, and the share of steps within
half a hypothesis spacing (the exact hypothesis) and within one period of the truth. Then
``rms_error_steady`` of predictor=none, known and identified. Prints Markdown tables and
writes ``results/benchmarks/dead_time_identification.csv``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from presets import experiment, markdown

from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.measurement import measured_states
from ackermann.core.predictor import identify_dead_time

DEAD_TIMES = (0.0, 0.01, 0.025, 0.03, 0.05, 0.08)
SETTLE = 10.0  # [s] the estimate is judged after this much of the course


def identification(overrides: list[str], truth: float) -> dict:
    e = experiment(overrides)
    run = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        sensors=e.sensors,
        seed=e.seed,
        predictor=e.predictor,
    )
    seen = measured_states(run.states, e.sensors.rows(e.seed, 1))[:, 0, dyn.DELTA]
    found = identify_dead_time(e.predictor, e.law.nominal, e.plant.dt, seen, run.commands[:, 0])
    late = found[run.t[:-1] >= SETTLE]
    error = late - truth
    return {
        "median_estimate": float(np.median(late)),
        "rms_estimate_error": float(np.sqrt(np.mean(error**2))),
        "share_exact": float(np.mean(np.abs(error) <= 0.5 * e.predictor.resolution + 1e-12)),
        "share_within_dt": float(np.mean(np.abs(error) <= e.plant.dt + 1e-12)),
        "final_estimate": float(found[-1]),
    }


def main() -> None:
    quick = "--quick" in sys.argv
    seeds = range(2 if quick else 5)
    rows = []
    for asymmetry in ("symmetric", "asymmetric"):
        for truth in DEAD_TIMES:
            for seed in seeds:
                base = [
                    "obstacles=shapes",
                    "sensors=typical",
                    f"asymmetry={asymmetry}",
                    f"asymmetry.steer_dead_time={truth}",
                    f"seed={seed}",
                ]
                row = {
                    "asymmetry": asymmetry,
                    "dead_time": truth,
                    "seed": seed,
                    **identification([*base, "predictor=identified"], truth),
                }
                for kind in ("none", "known", "identified"):
                    metrics = experiment([*base, f"predictor={kind}"]).run().metrics
                    row[f"rms_error_steady_{kind}"] = metrics["rms_error_steady"]
                rows.append(row)
                print(
                    f"{asymmetry} {truth:g} s seed {seed}: median estimate "
                    f"{row['median_estimate']:.3f} s",
                    file=sys.stderr,
                )
    frame = pd.DataFrame(rows)
    summary = (
        frame.groupby(["asymmetry", "dead_time"])
        .mean(numeric_only=True)
        .drop(columns="seed")
        .reset_index()
    )
    print(
        "## Identified dead time, sensors=typical (mean over seeds; after "
        f"{SETTLE:g} s of the course)\n"
    )
    print(
        markdown(
            summary[
                [
                    "asymmetry",
                    "dead_time",
                    "median_estimate",
                    "rms_estimate_error",
                    "share_exact",
                    "share_within_dt",
                ]
            ]
        )
    )
    print("\n## rms_error_steady [m] by predictor, sensors=typical (mean over seeds)\n")
    print(
        markdown(
            summary[
                [
                    "asymmetry",
                    "dead_time",
                    "rms_error_steady_none",
                    "rms_error_steady_known",
                    "rms_error_steady_identified",
                ]
            ]
        )
    )
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "dead_time_identification.csv", index=False)


if __name__ == "__main__":
    main()
