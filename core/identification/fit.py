"""Fit a robot's asymmetry parameters to a log: weighted least squares on the multiple-shooting
simulation error (:mod:`.model`), with confidence intervals and an identifiability report.

1. Which parameters the log excites: the Jacobian's columns at the start (a parameter whose
   column is zero, e.g. the left branch's lag in a log that never steers left, keeps its start
   value and is reported with the reason).
2. Starts for the dead time and the steering lags, which trade against each other: a grid of
   dead times (every whole sample up to ``max_dead_time``) times three lags a branch,
   evaluated as one population; its ``starts`` best rows are each refined a few steps (3.)
   and the lowest cost goes on.
3. Levenberg-Marquardt within each parameter's bounds, on a Jacobian of forward differences
   (every column one row of one population). Every segment's start is fitted too (a few
   values a segment: :mod:`.model`), which a general solver would carry as hundreds of dense
   columns (scipy's ``least_squares``: an SVD of them each iteration, about ten times the
   time); a start moves only its own segment, so the normal equations eliminate the starts
   segment by segment (a Schur complement) and each step solves for the parameters alone.
4. Each channel's residuals are weighted by their own rms after the first fit, and the fit
   repeated (the log's noise is not known in advance).
5. Confidence intervals: the Jacobian by central differences, the segment starts projected
   out, and a covariance robust to the residuals' correlation within a segment and to
   segments of unequal weight: the cluster jackknife over the segments
   (:func:`_cluster_covariance`), and Student's t with one degree of freedom fewer than the
   parameter's effective number of segments (:func:`_effective_clusters`: a parameter that
   only a few segments show gets the wider interval those few allow).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ackermann.core import dynamics as dyn
from ackermann.core.params import (
    GRAVITY,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    check_range,
)
from ackermann.core.plant import MAX_SUBSTEPS, automatic_substeps, pack_parameters

from .log import UNITS, Log
from .model import dead_time_rows, shoot

Say = Callable[[str], object]


@dataclass(frozen=True)
class Parameter:
    """A parameter the fit can move: its config key, bounds, the width of its plausible range
    (``scale``: what "pinned down" is measured against) and its unit."""

    name: str
    key: str
    low: float
    high: float
    scale: float
    unit: str


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter(
            "steer_time_constant_left", "asymmetry.steer_time_constant_left", 1e-3, 1.0, 0.05, "s"
        ),
        Parameter(
            "steer_time_constant_right", "asymmetry.steer_time_constant_right", 1e-3, 1.0, 0.05, "s"
        ),
        Parameter("steer_gain_left", "asymmetry.steer_gain_left", 0.05, 10.0, 0.2, "-"),
        Parameter("steer_gain_right", "asymmetry.steer_gain_right", 0.05, 10.0, 0.2, "-"),
        Parameter("steer_dead_time", "asymmetry.steer_dead_time", 0.0, 1.0, 0.05, "s"),
        Parameter(
            "steer_misalignment_deg", "asymmetry.steer_misalignment_deg", -10.0, 10.0, 2.0, "deg"
        ),
        Parameter("drive_torque_left", "asymmetry.drive_torque_left", 0.05, 2.0, 0.2, "-"),
        Parameter("drive_torque_right", "asymmetry.drive_torque_right", 0.05, 2.0, 0.2, "-"),
        Parameter("rear_stiffness_left", "asymmetry.rear_stiffness_left", 0.05, 10.0, 0.5, "-"),
        Parameter("rear_stiffness_right", "asymmetry.rear_stiffness_right", 0.05, 10.0, 0.5, "-"),
        Parameter("friction", "friction", 0.02, 1.5, 0.2, "-"),
    )
}
SLIP_ONLY = ("rear_stiffness_left", "rear_stiffness_right")
# what is fitted unless identify.fit says otherwise (friction: only where the log reaches the
# adhesion limit, which a user asks for)
DEFAULT_FIT = {
    "kinematic": tuple(n for n in PARAMETERS if n not in (*SLIP_ONLY, "friction")),
    "dynamic": tuple(n for n in PARAMETERS if n != "friction"),
}
# the weights' first guess: sensors=typical's standard deviations (core/measurement.py)
NOISE_GUESS = {
    "x": 0.01,
    "y": 0.01,
    "psi": 0.005,
    "v_x": 0.01,
    "delta": 0.003,
    "omega_delta": 0.4,
    "v_y": 0.01,
    "yaw_rate": 0.002,
}
STATE_INDEX = {
    "x": dyn.X,
    "y": dyn.Y,
    "psi": dyn.PSI,
    "v_x": dyn.VX,
    "delta": dyn.DELTA,
    "omega_delta": dyn.OMEGA,
    "v_y": dyn.VY,
    "yaw_rate": dyn.YAW_RATE,
}
# a record's first segment starts from these where measured
RESET = ("x", "y", "psi", "v_x", "delta", "omega_delta", "v_y", "yaw_rate")
PAIRS = (
    ("drive_torque_left", "drive_torque_right"),
    ("rear_stiffness_left", "rear_stiffness_right"),
)
LEFT_OVER = 3.0  # a channel's residual rms above this many typical noises is said so
PINNED = 0.5  # identifiable: its 95% interval's half-width is at most this of its scale
CORRELATED = 0.95  # |r| from which a poorly pinned parameter is said to trade with another
LAG_STARTS = (0.005, 0.02, 0.06)  # [s] the steering lags of the start grid
GRID_DEAD_TIMES = 26  # dead times in the start grid at most (every sample up to 0.25 s at 100 Hz)
TRIAL_STEPS = 12  # residual evaluations each of the grid's best rows gets before one is kept


@dataclass(frozen=True)
class IdentifySettings:
    """How the fit runs (the ``identify`` keys)."""

    fit: tuple[str, ...] | None = None  # the parameters fitted; None: the plant's DEFAULT_FIT
    segment: float = 2.0  # [s] multiple-shooting segment length
    max_dead_time: float = 0.1  # [s] the longest dead time considered
    max_scored: int = 60000  # samples scored at most (a longer log is scored at a stride)
    starts: int = 4  # the start grid's best rows refined (the lowest cost is kept)
    reweight: int = 1  # fits after the first, each with the channels reweighted
    max_iterations: int = 100  # Levenberg-Marquardt steps a fit may try

    def __post_init__(self) -> None:
        check_range(self, "segment", 0.0, 600.0, low_open=True)
        check_range(self, "max_dead_time", 0.0, 1.0)
        check_range(self, "max_scored", 100, 10_000_000)
        check_range(self, "starts", 1, 100)
        check_range(self, "reweight", 0, 10)
        check_range(self, "max_iterations", 1, 100_000)
        if self.fit is not None:
            if not self.fit:
                raise ParameterError("fit", "must name at least one parameter (or be null)")
            for name in self.fit:
                if name not in PARAMETERS:
                    raise ParameterError(
                        "fit", f"has {name!r}; choose from {', '.join(PARAMETERS)}"
                    )
            if len(set(self.fit)) != len(self.fit):
                raise ParameterError("fit", "names a parameter twice")

    def fitted(self, plant_kind: str) -> tuple[str, ...]:
        """The fitted parameters on ``plant_kind``; ParameterError for a slip-plant one on the
        no-slip plant."""
        names = DEFAULT_FIT[plant_kind] if self.fit is None else self.fit
        if plant_kind == "kinematic":
            slip = [n for n in names if n in SLIP_ONLY]
            if slip:
                raise ParameterError(
                    "fit",
                    f"has {slip[0]}, which acts on the slip plant only (plant=dynamic); the "
                    "no-slip plant has no tire stiffness",
                )
        return tuple(names)


def start_values(
    robot: RobotParams, asymmetry: AsymmetryParams, ground: GroundParams
) -> dict[str, float]:
    """Every parameter's value in the given robot (a None steering value: the nominal one)."""

    def nominal(value: float | None, default: float) -> float:
        return default if value is None else float(value)

    a = asymmetry
    return {
        "steer_time_constant_left": nominal(a.steer_time_constant_left, robot.steer_time_constant),
        "steer_time_constant_right": nominal(
            a.steer_time_constant_right, robot.steer_time_constant
        ),
        "steer_gain_left": nominal(a.steer_gain_left, robot.steer_gain),
        "steer_gain_right": nominal(a.steer_gain_right, robot.steer_gain),
        "steer_dead_time": a.steer_dead_time,
        "steer_misalignment_deg": a.steer_misalignment_deg,
        "drive_torque_left": a.drive_torque_left,
        "drive_torque_right": a.drive_torque_right,
        "rear_stiffness_left": a.rear_stiffness_left,
        "rear_stiffness_right": a.rear_stiffness_right,
        "friction": ground.friction,
    }


