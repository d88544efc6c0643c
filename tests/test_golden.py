"""Regression against recorded outputs: the one compiled closed loop gives, bit for bit, what
the code before it gave (a plain and a compensated compiled loop, and a Python hook loop):
on the shipped configurations (plain and every compensation kind), with a residual network,
with a correction hook, and in the training data.

``data/closed_loop_golden.json`` was recorded at the commit it names, through that commit's
config composition and builders. Where this machine's platform (CPU architecture, numpy,
numba) is the recording one, states, commands, corrections, steering demands and estimates
must hash alike and the metrics be equal; elsewhere a different libm may move the last bits,
and the metrics are compared to 1e-9 instead (the extra cases are then skipped).
"""

from __future__ import annotations

import hashlib
import json
import math
import platform
from pathlib import Path

import numba
import numpy as np
import pytest
import yaml

from ackermann.cli.build import build_simulation
from ackermann.cli.runner import compose
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import ControllerGains
from ackermann.core.params import AsymmetryParams, RobotParams
from ackermann.core.planner import PlannerParams
from ackermann.core.residual import ADAPTIVE_FIRST, FEATURE_SETS, Network
from ackermann.core.training_data import DataSettings, generate

GOLDEN = json.loads((Path(__file__).parent / "data" / "closed_loop_golden.json").read_text())
RECORDED = GOLDEN["recorded_with"]
SAME_PLATFORM = (platform.machine(), np.__version__, numba.__version__) == (
    RECORDED["machine"], RECORDED["numpy"], RECORDED["numba"])  # fmt: skip


def _digest(a: np.ndarray | None) -> str | None:
    if a is None:
        return None
    return hashlib.sha256(np.ascontiguousarray(a, dtype=float).tobytes()).hexdigest()


@pytest.mark.parametrize("overrides", sorted(GOLDEN["runs"]))
def test_shipped_configuration_gives_the_recorded_run(overrides):
    want = GOLDEN["runs"][overrides]
    setup = build_simulation(compose("simulate", overrides.split()))
    assert setup.experiment is not None
    result = setup.experiment.run()
    got = {k: v for k, v in result.metrics.items() if k != "sim_time"}
    assert set(got) == set(want["metrics"])
    run = result.run
    if SAME_PLATFORM:
        assert {k: repr(v) if isinstance(v, float) else v for k, v in got.items()} == want[
            "metrics"]  # fmt: skip
        assert _digest(run.states) == want["states"]
        assert _digest(run.commands) == want["commands"]
        assert _digest(run.corrections) == want["corrections"]
        assert _digest(run.steer_demand) == want["demand"]
        assert _digest(run.estimates) == want["estimates"]
    else:
        for key, value in want["metrics"].items():
            if isinstance(value, str):
                assert math.isclose(got[key], float(value), rel_tol=1e-9, abs_tol=1e-12), key
            else:
                assert got[key] == value, key


# --- the extra cases: definitions as they were recorded ---------------------------------------

CONF = Path(__file__).resolve().parents[1] / "conf"


def _network() -> Network:
    names = FEATURE_SETS["extended"]
    rng = np.random.default_rng(11)
    n = len(names)
    layers = [(rng.normal(0, 0.3, (8, n)), rng.normal(0, 0.1, 8)),
              (rng.normal(0, 1, (4, 8)), rng.normal(0, 1, 4))]  # fmt: skip
    x_mean, x_std = rng.normal(0, 0.1, n), rng.uniform(0.5, 3.0, n)
    return Network(names, layers, False, x_mean, x_std, np.zeros(4),
                   np.array([1e-4, 1e-4, 2e-4, 1e-4]))  # fmt: skip


def _hook(k: int, states: np.ndarray, references: np.ndarray, commands: np.ndarray
          ) -> np.ndarray:  # fmt: skip
    out = np.zeros_like(commands)
    out[:, 0] = 0.05 * np.sin(0.01 * k) - 0.2 * (states[:, 1] - references[:, 1])
    out[:, 1] = 0.1 * np.cos(0.02 * k)
    return out


def extra_run(case: str) -> dict[str, str | None]:
    """Digests of the ``network`` or ``hook`` case (also what record_golden.py records)."""
    overrides = ["obstacles=shapes", "asymmetry=asymmetric", "plant=dynamic", "sim.duration=40"]
    exp = build_simulation(compose("simulate", overrides)).experiment
    assert exp is not None
    args = (exp.plant, exp.law, exp.initial_state(), exp.references())
    if case == "network":
        comp = Compensation(source="network", integral_gain=0.3, integral_limit=0.3)
        run = run_closed_loop(*args, compensation=comp, network=_network())
    else:
        run = run_closed_loop(*args, correction=_hook)
    assert np.abs(run.corrections).max() > 1e-3  # the correction acted
    got = {"states": run.states, "commands": run.commands, "corrections": run.corrections,
           "demand": run.steer_demand, "estimates": run.estimates}  # fmt: skip
    return {k: _digest(v) for k, v in got.items()}


def extra_training_data() -> dict[str, str | None]:
    """Digests of a small training set (also what record_golden.py records)."""
    asymmetry = AsymmetryParams(**yaml.safe_load((CONF / "asymmetry/asymmetric.yaml").read_text()))
    data = generate(DataSettings(trajectories=6, samples=2000, seed=3), RobotParams(), asymmetry,
                    plant_kind="dynamic", dt=0.01, surface=None, planner=PlannerParams(),
                    gains=ControllerGains())  # fmt: skip
    digests = {k: _digest(getattr(data, k)) for k in ("targets", "trajectory", "time")}
    # the columns before the adaptive features (added later) keep their recorded digest
    digests["features"] = _digest(np.ascontiguousarray(data.features[:, :ADAPTIVE_FIRST]))
    digests["adaptive_features"] = _digest(np.ascontiguousarray(data.features[:, ADAPTIVE_FIRST:]))
    return digests


@pytest.mark.skipif(not SAME_PLATFORM, reason="digests are of the recording platform")
@pytest.mark.parametrize("case", ["network", "hook"])
def test_network_and_hook_runs_give_the_recorded_run(case):
    assert extra_run(case) == GOLDEN["extra"][case]


@pytest.mark.skipif(not SAME_PLATFORM, reason="digests are of the recording platform")
def test_training_data_is_the_recorded_dataset():
    assert extra_training_data() == GOLDEN["extra"]["training_data"]
