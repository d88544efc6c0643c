"""The recorded closed loops (``data/closed_loop_golden.json``): how a case is run, recorded
and compared. Used by ``test_golden.py`` and ``data/record_golden.py``.

Every case records the platform it was made on: the CPU architecture, the CPU numba compiled
for (its name and features: ``NUMBA_CPU_NAME``/``NUMBA_CPU_FEATURES`` or the host's), the CPU
it ran on, the C library, numpy and numba. Where this machine's platform is a case's own,
the case must come out bit for bit (array digests, metrics' ``repr``). Elsewhere the last
bits of a step may differ (another machine's math library rounds otherwise) and the closed
loop carries the difference on, so a case is compared within ``REL_TOL``: sized from the
spread measured between machines and compile targets (``benchmarks/golden_spread.py``), and
tight enough that a real change fails it (``test_golden.py`` proves that with perturbed
parameters).
"""

from __future__ import annotations

import hashlib
import math
import platform
from typing import Any

import numba
import numpy as np

# Off the recording platform: code compiled for generic x86-64, x86-64-v2, -v3 and znver3 gives
# the same bits on one host, so the spread comes from the machine the code runs on (its C
# library's math functions, which pick their code by CPU at run time): the largest measured
# (benchmarks/golden_spread.py, every case, the first recording machine against this znver3
# host) is 2.8e-8 relative (a_lat_oscillation). 1e-6 leaves a factor of 36 above it, while a
# change of 1e-5 in a control gain or of 1e-4 deg in the steering misalignment moves the
# metrics by 2e-5 or more (test_golden.py fails those).
REL_TOL = 1e-6
ABS_TOL = 1e-12  # metrics that are zero on one platform and a rounding error on another

ARRAYS = ("states", "commands", "corrections", "demand", "estimates")


def _short(text: str) -> str:
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def compile_target() -> dict[str, str]:
    """The CPU numba compiles for (its name and a digest of its features) and the CPU the code
    runs on (the C library picks its math functions' code by it at run time)."""
    import llvmlite.binding as llvm

    host, host_features = llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()
    name = numba.config.CPU_NAME or host
    features = numba.config.CPU_FEATURES or host_features
    return {
        "cpu": str(name),
        "cpu_features": _short(str(features)),
        "host_cpu": str(host),
        "host_features": _short(str(host_features)),
    }


def this_platform() -> dict[str, str]:
    """What decides the last bits of a run here (the key of bit identity)."""
    libc = " ".join(platform.libc_ver()).strip() or "unknown"
    return {
        "machine": platform.machine(),
        **compile_target(),
        "libc": libc,
        "numpy": np.__version__,
        "numba": numba.__version__,
    }


def same_platform(recorded: dict[str, str]) -> bool:
    here = this_platform()
    return all(recorded.get(k) == v for k, v in here.items())


