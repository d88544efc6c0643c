"""The tracking law in closed loop: convergence on analytic references, bounded commands,
the correction hook."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import make_plant
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.compensation import Compensation
from ackermann.core.controller import ControllerGains, TrackingLaw, track
from ackermann.core.params import AsymmetryParams, GroundParams, ParameterError, RobotParams
from ackermann.core.plant import pack_parameters

NOMINAL = pack_parameters(RobotParams(), AsymmetryParams(), GroundParams(0.8))
GAINS = ControllerGains().pack()
LAW = TrackingLaw(nominal=NOMINAL, gains=ControllerGains(), dt=0.01)


def straight(t, v=0.6):
    return np.column_stack([v * t, 0 * t, v + 0 * t, 0 * t, 0 * t, 0 * t])


def circle(t, radius=2.0, v=0.6):
    w = v / radius
    return np.column_stack(
        [
            radius * np.sin(w * t),
            radius * (1 - np.cos(w * t)),
            v * np.cos(w * t),
            v * np.sin(w * t),
            -v * w * np.sin(w * t),
            v * w * np.cos(w * t),
        ]
    )


def _run(kind, ref_fn, duration, **initial):
    plant = make_plant(kind)
    t = plant.dt * np.arange(int(duration / plant.dt) + 1)
    refs = ref_fn(t)[None]
    x0 = plant.initial_state(1, **initial)
    run = run_closed_loop(plant, LAW, x0, refs)
    err = np.hypot(run.state("x")[:, 0] - refs[0, :, 0], run.state("y")[:, 0] - refs[0, :, 1])
    return run, err


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_converges_onto_a_straight_line_from_an_offset(kind):
    run, err = _run(kind, straight, 20.0, y=0.1, v_x=0.6)
    assert err[0] == pytest.approx(0.1)
    assert err[-500:].max() < 1e-4  # last 5 s
    # the decay is that of e'' + kd e' + kp e = 0 from e = 0.1, e' = 0 (the 0.1 m offset keeps
    # kp e under the acceleration bound): the solution by the matrix exponential, to within
    # the steering servo's lag and the held commands
    gains = ControllerGains()
    a = np.array([[0.0, 1.0], [-gains.kp, -gains.kd]])
    for t in (1.0, 2.0, 3.0):
        analytic = (expm(a * t) @ [0.1, 0.0])[0]
        assert err[round(t / 0.01)] == pytest.approx(analytic, rel=0.25)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_tracks_a_circle_from_an_offset(kind):
    run, err = _run(kind, circle, 40.0, y=-0.2, v_x=0.6)
    # steady error on a 2 m circle at 0.6 m/s: the steering loop's lag and the neglected
    # sideslip rate leave millimetres (the slip plant also understeers a little)
    assert err[-1500:].max() < 5e-3
    assert err.max() == pytest.approx(err[0], rel=0.5)  # no overshoot beyond the offset scale


def test_commands_stay_in_their_limits_along_a_run():
    run, _ = _run("kinematic", circle, 10.0, y=1.0, psi=2.0, v_x=0.1)  # a harsh start
    u = run.commands[:, 0]
    assert np.abs(u[:, 0]).max() <= 5.0 + 1e-12
    assert u[:, 1].min() >= 0.0 and u[:, 1].max() <= 12.0


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-5, 5), min_size=12, max_size=12))
def test_commands_are_bounded_for_any_state_and_reference(raw):
    state = np.array([raw[0], raw[1], raw[2], 2 * abs(raw[3]) / 5, 0.1 * raw[4], raw[5]])
    ref = np.array(raw[6:12])
    u1, u2, delta_des = track(state, ref, NOMINAL, GAINS)
    assert abs(u1) <= NOMINAL[dyn.P_MAX_STEER_CMD]
    assert 0.0 <= u2 <= NOMINAL[dyn.P_MAX_VOLTAGE]
    assert abs(delta_des) <= 0.9 * NOMINAL[dyn.P_MAX_STEER] + 1e-12


def test_correction_hook_path_matches_the_compiled_loop():
    plant = make_plant("dynamic", AsymmetryParams(steer_misalignment_deg=1.0))
    t = plant.dt * np.arange(1001)
    refs = circle(t)[None]
    x0 = plant.initial_state(1, v_x=0.6)
    compiled = run_closed_loop(plant, LAW, x0, refs)
    hooked = run_closed_loop(plant, LAW, x0, refs, correction=lambda k, s, r, u: np.zeros_like(u))
    assert np.array_equal(compiled.states, hooked.states)
    assert np.array_equal(compiled.commands, hooked.commands)


def test_a_correction_reaches_the_plant():
    """A constant steering-rate bias through the hook turns the robot off the line."""
    plant = make_plant("kinematic")
    t = plant.dt * np.arange(501)
    refs = straight(t)[None]
    x0 = plant.initial_state(1, v_x=0.6)
    bias = np.array([[0.5, 0.0]])
    run = run_closed_loop(plant, LAW, x0, refs, correction=lambda k, s, r, u: bias)
    assert np.all(run.corrections[:, 0] == bias)
    free = run_closed_loop(plant, LAW, x0, refs)
    assert np.abs(run.state("y")[:, 0] - free.state("y")[:, 0]).max() > 1e-3


def test_the_hook_path_runs_the_same_kernel_as_the_compiled_loop():
    """An observer run stepped from Python through a zero hook equals the compiled one bit for
    bit (the same control and physics phases, one step at a time)."""
    plant = make_plant("dynamic", AsymmetryParams(steer_misalignment_deg=1.0, steer_dead_time=0.03))
    t = plant.dt * np.arange(801)
    refs = circle(t)[None]
    x0 = plant.initial_state(1, v_x=0.6)
    observer = Compensation(source="observer", integral_gain=0.3)
    compiled = run_closed_loop(plant, LAW, x0, refs, compensation=observer)
    stepped = run_closed_loop(
        plant, LAW, x0, refs, compensation=observer, correction=lambda k, s, r, u: np.zeros_like(u)
    )
    assert np.abs(compiled.corrections).max() > 1e-3  # the observer did correct
    for name in ("states", "commands", "corrections", "steer_demand", "estimates"):
        assert np.array_equal(getattr(compiled, name), getattr(stepped, name)), name


def test_record_keeps_only_the_series_asked_for():
    plant = make_plant("kinematic")
    t = plant.dt * np.arange(301)
    refs = circle(t)[None]
    x0 = plant.initial_state(1, v_x=0.6)
    comp = Compensation(source="oracle")
    full = run_closed_loop(plant, LAW, x0, refs, compensation=comp)
    bare = run_closed_loop(plant, LAW, x0, refs, compensation=comp, record=())
    assert bare.corrections is None and bare.steer_demand is None and bare.estimates is None
    assert full.estimates is not None and full.estimates.shape == (300, 1, 4)
    assert np.array_equal(full.states, bare.states)
    assert np.array_equal(full.commands, bare.commands)
    with pytest.raises(ValueError, match="record: unknown series"):
        run_closed_loop(plant, LAW, x0, refs, record=("torques",))


def test_the_law_must_be_designed_for_the_plants_period():
    plant = make_plant("kinematic", dt=0.02)
    t = plant.dt * np.arange(11)
    with pytest.raises(ValueError, match="designed for dt = 0.01, the plant steps 0.02"):
        run_closed_loop(plant, LAW, plant.initial_state(1), straight(t)[None])


def test_a_plant_of_several_robots_needs_a_state_for_each():
    """Three robots' parameters and one robot's state: refused, not run on the first robot
    (nor indexed past the last when there are more states than robots)."""
    one = make_plant("kinematic")
    three = one.stack([make_plant("kinematic", friction=f) for f in (0.4, 0.6)])
    t = one.dt * np.arange(11)
    for states in (1, 2):
        with pytest.raises(
            ValueError, match=f"3 robots' parameters and initial {states} robots' states"
        ):
            run_closed_loop(
                three,
                LAW,
                three.initial_state(3)[:states],
                np.repeat(straight(t)[None], states, axis=0),
            )
    run = run_closed_loop(three, LAW, three.initial_state(3), np.repeat(straight(t)[None], 3, 0))
    assert run.states.shape == (11, 3, one.n_states)


def test_integral_action_at_the_stability_bound_is_refused_in_core():
    """k_i >= kp kd: s^3 + kd s^2 + kp s + k_i has a root in the right half-plane (Routh)."""
    plant = make_plant("kinematic")
    t = plant.dt * np.arange(11)
    paper = TrackingLaw(nominal=NOMINAL, gains=ControllerGains(kp=1.44, kd=2.4), dt=0.01)
    bound = 1.44 * 2.4
    assert np.roots([1.0, 2.4, 1.44, 1.01 * bound]).real.max() > 0  # the bound is the edge
    assert np.roots([1.0, 2.4, 1.44, 0.99 * bound]).real.max() < 0
    with pytest.raises(
        ParameterError,
        match=r"integral_gain must be below controller.kp x "
        r"controller.kd = 3.456 \(got 3.5\)",
    ):
        run_closed_loop(
            plant,
            paper,
            plant.initial_state(1),
            straight(t)[None],
            compensation=Compensation(integral_gain=3.5),
        )
    run_closed_loop(
        plant,
        paper,
        plant.initial_state(1),
        straight(t)[None],
        compensation=Compensation(integral_gain=0.3),
    )


def test_tracking_law_design_is_the_symmetric_robot_at_default_mu():
    robot = RobotParams(mass=1.6)
    law = TrackingLaw.design(robot, ControllerGains(kp=2.0), dt=0.02)
    assert np.array_equal(law.nominal, pack_parameters(robot, AsymmetryParams(), GroundParams()))
    assert np.array_equal(law.packed_gains, ControllerGains(kp=2.0).pack(0.02))
    assert not law.nominal.flags.writeable and not law.packed_gains.flags.writeable


# --- traction-aware tracking ---------------------------------------------------------------------


def _dense_on_ice(*overrides: str):
    from ackermann.cli.runner import compose
    from ackermann.conf.assembly import build_simulation

    setup = build_simulation(
        compose(
            "simulate",
            [
                "obstacles=dense",
                "plant=dynamic",
                "asymmetry=asymmetric",
                "friction=0.1",
                *overrides,
            ],
        )
    )
    assert setup.experiment is not None
    return setup.experiment


def test_traction_aware_tracking_drives_on_ice_and_the_ablation_spins_out():
    """mu = 0.1 (Table 5's 'very smooth'), dense map, asymmetric slip plant: the traction-aware
    law and reference complete the course; without both limits (controller.traction_aware=
    false, planner.max_jerk=null) the law asks drive forces that leave the rear tires no
    lateral grip, and the robot spins into an obstacle. Without traction awareness but with
    the smooth reference it gets round, with a larger error."""
    aware = _dense_on_ice().run().metrics
    assert (aware["outcome"], aware["collisions"]) == ("completed", 0)
    before = _dense_on_ice("controller.traction_aware=false", "planner.max_jerk=null").run()
    assert before.metrics["outcome"] == "collided"
    blind = _dense_on_ice("controller.traction_aware=false").run().metrics
    assert blind["rms_error_steady"] > 1.2 * aware["rms_error_steady"]


def test_a_traction_aware_law_keeps_its_drive_force_inside_the_rear_friction_circle():
    """Over random states and references, the motor force F_D = Cu2 u2 - CVx v_x the law asks
    for stays within what the driven axle can give (share mu g m lf / l, averaged over the held
    period), whatever u2 would otherwise be: also when cutting the voltage at speed would brake
    with the back-EMF."""
    robot = RobotParams()
    mu, share = 0.1, 0.8
    law = TrackingLaw.design(robot, ControllerGains(friction_share=share), dt=0.01, friction=mu)
    p = law.nominal
    rng = np.random.default_rng(3)
    limit = share * mu * 9.81 * robot.mass * robot.front_distance / robot.wheelbase
    checked = 0
    for _ in range(2000):
        state = np.zeros(6)
        state[2] = rng.uniform(-np.pi, np.pi)
        state[3] = rng.uniform(0.0, 1.4)
        state[4] = rng.uniform(-0.45, 0.45)
        ref = np.concatenate([rng.normal(0, 0.5, 2), rng.normal(0, 1.0, 2), rng.normal(0, 2, 2)])
        u1, u2, _ = track(state, ref, p, law.packed_gains)
        force = p[dyn.P_DRIVE_GAIN] * u2 - p[dyn.P_DRIVE_DAMPING] * state[3]
        if 0.0 < u2 < p[dyn.P_MAX_VOLTAGE]:  # not at the voltage limits
            mass = dyn.mass_term(state[4], p)
            # at the period's start: its average over the held period is within the limit
            ratio = 0.01 * p[dyn.P_DRIVE_DAMPING] / mass
            zoh = ratio / -math.expm1(-ratio)
            assert abs(force) <= limit * (1 + 1e-9) * mass / robot.mass * zoh
            checked += 1
    assert checked > 1000
    # the bound binds: the same law without it asks for more in some of these states
    blind = TrackingLaw.design(robot, ControllerGains(traction_aware=False), dt=0.01, friction=mu)
    rng = np.random.default_rng(3)
    beyond = 0
    for _ in range(200):
        state = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 1.4), 0.0, 0.0])
        ref = np.concatenate([rng.normal(0, 0.5, 2), rng.normal(0, 1.0, 2), rng.normal(0, 2, 2)])
        _, u2, _ = track(state, ref, p, blind.packed_gains)
        beyond += abs(p[dyn.P_DRIVE_GAIN] * u2 - p[dyn.P_DRIVE_DAMPING] * state[3]) > 1.5 * limit
    assert beyond > 20


def test_a_traction_aware_law_still_creeps_toward_a_reference_it_stands_beside():
    """At rest with the reference 1 m to its side, on ice: the robot cannot turn standing, so
    no adhesion is held back for turning, and the law still asks a drive force that moves it
    (beyond rolling resistance); the limit is on the force, not on the creep."""
    robot = RobotParams()
    law = TrackingLaw.design(robot, ControllerGains(), dt=0.01, friction=0.1)
    p = law.nominal
    for delta in (0.0, 0.4):
        state = np.array([0.0, 0.0, 0.0, 0.0, delta, 0.0])
        _, u2, _ = track(state, np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), p, law.packed_gains)
        force = p[dyn.P_DRIVE_GAIN] * u2
        assert force > 1.5 * robot.rolling_resistance * robot.mass * 9.81
