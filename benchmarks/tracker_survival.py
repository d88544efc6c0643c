"""Which tracker survives asymmetry? Every shipped tracker on the same held-out robots.

Trackers (``controller=...``): the flatness law (the default, sideslip dynamics), the paper's
flatness law (``paper_fl``), pure pursuit, Stanley and LQR, each with its shipped keys, all
on the nominal (symmetric) model: what a user who has not identified the robot runs.

Robots: ``--robots`` (200) drawn from the asymmetry ranges of ``asymmetry_attribution.py``
(misalignment, dead time, right-branch lag and gain, drive split, rear stiffness) with the
held-out seed of ``residual_transfer.py``, each with its own start offset and noise stream;
both shipped maps, both plants, mu = 0.8, flat floor. Conditions: exact sensors or
``sensors=typical`` with the Kalman estimator, each without compensation and with
``compensation=observer``.

For each tracker, map, plant and condition: the mean ``rms_error_steady`` [mm] of the
asymmetric robots with a 95% bootstrap interval (robots resampled), the same tracker's mean
on the symmetric robot (same starts, same noise streams), the ratio of the two (paired by
robot: what the asymmetry costs that tracker) and the share of runs that completed the course
(no collision, home).

Run: ``python benchmarks/tracker_survival.py [--robots 200] [--figure
docs/img/tracker_survival.png]`` (about 15 minutes on 2 cores). Prints Markdown tables;
writes ``results/benchmarks/tracker_survival.csv``.
"""

from __future__ import annotations

import argparse
import itertools
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
from presets import compose, experiment, markdown, shared

from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.params import AsymmetryParams, GroundParams
from ackermann.core.population import run_population
from ackermann.core.training_data import draw_asymmetry

RANGES = {  # asymmetry_attribution.py's ranges (as residual_transfer.py's)
    "steer_misalignment_deg": [-2.0, 2.0],
    "steer_dead_time": [0.0, 0.08],
    "steer_time_constant_right": [0.01, 0.1],
    "steer_gain_right": [0.7, 1.0],
    "drive_torque_right": [0.8, 1.2],
    "rear_stiffness_right": [0.6, 1.0],
}
EVAL_SEED = 20261215  # residual_transfer.py's held-out draw
DT = 0.01
DURATION = 60.0  # [s] both courses arrive by 52 s
START = ["scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.2"]
TRACKERS = {  # label -> controller preset
    "flatness (sideslip)": "feedback_linearization",
    "flatness (paper)": "paper_fl",
    "pure pursuit": "pure_pursuit",
    "Stanley": "stanley",
    "LQR": "lqr",
}
CONDITIONS = {  # label -> overrides
    "exact": [],
    "exact + observer": ["compensation=observer"],
    "noisy + estimator": ["sensors=typical", "estimator=kalman"],
    "noisy + estimator + observer": [
        "sensors=typical",
        "estimator=kalman",
        "compensation=observer",
    ],
}
MAPS = ("shapes", "dense")
PLANTS = ("kinematic", "dynamic")


def robots(n: int) -> list[AsymmetryParams]:
    rng = np.random.default_rng(EVAL_SEED)
    return [draw_asymmetry(rng, AsymmetryParams(), RANGES, DT) for _ in range(n)]


def evaluate(overrides: list[str], asyms: list[AsymmetryParams]) -> tuple[np.ndarray, np.ndarray]:
    """(rms_error_steady [m], completed) of each robot under ``overrides`` (NaN error where
    a run diverged)."""
    base = experiment(overrides)
    s = shared(compose(overrides))
    exps = [
        ClosedLoopExperiment.create(
            base.obstacle_map,
            robot=s.robot,
            asymmetry=a,
            ground=GroundParams(),
            plant_kind=s.kind,
            sim=s.sim,
            surface=s.surface,
            planner=s.planner,
            gains=s.gains,
            scenario=base.scenario,
            compensation=base.compensation,
            seed=i,
            sensors=base.sensors,
            estimator=base.estimator,
            planning=lambda *_: base.reference,
        )
        for i, a in enumerate(asyms)
    ]
    error = np.full(len(exps), np.nan)
    completed = np.zeros(len(exps), dtype=bool)
    for delay in sorted({e.plant.delay_steps for e in exps}):
        group = [i for i, e in enumerate(exps) if e.plant.delay_steps == delay]
        m = run_population([exps[i] for i in group]).metrics
        error[group] = np.where(np.isfinite(m["rms_error_steady"]), m["rms_error_steady"], np.nan)
        completed[group] = (
            (m["outcome"] == "completed") & (m["collisions"] == 0) & m["returned_home"]
        )
    return error, completed


