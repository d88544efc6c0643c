"""The default tracker: flatness feedforward + feedback linearization at the CG.

Designed on the nominal, symmetric model (no asymmetry, no adhesion limit), so an asymmetric
plant is a real mismatch. The centre of gravity C moves with speed V = v_x / cos(beta) along
chi = psi + beta, beta = atan(Cl tan delta) without slip, so its acceleration is

    p'' = V' (cos chi, sin chi) + V chi' (-sin chi, cos chi).

Given the reference's position, velocity and acceleration (flat outputs x_ref, y_ref), the
law asks for p''_des = p''_ref + k_p (p_ref - p) + k_d (p'_ref - p') (its norm bounded by
``max_acceleration``), which makes the error dynamics e'' + k_d e' + k_p e = 0 where the
actuators follow, and inverts the model (docs/controller.md derives both laws):

- normal part -> chi'_des = a_n / V. ``law="sideslip"`` (the default): chi' = psi' + beta'
  with beta' = dbeta/ddelta omega_delta, so the steering-rate command is
  u1 = (chi'_des - psi'(delta)) / beta'(delta); on the slip plant (``slip``) beta comes from
  the linear tires in quasi-steady state and psi' is the gyro's yaw rate. ``law="paper"``:
  the quasi-static sideslip sin(beta_des) = lr chi'_des / V (beta' neglected) ->
  delta_des = atan(tan(beta_des)/Cl), clipped to the steering limit -> the angle loop
  u1 = k_delta (delta_des - delta);
- tangential part -> V'_des -> v_x'_des (= V'_des cos(beta), less V tan(beta) beta' for the
  sideslip law) -> drive force through the nominal longitudinal model (with the exact
  zero-order-hold gain of the drive's first-order lag over one period), then the voltage
  u2 = (F + F_rr + CVx v_x)/Cu2 (clipped to [0, u2_max]: the tracker brakes with the motor,
  it never reverses; farther than ``creep_distance`` from its reference point it keeps at
  least the voltage that holds ``min_speed``, so that it can always turn toward it).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn

from .actuation import drive_room, drive_voltage, invert_servo, sideslip
from .gains import (
    G_AMAX,
    G_DT,
    G_GRIP,
    G_KD,
    G_KP,
    G_KSTEER,
    G_LAW,
    G_MODEL,
    G_SHARE,
    G_SLIP,
    G_STEER_USE,
    G_VMIN,
)


@njit(cache=True, error_model="numpy")
def track(
    state: np.ndarray,
    ref: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    intended: float = math.nan,
) -> tuple[float, float, float]:
    """Commands (u1 [rad/s], u2 [V], delta_des [rad]) for one robot.

    Args:
        state: plant state (first six: x, y, psi, v_x, delta, omega_delta; a slip-model law,
            ``G_SLIP``, reads the gyro's yaw rate at index ``dyn.YAW_RATE``).
        ref: (x, y, dx, dy, ddx, ddy) of the reference at this time.
        nominal: packed parameters of the nominal (symmetric) robot.
        gains: packed :class:`ControllerGains`.
        intended: the sideslip law's intended steering angle [rad], its ``delta_des`` of the
            step before (NaN: start from the measured angle); the paper's law ignores it.

    Returns:
        u1, u2 and delta_des: the paper's law's quasi-static steering target, or the sideslip
        law's intended angle for the next step (what to pass as ``intended`` then).
    """
    p = nominal
    l = p[dyn.P_WHEELBASE]
    cl = p[dyn.P_REAR_DIST] / l
    lr = p[dyn.P_REAR_DIST]
    psi = state[dyn.PSI]
    vx = state[dyn.VX]
    known = gains[G_MODEL] == 1.0
    delta = state[dyn.DELTA]
    if known:  # the wheels' angle: the servo's plus the known misalignment
        delta += p[dyn.P_MISALIGN]
    omega = state[dyn.OMEGA]
    tan_d = math.tan(delta)
    paper = gains[G_LAW] == 1.0
    slip = not paper and gains[G_SLIP] > 0.0
    beta, tan_e, dbeta = sideslip(vx, delta, p, slip)
    cb = math.cos(beta)
    speed = vx / cb
    chi = psi + beta
    cc = math.cos(chi)
    sc = math.sin(chi)
    ex = ref[0] - state[dyn.X]
    ey = ref[1] - state[dyn.Y]
    evx = ref[2] - speed * cc
    evy = ref[3] - speed * sc
    ax = ref[4] + gains[G_KP] * ex + gains[G_KD] * evx
    ay = ref[5] + gains[G_KP] * ey + gains[G_KD] * evy
    a_max = gains[G_AMAX]
    grip = gains[G_SHARE] * gains[G_GRIP]  # [m/s^2] the adhesion it may use; 0: not aware
    if grip > 0.0:
        a_max = min(a_max, grip)  # the friction circle of the whole robot
    a_norm = math.hypot(ax, ay)
    if a_norm > a_max:
        ax *= a_max / a_norm
        ay *= a_max / a_norm
    a_t = ax * cc + ay * sc
    a_n = -ax * sc + ay * cc
    # the lateral acceleration the robot will turn with: what is asked, but no more than it
    # can turn at its speed (standing, it cannot turn: all the adhesion is the drive's)
    max_delta = gains[G_STEER_USE] * p[dyn.P_MAX_STEER]
    turning = min(abs(a_n), speed * speed * math.tan(max_delta) / l)
    if grip > 0.0:
        room = drive_room(turning, p, gains)
        a_t = min(max(a_t, -room), room)
    v_floor = max(speed, gains[G_VMIN])
    chi_rate = a_n / v_floor
    max_sin_beta = math.sin(math.atan(cl * math.tan(max_delta)))
    sin_beta = min(max(lr * chi_rate / v_floor, -max_sin_beta), max_sin_beta)
    beta_des = math.asin(sin_beta)
    delta_des = math.atan(math.tan(beta_des) / cl)  # the quasi-static steering target
    if paper:
        u1 = gains[G_KSTEER] * (delta_des - delta)
    else:
        # chi' = psi' + beta' with beta' = dbeta/ddelta omega_delta: the steering rate that
        # turns the CG's velocity at chi'_des now, whatever the sideslip lags behind (the
        # paper's law sets beta itself to its quasi-static value: a lead of about lr / V).
        # It moves the intended angle; the angle loop holds the servo on it (its gain and
        # lag need not be the nominal ones)
        aim = min(max(delta if math.isnan(intended) else intended, -max_delta), max_delta)
        _, tan_aim, dbeta_aim = sideslip(vx, aim, p, slip)
        yaw_rate = vx * tan_aim / l
        if slip:  # and what the gyro sees beyond the model at the servo's actual angle
            yaw_rate += state[dyn.YAW_RATE] - vx * tan_e / l
        rate = (chi_rate - yaw_rate) / dbeta_aim
        # toward the steering limit no faster than the angle loop would
        rate = min(
            max(rate, gains[G_KSTEER] * (-max_delta - aim)), gains[G_KSTEER] * (max_delta - aim)
        )
        u1 = rate + gains[G_KSTEER] * (aim - delta)
        delta_des = min(max(aim + gains[G_DT] * rate, -max_delta), max_delta)
    servo_rate = min(max(u1, -p[dyn.P_MAX_STEER_CMD]), p[dyn.P_MAX_STEER_CMD])
    if known:  # the servo's branches answer as one symmetric, fast servo
        u1 = min(
            max(invert_servo(u1, omega, p, gains[G_DT]), -p[dyn.P_MAX_STEER_CMD]),
            p[dyn.P_MAX_STEER_CMD],
        )
    else:
        u1 = servo_rate
    vx_rate = a_t * cb
    if not paper:  # V = v_x / cos(beta): V' = v_x' / cos(beta) + V tan(beta) beta'
        vx_rate = (a_t - speed * math.tan(beta) * dbeta * servo_rate) * cb
    u2 = drive_voltage(
        vx_rate, state, delta, tan_d, beta, slip, math.hypot(ex, ey), turning, p, gains
    )
    return u1, u2, delta_des
