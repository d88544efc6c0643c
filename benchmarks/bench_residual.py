"""Cost of the residual network in the loop: one 100-s run of obstacles=dense (10,000 steps at
T = 0.01 s), on the no-slip and the slip plant, with no compensation, with the compiled
residual network (13 -> 16 -> 8 -> 4 on the paper's features and 23 -> 16 -> 8 -> 4 on the
extended set), with the disturbance observer and integral action, and for comparison the
same network in PyTorch called from a per-step Python hook (what the loop avoids). Warm
timings, best of 5; per step and per robot. Untrained random weights: the cost does not
depend on their values.

Run: ``python benchmarks/bench_residual.py``.
"""

from __future__ import annotations

import time

import numpy as np
from presets import experiment

from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.residual import FEATURE_SETS, Network, feature_ids, features_at


def _network(names, hidden=(16, 8), seed=0):
    rng = np.random.default_rng(seed)
    widths = [len(names), *hidden, 4]
    layers = [
        (rng.normal(0, 0.3, (widths[i + 1], widths[i])), np.zeros(widths[i + 1]))
        for i in range(len(widths) - 1)
    ]
    return Network(
        names,
        layers,
        False,
        np.zeros(len(names)),
        np.ones(len(names)),
        np.zeros(4),
        np.full(4, 1e-6),
    )


def _best(fn, repeat=5):
    fn()  # compile / load the cached kernels
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    for plant in ("kinematic", "dynamic"):
        bench(plant)


def bench(plant_kind: str) -> None:
    exp = experiment(["obstacles=dense", "asymmetry=asymmetric", f"plant={plant_kind}"])
    plant, law = exp.plant, exp.law
    refs, x0 = exp.references(), exp.initial_state()
    steps = refs.shape[1] - 1
    rows = [("none (compiled loop)", _best(lambda: run_closed_loop(plant, law, x0, refs)))]
    for label, names in (("paper", FEATURE_SETS["paper"]), ("extended", FEATURE_SETS["extended"])):
        net = _network(names)
        comp = Compensation(source="network")
        rows.append(
            (
                f"residual network, {label} features ({len(names)})",
                _best(
                    lambda net=net, comp=comp: run_closed_loop(
                        plant, law, x0, refs, compensation=comp, network=net
                    )
                ),
            )
        )
    rows.append(
        (
            "disturbance observer",
            _best(
                lambda: run_closed_loop(
                    plant, law, x0, refs, compensation=Compensation(source="observer")
                )
            ),
        )
    )
    rows.append(
        (
            "integral action",
            _best(
                lambda: run_closed_loop(
                    plant, law, x0, refs, compensation=Compensation(integral_gain=0.6)
                )
            ),
        )
    )
    import torch

    names = FEATURE_SETS["extended"]
    ids = feature_ids(names)
    model = torch.nn.Sequential(
        torch.nn.Linear(len(names), 16),
        torch.nn.Tanh(),
        torch.nn.Linear(16, 8),
        torch.nn.Tanh(),
        torch.nn.Linear(8, 4),
    )
    applied = np.zeros((steps, 1, 2))
    feats = np.empty(len(names))

    def hook(k, states, references, commands):
        features_at(
            states[0],
            references[0],
            commands[0, 0],
            commands[0, 1],
            applied,
            k,
            0,
            ids,
            law.nominal,
            plant.kind == "dynamic",
            np.zeros((3, 4)),
            feats,
        )
        with torch.no_grad():
            model(torch.from_numpy(feats[None]).float())
        applied[k] = commands
        return np.zeros((1, 2))

    rows.append(
        (
            "PyTorch network from a per-step Python hook",
            _best(lambda: run_closed_loop(plant, law, x0, refs, correction=hook), repeat=2),
        )
    )
    base = rows[0][1]
    print(f"obstacles=dense, plant={plant.kind}, {steps} steps, one robot, warm, best of 5:")
    for label, t in rows:
        print(f"  {label:46s} {t * 1e3:8.1f} ms  {t / steps * 1e6:6.2f} us/step  {t / base:5.2f}x")


if __name__ == "__main__":
    main()
