"""LQR on the linearised path-error model, its gains from the Riccati equation per speed.

About the path's nearest point to the CG (heading theta_p, curvature kappa), the errors are
the CG's signed lateral offset e_y (positive left), the heading error e_psi = psi + beta_ff -
theta_p, the wheels' angle beyond the curvature's feedforward delta_ff = atan(kappa l /
sqrt(1 - (kappa lr)^2)) (the angle that turns the CG on that curvature without slip,
beta_ff = atan(Cl tan delta_ff)) and the servo's rate omega. Linearised on the nominal
model at speed V on a straight path:

    e_y'   = V e_psi + V Cl (delta - delta_ff)
    e_psi' = V / l (delta - delta_ff)
    delta' = omega
    omega' = (g u1 - omega) / tau

with the servo's gain g and time constant tau. The discrete model (zero-order hold over the
control period) and the weights Q = diag(q_lateral, q_heading, q_steer, q_rate), R = r_rate
give the gain K(V) of the discrete algebraic Riccati equation (scipy, when the law is
packed) at ``N_SPEEDS`` speeds up to ``max_speed``; the law interpolates K at the
reference's speed there and sends u1 = -K x, kept within the steering limit's share. The
speed keeps the reference's schedule (:mod:`.geometric`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn
from ackermann.core.params import check_range

from .actuation import servo_command, servo_model, wheel_angle
from .gains import G_KSTEER, G_STEER_USE, G_TRACKER_PARAMS, N_TRACKER_PARAMS
from .geometric import T_OWN, T_WINDOW, SpeedKeeping, keep_speed
from .path import curvature, heading, nearest, wrap

NAME = "lqr"
N_SPEEDS = 12
LQ_SPEEDS = T_OWN  # the block's slots: the speeds [m/s], then each speed's four gains
LQ_GAINS = LQ_SPEEDS + N_SPEEDS
MIN_SPEED = 0.1  # [m/s] the slowest speed designed for (below it, its gains)
assert LQ_GAINS + 4 * N_SPEEDS <= N_TRACKER_PARAMS


@dataclass(frozen=True)
class Settings(SpeedKeeping):
    """LQR's keys (``controller.params.*``): the weights of the errors and of the command."""

    k_speed: float = 4.3  # [1/s] (tuned: benchmarks/tune_trackers.sh)
    k_along: float = 3.8  # [1/s]
    q_lateral: float = 23000.0  # [1/m^2] the lateral offset's weight
    q_heading: float = 15.0  # [1/rad^2] the heading error's weight
    q_steer: float = 0.0  # [1/rad^2] the wheels' angle beyond the feedforward
    q_rate: float = 0.0  # [s^2/rad^2] the servo's rate
    r_rate: float = 5.7  # [s^2/rad^2] the steering-rate command's weight
    max_speed: float = 2.0  # [m/s] the fastest speed designed for (above it, its gains)

    def __post_init__(self) -> None:
        super().__post_init__()
        # (bounded: the Riccati equation stays well-conditioned within these ranges)
        check_range(self, "q_lateral", 0.0, 1e9, low_open=True)
        check_range(self, "r_rate", 1e-6, 1e6)
        for key in ("q_heading", "q_steer", "q_rate"):
            check_range(self, key, 0.0, 1e9)
        check_range(self, "max_speed", MIN_SPEED, 20.0, low_open=True)

    def gain(self, nominal: np.ndarray, dt: float, speed: float, known: bool = False) -> np.ndarray:
        """K (4,) at ``speed`` [m/s] on the law's model ``nominal``, period ``dt`` [s]."""
        import scipy.linalg  # noqa: PLC0415 (scipy: only when an LQR law is built)

        a, b = linear_model(nominal, speed, known)
        n = a.shape[0]
        block = np.zeros((n + 1, n + 1))
        block[:n, :n], block[:n, n] = a * dt, b * dt
        phi = scipy.linalg.expm(block)
        ad, bd = phi[:n, :n], phi[:n, n:]
        q = np.diag([self.q_lateral, self.q_heading, self.q_steer, self.q_rate])
        r = np.array([[self.r_rate]])
        x = scipy.linalg.solve_discrete_are(ad, bd, q, r)
        return np.linalg.solve(r + bd.T @ x @ bd, bd.T @ x @ ad)[0]

    def pack(self, nominal: np.ndarray, dt: float, known: bool = False) -> np.ndarray:
        """The tracker's block of the gain vector: the speeds and each one's K."""
        block = np.zeros(LQ_GAINS + 4 * N_SPEEDS)
        self.pack_speed(block, dt)
        speeds = np.geomspace(MIN_SPEED, self.max_speed, N_SPEEDS)
        block[LQ_SPEEDS:LQ_GAINS] = speeds
        for j, v in enumerate(speeds):
            block[LQ_GAINS + 4 * j : LQ_GAINS + 4 * j + 4] = self.gain(nominal, dt, float(v), known)
        return block


