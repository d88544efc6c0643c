"""Experiment assembly in core: the defaults are ``ackermann simulate``'s, the checks refuse
what the CLI refuses, the reference padding and the keep-out are as computed by hand."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from ackermann.cli.runner import compose
from ackermann.conf.assembly import build_simulation
from ackermann.core.experiment import (
    CLOSED_LOOP_DURATION,
    ClosedLoopExperiment,
    MapSpec,
    SimSettings,
    keep_out,
    pad_references,
    reference_samples,
)
from ackermann.core.geometry import MapError
from ackermann.core.params import AsymmetryParams, ParameterError, RobotParams
from ackermann.core.planner import PlannerParams, Reference

CONF = Path(__file__).resolve().parents[1] / "conf"


def _spec(name: str) -> MapSpec:
    return MapSpec(**yaml.safe_load((CONF / "obstacles" / f"{name}.yaml").read_text()))


@pytest.mark.parametrize("name", ["shapes", "dense"])
def test_create_with_its_defaults_is_the_simulate_command(name):
    core = ClosedLoopExperiment.create(_spec(name), map_name=name).run().metrics
    setup = build_simulation(compose("simulate", [f"obstacles={name}"]))
    assert setup.experiment is not None
    cli = setup.experiment.run().metrics
    core.pop("sim_time"), cli.pop("sim_time")
    assert core == cli


def test_the_closed_loop_duration_is_the_scenario_presets():
    preset = yaml.safe_load((CONF / "scenario" / "closed_loop.yaml").read_text())
    assert preset["sim"]["duration"] == CLOSED_LOOP_DURATION
    assert compose("simulate", []).sim.duration == CLOSED_LOOP_DURATION


def test_create_refuses_what_the_cli_refuses():
    spec = _spec("shapes")
    half = ClosedLoopExperiment.create(spec, asymmetry=AsymmetryParams(steer_dead_time=0.015))
    assert half.plant.delay_steps == 2 and half.plant.dead_times[0] == pytest.approx(0.015)
    with pytest.raises(ParameterError, match="delta0 must be within the steering limit"):
        ClosedLoopExperiment.create(spec, sim=SimSettings(delta0=0.9))
    circle = {"type": "circle", "center": [0.2, 0.0], "radius": 0.1}
    crowded = MapSpec(start=[0.0, 0.0], goal=[5.0, 0.0], obstacles=[circle])
    with pytest.raises(MapError, match="start .* inside obstacle|too close to obstacle"):
        ClosedLoopExperiment.create(crowded)


def test_an_unplanned_experiment_says_so():
    exp = ClosedLoopExperiment.create(_spec("none"), planning=lambda m, p, s, t: None)
    with pytest.raises(ValueError, match="reference is not planned"):
        exp.run()


def test_keep_out_is_the_half_diagonal_or_the_planners_clearance():
    robot = RobotParams()
    half = math.hypot(max(robot.rear_distance, robot.front_distance), robot.track / 2)
    assert keep_out(robot, PlannerParams()) == pytest.approx(max(half, 0.35 + 0.05))
    wide = PlannerParams(clearance=2.0, grid=0.1)
    assert keep_out(robot, wide) == pytest.approx(2.1)


def test_reference_samples_give_one_per_state():
    values = np.arange(5 * 6, dtype=float).reshape(5, 6)
    ref = Reference(
        t=np.arange(5) * 0.1,
        values=values,
        path=np.zeros((2, 2)),
        s=np.zeros(2),
        arrival_time=0.4,
        goal_time=0.2,
    )
    full = reference_samples(ref)  # a K = 5 step run: 6 samples, the last repeated
    assert full.shape == (6, 6) and np.array_equal(full[:5], values)
    assert np.array_equal(full[5], values[4])
    assert np.array_equal(reference_samples(ref, 2), values[:3])
    padded = pad_references([values[:2], values])
    assert padded.shape == (2, 5, 6)
    assert np.array_equal(padded[0, 2:, :2], np.repeat(values[1:2, :2], 3, axis=0))
    assert not padded[0, 2:, 2:].any()  # the resting end: no velocity, no acceleration


def test_the_map_start_is_the_robot_start_and_a_given_pose_is_checked():
    """A course starts the robot at its map's start and heading (a user map whose start is
    not the origin must not begin the run at sim.x0, y0 = 0, inside a wall); a pose given by
    sim.x0, y0, psi0 wins, but not one on an obstacle."""
    from ackermann.core.experiment import MapSpec, SimSettings
    from ackermann.core.params import ParameterError

    spec = MapSpec(
        start=[3.0, 1.0],
        goal=[10.0, 1.0],
        start_heading=0.5,
        obstacles=[{"type": "circle", "center": [6.0, 1.0], "radius": 0.5}],
    )
    exp = ClosedLoopExperiment.create(spec, planning=lambda *_: None)
    x0 = exp.initial_state()[0]
    assert (x0[0], x0[1], x0[2]) == (3.0, 1.0, 0.5)
    given = ClosedLoopExperiment.create(
        spec, sim=SimSettings(x0=4.0, psi0=0.0), planning=lambda *_: None
    )
    assert tuple(given.initial_state()[0][:3]) == (4.0, 1.0, 0.0)
    with pytest.raises(
        ParameterError,
        match=r"^x0 gives the pose \(6, 1, 0.5\), which puts "
        r"the robot's footprint on an obstacle",
    ):
        ClosedLoopExperiment.create(spec, sim=SimSettings(x0=6.0), planning=lambda *_: None)


# --- how a run ends -----------------------------------------------------------------------------


PAPER_MISALIGNED = ("controller=paper_fl", "asymmetry.steer_misalignment_deg=10")


def _closed_loop(*overrides: str):
    setup = build_simulation(
        compose("simulate", ["obstacles=dense", "sim.duration=40", *overrides])
    )
    assert setup.experiment is not None
    return setup.experiment


def test_a_collision_ends_the_run_at_first_contact():
    """Under the paper's law a 10-degree misalignment drives the robot into an obstacle of
    `dense` (the sideslip law holds it clear): the run ends at the first sample whose
    footprint overlaps it, and says so."""
    through = _closed_loop(*PAPER_MISALIGNED, "scenario.stop_at_collision=false").run()
    contact = int(np.argmax(through.clearance < 0))
    assert contact > 0 and through.metrics["collisions"] >= 1
    stopped = _closed_loop(*PAPER_MISALIGNED).run()
    m = stopped.metrics
    assert len(stopped.run.t) == contact + 1  # the robot stops there
    assert stopped.clearance[-1] < 0 <= stopped.clearance[:-1].min()
    assert m["first_collision_time"] == through.metrics["first_collision_time"]
    assert m["first_collision_time"] == pytest.approx(contact * 0.01)
    assert (m["outcome"], m["collisions"], m["goal_reached"]) == ("collided", 1, False)
    assert through.metrics["outcome"] == "collided"
    # up to the contact the two runs are the same run
    np.testing.assert_array_equal(stopped.run.states[:, 0], through.run.states[: contact + 1, 0])
    assert m["max_error"] == pytest.approx(through.error[: contact + 1].max(), rel=1e-15)
    assert len(stopped.error) == len(stopped.bumper) == len(stopped.legs) == contact + 1


def test_outcomes_of_runs_that_do_not_collide():
    ok = _closed_loop("sim.duration=100").run().metrics
    assert (ok["outcome"], ok["returned_home"]) == ("completed", True)
    assert math.isnan(ok["first_collision_time"])
    short = _closed_loop("sim.duration=10").run().metrics  # the course takes ~35 s
    assert (short["outcome"], short["returned_home"]) == ("timed_out", False)


def test_a_state_that_is_not_finite_raises_diverged(monkeypatch):
    from ackermann.core import experiment as experiment_module
    from ackermann.core.scenarios import Diverged

    exp = _closed_loop()
    real = experiment_module.ClosedLoopExperiment.initial_state
    monkeypatch.setattr(
        experiment_module.ClosedLoopExperiment, "initial_state", lambda self: real(self) * np.nan
    )
    with pytest.raises(Diverged, match=r"diverged at t = 0\.00 s"):
        exp.run()


def test_a_run_that_ended_at_a_contact_does_not_diverge_after_it():
    """States after the first contact are no part of the run: a NaN there (a plant that blew
    up after the robot hit the obstacle) leaves the outcome `collided`."""
    from ackermann.core.closed_loop import run_closed_loop
    from ackermann.core.rollout import Trajectory
    from ackermann.core.scenarios import Diverged, evaluate_closed_loop

    exp = _closed_loop(*PAPER_MISALIGNED)
    run = run_closed_loop(exp.plant, exp.law, exp.initial_state(), exp.references())
    contact = len(exp.run().run.t) - 1
    states = run.states.copy()
    states[contact + 5 :] = np.nan
    poisoned = Trajectory(
        t=run.t,
        states=states,
        commands=run.commands,
        state_names=run.state_names,
        references=run.references,
        corrections=run.corrections,
        steer_demand=run.steer_demand,
    )
    assert exp.reference is not None
    args = (exp.reference, exp.obstacle_map, exp.robot)
    result = evaluate_closed_loop(poisoned, *args, exp.scenario, 0.0)
    assert result.metrics["outcome"] == "collided" and len(result.run.t) == contact + 1
    through = dataclasses.replace(exp.scenario, stop_at_collision=False)
    with pytest.raises(Diverged, match=f"t = {(contact + 5) * 0.01:.2f} s"):
        evaluate_closed_loop(poisoned, *args, through, 0.0)
