"""A dead-time predictor for the tracking law: the law steers the state the servo will see.

A steering command sent at t_k reaches the servo a dead time d later, so a law that steers the
state measured now corrects an error the wheels can act on only at t_k + d. The predictor
gives the law, for its steering command u1, the state predicted at the arrival time t_k + d on
the law's model (kinematic: the symmetric robot, or the robot's own with
``controller.model=known``), from the measured state and the steering commands already sent
but not yet acting, with the reference at that time (refs are known ahead; the last one is
held). The drive u2 acts without delay: it comes from the law at the measured state and the
reference now, and over the prediction the drive is held at that command.

Kinds (the ``predictor`` config group, :class:`PredictorSettings`):

- ``none``: the law steers the measured state (the paper's controller).
- ``known``: over ``dead_time`` [s] (None: the robot's own ``asymmetry.steer_dead_time``).
- ``identified``: over the best of a bank of delay hypotheses 0, r, 2r, ... up to
  ``max_dead_time`` (r = ``resolution``), each scored online: the nominal servo model
  (delta' = omega, tau omega' = ca u1) runs on the command history delayed by the hypothesis,
  and its change of the steering angle over ``window`` is compared with the measured angle's;
  the squared difference is exponentially forgotten with ``forgetting_time``. Comparing
  changes over a window, not the angles themselves, keeps the model's open-loop drift (an
  integrator: a gain error accumulates) out of the score. Until one window has been seen the
  hypothesis is 0 (no prediction).

Everything here is compiled; :func:`predict` is called by the one closed-loop kernel
(:func:`ackermann.core.closed_loop.phases`) between the measurement and the tracking law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit

from . import dynamics as dyn
from .params import ParameterError, check_range

KINDS = ("none", "known", "identified")
PredictorKind = Literal["none", "known", "identified"]
# packed row of a robot's predictor: kind (0 none, 1 known, 2 identified), the known dead time
# [s], the hypotheses' spacing [s] and count, the forgetting factor per period, the window
# [periods]
PR_KIND, PR_DEAD_TIME, PR_STEP, PR_COUNT, PR_FORGET, PR_WINDOW = range(6)
N_PREDICTOR = 6
# a dead time within this many samples of a whole number is that number (as the plant's)
WHOLE = 1e-9
# what :func:`predict` reads and keeps: the packed rows (B, N_PREDICTOR); the scores (B, H);
# each hypothesis' servo model (delta, omega) (B, H, 2); the last window+1 model angles
# (B, H, W+1) and measured angles (B, W+1); the dead time in use [s] (B,); and work rows
# (3, n): the predicted state, its reference, the predicted state corrected
PredictorArrays = tuple[
    np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray
]


@dataclass(frozen=True)
class PredictorSettings:
    """The dead-time predictor of the tracking law (the ``predictor`` config group)."""

    kind: PredictorKind = "none"
    dead_time: float | None = None  # [s] known: predicted over; None: asymmetry.steer_dead_time
    max_dead_time: float = 0.1  # [s] identified: the longest delay hypothesis
    resolution: float = 0.005  # [s] identified: hypotheses 0, r, 2r, ... (r <= dt: finer)
    forgetting_time: float = 2.0  # [s] identified: time constant of the scores' forgetting
    window: float = 0.1  # [s] identified: the span over which angle changes are compared

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("kind", f"must be one of {', '.join(KINDS)} (got {self.kind!r})")
        check_range(self, "dead_time", 0.0, 1.0, optional=True)
        check_range(self, "max_dead_time", 0.0, 1.0)
        check_range(self, "resolution", 0.0, 1.0, low_open=True)
        check_range(self, "forgetting_time", 0.0, 1000.0, low_open=True)
        check_range(self, "window", 0.0, 10.0, low_open=True)
        if self.max_dead_time / self.resolution > 1000:
            raise ParameterError(
                "resolution",
                f"gives {self.max_dead_time / self.resolution:.0f}"
                " delay hypotheses up to max_dead_time (at most 1000): make "
                "it coarser",
            )

    def pack(self, dt: float, plant_dead_time: float = 0.0) -> np.ndarray:
        """The ``(N_PREDICTOR,)`` row the kernel reads, for period ``dt`` [s];
        ``plant_dead_time`` [s] is the known dead time when ``dead_time`` is None."""
        row = np.zeros(N_PREDICTOR)
        row[PR_KIND] = float(KINDS.index(self.kind))
        row[PR_DEAD_TIME] = plant_dead_time if self.dead_time is None else self.dead_time
        row[PR_STEP] = self.resolution
        row[PR_COUNT] = float(math.floor(self.max_dead_time / self.resolution + WHOLE) + 1)
        row[PR_FORGET] = math.exp(-dt / self.forgetting_time)
        row[PR_WINDOW] = float(max(1, round(self.window / dt)))
        return row


def bank_size(rows: np.ndarray) -> tuple[int, int]:
    """(hypotheses, window) of the bank that serves every row of ``rows`` (0, 0 if none
    identifies)."""
    rows = np.atleast_2d(rows)
    identified = rows[:, PR_KIND] == 2.0
    if not identified.any():
        return 0, 0
    return int(rows[identified, PR_COUNT].max()), int(rows[identified, PR_WINDOW].max())


@njit(cache=True, error_model="numpy")
def allocate(rows: np.ndarray, count: int, window: int, n_states: int) -> PredictorArrays:
    """Fresh arrays for :func:`predict`: robots with packed ``rows`` ``(B, N_PREDICTOR)``, a
    bank of ``count`` hypotheses and ``window`` periods (:func:`bank_size`), states
    ``n_states`` wide."""
    batch = rows.shape[0]
    return (
        rows,
        np.zeros((batch, count)),
        np.zeros((batch, count, 2)),
        np.zeros((batch, count, window + 1)),
        np.zeros((batch, window + 1)),
        np.zeros(batch),
        np.zeros((3, max(n_states, 6))),
    )


def predictor_arrays(rows: np.ndarray, n_states: int) -> PredictorArrays:
    """:func:`allocate` for ``rows`` with the bank they need."""
    rows = np.ascontiguousarray(np.atleast_2d(rows), dtype=float)
    return allocate(rows, *bank_size(rows), n_states)


@njit(cache=True, error_model="numpy")
def split(dead_time: float, dt: float) -> tuple[int, float]:
    """(n, f): dead_time = (n + f) dt, 0 <= f < 1 (as the plant's ``dead_time_split``)."""
    steps = dead_time / dt
    whole = round(steps)
    if abs(steps - whole) <= WHOLE:
        return int(whole), 0.0
    n = math.floor(steps)
    return int(n), steps - n


@njit(cache=True, error_model="numpy")
def sent(commands: np.ndarray, j: int, b: int, limit: float) -> float:
    """Steering command j of robot b as the servo gets it (0 before the first, clipped)."""
    return min(max(commands[j, b, dyn.STEER_CMD], -limit), limit) if j >= 0 else 0.0


@njit(cache=True, error_model="numpy")
def _servo_piece(
    delta: float, omega: float, u1: float, nominal: np.ndarray, two: bool, t: float
) -> tuple[float, float]:
    """The law's servo model over a piece of ``t`` [s] under a held u1 (no stop): the left
    branch alone unless ``two`` branches differ, then the one ``u1 + omega`` drives."""
    tau, gain = nominal[dyn.P_TAU_L], nominal[dyn.P_GAIN_L]
    if two:
        tau, gain = dyn.steering_branch(u1 + omega, nominal)
    return dyn.steering_at(delta, omega, gain * u1, tau, t, math.inf)


@njit(cache=True, error_model="numpy")
def update_bank(
    k: int,
    measured_delta: float,
    commands: np.ndarray,
    b: int,
    nominal: np.ndarray,
    dt: float,
    pred: PredictorArrays,
    pb: int,
) -> float:
    """Step k of the identification of robot b (row pb of ``pred``): each hypothesis' servo
    model over period k-1, its score against the measured angle; returns the best
    hypothesis' dead time [s]."""
    rows, scores, models, ring_model, ring_meas, chosen, _ = pred
    count = int(rows[pb, PR_COUNT])
    window = int(rows[pb, PR_WINDOW])
    step = rows[pb, PR_STEP]
    forget = rows[pb, PR_FORGET]
    # the law's servo model: one branch on the symmetric robot; on the robot's own model
    # (controller.model=known) each piece takes the branch its command drives (as the plant)
    two = (
        nominal[dyn.P_TAU_L] != nominal[dyn.P_TAU_R]
        or nominal[dyn.P_GAIN_L] != nominal[dyn.P_GAIN_R]
    )
    limit = nominal[dyn.P_MAX_STEER_CMD]
    slot = k % (window + 1)
    if k == 0:
        for j in range(count):
            scores[pb, j] = 0.0
            models[pb, j, 0] = measured_delta
            models[pb, j, 1] = 0.0
            ring_model[pb, j, slot] = measured_delta
        ring_meas[pb, slot] = measured_delta
        chosen[pb] = 0.0
        return 0.0
    ring_meas[pb, slot] = measured_delta
    old = (k - window) % (window + 1)
    best, best_score = 0, math.inf
    for j in range(count):
        n, f = split(j * step, dt)
        i = k - 1  # the period just over
        delta, omega = models[pb, j, 0], models[pb, j, 1]
        if f > 0.0:
            delta, omega = _servo_piece(
                delta, omega, sent(commands, i - n - 1, b, limit), nominal, two, f * dt
            )
            delta, omega = _servo_piece(
                delta, omega, sent(commands, i - n, b, limit), nominal, two, dt - f * dt
            )
        else:
            delta, omega = _servo_piece(
                delta, omega, sent(commands, i - n, b, limit), nominal, two, dt
            )
        models[pb, j, 0] = delta
        models[pb, j, 1] = dyn.flush(omega)
        ring_model[pb, j, slot] = delta
        if k >= window:
            e = (measured_delta - ring_meas[pb, old]) - (delta - ring_model[pb, j, old])
            scores[pb, j] = forget * scores[pb, j] + (1.0 - forget) * e * e
        if scores[pb, j] < best_score:
            best, best_score = j, scores[pb, j]
    chosen[pb] = best * step if k >= window else 0.0
    return chosen[pb]


@njit(cache=True, error_model="numpy")
def predict_state(
    state: np.ndarray,
    dead_time: float,
    commands: np.ndarray,
    k: int,
    b: int,
    u2: float,
    nominal: np.ndarray,
    dt: float,
    substeps: int,
    out: np.ndarray,
    dynamic: bool = False,
) -> None:
    """``out``: ``state`` (its first six) carried over ``dead_time`` [s] from t_k on the
    nominal model under the steering commands already sent to robot b (``commands[.., b, 0]``
    before k, 0 before the first) and the drive u2 held; the rest of ``state`` copied, but
    on the slip plant (``dynamic``) its measured yaw rate moved by the nominal model's change
    of v_x tan(delta) / l over the horizon (what the gyro will read then, to first order).

    Command j acts from j dt + dead_time: with dead_time = (n + f) dt, period k + i holds
    command k + i - n - 1 up to f dt and k + i - n after it (the plant's own switch, integrated
    by the same :func:`~ackermann.core.dynamics.hold`), and the prediction ends at f dt of
    period k + n, where the command now decided arrives.
    """
    for i in range(state.shape[0]):
        out[i] = state[i]
    if dead_time <= 0.0:
        return
    n, f = split(dead_time, dt)
    limit = nominal[dyn.P_MAX_STEER_CMD]
    u2 = min(max(u2, -nominal[dyn.P_MAX_VOLTAGE]), nominal[dyn.P_MAX_VOLTAGE])
    motion = (
        state[dyn.X],
        state[dyn.Y],
        state[dyn.PSI],
        state[dyn.VX],
        0.0,
        0.0,
        state[dyn.DELTA],
        state[dyn.OMEGA],
    )
    for i in range(n + 1):
        j = k + i - n  # the command that arrives within this period (at f dt)
        if f > 0.0:
            motion = dyn.hold(
                motion,
                sent(commands, j - 1, b, limit),
                u2,
                nominal,
                False,
                (0.0, f * dt),
                dt,
                substeps,
            )
        if i == n:
            break
        motion = dyn.hold(
            motion, sent(commands, j, b, limit), u2, nominal, False, (f * dt, dt), dt, substeps
        )
    x, y, psi, vx, _, _, delta, omega = motion
    out[dyn.X] = x
    out[dyn.Y] = y
    out[dyn.PSI] = psi
    out[dyn.VX] = vx
    out[dyn.DELTA] = delta
    out[dyn.OMEGA] = omega
    if dynamic:
        l = nominal[dyn.P_WHEELBASE]
        out[dyn.YAW_RATE] = (
            state[dyn.YAW_RATE]
            + (vx * math.tan(delta) - state[dyn.VX] * math.tan(state[dyn.DELTA])) / l
        )


@njit(cache=True, error_model="numpy")
def predicts(pred: PredictorArrays, pb: int) -> bool:
    """Whether row pb of ``pred`` predicts at all (its kind is not ``none``)."""
    return pred[0][pb, PR_KIND] != 0.0


@njit(cache=True, error_model="numpy")
def predict(
    state: np.ndarray,
    refs: np.ndarray,
    k: int,
    commands: np.ndarray,
    b: int,
    nominal: np.ndarray,
    dt: float,
    substeps: int,
    pred: PredictorArrays,
    pb: int,
    dynamic: bool = False,
    drive: float = math.nan,
) -> bool:
    """The predictor's part of step k's control for robot b (row pb of ``pred``), from the
    measured ``state`` and the robot's references ``refs`` ``(K+1, 6)``: False for
    ``none``; else True, with the state predicted at the arrival time in ``pred``'s work row
    0 and the reference then (linear between samples, held after the last) in row 1.
    ``drive``: the voltage held over the prediction, the law's drive command of now (the
    drive acts undelayed; NaN: the last command sent)."""
    rows, work = pred[0], pred[6]
    kind = rows[pb, PR_KIND]
    if kind == 0.0:
        return False
    if kind == 2.0:
        dead_time = update_bank(k, state[dyn.DELTA], commands, b, nominal, dt, pred, pb)
    else:
        dead_time = rows[pb, PR_DEAD_TIME]
    u2 = drive
    if math.isnan(u2):
        u2 = commands[k - 1, b, dyn.DRIVE_CMD] if k > 0 else 0.0
    predict_state(state, dead_time, commands, k, b, u2, nominal, dt, substeps, work[0], dynamic)
    n, f = split(dead_time, dt)
    last = refs.shape[0] - 1
    lo = min(k + n, last)
    hi = min(k + n + 1, last)
    for i in range(6):
        work[1, i] = (1.0 - f) * refs[lo, i] + f * refs[hi, i]
    return True


@njit(cache=True, error_model="numpy")
def _identify(
    measured_delta: np.ndarray,
    commands: np.ndarray,
    nominal: np.ndarray,
    dt: float,
    pred: PredictorArrays,
    out: np.ndarray,
) -> None:
    for k in range(measured_delta.shape[0]):
        out[k] = update_bank(k, measured_delta[k], commands, 0, nominal, dt, pred, 0)


def identify_dead_time(
    settings: PredictorSettings,
    nominal: np.ndarray,
    dt: float,
    measured_delta: np.ndarray,
    commands: np.ndarray,
) -> np.ndarray:
    """``(K,)`` the identified dead time [s] at each step of a recorded run of one robot: the
    same bank as the closed loop's ``identified`` predictor, replayed on the measured
    steering angle ``(K+1,)`` (or ``(K,)``) and the commands sent ``(K, 2)``.

    The loop's estimate at step k depends only on these, so the replay gives what the loop
    used (for a study of the identification, ``benchmarks/dead_time_identification.py``)."""
    if settings.kind != "identified":
        raise ValueError("identify_dead_time needs a predictor of kind 'identified'")
    commands = np.ascontiguousarray(commands, dtype=float).reshape(-1, 1, 2)
    measured = np.ascontiguousarray(measured_delta, dtype=float)[: commands.shape[0]]
    pred = predictor_arrays(settings.pack(dt)[None], 6)
    out = np.empty(measured.shape[0])
    _identify(measured, commands, np.ascontiguousarray(nominal, dtype=float), dt, pred, out)
    return out


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"dead-time identification": _identify}
