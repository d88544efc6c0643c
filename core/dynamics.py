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
steering commands, if any, follows the physical states (oldest first): a dead time of
(n + f) dt, 0 <= f < 1, keeps the last n + 1 commands (n if f = 0).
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
# a robot's motion as :func:`hold` carries it: x, y, psi, v_x, v_y, yaw rate, delta, omega
Motion = tuple[float, float, float, float, float, float, float, float]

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
    P_MOTOR_MASS,
    P_ROUGH_LAT,
    P_ROUGH_YAW,
    P_SLIP_SPEED,
    P_DEAD_FRACTION,
) = range(35)
# P_DEAD_FRACTION: a steering dead time d = (n + f) dt holds f in [0, 1); its line then has
# n + 1 samples (n if f = 0) and within a period the servo's command switches at f dt
# surface unevenness: two random fields of N_MODES cosines, each (k_x, k_y, phase) [1/m, rad]
N_MODES = 16
P_FIELD = 35
N_PARAMS = P_FIELD + 2 * 3 * N_MODES


@njit(cache=True, error_model="numpy")
def soft_clip(value: float, limit: float) -> float:
    """Smooth saturation: ~value for |value| << limit, never beyond +-limit (limit >= 0)."""
    if limit <= 0.0:
        return 0.0
    r2 = (value / limit) ** 2
    r8 = (r2 * r2) ** 2
    return value / math.sqrt(math.sqrt(math.sqrt(1.0 + r8)))  # order 8: x / (1 + r^8)^(1/8)


@njit(cache=True, error_model="numpy")
def clip(value: float, limit: float) -> float:
    """Hard saturation to [-limit, limit]."""
    return min(max(value, -limit), limit)


@njit(cache=True, error_model="numpy")
def steering_branch(direction: float, p: np.ndarray) -> tuple[float, float]:
    """Time constant [s] and gain of the steering servo (eq. 7 branches).

    ``direction`` = u1 + omega_delta [rad/s] says which way the servo is being driven: the
    command while one is given, the current motion while it coasts (u1 = 0). The left branch
    (direction > 0, toward delta > 0) and the right branch are blended with weights
    (1 +- tanh(direction/eps))/2, so the coefficients change continuously and the servo
    cannot chatter between branches; with equal branches the blend is exact. (Keyed on u1
    alone, a servo coasting after a left steer-in would release with the mean time constant
    and settle at a different angle: a lag asymmetry would turn into an angle offset.)
    """
    s = math.tanh(direction / p[P_BRANCH_EPS])
    w_left = 0.5 * (1.0 + s)
    w_right = 0.5 * (1.0 - s)
    tau = w_left * p[P_TAU_L] + w_right * p[P_TAU_R]
    gain = w_left * p[P_GAIN_L] + w_right * p[P_GAIN_R]
    return tau, gain


@njit(cache=True, error_model="numpy")
def steering_at(
    delta0: float, omega0: float, rate_target: float, tau: float, t: float, max_steer: float
) -> tuple[float, float]:
    """Exact rate-lag servo response after time t under a held command, clamped at the stop.

    Solves delta' = omega, tau*omega' = rate_target - omega (rate_target = ca*u1) in closed
    form, then clamps to the mechanical stop |delta| <= max_steer (omega = 0 at the stop).
    The clamp alone is exact only up to the moment of a hit: :func:`servo_plan` splits the
    period there. Returns (delta, omega).
    """
    em1 = math.expm1(-t / tau)  # exp(-t/tau) - 1, accurate for t << tau
    omega = rate_target + (omega0 - rate_target) * (1.0 + em1)
    delta = delta0 + rate_target * t - (omega0 - rate_target) * tau * em1
    if delta > max_steer:
        delta = max_steer
        omega = min(omega, 0.0)
    elif delta < -max_steer:
        delta = -max_steer
        omega = max(omega, 0.0)
    return delta, omega


