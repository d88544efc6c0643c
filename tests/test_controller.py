"""The tracking law against independent references: the exact motion of the CG along a circle
and a clothoid (scipy's solve_ivp at tight tolerances), the slip plant's steady turn, and the
paper's quasi-static law beside it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ackermann.core import controller
from ackermann.core import dynamics as dyn
from ackermann.core.closed_loop import run_closed_loop
from ackermann.core.controller import ControllerGains, TrackingLaw, sideslip, track
from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import Plant, pack_parameters

ROBOT = RobotParams()
NOMINAL = pack_parameters(ROBOT, AsymmetryParams(), GroundParams(0.8))
L, LR = ROBOT.wheelbase, ROBOT.wheelbase * ROBOT.distance_ratio
SIDESLIP = ControllerGains().pack()
PAPER_FL = ControllerGains(kp=1.44, kd=2.4, k_steer=10.0, law="paper")  # controller=paper_fl
PAPER = PAPER_FL.pack()


def cg_motion(vx: float, delta0: float, rate: float, t_end: float):
    """The no-slip robot's CG under delta(t) = delta0 + rate t at constant v_x, integrated
    here (x' = v_x (cos psi - Cl tan delta sin psi), y' = v_x (sin psi + Cl tan delta cos psi),
    psi' = v_x tan delta / l): a circle for rate 0, a clothoid-like spiral otherwise."""
    cl = LR / L

    def rhs(t, s):
        tan_d = math.tan(delta0 + rate * t)
        return [
            vx * (math.cos(s[2]) - cl * tan_d * math.sin(s[2])),
            vx * (math.sin(s[2]) + cl * tan_d * math.cos(s[2])),
            vx * tan_d / L,
        ]

    sol = solve_ivp(rhs, (0.0, t_end), [0.0, 0.0, 0.0], rtol=1e-12, atol=1e-13, dense_output=True)
    return sol.sol, rhs


def exact_point(vx, delta0, rate, t, h=1e-4):
    """(state, reference) at time t: the CG's position, velocity and acceleration, the last by
    central differences of the velocity along the integrated motion."""
    path, rhs = cg_motion(vx, delta0, rate, t + 2 * h)
    s = path(t)
    v = np.array(rhs(t, s)[:2])
    acc = (np.array(rhs(t + h, path(t + h))[:2]) - np.array(rhs(t - h, path(t - h))[:2])) / (2 * h)
    state = np.array([s[0], s[1], s[2], vx, delta0 + rate * t, rate])
    return state, np.array([s[0], s[1], v[0], v[1], acc[0], acc[1]])


@pytest.mark.parametrize("rate", [0.0, 0.05, -0.08])
def test_on_the_exact_motion_the_law_asks_for_the_steering_rate_that_made_it(rate):
    # on the reference, with no error, the sideslip law's steering rate is the true delta'
    # (0 on the circle), and its voltage holds v_x: the inversion is exact, beta' included
    state, ref = exact_point(0.7, 0.15, rate, 2.0)
    u1, u2, _ = track(state, ref, NOMINAL, SIDESLIP)
    assert u1 == pytest.approx(rate, abs=2e-6)
    # the voltage for which the plant's own longitudinal model has v_x' = 0 (bisection)
    tan_d, cos_d = math.tan(state[4]), math.cos(state[4])

    def accel(volts):
        return dyn._longitudinal_accel(0.7, volts, tan_d, cos_d, rate, NOMINAL)

    lo, hi = 0.0, 12.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if accel(mid) < 0 else (lo, mid)
    assert u2 == pytest.approx(lo, rel=1e-6)


def test_the_papers_law_leads_the_sideslip_on_a_clothoid():
    # the quasi-static law sets beta to its steady value for chi'_des: on a clothoid that
    # asks for an angle ahead of the true one by about (lr / V) delta' (the lead it ignores)
    vx, rate = 0.7, 0.05
    state, ref = exact_point(vx, 0.15, rate, 2.0)
    _, _, d_des = track(state, ref, NOMINAL, PAPER)
    lead = d_des - state[4]
    assert lead > 0
    assert lead == pytest.approx(
        LR / (vx / math.cos(math.atan(LR / L * math.tan(state[4])))) * rate, rel=0.15
    )
    u1_paper, _, _ = track(state, ref, NOMINAL, PAPER)
    assert u1_paper == pytest.approx(PAPER_FL.k_steer * lead)
    assert abs(u1_paper - rate) > 0.5 * rate  # k_steer x lead (2 delta' here), not delta'


def test_the_slip_models_sideslip_is_the_slip_plants_steady_turn():
    # the dynamic plant (symmetric, linear tires well inside mu) held at a steering angle
    # and voltage reaches a steady turn; the law's quasi-steady sideslip and yaw rate match it
    plant = Plant.create(ROBOT, AsymmetryParams(), GroundParams(0.8), kind="dynamic")
    delta, volts = 0.12, 6.0
    x = plant.initial_state(1, v_x=0.5)
    x[0, dyn.DELTA] = delta
    cmd = np.array([[0.0, volts]])
    for _ in range(1500):
        x = plant.step(x, cmd)
    vx, vy, r = x[0, dyn.VX], x[0, dyn.VY], x[0, dyn.YAW_RATE]
    beta_slip, tan_e, _ = sideslip(vx, delta, NOMINAL, True)
    beta_kin, _, _ = sideslip(vx, delta, NOMINAL, False)
    true_beta = math.atan2(vy, vx)
    assert abs(true_beta - beta_kin) > 4e-3  # the slip is there to see (30x the bound below)
    assert beta_slip == pytest.approx(true_beta, abs=1.5e-4)  # 3e-5 here
    assert vx * tan_e / L == pytest.approx(r, rel=3e-3)


def test_the_sideslip_derivative_is_the_derivative():
    for slip in (False, True):
        for d in (-0.4, 0.0, 0.2):
            h = 1e-6
            beta, _, dbeta = sideslip(0.8, d, NOMINAL, slip)
            numeric = (
                sideslip(0.8, d + h, NOMINAL, slip)[0] - sideslip(0.8, d - h, NOMINAL, slip)[0]
            ) / (2 * h)
            assert dbeta == pytest.approx(numeric, rel=1e-6)


def clothoid_run(law: ControllerGains, duration: float = 6.0):
    """Close the loop on the exact motion of a varying-curvature turn, from its start."""
    plant = Plant.create(ROBOT, AsymmetryParams(), GroundParams(0.8), kind="kinematic")
    vx, rate = 0.7, 0.04
    t = plant.dt * np.arange(int(duration / plant.dt) + 1)
    path, rhs = cg_motion(vx, -0.12, rate, duration + 0.01)
    h = 1e-4
    refs = np.empty((len(t), 6))
    for i, ti in enumerate(t):
        s = path(ti)
        v = rhs(ti, s)
        lo = rhs(max(ti - h, 0.0), path(max(ti - h, 0.0)))
        hi = rhs(ti + h, path(ti + h))
        refs[i] = (
            s[0],
            s[1],
            v[0],
            v[1],
            (hi[0] - lo[0]) / (ti + h - max(ti - h, 0.0)),
            (hi[1] - lo[1]) / (ti + h - max(ti - h, 0.0)),
        )
    x0 = plant.initial_state(1, v_x=vx)
    x0[0, dyn.DELTA], x0[0, dyn.OMEGA] = -0.12, rate
    run = run_closed_loop(plant, TrackingLaw.design(ROBOT, law), x0, refs[None])
    return np.hypot(run.state("x")[:, 0] - refs[:, 0], run.state("y")[:, 0] - refs[:, 1])


def test_in_closed_loop_the_sideslip_law_stays_on_a_clothoid_the_papers_law_leaves():
    err_new = clothoid_run(ControllerGains())
    err_paper = clothoid_run(PAPER_FL)
    assert err_new.max() < 2e-6  # 0.6 um: the servo's 10 ms lag and the held commands
    assert err_paper.max() > 1e-3  # 5.3 mm: the lead of about lr / V it ignores


def test_a_slip_model_law_refuses_the_no_slip_plant():
    plant = Plant.create(ROBOT, AsymmetryParams(), GroundParams(0.8), kind="kinematic")
    law = TrackingLaw.design(ROBOT, dt=plant.dt, slip=True)
    with pytest.raises(ValueError, match="dynamic plant"):
        run_closed_loop(plant, law, plant.initial_state(1), np.zeros((1, 3, 6)))


def test_an_unknown_law_is_refused_by_name():
    with pytest.raises(ValueError, match="law must be one of sideslip, paper"):
        ControllerGains(law="pid")


# the law on the robot's own model (controller.model=known)
ASYMMETRIC = AsymmetryParams(
    steer_time_constant_right=0.05,
    steer_gain_right=0.85,
    steer_misalignment_deg=1.5,
    drive_torque_right=0.9,
)
KNOWN = pack_parameters(ROBOT, ASYMMETRIC, GroundParams(0.8))


@pytest.mark.parametrize("command, omega", [(0.3, 0.0), (-0.3, 0.0), (-0.2, 0.25), (0.5, -0.1)])
def test_the_inverted_servo_command_moves_the_servo_as_the_fast_symmetric_servo(command, omega):
    # the rate lag tau omega' = g u1 - omega of either branch, held over one period (its exact
    # response, dyn.steering_at), ends at the rate the unit-gain servo with the faster
    # branch's tau reaches under the law's command
    dt = 0.01
    u1 = controller.invert_servo(command, omega, KNOWN, dt)
    tau, gain = dyn.steering_branch(u1 + omega, KNOWN)
    _, reached = dyn.steering_at(0.0, omega, gain * u1, tau, dt, 10.0)
    _, wanted = dyn.steering_at(0.0, omega, command, 0.01, dt, 10.0)
    assert reached == pytest.approx(wanted, rel=1e-9, abs=1e-12)
    if command < 0 and omega == 0.0:  # the right branch: weaker and slower, so more is asked
        assert u1 < command / 0.85


def test_a_reversal_the_slow_branch_cannot_make_gets_the_fast_branchs_command():
    # the servo still turning right (omega < 0, the slow, weak branch) and a command to the
    # left: no command of either branch's direction reaches the fast servo's rate within the
    # period (the left one reverses too far, the right one too little), so the inversion asks
    # what the fast branch would (here the command itself), not a rate on the branch boundary
    dt, command, omega = 0.01, 0.05, -0.1
    a_0, a_r = math.exp(-dt / 0.01), math.exp(-dt / 0.05)
    target = command + (omega - command) * a_0
    just_left = 1.0 * (-omega) * (1 - a_0) + omega * a_0  # the least a left command reaches
    just_right = 0.85 * (-omega) * (1 - a_r) + omega * a_r  # the most a right one reaches
    assert just_right < target < just_left
    assert controller.invert_servo(command, omega, KNOWN, dt) == pytest.approx(command)


def test_equal_unit_branches_invert_to_the_command_itself():
    for command, omega in ((0.3, 0.0), (-0.2, 0.1)):
        assert controller.invert_servo(command, omega, NOMINAL, 0.01) == pytest.approx(
            command, rel=1e-12
        )


def test_the_drive_share_is_what_the_plants_wheels_give():
    # the no-slip plant's forward force from the motor force F_D on unequal wheels (inside
    # their adhesion), over F_D, is the share the known law divides by; equal wheels give 1
    v, tan_d = 0.8, math.tan(0.2)
    for p, slip in ((KNOWN, False), (NOMINAL, False), (KNOWN, True)):
        share = controller.drive_share(tan_d, p, slip)
        u2 = (p[dyn.P_DRIVE_DAMPING] * v + 0.5) / p[dyn.P_DRIVE_GAIN]  # F_D = 0.5 N
        fd = dyn.motor_force(v, u2, p)
        assert fd == pytest.approx(0.5)
        forward = dyn._drive_force(v, u2, tan_d, p) + dyn.rolling_force(v, p)
        if not slip:
            assert share * fd == pytest.approx(forward, rel=1e-6)  # far inside the adhesion
        else:  # the slip plant turns the wheels' difference into a yaw moment, not thrust
            assert share == pytest.approx(0.95)
    assert controller.drive_share(tan_d, NOMINAL, False) == 1.0


def test_on_the_symmetric_robot_the_known_model_is_the_nominal_law():
    state, ref = exact_point(0.7, 0.15, 0.05, 2.0)
    nominal = track(state, ref, NOMINAL, SIDESLIP)
    known = track(state, ref, NOMINAL, ControllerGains(model="known").pack())
    assert known == pytest.approx(nominal, rel=1e-12)


def asymmetric_clothoid_run(law: ControllerGains) -> np.ndarray:
    """The clothoid of :func:`clothoid_run` driven by the robot with the misaligned, weak and
    slow right steering branch and the weaker right wheel (no dead time)."""
    plant = Plant.create(ROBOT, ASYMMETRIC, GroundParams(0.8), kind="kinematic")
    vx, rate, duration = 0.7, 0.04, 6.0
    t = plant.dt * np.arange(int(duration / plant.dt) + 1)
    path, rhs = cg_motion(vx, -0.12, rate, duration + 0.01)
    refs = np.empty((len(t), 6))
    h = 1e-4
    for i, ti in enumerate(t):
        s = path(ti)
        v = rhs(ti, s)
        lo, hi = rhs(max(ti - h, 0.0), path(max(ti - h, 0.0))), rhs(ti + h, path(ti + h))
        span = ti + h - max(ti - h, 0.0)
        refs[i] = (s[0], s[1], v[0], v[1], (hi[0] - lo[0]) / span, (hi[1] - lo[1]) / span)
    x0 = plant.initial_state(1, v_x=vx)
    x0[0, dyn.DELTA] = -0.12 - math.radians(ASYMMETRIC.steer_misalignment_deg)  # wheels on it
    x0[0, dyn.OMEGA] = rate
    law_design = TrackingLaw.design(ROBOT, law, asymmetry=ASYMMETRIC)
    run = run_closed_loop(plant, law_design, x0, refs[None])
    return np.hypot(run.state("x")[:, 0] - refs[:, 0], run.state("y")[:, 0] - refs[:, 1])


def test_on_its_own_model_the_law_keeps_the_asymmetric_robot_on_a_clothoid():
    # misalignment, a weak and slow right branch and a weaker right wheel, all known: the law
    # inverts them and stays as close as the symmetric robot does (0.7 um against 0.6 um);
    # on the nominal model the same robot leaves by the misalignment's 14 mm
    known = asymmetric_clothoid_run(ControllerGains(model="known"))
    nominal = asymmetric_clothoid_run(ControllerGains())
    symmetric = clothoid_run(ControllerGains())
    assert known.max() < 1.5 * symmetric.max()
    assert known.max() < 2e-6
    assert nominal.max() > 1e-2


def test_an_unknown_model_is_refused_by_name():
    with pytest.raises(ValueError, match="model must be one of nominal, known"):
        ControllerGains(model="exact")
