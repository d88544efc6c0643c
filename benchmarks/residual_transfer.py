"""Does a learned correction carry over to the next robot?

Every compensation is evaluated on the same held-out population: ``--robots`` robots (200)
drawn from the asymmetry ranges of ``asymmetry_attribution.py`` with a seed no training
uses, each with its own start offset and noise stream, on both shipped maps (no network is
trained on either: training data are random courses), no-slip plant, mu = 0.8, flat floor;
once with exact measurements (``sensors=ideal``) and once with ``sensors=typical``.

Compensations (``rms_error_steady``, 5 s to arrival, per robot):
- ``none``, ``integral``, ``observer`` (the shipped defaults), and ``observer (tuned)``: the
  observer time constant and integral action chosen on random training courses with
  another draw of robots (``tune``; never the evaluation's maps or robots);
- ``net: one robot``: ``train-residual`` on the asymmetric preset alone (one robot's
  network run on others);
- ``net: population``: ``train-residual data.asymmetry_ranges=...``, each training course
  with its own robot drawn from the ranges;
- ``net: adaptive``: the same population, ``features=adaptive`` (the measured one-step
  residual low-passed at 3, 1 and 0.3 s among the inputs, so one network can tell robots
  apart);
- ``net: adaptive, 1-s target``: the same, trained on the mean residual of the next second
  (``data.target_horizon=100``): a one-step target holds the noise of the measurement the
  features hold too, and the closed loop turns that correlation into feedback;
- ``known model + ...``: the law designed on each robot's own asymmetry
  (``controller.model=known``, what identifying the robot gives), its dead time predicted
  (``predictor=known``), with the estimator, without and with the observer;
each network trained ``--seeds`` times (5; data and training seed both) on 40 courses (the
``train-residual`` default); under noise the networks trained on exact data are run, and
the adaptive ones are also retrained on noisy data (what a robot would log). The symmetric
robot without compensation, same offsets and noise, is the reference the compensated
population is measured against.

Statistics: means over robots (and training seeds) with 95% bootstrap intervals that
resample robots and seeds; "vs observer" is the ratio of means, paired by robot.

Run: ``python benchmarks/residual_transfer.py [--robots 200] [--seeds 5] [--figure
docs/img/transfer.png]`` (about 12 minutes on 2 cores, trainings included; a second run
reuses the trained networks and datasets under ``results/benchmarks/residual_transfer``).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
from presets import compose, experiment, load_network, markdown, shared

from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import TrackingLaw
from ackermann.core.estimation import EstimatorSettings
from ackermann.core.experiment import ClosedLoopExperiment, pad_references
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, GroundParams
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import Plant
from ackermann.core.population import run_population
from ackermann.core.predictor import PredictorSettings
from ackermann.core.scenarios import ClosedLoop
from ackermann.core.training_data import DataSettings, draw_asymmetry, plan_random_course

RANGES = {  # asymmetry_attribution.py's ranges and their sources
    "steer_misalignment_deg": [-2.0, 2.0],
    "steer_dead_time": [0.0, 0.08],
    "steer_time_constant_right": [0.01, 0.1],
    "steer_gain_right": [0.7, 1.0],
    "drive_torque_right": [0.8, 1.2],
    "rear_stiffness_right": [0.6, 1.0],
}
MAPS = ("shapes", "dense")
PLANT = "kinematic"
DT = 0.01
DURATION = 60.0  # [s] both courses arrive by 52 s
EVAL_SEED = 20261215  # the held-out robots' draw
TUNE_SEED = 777  # the tuning robots' draw and courses
TRAJECTORIES = 40  # train-residual's default (and its 10,000 samples)
# each robot's start offset from its seed, as in residual_ablation.py
START = ["scenario.initial_offset=0.2", "scenario.initial_heading_offset=0.2"]
NETWORKS = {  # label -> (file name, train-residual overrides); NOISY: retrained on noisy data
    "net: one robot": ("one-robot", ["features=extended"]),
    "net: population": ("population", ["features=extended", "data.asymmetry_ranges={ranges}"]),
    "net: adaptive": ("adaptive", ["features=adaptive", "data.asymmetry_ranges={ranges}"]),
    "net: adaptive, 1-s target": (
        "adaptive-1s",
        ["features=adaptive", "data.asymmetry_ranges={ranges}", "data.target_horizon=100"],
    ),
}
NOISY = ("net: adaptive", "net: adaptive, 1-s target")
SENSORS = {
    "ideal": SensorNoise(),
    "typical": SensorNoise(**compose(["sensors=typical"]).values["sensors"]),
}


def _ranges_override() -> str:
    return "{" + ", ".join(f"{k}: [{lo:g}, {hi:g}]" for k, (lo, hi) in RANGES.items()) + "}"


def train_networks(out: Path, seeds: int) -> dict[tuple[str, str, int], Path]:
    """Every network of the study, trained by ``ackermann train-residual`` (two at a time,
    one thread each); an artifact already there is reused."""
    jobs = {}
    for sensors in SENSORS:
        for label, (slug, overrides) in NETWORKS.items():
            if sensors != "ideal" and label not in NOISY:
                continue
            for s in range(seeds):
                path = out / "networks" / f"{sensors}-{slug}-{s}.pt"
                args = [
                    f"plant={PLANT}",
                    "asymmetry=asymmetric",
                    f"sensors={sensors}",
                    f"data.seed={100 + s}",
                    f"train.seed={s}",
                    f"data.trajectories={TRAJECTORIES}",
                    f"data.samples={250 * TRAJECTORIES}",
                    f"output={path}",
                    f"hydra.run.dir={out / 'runs' / path.stem}",
                    *(o.replace("{ranges}", _ranges_override()) for o in overrides),
                ]
                jobs[(sensors, label, s)] = (path, args)
    env = {
        **os.environ,
        "ACKERMANN_RESULTS": str(out),
        "OMP_NUM_THREADS": "1",
        "NUMBA_NUM_THREADS": "1",
    }
    exe = str(Path(sys.executable).parent / "ackermann")

    def run(item: tuple[Path, list[str]]) -> None:
        path, args = item
        if not path.is_file():  # (a run directory left by a failed try is tried again)
            shutil.rmtree(out / "runs" / path.stem, ignore_errors=True)
            subprocess.run(
                [exe, "train-residual", *args], check=True, env=env, stdout=subprocess.DEVNULL
            )

    todo = [j for j in jobs.values() if not j[0].is_file()]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(2) as pool:
        list(pool.map(run, todo))
    if todo:
        print(f"trained {len(todo)} networks in {time.perf_counter() - t0:.0f} s")
    return {k: v[0] for k, v in jobs.items()}


def robots(n: int, seed: int) -> list[AsymmetryParams]:
    rng = np.random.default_rng(seed)
    return [draw_asymmetry(rng, AsymmetryParams(), RANGES, DT) for _ in range(n)]


# --- tuning the classical design on training courses -------------------------------------------


def tune(n: int, sensors: SensorNoise) -> tuple[pd.DataFrame, Compensation]:
    """The observer's time constant and integral action, chosen on ``n`` random training
    courses, each with its own robot of another draw and a start offset drawn as the
    evaluation's are: the design with the least mean rms_error_steady relative to the
    symmetric robot on the same course and start."""
    base = shared(compose([f"plant={PLANT}"]))
    rng = np.random.default_rng(TUNE_SEED)
    settings = DataSettings(seed=TUNE_SEED)
    refs, arrivals = [], []
    while len(refs) < n:
        ref = plan_random_course(rng, settings, PlannerParams(), base.robot, DT, "tune")
        if ref is not None:
            k = int(math.ceil((ref.arrival_time + 2.0) / DT))
            refs.append(ref.values[: k + 1])
            arrivals.append(ref.arrival_time)
    ref_arr, arrivals_arr = pad_references(refs), np.array(arrivals)
    asyms = robots(n, TUNE_SEED + 1)
    law = TrackingLaw.design(base.robot, base.gains, DT)
    start = ClosedLoop(initial_offset=0.2, initial_heading_offset=0.2)  # START
    designs = {"none": Compensation()}
    for tau in (0.3, 1.0, 3.0, 10.0):
        designs[f"observer tau={tau:g}"] = Compensation(
            source="observer", observer_time_constant=tau
        )
        for ki in (0.3, 1.0):
            designs[f"observer tau={tau:g} ki={ki:g}"] = Compensation(
                source="observer", observer_time_constant=tau, integral_gain=ki
            )
    for ki in (0.3, 1.0):
        designs[f"integral ki={ki:g}"] = Compensation(integral_gain=ki)

    def errors(asym_list: list[AsymmetryParams], comp: Compensation) -> np.ndarray:
        out = np.empty(n)
        plants = [Plant.create(base.robot, a, GroundParams(), kind=PLANT, dt=DT) for a in asym_list]
        for delay in sorted({p.delay_steps for p in plants}):
            group = [b for b, p in enumerate(plants) if p.delay_steps == delay]
            plant = plants[group[0]].stack([plants[b] for b in group[1:]])
            v = ref_arr[group, 0]
            # each course's start offset as the evaluation draws them (START), seeds apart
            off = np.array([start.start_offset(TUNE_SEED + b) for b in group])
            initial = plant.initial_state(
                len(group),
                x=v[:, 0] + off[:, 0],
                y=v[:, 1] + off[:, 1],
                psi=np.arctan2(v[:, 3], v[:, 2]) + off[:, 2],
                v_x=0.5,
            )
            run = run_closed_loop(
                plant,
                law,
                initial,
                np.ascontiguousarray(ref_arr[group]),
                compensation=comp,
                record=(),
                sensors=sensors,
                seed=TUNE_SEED,
                robots=group,
            )
            err = np.hypot(
                run.states[:, :, 0] - ref_arr[group, :, 0].T,
                run.states[:, :, 1] - ref_arr[group, :, 1].T,
            )
            t = run.t[:, None]
            window = (t >= 5.0) & (t <= arrivals_arr[group][None, :])
            out[group] = np.sqrt((err**2 * window).sum(0) / window.sum(0))
        return out

    symmetric = errors([AsymmetryParams()] * n, Compensation())
    rows = [
        {"design": name, "mean_ratio_to_symmetric": float(np.mean(errors(asyms, c) / symmetric))}
        for name, c in designs.items()
    ]
    table = pd.DataFrame(rows).sort_values("mean_ratio_to_symmetric")
    best = designs[table.iloc[0].design] if table.iloc[0].design != "none" else Compensation()
    return table, best


# --- the evaluation ----------------------------------------------------------------------------


def evaluate(
    map_name: str,
    asyms: list[AsymmetryParams],
    comp: Compensation,
    network,
    sensors: SensorNoise,
    extras: dict | None = None,
) -> np.ndarray:
    """rms_error_steady of each robot (NaN where a run did not complete); ``extras``: the
    ``estimator`` and ``predictor`` of ClosedLoopExperiment.create, and ``model``: the
    model the law inverts (``known``: each robot's own asymmetry)."""
    overrides = [f"obstacles={map_name}", f"plant={PLANT}", f"sim.duration={DURATION}", *START]
    base = experiment(overrides)
    s = shared(compose(overrides))
    extras = dict(extras or {})
    gains = dataclasses.replace(s.gains, model=extras.pop("model", s.gains.model))
    exps = [
        ClosedLoopExperiment.create(
            base.obstacle_map,
            robot=s.robot,
            asymmetry=a,
            ground=GroundParams(),
            plant_kind=PLANT,
            sim=s.sim,
            surface=s.surface,
            planner=s.planner,
            gains=gains,
            scenario=base.scenario,
            compensation=comp,
            network=network,
            seed=i,
            sensors=sensors,
            planning=lambda *_: base.reference,
            **extras,
        )
        for i, a in enumerate(asyms)
    ]
    out = np.full(len(exps), np.nan)
    for delay in sorted({e.plant.delay_steps for e in exps}):
        group = [i for i, e in enumerate(exps) if e.plant.delay_steps == delay]
        pop = run_population([exps[i] for i in group])
        ok = pop.metrics["outcome"] == "completed"
        out[group] = np.where(ok, pop.metrics["rms_error_steady"], np.nan)
    return out


def bootstrap(
    matrix: np.ndarray, reference: np.ndarray | None = None, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float]:
    """(mean, low, high): the 95% interval of the mean of ``matrix`` (seeds x robots) over its
    completed runs, resampling robots and seeds; with ``reference`` (robots,), of the ratio of
    means over the runs completed in both, the robots paired."""
    rng = np.random.default_rng(seed)
    m = np.atleast_2d(matrix)
    n_s, n_r = m.shape

    def stat(mm: np.ndarray, ref: np.ndarray | None) -> float:
        if ref is None:
            return float(np.nanmean(mm))
        both = np.isfinite(mm) & np.isfinite(ref)[None, :]
        refs = np.broadcast_to(ref, mm.shape)
        return float(mm[both].mean() / refs[both].mean()) if both.any() else math.nan

    est = stat(m, reference)
    draws = np.empty(reps)
    for i in range(reps):
        r = rng.integers(n_r, size=n_r)
        s = rng.integers(n_s, size=n_s)
        draws[i] = stat(m[np.ix_(s, r)], None if reference is None else reference[r])
    if np.isnan(draws).all():
        return est, math.nan, math.nan
    low, high = np.nanpercentile(draws, [2.5, 97.5])
    return est, float(low), float(high)


def figure(summary: pd.DataFrame, path: Path, n_robots: int) -> None:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.ticker import FixedLocator, NullLocator  # noqa: PLC0415

    plt.rcParams.update({"font.size": 8})
    # the figure's own dpi from the start: the layout is solved once, at the size it is saved
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 5.0), layout="constrained", dpi=200)
    # a log axis from a decade below the smallest interval to room for the notes
    left = 10.0 ** np.floor(np.log10(max(summary["low_mm"].min(), 1e-3)))
    room = 20.0 if (summary["not_completed"] > 0).any() else 2.0
    right = room * summary["high_mm"].max()
    ticks = [t for t in (0.1, 0.3, 1, 3, 10, 30, 100, 300, 1000) if left <= t <= right]
    for ax, sensors in zip(axes, SENSORS, strict=True):
        mine = summary[summary.sensors == sensors]
        methods = list(dict.fromkeys(mine.method))
        for j, m in enumerate(MAPS):
            part = mine[mine["map"] == m].set_index("method").reindex(methods)
            y = np.arange(len(methods)) + (j - 0.5) * 0.36
            mean = part["mean_mm"].to_numpy()
            err = np.vstack([mean - part["low_mm"], part["high_mm"] - mean])
            ax.barh(y, mean, height=0.34, xerr=err, capsize=2, label=f"map {m}")
            for yi, mi, lost, runs in zip(
                y, mean, part["not_completed"], part["runs"], strict=True
            ):
                if lost:
                    ax.text(
                        mi * 1.35,
                        yi,
                        f"{100 * lost / runs:.0f}% did not complete",
                        va="center",
                        fontsize=6,
                    )
        sym = mine[mine.method == "symmetric robot"]
        ax.axvline(sym.mean_mm.mean(), color="k", lw=0.8, ls="--", label="symmetric robot")
        ax.set_yticks(np.arange(len(methods)), methods, fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlim(left, right)  # room for the "did not complete" notes
        ax.xaxis.set_major_locator(FixedLocator(ticks))
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks], fontsize=8)
        ax.set_xlabel("steady RMS tracking error [mm] (log scale)", fontsize=8)
        ax.set_title(f"sensors={sensors}", fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].legend(loc="lower right", fontsize=7)
    fig.suptitle(
        f"{n_robots} held-out robots, no-slip plant, mean and 95% interval over "
        "robots and training seeds",
        fontsize=9,
    )
    for suffix in (".png", ".svg"):  # "tight": every label inside the picture, whatever its text
        fig.savefig(path.with_suffix(suffix), dpi=200, bbox_inches="tight", pad_inches=0.05)
    plt.close(fig)