@njit(cache=True, error_model="numpy")
def _free_angle(delta0: float, omega0: float, g: float, tau: float, t: float) -> float:
    return delta0 + g * t - (omega0 - g) * tau * math.expm1(-t / tau)


@njit(cache=True, error_model="numpy")
def stop_hit(
    delta0: float, omega0: float, g: float, tau: float, horizon: float, max_steer: float
) -> tuple[float, float]:
    """First time in (0, horizon] at which the free servo from (delta0, omega0) reaches a
    stop moving into it, and which (+1 upper, -1 lower); (inf, 0) if it does not. (From on a
    stop, moving away from it: the return to it, if it is pushed back within the horizon.)

    omega(t) = g + (omega0 - g) exp(-t/tau) is monotone, so delta(t) has at most one
    extremum: the hit is bracketed by the period's end and that extremum and found by
    bisection to machine precision.
    """
    for side in (1.0, -1.0):
        f0 = side * delta0 - max_steer
        lo = 0.0
        end = horizon
        rate_g = side * g
        rate_0 = side * omega0
        if f0 >= 0.0:  # on this stop: a hit only after leaving it and being pushed back
            if not rate_0 < 0.0 < rate_g:
                continue
            lo = -tau * math.log(rate_g / (rate_g - rate_0))  # where it turns back
            if lo >= horizon:
                continue
        elif rate_0 > 0.0 > rate_g:  # moves toward this stop, then turns back: the extremum
            end = min(horizon, -tau * math.log(rate_g / (rate_g - rate_0)))
        if side * _free_angle(delta0, omega0, g, tau, end) - max_steer <= 0.0:
            continue
        hi = end
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            if side * _free_angle(delta0, omega0, g, tau, mid) - max_steer > 0.0:
                hi = mid
            else:
                lo = mid
            if hi - lo <= 4e-16 * horizon:
                break
        return hi, side
    return math.inf, 0.0


# A period's servo motion is at most three pieces, each smooth: free, or held at a stop.
ServoPlan = tuple[
    float, float, float, float, float, float, float, float, float, float, float, float
]


@njit(cache=True, error_model="numpy")
def servo_plan(
    delta0: float, omega0: float, g: float, tau: float, dt: float, max_steer: float
) -> ServoPlan:
    """The servo's exact motion over one period under the held rate target g, as pieces.

    A piece starts at time t_k from (delta_k, omega_k) and is free (the closed form of
    :func:`steering_at`) or held at a stop (delta = +-max_steer, omega = 0, while g pushes
    into it). A hit ends a free piece: the wheels stop there (omega -> 0, a perfectly
    inelastic stop) and the next piece starts, held if g pushes on, free if it pulls away.
    Returns (t_k, delta_k, omega_k, held_k) for k = 0, 1, 2; unused pieces start at inf.
    Scalars only: it runs for every robot at every step.
    """
    d0 = min(max(delta0, -max_steer), max_steer)
    w0 = omega0
    h0 = 0.0
    if abs(d0) >= max_steer and d0 * omega0 >= 0.0:  # on a stop, not leaving it
        w0 = 0.0
        if d0 * g >= 0.0:
            h0 = 1.0  # pushed into it
    t1, d1, h1 = math.inf, 0.0, 0.0
    t2, d2, h2 = math.inf, 0.0, 0.0
    if h0 == 0.0 and abs(d0) < max_steer and w0 * g >= 0.0:
        # the common case: omega keeps its sign, so delta is monotone over the period and
        # stays inside the stops if it ends inside them (one closed-form evaluation)
        if abs(_free_angle(d0, w0, g, tau, dt)) < max_steer:
            return (0.0, d0, w0, h0, t1, d1, 0.0, h1, t2, d2, 0.0, h2)
    if h0 == 0.0:
        hit, side = stop_hit(d0, w0, g, tau, dt, max_steer)
        if hit < dt:
            t1, d1 = hit, side * max_steer
            h1 = 1.0 if side * g >= 0.0 else 0.0
            if h1 == 0.0:  # released from rest: it may reach the other stop
                hit, side = stop_hit(d1, 0.0, g, tau, dt - t1, max_steer)
                if t1 + hit < dt:
                    t2, d2 = t1 + hit, side * max_steer
                    h2 = 1.0 if side * g >= 0.0 else 0.0
    return (0.0, d0, w0, h0, t1, d1, 0.0, h1, t2, d2, 0.0, h2)