@dataclass(frozen=True)
class Estimate:
    """One parameter's result: its value, 95% interval (NaN where not fitted), standard error,
    whether the log pins it down, and why not."""

    name: str
    key: str
    value: float
    ci_low: float
    ci_high: float
    std_error: float
    identifiable: bool
    reason: str
    start: float
    unit: str
    segments: float = math.nan  # the effective number of segments its interval rests on


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found. ``asymmetry``: the start with every pinned-down value
    (``Estimate.identifiable``) put in; ``friction`` likewise. ``signals``: the sample times
    ``t`` and, per measured
    channel, the measurement and the identified model's multiple-shooting simulation at the
    scored samples (``{channel: (measured, simulated)}``); ``fit``: per channel its residual
    rms, the samples it has, and its unit."""

    estimates: tuple[Estimate, ...]
    asymmetry: AsymmetryParams
    friction: float
    fit: dict[str, tuple[float, int, str]]
    t: np.ndarray
    signals: dict[str, tuple[np.ndarray, np.ndarray]]
    segments: int
    samples: int
    evaluations: int
    seconds: float
    plant_kind: str
    notes: tuple[str, ...] = ()  # what the asymmetry took otherwise than an estimate says

    def estimate(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


# each segment's own start, fitted in every measured one of these channels: the integrators,
# whose start error a segment keeps to its end (one measured sample would carry its noise
# through the segment). The stable states (the speed, the slip plant's lateral speed and yaw
# rate, the servo's rate) carry on from the previous segment's end instead: their errors die
# out within a tenth of a second, and a start fitted for each would leave the drive's and the
# tires' parameters to be fitted to the rate at which a start's error dies out (a bias that
# grows with the number of segments)
NUISANCE = ("x", "y", "psi", "delta")
NUISANCE_SCALE = {k: v for k, v in NOISE_GUESS.items() if k in NUISANCE}


MIN_SEGMENT = 10  # samples a segment holds at least
MIN_SCORED = 10  # scored samples a segment keeps at least (max_scored's stride)


def segments_of(
    log: Log, settings: IdentifySettings
) -> tuple[list[int], list[int], list[int], list[int]]:
    """The multiple-shooting segments of a log: their first and last samples, 1 for a record's
    first segment (else -1), and each one's record start. Each record begins after
    ``max_dead_time`` of command history; a short remainder joins the segment before it.
    ParameterError (``segment``) for segments under MIN_SEGMENT samples or fewer than two."""
    dt = log.dt
    length = round(settings.segment / dt)
    if length < MIN_SEGMENT:
        raise ParameterError(
            "segment",
            f"({settings.segment:g} s) must hold at least {MIN_SEGMENT} samples of the log's "
            f"period {dt:g} s (at least {MIN_SEGMENT * dt:.4g} s)",
        )
    lead = math.ceil(settings.max_dead_time / dt - 1e-9) + 1  # samples of command history
    starts, stops, firsts, record = [], [], [], []
    for a, b in log.records:
        k = a + lead
        first = 1
        while k < b - 1 - MIN_SEGMENT:
            stop = min(k + length, b - 1)
            if b - 1 - stop < length // 2:  # a short remainder joins this segment
                stop = b - 1
            starts.append(k)
            stops.append(stop)
            firsts.append(first)
            record.append(a)
            first = -1
            k = stop
    if len(starts) < 2:
        raise ParameterError(
            "segment",
            f"cuts the log into {len(starts)} segment{'' if len(starts) == 1 else 's'} (at "
            f"least 2 needed: {log.duration:.4g} s of log, less {lead} samples of command "
            f"history a record for identify.max_dead_time, in segments of "
            f"{settings.segment:g} s); give a shorter segment or a longer log",
        )
    return starts, stops, firsts, record


def _heading_of_path(log: Log, starts: np.ndarray) -> np.ndarray:
    """A heading guess at each start from the measured path's direction over the next tenth
    of a second (0 where the robot does not move)."""
    ahead = np.minimum(starts + max(1, round(0.1 / log.dt)), log.samples - 1)
    dx = log.measured["x"][ahead] - log.measured["x"][starts]
    dy = log.measured["y"][ahead] - log.measured["y"][starts]
    heading = np.arctan2(dy, dx)
    return np.where(np.hypot(dx, dy) > 1e-6, np.nan_to_num(heading), 0.0)


class Problem:
    """The multiple-shooting least-squares problem of a log (module docstring).

    A row of values holds the fitted parameters (``names``), then, segment by segment, the
    segment's start in each measured channel of :data:`NUISANCE` (``starts``)."""

    def __init__(
        self,
        log: Log,
        robot: RobotParams,
        asymmetry: AsymmetryParams,
        ground: GroundParams,
        plant_kind: str,
        settings: IdentifySettings,
        names: tuple[str, ...],
    ) -> None:
        self.log, self.robot, self.settings, self.names = log, robot, settings, names
        self.dynamic = plant_kind == "dynamic"
        self.n_phys = 8 if self.dynamic else 6
        self.start = start_values(robot, asymmetry, ground)
        self.base = pack_parameters(robot, asymmetry, ground)
        dt = log.dt
        # the channels scored: the plant's states, and on the no-slip plant the yaw rate as
        # it follows from them (v_x tan(delta + misalignment) / l)
        derived = not self.dynamic and "yaw_rate" in log.measured
        self.index = dict(STATE_INDEX)
        if derived:
            self.index["yaw_rate"] = self.n_phys
        self.n_out = self.n_phys + (1 if derived else 0)
        channels = [c for c in log.columns() if self.index[c] < self.n_out]
        self.ignored = [c for c in log.columns() if c not in channels]
        self.channels = channels
        measured = np.full((log.samples, self.n_phys), np.nan)
        for c in channels:
            if self.index[c] < self.n_phys:
                measured[:, STATE_INDEX[c]] = log.measured[c]
        self.measured = measured
        starts, stops, firsts, record = segments_of(log, settings)
        self.seg_start = np.array(starts, dtype=np.int64)
        self.seg_stop = np.array(stops, dtype=np.int64)
        self.seg_record = np.array(firsts, dtype=np.int64)
        self.record_start = np.array(record, dtype=np.int64)
        # a record's first segment starts from the measurement in every measured channel; the
        # others carry on but for the fitted starts (NUISANCE)
        self.init = np.full((len(starts), self.n_phys), np.nan)
        heads = np.flatnonzero(self.seg_record >= 0)
        for c in channels:
            if c in RESET and self.index[c] < self.n_phys:
                j = STATE_INDEX[c]
                rows = np.arange(len(starts)) if c in NUISANCE else heads
                self.init[rows, j] = measured[self.seg_start[rows], j]
        if "v_x" not in log.measured:  # the steady speed of the record's first drive voltage
            u2 = self.commands_raw(log)[self.seg_start[heads], 1]
            force = robot.drive_force_gain * u2 - robot.rolling_resistance * robot.mass * GRAVITY
            damping = max(robot.drive_force_damping, 1e-9)
            self.init[heads, dyn.VX] = np.maximum(force / damping, 0.0)
        # the integrators' starts are fitted: those measured, and the heading wherever the
        # path is (it shows in x and y)
        path = "x" in channels and "y" in channels
        self.nuisance = [c for c in NUISANCE if c in channels or (c == "psi" and path)]
        self.nuisance_index = np.array([STATE_INDEX[c] for c in self.nuisance], dtype=np.int64)
        if "psi" in self.nuisance and "psi" not in channels:
            self.init[:, dyn.PSI] = _heading_of_path(log, self.seg_start)
        guess = self.init[:, self.nuisance_index]
        self.starts_guess = np.where(np.isnan(guess), 0.0, guess).ravel()
        lengths = self.seg_stop - self.seg_start
        stride = max(1, math.ceil(int(lengths.sum()) / settings.max_scored))
        if int(np.min(lengths)) // stride < MIN_SCORED:
            raise ParameterError(
                "max_scored",
                f"({settings.max_scored}) leaves a segment under {MIN_SCORED} scored samples "
                f"(every {stride}th of {int(np.min(lengths))}); raise it or lengthen "
                "identify.segment",
            )
        scored = np.concatenate(
            [np.arange(a + stride, b + 1, stride) for a, b in zip(starts, stops, strict=True)]
        )
        owner = np.concatenate(
            [
                np.full(len(range(a + stride, b + 1, stride)), s)
                for s, (a, b) in enumerate(zip(starts, stops, strict=True))
            ]
        )
        self.scored, self.owner = scored, owner
        self.slot = np.full(log.samples, -1, dtype=np.int64)
        self.slot[self.scored] = np.arange(self.scored.size)
        self.columns = np.array([self.index[c] for c in channels], dtype=np.int64)
        target = np.column_stack([log.measured[c][self.scored] for c in channels])  # (N, C)
        self.mask = ~np.isnan(target)
        self.target = np.where(self.mask, target, 0.0)
        self.sigma = np.array([NOISE_GUESS[c] for c in channels])
        self.commands = self.commands_raw(log)
        self.psi = channels.index("psi") if "psi" in channels else -1
        self.evaluations = 0
        self.max_steer = robot.max_steer
        self.residual_owner = np.repeat(self.owner, len(channels))  # each residual's segment
        # sub-steps fixed for the problem (a row's residuals must not depend on the others
        # it is evaluated with): the start's, with room for stiffer rear tires
        packed = self.base.copy()
        for key, factor in (
            (dyn.P_REAR_STIFF_L, "rear_stiffness_left"),
            (dyn.P_REAR_STIFF_R, "rear_stiffness_right"),
        ):
            packed[key] = robot.rear_cornering_stiffness * max(self.start[factor], 2.0)
        kind = "dynamic" if self.dynamic else "kinematic"
        self.substeps = min(automatic_substeps(packed, kind, dt), MAX_SUBSTEPS)

    def commands_raw(self, log: Log) -> np.ndarray:
        """The log's commands as the plant takes them: u1 within the robot's limit (the
        plant's dead-time line holds clipped commands), 0 where none is held."""
        commands = np.where(np.isnan(log.commands), 0.0, log.commands)
        limit = self.robot.max_steer_rate_command
        commands[:, 0] = np.clip(commands[:, 0], -limit, limit)
        return commands

    @property
    def segments(self) -> int:
        return int(self.seg_start.size)

    @property
    def width(self) -> int:
        """Values a row: the fitted parameters, then every segment's fitted start."""
        return len(self.names) + self.segments * len(self.nuisance)

    def initial(self) -> np.ndarray:
        """``(1, width)`` the start: the parameters' given values and each segment's start
        as measured."""
        named = np.array([self.start[n] for n in self.names])
        low, high = self.lower_upper()
        return np.clip(np.concatenate([named, self.starts_guess]), low, high)[None]

    def rows(self, thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """Packed parameter rows, dead-time shifts, segment starts ``(R, S, n_phys)`` and the
        sub-steps for ``(R, width)`` values."""
        n_rows = thetas.shape[0]
        values = np.repeat(self.base[None, :], n_rows, axis=0)
        full = {n: np.full(n_rows, v) for n, v in self.start.items()}
        for j, name in enumerate(self.names):
            full[name] = thetas[:, j]
        stiffness = self.robot.rear_cornering_stiffness
        values[:, dyn.P_TAU_L] = full["steer_time_constant_left"]
        values[:, dyn.P_TAU_R] = full["steer_time_constant_right"]
        values[:, dyn.P_GAIN_L] = full["steer_gain_left"]
        values[:, dyn.P_GAIN_R] = full["steer_gain_right"]
        values[:, dyn.P_MISALIGN] = np.radians(full["steer_misalignment_deg"])
        values[:, dyn.P_TORQUE_L] = full["drive_torque_left"]
        values[:, dyn.P_TORQUE_R] = full["drive_torque_right"]
        values[:, dyn.P_REAR_STIFF_L] = stiffness * full["rear_stiffness_left"]
        values[:, dyn.P_REAR_STIFF_R] = stiffness * full["rear_stiffness_right"]
        values[:, dyn.P_FRICTION] = full["friction"]
        shifts, fractions = dead_time_rows(full["steer_dead_time"], self.log.dt)
        values[:, dyn.P_DEAD_FRACTION] = fractions
        init = np.repeat(self.init[None], n_rows, axis=0)
        fitted = thetas[:, len(self.names) :].reshape(n_rows, self.segments, len(self.nuisance))
        init[:, :, self.nuisance_index] = fitted
        return values, shifts, init, self.substeps

    def simulate(self, thetas: np.ndarray) -> np.ndarray:
        """``(R, N, n_phys)`` the simulated state at the scored samples, a row per value row."""
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        params, shifts, init, substeps = self.rows(thetas)
        out = np.zeros((thetas.shape[0], self.scored.size, self.n_phys))
        shoot(
            params,
            shifts,
            self.commands,
            self.seg_start,
            self.seg_stop,
            self.seg_record,
            self.record_start,
            init,
            self.slot,
            self.dynamic,
            self.log.dt,
            substeps,
            out,
        )
        self.evaluations += thetas.shape[0]
        if self.n_out > self.n_phys:  # the no-slip plant's yaw rate
            l = self.robot.wheelbase
            misalign = params[:, dyn.P_MISALIGN][:, None]
            rate = out[:, :, dyn.VX] * np.tan(out[:, :, dyn.DELTA] + misalign) / l
            out = np.concatenate([out, rate[:, :, None]], axis=2)
        return out

    def errors(self, sim: np.ndarray) -> np.ndarray:
        """``(R, N, C)`` simulated minus measured at the scored samples (0 where unmeasured;
        heading wrapped to (-pi, pi]); a diverged row's errors are 1e6 (never chosen)."""
        e = sim[:, :, self.columns] - self.target[None]
        if self.psi >= 0:
            e[:, :, self.psi] = np.angle(np.exp(1j * e[:, :, self.psi]))
        e = np.where(self.mask[None], e, 0.0)
        return np.where(np.isfinite(e), e, 1e6)

    def costs(self, thetas: np.ndarray) -> np.ndarray:
        """``(R,)`` each value row's sum of squared weighted residuals, evaluated in chunks
        of rows that keep the simulated states under about 160 MB."""
        per = max(1, int(2e7 // max(self.scored.size * self.n_out, 1)))
        return np.concatenate(
            [
                np.sum(self.residuals(thetas[i : i + per]) ** 2, axis=1)
                for i in range(0, thetas.shape[0], per)
            ]
        )

    def residuals(self, thetas: np.ndarray) -> np.ndarray:
        """``(R, N * C)`` the weighted residuals of value rows."""
        e = self.errors(self.simulate(thetas)) / self.sigma
        return e.reshape(e.shape[0], -1)

    def lower_upper(self) -> tuple[np.ndarray, np.ndarray]:
        """Each value's bounds (a segment's steering angle: the stops; its pose: none)."""
        low = [PARAMETERS[n].low for n in self.names]
        high = [PARAMETERS[n].high for n in self.names]
        if "steer_dead_time" in self.names:
            high[self.names.index("steer_dead_time")] = self.settings.max_dead_time
        edge = [self.max_steer if c == "delta" else np.inf for c in self.nuisance]
        low += [-e for e in edge] * self.segments
        high += edge * self.segments
        return np.array(low), np.array(high)

    def scales(self) -> np.ndarray:
        """Each value's scale (a segment's start: its channel's typical noise)."""
        nuisance = [NUISANCE_SCALE[c] for c in self.nuisance] * self.segments
        return np.array([PARAMETERS[n].scale for n in self.names] + nuisance)

    def jacobian(self, theta: np.ndarray, central: bool = False) -> Jacobian:
        """The residuals and Jacobian at ``theta`` by finite differences (forward, or
        central), as one population: a row per parameter, and two per channel of the segment
        starts, one moving every even segment's start and one every odd one's. A start moves
        its own segment and, through the states it carries on (the speed, the servo's rate,
        the slip plant's lateral motion), the next one; those die out within a tenth of a
        second, so the segment after that is left alone, and each row's difference splits
        into both without overlap."""
        p, q = len(self.names), len(self.nuisance)
        h = 1e-4 * self.scales()
        low, high = self.lower_upper()
        h = np.where(theta + h > high, -h, h)  # forward differences point into the bounds
        parity = np.arange(self.segments) % 2
        rows = [theta]
        steps = [1.0, -1.0] if central else [1.0]
        for sign in steps:
            for j in range(p):
                rows.append(theta.copy())
                rows[-1][j] += sign * h[j]
            for c in range(q):
                for even in (0, 1):
                    moved = np.zeros(theta.size, dtype=bool)
                    moved[p + c + q * np.flatnonzero(parity == even)] = True
                    rows.append(theta.copy())
                    rows[-1][moved] += sign * h[moved]
        rows_ = np.vstack(rows)
        if central:  # one-sided where a step would cross either bound
            rows_ = np.clip(rows_, low, high)
        r = self.residuals(rows_)
        n = p + 2 * q
        if central:
            span = rows_[1 : n + 1] - rows_[n + 1 :]
            diff = r[1 : n + 1] - r[n + 1 :]
        else:
            span = rows_[1 : n + 1] - rows_[0]
            diff = r[1 : n + 1] - r[0]
        named_span = np.array([span[j, j] for j in range(p)])
        named = (diff[:p] / np.where(named_span == 0, 1.0, named_span)[:, None]).T
        named[:, named_span == 0] = 0.0
        owner = self.residual_owner
        mine = parity[owner]  # each residual's segment's parity
        follows = self.seg_record[owner] < 0  # its segment carries on from the previous one
        own = np.zeros((r.shape[1], q))
        cross = np.zeros((r.shape[1], q))
        for c in range(q):
            for even in (0, 1):
                k = p + 2 * c + even
                column = p + c + q * np.arange(self.segments)
                size = span[k, column]  # per segment: its start's step in this row
                here = mine == even
                own[here, c] = diff[k, here] / np.where(size == 0, 1.0, size)[owner[here]]
                back = (~here) & follows
                prev = owner[back] - 1
                cross[back, c] = diff[k, back] / np.where(size == 0, 1.0, size)[prev]
        return Jacobian(r[0], named, own, cross, owner, self.segments, self.seg_record < 0)


class Jacobian:
    """Residuals ``r`` ``(M,)`` and the Jacobian in blocks: ``named`` ``(M, p)``, the
    parameters' columns; ``own`` ``(M, q)``, each residual's derivative by its own segment's
    start in each channel; ``cross`` ``(M, q)``, by the previous segment's (zero in a record's
    first segment). ``owner`` ``(M,)``: each residual's segment."""

    def __init__(
        self,
        r: np.ndarray,
        named: np.ndarray,
        own: np.ndarray,
        cross: np.ndarray,
        owner: np.ndarray,
        segments: int,
        follows: np.ndarray,
    ) -> None:
        self.r, self.named, self.own, self.cross = r, named, own, cross
        self.owner, self.segments, self.follows = owner, segments, follows

    def starts_matrix(self) -> Any:
        """``(M, S q)`` the segment starts' columns, sparse (a residual row has its own
        segment's and the previous one's)."""
        from scipy import sparse  # noqa: PLC0415 (scipy: only when fitting)

        m, q = self.own.shape
        rows = np.arange(m)
        cols_own = self.owner[:, None] * q + np.arange(q)[None, :]
        data = [self.own.ravel()]
        rr = [np.repeat(rows, q)]
        cc = [cols_own.ravel()]
        back = self.follows[self.owner]
        if back.any():
            cols_back = (self.owner[back] - 1)[:, None] * q + np.arange(q)[None, :]
            data.append(self.cross[back].ravel())
            rr.append(np.repeat(rows[back], q))
            cc.append(cols_back.ravel())
        return sparse.csr_matrix(
            (np.concatenate(data), (np.concatenate(rr), np.concatenate(cc))),
            shape=(m, self.segments * q),
        )

    def step(self, lam: float) -> tuple[np.ndarray, np.ndarray]:
        """The damped Gauss-Newton step (Marquardt's scaling) for the parameters and every
        segment's start: the normal equations, sparse (the starts' block is tridiagonal)."""
        from scipy import sparse  # noqa: PLC0415 (scipy: only when fitting)
        from scipy.sparse.linalg import spsolve  # noqa: PLC0415

        a = sparse.csr_matrix(self.named)
        jac = sparse.hstack([a, self.starts_matrix()], format="csr")
        normal = (jac.T @ jac).tocsc()
        grad = jac.T @ self.r
        diag = np.maximum(normal.diagonal(), 1e-12)
        damped = normal + sparse.diags(lam * diag)
        delta = spsolve(damped.tocsc(), -grad)
        p = self.named.shape[1]
        return delta[:p], delta[p:]

    def profiled(self) -> np.ndarray:
        """``(M, p)`` the parameters' columns with the segment starts projected out."""
        from scipy.sparse.linalg import splu  # noqa: PLC0415 (scipy: only when fitting)

        if self.own.shape[1] == 0:
            return self.named.copy()
        b = self.starts_matrix()
        gram = (b.T @ b).tocsc()
        gram = gram + 1e-12 * max(float(gram.diagonal().max()), 1.0) * _identity(gram.shape[0])
        coef = splu(gram).solve(np.asarray(b.T @ self.named))
        return self.named - b @ coef


def _identity(n: int) -> Any:
    from scipy import sparse  # noqa: PLC0415 (scipy: only when fitting)

    return sparse.identity(n, format="csc")


def _levenberg_marquardt(
    problem: Problem, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_evaluations: int
) -> tuple[np.ndarray, float, int]:
    """Minimise the sum of squared residuals within the bounds: Levenberg-Marquardt steps,
    each clipped to the bounds and kept only if it lowers the cost. Returns (values, cost,
    residual evaluations)."""
    p = len(problem.names)
    jac = problem.jacobian(theta)
    cost = float(jac.r @ jac.r)
    lam, used = 1e-3, 1
    while used < max_evaluations:
        step, starts = jac.step(lam)
        trial = theta.copy()
        trial[:p] += step
        trial[p:] += starts
        trial = np.clip(trial, lo, hi)
        r = problem.residuals(trial[None])[0]
        used += 1
        new = float(r @ r)
        if new < cost:
            gain = (cost - new) / cost
            moved = float(np.max(np.abs(trial - theta) / problem.scales()))
            theta, cost = trial, new
            if (gain < 1e-12 and lam < 1.0) or moved < 1e-10 or cost < 1e-20 * r.size:
                break  # a full Gauss-Newton step gains nothing more, or moves nothing
            lam = max(lam / 3.0, 1e-9)
            jac = problem.jacobian(theta)
        else:
            lam *= 4.0
            if lam > 1e10:
                break
    return theta, cost, used


def identify(
    log: Log,
    robot: RobotParams,
    asymmetry: AsymmetryParams,
    ground: GroundParams,
    plant_kind: str,
    settings: IdentifySettings = IdentifySettings(),
    say: Say = lambda _: None,
) -> Identification:
    """Fit the parameters ``settings.fitted(plant_kind)`` to ``log`` starting from the robot
    given (module docstring); ``say`` gets a line at each stage."""
    from scipy.stats import t as student  # noqa: PLC0415 (scipy: only when fitting)

    began = time.perf_counter()
    names = settings.fitted(plant_kind)
    problem = Problem(log, robot, asymmetry, ground, plant_kind, settings, names)
    start = problem.initial()[0]
    low, high = problem.lower_upper()
    # 1. what the log excites
    norms = np.sqrt(np.sum(problem.jacobian(start).named ** 2, axis=0))
    held = low[: len(names)] >= high[: len(names)]  # bounds that leave no room
    excited = (norms > 1e-9 * max(float(norms.max()), 1e-300)) & ~held
    reasons = {
        n: (
            f"held at {start[j]:g} by its bounds (identify.max_dead_time = 0)"
            if held[j]
            else _reason(n, log, plant_kind)
        )
        for j, n in enumerate(names)
        if not excited[j]
    }
    free = [j for j in range(len(names)) if excited[j]]
    if not free:
        raise ParameterError(
            "fit",
            "names no parameter this log excites: "
            + "; ".join(f"{n}: {r}" for n, r in reasons.items()),
        )
    seg = float(np.median(problem.seg_stop - problem.seg_start)) * log.dt
    say(
        f"identify: {log.duration:.1f} s of log, {problem.segments} segments of about "
        f"{seg:.3g} s, channels {', '.join(problem.channels)}; fitting {len(free)} of "
        f"{len(names)} parameters"
    )
    for c in problem.ignored:
        say(f"identify: note: {c} is not a state of the {plant_kind} plant: not used")
    sub = Problem(
        log, robot, asymmetry, ground, plant_kind, settings, tuple(names[j] for j in free)
    )
    kept = free + list(range(len(names), start.size))  # and every segment's start
    theta = start[kept]
    lo, hi = low[kept], high[kept]
    # 2. the start grid (dead time x each branch's lag), its best rows refined, the best kept
    grid = _start_grid(sub, theta, lo, hi)
    if len(grid) > 1:
        costs = sub.costs(grid)
        order = [int(i) for i in np.argsort(costs)][: settings.starts]
        say(
            f"identify: start grid of {len(grid)} dead times and lags, the best "
            f"{len(order)} refined ({_clock(began)})"
        )
        trials = [_levenberg_marquardt(sub, grid[i], lo, hi, TRIAL_STEPS) for i in order]
        theta = min(trials, key=lambda f: f[1])[0]
    # 3-4. least squares, then reweighted
    for fit in range(settings.reweight + 1):
        theta, cost, used = _levenberg_marquardt(sub, theta, lo, hi, settings.max_iterations)
        e = sub.errors(sub.simulate(theta))[0]
        rms = np.sqrt(np.sum(e**2, axis=0) / np.maximum(sub.mask.sum(axis=0), 1))
        say(
            f"identify: fit {fit + 1} of {settings.reweight + 1}: cost {cost:.4g} over "
            f"{e.size} residuals, {used} steps tried ({_clock(began)})"
        )
        if fit < settings.reweight:
            sub.sigma = np.maximum(rms, 1e-6 * sub.sigma)  # (an exact log: rms ~ 1e-15)
    # 5. intervals
    final_jac = sub.jacobian(theta, central=True)
    profiled = final_jac.profiled()
    cov = _cluster_covariance(profiled, final_jac.r, sub.residual_owner, sub.segments)
    # the jackknife leaves a parameter no shift where one segment holds all of its
    # information (that segment left out, nothing is left to fit it): never below the
    # cluster sandwich's variance
    sandwich = _cluster_sandwich(profiled, final_jac.r, sub.residual_owner, sub.segments)
    floor = np.sqrt(np.maximum(np.diag(sandwich), 0.0) / np.maximum(np.diag(cov), 1e-300))
    scale_up = np.maximum(floor, 1.0)
    cov = cov * np.outer(scale_up, scale_up)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    clusters = _effective_clusters(profiled, sub.residual_owner, sub.segments)
    quantiles = student.ppf(0.975, np.maximum(clusters - 1.0, 1.0))
    corr = cov / np.outer(np.maximum(se, 1e-300), np.maximum(se, 1e-300))
    values = dict(problem.start)
    estimates = []
    for j, name in enumerate(names):
        par = PARAMETERS[name]
        if j not in free:
            estimates.append(
                Estimate(
                    name,
                    par.key,
                    problem.start[name],
                    math.nan,
                    math.nan,
                    math.nan,
                    False,
                    reasons[name],
                    problem.start[name],
                    par.unit,
                )
            )
            continue
        i = free.index(j)
        value = float(theta[i])
        values[name] = value
        half = float(quantiles[i]) * float(se[i])
        pinned = math.isfinite(half) and half <= PINNED * par.scale
        reason = ""
        if not pinned and clusters[i] < 2.0:
            reason = (
                f"about one segment shows it ({clusters[i]:.2g} effectively): 95% interval "
                f"+-{half:.3g} {par.unit}"
            )
        elif not pinned:
            others = [(abs(corr[i, k]), sub.names[k]) for k in range(len(sub.names)) if k != i]
            best = max(others, default=(0.0, ""))
            if best[0] >= CORRELATED:
                reason = f"trades against {best[1]} (correlation {best[0]:.3f})"
            else:
                reason = (
                    f"the log excites it too little (95% interval +-{half:.3g} {par.unit}; "
                    f"pinned needs +-{PINNED * par.scale:g})"
                )
        bound_low, bound_high = low[j], high[j]
        estimates.append(
            Estimate(
                name,
                par.key,
                value,
                max(value - half, bound_low),
                min(value + half, bound_high),
                float(se[i]),
                pinned,
                reason,
                problem.start[name],
                par.unit,
                float(clusters[i]),
            )
        )
    # the robot identified: the values the log pins down; the others keep their start (a
    # value the log cannot pin down, e.g. the no-slip plant's torque split, is noise)
    pinned_down = {e.name for e in estimates if e.identifiable}
    written = {n: values[n] for n in names if n != "friction" and n in pinned_down}
    notes: list[str] = []
    # a pair whose split the log does not show but whose mean it does (the no-slip plant's
    # torque shares: the total drive shows in the speed, the split hardly): both sides get
    # the fitted mean
    for left, right in PAIRS:
        if {left, right} <= set(sub.names) and not {left, right} & pinned_down:
            i, k = sub.names.index(left), sub.names.index(right)
            var = (cov[i, i] + cov[k, k] + 2 * cov[i, k]) / 4
            clusters_mean = min(clusters[i], clusters[k])
            half = float(student.ppf(0.975, max(clusters_mean - 1, 1.0))) * math.sqrt(max(var, 0))
            if half <= PINNED * PARAMETERS[left].scale:
                mean = 0.5 * (values[left] + values[right])
                written[left] = written[right] = mean
                notes.append(
                    f"{left} and {right}: the log pins their mean ({mean:.4g} +- {half:.2g}) "
                    "but not the split: both sides take the mean"
                )
    identified = replace(asymmetry, **written)
    starts = theta[len(sub.names) :]
    final = problem.simulate(np.array([values[n] for n in names] + list(starts)))[0]
    e = problem.errors(final[None])[0]
    fit_table = {
        c: (
            float(np.sqrt(np.sum(e[:, k] ** 2) / max(int(problem.mask[:, k].sum()), 1))),
            int(problem.mask[:, k].sum()),
            UNITS[c],
        )
        for k, c in enumerate(problem.channels)
    }
    for c, (rms, _, unit) in fit_table.items():
        if rms > LEFT_OVER * NOISE_GUESS[c]:
            say(
                f"identify: note: the fit leaves {rms:.3g} {unit} rms in {c}, "
                f"{rms / NOISE_GUESS[c]:.3g} times typical sensors' noise: a robot the "
                "plant does not describe, noisier sensors, or a local minimum (try other "
                "asymmetry.* starts or plant=dynamic)"
            )
    signals = {
        c: (log.measured[c][problem.scored], final[:, problem.index[c]]) for c in problem.channels
    }
    return Identification(
        estimates=tuple(estimates),
        asymmetry=identified,
        friction=values["friction"] if "friction" in pinned_down else problem.start["friction"],
        fit=fit_table,
        t=log.t[problem.scored],
        signals=signals,
        segments=problem.segments,
        samples=int(problem.scored.size),
        evaluations=problem.evaluations + sub.evaluations,
        seconds=time.perf_counter() - began,
        plant_kind=plant_kind,
        notes=tuple(notes),
    )


def _start_grid(sub: Problem, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rows of dead time (each whole sample to its bound, at most GRID_DEAD_TIMES) times each
    fitted branch's lag
    (LAG_STARTS, the branches apart: a dead time trades against the lags, so a start far
    along that valley may end in the wrong dip); the start itself if none is fitted."""
    names = sub.names
    dead = names.index("steer_dead_time") if "steer_dead_time" in names else -1
    lags = [
        names.index(n)
        for n in ("steer_time_constant_left", "steer_time_constant_right")
        if n in names
    ]
    if dead < 0:
        dts = [0.0]
    else:  # every whole sample, or GRID_DEAD_TIMES of them spread to the bound
        n_max = int(math.floor(hi[dead] / sub.log.dt + 1e-9))
        samples = np.unique(np.round(np.linspace(0, n_max, min(n_max + 1, GRID_DEAD_TIMES))))
        dts = list(samples * sub.log.dt)
    rows = []
    for d in dts:
        for taus in itertools.product(LAG_STARTS, repeat=len(lags)):
            row = theta.copy()
            if dead >= 0:
                row[dead] = min(max(d, lo[dead]), hi[dead])
            for j, tau in zip(lags, taus, strict=True):
                row[j] = min(max(tau, lo[j]), hi[j])
            rows.append(row)
    return np.array(rows)


def _cluster_covariance(
    jac: np.ndarray, r: np.ndarray, owner: np.ndarray, groups: int
) -> np.ndarray:
    """The cluster jackknife covariance of least-squares estimates: each cluster left out in
    turn, the estimate's shift one Gauss-Newton step from the full fit,
    d_g = (J'J - J_g'J_g)^-1 J_g' r_g, and V = (G - 1) / G sum_g (d_g - mean d)(d_g - mean d)'.
    Unlike the plain cluster sandwich it does not shrink where a few clusters carry most of the
    information (a segment with the log's only chirp); ``r`` is the residual (data minus
    model or model minus data: V does not depend on the sign)."""
    full = jac.T @ jac
    shifts = np.zeros((groups, jac.shape[1]))
    for g in range(groups):
        m = owner == g
        if not m.any():
            continue
        jg = jac[m]
        shifts[g] = np.linalg.lstsq(full - jg.T @ jg, jg.T @ r[m], rcond=None)[0]
    centred = shifts - shifts.mean(axis=0)
    return centred.T @ centred * (groups - 1) / max(groups, 1)


def _cluster_sandwich(jac: np.ndarray, r: np.ndarray, owner: np.ndarray, groups: int) -> np.ndarray:
    """The cluster sandwich (J'J)^-1 (sum_g J_g' r_g r_g' J_g) (J'J)^-1, G / (G - 1)."""
    bread = np.linalg.pinv(jac.T @ jac)
    scores = np.zeros((groups, jac.shape[1]))
    np.add.at(scores, owner, jac * r[:, None])
    return bread @ (scores.T @ scores) @ bread * groups / max(groups - 1, 1)


def _effective_clusters(jac: np.ndarray, owner: np.ndarray, groups: int) -> np.ndarray:
    """``(p,)`` each parameter's effective number of clusters, (sum_g w_g)^2 / sum_g w_g^2
    with w_g = (B J_g'J_g B)_ii, B = (J'J)^-1, the share of the parameter's variance cluster g
    carries: where a few segments hold a parameter's information (the drive's few speed
    steps), its interval's t quantile takes that few minus one degrees of freedom, not G - 1
    (after Carter, Schnepel and Steigerwald's effective number of clusters)."""
    bread = np.linalg.pinv(jac.T @ jac)
    weights = np.zeros((groups, jac.shape[1]))
    for g in range(groups):
        jg = jac[owner == g]
        if jg.size:
            weights[g] = np.einsum("ij,jk,ki->i", bread, jg.T @ jg, bread)
    total = weights.sum(axis=0)
    square = (weights**2).sum(axis=0)
    return np.where(square > 0, total**2 / np.maximum(square, 1e-300), 1.0)


def _reason(name: str, log: Log, plant_kind: str) -> str:
    """Why a parameter's column is zero in this log, in the user's words."""
    u1 = np.concatenate([log.commands[a : b - 1, 0] for a, b in log.records])
    has = set(log.measured)
    if name.endswith("_left") and name.startswith("steer"):
        return (
            "the log never steers left (no u1 > 0)"
            if not np.any(u1 > 0)
            else "no measured channel shows the left steering branch"
        )
    if name.endswith("_right") and name.startswith("steer"):
        return (
            "the log never steers right (no u1 < 0)"
            if not np.any(u1 < 0)
            else "no measured channel shows the right steering branch"
        )
    if name == "steer_dead_time":
        return (
            "the steering command never changes"
            if np.ptp(u1) == 0
            else "no measured channel shows the steering's timing"
        )
    if name == "steer_misalignment_deg":
        return "needs psi, x and y or yaw_rate measured while the robot moves"
    if name.startswith("drive_torque"):
        return (
            "needs v_x (or the path) measured while u2 drives the robot"
            if "v_x" in has
            else "v_x is not measured"
        )
    if name.startswith("rear_stiffness"):
        return "needs the slip plant's lateral motion (yaw_rate, v_y or the path) in turns"
    return (
        "the log never reaches the adhesion limit"
        if plant_kind == "dynamic"
        else "the no-slip plant has no adhesion limit in its steering"
    )


def _clock(began: float) -> str:
    return f"{time.perf_counter() - began:.1f} s"
