"""A learning agent on ``ackermann/Track-v0``: the cross-entropy method over a linear residual
policy on top of the default tracker, against the tracker alone.

The policy adds to the tracker's steering-rate command ``infos["tracker_action"]`` a linear
function of the observation's reference preview (the left offsets of the reference 0, 0.25,
0.5 and 1 s ahead, in the robot's frame) and a constant: five weights. Each iteration draws
``--candidates`` weight vectors from a Gaussian, runs each on the same ``--robots`` robots
(one vector env of candidates x robots, every robot stepped in one compiled call), keeps the
best quarter by mean episode return and refits the Gaussian. The robots are drawn per
episode from misalignment and right-branch steering ranges (domain randomisation) on the
shapes course, without compensation: the residual has a bias to learn.

Reports the mean return and ``rms_error_steady`` of the tracker alone and with the learned
residual, on the training robots and on held-out robots (another seed).

Run: ``python benchmarks/env_policy_search.py [--iterations 8] [--candidates 16] [--robots 8]``
(about 2 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ackermann.env import TrackVectorEnv

OVERRIDES = ["obstacles=shapes", "sim.duration=55"]
RANGES = {
    "steer_misalignment_deg": [-2.0, 2.0],
    "steer_time_constant_right": [0.01, 0.1],
    "steer_gain_right": [0.7, 1.0],
}
PREVIEW_LEFT = [7, 9, 11, 13]  # the preview's left offsets in the observation (kinematic plant)


def episode(weights: np.ndarray, repeat: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(return, rms_error_steady) of each robot: ``weights`` (C, 5), each candidate on
    ``repeat`` robots of the draw ``seed``."""
    n = weights.shape[0] * repeat
    env = TrackVectorEnv(
        n, OVERRIDES, asymmetry_ranges=RANGES, evaluate=True, home_ends_episode=False
    )
    w = np.repeat(weights, repeat, axis=0)
    obs, infos = env.reset(seed=seed)
    # the same robots for every candidate: each block of ``repeat`` robots draws alike
    env.params[:] = np.tile(env.params[:repeat], (weights.shape[0], 1))
    env.substeps[:] = np.tile(env.substeps[:repeat], weights.shape[0])
    returns = np.zeros(n)
    done = np.zeros(n, dtype=bool)
    errors = np.full(n, np.nan)
    while not done.all():
        features = np.column_stack([obs[:, PREVIEW_LEFT], np.ones(n)])
        actions = infos["tracker_action"].copy()
        actions[:, 0] += (features * w).sum(axis=1)
        obs, rewards, terminated, truncated, infos = env.step(actions)
        returns += np.where(done, 0.0, rewards)
        ended = (terminated | truncated) & ~done
        for b in np.flatnonzero(ended):
            errors[b] = infos["metrics"][b]["rms_error_steady"]
        done |= ended
    return returns, errors


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--candidates", type=int, default=16)
    parser.add_argument("--robots", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    mean, std = np.zeros(5), np.full(5, 0.5)
    elite = max(2, args.candidates // 4)
    t0 = time.perf_counter()
    for it in range(args.iterations):
        candidates = mean + std * rng.standard_normal((args.candidates, 5))
        returns, _ = episode(candidates, args.robots, seed=100)
        score = returns.reshape(args.candidates, args.robots).mean(axis=1)
        best = candidates[np.argsort(score)[-elite:]]
        mean, std = best.mean(axis=0), best.std(axis=0) + 0.02
        print(
            f"{time.perf_counter() - t0:5.0f} s  iteration {it + 1}: best mean return "
            f"{score.max():.3f}, elite mean {np.sort(score)[-elite:].mean():.3f}",
            flush=True,
        )
    print(f"\nlearned weights (preview 0, 0.25, 0.5, 1 s; bias): {np.round(mean, 4).tolist()}\n")
    print("| robots | policy | mean return | mean rms_error_steady [mm] |\n|---|---|---|---|")
    for label, seed in (("training", 100), ("held-out", 200)):
        pair = np.vstack([np.zeros(5), mean])
        returns, errors = episode(pair, args.robots * 4, seed=seed)
        r, e = returns.reshape(2, -1), errors.reshape(2, -1)
        for name, j in (("tracker", 0), ("tracker + learned residual", 1)):
            print(f"| {label} | {name} | {r[j].mean():.3f} | {1e3 * np.nanmean(e[j]):.2f} |")


if __name__ == "__main__":
    main()
