"""Nonlinear trajectory tracking: flatness feedforward + feedback linearization at the CG.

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
The gains live in the config (``controller``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics as dyn
from .params import AsymmetryParams, GroundParams, ParameterError, RobotParams, check_range
from .plant import automatic_substeps, pack_parameters

# gain vector indices
(
    G_KP,
    G_KD,
    G_KSTEER,
    G_VMIN,
    G_STEER_USE,
    G_AMAX,
    G_CREEP,
    G_DT,
    G_GRIP,
    G_SHARE,
    G_LAW,
    G_SLIP,
    G_MODEL,
) = range(13)
N_GAINS = 13
LAWS = ("sideslip", "paper")  # G_LAW: 0 = the sideslip dynamics, 1 = the paper's quasi-static
MODELS = ("nominal", "known")  # G_MODEL: 0 = the symmetric robot, 1 = its known asymmetry


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the tracking law (position loop at the CG, steering-angle loop)."""

    kp: float = 7.8  # [1/s^2] position gain (omega_n = 2.8 rad/s; tuned, docs/controller.md)
    kd: float = 5.6  # [1/s] velocity gain (zeta = 1.0)
    k_steer: float = 4.9  # [1/s] steering-angle loop (the paper's law: 10)
    min_speed: float = 0.1  # [m/s] floor under V where it divides (at standstill)
    steer_use: float = 0.9  # share of the steering limit the law may ask for
    max_acceleration: float = 1.5  # [m/s^2] bound on |p''_des| (a tracker's comfort limit)
    creep_distance: float = 0.3  # [m] farther than this from its reference point, never stall
    traction_aware: bool = True  # the law and the reference's speed profile respect mu
    friction_share: float = 0.8  # share of the adhesion the law may ask of the tires
    law: str = "sideslip"  # sideslip (beta' and the servo) | paper (quasi-static sideslip)
    model: str = "nominal"  # nominal (the symmetric robot) | known (the robot's asymmetry)

    def __post_init__(self) -> None:
        for key in ("kp", "kd", "k_steer", "min_speed", "max_acceleration", "creep_distance"):
            check_range(self, key, 0.0, None, low_open=True)
        check_range(self, "steer_use", 0.0, 1.0, low_open=True)
        check_range(self, "friction_share", 0.0, 1.0, low_open=True)
        if self.law not in LAWS:
            raise ParameterError("law", f"must be one of {', '.join(LAWS)} (got {self.law!r})")
        if self.model not in MODELS:
            raise ParameterError(
                "model", f"must be one of {', '.join(MODELS)} (got {self.model!r})"
            )

    def pack(self, dt: float = 0.01, grip: float = 0.0, slip: bool = False) -> np.ndarray:
        """Gain vector for :func:`track`; ``dt`` [s] is the control period, ``grip`` = mu g
        [m/s^2] the adhesion a traction-aware law respects (0: none)."""
        g = np.zeros(N_GAINS)
        g[G_DT] = dt
        g[G_GRIP] = grip if self.traction_aware else 0.0
        g[G_SHARE] = self.friction_share
        g[G_KP], g[G_KD], g[G_KSTEER] = self.kp, self.kd, self.k_steer
        g[G_VMIN], g[G_STEER_USE] = self.min_speed, self.steer_use
        g[G_AMAX], g[G_CREEP] = self.max_acceleration, self.creep_distance
        g[G_LAW] = LAWS.index(self.law)
        g[G_SLIP] = 1.0 if slip else 0.0
        g[G_MODEL] = MODELS.index(self.model)
        return g


