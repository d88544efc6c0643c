"""Parameter derivations against hand-computed values from the paper's Tables 1-3."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from ackermann.core.controller import ControllerGains
from ackermann.core.experiment import SimSettings
from ackermann.core.params import (
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    surface_name,
)
from ackermann.core.planner import PlannerParams
from ackermann.core.scenarios import ClosedLoop, TurnTest

CONF = Path(__file__).resolve().parents[1] / "conf"


def test_derived_values_match_hand_computation(robot):
    # lr = Cl l = 0.5512 * 0.254
    assert robot.rear_distance == pytest.approx(0.1400048, rel=1e-12)
    assert robot.front_distance == pytest.approx(0.254 - 0.1400048, rel=1e-12)
    # J = b l m = 0.1651 * 0.254 * 1.4175 (paper Table 1: 0.0593)
    assert robot.inertia == pytest.approx(0.05944343, rel=1e-6)
    # Jeq = J + m lr^2 = 0.05944 + 1.4175 * 0.0196013 (paper Table 2 says 0.0739)
    assert robot.rear_axle_inertia == pytest.approx(0.0872283, rel=1e-5)
    # N = 81/21; N Km / (Ra Rw) = 3.857 * 0.068 / (1.9 * 0.03175)
    assert robot.drive_force_gain == pytest.approx(4.34788, rel=1e-5)
    # N^2 (Km Kb / Ra + bm) / Rw^2
    assert robot.drive_force_damping == pytest.approx(36.419, rel=1e-4)
    # motor-limited top speed at 12 V ~ 1.43 m/s (docs/model.md: ~1.4)
    assert 12 * robot.drive_force_gain / robot.drive_force_damping == pytest.approx(
        1.4326, rel=1e-3
    )
    # Table 2's CFD = Ra/La is an inverse time constant: 17,857 1/s
    assert robot.armature_resistance / robot.armature_inductance == pytest.approx(17857.1, rel=1e-4)


def test_reflected_motor_inertia_is_off_by_default():
    assert RobotParams().reflected_motor_mass == 0.0
    # Jm N^2 / Rw^2 = 0.002 * (81/21)^2 / 0.03175^2
    assert RobotParams(reflect_motor_inertia=True).reflected_motor_mass == pytest.approx(
        29.519, rel=1e-4
    )


def test_overrides_replace_derived_values():
    r = RobotParams(equivalent_inertia=0.0739, drive_gain=819.6, drive_damping=1409.1)
    assert (r.rear_axle_inertia, r.drive_force_gain, r.drive_force_damping) == (
        0.0739,
        819.6,
        1409.1,
    )
    # a derived value follows its inputs (never a stale stored default)
    assert RobotParams(mass=2.0).inertia == pytest.approx(0.1651 * 0.254 * 2.0)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"mass": -1.0}, "mass"),
        ({"mass": 0.0}, "mass"),
        ({"distance_ratio": 1.0}, "distance_ratio"),
        ({"max_steer_deg": 90.0}, "max_steer_deg"),
        ({"wheelbase": math.nan}, "wheelbase"),
        ({"yaw_inertia": -0.1}, "yaw_inertia"),
    ],
)
def test_robot_range_errors_name_the_key(kwargs, key):
    with pytest.raises(ParameterError) as err:
        RobotParams(**kwargs)
    assert err.value.key == key
    assert str(err.value).startswith(key)


def test_friction_range():
    GroundParams(0.1)
    GroundParams(1.5)
    for bad in (0.0, -0.2, 1.6, 7.0):
        with pytest.raises(ParameterError, match=r"friction must be in \(0, 1.5\]"):
            GroundParams(bad)


def test_asymmetry_range_and_symmetry_flag():
    assert AsymmetryParams().is_symmetric
    assert not AsymmetryParams(steer_misalignment_deg=1.0).is_symmetric
    with pytest.raises(ParameterError, match="drive_torque_right"):
        AsymmetryParams(drive_torque_right=-0.1)


def test_surface_names_follow_table5():
    assert surface_name(0.1) == "very smooth"
    assert surface_name(0.9) == "extremely uneven"
    assert surface_name(0.33) == "custom"


@pytest.mark.parametrize(
    "path, cls",
    [
        ("robot/derived.yaml", RobotParams),
        ("asymmetry/symmetric.yaml", AsymmetryParams),
        ("sim/table4.yaml", SimSettings),
        ("scenario/turn_test.yaml", TurnTest),
        ("scenario/closed_loop.yaml", ClosedLoop),
        ("planner/potential_field.yaml", PlannerParams),
        ("controller/feedback_linearization.yaml", ControllerGains),
    ],
)
def test_yaml_presets_equal_the_dataclass_defaults(path, cls):
    """The YAML a user reads and the code's defaults are the same numbers."""
    values = yaml.safe_load((CONF / path).read_text())
    if path.startswith("scenario/"):  # package _global_: the scenario's own keys
        values = {k: v for k, v in values["scenario"].items() if k != "kind"}
    assert set(values) == {f.name for f in fields(cls)}
    assert cls(**values) == cls()
