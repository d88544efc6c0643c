"""Uneven ground (surface=table5): a seeded random field whose disturbance grows with mu."""

from __future__ import annotations

import numpy as np
import pytest

from ackermann.core import dynamics as dyn
from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams, SurfaceParams
from ackermann.core.plant import Plant, pack_parameters

UNEVEN = SurfaceParams(lateral_per_friction=0.45, yaw_per_friction=2.0, correlation_length=0.1)


def _field(seed, pts):
    p = pack_parameters(RobotParams(), AsymmetryParams(), GroundParams(0.5), UNEVEN, seed)
    return np.array([dyn.surface_field(x, y, p) for x, y in pts])


def test_field_has_unit_variance_and_follows_the_seed():
    pts = np.random.default_rng(1).uniform(-50, 50, (4000, 2))  # points far apart
    f = _field(3, pts)
    assert np.abs(f.mean(axis=0)).max() < 0.1
    assert f.var(axis=0) == pytest.approx([1.0, 1.0], abs=0.15)
    assert abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1]) < 0.1  # lateral and yaw independent
    assert np.array_equal(_field(3, pts[:50]), _field(3, pts[:50]))
    assert not np.allclose(_field(4, pts[:50]), _field(3, pts[:50]))


def test_field_is_correlated_over_its_length_scale():
    """Ensemble correlation E[xi(p) xi(p + r)] = exp(-r^2 / (2 l^2)) for the Gaussian spectrum."""
    pts = np.random.default_rng(2).uniform(-20, 20, (300, 2))
    for r, expected in ((0.01, np.exp(-0.5 * 0.01)), (0.1, np.exp(-0.5)), (1.0, 0.0)):
        shifted = pts + [r, 0.0]
        prod = [
            np.mean(_field(seed, pts)[:, 0] * _field(seed, shifted)[:, 0]) for seed in range(30)
        ]
        assert np.mean(prod) == pytest.approx(expected, abs=0.08)


def _straight_run(mu, surface, kind="dynamic"):
    plant = Plant.create(
        RobotParams(), AsymmetryParams(), GroundParams(mu), kind=kind, surface=surface, seed=0
    )
    s = plant.initial_state(1, v_x=0.8)
    cmds = np.tile([0.0, 8.0], (800, 1, 1))
    return plant.rollout(s, cmds)[:, 0]


def test_rougher_surface_shakes_the_robot_more():
    flat = _straight_run(0.9, SurfaceParams())
    assert np.abs(flat[:, dyn.YAW_RATE]).max() < 1e-9  # a flat floor: straight and steady
    spread = {mu: np.std(_straight_run(mu, UNEVEN)[200:, dyn.YAW_RATE]) for mu in (0.2, 0.9)}
    assert spread[0.9] > 2.5 * spread[0.2] > 0


def test_no_slip_plant_ignores_the_unevenness():
    a = _straight_run(0.9, UNEVEN, kind="kinematic")
    b = _straight_run(0.9, SurfaceParams(), kind="kinematic")
    assert np.array_equal(a, b)
