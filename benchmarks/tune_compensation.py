"""A grid over the compensation's filter and integral gains, on courses the ablation never
uses: random courses of the training-data generator (another seed), never the shapes or dense
maps. It chose the defaults for the paper-era gains (3-s filter, k_i 0.3 s^-3); the shipped
ones (observer 0.44 s, k_i 3.5 s^-3) are tuned with the law's gains by ``ackermann tune``
(benchmarks/tune_defaults.sh). The residual network's filter (3 s) is still this grid's.

- The low-pass time constant of the residual estimate (``residual.filter_time_constant``,
  ``compensation.observer_time_constant``), for the oracle (a perfect network) and the
  disturbance observer, over 0, 0.3, 1, 3 and 10 s.
- Integral action: k_i over 0.15, 0.3, 0.6, 1.0 s^-3 and the clamp over 0.1, 0.3, 1.0 m s.

Criterion: the mean, over the no-slip and slip plants, symmetric and asymmetric, of
rms_error_steady (5 s to arrival) divided by the uncompensated run's, averaged over the courses.

Run: ``python benchmarks/tune_compensation.py [--courses 12]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from presets import compose, shared

from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import TrackingLaw
from ackermann.core.experiment import pad_references
from ackermann.core.params import GroundParams
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import Plant
from ackermann.core.training_data import DataSettings, plan_random_course

STEADY_START = 5.0


def courses(n: int, seed: int, robot):
    """(references (B, K+1, 6), arrival times) of n random courses."""
    settings = DataSettings(seed=seed)
    rng = np.random.default_rng(seed)
    planner = PlannerParams()
    refs: list[np.ndarray] = []
    arrivals: list[float] = []
    while len(refs) < n:
        ref = plan_random_course(rng, settings, planner, robot, 0.01, "tune")
        if ref is None:
            continue
        k = int(math.ceil((ref.arrival_time + 2.0) / 0.01))
        refs.append(ref.values[: k + 1])
        arrivals.append(ref.arrival_time)
    return pad_references(refs), np.array(arrivals)


def steady_errors(run, refs, arrivals):
    x, y = run.states[:, :, 0], run.states[:, :, 1]
    err = np.hypot(x - refs[:, :, 0].T, y - refs[:, :, 1].T)
    t = run.t[:, None]
    window = (t >= STEADY_START) & (t <= arrivals[None, :])
    return np.sqrt((err**2 * window).sum(0) / window.sum(0))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--courses", type=int, default=12)
    ap.add_argument("--seed", type=int, default=1000)
    args = ap.parse_args()
    base = shared(compose())  # the simulate defaults
    refs, arrivals = courses(args.courses, args.seed, base.robot)
    law = TrackingLaw.design(base.robot, base.gains, 0.01)
    filters = (0.0, 0.3, 1.0, 3.0, 10.0)
    integrals = [(ki, lim) for ki in (0.15, 0.3, 0.6, 1.0) for lim in (0.1, 0.3, 1.0)]
    arms = {
        f"oracle tau={f:g}": Compensation(source="oracle", filter_time_constant=f) for f in filters
    }
    arms |= {
        f"observer tau={max(f, 0.01):g}": Compensation(
            source="observer", observer_time_constant=max(f, 0.01)
        )
        for f in filters
    }
    arms |= {
        f"integral ki={ki:g} limit={lim:g}": Compensation(integral_gain=ki, integral_limit=lim)
        for ki, lim in integrals
    }
    ratios: dict[str, list[float]] = {k: [] for k in arms}
    for kind in ("kinematic", "dynamic"):
        for asym in ("symmetric", "asymmetric"):
            setup = shared(compose([f"plant={kind}", f"asymmetry={asym}"]))
            plants = Plant.create(setup.robot, setup.asymmetry, GroundParams(), kind=setup.kind)
            stacked = plants.stack([plants] * (args.courses - 1))
            initial = np.vstack(
                [
                    stacked.initial_state(
                        1,
                        x=r[0, 0],
                        y=r[0, 1],
                        psi=math.atan2(r[0, 3], r[0, 2]),
                        v_x=math.hypot(r[0, 2], r[0, 3]),
                    )
                    for r in refs
                ]
            )
            none = steady_errors(
                run_closed_loop(
                    stacked, law, initial, refs, compensation=Compensation(filter_time_constant=0.0)
                ),
                refs,
                arrivals,
            )
            print(
                f"{kind} {asym}: uncompensated rms_error_steady "
                f"{1e3 * none.mean():.1f} mm (mean of {args.courses} courses)",
                flush=True,
            )
            for label, comp in arms.items():
                e = steady_errors(
                    run_closed_loop(stacked, law, initial, refs, compensation=comp), refs, arrivals
                )
                ratios[label].append(float(np.mean(e / none)))
    print("\nmean ratio to uncompensated over (kinematic, dynamic) x (symmetric, asymmetric):")
    for label, r in ratios.items():
        cells = " ".join(f"{v:5.2f}" for v in r)
        print(f"  {label:34s} {np.mean(r):5.3f}   [{cells}]")
    for prefix in ("oracle", "observer", "integral"):
        best = min((k for k in ratios if k.startswith(prefix)), key=lambda k: np.mean(ratios[k]))
        print(f"best {prefix}: {best}")


if __name__ == "__main__":
    main()
