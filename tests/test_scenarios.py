"""The turn test: circle fit, and the symmetry statement of the paper's section 2.2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ASYMMETRIC, make_plant

from ackermann.core.params import AsymmetryParams, ParameterError
from ackermann.core.scenarios import TurnTest, fit_circle, run_turn_test


def test_fit_circle_is_exact_on_a_circle_arc():
    th = np.linspace(0.3, 2.0, 50)
    xc, yc, r = fit_circle(3.0 + 1.7 * np.cos(th), -2.0 + 1.7 * np.sin(th))
    assert (xc, yc, r) == pytest.approx((3.0, -2.0, 1.7), abs=1e-12)


def test_fit_circle_needs_three_points():
    with pytest.raises(ValueError):
        fit_circle(np.zeros(2), np.zeros(2))


def _turn(kind, asymmetry=None, **kw):
    plant = make_plant(kind, asymmetry, **kw)
    return run_turn_test(plant, TurnTest(), duration=20.0, initial=plant.initial_state(1, v_x=0.5))


def test_kinematic_turn_radius_is_the_analytic_one(robot):
    res = _turn("kinematic")
    delta = TurnTest().steer_rate_command * TurnTest().steer_duration  # servo lag cancels
    lr, l = robot.rear_distance, robot.wheelbase
    expected = math.sqrt(lr**2 + (l / math.tan(delta)) ** 2)
    assert res.radius_left == pytest.approx(expected, rel=1e-8)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_symmetric_robot_turns_equal_radii(kind):
    res = _turn(kind)
    assert res.radius_asymmetry <= 1e-9
    # and the paths are mirror images
    y = res.trajectory.state("y")
    assert np.abs(y[:, 0] + y[:, 1]).max() < 1e-9


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_asymmetric_robot_turns_unequal_radii(kind):
    res = _turn(kind, ASYMMETRIC)
    assert res.radius_asymmetry > 0.1
    # weaker right steering gain and a left-pulling misalignment: the right turn is wider
    assert res.radius_right > res.radius_left


def test_slip_plant_understeers_slightly_more_than_the_kinematic_one():
    kin, slip = _turn("kinematic"), _turn("dynamic")
    assert slip.radius_left > kin.radius_left
    assert slip.radius_left == pytest.approx(kin.radius_left, rel=0.05)


def test_turn_test_rejects_a_run_shorter_than_the_fit_window():
    plant = make_plant()
    with pytest.raises(ValueError, match="fit_start"):
        run_turn_test(plant, TurnTest(fit_start=5.0), duration=4.0, initial=plant.initial_state(1))
    test = TurnTest(fit_start=5.0)  # the fit needs 10 samples past fit_start
    with pytest.raises(ParameterError, match=r"duration \(5.05 s\) must exceed .* 10 steps"):
        test.check_duration(5.05, 0.01)  # 5 samples past it
    test.check_duration(5.2, 0.01)  # 20


@pytest.mark.parametrize("offset, wider", [(1.0, "right"), (-1.0, "left")])
def test_misalignment_pulls_toward_its_sign(offset, wider):
    """Wheels toed toward delta > 0 (left): left turns tighten, right turns widen."""
    res = _turn("kinematic", AsymmetryParams(steer_misalignment_deg=offset))
    assert (res.radius_right > res.radius_left) == (wider == "right")


def test_weaker_right_steering_widens_right_turns():
    res = _turn("kinematic", AsymmetryParams(steer_gain_right=0.85))
    assert res.radius_right > res.radius_left
    # steady angle 0.85 x 0.30 rad on the right: the analytic circle for it
    lr, l = 0.5512 * 0.254, 0.254
    assert res.radius_right == pytest.approx(
        math.sqrt(lr**2 + (l / math.tan(0.255)) ** 2), rel=1e-6
    )
