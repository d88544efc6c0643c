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

import numpy as np

from .geometry import ObstacleMap
from .params import ParameterError, RobotParams, check_range
from .planner import Reference
from .plant import Plant
from .rollout import Trajectory, rollout
from .sensors import (
    FIELD_OF_VIEW_DEG,
    MAX_RANGE,
    bumper_ranges,
    count_contacts,
    footprint_clearance,
    pack_obstacles,
    wall_clearance,
    wall_edges,
)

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

    def commands(self, n_steps: int, dt: float) -> np.ndarray:
        """``(n_steps, 2, 2)`` commands: batch row 0 turns left (u1 > 0), row 1 right."""
        cmds = np.zeros((n_steps, 2, 2))
        t = dt * np.arange(n_steps)
        steering = np.where(t < self.steer_duration - 1e-12, self.steer_rate_command, 0.0)
        cmds[:, 0, 0] = steering
        cmds[:, 1, 0] = -steering
        cmds[:, :, 1] = self.drive_voltage
        return cmds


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
    points are centred first for conditioning.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.size < 3:
        raise ValueError("a circle fit needs at least 3 points")
    mx, my = x.mean(), y.mean()
    u, v = x - mx, y - my
    a = np.column_stack([2 * u, 2 * v, np.ones_like(u)])
    sol, *_ = np.linalg.lstsq(a, u * u + v * v, rcond=None)
    uc, vc, c = sol
    return float(uc + mx), float(vc + my), float(math.sqrt(c + uc * uc + vc * vc))


def run_turn_test(
    plant: Plant, test: TurnTest, *, duration: float, initial: np.ndarray
) -> TurnTestResult:
    """Run the left and right turns from the same ``(1, n)`` initial state and fit radii."""
    n_steps = int(round(duration / plant.dt))
    if n_steps * plant.dt <= test.fit_start + 10 * plant.dt:
        raise ValueError(
            f"duration ({duration:g} s) must extend past fit_start ({test.fit_start:g} s)"
        )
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
            raise ParameterError("stop_at_collision", f"must be true or false (got "
                                 f"{self.stop_at_collision!r})")  # fmt: skip

    def start_offset(self, seed: int) -> tuple[float, float, float]:
        """(dx [m], dy [m], dpsi [rad]) of the start for this seed; zeros when both are 0.

        Its own random stream (not the surface's): the same seed gives the same start
        whatever the surface."""
        if self.initial_offset == 0 and self.initial_heading_offset == 0:
            return 0.0, 0.0, 0.0
        rng = np.random.default_rng([seed, 7])
        r = self.initial_offset * math.sqrt(rng.random())
        a = rng.uniform(0.0, 2 * math.pi)
        return r * math.cos(a), r * math.sin(a), float(rng.uniform(-1, 1)) * (
            self.initial_heading_offset)  # fmt: skip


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


def outcome_of(metrics: dict, collided: bool) -> str:
    """How a finished (finite) run ended, of ``OUTCOMES``."""
    if collided:
        return "collided"
    return "completed" if metrics["returned_home"] else "timed_out"


def lateral_acceleration(t: np.ndarray, x: np.ndarray, y: np.ndarray, psi: np.ndarray
                         ) -> np.ndarray:  # fmt: skip
    """Body-lateral component of the CG's acceleration, by second differences of the path."""
    ax = np.gradient(np.gradient(x, t), t)
    ay = np.gradient(np.gradient(y, t), t)
    return -np.sin(psi) * ax + np.cos(psi) * ay


def _oscillation(t: np.ndarray, signal: np.ndarray, window: np.ndarray, span: float = 0.5
                 ) -> float:  # fmt: skip
    """RMS of ``signal`` about its centred ``span``-second moving average, over ``window``:
    the oscillatory part (what shakes the robot), without the manoeuvre's own slow part."""
    n = min(max(1, int(round(span / (t[1] - t[0])))), len(signal))  # a run shorter than span
    kernel = np.ones(n) / n
    smooth = np.convolve(signal, kernel, mode="same")
    return float(np.sqrt(np.mean((signal - smooth)[window] ** 2)))


OUTCOMES = ("completed", "collided", "timed_out", "diverged")
# metrics added after the run identifiers in metrics.csv (columns are only ever appended)
LATE_METRICS = ("first_collision_time", "outcome")


class Diverged(ArithmeticError):
    """A run whose state turned NaN or infinite: ``time`` [s] of the first such state."""

    def __init__(self, time: float) -> None:
        self.time = time
        super().__init__(f"the run diverged at t = {time:.2f} s (a state turned NaN or "
                         "infinite; smaller sim.dt or more sim.substeps may help)")  # fmt: skip


