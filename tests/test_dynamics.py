"""Physics of the plant against independent references: analytic solutions, the
Euler-Lagrange structure, energy, mirror symmetry, and a general-purpose ODE solver."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ASYMMETRIC, make_plant, mirror
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ackermann.core import dynamics as dyn
from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
from ackermann.core.plant import BRANCH_BLEND, Plant


def _p(plant):
    return plant.params[0]


# --- Euler-Lagrange structure ------------------------------------------------------------------


def _S(psi, delta, lr, l):
    t = math.tan(delta)
    return np.array(
        [
            math.cos(psi) - lr / l * t * math.sin(psi),
            math.sin(psi) + lr / l * t * math.cos(psi),
            t / l,
        ]
    )


@pytest.mark.parametrize("delta", [-0.5, -0.2, 0.0, 0.1, 0.45])
def test_projected_inertia_is_twice_the_kinetic_energy_per_speed_squared(robot, delta):
    """M(delta) v_x^2 / 2 = T = (m |v_C|^2 + J psi'^2) / 2, with H = diag(m, m, J) SPD."""
    p = _p(make_plant())
    H = np.diag([robot.mass, robot.mass, robot.inertia])
    assert np.all(np.linalg.eigvalsh(H) > 0)
    S = _S(0.7, delta, robot.rear_distance, robot.wheelbase)
    assert dyn.mass_term(delta, p) == pytest.approx(S @ H @ S, rel=1e-12)
    # the same from the rigid body's kinetic energy, written without S
    v = 0.8
    t = math.tan(delta)
    v_c2 = v**2 * (1 + (robot.rear_distance / robot.wheelbase * t) ** 2)
    energy = 0.5 * (robot.mass * v_c2 + robot.inertia * (v * t / robot.wheelbase) ** 2)
    assert 0.5 * dyn.mass_term(delta, p) * v**2 == pytest.approx(energy, rel=1e-12)
    # and the no-slip constraints annihilate S
    lr, lf = robot.rear_distance, robot.front_distance
    A = np.array(
        [
            [-math.sin(0.7), math.cos(0.7), -lr],
            [-math.sin(0.7 + delta), math.cos(0.7 + delta), lf * math.cos(delta)],
        ]
    )
    assert np.abs(A @ S).max() < 1e-14


@pytest.mark.parametrize("delta, v", [(0.3, 0.4), (-0.45, 0.9), (0.1, 0.0)])
def test_generalized_drive_force_is_the_wheels_virtual_power(robot, delta, v):
    """F v_x = sum of rear wheel force x wheel contact speed, for unequal torque shares."""
    asym = AsymmetryParams(drive_torque_left=1.0, drive_torque_right=0.6)
    plant = make_plant(asymmetry=asym, friction=1.5)
    p = _p(plant)
    u2 = 0.3 + 36.42 / 4.348 * v  # small drive force: far from the adhesion limit
    fd = robot.drive_force_gain * u2 - robot.drive_force_damping * v
    f_left, f_right = 0.5 * 1.0 * fd, 0.5 * 0.6 * fd
    # rear contact points r = (-lr, +-b/2) move at v_C + omega x r; per unit v_x, in body x:
    omega = math.tan(delta) / robot.wheelbase  # yaw rate per unit v_x
    r_left, r_right = (
        np.array([-robot.rear_distance, robot.track / 2]),
        np.array([-robot.rear_distance, -robot.track / 2]),
    )
    speed_left = 1.0 - omega * r_left[1]  # x of (1, Cl t) + omega e_z x r
    speed_right = 1.0 - omega * r_right[1]
    rolling = robot.rolling_resistance * robot.mass * 9.81 * math.tanh(v / 0.01)
    expected = f_left * speed_left + f_right * speed_right - rolling
    assert dyn.kinematic_drive_force(v, u2, delta, p) == pytest.approx(expected, rel=1e-6)


def test_load_transfer_goes_to_the_outer_wheel(robot):
    p = _p(make_plant("dynamic"))
    v, r = 1.0, 0.8  # left turn: outer wheel is the right one
    f = dyn.tire_forces(v, 0.0, r, 0.2, 8.0, p)
    fz_left, fz_right = f[5], f[6]
    expected = (
        2
        * robot.front_distance
        / robot.wheelbase
        * robot.mass
        * v
        * r
        * robot.cg_height
        / robot.track
    )
    assert fz_right > fz_left
    assert fz_right - fz_left == pytest.approx(expected, rel=1e-12)
    g = dyn.tire_forces(v, 0.0, -r, -0.2, 8.0, p)
    assert (g[5], g[6]) == pytest.approx((fz_right, fz_left), rel=1e-12)


def test_mdot_minus_two_c_vanishes():
    p = _p(make_plant())
    t = np.linspace(0, 2, 201)
    delta = 0.4 * np.sin(3 * t)
    rate = 1.2 * np.cos(3 * t)
    h = 1e-6  # M depends on delta only: M' = dM/ddelta * delta', central difference in delta
    mdot = np.array(
        [
            (dyn.mass_term(d + h, p) - dyn.mass_term(d - h, p)) / (2 * h) * w
            for d, w in zip(delta, rate, strict=True)
        ]
    )
    C = np.array([dyn.coriolis_term(d, w, p) for d, w in zip(delta, rate, strict=True)])
    assert np.abs(mdot - 2 * C).max() < 1e-7 * np.abs(C).max()
    assert np.abs(C).max() > 0.1  # the term is not trivially zero


def test_energy_balance_along_a_trajectory():
    """dT/dt = F V_x with T = M(delta) V_x^2 / 2, from the integrated trajectory."""
    plant = make_plant(dt=0.001)
    p = _p(plant)
    n = 3000
    cmds = np.zeros((n, 1, 2))
    cmds[:, 0, 0] = 0.8 * np.cos(np.linspace(0, 6, n))  # smooth steering sweep
    cmds[:, 0, 1] = 6.0
    s = plant.rollout(plant.initial_state(1, v_x=0.3), cmds)[:, 0]
    T = np.array([0.5 * dyn.mass_term(r[dyn.DELTA], p) * r[dyn.VX] ** 2 for r in s])
    power = np.array(
        [dyn.kinematic_drive_force(r[dyn.VX], 6.0, r[dyn.DELTA], p) * r[dyn.VX] for r in s]
    )
    dT = (T[2:] - T[:-2]) / (2 * plant.dt)
    err = np.abs(dT - power[1:-1])
    assert err[10:].max() < 1e-3 * np.abs(power).max()


# --- kinematics ----------------------------------------------------------------------------


@pytest.mark.parametrize("delta", [0.1, -0.25, 0.45])
def test_constant_steer_traces_the_analytic_circle(robot, delta):
    plant = make_plant(substeps=4)  # RK4 error (~1e-9 m at h = T) well below the check
    n = 2000
    cmds = np.zeros((n, 1, 2))
    cmds[:, 0, 1] = 5.0  # speed changes; the kinematic path must not
    s = plant.rollout(plant.initial_state(1, v_x=0.2, delta=delta), cmds)[:, 0]
    lr, l = robot.rear_distance, robot.wheelbase
    R = math.sqrt(lr**2 + (l / math.tan(delta)) ** 2)
    centre = np.array([-lr, l / math.tan(delta)])  # ICR, from the rear axle at start
    dist = np.hypot(s[:, 0] - centre[0], s[:, 1] - centre[1])
    assert np.abs(dist - R).max() < 1e-9
    # yaw rate psi' = V_x tan(delta)/l: heading gained equals path length / R_rear
    arc = np.sum(np.hypot(np.diff(s[:, 0]), np.diff(s[:, 1])))
    assert abs(s[-1, dyn.PSI]) == pytest.approx(
        arc * math.cos(math.atan(lr / l * math.tan(delta))) * abs(math.tan(delta)) / l, rel=1e-5
    )


def test_steering_servo_matches_its_ode():
    """Exact ZOH solution vs solve_ivp of delta' = omega, tau omega' = ca u1 - omega."""
    tau, g = 0.03, 0.7
    sol = solve_ivp(
        lambda t, z: [z[1], (g - z[1]) / tau],
        (0, 0.2),
        [0.05, -0.4],
        rtol=1e-12,
        atol=1e-14,
        dense_output=True,
    )
    for t in (0.001, 0.01, 0.05, 0.2):
        d, w = dyn.steering_at(0.05, -0.4, g, tau, t, 1.0)
        assert d == pytest.approx(sol.sol(t)[0], abs=1e-11)
        assert w == pytest.approx(sol.sol(t)[1], abs=1e-10)


def _servo_with_stop(d0, w0, g, tau, t_end, stop):
    """solve_ivp of the servo with the stop as an event: at a hit omega -> 0, then held while
    g pushes into the stop, free again if it pulls away."""
    t, z = 0.0, np.array([d0, w0])
    while t < t_end:

        def hit(_t, y):
            return abs(y[0]) - stop

        hit.terminal = True
        hit.direction = 1
        sol = solve_ivp(
            lambda _t, y: [y[1], (g - y[1]) / tau],
            (t, t_end),
            z,
            events=hit,
            rtol=1e-12,
            atol=1e-14,
        )
        t, z = sol.t[-1], sol.y[:, -1]
        if sol.status != 1:
            break
        z = np.array([math.copysign(stop, z[0]), 0.0])
        if z[0] * g >= 0:  # held there to the end
            break
    return z


@pytest.mark.parametrize(
    "d0, w0, g",
    [
        (0.45, 4.0, 5.0),
        (0.45, 9.0, -3.0),
        (-0.5, -2.0, 1.0),
        (0.0, 0.0, 5.0),
        (math.radians(30), 0.0, 2.0),
        (math.radians(30), 0.0, -2.0),
        (math.radians(30), -3.0, 5.0),  # leaves the stop, is pushed back into it
    ],
)
def test_servo_plan_matches_the_ode_with_the_stop_as_an_event(d0, w0, g):
    """Hit, hold and release at the stop, within one period, against an event-driven solver
    (among them a servo that overshoots to the stop and turns back within the period)."""
    tau, stop = 0.01, math.radians(30)
    for t_end in (0.002, 0.01, 0.03, 0.1):
        plan = dyn.servo_plan(d0, w0, g, tau, t_end, stop)
        d, w = dyn.servo_at(plan, g, tau, t_end, stop, True)
        ref = _servo_with_stop(d0, w0, g, tau, t_end, stop)
        assert d == pytest.approx(ref[0], abs=1e-10)
        assert w == pytest.approx(ref[1], abs=1e-8)


def test_a_stop_hit_keeps_rk4_fourth_order_and_energy():
    """The lossless no-slip plant (no drive, no damping, no rolling resistance) conserves
    T = M(delta) v_x^2 / 2 exactly in continuous time, also when the wheels hit the stop
    (delta stays continuous). Steered into the stop mid-period, the energy error of the
    scheme falls with the sub-step h at RK4's order 4 (a kink inside a step gives order 1:
    it was 1e-3 of T, whatever the sub-steps)."""
    robot = RobotParams(drive_damping=0.0, rolling_resistance=0.0)
    errors = []
    for n in (1, 2, 4, 8):
        plant = Plant.create(robot, AsymmetryParams(), GroundParams(0.8), dt=0.01, substeps=n)
        s0 = plant.initial_state(1, v_x=1.0, delta=0.40, omega_delta=3.0)
        cmds = np.zeros((3, 1, 2))
        cmds[:, 0, 0] = 5.0  # full rate: the stop (0.5236 rad) is hit in the third period
        s = plant.rollout(s0, cmds)[:, 0]
        assert s[2, dyn.DELTA] < math.radians(30) == s[3, dyn.DELTA]
        p = _p(plant)
        energy = [0.5 * dyn.mass_term(r[dyn.DELTA], p) * r[dyn.VX] ** 2 for r in s]
        errors.append(abs(energy[-1] / energy[0] - 1.0))
    slope = np.polyfit(np.log([1, 2, 4, 8]), np.log(errors), 1)[0]
    assert slope < -3.7, errors
    assert errors[0] < 1e-5


# --- discretization against a general ODE solver ------------------------------------------------


def _reference(plant, s0, cmds):
    """solve_ivp (DOP853, rtol 1e-12) of the continuous model, command held per period."""
    p = _p(plant)
    dynamic = plant.kind == "dynamic"
    out = [s0.copy()]
    s = s0.copy()
    for u1, u2 in cmds:

        def f(t, z, u1=u1, u2=u2):
            d = np.empty(plant.n_physical)
            dyn.continuous_rhs(z, u1, u2, p, dynamic, d)
            return d

        s = solve_ivp(f, (0, plant.dt), s, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        out.append(s)
    return np.array(out)


def _maneuver(n, dt):
    t = dt * np.arange(n)
    cmds = np.zeros((n, 2))
    cmds[:, 0] = 0.5 * np.cos(1.3 * t)  # delta ~ 0.38 sin(1.3 t): clear of the stop
    cmds[:, 1] = 5.0 + 1.5 * np.sin(0.7 * t)
    return cmds


@pytest.mark.parametrize(
    "kind, substeps", [("kinematic", (1, 2, 4, 8)), ("dynamic", (2, 4, 8, 16))]
)
def test_rk4_converges_to_solve_ivp_with_fourth_order(kind, substeps):
    """Error slope against the sub-step size h = T/n is RK4's 4 (dynamic: once h*lambda is
    inside RK4's asymptotic range, which T = 0.05 s with one sub-step is not)."""
    dt = 0.05
    cmds = _maneuver(60, dt)
    ref_plant = make_plant(kind, dt=dt, substeps=1)
    s0 = ref_plant.initial_state(1, v_x=0.5)[0]
    ref = _reference(ref_plant, s0, cmds)
    errors = []
    hs = []
    for n in substeps:
        plant = make_plant(kind, dt=dt, substeps=n)
        s = plant.rollout(s0[None], cmds[:, None, :])[:, 0]
        assert s[:, dyn.VX].min() > 0.3  # above the slip angles' speed floor
        errors.append(np.abs(s[:, :2] - ref[:, :2]).max())
        hs.append(dt / n)
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert 3.5 < slope < 4.6, (errors, slope)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_default_scheme_is_accurate_at_the_paper_sample_time(kind):
    plant = make_plant(kind)  # T = 0.01 s, automatic sub-steps
    cmds = _maneuver(500, plant.dt)
    s0 = plant.initial_state(1, v_x=0.5)[0]
    ref = _reference(plant, s0, cmds)
    s = plant.rollout(s0[None], cmds[:, None, :])[:, 0]
    assert np.abs(s[:, :2] - ref[:, :2]).max() < 1e-6  # metres, over 5 s


# --- symmetry -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
@settings(max_examples=40, deadline=None)
@given(raw=st.lists(st.floats(-1, 1), min_size=10, max_size=10))
def test_symmetric_plant_mirrors_exactly(kind, raw):
    plant = make_plant(kind)
    s = plant.initial_state(
        1,
        v_x=0.3 + 0.5 * abs(raw[0]),
        psi=3 * raw[1],
        delta=0.4 * raw[2],
        omega_delta=raw[3],
        x=raw[4],
        y=raw[5],
    )
    if kind == "dynamic":
        s[0, dyn.VY] += 0.05 * raw[6]
        s[0, dyn.YAW_RATE] += 0.2 * raw[7]
    u = np.array([[3 * raw[8], 6 + 6 * raw[9]]])
    um = u * np.array([-1.0, 1.0])
    a = plant.step(mirror(plant, s), um)
    b = mirror(plant, plant.step(s, u))
    assert np.allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_asymmetric_plant_does_not_mirror(kind):
    plant = make_plant(kind, ASYMMETRIC)
    s = plant.initial_state(1, v_x=0.5)
    u = np.array([[1.0, 5.0]])
    left = s.copy()
    right = s.copy()
    for _ in range(100):
        left = plant.step(left, u)
        right = plant.step(right, u * np.array([-1.0, 1.0]))
    assert np.abs(left[0, :6] - mirror(plant, right)[0, :6]).max() > 1e-2


@pytest.mark.parametrize(
    "knob",
    [
        {"steer_time_constant_right": 0.05},
        {"steer_gain_right": 0.85},
        {"steer_misalignment_deg": 1.0},
        {"drive_torque_right": 0.9},
    ],
)
def test_each_asymmetry_knob_breaks_the_mirror(knob):
    plant = make_plant("dynamic", AsymmetryParams(**knob))
    s = plant.initial_state(2, v_x=0.5)
    u = np.array([[1.0, 5.0], [-1.0, 5.0]])
    zero = np.array([[0.0, 5.0], [0.0, 5.0]])
    for k in range(150):
        s = plant.step(s, u if k < 30 else zero)
    assert np.abs(s[0, :8] - mirror(plant, s[1:2])[0, :8]).max() > 1e-6


def _mirror_gap(plant):
    s = plant.initial_state(2, v_x=1.0)
    u = np.array([[2.0, 8.0], [-2.0, 8.0]])
    for _ in range(200):
        s = plant.step(s, u)
    return np.abs(s[0, :8] - mirror(plant, s[1:2])[0, :8]).max()


def test_unequal_rear_stiffness_acts_mostly_through_load_transfer():
    """Unequal Cs alone barely matters in a linear model; with load transfer onto saturating
    tires it does (docs/model.md). Without CG height only the +-r b/2 slip-angle split remains."""
    soft = AsymmetryParams(rear_stiffness_right=0.5)
    with_transfer = _mirror_gap(make_plant("dynamic", soft, friction=0.3))
    flat = Plant.create(RobotParams(cg_height=0.0), soft, GroundParams(0.3), kind="dynamic")
    without = _mirror_gap(flat)
    assert with_transfer > 1e-3
    assert with_transfer > 3 * without


def test_reflected_motor_inertia_slows_the_drive_as_predicted():
    """No steer, no rolling resistance, far from adhesion: v(t) = G u2/D (1 - exp(-D t/m'))."""
    for reflect in (False, True):
        robot = RobotParams(rolling_resistance=0.0, reflect_motor_inertia=reflect)
        plant = Plant.create(
            robot, AsymmetryParams(), GroundParams(1.5), kind="kinematic", substeps=4
        )  # RK4 error (lambda h)^4 ~ 1e-7 of the speed, below the check
        n = 300
        cmds = np.tile([0.0, 0.5], (n, 1, 1))
        v = plant.rollout(plant.initial_state(1), cmds)[:, 0, dyn.VX]
        m_eff = robot.mass + robot.reflected_motor_mass
        t = plant.dt * np.arange(n + 1)
        G, D = robot.drive_force_gain, robot.drive_force_damping
        analytic = G * 0.5 / D * (1 - np.exp(-D * t / m_eff))
        assert np.abs(v - analytic).max() < 1e-6 * analytic.max()


# --- batch, saturation, friction, dead time -------------------------------------------------------


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_batch_rows_equal_single_robot_runs(kind):
    plant = make_plant(kind, ASYMMETRIC)
    rng = np.random.default_rng(0)
    B = 100  # above the threshold of the threaded kernel
    s = plant.initial_state(B, v_x=0.5)
    s[:, dyn.PSI] = rng.uniform(-3, 3, B)
    s[:, dyn.DELTA] = rng.uniform(-0.4, 0.4, B)
    u = np.column_stack([rng.uniform(-4, 4, B), rng.uniform(0, 12, B)])
    batch = plant.step(s, u)
    for i in (0, 17, 63, 99):
        assert np.array_equal(batch[i], plant.step(s[i : i + 1], u[i : i + 1])[0])


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_a_threaded_rollout_equals_each_robot_run_alone(kind):
    """Above the threshold the rollout runs threads over robots (one parallel region for the
    whole run): each robot's rows are its run alone, and the same as stepping it."""
    plant = make_plant(kind, ASYMMETRIC)
    rng = np.random.default_rng(1)
    B, K = 80, 60
    s = plant.initial_state(B, v_x=0.5)
    s[:, dyn.PSI] = rng.uniform(-3, 3, B)
    u = np.stack([np.column_stack([rng.uniform(-4, 4, B), rng.uniform(0, 12, B)])] * K)
    u[:, :, 0] *= np.sign(np.sin(np.arange(K) / 7.0))[:, None]  # both steering branches
    run = plant.rollout(s, u)
    for i in (0, 41, 79):
        assert np.array_equal(run[:, i], plant.rollout(s[i : i + 1], u[:, i : i + 1])[:, 0])
    stepped = s
    for k in range(K):
        stepped = plant.step(stepped, u[k])
    assert np.array_equal(run[-1], stepped)


def test_per_robot_parameter_rows():
    a = make_plant("dynamic")
    b = make_plant("dynamic", friction=0.1)
    both = a.stack([b])
    s = a.initial_state(2, v_x=1.0)
    u = np.array([[4.0, 12.0], [4.0, 12.0]])
    out = both.step(s, u)
    assert np.array_equal(out[0], a.step(s[:1], u[:1])[0])
    assert np.array_equal(out[1], b.step(s[1:], u[1:])[0])


@settings(max_examples=200, deadline=None)
@given(
    delta=st.floats(-0.6, 0.6),
    omega=st.floats(-20, 20),
    u1=st.floats(-1e3, 1e3),
    u2=st.floats(-1e3, 1e3),
    kind=st.sampled_from(["kinematic", "dynamic"]),
)
def test_saturations_hold(delta, omega, u1, u2, kind):
    plant = make_plant(kind)
    p = _p(plant)
    max_steer = p[dyn.P_MAX_STEER]
    s = plant.initial_state(
        1, v_x=0.5, delta=float(np.clip(delta, -max_steer, max_steer)), omega_delta=omega
    )
    out = plant.step(s, np.array([[u1, u2]]))[0]
    assert abs(out[dyn.DELTA]) <= max_steer
    rate_limit = max(abs(omega), p[dyn.P_GAIN_L] * p[dyn.P_MAX_STEER_CMD])
    assert abs(out[dyn.OMEGA]) <= rate_limit + 1e-12
    # the drive never beats the motor's 12 V top speed
    assert out[dyn.VX] <= 12 * p[dyn.P_DRIVE_GAIN] / p[dyn.P_DRIVE_DAMPING] + 1e-9
    # command clipping: anything beyond the limits acts like the limit
    clipped = plant.step(s, np.array([[np.clip(u1, -5, 5), np.clip(u2, -12, 12)]]))[0]
    assert np.array_equal(out, clipped)


def _lateral_acceleration(plant, s, u2):
    d = np.empty(plant.n_physical)
    dyn.continuous_rhs(s, 0.0, u2, _p(plant), True, d)
    return d[dyn.VY] + s[dyn.YAW_RATE] * s[dyn.VX]


@pytest.mark.parametrize("mu", [0.1, 0.4, 0.9])
def test_tire_forces_respect_the_friction_limit(mu, robot):
    plant = make_plant("dynamic", friction=mu)
    p = _p(plant)
    s = plant.initial_state(1, v_x=1.2)
    a_lat, usage = [], []
    fz_front = robot.mass * 9.81 * robot.rear_distance / robot.wheelbase
    for _ in range(300):  # full steer at 1.2 m/s: lateral demand far beyond adhesion
        s = plant.step(s, np.array([[5.0, 10.0]]))  # 10 V ~ cruise: little drive force
        r = s[0]
        a_lat.append(_lateral_acceleration(plant, r, 10.0))
        f = dyn.tire_forces(r[dyn.VX], r[dyn.VY], r[dyn.YAW_RATE], r[dyn.DELTA], 10.0, p)
        usage.append(
            [
                abs(f[0]) / (mu * fz_front),
                math.hypot(f[1], f[2]) / (mu * f[5]),
                math.hypot(f[3], f[4]) / (mu * f[6]),
            ]
        )
        assert f[5] + f[6] == pytest.approx(
            robot.mass * 9.81 * robot.front_distance / robot.wheelbase, rel=1e-12
        )
    usage = np.array(usage)
    assert usage.max() <= 1.0 + 1e-12  # every tire inside its friction circle
    assert np.abs(a_lat).max() <= mu * 9.81 * (1 + 1e-12)  # so the body: |a_lat| <= mu g
    if mu <= 0.4:  # ... and the limit binds: a step to full steer saturates the front
        assert usage[:, 0].max() > 0.99
        assert np.abs(a_lat).max() > 0.5 * mu * 9.81


def _body_acceleration(plant, s, u2):
    """|a| of the centre of gravity in the ground frame [m/s^2] at state s under u2."""
    d = np.empty(plant.n_physical)
    dyn.continuous_rhs(s[: plant.n_physical], 0.0, u2, _p(plant), True, d)
    return math.hypot(
        d[dyn.VX] - s[dyn.YAW_RATE] * s[dyn.VY], d[dyn.VY] + s[dyn.YAW_RATE] * s[dyn.VX]
    )


def _kinetic_energy(plant, s):
    p = _p(plant)
    return 0.5 * (
        (p[dyn.P_MASS] + p[dyn.P_MOTOR_MASS]) * s[..., dyn.VX] ** 2
        + p[dyn.P_MASS] * s[..., dyn.VY] ** 2
        + p[dyn.P_INERTIA] * s[..., dyn.YAW_RATE] ** 2
    )


_manoeuvre = st.fixed_dictionaries(
    {
        "mu": st.sampled_from([0.1, 0.2, 0.4, 0.6, 0.8, 0.9]),
        "v_x": st.floats(-0.6, 1.6),
        "v_y": st.floats(-0.5, 0.5),
        "yaw_rate": st.floats(-8, 8),
        "delta": st.floats(-0.52, 0.52),
        "u1": st.lists(st.floats(-5, 5), min_size=8, max_size=8),
        "u2": st.lists(st.floats(-12, 24), min_size=8, max_size=8),
        "max_voltage": st.sampled_from([12.0, 24.0]),
    }
)


def _random_run(m, robot):
    """150 periods of piecewise-constant random commands from a random state (spins,
    reversing, sliding sideways, standstill), on the slip plant."""
    plant = Plant.create(robot, AsymmetryParams(), GroundParams(m["mu"]), kind="dynamic")
    s = plant.initial_state(1, v_x=m["v_x"], delta=m["delta"])
    s[0, dyn.VY], s[0, dyn.YAW_RATE] = m["v_y"], m["yaw_rate"]
    cmds = np.repeat(np.column_stack([m["u1"], m["u2"]]), 19, axis=0)[:150, None, :]
    return plant, plant.rollout(s, cmds)[:, 0], cmds[:, 0, 1]


@settings(max_examples=60, deadline=None)
@given(m=_manoeuvre)
def test_the_body_never_accelerates_beyond_adhesion(m):
    """|a| <= (mu + c_rr) g at every state of random manoeuvres, the low-speed regime, spins
    and reversing included (the old blend reached 1.06-1.70 mu g there)."""
    robot = RobotParams(max_drive_voltage=m["max_voltage"])
    plant, states, u2 = _random_run(m, robot)
    limit = (m["mu"] + robot.rolling_resistance) * 9.81
    u2 = np.clip(u2, -m["max_voltage"], m["max_voltage"])
    worst = max(_body_acceleration(plant, s, u) for s, u in zip(states[:-1], u2, strict=True))
    assert worst <= 1.01 * limit


@settings(max_examples=60, deadline=None)
@given(m=_manoeuvre)
def test_a_lossless_slip_plant_never_gains_kinetic_energy(m):
    """No drive (u2 = 0, no back-EMF damping) and no rolling resistance: every tire force
    opposes its contact point's slip, so T = (m v_x^2 + m v_y^2 + J r^2)/2 can only fall,
    step by step, through every regime (the old low-speed blend gained 4.65%)."""
    m = {**m, "u2": [0.0] * 8}
    plant, states, _ = _random_run(m, RobotParams(drive_damping=0.0, rolling_resistance=0.0))
    energy = _kinetic_energy(plant, states)
    assert np.all(np.diff(energy) <= 1e-12 * energy[0] + 1e-300)


def test_a_steady_spin_stays_within_adhesion_and_loses_energy():
    """A robot spinning at 8 rad/s at standstill on ice (mu = 0.1) with the steering held:
    the tires brake the spin at the friction limit, no faster."""
    robot = RobotParams(drive_damping=0.0, rolling_resistance=0.0)
    plant = Plant.create(robot, AsymmetryParams(), GroundParams(0.1), kind="dynamic")
    s = plant.initial_state(1, v_x=0.0, delta=0.3)
    s[0, dyn.YAW_RATE] = 8.0
    states = plant.rollout(s, np.zeros((300, 1, 2)))[:, 0]
    energy = _kinetic_energy(plant, states)
    assert np.all(np.diff(energy) <= 0.0)
    assert energy[-1] < 0.01 * energy[0]  # it does stop
    assert max(_body_acceleration(plant, x, 0.0) for x in states) <= 0.1 * 9.81


@pytest.mark.parametrize("delta", [0.1, 0.3])
def test_at_low_speed_the_slip_plant_follows_the_no_slip_circle(delta):
    """Below the slip angles' speed floor the tires hold the no-slip constraint: at 0.08 m/s
    a constant steer traces the kinematic radius sqrt(lr^2 + (l / tan delta)^2)."""
    robot = RobotParams()
    plant = make_plant("dynamic", dt=0.01)
    volts = (
        plant.params[0, dyn.P_DRIVE_DAMPING] * 0.08 + robot.rolling_resistance * robot.mass * 9.81
    ) / plant.params[0, dyn.P_DRIVE_GAIN]
    s = plant.initial_state(1, v_x=0.08, delta=delta)
    cmds = np.zeros((3000, 1, 2))
    cmds[:, 0, 1] = volts
    xy = plant.rollout(s, cmds)[1000:, 0, :2]
    # least-squares circle (x^2 + y^2 = 2 a x + 2 b y + c) through the arc
    lhs = np.column_stack([2 * xy, np.ones(len(xy))])
    a, b, c = np.linalg.lstsq(lhs, (xy**2).sum(axis=1), rcond=None)[0]
    radius = math.sqrt(c + a * a + b * b)
    spread = np.hypot(xy[:, 0] - a, xy[:, 1] - b)
    lr, l = robot.rear_distance, robot.wheelbase
    assert radius == pytest.approx(math.hypot(lr, l / math.tan(delta)), rel=2e-3)
    assert spread.std() < 1e-3 * radius


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_in_a_speeding_turn_the_inner_rear_tire_saturates_first(side):
    """What docs/model.md says of the limit: in a steady turn whose speed rises, the inner
    rear tire reaches its friction circle first (load transfer takes its load, and it carries
    half the drive force), then the front, then the outer rear: the robot oversteers at the
    limit, as a rear-driven car under power does."""
    mu = 0.2
    plant = make_plant("dynamic", friction=mu)
    p = _p(plant)
    s = plant.initial_state(1, v_x=0.3, delta=side * 0.25)
    cmds = np.zeros((3000, 1, 2))
    cmds[:, 0, 1] = np.linspace(2.5, 12.0, 3000)
    states = plant.rollout(s, cmds)[:, 0]
    fz_front = p[dyn.P_MASS] * 9.81 * p[dyn.P_REAR_DIST] / p[dyn.P_WHEELBASE]
    first = {}
    for k, x in enumerate(states[:-1]):
        f = dyn.tire_forces(x[dyn.VX], x[dyn.VY], x[dyn.YAW_RATE], x[dyn.DELTA], cmds[k, 0, 1], p)
        use = {
            "front": abs(f[0]) / (mu * fz_front),
            "left": math.hypot(f[1], f[2]) / (mu * f[5]),
            "right": math.hypot(f[3], f[4]) / (mu * f[6]),
        }
        for tire, u in use.items():
            first.setdefault(tire, k) if u > 0.95 else None
    inner, outer = ("left", "right") if side > 0 else ("right", "left")
    assert first[inner] < first["front"] < first[outer]


def test_low_friction_changes_the_motion():
    runs = {}
    for mu in (0.1, 0.9):
        plant = make_plant("dynamic", friction=mu)
        s = plant.initial_state(1, v_x=1.0)
        for _ in range(200):
            s = plant.step(s, np.array([[3.0, 10.0]]))
        runs[mu] = s[0]
    assert np.hypot(*(runs[0.1][:2] - runs[0.9][:2])) > 0.1  # metres apart after 2 s


def test_dead_time_alone_keeps_the_mirror():
    """A pure delay acts the same on left and right commands: not an asymmetry by itself."""
    plant = make_plant("dynamic", AsymmetryParams(steer_dead_time=0.03))
    s = plant.initial_state(2, v_x=0.5)
    for k in range(150):
        s = plant.step(
            s, np.array([[1.0, 5.0], [-1.0, 5.0]]) if k < 30 else np.array([[0.0, 5.0], [0.0, 5.0]])
        )
    assert np.allclose(s[0], mirror(plant, s[1:2])[0], rtol=0, atol=1e-13)


def test_dead_time_delays_the_steering_by_whole_samples():
    base = make_plant()
    late = make_plant(asymmetry=AsymmetryParams(steer_dead_time=0.05))
    assert late.delay_steps == 5
    n = 60
    cmds = np.zeros((n, 1, 2))
    cmds[10:20, 0, 0] = 2.0
    cmds[:, 0, 1] = 4.0
    d0 = base.rollout(base.initial_state(1, v_x=0.5), cmds)[:, 0, dyn.DELTA]
    d5 = late.rollout(late.initial_state(1, v_x=0.5), cmds)[:, 0, dyn.DELTA]
    assert np.array_equal(d5[5:], d0[:-5])
    assert np.all(d5[:15] == 0.0)


def test_lag_asymmetry_alone_keeps_the_steady_angle():
    """A slower branch lags, but a servo releases on its own branch: same final angle."""
    plant = make_plant(asymmetry=AsymmetryParams(steer_time_constant_right=0.05))
    s = plant.initial_state(2)
    for k in range(100):
        u1 = 1.0 if k < 30 else 0.0
        s = plant.step(s, np.array([[u1, 0.0], [-u1, 0.0]]))
    # only the last ~eps of coasting rate sees the blended time constant: <= 2 eps dtau
    bound = 2 * BRANCH_BLEND * (0.05 - 0.01)
    assert s[0, dyn.DELTA] == pytest.approx(0.3, abs=bound)
    assert s[1, dyn.DELTA] == pytest.approx(-0.3, abs=bound)


def test_steering_branches_follow_the_command_sign():
    """Left branch for u1 > 0 (toward delta > 0), right branch for u1 < 0."""
    plant = make_plant(asymmetry=AsymmetryParams(steer_gain_left=1.0, steer_gain_right=0.5))
    s = plant.initial_state(2)
    for _ in range(50):
        s = plant.step(s, np.array([[1.0, 0.0], [-1.0, 0.0]]))
    assert s[0, dyn.DELTA] == pytest.approx(0.5 - 0.01 * (1 - math.exp(-50)), abs=1e-6)
    assert s[1, dyn.DELTA] == pytest.approx(-0.5 * s[0, dyn.DELTA], rel=1e-6)


# --- a dead time that is not a whole number of periods ------------------------------------------


def _delayed_reference(plant, s0, cmds, dead_time):
    """solve_ivp (DOP853, rtol 1e-12) of the continuous model under u1(t - dead_time) (zero
    before the first command arrives), u2 undelayed: each period is integrated piece by piece
    between the arrivals of the delayed commands."""
    p = _p(plant)
    dynamic = plant.kind == "dynamic"
    dt = plant.dt
    out = [s0.copy()]
    s = s0.copy()
    for k, (_, u2) in enumerate(cmds):
        t0, t1 = k * dt, (k + 1) * dt
        arrivals = [j * dt + dead_time for j in range(len(cmds)) if t0 < j * dt + dead_time < t1]
        cuts = [t0, *arrivals, t1]
        for a, b in zip(cuts[:-1], cuts[1:], strict=True):
            j = math.floor((0.5 * (a + b) - dead_time) / dt + 1e-12)
            u1 = cmds[j, 0] if j >= 0 else 0.0

            def f(t, z, u1=u1, u2=u2):
                d = np.empty(plant.n_physical)
                dyn.continuous_rhs(z, u1, u2, p, dynamic, d)
                return d

            s = solve_ivp(f, (a, b), s, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        out.append(s)
    return np.array(out)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
@pytest.mark.parametrize("dead_time", [0.0037, 0.023])
def test_a_fractional_dead_time_matches_solve_ivp_of_the_delayed_command(kind, dead_time):
    plant = make_plant(kind, AsymmetryParams(steer_dead_time=dead_time))
    assert plant.delay_steps == math.ceil(dead_time / plant.dt)
    cmds = _maneuver(150, plant.dt)
    cmds[20:30, 0] -= 1.0  # a step inside the run (clear of the stop): the switch matters
    s0 = plant.initial_state(1, v_x=0.5)[0]
    ref = _delayed_reference(plant, s0[: plant.n_physical], cmds, dead_time)
    s = plant.rollout(s0[None], cmds[:, None, :])[:, 0, : plant.n_physical]
    assert np.abs(s[:, dyn.DELTA] - ref[:, dyn.DELTA]).max() < 1e-9  # the servo: exact
    assert np.abs(s[:, :2] - ref[:, :2]).max() < 1e-6  # metres, over 1.5 s
    # a whole-sample delay's rounding is not what the plant does: it is far from both neighbours
    for whole in (math.floor(dead_time / plant.dt), math.ceil(dead_time / plant.dt)):
        rounded = make_plant(kind, AsymmetryParams(steer_dead_time=whole * plant.dt))
        r = rounded.rollout(rounded.initial_state(1, v_x=0.5), cmds[:, None, :])[:, 0]
        assert np.abs(r[:, dyn.DELTA] - ref[:, dyn.DELTA]).max() > 1e-4


def test_rk4_keeps_its_fourth_order_with_a_fractional_dead_time():
    """The switch ends an RK4 step: the error slope against h stays 4."""
    dt, dead_time = 0.05, 0.063
    cmds = _maneuver(40, dt)
    cmds[8:12, 0] -= 1.0
    ref_plant = make_plant(dt=dt, substeps=1, asymmetry=AsymmetryParams(steer_dead_time=dead_time))
    s0 = ref_plant.initial_state(1, v_x=0.5)[0]
    ref = _delayed_reference(ref_plant, s0[: ref_plant.n_physical], cmds, dead_time)
    errors, hs = [], []
    for n in (1, 2, 4, 8):
        plant = make_plant(dt=dt, substeps=n, asymmetry=AsymmetryParams(steer_dead_time=dead_time))
        s = plant.rollout(s0[None], cmds[:, None, :])[:, 0]
        errors.append(np.abs(s[:, :2] - ref[:, :2]).max())
        hs.append(dt / n)
    slope = np.polyfit(np.log(hs), np.log(errors), 1)[0]
    assert 3.5 < slope < 4.6, (errors, slope)


@pytest.mark.parametrize("kind", ["kinematic", "dynamic"])
def test_a_fractional_dead_time_tends_to_its_whole_neighbours(kind):
    """f -> 0 is n samples, f -> 1 is n + 1 samples (physical states; the line is longer)."""
    cmds = _maneuver(120, 0.01)
    cmds[30:50, 0] += 2.0
    cmds = cmds[:, None, :]

    def run(dead_time):
        plant = make_plant(kind, AsymmetryParams(steer_dead_time=dead_time))
        s = plant.rollout(plant.initial_state(1, v_x=0.5), cmds)
        return s[:, 0, : plant.n_physical], plant.delay_steps

    two, line2 = run(0.02)
    three, line3 = run(0.03)
    above, line_above = run(0.02 * (1 + 1e-7))
    below, line_below = run(0.03 * (1 - 1e-7))
    assert (line2, line3, line_above, line_below) == (2, 3, 3, 3)
    assert np.abs(above - two).max() < 1e-6
    assert np.abs(below - three).max() < 1e-6
    assert np.abs(two - three).max() > 1e-3  # the two limits are apart


def test_robots_of_one_line_length_keep_their_own_fraction_in_one_batch():
    """Dead times of 0.021 s and 0.03 s share a 3-sample line: stacked, each robot moves as
    its own plant does."""
    plants = [make_plant(asymmetry=AsymmetryParams(steer_dead_time=d)) for d in (0.021, 0.03)]
    stacked = plants[0].stack(plants[1:])
    cmds = np.repeat(_maneuver(80, 0.01)[:, None, :], 2, axis=1)
    both = stacked.rollout(stacked.initial_state(2, v_x=0.5), cmds)
    for b, plant in enumerate(plants):
        alone = plant.rollout(plant.initial_state(1, v_x=0.5), cmds[:, b : b + 1])
        assert np.array_equal(both[:, b], alone[:, 0])
    assert np.abs(both[:, 0, dyn.DELTA] - both[:, 1, dyn.DELTA]).max() > 1e-4
