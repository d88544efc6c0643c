"""What every tracker shares between its demand and the robot's commands.

A tracker decides where the wheels should point (or how fast they should turn) and how fast
the CG should speed up; these compiled pieces turn that into the commands (u1 [rad/s], u2 [V])
on the law's model, the same way for every tracker:

- :func:`sideslip`: the CG's sideslip at a steering angle (no-slip or linear-tire model);
- :func:`steer_to` (an angle target through the angle loop) and :func:`servo_command` (a
  rate command), each clipped to the servo and, with ``controller.model=known``, inverted
  through the known, direction-dependent servo (:func:`invert_servo`);
- :func:`drive_voltage`: a longitudinal acceleration through the nominal drive model (its
  zero-order-hold gain over one period, the known drive split), kept within the adhesion
  (:func:`within_traction`);
- :func:`speed_rate`: the speed-keeping of the geometric trackers: the reference's speed and
  tangential acceleration, with the along-track error closing the schedule.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn

from .gains import G_AMAX, G_CREEP, G_DT, G_GRIP, G_KSTEER, G_MODEL, G_SHARE, G_STEER_USE, G_VMIN


@njit(cache=True, error_model="numpy")
def sideslip(vx: float, delta: float, p: np.ndarray, slip: bool) -> tuple[float, float, float]:
    """The CG's sideslip beta [rad] at steering angle delta, tan(delta_e) and dbeta/ddelta.

    No-slip model: beta = atan(Cl tan delta), delta_e = delta. Slip model (linear tires in
    quasi-steady state): the axles' slip angles alpha_f = c_f a_y, alpha_r = c_r a_y,
    c_f = m lr / (l C_f), c_r = m lf / (l C_r), turn the wheels' angle into the kinematically
    equivalent delta_e = delta - (c_f - c_r) a_y with a_y = v_x^2 tan(delta_e) / l, and
    beta = atan(Cl tan delta_e) - c_r a_y. (The yaw rate is v_x tan(delta_e) / l either way.)
    """
    l = p[dyn.P_WHEELBASE]
    cl = p[dyn.P_REAR_DIST] / l
    if not slip:
        tan_d = math.tan(delta)
        return math.atan(cl * tan_d), tan_d, cl * (1.0 + tan_d * tan_d) / (1.0 + (cl * tan_d) ** 2)
    m = p[dyn.P_MASS]
    c_rear = m * p[dyn.P_FRONT_DIST] / (l * (p[dyn.P_REAR_STIFF_L] + p[dyn.P_REAR_STIFF_R]))
    under = m * p[dyn.P_REAR_DIST] / (l * p[dyn.P_FRONT_STIFF]) - c_rear  # [rad s^2/m]
    k = under * vx * vx / l
    d_e = delta
    for _ in range(6):  # d_e + k tan(d_e) = delta, a contraction for k < 1 (k ~ 0.02 at 1 m/s)
        d_e = delta - k * math.tan(d_e)
    tan_e = math.tan(d_e)
    sec2 = 1.0 + tan_e * tan_e
    scale = 1.0 / (1.0 + k * sec2)  # d delta_e / d delta
    beta = math.atan(cl * tan_e) - c_rear * vx * vx * tan_e / l
    dbeta = scale * (cl * sec2 / (1.0 + (cl * tan_e) ** 2) - c_rear * vx * vx * sec2 / l)
    return beta, tan_e, dbeta


@njit(cache=True, error_model="numpy")
def invert_servo(command: float, omega: float, p: np.ndarray, dt: float) -> float:
    """The command u1 that makes the known, asymmetric servo answer ``command`` as a symmetric
    servo with unit gain and the faster branch's time constant tau_0 would: over one period
    under a held u1, the rate lag tau omega' = g u1 - omega reaches g u1 + (omega - g u1) a
    (a = exp(-dt/tau)), so matching it to command + (omega - command) a_0 gives

        g u1 = (command (1 - a_0) + omega (a_0 - a)) / (1 - a).

    The plant takes its branch from u1 + omega (:func:`dyn.steering_branch`): each branch's
    solution is kept only where it drives the servo that branch's way. Where one is, it is
    the answer (where both are, the one of the command's own direction). Where neither is,
    the target lies between what either branch can reach in the period (a reversal the slow
    branch must make): the faster branch's solution then, which asks no more than that servo
    would (aiming at the razor-thin blend between the branches instead would steer on the
    noise of the measured rate). Equal branches of unit gain return ``command``.
    """
    a_0 = math.exp(-dt / min(p[dyn.P_TAU_L], p[dyn.P_TAU_R]))
    target = command * (1.0 - a_0)
    left = _servo_command(target, omega, a_0, dt, p[dyn.P_TAU_L], p[dyn.P_GAIN_L])
    right = _servo_command(target, omega, a_0, dt, p[dyn.P_TAU_R], p[dyn.P_GAIN_R])
    left_ok = left + omega > 0.0
    right_ok = right + omega < 0.0
    if not (left_ok or right_ok):
        return left if p[dyn.P_TAU_L] <= p[dyn.P_TAU_R] else right
    u1 = left if left_ok and (command + omega >= 0.0 or not right_ok) else right
    for _ in range(2):  # the branch as the plant blends it at that command (pure but within
        tau, gain = dyn.steering_branch(u1 + omega, p)  # a few blend widths of the boundary)
        u1 = _servo_command(target, omega, a_0, dt, tau, gain)
    return u1


@njit(cache=True, error_model="numpy")
def _servo_command(
    target: float, omega: float, a_0: float, dt: float, tau: float, gain: float
) -> float:
    """u1 with g u1 (1 - a) + omega a = target + omega a_0, a = exp(-dt/tau), g = ``gain``:
    the servo's rate after one period is the fast symmetric servo's (:func:`invert_servo`)."""
    a = math.exp(-dt / tau)
    return (target + omega * (a_0 - a)) / ((1.0 - a) * gain)


@njit(cache=True, error_model="numpy")
def drive_share(tan_d: float, p: np.ndarray, slip: bool) -> float:
    """The share of the motor force that drives the robot forward: the mean of the rear
    wheels' torque shares, and on the no-slip plant the yaw couple of unequal wheels that
    the steered front axle turns into thrust (``dyn._drive_force``); 1 for equal wheels."""
    left, right = p[dyn.P_TORQUE_L], p[dyn.P_TORQUE_R]
    share = 0.5 * (left + right)
    if not slip:
        share += 0.25 * p[dyn.P_TRACK] * tan_d / p[dyn.P_WHEELBASE] * (right - left)
    return share


@njit(cache=True, error_model="numpy")
def drive_room(turning: float, p: np.ndarray, gains: np.ndarray) -> float:
    """[m/s^2] the longitudinal force per unit mass the driven (rear) axle can give while the
    robot turns with lateral acceleration ``turning``; inf when the law is not traction-aware.

    The rear axle carries lf/l of the weight, lf/l of the lateral force (moment balance) and
    all of the drive force: F_x^2 + (m a_n lf/l)^2 <= (share mu g m lf/l)^2."""
    grip = gains[G_SHARE] * gains[G_GRIP]
    if grip <= 0.0:
        return math.inf
    load = p[dyn.P_FRONT_DIST] / p[dyn.P_WHEELBASE]
    return load * math.sqrt(max(grip * grip - turning * turning, 0.0))


@njit(cache=True, error_model="numpy")
def within_traction(
    u2: float, vx: float, tan_d: float, turning: float, p: np.ndarray, gains: np.ndarray
) -> float:
    """The drive voltage u2 [V] kept to [0, u2_max] and, for a traction-aware law, to the
    motor force F_D = Cu2 u2 - CVx v_x the driven axle can give, both ways: cutting the
    voltage at speed brakes with the back-EMF (36 N at 1 m/s), which would lock the rear
    wheels and leave them no lateral grip. (Applied to the law's voltage and again to it
    with a compensation's correction added.)"""
    room = drive_room(turning, p, gains)
    if math.isfinite(room):
        mass = dyn.mass_at(tan_d, p)
        ratio = gains[G_DT] * p[dyn.P_DRIVE_DAMPING] / mass
        zoh = ratio / -math.expm1(-ratio) if ratio > 1e-9 else 1.0
        force = mass * room * zoh  # (zoh: the held voltage's force averaged over the period)
        back_emf = p[dyn.P_DRIVE_DAMPING] * vx
        u2 = min(
            max(u2, (back_emf - force) / p[dyn.P_DRIVE_GAIN]),
            (back_emf + force) / p[dyn.P_DRIVE_GAIN],
        )
    return min(max(u2, 0.0), p[dyn.P_MAX_VOLTAGE])


@njit(cache=True, error_model="numpy")
def drive_voltage(
    vx_rate: float,
    state: np.ndarray,
    delta: float,
    tan_d: float,
    beta: float,
    slip: bool,
    distance: float,
    turning: float,
    p: np.ndarray,
    gains: np.ndarray,
) -> float:
    """The drive voltage u2 [V] that gives the body-x acceleration ``vx_rate`` [m/s^2] on the
    law's model ``p``, for the wheels' angle ``delta`` (``tan_d`` its tangent, ``beta`` the
    CG's sideslip there); ``slip``: the slip model's longitudinal balance (it reads the gyro's
    yaw rate). Farther than ``creep_distance`` (``distance`` [m] from the reference point) it
    keeps at least the voltage that holds ``min_speed``; ``turning`` [m/s^2] is the lateral
    acceleration the adhesion bound leaves room for (:func:`within_traction`)."""
    vx = state[dyn.VX]
    known = gains[G_MODEL] == 1.0
    if slip:
        # the slip model's m v_x' = F_x - F_yf sin(delta) + m r v_y - F_rr, with the front
        # tire's F_yf cos(delta) = m a_y lr / l in quasi-steady state, a_y = v_x r
        m = p[dyn.P_MASS]
        mass = m + p[dyn.P_MOTOR_MASS]
        r = state[dyn.YAW_RATE]
        lr_l = p[dyn.P_REAR_DIST] / p[dyn.P_WHEELBASE]
        resist = m * vx * r * (lr_l * math.tan(delta) - math.tan(beta))
    else:
        # the no-slip model's M(delta) v_x' + C(delta, delta') v_x = F_D - F_rr
        mass = dyn.mass_at(tan_d, p)
        resist = dyn.coriolis_at(tan_d, math.cos(delta), state[dyn.OMEGA], p) * vx
    # the drive is a first-order lag (time constant M/CVx) under a held voltage: to gain
    # v_x' dt over one period, the force must be M v_x' (dt/tau) / (1 - exp(-dt/tau))
    # (-> M v_x' for tau >> dt; 10x that for the paper's literal 1 ms drive pole)
    share = drive_share(tan_d, p, slip) if known else 1.0
    ratio = gains[G_DT] * p[dyn.P_DRIVE_DAMPING] * share / mass
    zoh = ratio / -math.expm1(-ratio) if ratio > 1e-9 else 1.0
    force = mass * vx_rate * zoh + resist + dyn.rolling_force(vx, p)
    u2 = (force / share + p[dyn.P_DRIVE_DAMPING] * vx) / p[dyn.P_DRIVE_GAIN]
    if distance > gains[G_CREEP]:
        # far from the reference point: keep rolling at least at min_speed so the steering
        # can turn the robot toward it (standing still, it cannot turn: no reversing)
        v_min = gains[G_VMIN]
        creep = p[dyn.P_DRIVE_DAMPING] * v_min + dyn.rolling_force(v_min, p)
        u2 = max(u2, creep / p[dyn.P_DRIVE_GAIN])
    return within_traction(u2, vx, tan_d, turning, p, gains)


@njit(cache=True, error_model="numpy")
def servo_model(p: np.ndarray, known: bool) -> tuple[float, float]:
    """(time constant [s], gain) of the servo a model-based tracker designs on: with the known
    model (:func:`servo_command` inverts the branches into a unit-gain servo with the faster
    branch's lag) that servo; else the branches' mean (the nominal robot's are equal)."""
    if known:
        return min(p[dyn.P_TAU_L], p[dyn.P_TAU_R]), 1.0
    return 0.5 * (p[dyn.P_TAU_L] + p[dyn.P_TAU_R]), 0.5 * (p[dyn.P_GAIN_L] + p[dyn.P_GAIN_R])


@njit(cache=True, error_model="numpy")
def servo_command(u1: float, omega: float, p: np.ndarray, gains: np.ndarray) -> float:
    """A steering-rate command [rad/s] as sent: within the servo's limit, and with the known
    model (``controller.model=known``) through the known servo's inverse
    (:func:`invert_servo`), so that the branches answer as one unit-gain servo."""
    limit = p[dyn.P_MAX_STEER_CMD]
    u1 = min(max(u1, -limit), limit)
    if gains[G_MODEL] == 1.0:
        u1 = min(max(invert_servo(u1, omega, p, gains[G_DT]), -limit), limit)
    return u1


@njit(cache=True, error_model="numpy")
def wheel_angle(state: np.ndarray, p: np.ndarray, gains: np.ndarray) -> float:
    """The wheels' steering angle [rad] as the law sees it: the servo's, plus the known
    misalignment with ``controller.model=known``."""
    delta = state[dyn.DELTA]
    if gains[G_MODEL] == 1.0:
        delta += p[dyn.P_MISALIGN]
    return delta


@njit(cache=True, error_model="numpy")
def steer_to(target: float, delta: float, omega: float, p: np.ndarray, gains: np.ndarray) -> float:
    """The steering-rate command [rad/s] of the angle loop u1 = k_steer (target - delta) toward
    the wheels' angle ``target`` [rad] (kept within ``steer_use`` of the steering limit),
    from the wheels' angle ``delta`` (:func:`wheel_angle`), as :func:`servo_command` sends
    it."""
    max_delta = gains[G_STEER_USE] * p[dyn.P_MAX_STEER]
    target = min(max(target, -max_delta), max_delta)
    return servo_command(gains[G_KSTEER] * (target - delta), omega, p, gains)


@njit(cache=True, error_model="numpy")
def speed_rate(
    state: np.ndarray,
    ref: np.ndarray,
    speed: float,
    turning: float,
    p: np.ndarray,
    gains: np.ndarray,
    k_speed: float,
    k_along: float,
) -> float:
    """[m/s^2] the CG's speed-up of a geometric tracker: the reference's tangential
    acceleration, plus ``k_speed`` [1/s] times the speed error to the reference's speed
    corrected by ``k_along`` [1/s] times the along-track error to the reference point of now
    (so the robot keeps the reference's schedule, and comes to rest on the reference's last
    point), bounded by ``max_acceleration`` and the adhesion the driven axle has left while
    turning with ``turning`` [m/s^2]."""
    v_ref = math.hypot(ref[2], ref[3])
    if v_ref > 1e-9:
        tx, ty = ref[2] / v_ref, ref[3] / v_ref
    else:  # the reference rests: the along-track error along the robot's heading
        tx, ty = math.cos(state[dyn.PSI]), math.sin(state[dyn.PSI])
    along = (ref[0] - state[dyn.X]) * tx + (ref[1] - state[dyn.Y]) * ty
    a = ref[4] * tx + ref[5] * ty + k_speed * (v_ref + k_along * along - speed)
    a_max = gains[G_AMAX]
    grip = gains[G_SHARE] * gains[G_GRIP]
    if grip > 0.0:
        a_max = min(a_max, drive_room(turning, p, gains))
    return min(max(a, -a_max), a_max)
