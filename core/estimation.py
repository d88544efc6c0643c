"""State estimation under measurement noise: a steady-state Kalman filter on the nominal model.

What the controller reads (``measurement.py``) is the state plus white noise. The ``kalman``
estimator filters it with the nominal one-period model the disturbance observer uses
(:func:`ackermann.core.residual.nominal_step`: kinematic, no dead time, the law's model), each
period:

1. predict from the last estimate under the command applied over the period,
   ``x^-_k = f_nom(x_{k-1}, u_{k-1})``, plus the disturbance observer's residual estimate when
   the observer is active (its position part turned from the robot's frame at step k-1 into
   the world's): the observer's residual *is* what the nominal model misses, so the filter
   predicts the true robot, not the nominal one;
2. correct with the measurement, ``x_k = x^-_k + K(v) (z_k - x^-_k)``, the heading
   innovation wrapped to (-pi, pi] and the position innovation in the robot's frame.

The gain ``K`` (6 x 6, on x, y, psi, v_x, delta, omega_delta) is the steady-state Kalman gain
of the nominal model linearised about straight driving at speed v (heading 0, wheels
straight): the model is invariant to rotation and translation and the noise is the same on x
and y, so in the robot's frame one gain serves every heading. It is tabulated at
``GAIN_SPEEDS`` speeds from rest to the robot's top speed and interpolated at the predicted
speed. Its noise levels: the measurement noise R is the ``sensors`` group's (a channel
measured exactly gets gain 1 there); the process noise Q is the unmodelled rate of change of
each state (the ``estimator`` group's ``*_process_std``), white over a period: Q = diag((q
dt)^2). The gain solves the filter's discrete algebraic Riccati equation
``P = A P A' - A P (P + R)^-1 P A' + Q`` (prior covariance P, C = I) by iterating it to its
fixed point; ``K = P (P + R)^-1``.

The disturbance observer, with an estimator, measures its residual between the estimates
(``x_k - f_nom(x_{k-1}, u_{k-1})``) instead of between raw measurements: that residual is the
observer's own estimate plus K times the innovation, so the observer integrates what the
filter cannot explain (together they are a Kalman filter with a disturbance state), and it
no longer differences two noisy samples (the raw residual carries the noise of both, twice
the measurement's variance, through a map that divides by dt).

The hook path (a Python ``correction``) is given the raw measurement, as without an estimator.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics as dyn
from .measurement import SensorNoise
from .params import ParameterError, check_range
from .residual import NominalModel, nominal_model, nominal_step, residual_of, update_adaptive

KINDS = ("none", "kalman")
N_ESTIMATED = 6  # x, y, psi, v_x, delta, omega_delta (the rest is measured exactly)
GAIN_SPEEDS = 9  # speeds of the gain table, rest .. top speed
# packed row: on (1.0) or off, the table's top speed [m/s], then the gains (speed, 6, 6)
E_ON, E_TOP_SPEED = 0, 1
E_GAINS = 2
N_ESTIMATOR = E_GAINS + GAIN_SPEEDS * N_ESTIMATED * N_ESTIMATED
FALLBACK_TOP_SPEED = 5.0  # [m/s] the table's top where the robot's is not finite
_RICCATI_ITERATIONS = 200_000
_RICCATI_TOL = 1e-13


@dataclass(frozen=True)
class EstimatorSettings:
    """The state estimator (the ``estimator`` config group; ``none``: the controller reads
    the raw measurement, the default).

    The process noise is what the nominal model does not know, as an unmodelled rate of
    change of each state; the defaults were chosen on the shapes course, symmetric and
    asymmetric robots, by the tracking error and the estimate's own error (docs/controller.md,
    "State estimation"; benchmarks/bench_estimator.py measures them).
    """

    kind: str = "none"  # none | kalman
    position_process_std: float = 0.2  # [m/s] unmodelled velocity of the CG (slip, offsets)
    heading_process_std: float = 0.5  # [rad/s] unmodelled yaw rate
    speed_process_std: float = 0.1  # [m/s^2] unmodelled acceleration
    steer_process_std: float = 0.3  # [rad/s] unmodelled steering rate (servo, dead time)
    steer_rate_process_std: float = 100.0  # [rad/s^2] unmodelled servo acceleration

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("kind", f"must be one of {', '.join(KINDS)} (got {self.kind!r})")
        check_range(self, "position_process_std", 0.0, 10.0, low_open=True)
        check_range(self, "heading_process_std", 0.0, 10.0, low_open=True)
        check_range(self, "speed_process_std", 0.0, 100.0, low_open=True)
        check_range(self, "steer_process_std", 0.0, 100.0, low_open=True)
        check_range(self, "steer_rate_process_std", 0.0, 10000.0, low_open=True)

    @property
    def active(self) -> bool:
        return self.kind != "none"

    def process_noise(self, dt: float) -> np.ndarray:
        """``(6, 6)`` Q: the per-period variance of each state's unmodelled change."""
        q = (
            np.array(
                [
                    self.position_process_std,
                    self.position_process_std,
                    self.heading_process_std,
                    self.speed_process_std,
                    self.steer_process_std,
                    self.steer_rate_process_std,
                ]
            )
            * dt
        )
        return np.diag(q * q)


