"""The tracking laws side by side, the numbers docs/controller.md quotes: the sideslip law
(the default) against the paper's quasi-static law (``controller=paper_fl``) on both maps and
plants, symmetric and asymmetric robots, each shipped compensation; the paper's law with its
angle loop at k_steer = 5; and how much of the cross-track error follows the curvature.

Run: ``python benchmarks/tracking_law.py`` (about 2 minutes on 2 cores). Prints Markdown
tables; writes ``results/benchmarks/tracking_law.csv``.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import numpy as np
import pandas as pd
from presets import experiment, markdown

# the paper's law with integral action at the k_i chosen for its gains (3.5, the tuned law's,
# is above its stability bound kp kd = 3.46 and refused)
LAWS = {"sideslip": [], "paper": ["controller=paper_fl", "compensation.integral_gain=0.3"]}
STEADY_START = 5.0


def curvature_correlation(result) -> float:
    """Correlation over the steady window of the cross-track error with the reference's
    curvature."""
    run = result.run
    states, ref, t = run.states[:, 0], run.references[:, 0], run.t
    speed = np.hypot(ref[:, 2], ref[:, 3])
    moving = (t >= STEADY_START) & (speed > 0.05)
    tx, ty = ref[:, 2] / np.maximum(speed, 1e-9), ref[:, 3] / np.maximum(speed, 1e-9)
    cross = -(ref[:, 0] - states[:, 0]) * ty + (ref[:, 1] - states[:, 1]) * tx
    kappa = (ref[:, 2] * ref[:, 5] - ref[:, 3] * ref[:, 4]) / np.maximum(speed, 1e-9) ** 3
    return float(np.corrcoef(cross[moving], kappa[moving])[0, 1])


def main() -> None:
    rows = []
    for law, plant, course in itertools.product(
        LAWS, ("kinematic", "dynamic"), ("shapes", "dense")
    ):
        for asym, comp in (
            ("symmetric", "none"),
            ("asymmetric", "none"),
            ("asymmetric", "integral"),
            ("asymmetric", "observer"),
            ("asymmetric", "observer_integral"),
        ):
            overrides = [
                *LAWS[law],
                f"plant={plant}",
                f"obstacles={course}",
                f"asymmetry={asym}",
                f"compensation={comp}",
            ]
            result = experiment(overrides).run()
            m = result.metrics
            rows.append(
                {
                    "law": law,
                    "plant": plant,
                    "map": course,
                    "asymmetry": asym,
                    "compensation": comp,
                    "rms_error_steady_mm": 1e3 * m["rms_error_steady"],
                    "max_error_mm": 1e3 * m["max_error"],
                    "outcome": m["outcome"],
                    "cross_curvature_corr": curvature_correlation(result),
                }
            )
            print(rows[-1], flush=True)
    for plant, course in itertools.product(("kinematic", "dynamic"), ("shapes", "dense")):
        m = (
            experiment(
                [
                    "controller=paper_fl",
                    "controller.k_steer=5",
                    f"plant={plant}",
                    f"obstacles={course}",
                ]
            )
            .run()
            .metrics
        )
        rows.append(
            {
                "law": "paper k_steer=5",
                "plant": plant,
                "map": course,
                "asymmetry": "symmetric",
                "compensation": "none",
                "rms_error_steady_mm": 1e3 * m["rms_error_steady"],
                "max_error_mm": 1e3 * m["max_error"],
                "outcome": m["outcome"],
            }
        )
    frame = pd.DataFrame(rows)
    print(markdown(frame, digits=3))
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(out / "tracking_law.csv", index=False)


if __name__ == "__main__":
    main()
