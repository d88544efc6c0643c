"""Population engine speed and memory (core.population.run_population), ratios measured in one
run on this machine:

1. kinematic closed loop on ``obstacles=dense`` (100 s, 10,000 steps) at B = 1024, plain and
   with a residual network: robot-steps/s with 1 and 2 threads, metrics included, against
   the batched ``run_closed_loop`` (time-major, one thread, no metrics);
2. the same with one core held by a busy process the benchmark starts: 2 threads / 1 thread;
3. ``obstacles=dense plant=dynamic surface=table5``, 100 s, robots drawn over friction and two
   asymmetry keys: the population against running each point alone in-process
   (``ClosedLoopExperiment.run``, 16 timed and extrapolated) and against one
   ``ackermann simulate`` command per point (4 timed and extrapolated);
4. peak memory of a large population (10,000 robots x 10,000 steps by default, nothing
   recorded), in a fresh process;
5. the command itself, ``ackermann sweep --batch --samples N`` (pre-flight, shards, summary,
   figures: the whole wall time): study 3 as a command against one ``ackermann simulate``
   per point, and a 10,000-point turn-test population (against 4 turn-test commands timed
   and extrapolated).

Run: ``python benchmarks/bench_population.py [--robots 1024] [--dynamic 1000] [--big 10000]
[--turns 10000] [--only commands|throughput]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from presets import compose, experiment

from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, GroundParams
from ackermann.core.population import run_population
from ackermann.core.residual import FEATURE_SETS, Network


def robots(
    base: ClosedLoopExperiment,
    count: int,
    *,
    plant_kind: str = "kinematic",
    surface: object = None,
    sampled: bool = False,
    seed: int = 0,
) -> list[ClosedLoopExperiment]:
    """``count`` robots on ``base``'s course (its one reference shared): seeds, and where
    ``sampled``, friction and two asymmetry keys drawn uniformly."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        mu, misalign, ratio = 0.8, 0.0, 1.0
        if sampled:
            mu, misalign, ratio = rng.uniform(0.2, 0.9), rng.uniform(-2, 2), rng.uniform(0.6, 1)
        out.append(
            ClosedLoopExperiment.create(
                base.obstacle_map,
                robot=base.robot,
                plant_kind=plant_kind,  # type: ignore[arg-type]
                asymmetry=AsymmetryParams(
                    steer_misalignment_deg=misalign, rear_stiffness_right=ratio
                ),
                ground=GroundParams(friction=mu),
                sim=base.sim,
                surface=surface,  # type: ignore[arg-type]
                planner=None,
                gains=base.law.gains,
                scenario=base.scenario,
                compensation=base.compensation,
                network=base.network,
                seed=i,
                sensors=base.sensors,
                planning=lambda m, p, s, t: base.reference,
            )
        )
    return out


def timed(f: object) -> float:
    t0 = time.perf_counter()
    f()  # type: ignore[operator]
    return time.perf_counter() - t0


def network() -> Network:
    names = FEATURE_SETS["extended"]
    rng = np.random.default_rng(0)
    layers = [
        (rng.normal(0, 0.3, (16, len(names))), rng.normal(0, 0.1, 16)),
        (rng.normal(0, 0.3, (8, 16)), rng.normal(0, 0.1, 8)),
        (rng.normal(0, 1, (4, 8)), rng.normal(0, 1, 4)),
    ]
    return Network(
        names,
        layers,
        False,
        np.zeros(len(names)),
        np.full(len(names), 2.0),
        np.zeros(4),
        np.array([1e-4, 1e-4, 2e-4, 1e-4]),
    )


def busy() -> None:  # holds one core
    while True:
        pass


def throughput(count: int) -> None:
    base = experiment(["obstacles=dense"])
    net_base = ClosedLoopExperiment.create(
        base.obstacle_map,
        robot=base.robot,
        sim=base.sim,
        scenario=base.scenario,
        compensation=Compensation(source="network"),
        network=network(),
        planning=lambda m, p, s, t: base.reference,
    )
    noisy = dataclasses.replace(
        base, sensors=SensorNoise(**compose(["sensors=typical"]).values["sensors"])
    )
    for label, b in (("plain", base), ("plain, sensors=typical", noisy), ("network", net_base)):
        measure(label, b, count)


def measure(label: str, b: ClosedLoopExperiment, count: int) -> None:
    steps = len(b.reference.values) * count  # type: ignore[union-attr]
    pop = robots(b, count)
    run_population(pop[:2])  # compile / load the cache
    one, two = (timed(lambda th=th: run_population(pop, threads=th)) for th in (1, 2))
    stacked = pop[0].plant.stack([e.plant for e in pop[1:]])
    x0 = np.vstack([e.initial_state() for e in pop])
    refs = np.repeat(b.references(), count, axis=0)
    run_closed_loop(
        pop[0].plant, b.law, x0[:1], refs[:1], compensation=b.compensation, network=b.network
    )
    batch = timed(
        lambda: run_closed_loop(
            stacked, b.law, x0, refs, record=(), compensation=b.compensation, network=b.network
        )
    )
    print(
        f"{label}, B = {count}: population {steps / one / 1e6:.2f} M robot-steps/s on 1 "
        f"thread, {steps / two / 1e6:.2f} M on 2 ({one / two:.2f}x; metrics included); "
        f"batched run_closed_loop {steps / batch / 1e6:.2f} M (1 thread, no metrics)",
        flush=True,
    )
    if label != "plain":
        return
    hog = multiprocessing.Process(target=busy, daemon=True)
    hog.start()
    try:
        time.sleep(0.5)
        one_b, two_b = (timed(lambda th=th: run_population(pop, threads=th)) for th in (1, 2))
    finally:
        hog.terminate()
    print(
        f"  one core held by a busy process: 1 thread {steps / one_b / 1e6:.2f} M, "
        f"2 threads {steps / two_b / 1e6:.2f} M robot-steps/s (2 / 1 threads: "
        f"{one_b / two_b:.2f}x)",
        flush=True,
    )