def measurement_noise(sensors: SensorNoise) -> np.ndarray:
    """``(6, 6)`` R: the variance of each measured channel (``sensors``)."""
    s = np.array(
        [
            sensors.position_std,
            sensors.position_std,
            sensors.heading_std,
            sensors.speed_std,
            sensors.steer_std,
            sensors.steer_rate_std,
        ]
    )
    return np.diag(s * s)


def top_speed(nominal: np.ndarray) -> float:
    """[m/s] the nominal robot's steady speed at full voltage (``RobotParams.top_speed``)."""
    p = nominal
    net = (
        p[dyn.P_DRIVE_GAIN] * p[dyn.P_MAX_VOLTAGE]
        - p[dyn.P_ROLLING] * p[dyn.P_MASS] * p[dyn.P_GRAVITY]
    )
    damping = p[dyn.P_DRIVE_DAMPING]
    v = net / damping if damping > 0 else math.inf
    return float(v) if math.isfinite(v) and v > 0.1 else FALLBACK_TOP_SPEED


def linearised(nominal: np.ndarray, speed: float, dt: float, substeps: int) -> np.ndarray:
    """``(6, 6)`` A: the Jacobian of the nominal one-period model about straight driving at
    ``speed`` [m/s] (heading 0, wheels straight, the voltage that holds the speed), by central
    differences."""
    p = nominal
    drag = p[dyn.P_DRIVE_DAMPING] * speed + p[dyn.P_ROLLING] * p[dyn.P_MASS] * p[
        dyn.P_GRAVITY
    ] * math.tanh(speed / p[dyn.P_ROLLING_EPS])
    u2 = min(max(drag / p[dyn.P_DRIVE_GAIN], 0.0), p[dyn.P_MAX_VOLTAGE])
    point = np.array([0.0, 0.0, 0.0, speed, 0.0, 0.0])
    model = nominal_model(nominal, substeps, dt)
    a = np.empty((N_ESTIMATED, N_ESTIMATED))
    for j in range(N_ESTIMATED):
        h = 1e-6 * (1.0 + abs(point[j]))
        ends = []
        for sign in (1.0, -1.0):
            x = point.copy()
            x[j] += sign * h
            ends.append(nominal_step(x, 0.0, u2, model).copy())
        a[:, j] = (ends[0] - ends[1]) / (2 * h)
    return a