@njit(cache=True, error_model="numpy")
def servo_at(
    plan: ServoPlan, g: float, tau: float, t: float, max_steer: float, after: bool
) -> tuple[float, float]:
    """(delta, omega) at time t of the period from a :func:`servo_plan`.

    At a piece's start time t_k, ``after`` picks the new piece (at rest on the stop) and
    otherwise the piece that ends there (its rate of impact): an RK4 step that ends at a hit
    sees its own smooth piece at its last stage.
    """
    k = 0
    if t > plan[4] or (after and t == plan[4]):
        k = 1
    if t > plan[8] or (after and t == plan[8]):
        k = 2
    if plan[4 * k + 3] > 0.0:
        return plan[4 * k + 1], 0.0
    # a free piece is smooth up to and including its end: its rate there is the rate of
    # impact (the next piece starts at rest); the clip only removes bisection's last ulp
    d0 = plan[4 * k + 1]
    w0 = plan[4 * k + 2]
    s = t - plan[4 * k]
    em1 = math.expm1(-s / tau)
    omega = g + (w0 - g) * (1.0 + em1)
    delta = d0 + g * s - (w0 - g) * tau * em1
    return min(max(delta, -max_steer), max_steer), omega


@njit(cache=True, error_model="numpy")
def motor_force(v_x: float, u2: float, p: np.ndarray) -> float:
    """F_D [N]: total rear drive force of the quasi-static DC drive, Cu2/CFD u2 - CVx/CFD v_x."""
    return p[P_DRIVE_GAIN] * u2 - p[P_DRIVE_DAMPING] * v_x


@njit(cache=True, error_model="numpy")
def rolling_force(v_x: float, p: np.ndarray) -> float:
    """F_rr [N]: rolling resistance c_rr m g, smoothed through v_x = 0."""
    return p[P_ROLLING] * p[P_MASS] * p[P_GRAVITY] * math.tanh(v_x / p[P_ROLLING_EPS])


@njit(cache=True, error_model="numpy")
def mass_term(wheel_angle: float, p: np.ndarray) -> float:
    """M(delta) [kg] = m + Jeq tan^2(delta)/l^2: inertia along v_x under the no-slip constraints."""
    return mass_at(math.tan(wheel_angle), p)


@njit(cache=True, error_model="numpy")
def coriolis_term(wheel_angle: float, steer_rate: float, p: np.ndarray) -> float:
    """C(delta, delta') [kg/s] = Jeq tan(delta) delta' / (l^2 cos^2 delta); M' = 2C."""
    return coriolis_at(math.tan(wheel_angle), math.cos(wheel_angle), steer_rate, p)


@njit(cache=True, error_model="numpy")
def kinematic_drive_force(v_x: float, u2: float, wheel_angle: float, p: np.ndarray) -> float:
    """Generalized force along v_x [N] on the no-slip plant.

    Per-wheel rear forces (torque split), each capped by adhesion mu F_z, projected onto the
    constraint's null space: F = F_L + F_R + (b/2)(F_R - F_L) tan(delta)/l - F_rr.
    """
    return _drive_force(v_x, u2, math.tan(wheel_angle), p)


# The kernels below take tan/cos/sin of the wheel angle precomputed: RK4's stages share
# them (one evaluation per stage time instead of several per right-hand side).


@njit(cache=True, error_model="numpy")
def mass_at(tan_d: float, p: np.ndarray) -> float:
    l = p[P_WHEELBASE]
    return p[P_MASS] + p[P_MOTOR_MASS] + p[P_AXLE_INERTIA] * tan_d * tan_d / (l * l)