def _clearance(obstacle_map: ObstacleMap, robot: RobotParams, poses: np.ndarray,
               packed: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:  # fmt: skip
    circles, edges, starts = packed
    clearance = footprint_clearance(poses, robot.rear_distance, robot.front_distance,
                                    0.5 * robot.track, circles, edges, starts)  # fmt: skip
    walls = wall_clearance(obstacle_map, poses, robot.rear_distance, robot.front_distance,
                           0.5 * robot.track)  # fmt: skip
    return np.minimum(clearance, walls)


def _part(run: Trajectory, end: int, b: int) -> Trajectory:
    """Robot ``b``'s first ``end + 1`` samples (and the commands between them)."""

    def cut(a: np.ndarray | None, n: int) -> np.ndarray | None:
        return None if a is None else a[:n, b : b + 1]

    return Trajectory(t=run.t[: end + 1], states=run.states[: end + 1, b : b + 1],
                      commands=run.commands[:end, b : b + 1], state_names=run.state_names,
                      references=cut(run.references, end + 1),
                      corrections=cut(run.corrections, end),
                      steer_demand=cut(run.steer_demand, end),
                      estimates=cut(run.estimates, end))  # fmt: skip


def evaluate_closed_loop(run: Trajectory, reference: Reference, obstacle_map: ObstacleMap,
                         robot: RobotParams, scenario: ClosedLoop, sim_time: float, b: int = 0
                         ) -> ClosedLoopResult:  # fmt: skip
    """Error, lateral acceleration, sensors, collisions and metrics of robot ``b``.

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
    poses = np.ascontiguousarray(np.column_stack([run.state("x")[:valid, 0],
                                                  run.state("y")[:valid, 0],
                                                  run.state("psi")[:valid, 0]]))  # fmt: skip
    circles, edges, starts = packed = pack_obstacles(obstacle_map)
    clearance = _clearance(obstacle_map, robot, poses, packed)
    contact = np.flatnonzero(clearance < 0)
    first_contact = float(run.t[contact[0]]) if contact.size else math.nan
    if scenario.stop_at_collision and contact.size:  # the run ends there
        end = int(contact[0])
        run, clearance, poses = _part(run, end, 0), clearance[: end + 1], poses[: end + 1]
    elif valid < len(finite):  # (a run that ended at a contact does not diverge after it)
        raise Diverged(float(run.t[valid]))
    t = run.t
    x, y, psi = poses[:, 0], poses[:, 1], poses[:, 2]
    assert run.references is not None
    ref = run.references[:, b]
    error = np.hypot(x - ref[:, 0], y - ref[:, 1])
    a_lat = lateral_acceleration(t, x, y, psi) if len(t) > 1 else np.zeros(len(t))
    rays = np.ascontiguousarray(np.vstack([edges, wall_edges(obstacle_map)]))
    bumper = bumper_ranges(poses, robot.front_distance, robot.bumper_width,
                           math.radians(FIELD_OF_VIEW_DEG), MAX_RANGE, circles, rays)  # fmt: skip
    legs = np.where(t < reference.goal_time, "outbound",
                    np.where(t < reference.arrival_time, "return", "home"))  # fmt: skip
    steady = (t >= scenario.steady_start) & (t <= reference.arrival_time)
    if not steady.any():
        steady = np.ones_like(t, dtype=bool)
    goal = np.asarray(obstacle_map.goal)
    start = np.asarray(obstacle_map.start)
    reached = bool(np.min(np.hypot(x - goal[0], y - goal[1])) <= scenario.goal_tolerance)
    metrics: dict[str, float | int | bool | str] = {
        "rms_error": float(np.sqrt(np.mean(error**2))),
        "rms_error_steady": float(np.sqrt(np.mean(error[steady] ** 2))),
        "max_error": float(error.max()),
        "mean_error": float(error.mean()),
        "final_error": float(error[-1]),
        "collisions": count_contacts(clearance),
        "min_clearance": float(clearance.min()) if np.isfinite(clearance.min()) else math.inf,
        "goal_reached": reached,
        # home after the goal: a robot that never got there has not returned from it
        "returned_home": reached
        and bool(
            math.hypot(x[-1] - start[0], y[-1] - start[1]) <= scenario.home_tolerance
        ),  # fmt: skip
        "sim_time": float(sim_time),
        "steer_saturation": float(
            np.mean(np.abs(run.commands[:, b, 0]) >= 0.999 * robot.max_steer_rate_command)
        )
        if run.commands.shape[0]
        else 0.0,  # fmt: skip
        "a_lat_rms": float(np.sqrt(np.mean(a_lat[steady] ** 2))),
        "a_lat_oscillation": _oscillation(t, a_lat, steady) if len(t) > 1 else 0.0,
        "first_collision_time": first_contact,
    }
    metrics["outcome"] = outcome_of(metrics, math.isfinite(first_contact))
    return ClosedLoopResult(run=run, reference=reference, obstacle_map=obstacle_map, error=error,
                            a_lat=a_lat, clearance=clearance, bumper=bumper, legs=legs,
                            metrics=metrics)  # fmt: skip