def riccati(a: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The prior covariance P of the steady Kalman filter of ``x' = A x + w``, ``z = x + v``
    (cov w = Q, cov v = R): the fixed point of ``P = A (P - P (P + R)^-1 P) A' + Q``, iterated
    from Q (numpy; ``a`` ``(n, n)`` or a stack ``(m, n, n)``, solved together)."""
    a = np.asarray(a, dtype=float)
    p = np.broadcast_to(np.asarray(q, dtype=float), a.shape).copy()
    at = np.swapaxes(a, -1, -2)
    for _ in range(_RICCATI_ITERATIONS):
        post = p - p @ np.linalg.solve(p + r, p)
        new = a @ post @ at + q
        new = 0.5 * (new + np.swapaxes(new, -1, -2))
        change = np.abs(new - p).max()
        p = new
        if change <= _RICCATI_TOL * max(np.abs(p).max(), 1e-300):
            break
    return p


def steady_gain(a: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The steady Kalman gain ``K = P (P + R)^-1`` of the model (see :func:`riccati`), of the
    shape of ``a``."""
    r = np.asarray(r, dtype=float)
    p = riccati(a, q, r)
    return np.swapaxes(np.linalg.solve(np.swapaxes(p + r, -1, -2), np.swapaxes(p, -1, -2)), -1, -2)


@functools.lru_cache(maxsize=256)
def _gain_table(nominal: bytes, substeps: int, dt: float, q: bytes, r: bytes) -> np.ndarray:
    vector = np.frombuffer(nominal)
    qm = np.frombuffer(q).reshape(N_ESTIMATED, N_ESTIMATED)
    rm = np.frombuffer(r).reshape(N_ESTIMATED, N_ESTIMATED)
    top = top_speed(vector)
    models = np.stack(
        [linearised(vector, float(v), dt, substeps) for v in np.linspace(0.0, top, GAIN_SPEEDS)]
    )
    table = steady_gain(models, qm, rm)
    table.flags.writeable = False
    return table


def gain_table(
    settings: EstimatorSettings,
    sensors: SensorNoise,
    nominal: np.ndarray,
    nominal_substeps: int,
    dt: float,
) -> np.ndarray:
    """``(GAIN_SPEEDS, 6, 6)`` the steady gains at speeds ``linspace(0, top_speed, n)``."""
    nominal = np.ascontiguousarray(nominal, dtype=float)
    return _gain_table(
        nominal.tobytes(),
        int(nominal_substeps),
        float(dt),
        settings.process_noise(dt).tobytes(),
        measurement_noise(sensors).tobytes(),
    )


def pack(
    settings: EstimatorSettings | None,
    sensors: SensorNoise,
    nominal: np.ndarray,
    nominal_substeps: int,
    dt: float,
) -> np.ndarray:
    """The ``(N_ESTIMATOR,)`` row the compiled loop reads (all zero: no estimator)."""
    row = np.zeros(N_ESTIMATOR)
    if settings is None or not settings.active:
        return row
    row[E_ON] = 1.0
    row[E_TOP_SPEED] = top_speed(np.asarray(nominal, dtype=float))
    row[E_GAINS:] = gain_table(settings, sensors, nominal, nominal_substeps, dt).ravel()
    return row


@njit(cache=True, error_model="numpy")
def _wrap(angle: float) -> float:
    return angle - 2.0 * math.pi * math.floor((angle + math.pi) / (2.0 * math.pi))


@njit(cache=True, error_model="numpy")
def estimate_state(
    k: int,
    row: np.ndarray,
    state: np.ndarray,
    last: np.ndarray,
    command: np.ndarray,
    observed: np.ndarray,
    use_observer: bool,
    alpha: float,
    adaptive: np.ndarray,
    uses_adaptive: bool,
    model: NominalModel,
    work: np.ndarray,
) -> None:
    """The estimate at step ``k`` into ``state`` (given the measurement there), one robot.

    ``last`` ``(6,)``: the estimate at k - 1, replaced by this one; ``command`` ``(2,)``:
    applied over k-1 .. k; ``observed`` ``(4,)``: the disturbance observer's residual estimate
    (added to the prediction when ``use_observer``, then updated from the estimates with gain
    ``alpha``); ``adaptive``: the adaptive features' low-passes (updated when
    ``uses_adaptive``); ``work`` ``(3, 6)`` scratch. Step 0 takes the measurement.
    """
    if row[E_ON] == 0.0:
        return
    if k == 0:
        for i in range(N_ESTIMATED):
            last[i] = state[i]
        return
    prior, nominal_next, r = work[0], work[1], work[2]
    stepped = nominal_step(last, command[dyn.STEER_CMD], command[dyn.DRIVE_CMD], model)
    for i in range(N_ESTIMATED):
        nominal_next[i] = stepped[i]
        prior[i] = nominal_next[i]
    if use_observer:  # the observer's residual: the robot frame at k - 1 into the world's
        c0 = math.cos(last[dyn.PSI])
        s0 = math.sin(last[dyn.PSI])
        prior[dyn.X] += c0 * observed[0] - s0 * observed[1]
        prior[dyn.Y] += s0 * observed[0] + c0 * observed[1]
        prior[dyn.PSI] += observed[2]
        prior[dyn.VX] += observed[3]
    # the innovation, its position part in the robot's frame at the predicted heading
    c = math.cos(prior[dyn.PSI])
    s = math.sin(prior[dyn.PSI])
    ex = state[dyn.X] - prior[dyn.X]
    ey = state[dyn.Y] - prior[dyn.Y]
    r[0] = c * ex + s * ey
    r[1] = -s * ex + c * ey
    r[2] = _wrap(state[dyn.PSI] - prior[dyn.PSI])
    for i in range(3, N_ESTIMATED):
        r[i] = state[i] - prior[i]
    # the gain at the predicted speed, interpolated in the table
    n = N_ESTIMATED
    top = row[E_TOP_SPEED]
    at = min(max(prior[dyn.VX], 0.0), top) / top * (GAIN_SPEEDS - 1)
    if not math.isfinite(at):  # a diverging run: any gain, but an index inside the table
        at = 0.0
    lo = min(int(math.floor(at)), GAIN_SPEEDS - 2)
    w = at - lo
    base0 = E_GAINS + lo * n * n
    base1 = base0 + n * n
    dx_body = 0.0
    dy_body = 0.0
    for i in range(n):
        gain_r = 0.0
        for j in range(n):
            gain = (1.0 - w) * row[base0 + i * n + j] + w * row[base1 + i * n + j]
            gain_r += gain * r[j]
        if i == 0:
            dx_body = gain_r
        elif i == 1:
            dy_body = gain_r
        else:
            state[i] = prior[i] + gain_r
    state[dyn.X] = prior[dyn.X] + c * dx_body - s * dy_body
    state[dyn.Y] = prior[dyn.Y] + s * dx_body + c * dy_body
    # the residual between the estimates: what the observer and the adaptive features measure
    if use_observer or uses_adaptive:
        residual_of(last, nominal_next, state, r)
        if use_observer:
            for i in range(4):
                observed[i] = dyn.flush(observed[i] + alpha * (r[i] - observed[i]))
        if uses_adaptive:
            update_adaptive(adaptive, r, model.dt)
    for i in range(N_ESTIMATED):
        last[i] = state[i]
