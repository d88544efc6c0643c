"""Shared fixtures: parameter sets and plants; on a parallel run, the kernels compiled once
before the workers start (``warm_kernels.py``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import Plant

ASYMMETRIC = AsymmetryParams(
    steer_time_constant_left=0.01,
    steer_time_constant_right=0.05,
    steer_gain_left=1.0,
    steer_gain_right=0.85,
    steer_dead_time=0.05,
    steer_misalignment_deg=1.5,
    drive_torque_left=1.0,
    drive_torque_right=0.9,
    rear_stiffness_left=1.0,
    rear_stiffness_right=0.8,
)


def pytest_configure(config: pytest.Config) -> None:
    """On the controller of ``pytest -n N`` (N > 1), compile the kernel families into the
    on-disk cache in two processes side by side, so the workers load them instead of each
    compiling all of them (on a warm cache this takes a few seconds)."""
    workers = getattr(config.option, "numprocesses", None)
    if hasattr(config, "workerinput") or not workers or workers == 1:
        return
    script = Path(__file__).with_name("warm_kernels.py")
    procs = [
        subprocess.Popen([sys.executable, str(script), family]) for family in ("loop", "population")
    ]
    for proc in procs:
        proc.wait()


@pytest.fixture
def robot() -> RobotParams:
    return RobotParams()


def make_plant(
    kind: str = "kinematic",
    asymmetry: AsymmetryParams | None = None,
    friction: float = 0.8,
    **kwargs,
) -> Plant:
    return Plant.create(
        RobotParams(), asymmetry or AsymmetryParams(), GroundParams(friction), kind=kind, **kwargs
    )


def mirror(plant: Plant, states: np.ndarray) -> np.ndarray:
    """Reflect states about the x axis: y, psi, delta, omega (v_y, yaw rate, delay line) flip."""
    m = states.copy()
    flip = [1, 2, 4, 5] + ([6, 7] if plant.kind == "dynamic" else [])
    flip += list(range(plant.n_physical, plant.n_states))
    m[..., flip] *= -1.0
    return m


@pytest.fixture
def results(tmp_path, monkeypatch):
    """The results root of a test (``ACKERMANN_RESULTS``), not yet created."""
    root = tmp_path / "results"
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    return root


def the_sweep_dir(root: Path) -> Path:
    """The one sweep directory under a results root."""
    dirs = list((root / "sweeps").iterdir())
    assert len(dirs) == 1
    return dirs[0]