def dynamic_study(count: int) -> float:
    from ackermann.core.params import SurfaceParams

    base = experiment(["obstacles=dense", "plant=dynamic", "surface=table5"])
    table5 = SurfaceParams(lateral_per_friction=0.45, yaw_per_friction=2.0)
    pop = robots(base, count, plant_kind="dynamic", surface=table5, sampled=True)
    run_population(pop[:2])
    t_pop = timed(lambda: run_population(pop))
    alone = timed(lambda: [e.run() for e in pop[:16]]) / 16
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "ackermann.cli.app",
            "simulate",
            "obstacles=dense",
            "plant=dynamic",
            "surface=table5",
        ]
        jobs = [
            timed(
                lambda i=i: subprocess.run(
                    [
                        *cmd,
                        f"seed={i}",
                        f"friction={0.2 + 0.1 * i}",
                        f"hydra.run.dir={Path(tmp) / str(i)}",
                    ],
                    check=True,
                    capture_output=True,
                )
            )
            for i in range(4)
        ]
    job = float(np.median(jobs))
    print(
        f"dynamic, dense, table5, {count} sampled robots x 100 s: population {t_pop:.1f} s; "
        f"each alone in-process {alone * count:.1f} s ({alone * count / t_pop:.1f}x); one "
        f"`ackermann simulate` per point {job * count:.0f} s ({job * count / t_pop:.0f}x)",
        flush=True,
    )
    return job


def simulate_seconds(overrides: list[str], runs: int = 4) -> float:
    """The median wall time of ``ackermann simulate`` with ``overrides`` (fresh processes)."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "ackermann.cli.app", "simulate", *overrides]
        jobs = [
            timed(
                lambda i=i: subprocess.run(
                    [*cmd, f"seed={i}", f"hydra.run.dir={Path(tmp) / str(i)}"],
                    check=True,
                    capture_output=True,
                )
            )
            for i in range(runs)
        ]
    return float(np.median(jobs))


def batch_command(label: str, args: list[str], count: int, per_point: float) -> None:
    """Time ``ackermann sweep --batch`` (all of it) against ``per_point`` s a simulate job."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "ackermann.cli.app", "sweep", "--batch", *args]
        env = {**os.environ, "ACKERMANN_RESULTS": tmp}
        wall = timed(lambda: subprocess.run(cmd, check=True, capture_output=True, env=env))
    print(
        f"{label}: `ackermann sweep --batch` {wall:.1f} s for {count} points (all of the "
        f"command); one `ackermann simulate` per point {per_point * count:.0f} s "
        f"({per_point * count / wall:.0f}x)",
        flush=True,
    )


def commands(dynamic: int, turns: int, job: float | None = None) -> None:
    study = ["obstacles=dense", "plant=dynamic", "surface=table5"]
    job = job or simulate_seconds(study)
    batch_command(
        f"{dynamic} robots, dense, dynamic, table5, 100 s",
        [
            "--samples",
            str(dynamic),
            *study,
            "friction=interval(0.2,0.9)",
            "asymmetry.steer_misalignment_deg=interval(-2,2)",
            "asymmetry.rear_stiffness_right=interval(0.6,1)",
        ],
        dynamic,
        job,
    )
    turn = ["scenario=turn_test"]
    batch_command(
        f"{turns}-point turn-test population (the default no-slip plant, 20 s)",
        [
            "--samples",
            str(turns),
            *turn,
            "friction=interval(0.2,0.9)",
            "asymmetry.rear_stiffness_right=interval(0.6,1)",
        ],
        turns,
        simulate_seconds(turn),
    )


MEMORY = """
import sys
sys.path.insert(0, {here!r})
from bench_population import robots
from presets import experiment
from ackermann.core.population import run_population

def peak():  # [MB] this process's high-water mark (VmHWM starts anew at exec; ru_maxrss not)
    line = next(s for s in open("/proc/self/status") if s.startswith("VmHWM"))
    return int(line.split()[1]) / 1024

base = experiment(["obstacles=dense"])
pop = robots(base, {count})
run_population(pop[:2])
before = peak()
run_population(pop)
print(before, peak())
"""


def memory(count: int) -> None:
    code = MEMORY.format(here=str(Path(__file__).parent), count=count)
    t0 = time.perf_counter()
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    before, after = (float(v) for v in out)
    print(
        f"{count} robots x 10,000 steps, nothing recorded: peak memory {after:.0f} MB, of "
        f"which {before:.0f} MB before the run (interpreter, libraries, kernels, the "
        f"robots' inputs); {time.perf_counter() - t0:.0f} s",
        flush=True,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", type=int, default=1024)
    ap.add_argument("--dynamic", type=int, default=1000)
    ap.add_argument("--big", type=int, default=10_000)
    ap.add_argument("--turns", type=int, default=10_000)
    ap.add_argument("--only", choices=["commands", "throughput"], default=None)
    args = ap.parse_args()
    if args.only == "commands":
        commands(args.dynamic, args.turns)
        return
    if args.only == "throughput":
        throughput(args.robots)
        return
    throughput(args.robots)
    job = dynamic_study(args.dynamic)
    memory(args.big)
    commands(args.dynamic, args.turns, job)


if __name__ == "__main__":
    main()