@njit(cache=True, error_model="numpy")
def coriolis_at(tan_d: float, cos_d: float, steer_rate: float, p: np.ndarray) -> float:
    l = p[P_WHEELBASE]
    return p[P_AXLE_INERTIA] * tan_d * steer_rate / (l * l * cos_d * cos_d)


@njit(cache=True, error_model="numpy")
def _drive_force(v_x: float, u2: float, tan_d: float, p: np.ndarray) -> float:
    """kinematic_drive_force with tan(delta) given."""
    fz_wheel = 0.5 * p[P_MASS] * p[P_GRAVITY] * p[P_FRONT_DIST] / p[P_WHEELBASE]
    fd = motor_force(v_x, u2, p)
    limit = p[P_FRICTION] * fz_wheel
    f_left = soft_clip(0.5 * p[P_TORQUE_L] * fd, limit)
    f_right = soft_clip(0.5 * p[P_TORQUE_R] * fd, limit)
    moment_arm = 0.5 * p[P_TRACK] * tan_d / p[P_WHEELBASE]
    return f_left + f_right + moment_arm * (f_right - f_left) - rolling_force(v_x, p)


@njit(cache=True, error_model="numpy")
def kinematic_rhs(
    psi: float, v_x: float, tan_d: float, cos_d: float, steer_rate: float, u2: float, p: np.ndarray
) -> tuple[float, float, float, float]:
    """Paper eq. 1 + Euler-Lagrange longitudinal dynamics: d/dt of (x, y, psi, v_x).

    x' = v_x (cos psi - Cl tan(delta) sin psi), y' = v_x (sin psi + Cl tan(delta) cos psi),
    psi' = v_x tan(delta)/l, M(delta) v_x' + C(delta, delta') v_x = F.
    """
    l = p[P_WHEELBASE]
    cl_t = p[P_REAR_DIST] / l * tan_d
    cp = math.cos(psi)
    sp = math.sin(psi)
    dvx = _longitudinal_accel(v_x, u2, tan_d, cos_d, steer_rate, p)
    return v_x * (cp - cl_t * sp), v_x * (sp + cl_t * cp), v_x * tan_d / l, dvx


@njit(cache=True, error_model="numpy")
def _longitudinal_accel(
    v_x: float, u2: float, tan_d: float, cos_d: float, steer_rate: float, p: np.ndarray
) -> float:
    """v_x' [m/s^2] from M(delta) v_x' + C(delta, delta') v_x = F (no-slip plant)."""
    force = _drive_force(v_x, u2, tan_d, p)
    return (force - coriolis_at(tan_d, cos_d, steer_rate, p) * v_x) / mass_at(tan_d, p)


@njit(cache=True, error_model="numpy")
def blend_weight(v_x: float, p: np.ndarray) -> float:
    """Fade-in of the ground's unevenness with speed: 0 below P_BLEND_LO, 1 above
    P_BLEND_HI, smoothstep between (a standing robot is not shaken)."""
    lo = p[P_BLEND_LO]
    hi = p[P_BLEND_HI]
    if v_x <= lo:
        return 0.0
    if v_x >= hi:
        return 1.0
    s = (v_x - lo) / (hi - lo)
    return s * s * (3.0 - 2.0 * s)


@njit(cache=True, error_model="numpy")
def slip_angle(v_long: float, v_lat: float, slip_speed: float) -> float:
    """Slip angle [rad] of a tire whose contact point moves at (v_long, v_lat) in its own
    frame: -atan(v_lat / max(|v_long|, slip_speed)).

    Above the slip speed this is the usual kinematic slip angle (forwards and in reverse);
    below it the tire acts as a lateral damper of rate C / slip_speed, which keeps the model
    integrable at standstill, holds the no-slip constraint there (zero lateral slip, zero
    force) and, like every tire force here, only ever takes energy out of the motion.
    """
    return -math.atan(v_lat / max(abs(v_long), slip_speed))