@dataclass(frozen=True, eq=False)
class TrackingLaw:
    """The tracking law as designed: the nominal model it inverts, its gains and its period.

    Build with :meth:`design`; the closed loop reads :attr:`nominal` and :attr:`packed_gains`
    and checks that :attr:`dt` is the plant's period.

    Attributes:
        nominal: packed parameters (``dyn.P_*``) of the model the law is designed on.
        gains: the law's gains.
        dt: control period [s].
    """

    nominal: np.ndarray
    gains: ControllerGains
    dt: float
    friction: float | None = None
    slip: bool = False

    @classmethod
    def design(
        cls,
        robot: RobotParams,
        gains: ControllerGains | None = None,
        dt: float = 0.01,
        friction: float | None = None,
        slip: bool = False,
        asymmetry: AsymmetryParams | None = None,
    ) -> TrackingLaw:
        """The law for ``robot``: designed on its symmetric model (the residual network's
        targets, the observer, the estimator and the predictor use the same model), or, with
        ``gains.model == "known"``, on the robot with ``asymmetry`` (its misalignment,
        steering branches, drive split and rear stiffness; the dead time is the predictor's).
        ``friction``: the ground's mu, which a traction-aware law (``gains.traction_aware``)
        knows as an operating condition; its model keeps the default mu."""
        gains = gains or ControllerGains()
        known = asymmetry if gains.model == "known" and asymmetry is not None else None
        nominal = pack_parameters(robot, known or AsymmetryParams(), GroundParams())
        nominal.flags.writeable = False
        return cls(nominal=nominal, gains=gains, dt=float(dt), friction=friction, slip=slip)

    @functools.cached_property
    def packed_gains(self) -> np.ndarray:
        """The gain vector :func:`track` reads (``G_*``), for this law's period and mu."""
        grip = 0.0 if self.friction is None else self.friction * self.nominal[dyn.P_GRAVITY]
        packed = self.gains.pack(self.dt, grip, self.slip)
        packed.flags.writeable = False
        return packed

    @functools.cached_property
    def nominal_substeps(self) -> int:
        """RK4 sub-steps of the nominal (no-slip) model's one-period prediction."""
        return automatic_substeps(self.nominal, "kinematic", self.dt)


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
    cos_d = math.cos(delta)
    if slip:
        # the slip model's m v_x' = F_x - F_yf sin(delta) + m r v_y - F_rr, with the front
        # tire's F_yf cos(delta) = m a_y lr / l in quasi-steady state, a_y = v_x r
        m = p[dyn.P_MASS]
        mass = m + p[dyn.P_MOTOR_MASS]
        r = state[dyn.YAW_RATE]
        resist = m * vx * r * (lr / l * math.tan(delta) - math.tan(beta))
    else:
        # the no-slip model's M(delta) v_x' + C(delta, delta') v_x = F_D - F_rr
        mass = dyn.mass_at(tan_d, p)
        resist = dyn.coriolis_at(tan_d, cos_d, omega, p) * vx
    # the drive is a first-order lag (time constant M/CVx) under a held voltage: to gain
    # v_x' dt over one period, the force must be M v_x' (dt/tau) / (1 - exp(-dt/tau))
    # (-> M v_x' for tau >> dt; 10x that for the paper's literal 1 ms drive pole)
    share = drive_share(tan_d, p, slip) if known else 1.0
    ratio = gains[G_DT] * p[dyn.P_DRIVE_DAMPING] * share / mass
    zoh = ratio / -math.expm1(-ratio) if ratio > 1e-9 else 1.0
    force = mass * vx_rate * zoh + resist + dyn.rolling_force(vx, p)
    u2 = (force / share + p[dyn.P_DRIVE_DAMPING] * vx) / p[dyn.P_DRIVE_GAIN]
    if math.hypot(ex, ey) > gains[G_CREEP]:
        # far from the reference point: keep rolling at least at min_speed so the steering
        # can turn the robot toward it (standing still, it cannot turn: no reversing)
        creep = p[dyn.P_DRIVE_DAMPING] * gains[G_VMIN] + dyn.rolling_force(gains[G_VMIN], p)
        u2 = max(u2, creep / p[dyn.P_DRIVE_GAIN])
    u2 = within_traction(u2, vx, tan_d, turning, p, gains)
    return u1, u2, delta_des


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