robots_cache: list[AsymmetryParams] = []


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=200, help="held-out robots")
    ap.add_argument("--seeds", type=int, default=5, help="training seeds of each network")
    ap.add_argument("--tune-courses", type=int, default=60)
    ap.add_argument("--figure", type=Path, default=None, help="also write this PNG (and SVG)")
    ap.add_argument(
        "--replot", action="store_true", help="only draw --figure from the last run's summary.csv"
    )
    args = ap.parse_args()
    out = Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "benchmarks"
    out = out / "residual_transfer"
    if args.replot:
        if args.figure is None:
            ap.error("--replot draws --figure: give its path")
        figure(pd.read_csv(out / "summary.csv"), args.figure, args.robots)
        return
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    nets = train_networks(out, args.seeds)
    robots_cache[:] = robots(args.robots, EVAL_SEED)
    rows, summary, tuning = [], [], []
    for sensors_name, sensors in SENSORS.items():
        table, tuned = tune(args.tune_courses, sensors)
        table.insert(0, "sensors", sensors_name)
        tuning.append(table)
        print(f"\n## Tuning on {args.tune_courses} training courses, sensors={sensors_name}\n")
        print(markdown(table, digits=3))
        shipped = compose(["compensation=observer"]).values["compensation"]
        observer = Compensation(
            source="observer", observer_time_constant=shipped["observer_time_constant"]
        )
        kalman = {"estimator": EstimatorSettings(kind="kalman")}
        # each robot's asymmetry known to the law (as identified), its dead time predicted
        known = {"model": "known", "predictor": PredictorSettings(kind="known")}
        methods: dict[str, list[tuple]] = {
            "symmetric robot": [(Compensation(), None)],
            "none": [(Compensation(), None)],
            "integral": [(Compensation(integral_gain=shipped["integral_gain"]), None)],
            "observer": [(observer, None)],
            "observer (tuned)": [(tuned, None)],
            "observer + estimator": [(observer, None, kalman)],
            "observer + estimator + predictor (known)": [
                (observer, None, {**kalman, "predictor": PredictorSettings(kind="known")})
            ],
            "observer + estimator + predictor (identified)": [
                (observer, None, {**kalman, "predictor": PredictorSettings(kind="identified")})
            ],
            "known model + estimator + predictor (known)": [
                (Compensation(), None, {**kalman, **known})
            ],
            "known model + estimator + predictor + observer": [
                (observer, None, {**kalman, **known})
            ],
        }
        for label in NETWORKS:
            if sensors.active and label not in NOISY:
                continue
            methods[label] = [
                (
                    Compensation(source="network"),
                    load_network(str(nets[(sensors_name, label, s)]))[0],
                )
                for s in range(args.seeds)
            ]
        if sensors.active:  # the networks trained on exact measurements, run on noisy ones
            for label in NETWORKS:
                methods[f"{label}, trained exact"] = [
                    (
                        Compensation(source="network"),
                        load_network(str(nets[("ideal", label, s)]))[0],
                    )
                    for s in range(args.seeds)
                ]
        for map_name in MAPS:
            errs: dict[str, np.ndarray] = {}
            for label, arms in methods.items():
                pop = [AsymmetryParams()] * args.robots if label == "symmetric robot" else None
                errs[label] = np.vstack(
                    [
                        evaluate(
                            map_name,
                            pop or robots_cache,
                            arm[0],
                            arm[1],
                            sensors,
                            arm[2] if len(arm) > 2 else None,
                        )
                        for arm in arms
                    ]
                )
                for s, row in enumerate(errs[label]):
                    rows += [
                        {
                            "sensors": sensors_name,
                            "map": map_name,
                            "method": label,
                            "seed": s,
                            "robot": i,
                            "rms_error_steady": v,
                        }
                        for i, v in enumerate(row)
                    ]
            observer = errs["observer"][0]
            symmetric = errs["symmetric robot"][0]
            for label, m in errs.items():
                mean, low, high = bootstrap(m)
                vs_obs = bootstrap(m, observer)
                vs_sym = bootstrap(m, symmetric)
                summary.append(
                    {
                        "sensors": sensors_name,
                        "map": map_name,
                        "method": label,
                        "mean_mm": 1e3 * mean,
                        "low_mm": 1e3 * low,
                        "high_mm": 1e3 * high,
                        "vs_observer_%": 100 * (vs_obs[0] - 1),
                        "vs_observer_low_%": 100 * (vs_obs[1] - 1),
                        "vs_observer_high_%": 100 * (vs_obs[2] - 1),
                        "vs_symmetric_%": 100 * (vs_sym[0] - 1),
                        "not_completed": int(np.isnan(m).sum()),
                        "runs": int(m.size),
                    }
                )
    per_robot = pd.DataFrame(rows)
    per_robot.to_csv(out / "per_robot.csv", index=False)
    pd.concat(tuning).to_csv(out / "tuning.csv", index=False)
    table = pd.DataFrame(summary)
    table.to_csv(out / "summary.csv", index=False)
    for sensors_name in SENSORS:
        part = table[table.sensors == sensors_name]
        print(
            f"\n## rms_error_steady [mm], {args.robots} held-out robots, sensors={sensors_name}\n"
        )
        shown = part.assign(
            mean=[
                f"{a:.2f} [{b:.2f}, {c:.2f}]"
                for a, b, c in zip(part.mean_mm, part.low_mm, part.high_mm, strict=True)
            ],
            vs_observer=[
                f"{a:+.0f}% [{b:+.0f}, {c:+.0f}]"
                for a, b, c in zip(
                    part["vs_observer_%"],
                    part["vs_observer_low_%"],
                    part["vs_observer_high_%"],
                    strict=True,
                )
            ],
            vs_symmetric=[f"{a:+.0f}%" for a in part["vs_symmetric_%"]],
        )
        print(
            markdown(
                shown[
                    [
                        "map",
                        "method",
                        "mean",
                        "vs_observer",
                        "vs_symmetric",
                        "not_completed",
                        "runs",
                    ]
                ]
            )
        )
    print("\n## What the compensation leaves: error / the symmetric robot's, by dead time\n")
    knobs = pd.DataFrame([{k: getattr(a, k) for k in RANGES} for a in robots_cache])
    bins = pd.cut(
        knobs.steer_dead_time,
        [-1e-9, 0.015, 0.035, 0.055, 0.085],
        labels=["0-0.01 s", "0.02-0.03 s", "0.04-0.05 s", "0.06-0.08 s"],
    )
    left = []
    for (sensors_name, map_name), part in per_robot.groupby(["sensors", "map"], sort=False):
        mean = part.groupby(["method", "robot"]).rms_error_steady.mean().unstack()
        for method in (
            "observer",
            "observer (tuned)",
            "observer + estimator + predictor (identified)",
            "known model + estimator + predictor (known)",
            "net: adaptive, 1-s target",
        ):
            ratio = mean.loc[method] / mean.loc["symmetric robot"]
            by_bin = ratio.groupby(bins.to_numpy(), observed=True).mean()
            left.append(
                {
                    "sensors": sensors_name,
                    "map": map_name,
                    "method": method,
                    **by_bin.round(3).to_dict(),
                    "all": round(float(ratio.mean()), 3),
                }
            )
    left_table = pd.DataFrame(left)
    left_table.to_csv(out / "by_dead_time.csv", index=False)
    print(markdown(left_table, digits=3))
    print(f"\n(robots per bin: {bins.value_counts(sort=False).to_dict()})")
    if args.figure is not None:
        figure(table, args.figure, args.robots)
    print(f"\nwritten: {out} ({time.perf_counter() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