@njit(cache=True, error_model="numpy")
def tire_forces(
    v_x: float, v_y: float, yaw_rate: float, wheel_angle: float, u2: float, p: np.ndarray
) -> tuple[float, float, float, float, float, float, float]:
    """Tire forces of the slip model [N]: (F_yf, F_xrl, F_yrl, F_xrr, F_yrr, F_zrl, F_zrr).

    Front axle lumped (Ackermann geometry), rear wheels separate at +-b/2 with their own
    stiffness (Cs_left, Cs_right), drive share and load (static split plus lateral load
    transfer m a_y h/b). Each tire's force stays inside its friction circle mu F_z: the drive
    force is capped first, the lateral force gets what adhesion is left. F_yf acts along the
    front wheels' lateral axis, the rear forces along the body axes.
    """
    m = p[P_MASS]
    g = p[P_GRAVITY]
    l = p[P_WHEELBASE]
    lf = p[P_FRONT_DIST]
    lr = p[P_REAR_DIST]
    half_track = 0.5 * p[P_TRACK]
    mu = p[P_FRICTION]
    slip_speed = p[P_SLIP_SPEED]
    fz_front = m * g * lr / l
    fz_rear = m * g * lf / l
    transfer = clip((lf / l) * m * v_x * yaw_rate * p[P_CG_HEIGHT] / p[P_TRACK], 0.5 * fz_rear)
    fz_left = max(0.5 * fz_rear - transfer, 0.0)
    fz_right = max(0.5 * fz_rear + transfer, 0.0)

    c = math.cos(wheel_angle)
    s = math.sin(wheel_angle)
    v_front = v_y + lf * yaw_rate  # body-y speed of the front contact point
    alpha_f = slip_angle(c * v_x + s * v_front, -s * v_x + c * v_front, slip_speed)
    v_rear = v_y - lr * yaw_rate
    alpha_l = slip_angle(v_x - half_track * yaw_rate, v_rear, slip_speed)
    alpha_r = slip_angle(v_x + half_track * yaw_rate, v_rear, slip_speed)

    fd = motor_force(v_x, u2, p)
    fx_l = soft_clip(0.5 * p[P_TORQUE_L] * fd, mu * fz_left)
    fx_r = soft_clip(0.5 * p[P_TORQUE_R] * fd, mu * fz_right)
    cap_l = math.sqrt(max((mu * fz_left) ** 2 - fx_l * fx_l, 0.0))
    cap_r = math.sqrt(max((mu * fz_right) ** 2 - fx_r * fx_r, 0.0))
    fy_f = soft_clip(p[P_FRONT_STIFF] * alpha_f, mu * fz_front)
    fy_l = soft_clip(p[P_REAR_STIFF_L] * alpha_l, cap_l)
    fy_r = soft_clip(p[P_REAR_STIFF_R] * alpha_r, cap_r)
    return fy_f, fx_l, fy_l, fx_r, fy_r, fz_left, fz_right


@njit(cache=True, error_model="numpy")
def dynamic_rhs(
    psi: float,
    v_x: float,
    v_y: float,
    yaw_rate: float,
    wheel_angle: float,
    tan_d: float,
    cos_d: float,
    sin_d: float,
    steer_rate: float,
    u2: float,
    p: np.ndarray,
) -> tuple[float, float, float, float, float, float]:
    """Slip model (single-track front, per-wheel rear) at every speed: d/dt of
    (x, y, psi, v_x, v_y, yaw_rate).

      m (v_x' - r v_y) = F_xl + F_xr - F_yf sin(delta) - F_rr
      m (v_y' + r v_x) = F_yl + F_yr + F_yf cos(delta)
      J r' = lf F_yf cos(delta) - lr (F_yl + F_yr) + (b/2)(F_xr - F_xl)

    The body's acceleration is the tires' force over m, and each tire's force is inside its
    friction circle, so |a| <= (mu + c_rr) g in every regime; at low speed the slip angles'
    floor (:func:`slip_angle`) keeps it integrable. (``tan_d`` and ``steer_rate`` are the
    no-slip model's; unused here.)
    """
    m = p[P_MASS]
    f = tire_forces(v_x, v_y, yaw_rate, wheel_angle, u2, p)
    f_roll = rolling_force(v_x, p)
    dvx = (f[1] + f[3] - f[0] * sin_d - f_roll + m * yaw_rate * v_y) / (m + p[P_MOTOR_MASS])
    dvy = (f[2] + f[4] + f[0] * cos_d) / m - yaw_rate * v_x
    dr = (
        p[P_FRONT_DIST] * f[0] * cos_d
        - p[P_REAR_DIST] * (f[2] + f[4])
        + 0.5 * p[P_TRACK] * (f[3] - f[1])
    ) / p[P_INERTIA]
    cp = math.cos(psi)
    sp = math.sin(psi)
    return v_x * cp - v_y * sp, v_x * sp + v_y * cp, yaw_rate, dvx, dvy, dr