def digest(a: np.ndarray | None) -> str | None:
    if a is None:
        return None
    return hashlib.sha256(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()


def fingerprint(a: np.ndarray | None) -> dict[str, list[str]] | None:
    """Per last-axis column of an array: its mean, mean magnitude and last value (repr)."""
    if a is None:
        return None
    a = np.asarray(a, dtype=float)
    flat = a.reshape(-1, a.shape[-1]) if a.ndim > 1 else a.reshape(-1, 1)
    return {
        "mean": [repr(float(v)) for v in flat.mean(axis=0)],
        "mean_abs": [repr(float(v)) for v in np.abs(flat).mean(axis=0)],
        "last": [repr(float(v)) for v in flat[-1]],
    }


def record_arrays(arrays: dict[str, np.ndarray | None]) -> dict[str, Any]:
    return {
        "digests": {k: digest(v) for k, v in arrays.items()},
        "fingerprints": {k: fingerprint(v) for k, v in arrays.items()},
    }


def close(got: float, want: float, rel_tol: float = REL_TOL) -> bool:
    if math.isnan(want) or math.isnan(got):
        return math.isnan(want) and math.isnan(got)
    return math.isclose(got, want, rel_tol=rel_tol, abs_tol=ABS_TOL)


def metric_mismatches(
    got: dict[str, Any], want: dict[str, Any], exact: bool, rel_tol: float = REL_TOL
) -> list[str]:
    """The metrics that differ: every one by ``repr`` if ``exact``, else floats within
    ``rel_tol`` and everything else (counts, flags, outcome) exactly."""
    out = (
        [f"metrics: {sorted(set(got) ^ set(want))} on one side only"]
        if set(got) != set(want)
        else []
    )
    for key, value in want.items():
        if key not in got:
            continue
        mine = got[key]
        if exact:
            same = (repr(mine) if isinstance(mine, float) else mine) == value
        elif isinstance(mine, float) and isinstance(value, str):
            same = close(mine, float(value), rel_tol)
        else:
            same = mine == value
        if not same:
            out.append(f"{key}: {mine!r}, recorded {value}")
    return out


def array_mismatches(
    got: dict[str, np.ndarray | None], want: dict[str, Any], exact: bool, rel_tol: float = REL_TOL
) -> list[str]:
    """The arrays that differ: by digest if ``exact``; else each column's mean and last value
    within ``rel_tol`` of the column's mean magnitude, and that magnitude within ``rel_tol``."""
    out = []
    for name, array in got.items():
        if exact:
            if digest(array) != want["digests"][name]:
                out.append(f"{name}: digest differs")
            continue
        mine, theirs = fingerprint(array), want["fingerprints"][name]
        if (mine is None) != (theirs is None):
            out.append(f"{name}: recorded {'none' if theirs is None else 'an array'}")
            continue
        if mine is None:
            continue
        scale = [abs(float(v)) for v in theirs["mean_abs"]]
        for part in ("mean", "mean_abs", "last"):
            for j, (a, b) in enumerate(zip(mine[part], theirs[part], strict=True)):
                if abs(float(a) - float(b)) > rel_tol * scale[j] + ABS_TOL:
                    out.append(f"{name}[{part}, column {j}]: {a}, recorded {b}")
    return out


def run_case(overrides: str) -> tuple[dict[str, Any], dict[str, np.ndarray | None]]:
    """(metrics without sim_time, the run's arrays) of one shipped configuration."""
    from ackermann.cli.runner import compose
    from ackermann.conf.assembly import build_simulation

    setup = build_simulation(compose("simulate", overrides.split()))
    assert setup.experiment is not None
    result = setup.experiment.run()
    run = result.run
    metrics = {k: v for k, v in result.metrics.items() if k != "sim_time"}
    arrays = {
        "states": run.states,
        "commands": run.commands,
        "corrections": run.corrections,
        "demand": run.steer_demand,
        "estimates": run.estimates,
    }
    return metrics, arrays


def record_case(overrides: str) -> dict[str, Any]:
    metrics, arrays = run_case(overrides)
    return {
        "recorded_with": this_platform(),
        "metrics": {k: repr(v) if isinstance(v, float) else v for k, v in metrics.items()},
        **record_arrays(arrays),
    }


def case_mismatches(
    entry: dict[str, Any],
    metrics: dict[str, Any],
    arrays: dict[str, np.ndarray | None],
    rel_tol: float = REL_TOL,
    exact: bool | None = None,
) -> list[str]:
    """Everything in which a run differs from its recorded entry (empty: it matches); bit for
    bit on the entry's own platform unless ``exact`` says otherwise."""
    exact = same_platform(entry["recorded_with"]) if exact is None else exact
    return metric_mismatches(metrics, entry["metrics"], exact, rel_tol) + array_mismatches(
        arrays, entry, exact, rel_tol
    )


# --- the extra cases: a network, a Python hook, training data ---------------------------------


def _network() -> Any:
    from ackermann.core.residual import FEATURE_SETS, Network

    names = FEATURE_SETS["extended"]
    rng = np.random.default_rng(11)
    n = len(names)
    layers = [
        (rng.normal(0, 0.3, (8, n)), rng.normal(0, 0.1, 8)),
        (rng.normal(0, 1, (4, 8)), rng.normal(0, 1, 4)),
    ]
    x_mean, x_std = rng.normal(0, 0.1, n), rng.uniform(0.5, 3.0, n)
    return Network(
        names, layers, False, x_mean, x_std, np.zeros(4), np.array([1e-4, 1e-4, 2e-4, 1e-4])
    )


def _hook(k: int, states: np.ndarray, references: np.ndarray, commands: np.ndarray) -> np.ndarray:
    out = np.zeros_like(commands)
    out[:, 0] = 0.05 * np.sin(0.01 * k) - 0.2 * (states[:, 1] - references[:, 1])
    out[:, 1] = 0.1 * np.cos(0.02 * k)
    return out


def extra_arrays(case: str) -> dict[str, np.ndarray | None]:
    """The arrays of the ``network``, ``hook`` or ``training_data`` case."""
    from ackermann.cli.runner import compose
    from ackermann.conf.assembly import build_simulation
    from ackermann.core.closed_loop import run_closed_loop
    from ackermann.core.compensation import Compensation

    if case == "training_data":
        return _training_data()
    overrides = ["obstacles=shapes", "asymmetry=asymmetric", "plant=dynamic", "sim.duration=40"]
    exp = build_simulation(compose("simulate", overrides)).experiment
    assert exp is not None
    args = (exp.plant, exp.law, exp.initial_state(), exp.references())
    if case == "network":
        comp = Compensation(source="network", integral_gain=0.3, integral_limit=0.3)
        run = run_closed_loop(*args, compensation=comp, network=_network())
    else:
        run = run_closed_loop(*args, correction=_hook)
    assert run.corrections is not None and np.abs(run.corrections).max() > 1e-3  # it acted
    return {
        "states": run.states,
        "commands": run.commands,
        "corrections": run.corrections,
        "demand": run.steer_demand,
        "estimates": run.estimates,
    }


def _training_data() -> dict[str, np.ndarray | None]:
    from pathlib import Path

    import yaml

    from ackermann.core.controller import ControllerGains
    from ackermann.core.params import AsymmetryParams, RobotParams
    from ackermann.core.planner import PlannerParams
    from ackermann.core.residual import ADAPTIVE_FIRST
    from ackermann.core.training_data import DataSettings, generate

    conf = Path(__file__).resolve().parents[1] / "conf"
    asymmetry = AsymmetryParams(**yaml.safe_load((conf / "asymmetry/asymmetric.yaml").read_text()))
    data = generate(
        DataSettings(trajectories=6, samples=2000, seed=3),
        RobotParams(),
        asymmetry,
        plant_kind="dynamic",
        dt=0.01,
        surface=None,
        planner=PlannerParams(),
        gains=ControllerGains(),
    )
    return {
        "targets": data.targets,
        "trajectory": data.trajectory,
        "time": data.time,
        "features": np.ascontiguousarray(data.features[:, :ADAPTIVE_FIRST]),
        "adaptive_features": np.ascontiguousarray(data.features[:, ADAPTIVE_FIRST:]),
    }


EXTRA_CASES = ("network", "hook", "training_data")


def record_extra(case: str) -> dict[str, Any]:
    return {"recorded_with": this_platform(), **record_arrays(extra_arrays(case))}
