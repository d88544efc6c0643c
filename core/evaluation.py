"""How a closed-loop run is judged: the metrics of ``metrics.csv`` and the per-sample signals
behind them, in one compiled evaluation that a single run
(:func:`ackermann.core.scenarios.evaluate_closed_loop`) and a population
(:func:`ackermann.core.population.run_population`) both call.

:func:`evaluate_run` reads one robot's states and commands, its reference, the course
(:class:`Course`: goal, start, walls and obstacles), what the robot is judged by
(:class:`Judging`, stacked over a batch: footprint, tolerances, steady window, steering
limit) and the sample times (:class:`Timing`), and writes the ``METRICS`` in their order.
The run ends at the first contact with an obstacle or wall when the scenario stops there;
a state that turns NaN or infinite before any contact ends it makes the run diverged.

A metric is added here once: a name in ``METRICS`` (metrics.csv appends its column), its
formula in :func:`evaluate_run`, its reference formula in ``tests/reference_evaluation.py``
(the plain numpy twin the tests hold the compiled one to).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from . import dynamics as dyn
from .contact import footprint_clearance, pack_obstacles
from .geometry import ObstacleMap
from .params import RobotParams

# the metric columns of metrics.csv in their order, but for sim_time (the caller's wall time,
# written after returned_home) and outcome (from returned_home and first_collision_time)
METRICS = (
    "rms_error",
    "rms_error_steady",
    "max_error",
    "mean_error",
    "final_error",
    "collisions",
    "min_clearance",
    "goal_reached",
    "returned_home",
    "steer_saturation",
    "a_lat_rms",
    "a_lat_oscillation",
    "first_collision_time",
)
(
    M_RMS,
    M_RMS_STEADY,
    M_MAX,
    M_MEAN,
    M_FINAL,
    M_COLLISIONS,
    M_CLEARANCE,
    M_GOAL,
    M_HOME,
    M_SATURATION,
    M_A_LAT_RMS,
    M_A_LAT_OSCILLATION,
    M_FIRST_CONTACT,
) = range(len(METRICS))
INTEGER_METRICS = ("collisions",)
BOOLEAN_METRICS = ("goal_reached", "returned_home")
OSCILLATION_SPAN = 0.5  # [s] the centred moving average a_lat_oscillation is measured about
# rows of the traces array evaluate_run fills for a single run
T_ERROR, T_A_LAT, T_CLEARANCE = range(3)


class Course(NamedTuple):
    """The map as the evaluation reads it (:func:`course_of`)."""

    goal: np.ndarray  # (2,) [m]
    start: np.ndarray  # (2,) [m]
    bounds: np.ndarray  # (4,) x0, y0, x1, y1 of the arena walls [m]; NaN: no walls
    circles: np.ndarray  # (nc, 3) x, y, r
    edges: np.ndarray  # (ne, 4) polygon edges x1, y1, x2, y2
    starts: np.ndarray  # (np + 1,) each polygon's first edge


def course_of(m: ObstacleMap) -> Course:
    """The :class:`Course` of map ``m``."""
    circles, edges, starts = pack_obstacles(m)
    bounds = np.array(m.bounds if m.bounds is not None else (np.nan,) * 4, dtype=float)
    return Course(
        np.asarray(m.goal, dtype=float),
        np.asarray(m.start, dtype=float),
        bounds,
        circles,
        edges,
        starts,
    )


class Judging(NamedTuple):
    """What each robot of a batch is judged by, one row per robot (:func:`judging_of`)."""

    footprint: np.ndarray  # (B, 3) rear, front, half width [m]
    tolerances: np.ndarray  # (B, 3) goal, home [m], stop at collision (1 or 0)
    window: np.ndarray  # (B, 2) int64: first and last sample of the steady window; (1, 0): none
    max_cmd: np.ndarray  # (B,) [rad/s] the steering command's limit (saturation)


def steady_window(t: np.ndarray, steady_start: float, arrival_time: float) -> tuple[int, int]:
    """First and last sample with steady_start <= t <= arrival_time; (1, 0) if there is none
    (the evaluation then uses every sample)."""
    window = np.flatnonzero((t >= steady_start) & (t <= arrival_time))
    return (int(window[0]), int(window[-1])) if window.size else (1, 0)


def judging_of(
    robots: list[RobotParams],
    tolerances: list[tuple[float, float, bool]],
    windows: list[tuple[int, int]],
) -> Judging:
    """The :class:`Judging` of a batch: each robot, its (goal tolerance, home tolerance, stop at
    collision) and its :func:`steady_window`."""
    return Judging(
        np.array([(r.rear_distance, r.front_distance, 0.5 * r.track) for r in robots]),
        np.array([(g, h, float(stop)) for g, h, stop in tolerances], dtype=float),
        np.array(windows, dtype=np.int64).reshape(-1, 2),
        np.array([r.max_steer_rate_command for r in robots], dtype=float),
    )


class Timing(NamedTuple):
    """The sample times as the evaluation reads them (:func:`timing_of`)."""

    dx: np.ndarray  # (K,) [s] the spacings of t
    uniform: bool  # all spacings equal (numpy's gradient then uses the first)
    n_avg: int  # samples of the OSCILLATION_SPAN moving average


def timing_of(t: np.ndarray) -> Timing:
    """The :class:`Timing` of sample times ``t`` (K+1 >= 2 of them)."""
    dx = np.diff(t)
    n_avg = min(max(1, int(round(OSCILLATION_SPAN / (t[1] - t[0])))), len(t))
    return Timing(np.ascontiguousarray(dx), bool((dx == dx[0]).all()), n_avg)


@njit(cache=True, error_model="numpy")
def gradient(f: np.ndarray, dx: np.ndarray, uniform: bool, out: np.ndarray) -> None:
    """``np.gradient(f, t)`` (edge order 1) into ``out``: numpy's formulas, in its order;
    ``dx`` the spacings of t (numpy uses the scalar ``dx[0]`` where they are all equal)."""
    n = f.shape[0]
    if uniform:
        h = dx[0]
        for i in range(1, n - 1):
            out[i] = (f[i + 1] - f[i - 1]) / (2.0 * h)
        out[0] = (f[1] - f[0]) / h
        out[n - 1] = (f[n - 1] - f[n - 2]) / h
        return
    for i in range(1, n - 1):
        dx1, dx2 = dx[i - 1], dx[i]
        a = -dx2 / (dx1 * (dx1 + dx2))
        b = (dx2 - dx1) / (dx1 * dx2)
        c = dx1 / (dx2 * (dx1 + dx2))
        out[i] = a * f[i - 1] + b * f[i] + c * f[i + 1]
    out[0] = (f[1] - f[0]) / dx[0]
    out[n - 1] = (f[n - 1] - f[n - 2]) / dx[n - 2]


@njit(cache=True, error_model="numpy")
def clearance_of(poses: np.ndarray, footprint: np.ndarray, course: Course) -> np.ndarray:
    """``(K,)`` [m] the footprint's least distance to the obstacles and the arena walls at
    each pose (x, y, psi); negative in overlap."""
    rear, front, half = footprint[0], footprint[1], footprint[2]
    clearance = footprint_clearance(
        poses, rear, front, half, course.circles, course.edges, course.starts
    )
    if not math.isnan(course.bounds[0]):
        lower_to_walls(poses, rear, front, half, course.bounds, clearance)
    return clearance


@njit(cache=True, error_model="numpy", nogil=True)
def lower_to_walls(
    poses: np.ndarray,
    rear: float,
    front: float,
    half: float,
    bounds: np.ndarray,
    clearance: np.ndarray,
) -> None:
    """``clearance[k]`` lowered to the footprint's distance inside the arena walls ``bounds``
    (x0, y0, x1, y1) at pose k: its corners' least distance to them (negative outside)."""
    bx = (-rear, front, front, -rear)
    by = (-half, -half, half, half)
    for k in range(poses.shape[0]):
        c = math.cos(poses[k, 2])
        s = math.sin(poses[k, 2])
        wall = np.inf
        for q in range(4):
            wx = poses[k, 0] + c * bx[q] - s * by[q]
            wy = poses[k, 1] + s * bx[q] + c * by[q]
            inside = min(min(wx - bounds[0], bounds[2] - wx), min(wy - bounds[1], bounds[3] - wy))
            wall = min(wall, inside)
        clearance[k] = min(clearance[k], wall)


