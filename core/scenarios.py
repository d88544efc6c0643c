"""Open-loop scenarios. ``turn_test``: equal-magnitude left and right turns.

The turn test is the paper's symmetry statement made measurable (section 2.2): "when
executing left and right turns with equal steering input magnitudes (+-delta), the resulting
path curvature is theoretically identical but mirrored". Both turns run as one batch of two
robots (row 0 left, row 1 right); the steady turn radius of each comes from a least-squares
circle fit of the centre-of-gravity path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from . import dynamics as dyn
from .contact import FIELD_OF_VIEW_DEG, MAX_RANGE, bumper_ranges, wall_edges
from .evaluation import (
    BOOLEAN_METRICS,
    INTEGER_METRICS,
    METRICS,
    T_A_LAT,
    T_CLEARANCE,
    T_ERROR,
    Timing,
    course_of,
    evaluate_run,
    judging_of,
    steady_window,
    timing_of,
)
from .geometry import ObstacleMap
from .params import ParameterError, RobotParams, check_range
from .planner import Reference
from .plant import Plant
from .rollout import Trajectory, rollout

DIRECTIONS = ("left", "right")


@dataclass(frozen=True)
class TurnTest:
    """Open-loop steer-in and hold, at a constant drive voltage."""

    drive_voltage: float = 4.0  # u2 [V]; steady speed ~0.48 m/s on the derived robot
    steer_rate_command: float = 1.0  # |u1| [rad/s] during the steer-in
    steer_duration: float = 0.3  # [s] of steer-in; then u1 = 0 holds delta (0.30 rad)
    fit_start: float = 5.0  # [s] the circle fit uses the path from here on (steady turn)

    def __post_init__(self) -> None:
        check_range(self, "drive_voltage", 0.0, 100.0, low_open=True)
        check_range(self, "steer_rate_command", 0.0, 100.0, low_open=True)
        check_range(self, "steer_duration", 0.0, 60.0, low_open=True)
        check_range(self, "fit_start", 0.0, None)

    def pack(self) -> np.ndarray:
        """``(4,)``: drive voltage, steer-rate command, steer duration, fit start (what the
        compiled :func:`turn_commands` and a turn-test population read)."""
        return np.array(
            [self.drive_voltage, self.steer_rate_command, self.steer_duration, self.fit_start]
        )

    def check_duration(self, duration: float, dt: float) -> None:
        """ParameterError (key ``duration``) unless a run of ``duration`` [s] in periods of
        ``dt`` leaves at least 10 samples after ``fit_start`` for the circle fit."""
        if int(round(duration / dt)) * dt <= self.fit_start + 10 * dt:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must exceed the turn test's fit_start ({self.fit_start:g} s) "
                "by at least 10 steps",
            )

    def commands(self, n_steps: int, dt: float) -> np.ndarray:
        """``(n_steps, 2, 2)`` commands: batch row 0 turns left (u1 > 0), row 1 right."""
        cmds = np.zeros((n_steps, 2, 2))
        turn_commands(self.pack(), dt, cmds)
        return cmds


@njit(cache=True, error_model="numpy")
def turn_commands(test: np.ndarray, dt: float, out: np.ndarray) -> None:
    """A :meth:`TurnTest.pack` test's commands into ``out`` ``(n_steps, 2, 2)``: row 0 steers
    in to the left (u1 > 0) for the steer duration, row 1 to the right, then both hold;
    both at the drive voltage."""
    for k in range(out.shape[0]):
        steering = test[1] if dt * k < test[2] - 1e-12 else 0.0
        out[k, 0, dyn.STEER_CMD] = steering
        out[k, 1, dyn.STEER_CMD] = -steering
        out[k, 0, dyn.DRIVE_CMD] = test[0]
        out[k, 1, dyn.DRIVE_CMD] = test[0]


@dataclass(frozen=True)
class TurnTestResult:
    """Trajectories (batch rows left, right) and fitted steady turn radii [m]."""

    trajectory: Trajectory
    radius_left: float
    radius_right: float

    @property
    def radius_asymmetry(self) -> float:
        """|R_L - R_R| / mean(R_L, R_R) [-]."""
        return abs(self.radius_left - self.radius_right) / (
            0.5 * (self.radius_left + self.radius_right)
        )


def fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (Kasa) circle through points: centre (xc, yc) and radius [m].

    Solves x^2 + y^2 = 2 xc x + 2 yc y + c linearly; exact for points on a circle. The
    points are centred first for conditioning (compiled: :func:`circle_through`, which a
    turn-test population calls too).
    """
    x = np.ascontiguousarray(x, dtype=float)
    y = np.ascontiguousarray(y, dtype=float)
    if x.size < 3:
        raise ValueError("a circle fit needs at least 3 points")
    xc, yc, r = circle_through(x, y)
    return float(xc), float(yc), float(r)