@njit(cache=True, error_model="numpy")
def mechanical_rhs(
    x: float,
    y: float,
    psi: float,
    v_x: float,
    v_y: float,
    yaw_rate: float,
    steer: tuple[float, float, float, float, float],
    u2: float,
    p: np.ndarray,
    dynamic: bool,
) -> tuple[float, float, float, float, float, float]:
    """d/dt of (x, y, psi, v_x, v_y, yaw_rate); on the no-slip plant the last two are 0.

    ``steer`` is a :func:`steer_stage` tuple (wheel angle, its tan, cos, sin, steering rate).
    """
    wheel, tan_d, cos_d, sin_d, rate = steer
    if dynamic:
        d = dynamic_rhs(psi, v_x, v_y, yaw_rate, wheel, tan_d, cos_d, sin_d, rate, u2, p)
        if p[P_ROUGH_LAT] > 0.0 or p[P_ROUGH_YAW] > 0.0:
            w = blend_weight(v_x, p)  # faded in with speed: a robot at rest is not shaken
            lat, yaw = surface_field(x, y, p)
            return (
                d[0],
                d[1],
                d[2],
                d[3],
                d[4] + w * p[P_ROUGH_LAT] * lat,
                d[5] + w * p[P_ROUGH_YAW] * yaw,
            )
        return d
    dx, dy, dpsi, dvx = kinematic_rhs(psi, v_x, tan_d, cos_d, rate, u2, p)
    return dx, dy, dpsi, dvx, 0.0, 0.0


@njit(cache=True, error_model="numpy")
def surface_field(x: float, y: float, p: np.ndarray) -> tuple[float, float]:
    """Two independent unit-variance random fields of the ground at (x, y): lateral and yaw
    disturbances of an uneven surface, sqrt(2/N) sum cos(k_i . p + phi_i) (random Fourier
    modes, Gaussian spectrum, drawn from the run's seed). A function of position only, so a
    faster robot meets the bumps at a higher frequency."""
    scale = math.sqrt(2.0 / N_MODES)
    lat = 0.0
    yaw = 0.0
    for i in range(N_MODES):
        j = P_FIELD + 3 * i
        lat += math.cos(p[j] * x + p[j + 1] * y + p[j + 2])
        j = P_FIELD + 3 * (N_MODES + i)
        yaw += math.cos(p[j] * x + p[j + 1] * y + p[j + 2])
    return scale * lat, scale * yaw


@njit(cache=True, error_model="numpy")
def steer_stage(
    delta: float, omega: float, misalign: float
) -> tuple[float, float, float, float, float]:
    """(wheel angle, tan, cos, sin, steering rate) for servo angle delta and rate omega."""
    wheel = delta + misalign
    c = math.cos(wheel)
    s = math.sin(wheel)
    return wheel, s / c, c, s, omega


@njit(cache=True, error_model="numpy")
def flush(value: float) -> float:
    """Zero for magnitudes below 1e-150: at rest the servo rate and the slip states decay
    geometrically into subnormal numbers, which x86 arithmetic handles many times slower."""
    return value if abs(value) > 1e-150 else 0.0


