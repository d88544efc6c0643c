"""What the asymmetry costs once the robot is known: the law on the robot's own model
(``controller.model=known``, the asymmetry from the config, as a user who measured or
fitted their robot gives it) against the law on the nominal symmetric model with the best
classical compensation, on the asymmetric preset, both maps and plants: the numbers
docs/controller.md quotes.

Each row's ``ratio`` is its ``rms_error_steady`` over the symmetric robot's on the same map
and plant under the same sensors; the symmetric robot with the preset's dead time alone
shows what of the remainder is the dead time's. With exact sensors each configuration is
one run (the closed loop is deterministic; the asymmetric preset starts as the symmetric
robot does). With ``sensors=typical`` it is the mean over ``NOISE_SEEDS`` (the seed draws
the noise), against the symmetric robot with the Kalman estimator and the observer, the
best it does under noise.

Run: ``python benchmarks/known_model.py`` (about 2 minutes on 2 cores). Prints Markdown
tables; writes ``results/benchmarks/known_model.csv``.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pandas as pd
from presets import experiment, markdown

NOISE_SEEDS = range(8)
KNOWN = ["controller.model=known", "predictor=known"]
# (name, overrides on top of asymmetry=asymmetric)
EXACT = [
    ("nominal law, no compensation", []),
    ("nominal law, observer", ["compensation=observer"]),
    (
        "nominal law, observer + predictor (known dead time)",
        ["compensation=observer", "predictor=known"],
    ),
    ("known model", ["controller.model=known"]),
    ("known model + predictor", KNOWN),
    ("known model + predictor + observer", [*KNOWN, "compensation=observer"]),
]
NOISY = [
    ("nominal law, observer + estimator", ["compensation=observer", "estimator=kalman"]),
    ("known model + predictor + estimator", [*KNOWN, "estimator=kalman"]),
    (
        "known model + predictor + estimator + observer",
        [*KNOWN, "estimator=kalman", "compensation=observer"],
    ),
]
DEAD_TIME_ONLY = [
    ("nominal law", ["asymmetry.steer_dead_time=0.05"]),
    ("nominal law + predictor", ["asymmetry.steer_dead_time=0.05", "predictor=known"]),
]
NOISY_SYMMETRIC = ["asymmetry=symmetric", "estimator=kalman", "compensation=observer"]


def error_mm(overrides: list[str], seeds: range | None = None) -> float:
    """rms_error_steady [mm], the mean over ``seeds`` (None: one run, seed 0)."""
    runs = [experiment([*overrides, f"seed={s}"]).run().metrics for s in (seeds or [0])]
    if any(m["outcome"] != "completed" for m in runs):
        raise SystemExit(f"{overrides}: a run did not complete")
    return 1e3 * float(np.mean([m["rms_error_steady"] for m in runs]))


def main() -> None:
    rows = []
    for plant, course in itertools.product(("kinematic", "dynamic"), ("shapes", "dense")):
        base = [f"plant={plant}", f"obstacles={course}"]
        noisy = error_mm([*base, "sensors=typical", *NOISY_SYMMETRIC], NOISE_SEEDS)
        floors = {"ideal": error_mm([*base, "asymmetry=symmetric"]), "typical": noisy}
        for sensors, table in (("ideal", EXACT), ("typical", NOISY)):
            rows.append(
                {
                    "plant": plant,
                    "map": course,
                    "sensors": sensors,
                    "robot": "symmetric",
                    "design": "floor",
                    "rms_error_steady_mm": floors[sensors],
                    "ratio": 1.0,
                }
            )
            if sensors == "ideal":  # what the preset's dead time costs the symmetric robot
                for name, extra in DEAD_TIME_ONLY:
                    mm = error_mm([*base, "asymmetry=symmetric", *extra])
                    rows.append(
                        {
                            "plant": plant,
                            "map": course,
                            "sensors": sensors,
                            "robot": "symmetric, dead time 0.05 s",
                            "design": name,
                            "rms_error_steady_mm": mm,
                            "ratio": mm / floors[sensors],
                        }
                    )
            for name, extra in table:
                noise = ["sensors=typical"] if sensors == "typical" else []
                mm = error_mm(
                    [*base, *noise, "asymmetry=asymmetric", *extra], NOISE_SEEDS if noise else None
                )
                rows.append(
                    {
                        "plant": plant,
                        "map": course,
                        "sensors": sensors,
                        "robot": "asymmetric",
                        "design": name,
                        "rms_error_steady_mm": mm,
                        "ratio": mm / floors[sensors],
                    }
                )
                print(rows[-1], flush=True)
    df = pd.DataFrame(rows)
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "known_model.csv", index=False)
    for sensors in ("ideal", "typical"):
        part = df[df.sensors == sensors]
        wide = part.pivot_table(
            index=["robot", "design"],
            columns=["plant", "map"],
            values=["rms_error_steady_mm", "ratio"],
            sort=False,
        )
        print(f"\n### sensors={sensors}: rms_error_steady [mm] (ratio to the symmetric robot)\n")
        table = []
        for (robot, design), row in wide.iterrows():
            cells = {"robot": robot, "design": design}
            for plant, course in itertools.product(("kinematic", "dynamic"), ("shapes", "dense")):
                mm = row[("rms_error_steady_mm", plant, course)]
                ratio = row[("ratio", plant, course)]
                cells[f"{course}, {plant}"] = f"{mm:.3f} ({ratio:.2f}×)"
            table.append(cells)
        print(markdown(pd.DataFrame(table)))


if __name__ == "__main__":
    main()
