"""The state estimator under measurement noise: rms_error_steady with ``estimator=none`` (the
controller reads the raw measurement) against ``estimator=kalman``, ``sensors=typical``, on
the shapes and dense maps, symmetric and asymmetric robots, compensation none and observer,
plant=kinematic; and the estimate's own error against the true state, per channel.

Each configuration runs as one compiled population (``core.population.run_population``, the
batch sweep's engine) of ``--seeds`` seeds: each seed draws its own noise sequence and start
offset, the same for both estimators (common random numbers); the table gives the mean and
the largest of rms_error_steady over the seeds, and ``sensors=ideal`` as the floor.

Run: ``python benchmarks/bench_estimator.py [--seeds 8] [estimator.key=value ...]`` (a few
minutes on two cores); prints a Markdown table and writes
``results/benchmarks/bench_estimator.csv``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np
import pandas as pd
from presets import experiment, markdown

from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.measurement import measured_states
from ackermann.core.population import run_population

CHANNELS = ("x", "y", "psi", "v_x", "delta", "omega_delta")


def population(overrides: list[str], seeds: int) -> np.ndarray:
    """rms_error_steady of each seed's run."""
    runs = [experiment([*overrides, f"seed={s}"]) for s in range(seeds)]
    return run_population(runs).metrics["rms_error_steady"]


def channel_errors(overrides: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """RMS error against the true state of the raw measurement and of the estimate (seed 0)."""
    e = experiment(overrides)
    run = run_closed_loop(
        e.plant,
        e.law,
        e.initial_state(),
        e.references(),
        compensation=e.compensation,
        sensors=e.sensors,
        seed=e.seed,
        estimator=e.estimator,
    )
    true = run.states[:-1, 0, :6]
    raw = measured_states(run.states, e.sensors.rows(e.seed, 1))[:-1, 0, :6]
    assert run.state_estimates is not None
    est = run.state_estimates[:, 0]
    return np.sqrt(((raw - true) ** 2).mean(0)), np.sqrt(((est - true) ** 2).mean(0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=8)
    parser.add_argument("overrides", nargs="*", help="estimator.key=value for the filter")
    args = parser.parse_args()
    rows = []
    for obstacles in ("shapes", "dense"):
        for asymmetry in ("symmetric", "asymmetric"):
            for compensation in ("none", "observer"):
                base = [
                    "plant=kinematic",
                    f"obstacles={obstacles}",
                    f"asymmetry={asymmetry}",
                    f"compensation={compensation}",
                ]
                ideal = population([*base, "sensors=ideal"], args.seeds)
                raw = population([*base, "sensors=typical", "estimator=none"], args.seeds)
                filtered = population(
                    [*base, "sensors=typical", "estimator=kalman", *args.overrides], args.seeds
                )
                rows.append(
                    {
                        "map": obstacles,
                        "asymmetry": asymmetry,
                        "compensation": compensation,
                        "ideal": ideal.mean(),
                        "none": raw.mean(),
                        "kalman": filtered.mean(),
                        "none_max": raw.max(),
                        "kalman_max": filtered.max(),
                        "kalman/none": filtered.mean() / raw.mean(),
                    }
                )
                print(rows[-1], flush=True)
    table = pd.DataFrame(rows)
    print(f"\n## rms_error_steady [m], sensors=typical, mean over {args.seeds} seeds\n")
    print(markdown(table))
    print(
        "\n## RMS error of what the controller reads, against the true state (shapes, "
        "seed 0, compensation=observer)\n"
    )
    lines = []
    for asymmetry in ("symmetric", "asymmetric"):
        raw, est = channel_errors(
            [
                "obstacles=shapes",
                f"asymmetry={asymmetry}",
                "compensation=observer",
                "sensors=typical",
                "estimator=kalman",
                *args.overrides,
            ]
        )
        for name, values in (("raw", raw), ("kalman", est)):
            errors = {c: float(v) for c, v in zip(CHANNELS, values, strict=True)}
            lines.append({"asymmetry": asymmetry, "reads": name, **errors})
    print(markdown(pd.DataFrame(lines), digits=5))
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "bench_estimator.csv", index=False)


if __name__ == "__main__":
    main()