@njit(cache=True, error_model="numpy")
def hold(
    motion: Motion,
    u1: float,
    u2: float,
    p: np.ndarray,
    dynamic: bool,
    piece: tuple[float, float],
    dt: float,
    substeps: int,
) -> Motion:
    """The motion over the piece [t0, t1] of a period dt under held (u1, u2): the servo
    exactly (:func:`servo_plan` from t0), the mechanical states by RK4 on the period's grid
    of ``substeps`` steps, cut at t0, t1 and every stop hit. ``motion`` and the result:
    (x, y, psi, v_x, v_y, yaw rate, delta, omega), at t0 and at t1."""
    x, y, psi, vx, vy, r, delta0, omega0 = motion
    t0, t1 = piece
    tau, gain = steering_branch(u1 + omega0, p)  # branch frozen over the piece
    rate_target = gain * u1
    max_steer = p[P_MAX_STEER]
    misalign = p[P_MISALIGN]
    plan = servo_plan(delta0, omega0, rate_target, tau, t1 - t0, max_steer)
    h = dt / substeps
    # a stop hit is a kink in the steering: RK4 steps end there (split sub-steps), so each
    # step integrates one smooth piece and keeps its order
    breaks = (t0 + plan[4], t0 + plan[8])
    d_b, w_b = plan[1], plan[2]
    st_a = steer_stage(d_b, w_b, misalign)
    for i in range(substeps):
        t_a = max(i * h, t0)
        t_end = min(dt if i == substeps - 1 else (i + 1) * h, t1)
        while t_a < t_end:
            t_b = t_end
            for tb in breaks:
                if t_a < tb < t_b:
                    t_b = tb
            hs = t_b - t_a
            d_m, w_m = servo_at(plan, rate_target, tau, t_a + 0.5 * hs - t0, max_steer, True)
            d_b, w_b = servo_at(plan, rate_target, tau, t_b - t0, max_steer, False)
            st_m = steer_stage(d_m, w_m, misalign)
            st_b = steer_stage(d_b, w_b, misalign)
            k1 = mechanical_rhs(x, y, psi, vx, vy, r, st_a, u2, p, dynamic)
            hh = 0.5 * hs
            k2 = mechanical_rhs(
                x + hh * k1[0],
                y + hh * k1[1],
                psi + hh * k1[2],
                vx + hh * k1[3],
                vy + hh * k1[4],
                r + hh * k1[5],
                st_m,
                u2,
                p,
                dynamic,
            )
            k3 = mechanical_rhs(
                x + hh * k2[0],
                y + hh * k2[1],
                psi + hh * k2[2],
                vx + hh * k2[3],
                vy + hh * k2[4],
                r + hh * k2[5],
                st_m,
                u2,
                p,
                dynamic,
            )
            k4 = mechanical_rhs(
                x + hs * k3[0],
                y + hs * k3[1],
                psi + hs * k3[2],
                vx + hs * k3[3],
                vy + hs * k3[4],
                r + hs * k3[5],
                st_b,
                u2,
                p,
                dynamic,
            )
            c = hs / 6.0
            x += c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
            y += c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
            psi += c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
            vx += c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
            vy += c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])
            r += c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5])
            if t_b == breaks[0] or t_b == breaks[1]:  # the next piece starts at rest
                d_b, w_b = servo_at(plan, rate_target, tau, t_b - t0, max_steer, True)
                st_b = steer_stage(d_b, w_b, misalign)
            st_a = st_b
            t_a = t_b
    if abs(d_b) >= max_steer and d_b * w_b > 0.0:  # reached the stop at the piece's end
        w_b = 0.0
    return x, y, psi, vx, vy, r, d_b, w_b


