"""Which asymmetry matters? Global (Sobol) and one-at-a-time attribution of the tracking error
to every asymmetry knob.

1. For each map (shapes, dense) and plant (kinematic, dynamic): ``ackermann sweep --batch
   --samples N --method sobol`` over the knobs below and mu, so N (k + 2) robots per course;
   the first-order (S1) and total (ST) Sobol indices of ``rms_error_steady`` and ``max_error``
   come from the command's own ``sensitivity.csv`` (SALib).
2. One at a time: each mechanism alone at the asymmetric preset's value, against the
   symmetric robot, on every map and plant (mu = 0.8, flat floor), and the whole preset.

Ranges, for a small robot like the paper's (1.4 kg, 0.25 m wheelbase, a hobby servo):
- ``steer_misalignment_deg`` +-2 deg: a toe/centring error of a hobby servo horn is one
  spline tooth, about 1.5-2 deg (the preset's 1.5 deg);
- ``steer_dead_time`` 0-0.08 s in whole samples: a 50 Hz servo frame and its processing give
  20-40 ms, a bus and scheduler up to 80 ms;
- ``steer_time_constant_right`` 0.01-0.1 s and ``steer_gain_right`` 0.7-1.0: the paper's own
  direction-dependent lag and gain (eq. 7; its 0.1 s and 0.8 are the ends of the ranges);
- ``drive_torque_right`` 0.8-1.2: +-20% between two brushed motors or wheel radii;
- ``rear_stiffness_right`` 0.6-1.0: the paper's unequal slip stiffness (its 0.8 in the middle),
  a worn or under-inflated tire;
- ``friction`` 0.1-0.9: Table 5.

Run: ``python benchmarks/asymmetry_attribution.py [--samples 64]`` (about 5 minutes on 2
cores at 64); prints Markdown tables and writes ``results/benchmarks/asymmetry_attribution/``
(each sweep, ``sobol.csv``, ``one_at_a_time.csv``, ``by_dead_time.csv``).
"""

from __future__ import annotations

import argparse
import itertools
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
from presets import experiment, markdown

KNOBS = {
    "asymmetry.steer_misalignment_deg": "interval(-2,2)",
    "asymmetry.steer_dead_time": "choice(0,0.01,0.02,0.03,0.04,0.05,0.06,0.07,0.08)",
    "asymmetry.steer_time_constant_right": "interval(0.01,0.1)",
    "asymmetry.steer_gain_right": "interval(0.7,1.0)",
    "asymmetry.drive_torque_right": "interval(0.8,1.2)",
    "asymmetry.rear_stiffness_right": "interval(0.6,1.0)",
    "friction": "interval(0.1,0.9)",
}
PRESET = {  # the asymmetric preset's value of each mechanism (conf/asymmetry/asymmetric.yaml)
    "misalignment 1.5 deg": "asymmetry.steer_misalignment_deg=1.5",
    "dead time 0.05 s": "asymmetry.steer_dead_time=0.05",
    "right lag 0.05 s": "asymmetry.steer_time_constant_right=0.05",
    "right gain 0.85": "asymmetry.steer_gain_right=0.85",
    "right torque 0.9": "asymmetry.drive_torque_right=0.9",
    "right rear stiffness 0.8": "asymmetry.rear_stiffness_right=0.8",
}
COURSES = list(itertools.product(("shapes", "dense"), ("kinematic", "dynamic")))


def sobol(out: Path, samples: int) -> pd.DataFrame:
    frames = []
    for m, plant in COURSES:
        sweep = out / f"sobol-{m}-{plant}"
        cmd = [
            str(Path(sys.executable).parent / "ackermann"),
            "sweep",
            "--batch",
            "--samples",
            str(samples),
            "--method",
            "sobol",
            "--sample-seed",
            "1",
            f"obstacles={m}",
            f"plant={plant}",
            *(f"{k}={v}" for k, v in KNOBS.items()),
            f"hydra.sweep.dir={sweep}",
        ]
        subprocess.run(
            cmd,
            check=True,
            stdout=subprocess.DEVNULL,
            env={**os.environ, "ACKERMANN_RESULTS": str(out)},
        )
        table = pd.read_csv(sweep / "sensitivity.csv")
        table.insert(0, "plant", plant)
        table.insert(0, "map", m)
        frames.append(table)
    return pd.concat(frames)