@njit(cache=True, error_model="numpy")
def evaluate_run(
    states: np.ndarray,
    commands: np.ndarray,
    ref: np.ndarray,
    valid: int,
    course: Course,
    judging: Judging,
    b: int,
    timing: Timing,
    out: np.ndarray,
    traces: np.ndarray,
) -> int:
    """The ``METRICS`` of one robot's run into ``out``, judged by row ``b`` of ``judging``.

    Args:
        states: ``(K+1, 1, n)`` the run's states; those from sample ``valid`` on are not
            finite (``valid`` = K+1: all are).
        commands: ``(K, 1, 2)`` the commands between them.
        ref: ``(K+1, 6)`` its reference.
        traces: ``(3, K+1)`` filled with the error, lateral acceleration and clearance of
            each sample the run keeps (``T_*`` rows), or ``(3, 0)``: not recorded.
    Returns:
        The index of the run's last sample (its first contact where the run ends there), or
        -1 when a state turns non-finite before any contact ends the run.
    """
    n1 = valid
    poses = np.empty((n1, 3))
    for k in range(n1):
        poses[k, 0] = states[k, 0, dyn.X]
        poses[k, 1] = states[k, 0, dyn.Y]
        poses[k, 2] = states[k, 0, dyn.PSI]
    clearance = clearance_of(poses, judging.footprint[b], course)
    first_contact = -1
    for k in range(n1):
        if clearance[k] < 0:
            first_contact = k
            break
    dx = timing.dx
    out[M_FIRST_CONTACT] = first_contact * dx[0] if first_contact >= 0 else np.nan  # t = k dt
    tolerances = judging.tolerances[b]
    if first_contact >= 0 and tolerances[2] > 0.0:  # the run ends at first contact
        n1 = first_contact + 1
    elif valid < states.shape[0]:
        return -1  # diverged, with no contact to end the run before
    x = np.empty(n1)
    y = np.empty(n1)
    for k in range(n1):
        x[k] = poses[k, 0]
        y[k] = poses[k, 1]
    i0, i1 = judging.window[b, 0], judging.window[b, 1]
    lo, hi = (i0, min(i1, n1 - 1)) if i0 <= min(i1, n1 - 1) else (0, n1 - 1)
    record = traces.shape[1] > 0
    # tracking error (paper eq. 14)
    sum2 = 0.0
    sum1 = 0.0
    steady2 = 0.0
    worst = -np.inf
    nearest_goal = np.inf
    goal, start = course.goal, course.start
    e = 0.0
    for k in range(n1):
        e = math.hypot(x[k] - ref[k, 0], y[k] - ref[k, 1])
        if record:
            traces[T_ERROR, k] = e
            traces[T_CLEARANCE, k] = clearance[k]
        sum2 += e * e
        sum1 += e
        worst = max(worst, e)
        if lo <= k <= hi:
            steady2 += e * e
        nearest_goal = min(nearest_goal, math.hypot(x[k] - goal[0], y[k] - goal[1]))
    n_steady = hi - lo + 1
    out[M_RMS] = math.sqrt(sum2 / n1)
    out[M_RMS_STEADY] = math.sqrt(steady2 / n_steady)
    out[M_MAX] = worst
    out[M_MEAN] = sum1 / n1
    out[M_FINAL] = e
    # collisions are entries into overlap
    hits = 0
    least = np.inf
    for k in range(n1):
        if clearance[k] < 0 and (k == 0 or not clearance[k - 1] < 0):
            hits += 1
        least = min(least, clearance[k])
    out[M_COLLISIONS] = hits
    out[M_CLEARANCE] = least if math.isfinite(least) else np.inf
    out[M_GOAL] = 1.0 if nearest_goal <= tolerances[0] else 0.0
    home = math.hypot(x[n1 - 1] - start[0], y[n1 - 1] - start[1]) <= tolerances[1]
    out[M_HOME] = 1.0 if home and out[M_GOAL] == 1.0 else 0.0  # home after the goal
    saturated = 0
    n_cmd = min(commands.shape[0], n1 - 1)
    max_cmd = judging.max_cmd[b]
    for k in range(n_cmd):
        if abs(commands[k, 0, dyn.STEER_CMD]) >= 0.999 * max_cmd:
            saturated += 1
    out[M_SATURATION] = saturated / n_cmd if n_cmd > 0 else 0.0
    # lateral acceleration: second differences of the path in the body frame
    v = np.empty(n1)
    ax = np.empty(n1)
    ay = np.empty(n1)
    if n1 >= 2:
        gradient(x, dx, timing.uniform, v)
        gradient(v, dx, timing.uniform, ax)
        gradient(y, dx, timing.uniform, v)
        gradient(v, dx, timing.uniform, ay)
    a_lat = np.zeros(n1)
    if n1 >= 2:
        for k in range(n1):
            a_lat[k] = -math.sin(poses[k, 2]) * ax[k] + math.cos(poses[k, 2]) * ay[k]
    if record:
        for k in range(n1):
            traces[T_A_LAT, k] = a_lat[k]
    rms = 0.0
    wobble = 0.0
    n_win = min(timing.n_avg, n1)  # a run ended early: its own length bounds the window
    w = 1.0 / n_win
    left = n_win // 2
    for k in range(lo, hi + 1):
        rms += a_lat[k] * a_lat[k]
        smooth = 0.0  # np.convolve(a_lat, ones(n)/n, "same") at k
        for m in range(max(0, k - left), min(n1, k - left + n_win)):
            smooth += a_lat[m] * w
        wobble += (a_lat[k] - smooth) ** 2
    out[M_A_LAT_RMS] = math.sqrt(rms / n_steady)
    out[M_A_LAT_OSCILLATION] = math.sqrt(wobble / n_steady)
    return n1 - 1
