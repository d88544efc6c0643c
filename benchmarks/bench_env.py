"""Throughput of ``ackermann/Track-v0``'s vector env: robot-steps per second at several
``num_envs``, stepping with the tracker's own commands (``infos["tracker_action"]``) on the
shapes course, no-slip plant, compiled code warm; against the closed loop itself
(``run_closed_loop``, the same robots and steps in one compiled call) and against the plant
alone (``Plant.rollout`` of the same number of robots and steps under held commands),
measured in the same run. Each env step is three compiled calls over every robot and a few
numpy lines.

Run: ``python benchmarks/bench_env.py [--steps 2000]`` (under a minute once compiled).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ackermann.core.closed_loop import run_closed_loop
from ackermann.env import TrackVectorEnv


def env_rate(n: int, steps: int) -> float:
    env = TrackVectorEnv(n, ["obstacles=shapes"])
    _, infos = env.reset(seed=0)
    env.step(infos["tracker_action"])  # warm
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, _, _, infos = env.step(infos["tracker_action"])
    return n * steps / (time.perf_counter() - t0)


def loop_rate(n: int, steps: int) -> float:
    env = TrackVectorEnv(1, ["obstacles=shapes"])
    e = env.experiment
    refs = np.repeat(e.references()[:, : steps + 1], n, axis=0)
    x0 = np.repeat(e.initial_state(), n, axis=0)
    run_closed_loop(e.plant, e.law, x0[:1], refs[:1, :11], record=())  # warm
    t0 = time.perf_counter()
    run_closed_loop(e.plant, e.law, x0, refs, record=())
    return n * steps / (time.perf_counter() - t0)


def rollout_rate(n: int, steps: int) -> float:
    env = TrackVectorEnv(1, ["obstacles=shapes"])
    plant = env.experiment.plant
    x0 = np.repeat(env.experiment.initial_state(), n, axis=0)
    commands = np.zeros((steps, n, 2))
    commands[..., 1] = 3.0  # [V]
    plant.rollout(x0[:1], commands[:10, :1])  # warm
    plant.rollout(x0, commands[:10])
    t0 = time.perf_counter()
    plant.rollout(x0, commands)
    return n * steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    args = parser.parse_args()
    print(
        "| num_envs | env robot-steps/s | closed loop robot-steps/s | Plant.rollout "
        "robot-steps/s | env / loop | env / rollout |"
    )
    print("|---|---|---|---|---|---|")
    for n in (1, 16, 256, 1024):
        steps = max(200, args.steps // max(1, n // 16))
        env, loop, plant = env_rate(n, steps), loop_rate(n, steps), rollout_rate(n, steps)
        print(
            f"| {n} | {env:,.0f} | {loop:,.0f} | {plant:,.0f} | {env / loop:.2f} | "
            f"{env / plant:.2f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