@njit(cache=True, error_model="numpy")
def circle_through(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """:func:`fit_circle` in compiled code: its centred least-squares problem, solved by
    LAPACK's gelsd as numpy's lstsq does; (xc, yc, r)."""
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my
    a = np.empty((u.size, 3))
    a[:, 0] = 2 * u
    a[:, 1] = 2 * v
    a[:, 2] = 1.0
    sol = np.linalg.lstsq(a, u * u + v * v)[0]
    uc, vc, c = sol[0], sol[1], sol[2]
    return uc + mx, vc + my, math.sqrt(c + uc * uc + vc * vc)


def run_turn_test(
    plant: Plant, test: TurnTest, *, duration: float, initial: np.ndarray
) -> TurnTestResult:
    """Run the left and right turns from the same ``(1, n)`` initial state and fit radii."""
    test.check_duration(duration, plant.dt)
    n_steps = int(round(duration / plant.dt))
    start = np.repeat(np.asarray(initial, dtype=float).reshape(1, -1), 2, axis=0)
    traj = rollout(plant, start, test.commands(n_steps, plant.dt))
    steady = traj.t >= test.fit_start
    x, y = traj.state("x")[steady], traj.state("y")[steady]
    radii = [fit_circle(x[:, b], y[:, b])[2] for b in range(2)]
    return TurnTestResult(trajectory=traj, radius_left=radii[0], radius_right=radii[1])


# --- closed loop ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ClosedLoop:
    """Settings of the closed-loop course (paper sections 3.1-3.2): out to the goal and home."""

    steady_start: float = 5.0  # [s] rms_error_steady counts from here to arrival home
    goal_tolerance: float = 0.3  # [m] goal_reached: the CG came this close to the goal
    home_tolerance: float = 0.3  # [m] returned_home: the CG, having reached the goal, ends this
    # close to the start
    initial_offset: float = 0.0  # [m] start offset drawn (from ``seed``) in a disk this wide
    initial_heading_offset: float = 0.0  # [rad] heading offset drawn uniformly in +-this
    stop_at_collision: bool = True  # the run ends at first contact (False: drive through,
    # counting contacts, as before)

    def __post_init__(self) -> None:
        check_range(self, "steady_start", 0.0, None)
        check_range(self, "goal_tolerance", 0.0, None, low_open=True)
        check_range(self, "home_tolerance", 0.0, None, low_open=True)
        check_range(self, "initial_offset", 0.0, 2.0)
        check_range(self, "initial_heading_offset", 0.0, math.pi)
        if not isinstance(self.stop_at_collision, bool | np.bool_):
            raise ParameterError(
                "stop_at_collision", f"must be true or false (got {self.stop_at_collision!r})"
            )

    def start_offset(self, seed: int) -> tuple[float, float, float]:
        """(dx [m], dy [m], dpsi [rad]) of the start for this seed; zeros when both are 0.

        Its own random stream (not the surface's): the same seed gives the same start
        whatever the surface."""
        if self.initial_offset == 0 and self.initial_heading_offset == 0:
            return 0.0, 0.0, 0.0
        rng = np.random.default_rng([seed, 7])
        dx, dy = uniform_in_disc(rng, self.initial_offset)
        return dx, dy, float(rng.uniform(-1, 1)) * self.initial_heading_offset


def uniform_in_disc(rng: np.random.Generator, radius: float) -> tuple[float, float]:
    """(dx, dy) [m] drawn uniformly over the disc of ``radius`` (two draws of ``rng``: the
    distance as radius sqrt(u), then the direction): a random start's offset."""
    r = radius * math.sqrt(rng.random())
    a = rng.uniform(0.0, 2 * math.pi)
    return r * math.cos(a), r * math.sin(a)


@dataclass(frozen=True)
class ClosedLoopResult:
    """One robot's closed-loop run with its derived signals (all over the K+1 sample times).

    ``error`` is the paper's eq. 14, the distance [m] from the CG to the reference point at the
    same time; ``a_lat`` the body-lateral acceleration [m/s^2] of the CG; ``clearance`` the
    footprint's distance [m] to the nearest obstacle; ``bumper`` the 16 ranges [m].
    """

    run: Trajectory
    reference: Reference
    obstacle_map: ObstacleMap
    error: np.ndarray
    a_lat: np.ndarray
    clearance: np.ndarray
    bumper: np.ndarray
    legs: np.ndarray
    metrics: dict[str, float | int | bool | str]

    @property
    def references(self) -> np.ndarray:
        """``(K+1, B, 6)`` the run's reference samples (a closed loop always records them)."""
        assert self.run.references is not None
        return self.run.references


def outcome_of(metrics: dict[str, Any], collided: bool) -> str:
    """How a finished (finite) run ended, of ``OUTCOMES``."""
    if collided:
        return "collided"
    return "completed" if metrics["returned_home"] else "timed_out"


OUTCOMES = ("completed", "collided", "timed_out", "diverged")
# metrics added after the run identifiers in metrics.csv (columns are only ever appended)
LATE_METRICS = ("first_collision_time", "outcome")


class Diverged(ArithmeticError):
    """A run whose state turned NaN or infinite: ``time`` [s] of the first such state."""

    def __init__(self, time: float) -> None:
        self.time = time
        super().__init__(
            f"the run diverged at t = {time:.2f} s (a state turned NaN or "
            "infinite; smaller sim.dt or more sim.substeps may help)"
        )


def _part(run: Trajectory, end: int, b: int) -> Trajectory:
    """Robot ``b``'s first ``end + 1`` samples (and the commands between them)."""

    def cut(a: np.ndarray | None, n: int) -> np.ndarray | None:
        return None if a is None else a[:n, b : b + 1]

    return Trajectory(
        t=run.t[: end + 1],
        states=run.states[: end + 1, b : b + 1],
        commands=run.commands[:end, b : b + 1],
        state_names=run.state_names,
        references=cut(run.references, end + 1),
        corrections=cut(run.corrections, end),
        steer_demand=cut(run.steer_demand, end),
        estimates=cut(run.estimates, end),
    )


def evaluate_closed_loop(
    run: Trajectory,
    reference: Reference,
    obstacle_map: ObstacleMap,
    robot: RobotParams,
    scenario: ClosedLoop,
    sim_time: float,
    b: int = 0,
) -> ClosedLoopResult:
    """Error, lateral acceleration, sensors, collisions and metrics of robot ``b``, by the one
    compiled evaluation (:func:`ackermann.core.evaluation.evaluate_run`).

    The run ends at the first contact with an obstacle or wall (``scenario.stop_at_collision``):
    the result holds the samples up to and including it, and ``outcome`` says how the run
    ended: ``completed`` (home after the goal), ``collided``, ``timed_out`` (the duration ran
    out first). Raises :class:`Diverged` for a state that is not finite.
    """
    assert run.references is not None, "a closed-loop run records its references"
    if b != 0 or run.batch != 1:
        run, b = _part(run, len(run.t) - 1, b), 0
    finite = np.isfinite(run.states[:, 0]).all(axis=1)
    valid = len(finite) if finite.all() else int(np.argmin(finite))  # samples before any NaN
    course = course_of(obstacle_map)
    window = steady_window(run.t, scenario.steady_start, reference.arrival_time)
    judging = judging_of(
        [robot],
        [(scenario.goal_tolerance, scenario.home_tolerance, scenario.stop_at_collision)],
        [window],
    )
    values = np.empty(len(METRICS))
    traces = np.full((3, len(run.t)), np.nan)
    timing = timing_of(run.t) if len(run.t) > 1 else Timing(np.ones(1), True, 1)
    references = run.references
    assert references is not None
    end = evaluate_run(
        np.ascontiguousarray(run.states),
        np.ascontiguousarray(run.commands),
        np.ascontiguousarray(references[:, 0]),
        valid,
        course,
        judging,
        0,
        timing,
        values,
        traces,
    )
    if end < 0:
        raise Diverged(float(run.t[valid]))
    if end < len(run.t) - 1:  # the run ends at its first contact
        run = _part(run, end, 0)
    poses = np.ascontiguousarray(
        np.column_stack([run.state("x")[:, 0], run.state("y")[:, 0], run.state("psi")[:, 0]])
    )
    rays = np.ascontiguousarray(np.vstack([course.edges, wall_edges(obstacle_map)]))
    fov = math.radians(FIELD_OF_VIEW_DEG)
    bumper = bumper_ranges(
        poses, robot.front_distance, robot.bumper_width, fov, MAX_RANGE, course.circles, rays
    )
    t = run.t
    legs = np.where(
        t < reference.goal_time, "outbound", np.where(t < reference.arrival_time, "return", "home")
    )
    metrics = metrics_of(values, sim_time)
    return ClosedLoopResult(
        run=run,
        reference=reference,
        obstacle_map=obstacle_map,
        error=traces[T_ERROR, : end + 1].copy(),
        a_lat=traces[T_A_LAT, : end + 1].copy(),
        clearance=traces[T_CLEARANCE, : end + 1].copy(),
        bumper=bumper,
        legs=legs,
        metrics=metrics,
    )


def metrics_of(values: np.ndarray, sim_time: float) -> dict[str, float | int | bool | str]:
    """The metrics of ``metrics.csv`` from :func:`~ackermann.core.evaluation.evaluate_run`'s
    values (``METRICS`` order), typed, with ``sim_time`` after ``returned_home`` and the
    ``outcome``."""
    metrics: dict[str, float | int | bool | str] = {}
    for name, value in zip(METRICS, values, strict=True):
        if name == "steer_saturation":
            metrics["sim_time"] = float(sim_time)
        if name in INTEGER_METRICS:
            metrics[name] = int(value)
        elif name in BOOLEAN_METRICS:
            metrics[name] = bool(value == 1.0)
        else:  # (math.nan itself for none, as a float metric always was)
            metrics[name] = math.nan if math.isnan(value) else float(value)
    metrics["outcome"] = outcome_of(metrics, math.isfinite(float(metrics["first_collision_time"])))
    return metrics