@njit(cache=True, error_model="numpy")
def advance(
    states: np.ndarray,
    commands: np.ndarray,
    params: np.ndarray,
    b: int,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
    out: np.ndarray,
) -> None:
    """One control period dt of robot ``b`` under a zero-order-held command, into ``out[b]``.

    1. Saturate the commands (|u1| <= u1_max, |u2| <= u2_max) and pass u1 through the
       dead-time line (n_delay samples). A dead time of (n + f) dt with 0 < f < 1 (f is
       ``P_DEAD_FRACTION``; the line then has n + 1 samples) switches the servo's command
       from the line's oldest to the next (or, for n = 0, to this period's) at f dt, the
       moment that command arrives: the period is split there.
    2. The steering servo is linear under a held command: solved exactly (``steering_at``),
       restarted at the switch.
    3. The mechanical states are integrated with classical RK4 over ``substeps`` sub-steps,
       evaluating the exact servo solution at every stage time; steps end at the switch.

    Works on scalars only (the batch arrays are indexed, never sliced): no allocation and
    no reference counting in the inner loop, so threads scale.
    """
    pr = b if params.shape[0] > 1 else 0
    p = params[pr]
    n_phys = 8 if dynamic else 6
    u1 = clip(commands[b, STEER_CMD], p[P_MAX_STEER_CMD])
    u2 = clip(commands[b, DRIVE_CMD], p[P_MAX_VOLTAGE])
    first = u1  # the command acting from the period's start
    switch = dt  # when the next one takes over (dt: it does not, within this period)
    if n_delay > 0:
        first = states[b, n_phys]
        if p[P_DEAD_FRACTION] > 0.0:
            switch = p[P_DEAD_FRACTION] * dt
            if n_delay > 1:
                u1 = states[b, n_phys + 1]
        for k in range(n_delay - 1):
            out[b, n_phys + k] = states[b, n_phys + k + 1]
        out[b, n_phys + n_delay - 1] = clip(commands[b, STEER_CMD], p[P_MAX_STEER_CMD])
    motion = (
        states[b, X],
        states[b, Y],
        states[b, PSI],
        states[b, VX],
        states[b, VY] if dynamic else 0.0,
        states[b, YAW_RATE] if dynamic else 0.0,
        states[b, DELTA],
        states[b, OMEGA],
    )
    motion = hold(motion, first, u2, p, dynamic, (0.0, switch), dt, substeps)
    if switch < dt:
        motion = hold(motion, u1, u2, p, dynamic, (switch, dt), dt, substeps)
    x, y, psi, vx, vy, r, d_b, w_b = motion
    out[b, X] = x
    out[b, Y] = y
    out[b, PSI] = psi
    out[b, VX] = flush(vx)
    out[b, DELTA] = d_b
    out[b, OMEGA] = flush(w_b)
    if dynamic:
        out[b, VY] = flush(vy)
        out[b, YAW_RATE] = flush(r)


@njit(cache=True, error_model="numpy")
def continuous_rhs(
    state: np.ndarray, u1: float, u2: float, p: np.ndarray, dynamic: bool, out: np.ndarray
) -> None:
    """Full continuous-time right-hand side (steering servo as an ODE, no saturations hit).

    For checking the discrete scheme against a general-purpose ODE solver: same physics as
    :func:`advance`, with the servo written as delta' = omega, tau omega' = ca u1 - omega.
    """
    tau, gain = steering_branch(u1 + state[OMEGA], p)
    vy = state[VY] if dynamic else 0.0
    r = state[YAW_RATE] if dynamic else 0.0
    steer = steer_stage(state[DELTA], state[OMEGA], p[P_MISALIGN])
    d = mechanical_rhs(state[X], state[Y], state[PSI], state[VX], vy, r, steer, u2, p, dynamic)
    out[X] = d[0]
    out[Y] = d[1]
    out[PSI] = d[2]
    out[VX] = d[3]
    out[DELTA] = state[OMEGA]
    out[OMEGA] = (gain * u1 - state[OMEGA]) / tau
    if dynamic:
        out[VY] = d[4]
        out[YAW_RATE] = d[5]