def linear_model(
    nominal: np.ndarray, speed: float, known: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the path-error model at ``speed`` [m/s] on a straight path (module doc), with
    the servo the law's commands meet (:func:`~.actuation.servo_model`: with the known model
    the inverted, unit-gain one)."""
    l = nominal[dyn.P_WHEELBASE]
    cl = nominal[dyn.P_REAR_DIST] / l
    tau, g = servo_model(nominal, known)
    a = np.array(
        [
            [0.0, speed, speed * cl, 0.0],
            [0.0, 0.0, speed / l, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, -1.0 / tau],
        ]
    )
    return a, np.array([0.0, 0.0, 0.0, g / tau])


@njit(cache=True, error_model="numpy")
def command(
    state: np.ndarray,
    ref: np.ndarray,
    refs: np.ndarray,
    p: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
) -> tuple[float, float, float]:
    """(u1 [rad/s], u2 [V], the curvature's feedforward angle [rad]) of the LQR law."""
    block = gains[G_TRACKER_PARAMS:]
    x, y, psi = state[dyn.X], state[dyn.Y], state[dyn.PSI]
    i = nearest(refs, memory, int(block[T_WINDOW]), x, y)
    theta = heading(refs, i, psi)
    l = p[dyn.P_WHEELBASE]
    lr = p[dyn.P_REAR_DIST]
    kappa = curvature(refs, i)
    max_delta = gains[G_STEER_USE] * p[dyn.P_MAX_STEER]
    reach = max(1.0 - (kappa * lr) ** 2, 1e-6)
    d_ff = min(max(math.atan(kappa * l / math.sqrt(reach)), -max_delta), max_delta)
    beta_ff = math.atan(lr / l * math.tan(d_ff))
    e_y = -(x - refs[i, 0]) * math.sin(theta) + (y - refs[i, 1]) * math.cos(theta)
    e_psi = wrap(psi + beta_ff - theta)
    delta = wheel_angle(state, p, gains)
    omega = state[dyn.OMEGA]
    # the gain at the reference's speed there, interpolated between the designed speeds
    speed = math.hypot(refs[i, 2], refs[i, 3])
    j = 0
    while j < N_SPEEDS - 2 and block[LQ_SPEEDS + j + 1] < speed:
        j += 1
    v0, v1 = block[LQ_SPEEDS + j], block[LQ_SPEEDS + j + 1]
    f = min(max((speed - v0) / (v1 - v0), 0.0), 1.0)
    u1 = 0.0
    errors = (e_y, e_psi, delta - d_ff, omega)
    for m in range(4):
        k0 = block[LQ_GAINS + 4 * j + m]
        k1 = block[LQ_GAINS + 4 * (j + 1) + m]
        u1 -= (k0 + f * (k1 - k0)) * errors[m]
    # toward the steering limit's share no faster than the angle loop would
    u1 = min(max(u1, gains[G_KSTEER] * (-max_delta - delta)), gains[G_KSTEER] * (max_delta - delta))
    return servo_command(u1, omega, p, gains), keep_speed(state, ref, delta, p, gains), d_ff
