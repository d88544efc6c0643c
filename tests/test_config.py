"""Config composition: every group option composes and builds; bad input gives one line
naming the key and what is allowed."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from ackermann.cli.runner import UsageError, compose, split_overrides
from ackermann.conf.assembly import build_simulation

CONF = Path(__file__).resolve().parents[1] / "conf"
# every option of every group the primary config composes (its defaults list)
_DEFAULTS = yaml.safe_load((CONF / "simulate.yaml").read_text())["defaults"]
_GROUP_NAMES = [next(iter(d)) for d in _DEFAULTS if isinstance(d, dict)]
GROUPS = {g: sorted(p.stem for p in (CONF / g).glob("*.yaml")) for g in _GROUP_NAMES}


def _build(*overrides):
    return build_simulation(compose("simulate", list(overrides)))


def test_defaults_are_the_documented_ones():
    cfg = compose("simulate", [])
    assert cfg.friction == 0.8 and cfg.seed == 0
    assert cfg.sim.dt == 0.01 and cfg.sim.v_x0 == 0.5  # Table 4
    assert cfg.robot.mass == 1.4175  # Table 1
    setup = build_simulation(cfg)
    assert setup.plant.kind == "kinematic" and setup.asymmetry.is_symmetric


@pytest.mark.parametrize("group, option", [(g, o) for g, opts in GROUPS.items() for o in opts])
def test_every_group_option_composes_and_builds(group, option, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    if (group, option) == ("residual", "on"):  # needs a trained network (test_train_residual)
        with pytest.raises(UsageError, match="residual.path: .*kinematic-symmetric.pt: no such"):
            _build(f"{group}={option}")
        return
    setup = _build(f"{group}={option}")
    assert setup.plant.dt == 0.01


def test_paper_literal_robot_takes_table2_numbers():
    setup = _build("robot=paper_literal")
    assert setup.robot.rear_axle_inertia == 0.0739
    assert setup.robot.drive_force_gain == 819.6
    assert setup.plant.substeps >= 10  # its 1 ms drive pole needs sub-steps at T = 0.01 s


def test_asymmetric_preset_values():
    a = _build("asymmetry=asymmetric").asymmetry
    assert (
        a.steer_time_constant_right,
        a.steer_gain_right,
        a.steer_dead_time,
        a.steer_misalignment_deg,
        a.drive_torque_right,
        a.rear_stiffness_right,
    ) == (0.05, 0.85, 0.05, 1.5, 0.9, 0.8)
    assert _build("asymmetry=asymmetric").plant.delay_steps == 5


def test_overrides_reach_the_plant():
    setup = _build("robot.mass=2.0", "friction=0.2", "plant=dynamic", "sim.dt=0.005")
    assert setup.robot.mass == 2.0 and setup.ground.friction == 0.2
    assert setup.plant.kind == "dynamic" and setup.plant.dt == 0.005


@pytest.mark.parametrize(
    "override, expected",
    [
        ("robot.mass=-1", "robot.mass must be in (0, 1000] (got -1)"),
        ("robot.mass=abc", "robot.mass: Value 'abc' of type 'str' could not be converted to Float"),
        ("robot.mas=1", "robot.mas: unknown key 'mas'; keys in robot: wheelbase, track"),
        ("+robot.mas=1", "robot.mas: unknown key 'mas'; keys in robot: wheelbase, track"),
        ("friction=7", "friction must be in (0, 1.5] (got 7)"),
        ("friction=abc", "friction: Value 'abc' of type 'str' could not be converted to Float"),
        ("sim.dt=0", "sim.dt must be in (0, 0.1] (got 0)"),
        ("plant=foo", "plant=foo: unknown option for 'plant'; choose one of: dynamic, kinematic"),
        (
            "asymmetry=lopsided",
            "asymmetry=lopsided: unknown option for 'asymmetry'; choose one of: "
            "asymmetric, paper, symmetric",
        ),
        ("+foo=1", "foo: unknown key 'foo'; keys in the top level: robot, plant"),
        ("seed=-1", "seed must be an integer in [0, 2^63 - 1] (got -1)"),
        (
            "scenario=turn_test sim.duration=3",
            "sim.duration (3 s) must exceed the turn test's fit_start (5 s)",
        ),
        ("asymmetry.steer_gain_right=0", "asymmetry.steer_gain_right must be in (0, 10]"),
    ],
)
def test_bad_input_gives_one_line_naming_the_key(override, expected):
    with pytest.raises(UsageError) as err:
        _build(*override.split())
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(expected), message


@settings(max_examples=25, deadline=None)
@given(mass=st.floats(0.1, 50), mu=st.floats(0.01, 1.5), dt=st.floats(0.001, 0.05))
def test_config_round_trip(mass, mu, dt):
    """Values given on the command line come back unchanged in the built objects (built
    without planning: each dt would plan the course anew)."""
    cfg = compose("simulate", [f"robot.mass={mass!r}", f"friction={mu!r}", f"sim.dt={dt!r}"])
    setup = build_simulation(cfg, plan=False)
    assert (setup.robot.mass, setup.ground.friction, setup.sim.dt) == (mass, mu, dt)


def test_hydra_flags_are_not_taken_for_overrides():
    assert split_overrides(["--cfg", "job", "a=1"]) == (["a=1"], True)
    assert split_overrides(["--info", "b=2"]) == (["b=2"], True)
    assert split_overrides(["--info", "defaults", "b=2"]) == (["b=2"], True)
    assert split_overrides(["--resolve", "c=3"]) == (["c=3"], False)
