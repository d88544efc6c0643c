"""The multiple-shooting least-squares problem of a log: its segments, the values a row holds
(the fitted parameters, then every segment's fitted start), the simulated and weighted
residuals of a population of rows, and their Jacobian by finite differences in blocks
(:class:`Jacobian`, whose step is one sparse solve)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ackermann.core import dynamics as dyn
from ackermann.core.params import (
    GRAVITY,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
)
from ackermann.core.plant import MAX_SUBSTEPS, automatic_substeps, pack_parameters

from .log import Log
from .model import dead_time_rows, shoot
from .settings import PARAMETERS, IdentifySettings, start_values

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
        from scipy import sparse  # noqa: PLC0415 (scipy: only when fitting)
        from scipy.sparse.linalg import splu  # noqa: PLC0415

        if self.own.shape[1] == 0:
            return self.named.copy()
        b = self.starts_matrix()
        gram = (b.T @ b).tocsc()
        ridge = 1e-12 * max(float(gram.diagonal().max()), 1.0)
        gram = gram + ridge * sparse.identity(gram.shape[0], format="csc")
        coef = splu(gram).solve(np.asarray(b.T @ self.named))
        return self.named - b @ coef