def one_at_a_time() -> pd.DataFrame:
    rows = []
    for m, plant in COURSES:
        base = experiment([f"obstacles={m}", f"plant={plant}"]).run().metrics
        for name, override in [*PRESET.items(), ("whole preset", "asymmetry=asymmetric")]:
            got = experiment([f"obstacles={m}", f"plant={plant}", override]).run().metrics
            rows.append(
                {
                    "map": m,
                    "plant": plant,
                    "mechanism": name,
                    "rms_error_steady": got["rms_error_steady"],
                    "ratio": got["rms_error_steady"] / base["rms_error_steady"],
                    "outcome": got["outcome"],
                }
            )
    return pd.DataFrame(rows)


LIMIT_CYCLE = 0.1  # [m/s^2] a_lat_oscillation of a limit cycle (benchmarks/limit_cycle.py)


def by_dead_time(out: Path) -> pd.DataFrame:
    """Per course and drawn dead time: the median steady error and the robots whose lateral
    acceleration oscillates as in a limit cycle, from each sweep's summary.csv."""
    rows = []
    for m, plant in COURSES:
        summary = pd.read_csv(out / f"sobol-{m}-{plant}" / "summary.csv")
        for dead, group in summary.groupby("asymmetry.steer_dead_time"):
            rows.append(
                {
                    "map": m,
                    "plant": plant,
                    "dead_time": dead,
                    "median_rms_error_steady_mm": 1e3 * group.rms_error_steady.median(),
                    "cycling": int((group.a_lat_oscillation > LIMIT_CYCLE).sum()),
                    "robots": len(group),
                }
            )
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=64, help="Sobol base samples N per course")
    args = ap.parse_args()
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out = out / "asymmetry_attribution"
    out.mkdir(parents=True, exist_ok=True)
    table = sobol(out, args.samples)
    table.to_csv(out / "sobol.csv", index=False)
    for metric in ("rms_error_steady", "max_error"):
        print(
            f"\n## Sobol indices of {metric} (N = {args.samples}, {len(KNOBS) + 2} N robots "
            "a course)\n"
        )
        part = table[table.metric == metric].copy()
        part["parameter"] = part.parameter.str.replace("asymmetry.", "", regex=False)
        wide = part.pivot_table(index="parameter", columns=["map", "plant"], values="ST")
        wide.columns = [f"ST {m} {p}" for m, p in wide.columns]
        print(markdown(wide.reset_index(), digits=3))
    oat = one_at_a_time()
    oat.to_csv(out / "one_at_a_time.csv", index=False)
    print("\n## One at a time: each mechanism alone, rms_error_steady / the symmetric robot's\n")
    wide = oat.pivot_table(index="mechanism", columns=["map", "plant"], values="ratio", sort=False)
    wide.columns = [f"{m} {p}" for m, p in wide.columns]
    print(markdown(wide.reset_index(), digits=2))
    dead = by_dead_time(out)
    dead.to_csv(out / "by_dead_time.csv", index=False)
    print(
        f"\n## By dead time: robots in a limit cycle (a_lat_oscillation > {LIMIT_CYCLE} "
        "m/s^2) of those drawn\n"
    )
    dead["cell"] = dead.cycling.astype(str) + " / " + dead.robots.astype(str)
    wide = dead.pivot_table(
        index="dead_time", columns=["map", "plant"], values="cell", aggfunc="first"
    )
    wide.columns = [f"{m} {p}" for m, p in wide.columns]
    print(markdown(wide.reset_index(), digits=2))
    print(f"\nwritten: {out}")


if __name__ == "__main__":
    main()
