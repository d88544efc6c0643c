"""Reference trajectory: potential-field path out to the goal and back, made feasible.

1. **Field and path** (``potential_field``, ``potential_field_path``): the attractive
   potential is the travel cost to the target, computed by Dijkstra on a 5 cm grid, where a
   step of length ds costs ds (1 + k_rep (1/d' - 1/d0)) inside the influence distance d0 of an
   obstacle (d' = distance beyond the clearance; cells within the clearance are walls). A
   travel cost has a single minimum, at the target, so the descent cannot be caught in a local
   minimum: this is the escape from local minima, by construction (a navigation function),
   and a target that cannot be reached is reported with the reachable point nearest to it.
   The grid path is then pulled taut (line-of-sight shortcuts that keep the clearance).
2. **Course**: outbound path start -> goal, a Dubins turn-around of radius ``turn_radius``
   from the goal onto the return path, and the return path goal -> start.
3. **Smoothing**: arc-length resampling and Gaussian smoothing of x(s), y(s), widened until
   the curvature is within ``max_curvature``; then a check that the clearance still holds.
4. **Timing**: speed v(s) = min(v_max, sqrt(a_lat/|kappa|)), with forward/backward passes for
   the acceleration limit, starting at the robot's initial speed and stopping at home. x, y
   and their first and second time derivatives come from one cubic spline of the course.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .geometry import MapError, ObstacleMap
from .params import GRAVITY, ParameterError, check_range

if TYPE_CHECKING:  # scipy loads inside the functions that use it
    from scipy.interpolate import CubicSpline

MAX_GRID_CELLS = 4e6  # ~ 100 m x 100 m at 5 cm
# [m/s^2] the least acceleration limit a reference is planned with (the planner's keys, and a
# traction-aware reference's share of the adhesion): below it the course would take days and
# its timing leaves floating point (1e-3 m/s^2 takes ~5 min to reach 0.3 m/s)
MIN_ACCELERATION = 1e-3
MAX_ACCELERATION = 100.0  # [m/s^2] ten g: beyond any tyre
MAX_EASE = 1e6  # [s] the longest final easing to rest the timing tries


@dataclass(frozen=True)
class PlannerParams:
    """Potential field, smoothing and speed-profile settings."""

    clearance: float = 0.35  # [m] least distance from the path to any obstacle
    influence: float = 0.6  # d0 [m] beyond the clearance: repulsion acts inside it
    repulsion: float = 0.25  # k_rep [-] relative weight of the repulsive field
    grid: float = 0.05  # [m] cell size of the navigation potential
    turn_radius: float = 1.0  # [m] of the Dubins turn-around at the goal
    smoothing: float = 0.25  # [m] initial Gaussian smoothing width of the path
    max_curvature: float = 1.6  # [1/m] reference curvature limit (steering 22 deg)
    max_speed: float = 1.0  # [m/s] peak reference speed (paper Fig. 10c: ~1 m/s)
    max_lateral_acceleration: float = 0.5  # [m/s^2]
    max_acceleration: float = 0.4  # [m/s^2] tangential, speeding up and slowing down
    start_speed: float = 0.5  # [m/s] reference speed at t = 0 (Table 4: V_x0)
    friction_share: float = 0.5  # traction-aware (controller.traction_aware): share of the
    # adhesion mu g the reference may use, laterally and, on the driven axle, tangentially
    max_jerk: float | None = 5.0  # [m/s^3] bound on |d/dt of the reference's acceleration|
    # (None: no bound, the acceleration steps as it did before)

    def __post_init__(self) -> None:
        for key in ("repulsion", "max_curvature", "max_speed"):
            check_range(self, key, 0.0, None, low_open=True)
        # lengths of an indoor course: the grid's extent (and the smoothing's cost) grow with
        # them
        for key in ("clearance", "influence", "smoothing"):
            check_range(self, key, 0.0, 10.0, low_open=True)
        check_range(self, "turn_radius", 0.01, 100.0)
        check_range(self, "grid", 0.001, None)
        for key in ("max_lateral_acceleration", "max_acceleration"):
            check_range(self, key, MIN_ACCELERATION, MAX_ACCELERATION)
        check_range(self, "max_jerk", 0.0, None, low_open=True, optional=True)
        check_range(self, "start_speed", 0.0, None)
        check_range(self, "friction_share", 0.0, 1.0, low_open=True)
        if self.grid > 0.5 * self.clearance:
            raise ParameterError(
                "grid", f"must be at most clearance / 2 ({0.5 * self.clearance:g} m)"
            )


@dataclass(frozen=True)
class Traction:
    """What a traction-aware reference knows of the ground and the robot: ``grip`` = mu g
    [m/s^2] and ``drive_load``, the share of the weight on the driven (rear) axle (lf / l)."""

    grip: float
    drive_load: float

    def limits(self, p: PlannerParams) -> tuple[float, float]:
        """(lateral, tangential) acceleration limits [m/s^2]: the planner's own, lowered to
        ``friction_share`` of the adhesion (tangentially, of the driven axle's)."""
        share = p.friction_share * self.grip
        return (
            min(p.max_lateral_acceleration, share),
            min(p.max_acceleration, share * self.drive_load),
        )

    def check(self, p: PlannerParams) -> None:
        """ParameterError (``friction``) where the limits fall below ``MIN_ACCELERATION``: a
        ground too slippery to plan a course on within floating point."""
        least = min(self.limits(p))
        if not least >= MIN_ACCELERATION:
            raise ParameterError(
                "friction",
                f"= {self.grip / GRAVITY:.3g} leaves the "
                f"traction-aware reference {least:.3g} m/s^2 of acceleration "
                f"(planner.friction_share of mu g; at least {MIN_ACCELERATION:g}"
                "): raise friction or planner.friction_share, or set "
                "controller.traction_aware=false",
            )


@dataclass(frozen=True)
class Reference:
    """A time-parametrized reference sampled at the control times.

    Attributes:
        t: ``(K,)`` [s].
        values: ``(K, 6)``: x, y [m], dx, dy [m/s], ddx, ddy [m/s^2].
        path: ``(N, 2)`` smoothed path [m]; ``s`` its arc length ``(N,)``.
        arrival_time: [s] when the reference reaches home (after it, it rests there).
        goal_time: [s] when the reference is nearest the goal.
    """

    t: np.ndarray
    values: np.ndarray
    path: np.ndarray
    s: np.ndarray
    arrival_time: float
    goal_time: float

    COLUMNS = ("x_ref", "y_ref", "dx_ref", "dy_ref", "ddx_ref", "ddy_ref")


def field_cap(p: PlannerParams) -> float:
    """[m] the distance beyond which the planner's checks read any larger one as the same."""
    return p.clearance + p.influence + 3 * p.grid


def potential_field(
    m: ObstacleMap, target: tuple[float, float], p: PlannerParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Navigation potential on a grid: (xs, ys, potential (ny, nx), distance to obstacles).

    The potential of a cell is the least cost of travel from it to ``target``, where a step of
    length ds costs ds (1 + k_rep (1/d' - 1/d0)) with d' the free distance beyond the clearance
    (repulsion, inside the influence distance d0) and cells within the clearance are walls.
    Being a travel cost, it has a single minimum, at the target: the descent cannot be caught
    in a local minimum (Dijkstra on the 8-connected grid computes it).
    """
    from scipy.sparse import coo_matrix  # noqa: PLC0415 (scipy: heavy)
    from scipy.sparse.csgraph import dijkstra  # noqa: PLC0415 (scipy: heavy)

    pts = [np.asarray(m.start), np.asarray(m.goal)]
    pts += [ob.outline for ob in m.obstacles]
    allp = np.vstack([np.atleast_2d(q) for q in pts])
    lo = allp.min(axis=0) - (p.clearance + p.influence + p.turn_radius + 1.0)
    hi = allp.max(axis=0) + (p.clearance + p.influence + p.turn_radius + 1.0)
    if m.bounds is not None:  # the walls bound the search
        lo = np.array(m.bounds[:2]) - p.grid
        hi = np.array(m.bounds[2:]) + p.grid
    h = p.grid
    cells = float(hi[0] - lo[0]) / h * (float(hi[1] - lo[1]) / h)  # (Python floats: inf, no
    # overflow warning, for a map far out)
    if cells > MAX_GRID_CELLS:
        raise MapError(
            f"map {m.name}: {(hi - lo)[0]:.0f} x {(hi - lo)[1]:.0f} m needs "
            f"{cells:.2g} grid cells at grid = {h:g} m (at most {MAX_GRID_CELLS:.0g}); "
            "raise planner.grid or add bounds"
        )
    xs = np.arange(lo[0], hi[0] + h, h)
    ys = np.arange(lo[1], hi[1] + h, h)
    gx, gy = np.meshgrid(xs, ys)
    # exact up to where it matters (the weights are 1 beyond clearance + influence; the
    # path's line-of-sight test interpolates it at clearance + grid, within a cell's
    # diagonal of the values it reads), capped beyond: each obstacle visits its neighbourhood
    dist = m.distance_grid(xs, ys, cap=field_cap(p))
    free = dist - p.clearance
    weight = 1.0 + p.repulsion * np.clip(1.0 / np.maximum(free, 1e-3) - 1.0 / p.influence, 0, None)
    ny, nx = gx.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, costs = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        jlo, jhi = max(0, -dx), nx - max(0, dx)
        a = idx[0 : ny - dy, jlo:jhi].ravel()
        b = idx[dy:ny, jlo + dx : jhi + dx].ravel()
        ok = (free.ravel()[a] > 0) & (free.ravel()[b] > 0)
        c = h * math.hypot(dx, dy) * 0.5 * (weight.ravel()[a] + weight.ravel()[b])
        rows.append(a[ok])
        cols.append(b[ok])
        costs.append(c[ok])
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(costs)
    graph = coo_matrix(
        (np.concatenate([w, w]), (np.concatenate([r, c]), np.concatenate([c, r]))),
        shape=(nx * ny, nx * ny),
    ).tocsr()
    tj = int(round((target[0] - xs[0]) / h))
    ti = int(round((target[1] - ys[0]) / h))
    potential = dijkstra(graph, indices=int(idx[ti, tj])).reshape(ny, nx)
    return xs, ys, potential, dist


def potential_field_path(
    m: ObstacleMap,
    start: tuple[float, float],
    target: tuple[float, float],
    p: PlannerParams,
    *,
    leg: str,
) -> np.ndarray:
    """Path ``(n, 2)`` from ``start`` to ``target``: steepest descent of the navigation
    potential (cell to lowest neighbour), ending exactly at the two points."""
    xs, ys, pot, dist = potential_field(m, target, p)
    h = p.grid
    ny, nx = pot.shape
    j = int(round((start[0] - xs[0]) / h))
    i = int(round((start[1] - ys[0]) / h))
    if not np.isfinite(pot[i, j]):
        # where the search from the target stopped: its reachable cell nearest the start
        ii, jj = np.nonzero(np.isfinite(pot))
        k = int(np.argmin((xs[jj] - start[0]) ** 2 + (ys[ii] - start[1]) ** 2))
        raise MapError(
            f"map {m.name}: the planner cannot reach the {leg} target "
            f"({target[0]:.2f}, {target[1]:.2f}) from ({start[0]:.2f}, {start[1]:.2f}): "
            f"no passage with {p.clearance:g} m clearance; stuck at "
            f"({xs[jj[k]]:.2f}, {ys[ii[k]]:.2f})"
        )
    cells = [(i, j)]
    while pot[i, j] > 0:
        best = (pot[i, j], i, j)
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if 0 <= a < ny and 0 <= b < nx and pot[a, b] < best[0]:
                    best = (pot[a, b], a, b)
        if best[1:] == (i, j):
            break
        i, j = best[1], best[2]
        cells.append((i, j))
    path = np.array([[xs[b], ys[a]] for a, b in cells])
    path[0] = start
    path[-1] = target
    taut = shortcut(path, _grid_lookup(xs, ys, dist), p.clearance + p.grid)
    return _resample(taut, 0.5 * h)


def _grid_lookup(
    xs: np.ndarray, ys: np.ndarray, values: np.ndarray
) -> Callable[[np.ndarray], np.ndarray]:
    """Bilinear interpolation of a grid field at points ``(n, 2)``."""
    from scipy.interpolate import RegularGridInterpolator  # noqa: PLC0415 (scipy: heavy)

    f = RegularGridInterpolator((ys, xs), values, bounds_error=False, fill_value=np.inf)
    return lambda pts: f(np.asarray(pts)[:, ::-1])


def shortcut(
    path: np.ndarray, distance: Callable[[np.ndarray], np.ndarray], clearance: float
) -> np.ndarray:
    """Pull the grid path taut: join each kept point to the farthest later point whose
    straight segment keeps ``clearance`` from obstacles (``distance(points)``); removes the
    grid's 45-degree staircase."""

    def visible(i: int, j: int) -> bool:
        seg = path[j] - path[i]
        k = max(2, int(np.linalg.norm(seg) / 0.02))
        pts = path[i] + np.linspace(0.0, 1.0, k)[:, None] * seg
        return bool(np.all(distance(pts) >= clearance))

    out = [path[0]]
    i, n = 0, len(path)
    while i < n - 1:
        j = i + 1  # walk forward while the straight segment stays clear (grid paths are
        step = 1  # locally visible, so this visits each span once), doubling the stride
        while j < n - 1:
            nxt = min(j + step, n - 1)
            if visible(i, nxt):
                j, step = nxt, step * 2
            elif step > 1:
                step = 1
            else:
                break
        out.append(path[j])
        i = j
    return np.array(out)


# --- Dubins turn-around -----------------------------------------------------------------------


def _mod2pi(a: float) -> float:
    return a % (2 * math.pi)


def dubins_words(
    start: tuple[float, float, float], end: tuple[float, float, float], radius: float
) -> list[tuple[str, tuple[float, float, float]]]:
    """All feasible Dubins words from pose ``start`` to ``end`` (x, y, heading), with segment
    lengths in units of ``radius`` (angles for turns). Shortest first."""
    dx, dy = end[0] - start[0], end[1] - start[1]
    d = math.hypot(dx, dy) / radius
    th = _mod2pi(math.atan2(dy, dx))
    a, b = _mod2pi(start[2] - th), _mod2pi(end[2] - th)
    sa, ca, sb, cb = math.sin(a), math.cos(a), math.sin(b), math.cos(b)
    c_ab = math.cos(a - b)
    words = []
    tmp = 2 + d * d - 2 * c_ab + 2 * d * (sa - sb)
    if tmp >= 0:
        phi = math.atan2(cb - ca, d + sa - sb)
        words.append(("LSL", (_mod2pi(-a + phi), math.sqrt(tmp), _mod2pi(b - phi))))
    tmp = 2 + d * d - 2 * c_ab + 2 * d * (sb - sa)
    if tmp >= 0:
        phi = math.atan2(ca - cb, d - sa + sb)
        words.append(("RSR", (_mod2pi(a - phi), math.sqrt(tmp), _mod2pi(-b + phi))))
    tmp = -2 + d * d + 2 * c_ab + 2 * d * (sa + sb)
    if tmp >= 0:
        pl = math.sqrt(tmp)
        phi = math.atan2(-ca - cb, d + sa + sb) - math.atan2(-2.0, pl)
        words.append(("LSR", (_mod2pi(-a + phi), pl, _mod2pi(-_mod2pi(b) + phi))))
    tmp = -2 + d * d + 2 * c_ab - 2 * d * (sa + sb)
    if tmp >= 0:
        pl = math.sqrt(tmp)
        phi = math.atan2(ca + cb, d - sa - sb) - math.atan2(2.0, pl)
        words.append(("RSL", (_mod2pi(a - phi), pl, _mod2pi(b - phi))))
    tmp = (6 - d * d + 2 * c_ab + 2 * d * (sa - sb)) / 8
    if abs(tmp) <= 1:
        pl = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(a - math.atan2(ca - cb, d - sa + sb) + pl / 2)
        words.append(("RLR", (t, pl, _mod2pi(a - b - t + pl))))
    tmp = (6 - d * d + 2 * c_ab + 2 * d * (sb - sa)) / 8
    if abs(tmp) <= 1:
        pl = _mod2pi(2 * math.pi - math.acos(tmp))
        t = _mod2pi(-a - math.atan2(ca - cb, d + sa - sb) + pl / 2)
        words.append(("LRL", (t, pl, _mod2pi(_mod2pi(b) - a - t + pl))))
    return sorted(words, key=lambda w: sum(w[1]))


def sample_dubins(
    start: tuple[float, float, float],
    word: str,
    lengths: tuple[float, float, float],
    radius: float,
    step: float,
) -> np.ndarray:
    """Points ``(n, 3)`` (x, y, heading) along a Dubins word, every ``step`` metres."""
    x, y, h = start
    out = [(x, y, h)]
    for kind, length in zip(word, lengths, strict=True):
        seg = length * radius
        n = max(1, int(math.ceil(seg / step)))
        ds = seg / n
        for _ in range(n):
            if kind == "S":
                x += ds * math.cos(h)
                y += ds * math.sin(h)
            else:
                turn = 1.0 if kind == "L" else -1.0
                dh = turn * ds / radius
                x += radius * turn * (math.sin(h + dh) - math.sin(h))
                y += -radius * turn * (math.cos(h + dh) - math.cos(h))
                h += dh
            out.append((x, y, h))
    return np.array(out)


# --- course, smoothing, timing ----------------------------------------------------------------


def _resample(points: np.ndarray, ds: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    points = points[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    n = max(int(math.ceil(s[-1] / ds)), 2)
    grid = np.linspace(0.0, s[-1], n + 1)
    return np.column_stack([np.interp(grid, s, points[:, 0]), np.interp(grid, s, points[:, 1])])


def _gaussian_smooth(points: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing with the end points held (odd reflection about each end)."""
    from scipy.ndimage import gaussian_filter1d  # noqa: PLC0415 (scipy: heavy)

    if sigma_samples < 1e-3:  # narrower than a sample: its weights beside the centre are 0
        return points.copy()
    # (four times wider than the course, it is a line already; the cost grows with the width)
    sigma_samples = min(sigma_samples, 4.0 * len(points))
    pad = int(4 * sigma_samples) + 1
    pad = min(pad, len(points) - 1)
    head = 2 * points[0] - points[1 : pad + 1][::-1]
    tail = 2 * points[-1] - points[-pad - 1 : -1][::-1]
    ext = np.vstack([head, points, tail])
    sm = gaussian_filter1d(ext, sigma_samples, axis=0, mode="nearest")
    return sm[pad : pad + len(points)]


def course_spline(points: np.ndarray, ds: float) -> CubicSpline:
    """Cubic spline through a path resampled every ``ds``, parametrized by s = ds * index:
    the reference's positions and derivatives all come from it."""
    from scipy.interpolate import CubicSpline  # noqa: PLC0415 (scipy: heavy)

    return CubicSpline(ds * np.arange(len(points)), points, axis=0)


def curvature(points: np.ndarray, ds: float) -> np.ndarray:
    """Signed curvature [1/m] at the samples of the course's cubic spline."""
    spline = course_spline(points, ds)
    s = ds * np.arange(len(points))
    d1, d2 = spline(s, 1), spline(s, 2)
    num = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    return num / np.maximum(np.linalg.norm(d1, axis=1) ** 3, 1e-12)


def _heading(path: np.ndarray, at_end: bool, span: float = 0.3) -> float:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.cumsum(seg)
    if at_end:
        i = int(np.searchsorted(s, s[-1] - span))
        v = path[-1] - path[min(i, len(path) - 2)]
    else:
        i = int(np.searchsorted(s, span))
        v = path[min(i + 1, len(path) - 1)] - path[0]
    return math.atan2(v[1], v[0])


def _trim(path: np.ndarray, length: float, from_end: bool) -> np.ndarray:
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if from_end:
        return path[s <= s[-1] - length]
    return path[s >= length]


def plan_course(m: ObstacleMap, p: PlannerParams, ds: float = 0.01) -> tuple[np.ndarray, int]:
    """Smoothed course ``(N, 2)`` start -> goal -> start, resampled every ``ds``, and the
    index of the sample nearest the goal."""
    out_path = potential_field_path(m, m.start, m.goal, p, leg="outbound")
    back_path = potential_field_path(m, m.goal, m.start, p, leg="return")
    turn = None
    # the turn-around starts at the goal on the arrival heading and joins the return path
    pose_a = (m.goal[0], m.goal[1], _heading(out_path, at_end=True))
    for trim in (1.0, 1.5, 2.0, 0.6, 3.0):
        b = _trim(back_path, trim, from_end=False)
        if len(b) < 2:
            continue
        pose_b = (b[0, 0], b[0, 1], _heading(b, at_end=False))
        for word, lengths in dubins_words(pose_a, pose_b, p.turn_radius):
            pts = sample_dubins(pose_a, word, lengths, p.turn_radius, ds)[:, :2]
            if np.min(m.signed_distance(pts, cap=field_cap(p))) > p.clearance:
                turn = (out_path, pts, b)
                break
        if turn:
            break
    if turn is None:
        raise MapError(
            f"map {m.name}: no room for a turn-around of radius {p.turn_radius:g} m "
            f"with {p.clearance:g} m clearance near the goal {m.goal}"
        )
    a, pts, b = turn
    course = _resample(np.vstack([a, pts[1:], b[1:]]), ds)
    sigma = p.smoothing / ds
    for _ in range(12):
        smooth = _gaussian_smooth(course, sigma)
        smooth = _resample(smooth, ds)
        kappa = curvature(smooth, ds)
        if np.max(np.abs(kappa)) <= p.max_curvature:
            break
        sigma *= 1.4
    else:
        raise MapError(
            f"map {m.name}: cannot smooth the course below curvature {p.max_curvature:g} 1/m"
        )
    clearance = m.signed_distance(smooth, cap=field_cap(p))  # (only a value below it counts)
    if np.min(clearance) < 0.8 * p.clearance:
        i = int(np.argmin(clearance))
        raise MapError(
            f"map {m.name}: the smoothed course passes {clearance[i]:.2f} m from an "
            f"obstacle at ({smooth[i, 0]:.2f}, {smooth[i, 1]:.2f}); "
            f"needs {0.8 * p.clearance:.2f} m"
        )
    goal_index = int(np.argmin(np.linalg.norm(smooth - np.asarray(m.goal), axis=1)))
    return smooth, goal_index


def speed_profile(
    kappa: np.ndarray,
    ds: float,
    p: PlannerParams,
    traction: Traction | None = None,
    kappa_rate: np.ndarray | None = None,
    lateral_jerk: float = math.inf,
    stop_beyond: float = 0.0,
) -> np.ndarray:
    """Speed [m/s] at each path sample: curvature-limited, acceleration-limited, ending at 0
    (with ``traction``, within its share of the adhesion; with ``kappa_rate`` = |dkappa/ds|,
    also v^3 |dkappa/ds| <= ``lateral_jerk``, the jerk of turning into a curve; with
    ``stop_beyond`` [m], the stop is planned that far past the last sample, for
    :func:`jerk_limited`)."""
    a_lat, a_tan = (
        (p.max_lateral_acceleration, p.max_acceleration) if traction is None else traction.limits(p)
    )
    v = np.minimum(p.max_speed, np.sqrt(a_lat / np.maximum(np.abs(kappa), 1e-9)))
    if kappa_rate is not None:
        with np.errstate(over="ignore"):  # a huge bound: inf, no limit (as it should be)
            v = np.minimum(v, np.cbrt(lateral_jerk / np.maximum(kappa_rate, 1e-9)))
    v[0] = min(v[0], max(p.start_speed, 1e-3))
    v[-1] = min(v[-1], math.sqrt(2 * a_tan * stop_beyond))
    a2 = 2 * a_tan * ds
    for i in range(1, len(v)):
        v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + a2))
    for i in range(len(v) - 2, -1, -1):
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + a2))
    return v


def _jerk_window(width: float, ds: float) -> tuple[int, int]:
    """(box, radius) in samples of :func:`jerk_limited`'s two moving averages of ``width``
    [m] (an odd number of samples, so that they are centred) and of its erosion."""
    k = max(1, int(round(width / ds)))
    box = k if k % 2 == 1 else k + 1
    return box, box - 1


def stop_margin(width: float, ds: float, early: int = 0) -> float:
    """[m] how far past the last sample :func:`jerk_limited` needs its input's stop planned
    (``speed_profile``'s ``stop_beyond``), for a stop ``early`` samples before it."""
    return (_jerk_window(width, ds)[1] - early) * ds


def jerk_limited(
    v: np.ndarray, ds: float, a_tan: float, width: float, early: int = 0
) -> np.ndarray:
    """The speed profile v(s) with a continuous tangential acceleration of bounded rate.

    ``v`` must plan its stop :func:`stop_margin` past its last sample. On q = v^2 (whose slope
    is twice the tangential acceleration): an erosion (moving minimum) of radius r, then two
    centred moving averages of ``width`` (together of radius r). Each eroded value within r of
    a sample is at most the limit there, so their average is: every speed limit still holds.
    Neither step steepens q, so |a_t| <= a_tan still; after the two averages dq/ds is
    continuous and |d^2q/ds^2| <= 4 a_tan / width, so the tangential jerk v q''/2 is at most
    2 a_tan v_max / width. The stop: the erosion moves the planned stop back by r onto the
    last sample; the eroded q is continued past it as its odd reflection (so the symmetric
    averages are 0 there, and the slope stays within 2 a_tan), so the result comes to rest
    exactly at the last sample, no earlier. (The approach's last centimetres are eased in
    time by the sampling, :func:`_sample`, which needs a little room: with ``early`` > 0 the
    profile is at rest that many samples before the last.)
    """
    from scipy.ndimage import minimum_filter1d, uniform_filter1d  # noqa: PLC0415 (scipy: heavy)

    n = len(v)
    box, r = _jerk_window(width, ds)
    pad = 3 * r + 3 + early
    q = v**2
    # past the last sample: its speed limit held on, down the ramp to the planned stop
    # r - early samples on, and below zero beyond
    beyond = np.minimum(q[-1], 2 * a_tan * ds * (r - early - np.arange(1, pad + 1)))
    ext = np.concatenate([np.full(pad, q[0]), q, beyond])
    eroded = minimum_filter1d(ext, 2 * r + 1, mode="nearest")
    end = pad + n - 1 - early
    eroded[end] = min(eroded[end], 0.0)
    mirror = -eroded[:end][::-1]  # odd about the stop (as far as there is a left side)
    right = len(eroded) - end - 1
    eroded[end + 1 :] = np.concatenate([mirror, np.full(max(right - end, 0), mirror[-1])])[:right]
    smooth = uniform_filter1d(uniform_filter1d(eroded, box, mode="nearest"), box, mode="nearest")
    out = np.sqrt(np.clip(smooth[pad : pad + n], 0.0, None))
    out[n - 1 - early :] = 0.0
    return out


def _sample(
    path: np.ndarray,
    s: np.ndarray,
    spline: CubicSpline,
    v: np.ndarray,
    ds: float,
    dt: float,
    duration: float,
    ease_speed: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, float, bool]:
    """(t, values (K, 6), arrival time, eased): the course timed by the speed profile, sampled
    every dt.

    With ``ease_speed`` > 0 [m/s] the profile's last deceleration, from where its speed falls
    to ``ease_speed`` (or from its last peak, if it never reaches it), eases out in time (the
    path's samples are too coarse for it): a quintic from the profile's position, speed and
    acceleration there to rest at the last sample with zero acceleration, of the duration
    whose peak jerk is least among those that neither reverse nor exceed the deceleration.
    ``eased`` says whether one was found (the profile may then be at rest before the last
    sample: :func:`jerk_limited`'s ``early``)."""
    t_path = _times(v, ds)
    acc_seg = (v[1:] ** 2 - v[:-1] ** 2) / (2 * ds)  # constant per segment
    ease = None  # (t_j, T, quintic coefficients) of the final easing
    moving = np.flatnonzero(v[:-1] > 0.0)
    if ease_speed > 0.0 and moving.size:
        last = int(moving[-1])  # the last segment that starts moving
        ramp = np.flatnonzero(acc_seg[: last + 1] >= 0.0)
        top = int(ramp[-1]) + 1 if ramp.size else 0  # where the final deceleration starts
        v_e = min(ease_speed, 0.5 * float(v[top]))
        above = np.flatnonzero(v[top : last + 1] > v_e)
        if above.size and v_e > 0.0:
            k = top + int(above[-1])
            a_k = acc_seg[k]
            tau = (v_e - v[k]) / a_k if a_k < 0.0 else 0.0
            v_e = v[k] + a_k * tau
            s_e = s[k] + v[k] * tau + 0.5 * a_k * tau * tau
            rest = s[-1] - s_e
            limit = max(-a_k, float(np.max(-acc_seg[top : last + 1])))
            best = None
            # (an easing of days, from absurdly small limits, is none: the powers of its
            # period would overflow)
            periods = rest / v_e * np.linspace(1.0, 8.0, 141) if rest <= MAX_EASE * v_e else []
            for period in periods:
                c = _quintic(s_e, v_e, a_k, s[-1], period)
                x = np.linspace(0.0, period, 65)
                speed = c[1] + 2 * c[2] * x + 3 * c[3] * x**2 + 4 * c[4] * x**3 + 5 * c[5] * x**4
                accel = 2 * c[2] + 6 * c[3] * x + 12 * c[4] * x**2 + 20 * c[5] * x**3
                if speed.min() < -1e-12 or np.abs(accel).max() > limit * (1 + 1e-9):
                    continue  # not backwards, not beyond the deceleration it had
                jerk = np.abs(6 * c[3] + 24 * c[4] * x + 60 * c[5] * x**2).max()
                if best is None or jerk < best[0]:
                    best = (jerk, period, c)
            if best is not None:
                ease = (t_path[k] + tau, best[1], best[2])
    n = int(round(duration / dt))
    t = dt * np.arange(n)
    seg = np.clip(np.searchsorted(t_path, t, side="right") - 1, 0, len(path) - 2)
    tau = np.clip(t - t_path[seg], 0.0, None)
    a = acc_seg[seg]
    v_t = np.maximum(v[seg] + a * tau, 0.0)
    s_t = np.minimum(s[seg] + v[seg] * tau + 0.5 * a * tau * tau, s[-1])
    arrival = float(t_path[-1])  # (not finite where the profile rests before the end)
    if ease is not None:
        t_j, period, c = ease
        arrival = t_j + period
        late = t >= t_j
        x = np.minimum(t[late] - t_j, period)
        powers = np.vander(x, 6, increasing=True)  # 1, x, ..., x^5
        s_t[late] = np.minimum(powers @ c, s[-1])
        v_t[late] = np.maximum(powers[:, :5] @ (c[1:] * np.arange(1, 6)), 0.0)
        a[late] = powers[:, :4] @ (c[2:] * np.array([2.0, 6.0, 12.0, 20.0]))
    done = t >= arrival
    v_t[done], a[done], s_t[done] = 0.0, 0.0, s[-1]
    a = np.where(v_t > 0, a, 0.0)
    pos, d1, d2 = spline(s_t), spline(s_t, 1), spline(s_t, 2)
    values = np.column_stack([pos, d1 * v_t[:, None], d2 * (v_t**2)[:, None] + d1 * a[:, None]])
    return t, values, arrival, ease is not None


def _quintic(s0: float, v0: float, a0: float, s1: float, period: float) -> np.ndarray:
    """Coefficients c_0..c_5 of s(x) = sum c_k x^k from (s0, v0, a0) at x = 0 to rest at s1 at
    x = ``period``."""
    T = period
    c = np.array([s0, v0, 0.5 * a0, 0.0, 0.0, 0.0])
    # the remaining three from s, s', s'' at T
    m = np.array(
        [[T**3, T**4, T**5], [3 * T**2, 4 * T**3, 5 * T**4], [6 * T, 12 * T**2, 20 * T**3]]
    )
    rhs = np.array([s1 - (s0 + v0 * T + 0.5 * a0 * T * T), -(v0 + a0 * T), -a0])
    c[3:] = np.linalg.solve(m, rhs)
    return c


def max_jerk_of(values: np.ndarray, dt: float) -> float:
    """[m/s^3] the largest change of the reference's acceleration vector between samples,
    per second."""
    return float(np.max(np.hypot(*np.diff(values[:, 4:6], axis=0).T), initial=0.0) / dt)


def make_reference(
    m: ObstacleMap,
    p: PlannerParams,
    *,
    dt: float,
    duration: float,
    ds: float = 0.01,
    traction: Traction | None = None,
) -> Reference:
    """Plan the course and sample x, y and their derivatives at t = 0, dt, ... < duration
    (``traction``: a speed profile within the adhesion, see :class:`Traction`).

    The reference's jerk (the rate of its acceleration vector, at the samples) is held within
    ``p.max_jerk``: half of it goes to turning into curves (v^3 |dkappa/ds|), the tangential
    part to :func:`jerk_limited`; what the two leave (kappa^2 v^3, kappa v a_t) is measured,
    and both are tightened until the sampled reference keeps the bound."""
    from scipy.ndimage import maximum_filter1d  # noqa: PLC0415 (scipy: heavy)

    if traction is not None:
        traction.check(p)
    path, goal_index = plan_course(m, p, ds)
    s = ds * np.arange(len(path))
    spline = course_spline(path, ds)  # position and its derivatives from one curve
    # speed limit from the largest curvature within +-10 cm: v^2 |kappa| <= a_lat holds at
    # every sample, and the profile does not follow the curvature's sample-to-sample wiggle
    window = int(0.2 / ds) + 1
    signed = curvature(path, ds)
    kappa = maximum_filter1d(np.abs(signed), window, mode="nearest")
    kappa_rate = maximum_filter1d(np.abs(np.gradient(signed, ds)), window, mode="nearest")
    if p.max_jerk is None:
        v = speed_profile(kappa, ds, p, traction)
        t, values, arrival, _ = _sample(path, s, spline, v, ds, dt, duration)
        return Reference(
            t=t,
            values=values,
            path=path,
            s=s,
            arrival_time=arrival,
            goal_time=float(_times(v, ds)[goal_index]),
        )
    a_tan = p.max_acceleration if traction is None else traction.limits(p)[1]
    share = 0.5
    # (no wider than the course: a smoothing window beyond it changes nothing but the memory
    # it takes, which for an absurdly small max_jerk would be gigabytes)
    width = min(_ratio(2 * a_tan * p.max_speed, share * p.max_jerk), s[-1])
    for _ in range(12):
        # the easing to rest (in _sample) from v_e at constant jerk a^2 / (2 v_e) covers
        # 2 v_e^2 / (3 a), v_e^2 / (6 a) more than the ramp would: the profile's ramp stops
        # ``early`` samples before the end to leave that room, and v_e follows from it
        stop_jerk = share * p.max_jerk
        ratio = _ratio(a_tan * a_tan, 2 * stop_jerk)
        squared = ratio**2 if ratio < 1e150 else math.inf  # (overflow: inf, no exception)
        room_needed = _ratio(squared, 6 * a_tan * ds)  # [samples]
        early = min(_jerk_window(width, ds)[1], (len(s) - 1) // 2)
        early = early if room_needed >= early else max(1, math.ceil(room_needed))
        for room in (early, 0):  # no room: the profile itself stops at the last sample
            v = speed_profile(
                kappa,
                ds,
                p,
                traction,
                kappa_rate,
                share * p.max_jerk,
                stop_beyond=stop_margin(width, ds, room),
            )
            v = jerk_limited(v, ds, a_tan, width, room)
            ease_speed = math.sqrt(6 * a_tan * room * ds) if room else 0.0
            t, values, arrival, eased = _sample(path, s, spline, v, ds, dt, duration, ease_speed)
            if eased or room == 0:
                break
        if math.isfinite(arrival) and max_jerk_of(values, dt) <= p.max_jerk:
            break
        share *= 0.8
        width = min(width / 0.8, s[-1])
    else:
        raise MapError(
            f"map {m.name}: cannot keep the reference's jerk within planner."
            f"max_jerk = {p.max_jerk:g} m/s^3 (it is {max_jerk_of(values, dt):.3g}); "
            "raise it, or null for none"
        )
    return Reference(
        t=t,
        values=values,
        path=path,
        s=s,
        arrival_time=arrival,
        goal_time=float(_times(v, ds)[goal_index]),
    )


def _ratio(a: float, b: float) -> float:
    """a / b for a >= 0, b >= 0 in Python floats: inf where b underflowed to 0 or the
    quotient overflows (an absurd setting), never an exception."""
    return a / b if b > 0 else math.inf


def _times(v: np.ndarray, ds: float) -> np.ndarray:
    """[s] when the speed profile v (constant acceleration per segment) passes each sample."""
    return np.concatenate([[0.0], np.cumsum(2 * ds / np.maximum(v[:-1] + v[1:], 1e-12))])
