"""Equations of motion, written once as compiled scalar kernels over a batch.

Every function here is a numba ``njit`` kernel acting on one robot; the batch kernels in
:mod:`ackermann.core.plant` loop them over ``B`` robots, so a single robot is a batch of one
and there is one code path. Parameters arrive packed in a float vector (indices ``P_*``,
built by :func:`ackermann.core.plant.pack_parameters`), which keeps the kernels free of
Python objects.

Conventions: SI units, world frame right-handed, psi counter-clockwise, delta > 0 turns left.
(x, y) is the centre of gravity C; v_x is the body-x speed of C (= rear-axle speed).

State layout (named indices): x, y, psi, v_x, delta, omega_delta for both plants; the
dynamic plant adds v_y (body-y velocity of C) and yaw_rate. A dead-time line of delayed
steering commands, if any, follows the physical states.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# --- state indices ---------------------------------------------------------------------
X, Y, PSI, VX, DELTA, OMEGA, VY, YAW_RATE = range(8)
KINEMATIC_STATES = ("x", "y", "psi", "v_x", "delta", "omega_delta")
DYNAMIC_STATES = KINEMATIC_STATES + ("v_y", "yaw_rate")
STEER_CMD, DRIVE_CMD = 0, 1  # input indices: u1 [rad/s], u2 [V]

# --- packed parameter indices --------------------------------------------------------------
(
    P_WHEELBASE,
    P_REAR_DIST,
    P_FRONT_DIST,
    P_TRACK,
    P_CG_HEIGHT,
    P_MASS,
    P_INERTIA,
    P_AXLE_INERTIA,
    P_DRIVE_GAIN,
    P_DRIVE_DAMPING,
    P_ROLLING,
    P_GRAVITY,
    P_FRONT_STIFF,
    P_REAR_STIFF_L,
    P_REAR_STIFF_R,
    P_FRICTION,
    P_TORQUE_L,
    P_TORQUE_R,
    P_TAU_L,
    P_TAU_R,
    P_GAIN_L,
    P_GAIN_R,
    P_MISALIGN,
    P_MAX_STEER,
    P_MAX_STEER_CMD,
    P_MAX_VOLTAGE,
    P_BLEND_LO,
    P_BLEND_HI,
    P_BRANCH_EPS,
    P_ROLLING_EPS,
) = range(30)
N_PARAMS = 30

SOFT_CLIP_ORDER = 8.0  # sharpness of the smooth saturation (1% below the limit at 1.0x)
KINEMATIC_RELAX_TIME = 0.02  # [s] pull of (v_y, yaw_rate) to their no-slip values at low speed


@njit(cache=True)
def soft_clip(value, limit):
    """Smooth saturation: ~value for |value| << limit, never beyond +-limit (limit >= 0)."""
    if limit <= 0.0:
        return 0.0
    r = abs(value) / limit
    return value / (1.0 + r**SOFT_CLIP_ORDER) ** (1.0 / SOFT_CLIP_ORDER)


@njit(cache=True)
def clip(value, limit):
    """Hard saturation to [-limit, limit]."""
    return min(max(value, -limit), limit)


@njit(cache=True)
def steering_branch(u1, p):
    """Time constant [s] and gain of the steering servo for command u1 (eq. 7 branches).

    The left branch (u1 > 0) and right branch (u1 < 0) are blended with weights
    (1 +- tanh(u1/eps))/2, so the coefficients change continuously through u1 = 0 and the
    servo cannot chatter between branches; with equal branches the blend is exact.
    """
    s = math.tanh(u1 / p[P_BRANCH_EPS])
    w_left = 0.5 * (1.0 + s)
    w_right = 0.5 * (1.0 - s)
    tau = w_left * p[P_TAU_L] + w_right * p[P_TAU_R]
    gain = w_left * p[P_GAIN_L] + w_right * p[P_GAIN_R]
    return tau, gain


@njit(cache=True)
def steering_at(delta0, omega0, rate_target, tau, t, max_steer):
    """Exact rate-lag servo response after time t under a held command.

    Solves delta' = omega, tau*omega' = rate_target - omega (rate_target = ca*u1) in closed
    form, then applies the mechanical stop |delta| <= max_steer (omega = 0 at the stop).
    Returns (delta, omega).
    """
    decay = math.exp(-t / tau)
    omega = rate_target + (omega0 - rate_target) * decay
    delta = delta0 + rate_target * t - (omega0 - rate_target) * tau * math.expm1(-t / tau)
    if delta > max_steer:
        delta = max_steer
        omega = min(omega, 0.0)
    elif delta < -max_steer:
        delta = -max_steer
        omega = max(omega, 0.0)
    return delta, omega


@njit(cache=True)
def motor_force(v_x, u2, p):
    """F_D [N]: total rear drive force of the quasi-static DC drive, Cu2/CFD u2 - CVx/CFD v_x."""
    return p[P_DRIVE_GAIN] * u2 - p[P_DRIVE_DAMPING] * v_x


@njit(cache=True)
def rolling_force(v_x, p):
    """F_rr [N]: rolling resistance c_rr m g, smoothed through v_x = 0."""
    return p[P_ROLLING] * p[P_MASS] * p[P_GRAVITY] * math.tanh(v_x / p[P_ROLLING_EPS])


@njit(cache=True)
def mass_term(wheel_angle, p):
    """M(delta) [kg] = m + Jeq tan^2(delta)/l^2: inertia along v_x under the no-slip constraints."""
    t = math.tan(wheel_angle)
    l = p[P_WHEELBASE]
    return p[P_MASS] + p[P_AXLE_INERTIA] * t * t / (l * l)


@njit(cache=True)
def coriolis_term(wheel_angle, steer_rate, p):
    """C(delta, delta') [kg/s] = Jeq tan(delta) delta' / (l^2 cos^2 delta); M' = 2C."""
    c = math.cos(wheel_angle)
    l = p[P_WHEELBASE]
    return p[P_AXLE_INERTIA] * math.tan(wheel_angle) * steer_rate / (l * l * c * c)


@njit(cache=True)
def kinematic_drive_force(v_x, u2, wheel_angle, p):
    """Generalized force along v_x [N] on the no-slip plant.

    Per-wheel rear forces (torque split), each capped by adhesion mu F_z, projected onto the
    constraint's null space: F = F_L + F_R + (b/2)(F_R - F_L) tan(delta)/l - F_rr.
    """
    fz_wheel = 0.5 * p[P_MASS] * p[P_GRAVITY] * p[P_FRONT_DIST] / p[P_WHEELBASE]
    fd = motor_force(v_x, u2, p)
    limit = p[P_FRICTION] * fz_wheel
    f_left = soft_clip(0.5 * p[P_TORQUE_L] * fd, limit)
    f_right = soft_clip(0.5 * p[P_TORQUE_R] * fd, limit)
    moment_arm = 0.5 * p[P_TRACK] * math.tan(wheel_angle) / p[P_WHEELBASE]
    return f_left + f_right + moment_arm * (f_right - f_left) - rolling_force(v_x, p)


@njit(cache=True)
def kinematic_rhs(psi, v_x, wheel_angle, steer_rate, u2, p, out):
    """Paper eq. 1 + Euler-Lagrange longitudinal dynamics: d/dt of (x, y, psi, v_x) into out.

    x' = v_x (cos psi - Cl tan(delta) sin psi), y' = v_x (sin psi + Cl tan(delta) cos psi),
    psi' = v_x tan(delta)/l, M(delta) v_x' + C(delta, delta') v_x = F.
    """
    l = p[P_WHEELBASE]
    t = math.tan(wheel_angle)
    cl_t = p[P_REAR_DIST] / l * t
    cp = math.cos(psi)
    sp = math.sin(psi)
    force = kinematic_drive_force(v_x, u2, wheel_angle, p)
    out[0] = v_x * (cp - cl_t * sp)
    out[1] = v_x * (sp + cl_t * cp)
    out[2] = v_x * t / l
    out[3] = (force - coriolis_term(wheel_angle, steer_rate, p) * v_x) / mass_term(wheel_angle, p)


@njit(cache=True)
def blend_weight(v_x, p):
    """Weight of the slip model: 0 below P_BLEND_LO, 1 above P_BLEND_HI, smoothstep between."""
    lo = p[P_BLEND_LO]
    hi = p[P_BLEND_HI]
    if v_x <= lo:
        return 0.0
    if v_x >= hi:
        return 1.0
    s = (v_x - lo) / (hi - lo)
    return s * s * (3.0 - 2.0 * s)


@njit(cache=True)
def tire_forces(v_x, v_y, yaw_rate, wheel_angle, u2, p, forces):
    """Tire forces of the slip model into ``forces``.

    Layout: [F_yf, F_xrl, F_yrl, F_xrr, F_yrr, F_zrl, F_zrr]. Front axle lumped (Ackermann
    geometry), rear wheels separate at +-b/2 with their own stiffness (Cs_left, Cs_right),
    drive share and load (static split plus lateral load transfer m a_y h/b). Each tire's
    force stays inside its friction circle mu F_z: the drive force is capped first, the
    lateral force gets what adhesion is left.
    """
    m = p[P_MASS]
    g = p[P_GRAVITY]
    l = p[P_WHEELBASE]
    lf = p[P_FRONT_DIST]
    lr = p[P_REAR_DIST]
    half_track = 0.5 * p[P_TRACK]
    mu = p[P_FRICTION]
    fz_front = m * g * lr / l
    fz_rear = m * g * lf / l
    transfer = clip((lf / l) * m * v_x * yaw_rate * p[P_CG_HEIGHT] / p[P_TRACK], 0.5 * fz_rear)
    fz_left = max(0.5 * fz_rear - transfer, 0.0)
    fz_right = max(0.5 * fz_rear + transfer, 0.0)

    alpha_f = wheel_angle - math.atan2(v_y + lf * yaw_rate, v_x)
    alpha_l = -math.atan2(v_y - lr * yaw_rate, v_x - half_track * yaw_rate)
    alpha_r = -math.atan2(v_y - lr * yaw_rate, v_x + half_track * yaw_rate)

    fd = motor_force(v_x, u2, p)
    fx_l = soft_clip(0.5 * p[P_TORQUE_L] * fd, mu * fz_left)
    fx_r = soft_clip(0.5 * p[P_TORQUE_R] * fd, mu * fz_right)
    cap_l = math.sqrt(max((mu * fz_left) ** 2 - fx_l * fx_l, 0.0))
    cap_r = math.sqrt(max((mu * fz_right) ** 2 - fx_r * fx_r, 0.0))
    forces[0] = soft_clip(p[P_FRONT_STIFF] * alpha_f, mu * fz_front)
    forces[1] = fx_l
    forces[2] = soft_clip(p[P_REAR_STIFF_L] * alpha_l, cap_l)
    forces[3] = fx_r
    forces[4] = soft_clip(p[P_REAR_STIFF_R] * alpha_r, cap_r)
    forces[5] = fz_left
    forces[6] = fz_right


@njit(cache=True)
def dynamic_rhs(psi, v_x, v_y, yaw_rate, wheel_angle, steer_rate, u2, p, out):
    """Slip (single-track, per-wheel rear) model blended with the no-slip model at low speed.

    d/dt of (x, y, psi, v_x, v_y, yaw_rate) into out. Above P_BLEND_HI:
      m (v_x' - r v_y) = F_xl + F_xr - F_yf sin(delta) - F_rr
      m (v_y' + r v_x) = F_yl + F_yr + F_yf cos(delta)
      J r' = lf F_yf cos(delta) - lr (F_yl + F_yr) + (b/2)(F_xr - F_xl)
    Below P_BLEND_LO the no-slip model drives v_x and holds (v_y, r) on their kinematic values
    Cl tan(delta) v_x and tan(delta) v_x / l; in between, a smoothstep blend of the two
    (the slip model is stiff, ~(C_f + C_r)/(m v_x), as v_x -> 0).
    """
    m = p[P_MASS]
    l = p[P_WHEELBASE]
    cp = math.cos(psi)
    sp = math.sin(psi)
    out[0] = v_x * cp - v_y * sp
    out[1] = v_x * sp + v_y * cp
    out[2] = yaw_rate

    w = blend_weight(v_x, p)
    dvx = 0.0
    dvy = 0.0
    dr = 0.0
    if w > 0.0:
        f = np.empty(7)
        tire_forces(v_x, v_y, yaw_rate, wheel_angle, u2, p, f)
        cd = math.cos(wheel_angle)
        sd = math.sin(wheel_angle)
        f_roll = rolling_force(v_x, p)
        dvx = (f[1] + f[3] - f[0] * sd - f_roll) / m + yaw_rate * v_y
        dvy = (f[2] + f[4] + f[0] * cd) / m - yaw_rate * v_x
        dr = (
            p[P_FRONT_DIST] * f[0] * cd
            - p[P_REAR_DIST] * (f[2] + f[4])
            + 0.5 * p[P_TRACK] * (f[3] - f[1])
        ) / p[P_INERTIA]
    if w < 1.0:
        t = math.tan(wheel_angle)
        cd = math.cos(wheel_angle)
        force = kinematic_drive_force(v_x, u2, wheel_angle, p)
        dvx_k = (force - coriolis_term(wheel_angle, steer_rate, p) * v_x) / mass_term(
            wheel_angle, p
        )
        # d/dt [tan(delta) v_x] = sec^2(delta) delta' v_x + tan(delta) v_x'
        d_tv = steer_rate * v_x / (cd * cd) + t * dvx_k
        cl = p[P_REAR_DIST] / l
        dvy_k = cl * d_tv + (cl * t * v_x - v_y) / KINEMATIC_RELAX_TIME
        # the no-slip constraint is held by tire forces too: body lateral acceleration
        # dv_y + r v_x stays within adhesion, mu g
        a_lat = soft_clip(dvy_k + yaw_rate * v_x, p[P_FRICTION] * p[P_GRAVITY])
        dvy_k = a_lat - yaw_rate * v_x
        dr_k = d_tv / l + (t * v_x / l - yaw_rate) / KINEMATIC_RELAX_TIME
        dvx = w * dvx + (1.0 - w) * dvx_k
        dvy = w * dvy + (1.0 - w) * dvy_k
        dr = w * dr + (1.0 - w) * dr_k
    out[3] = dvx
    out[4] = dvy
    out[5] = dr


@njit(cache=True)
def mechanical_rhs(mech, wheel_angle, steer_rate, u2, p, dynamic, out):
    """d/dt of the mechanical states (x, y, psi, v_x[, v_y, yaw_rate]) for either plant."""
    if dynamic:
        dynamic_rhs(mech[2], mech[3], mech[4], mech[5], wheel_angle, steer_rate, u2, p, out)
    else:
        kinematic_rhs(mech[2], mech[3], wheel_angle, steer_rate, u2, p, out)


@njit(cache=True)
def advance(state, command, p, dynamic, n_delay, dt, substeps, out):
    """One control period dt of one robot under a zero-order-held command; result into out.

    1. Saturate the commands (|u1| <= u1_max, |u2| <= u2_max) and pass u1 through the
       dead-time line (n_delay samples).
    2. The steering servo is linear under a held command: solved exactly (``steering_at``).
    3. The mechanical states are integrated with classical RK4 over ``substeps`` sub-steps,
       evaluating the exact servo solution at every stage time.
    """
    n_phys = 8 if dynamic else 6
    n_mech = 6 if dynamic else 4
    u1 = clip(command[STEER_CMD], p[P_MAX_STEER_CMD])
    u2 = clip(command[DRIVE_CMD], p[P_MAX_VOLTAGE])
    if n_delay > 0:
        applied = state[n_phys]
        for k in range(n_delay - 1):
            out[n_phys + k] = state[n_phys + k + 1]
        out[n_phys + n_delay - 1] = u1
        u1 = applied
    tau, gain = steering_branch(u1, p)
    rate_target = gain * u1
    delta0 = state[DELTA]
    omega0 = state[OMEGA]
    max_steer = p[P_MAX_STEER]
    misalign = p[P_MISALIGN]

    mech = np.empty(n_mech)
    mech[0] = state[X]
    mech[1] = state[Y]
    mech[2] = state[PSI]
    mech[3] = state[VX]
    if dynamic:
        mech[4] = state[VY]
        mech[5] = state[YAW_RATE]
    k1 = np.empty(n_mech)
    k2 = np.empty(n_mech)
    k3 = np.empty(n_mech)
    k4 = np.empty(n_mech)
    tmp = np.empty(n_mech)
    h = dt / substeps
    for i in range(substeps):
        t0 = i * h
        d, w = steering_at(delta0, omega0, rate_target, tau, t0, max_steer)
        mechanical_rhs(mech, d + misalign, w, u2, p, dynamic, k1)
        d, w = steering_at(delta0, omega0, rate_target, tau, t0 + 0.5 * h, max_steer)
        for j in range(n_mech):
            tmp[j] = mech[j] + 0.5 * h * k1[j]
        mechanical_rhs(tmp, d + misalign, w, u2, p, dynamic, k2)
        for j in range(n_mech):
            tmp[j] = mech[j] + 0.5 * h * k2[j]
        mechanical_rhs(tmp, d + misalign, w, u2, p, dynamic, k3)
        d, w = steering_at(delta0, omega0, rate_target, tau, t0 + h, max_steer)
        for j in range(n_mech):
            tmp[j] = mech[j] + h * k3[j]
        mechanical_rhs(tmp, d + misalign, w, u2, p, dynamic, k4)
        for j in range(n_mech):
            mech[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    d, w = steering_at(delta0, omega0, rate_target, tau, dt, max_steer)
    out[X] = mech[0]
    out[Y] = mech[1]
    out[PSI] = mech[2]
    out[VX] = mech[3]
    out[DELTA] = d
    out[OMEGA] = w
    if dynamic:
        out[VY] = mech[4]
        out[YAW_RATE] = mech[5]


@njit(cache=True)
def continuous_rhs(state, u1, u2, p, dynamic, out):
    """Full continuous-time right-hand side (steering servo as an ODE, no saturations hit).

    For checking the discrete scheme against a general-purpose ODE solver: same physics as
    :func:`advance`, with the servo written as delta' = omega, tau omega' = ca u1 - omega.
    """
    tau, gain = steering_branch(u1, p)
    n_mech = 6 if dynamic else 4
    mech = np.empty(n_mech)
    mech[0] = state[X]
    mech[1] = state[Y]
    mech[2] = state[PSI]
    mech[3] = state[VX]
    if dynamic:
        mech[4] = state[VY]
        mech[5] = state[YAW_RATE]
    d_mech = np.empty(n_mech)
    mechanical_rhs(mech, state[DELTA] + p[P_MISALIGN], state[OMEGA], u2, p, dynamic, d_mech)
    out[X] = d_mech[0]
    out[Y] = d_mech[1]
    out[PSI] = d_mech[2]
    out[VX] = d_mech[3]
    out[DELTA] = state[OMEGA]
    out[OMEGA] = (gain * u1 - state[OMEGA]) / tau
    if dynamic:
        out[VY] = d_mech[4]
        out[YAW_RATE] = d_mech[5]
