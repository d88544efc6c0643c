"""Identification on simulated logs: how well ``ackermann identify`` finds robots it did not
know, and whether the identified robot predicts the true one's closed loop.

For each of ``--robots`` robots drawn from the attribution study's ranges, both sides apart
and the dead time continuous (so that neither the start nor the start grid holds the truth):
misalignment in [-2, 2] deg, dead time in [0, 0.08] s, each branch's lag in [0.01, 0.1] s and
gain in [0.7, 1], each rear wheel's torque share in [0.8, 1.2] and, on the slip plant, rear
stiffness in [0.6, 1]:

1. record ``sim.duration`` (60 s) of ``scenario=identification`` with ``sensors=typical``
   (the robot's index its seed), as ``ackermann simulate`` does;
2. identify the plant's parameters from that log, starting from the symmetric robot, as
   ``ackermann identify`` does;
3. run the closed loop on a held-out course (``obstacles=dense``, never in the log) with the
   true robot and with the identified one, and compare their ``rms_error_steady``.

Reports, per parameter, the median and 90th percentile of the error, the share within the
target, and the share of 95% intervals that cover the truth; the held-out error ratio; the
time an identification takes. Run from the repository root:

    .venv/bin/python benchmarks/identification_study.py --robots 50
    .venv/bin/python benchmarks/identification_study.py --robots 20 --plant dynamic
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from presets import compose, experiment, setup, shared  # noqa: E402

from ackermann.core.experiment import ClosedLoopExperiment  # noqa: E402
from ackermann.core.identification import IdentifySettings, Log, identify  # noqa: E402
from ackermann.core.identification.excitation import run_excitation  # noqa: E402
from ackermann.core.params import AsymmetryParams, GroundParams  # noqa: E402
from ackermann.core.population import run_population  # noqa: E402

# (parameter, the target: absolute [its unit] or relative, as the study reports it)
TARGETS = {
    "steer_misalignment_deg": ("abs", 0.1),
    "steer_dead_time": ("abs", 0.01),  # one sample
    "steer_time_constant_left": ("rel", 0.20),
    "steer_time_constant_right": ("rel", 0.20),
    "steer_gain_left": ("rel", 0.05),
    "steer_gain_right": ("rel", 0.05),
    "drive_torque_left": ("rel", 0.05),
    "drive_torque_right": ("rel", 0.05),
    "rear_stiffness_left": ("rel", 0.10),
    "rear_stiffness_right": ("rel", 0.10),
}


def draw(n: int, seed: int) -> list[AsymmetryParams]:
    rng = np.random.default_rng(seed)
    return [
        AsymmetryParams(
            steer_misalignment_deg=float(rng.uniform(-2, 2)),
            steer_dead_time=float(rng.uniform(0.0, 0.08)),
            steer_time_constant_left=float(rng.uniform(0.01, 0.1)),
            steer_time_constant_right=float(rng.uniform(0.01, 0.1)),
            steer_gain_left=float(rng.uniform(0.7, 1.0)),
            steer_gain_right=float(rng.uniform(0.7, 1.0)),
            drive_torque_left=float(rng.uniform(0.8, 1.2)),
            drive_torque_right=float(rng.uniform(0.8, 1.2)),
            rear_stiffness_left=float(rng.uniform(0.6, 1.0)),
            rear_stiffness_right=float(rng.uniform(0.6, 1.0)),
        )
        for _ in range(n)
    ]


def truth_of(a: AsymmetryParams, name: str, nominal: dict[str, float]) -> float:
    value = getattr(a, name)
    return nominal[name] if value is None else float(value)


def log_of(result, plant_kind: str) -> Log:  # noqa: ANN001
    run = result.run
    names = run.state_names
    measured = {
        n: result.measured[:, 0, i] for i, n in enumerate(names) if n != "v_y"
    }  # no sensor reads the lateral speed
    commands = np.vstack([run.commands[:, 0], np.full((1, 2), np.nan)])
    return Log(
        path="simulated",
        t=run.t,
        commands=commands,
        measured=measured,
        records=((0, len(run.t)),),
        dt=float(run.t[1] - run.t[0]),
    )


def closed_loops(asyms: list[AsymmetryParams], plant: str) -> np.ndarray:
    """rms_error_steady of each robot on the held-out course (NaN where not completed)."""
    overrides = ["obstacles=dense", f"plant={plant}"]
    base = experiment(overrides)
    s = shared(compose(overrides))
    exps = [
        ClosedLoopExperiment.create(
            base.obstacle_map,
            robot=s.robot,
            asymmetry=a,
            ground=GroundParams(),
            plant_kind=plant,
            sim=s.sim,
            surface=s.surface,
            planner=s.planner,
            gains=s.gains,
            scenario=base.scenario,
            planning=lambda *_: base.reference,
        )
        for a in asyms
    ]
    out = np.full(len(exps), np.nan)
    for delay in sorted({e.plant.delay_steps for e in exps}):
        group = [i for i, e in enumerate(exps) if e.plant.delay_steps == delay]
        pop = run_population([exps[i] for i in group])
        ok = pop.metrics["outcome"] == "completed"
        out[group] = np.where(ok, pop.metrics["rms_error_steady"], np.nan)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=50)
    parser.add_argument("--plant", default="kinematic", choices=("kinematic", "dynamic"))
    parser.add_argument("--seed", type=int, default=0, help="the draw of the robots")
    parser.add_argument("--out", type=Path, default=None, help="per-parameter rows (CSV)")
    parser.add_argument("--limit-seconds", type=float, default=0.0, help="stop drawing after")
    parser.add_argument(
        "--summarize", action="store_true", help="print the tables of the rows --out holds"
    )
    args = parser.parse_args()
    if args.summarize:
        summarize(args.out or Path(f"results/identification_study_{args.plant}.csv"), args.plant)
        return
    robots = draw(args.robots, args.seed)
    settings = IdentifySettings()
    names = settings.fitted(args.plant)
    rows = []
    study_began = time.perf_counter()
    identified: list[AsymmetryParams] = []
    seconds = []
    for i, truth in enumerate(robots):
        overrides = [
            "scenario=identification",
            "sensors=typical",
            f"plant={args.plant}",
            f"seed={i}",
            *(f"asymmetry.{k}={v}" for k, v in dataclasses.asdict(truth).items() if v is not None),
        ]
        s = setup(overrides)
        assert s.excitation is not None
        result = run_excitation(
            s.excitation,
            s.plant,
            s.robot,
            duration=s.sim.duration,
            initial=s.plant.initial_state(1, v_x=s.sim.v_x0),
            noise=s.shared.sensors.pack(i, 0, gyro=args.plant == "dynamic"),
        )
        began = time.perf_counter()
        fit = identify(
            log_of(result, args.plant), s.robot, AsymmetryParams(), s.ground, args.plant, settings
        )
        seconds.append(time.perf_counter() - began)
        identified.append(fit.asymmetry)
        nominal = {
            "steer_time_constant_left": s.robot.steer_time_constant,
            "steer_time_constant_right": s.robot.steer_time_constant,
            "steer_gain_left": s.robot.steer_gain,
            "steer_gain_right": s.robot.steer_gain,
        }
        for e in fit.estimates:
            t = truth_of(truth, e.name, nominal)
            rows.append(
                {
                    "robot": i,
                    "parameter": e.name,
                    "truth": t,
                    "value": e.value,
                    "ci_low": e.ci_low,
                    "ci_high": e.ci_high,
                    "identifiable": e.identifiable,
                }
            )
        print(f"robot {i}: identified in {seconds[-1]:.1f} s", flush=True)
        if args.limit_seconds and time.perf_counter() - study_began > args.limit_seconds:
            print(f"stopping after {i + 1} robots (--limit-seconds)")
            robots = robots[: i + 1]
            break
    true_rms = closed_loops(robots, args.plant)
    fitted_rms = closed_loops(identified, args.plant)
    ratio = fitted_rms / true_rms
    args.out = args.out or Path(f"results/identification_study_{args.plant}.csv")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    import csv  # noqa: PLC0415

    with args.out.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    with args.out.with_name(args.out.stem + "_heldout.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["robot", "rms_error_steady_true", "rms_error_steady_identified", "identify_seconds"]
        )
        w.writerows(zip(range(len(robots)), true_rms, fitted_rms, seconds, strict=True))
    report(rows, names, args.plant, ratio, seconds)


def report(
    rows: list[dict],
    names: tuple[str, ...],
    plant: str,
    ratio: np.ndarray,
    seconds: list[float],
) -> None:
    """The study's tables: per parameter, the drive's total, the held-out ratio, the time."""
    robots = sorted({int(r["robot"]) for r in rows})
    print(
        f"\n{len(robots)} robots, {plant} plant, 60 s of scenario=identification with "
        "sensors=typical each\n"
    )
    print(
        "| parameter | target | median error | 90th pct error | within target | "
        "95% CI covers | pinned |"
    )
    print("|---|---|---|---|---|---|---|")
    covered_all, counted = 0, 0
    for name in names:
        sel = [r for r in rows if r["parameter"] == name]
        truth = np.array([r["truth"] for r in sel])
        value = np.array([r["value"] for r in sel])
        lo = np.array([r["ci_low"] for r in sel])
        hi = np.array([r["ci_high"] for r in sel])
        kind, tol = TARGETS[name]
        err = np.abs(value - truth) / (np.abs(truth) if kind == "rel" else 1.0)
        cover = (lo <= truth) & (truth <= hi)
        pinned = np.array([r["identifiable"] for r in sel])
        covered_all += int(cover.sum())
        counted += cover.size
        unit = "" if kind == "rel" else (" deg" if name.endswith("_deg") else " s")

        def fmt(v: float, kind: str = kind, unit: str = unit) -> str:
            return f"{100 * v:.2g}%" if kind == "rel" else f"{v:.3g}{unit}"

        print(
            f"| {name} | {fmt(tol)} | {fmt(float(np.median(err)))} | "
            f"{fmt(float(np.quantile(err, 0.9)))} | {np.mean(err <= tol):.0%} | "
            f"{np.mean(cover):.0%} | {np.mean(pinned):.0%} |"
        )
    print(f"\nall parameters: 95% intervals cover the truth for {covered_all / counted:.0%}")
    shares = ("drive_torque_left", "drive_torque_right")
    if all(n in names for n in shares):  # the mean: what the no-slip plant's file takes
        mean = {
            key: np.array(
                [
                    np.mean(
                        [
                            float(r[key])
                            for r in rows
                            if int(r["robot"]) == i and r["parameter"] in shares
                        ]
                    )
                    for i in robots
                ]
            )
            for key in ("truth", "value")
        }
        err = np.abs(mean["value"] / mean["truth"] - 1.0)
        print(
            f"the drive's total (the torque shares' mean): error median {np.median(err):.2%}, "
            f"90th pct {np.quantile(err, 0.9):.2%}, largest {err.max():.2%}"
        )
    ok = np.isfinite(ratio)
    dev = np.abs(ratio[ok] - 1.0)
    print(
        f"held-out course (obstacles=dense): identified / true rms_error_steady, median "
        f"{np.median(ratio[ok]):.3f}, within 10% for {np.mean(dev <= 0.10):.0%} of "
        f"{ok.sum()} robots (largest deviation {dev.max():.1%})"
    )
    if seconds:
        print(
            f"identify on a 60-s log: median {np.median(seconds):.1f} s, largest "
            f"{np.max(seconds):.1f} s (2 threads)"
        )


def summarize(out: Path, plant: str) -> None:
    """:func:`report` from the rows an earlier run wrote (``out`` and its ``_heldout.csv``)."""
    import csv  # noqa: PLC0415

    with out.open(newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for key in ("truth", "value", "ci_low", "ci_high"):
            r[key] = float(r[key])
        r["identifiable"] = r["identifiable"] == "True"
    with out.with_name(out.stem + "_heldout.csv").open(newline="") as f:
        held = list(csv.DictReader(f))
    ratio = np.array(
        [float(h["rms_error_steady_identified"]) / float(h["rms_error_steady_true"]) for h in held]
    )
    seconds = [float(h["identify_seconds"]) for h in held if h.get("identify_seconds")]
    names = tuple(dict.fromkeys(r["parameter"] for r in rows))
    report(rows, names, plant, ratio, seconds)


if __name__ == "__main__":
    main()