def interval(values: np.ndarray, reps: int = 2000, seed: int = 0) -> tuple[float, float]:
    """The 95% bootstrap interval of the mean of ``values`` (finite ones), robots resampled."""
    rng = np.random.default_rng(seed)
    v = values[np.isfinite(values)]
    means = [v[rng.integers(v.size, size=v.size)].mean() for _ in range(reps)]
    low, high = np.percentile(means, [2.5, 97.5])
    return float(low), float(high)


def figure(table: pd.DataFrame, path: Path) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullFormatter  # noqa: PLC0415

    plt.rcParams.update({"font.size": 8})
    fig, axes = plt.subplots(
        len(PLANTS), len(MAPS), figsize=(10.0, 6.5), layout="constrained", dpi=200, sharex=True
    )
    labels = list(TRACKERS)
    conditions = list(CONDITIONS)
    width = 0.8 / len(conditions)
    colours = plt.get_cmap("tab10")
    for (r, plant), (c, course) in itertools.product(enumerate(PLANTS), enumerate(MAPS)):
        ax = axes[r, c]
        for j, cond in enumerate(conditions):
            rows = table[
                (table["plant"] == plant) & (table["map"] == course) & (table.condition == cond)
            ]
            rows = rows.set_index("tracker").loc[labels]
            x = np.arange(len(labels)) + (j - (len(conditions) - 1) / 2) * width
            err = [rows.mean_mm - rows.low_mm, rows.high_mm - rows.mean_mm]
            ax.bar(x, rows.mean_mm, width, yerr=err, capsize=1.5, color=colours(j), label=cond)
            ax.scatter(
                x,
                rows.symmetric_mm,
                marker="_",
                color="k",
                s=40,
                zorder=3,
                label="symmetric robot" if j == 0 else None,
            )
        ax.set_yscale("log")
        ax.yaxis.set_major_locator(FixedLocator([0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100]))
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"{plant} plant, {course} map")
        ax.set_ylabel("rms_error_steady [mm]")
        ax.set_xticks(np.arange(len(labels)), labels, rotation=20, ha="right")
        ax.grid(axis="y", which="both", alpha=0.3)
    handles, names = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=len(names), frameon=False)
    fig.suptitle(
        f"Tracking error of {int(table.robots.iloc[0])} held-out asymmetric robots per tracker "
        "(bars: mean with 95% interval; dashes: the symmetric robot)"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    fig.savefig(path.with_suffix(".svg"))
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=200)
    parser.add_argument("--figure", type=Path, default=None)
    parser.add_argument("--replot", type=Path, default=None, help="draw --figure from this CSV")
    args = parser.parse_args()
    if args.replot:
        figure(pd.read_csv(args.replot), args.figure or Path("tracker_survival.png"))
        return
    asyms = robots(args.robots)
    symmetric = [AsymmetryParams()] * args.robots
    rows = []
    t0 = time.perf_counter()
    for plant, course, (label, preset), (cond, extra) in itertools.product(
        PLANTS, MAPS, TRACKERS.items(), CONDITIONS.items()
    ):
        overrides = [
            f"controller={preset}",
            f"obstacles={course}",
            f"plant={plant}",
            f"sim.duration={DURATION}",
            *START,
            *extra,
        ]
        error, done = evaluate(overrides, asyms)
        base, _ = evaluate(overrides, symmetric)
        both = np.isfinite(error) & np.isfinite(base)
        low, high = interval(error)
        rows.append(
            {
                "plant": plant,
                "map": course,
                "tracker": label,
                "condition": cond,
                "robots": args.robots,
                "mean_mm": 1e3 * float(np.nanmean(error)),
                "low_mm": 1e3 * low,
                "high_mm": 1e3 * high,
                "symmetric_mm": 1e3 * float(np.nanmean(base)),
                "ratio": float(error[both].mean() / base[both].mean()),
                "completed": float(done.mean()),
            }
        )
        print(f"{time.perf_counter() - t0:6.0f} s  {plant} {course} {label}: {cond}", flush=True)
    table = pd.DataFrame(rows)
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "tracker_survival.csv", index=False)
    for plant, course in itertools.product(PLANTS, MAPS):
        part = table[(table["plant"] == plant) & (table["map"] == course)]
        print(f"\n### {plant} plant, {course} map\n")
        print(markdown(part.drop(columns=["plant", "map", "robots"]), digits=3))
    if args.figure:
        figure(table, args.figure)


if __name__ == "__main__":
    main()
