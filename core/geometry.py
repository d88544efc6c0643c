"""Obstacle shapes and the geometry the planner, sensors and collision checks share.

Every shape is reduced to one of two exact primitives: a circle, or a simple polygon
(rectangles exactly; ellipses as a 96-gon whose vertices lie on the ellipse, so the polygon
sits inside it by at most a(1 - cos(pi/96)) ~ 5e-4 a). Signed distances are negative inside.
All functions are vectorized over points ``(..., 2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

ELLIPSE_VERTICES = 96
# the most obstacles a map may hold: the planner's distance field, the footprint clearance and
# the 16 bumper rays of every step each visit every obstacle (the shipped dense map has 14)
MAX_OBSTACLES = 500
SHAPE_TYPES = ("circle", "rectangle", "polygon", "ellipse")


class MapError(ValueError):
    """An obstacle map that cannot be used; the message names the item and the problem."""


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: ``kind`` is "circle" (centre, radius) or "polygon" (vertices, CCW)."""

    name: str
    shape: str  # the user's shape type (circle, rectangle, polygon, ellipse)
    kind: str  # primitive: circle | polygon
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Distance [m] from points ``(..., 2)`` to the boundary; negative inside."""
        points = np.asarray(points, dtype=float)
        if self.kind == "circle":
            return (
                np.hypot(points[..., 0] - self.center[0], points[..., 1] - self.center[1])
                - self.radius
            )
        return polygon_signed_distance(self.vertices, points)

    def gradient(self, points: np.ndarray, eps: float = 1e-6) -> np.ndarray:
        """Unit outward gradient of the signed distance at points ``(..., 2)``."""
        points = np.asarray(points, dtype=float)
        if self.kind == "circle":
            d = points - np.asarray(self.center)
            n = np.linalg.norm(d, axis=-1, keepdims=True)
            return d / np.maximum(n, 1e-12)
        gx = self.signed_distance(points + [eps, 0]) - self.signed_distance(points - [eps, 0])
        gy = self.signed_distance(points + [0, eps]) - self.signed_distance(points - [0, eps])
        g = np.stack([gx, gy], axis=-1) / (2 * eps)
        return g / np.maximum(np.linalg.norm(g, axis=-1, keepdims=True), 1e-12)

    @property
    def box(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) [m]: the bounding box of the obstacle."""
        if self.kind == "circle":
            (cx, cy), r = self.center, self.radius
            return cx - r, cy - r, cx + r, cy + r
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    @property
    def outline(self) -> np.ndarray:
        """``(n, 2)`` closed outline for drawing."""
        if self.kind == "circle":
            th = np.linspace(0, 2 * math.pi, 97)
            return np.column_stack(
                [
                    self.center[0] + self.radius * np.cos(th),
                    self.center[1] + self.radius * np.sin(th),
                ]
            )
        return np.vstack([self.vertices, self.vertices[:1]])

    @property
    def label_point(self) -> tuple[float, float]:
        if self.kind == "circle":
            return self.center
        c = self.vertices.mean(axis=0)
        return float(c[0]), float(c[1])


POLYGON_CHUNK = 1 << 20  # points x edges computed at once: memory stays ~50 MB


def polygon_signed_distance(vertices: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distance from points ``(..., 2)`` to a simple polygon ``(n, 2)``."""
    p = np.asarray(points, dtype=float)
    shape = p.shape[:-1]
    flat = p.reshape(-1, 2)
    a = np.asarray(vertices, dtype=float)
    b = np.roll(a, -1, axis=0)
    e = b - a
    ax, ay, by, ex, ey = a[:, 0], a[:, 1], b[:, 1], e[:, 0], e[:, 1]
    length2 = ex * ex + ey * ey
    out = np.empty(len(flat))
    step = max(1, POLYGON_CHUNK // max(len(a), 1))
    for k in range(0, len(flat), step):  # all edges at once, over a chunk of points
        px, py = flat[k : k + step, 0:1], flat[k : k + step, 1:2]
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / length2, 0.0, 1.0)
        best = np.hypot(px - ax - t * ex, py - ay - t * ey).min(axis=1)
        crosses = (ay > py) != (by > py)  # even-odd crossing test
        with np.errstate(divide="ignore", invalid="ignore"):
            x_int = ax + (py - ay) * ex / ey
        inside = np.bitwise_xor.reduce(crosses & (px < x_int), axis=1)
        out[k : k + step] = np.where(inside, -best, best)
    return out.reshape(shape)


def _polygon_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _segments_intersect(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray, p4: np.ndarray) -> bool:
    def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    d1, d2 = orient(p3, p4, p1), orient(p3, p4, p2)
    d3, d4 = orient(p1, p2, p3), orient(p1, p2, p4)
    return (d1 * d2 < 0) and (d3 * d4 < 0)


def _check_simple(name: str, v: np.ndarray) -> None:
    n = len(v)
    for i in range(n):
        for j in range(i + 1, n):
            if abs(i - j) in (1, n - 1):
                continue
            if _segments_intersect(v[i], v[(i + 1) % n], v[j], v[(j + 1) % n]):
                raise MapError(
                    f"obstacle {name}: polygon edges {i} and {j} cross "
                    "(vertices must trace a simple outline)"
                )


def _rotation(angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def _number(value: object) -> float | None:
    """A finite real number (not a bool or string), else None."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _pair(name: str, key: str, value: object) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise MapError(f"obstacle {name}: '{key}' must be two numbers [x, y] (got {value!r})")
    x, y = _number(value[0]), _number(value[1])
    if x is None or y is None:
        raise MapError(f"obstacle {name}: '{key}' must be two finite numbers (got {value!r})")
    return x, y


SHAPE_KEYS = {
    "circle": ("center", "radius"),
    "rectangle": ("center", "size", "angle_deg"),
    "ellipse": ("center", "axes", "angle_deg"),
    "polygon": ("vertices",),
}


def make_obstacle(spec: dict[str, Any]) -> Obstacle:
    """Build an obstacle from a map entry (``type`` and its fields), checking its geometry."""
    name = str(spec.get("name") or "?")
    shape = spec.get("type")
    if shape not in SHAPE_TYPES:
        raise MapError(
            f"obstacle {name}: type must be one of {', '.join(SHAPE_TYPES)} (got {shape!r})"
        )
    allowed = ("name", "type") + SHAPE_KEYS[shape]
    for key in spec:
        if key not in allowed:
            raise MapError(
                f"obstacle {name}: unknown key '{key}' for a {shape}; keys: {', '.join(allowed)}"
            )
    angle = _number(spec.get("angle_deg", 0.0))
    if angle is None:
        raise MapError(
            f"obstacle {name}: angle_deg must be a finite number (got {spec.get('angle_deg')!r})"
        )
    if shape == "circle":
        c = _pair(name, "center", spec.get("center"))
        r = _number(spec.get("radius"))
        if r is None or not r > 0:
            raise MapError(f"obstacle {name}: radius must be > 0 (got {spec.get('radius')!r})")
        return Obstacle(name=name, shape=shape, kind="circle", center=c, radius=r)
    if shape in ("rectangle", "ellipse"):
        centre = np.array(_pair(name, "center", spec.get("center")))
        key = "size" if shape == "rectangle" else "axes"
        w, h = _pair(name, key, spec.get(key))
        if not (w > 0 and h > 0):
            raise MapError(f"obstacle {name}: both {key} must be > 0 (got [{w:g}, {h:g}])")
        if shape == "rectangle":
            local = 0.5 * np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
        else:  # semi-axes
            th = np.linspace(0, 2 * math.pi, ELLIPSE_VERTICES, endpoint=False)
            local = np.column_stack([w * np.cos(th), h * np.sin(th)])
        v = local @ _rotation(angle).T + centre
    else:
        raw = spec.get("vertices")
        if not isinstance(raw, (list, tuple)):
            raise MapError(f"obstacle {name}: vertices must be a list of [x, y] (got {raw!r})")
        v = np.array([_pair(name, "vertices", p) for p in raw], dtype=float).reshape(-1, 2)
        # a repeated vertex (e.g. the outline closed on its first point) is dropped
        keep = np.linalg.norm(v - np.roll(v, 1, axis=0), axis=1) > 1e-12
        v = v[keep] if len(v) > 1 else v
        if len(v) < 3:
            raise MapError(f"obstacle {name}: a polygon needs at least 3 distinct vertices")
        _check_simple(name, v)
    area = _polygon_area(v)
    if abs(area) < 1e-6:
        raise MapError(f"obstacle {name}: degenerate polygon (area {abs(area):.2g} m^2)")
    if area < 0:
        v = v[::-1].copy()
    return Obstacle(name=name, shape=shape, kind="polygon", vertices=v)


@dataclass(frozen=True)
class ObstacleMap:
    """Start, goal and obstacles of a course."""

    name: str
    start: tuple[float, float]
    goal: tuple[float, float]
    obstacles: tuple[Obstacle, ...]
    bounds: tuple[float, float, float, float] | None = None  # arena walls: x0, y0, x1, y1
    start_heading: float = 0.0  # [rad] the robot's heading at the start

    def signed_distance(self, points: np.ndarray, cap: float | None = None) -> np.ndarray:
        """Distance [m] from points ``(..., 2)`` to the nearest obstacle or arena wall (inf if
        there are none); negative inside an obstacle or outside the arena. With ``cap`` [m]
        > 0, a distance beyond it comes out as ``cap`` (those below it exactly as without; a
        map without obstacles as without): each obstacle then visits only the points within
        ``cap`` of its bounding box, so a map of many small obstacles costs what the points
        near each cost."""
        points = np.asarray(points, dtype=float)
        d: np.ndarray
        if cap is None:
            d = np.full(points.shape[:-1], np.inf)
            for ob in self.obstacles:
                d = np.minimum(d, ob.signed_distance(points))
        else:
            flat = points.reshape(-1, 2)
            d = np.full(len(flat), self._beyond(cap))
            for ob in self.obstacles:
                x0, y0, x1, y1 = ob.box
                px, py = flat[:, 0], flat[:, 1]
                near = np.flatnonzero(
                    (px >= x0 - cap) & (px <= x1 + cap) & (py >= y0 - cap) & (py <= y1 + cap)
                )
                if near.size:
                    d[near] = np.minimum(d[near], ob.signed_distance(flat[near]))
            d = d.reshape(points.shape[:-1])
        return self._walls(points, d)

    def distance_grid(self, xs: np.ndarray, ys: np.ndarray, cap: float) -> np.ndarray:
        """``(len(ys), len(xs))``: :meth:`signed_distance` with ``cap`` at the grid points
        (xs[j], ys[i]) (both increasing), each obstacle visiting only the block of the grid
        within ``cap`` of its bounding box."""
        gx, gy = np.meshgrid(xs, ys)
        points = np.stack([gx, gy], axis=-1)
        d = np.full(gx.shape, self._beyond(cap))
        for ob in self.obstacles:
            x0, y0, x1, y1 = ob.box
            j0, j1 = np.searchsorted(xs, [x0 - cap, x1 + cap], side="left")
            i0, i1 = np.searchsorted(ys, [y0 - cap, y1 + cap], side="left")
            j1, i1 = min(j1 + 1, len(xs)), min(i1 + 1, len(ys))  # (the last one within)
            if j0 < j1 and i0 < i1:
                block = d[i0:i1, j0:j1]
                d[i0:i1, j0:j1] = np.minimum(block, ob.signed_distance(points[i0:i1, j0:j1]))
        return self._walls(points, d)

    def _beyond(self, cap: float) -> float:
        """What a capped distance reads where no obstacle is near: ``cap``, or inf on a map
        without obstacles (as uncapped: the planner's line-of-sight test reads that field)."""
        return float(cap) if self.obstacles else math.inf

    def _walls(self, points: np.ndarray, d: np.ndarray) -> np.ndarray:
        """``d`` lowered to the distance from ``points`` to the arena walls, if any."""
        if self.bounds is not None:
            x0, y0, x1, y1 = self.bounds
            px, py = points[..., 0], points[..., 1]
            d = np.minimum(
                d, np.minimum(np.minimum(px - x0, x1 - px), np.minimum(py - y0, y1 - py))
            )
        return d

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(signed distance, index of the nearest obstacle) for points ``(..., 2)``."""
        points = np.asarray(points, dtype=float)
        if not self.obstacles:
            return np.full(points.shape[:-1], np.inf), np.zeros(points.shape[:-1], dtype=int)
        all_d = np.stack([ob.signed_distance(points) for ob in self.obstacles], axis=-1)
        idx = np.argmin(all_d, axis=-1)
        return np.take_along_axis(all_d, idx[..., None], axis=-1)[..., 0], idx


def make_map(
    name: str,
    start: object,
    goal: object,
    obstacles: list[dict[str, Any]],
    *,
    keep_out: float,
    bounds: object = None,
    start_heading: object = 0.0,
) -> ObstacleMap:
    """Build and check a map. ``keep_out`` [m]: the least free distance start and goal need
    from every obstacle (the robot's half-length plus the planner's clearance)."""
    s = _pair("start", "start", start)
    g = _pair("goal", "goal", goal)
    if not isinstance(obstacles, (list, tuple)):
        raise MapError(f"map {name}: obstacles must be a list (got {obstacles!r})")
    if len(obstacles) > MAX_OBSTACLES:
        raise MapError(
            f"map {name}: {len(obstacles)} obstacles; a map holds at most "
            f"{MAX_OBSTACLES} (the planner and the bumper rays visit each)"
        )
    for i, o in enumerate(obstacles):
        if not isinstance(o, dict):
            raise MapError(
                f"map {name}: obstacle {i + 1} must be a mapping with a 'type' (got {o!r})"
            )
    obs = tuple(
        make_obstacle(dict(o, name=o.get("name") or f"O{i + 1}")) for i, o in enumerate(obstacles)
    )
    names = [o.name for o in obs]
    if len(set(names)) != len(names):
        raise MapError(f"map {name}: obstacle names must be unique (got {names})")
    box: tuple[float, float, float, float] | None = None
    if bounds is not None:
        if not isinstance(bounds, (list, tuple)) or len(bounds) != 4:
            raise MapError(
                f"map {name}: bounds must be [x_min, y_min, x_max, y_max] (got {bounds!r})"
            )
        vals = [_number(b) for b in bounds]
        x0, y0, x1, y1 = (v if v is not None else math.nan for v in vals)
        if not all(math.isfinite(v) for v in (x0, y0, x1, y1)):
            raise MapError(f"map {name}: bounds must be four finite numbers (got {bounds!r})")
        if not (x1 - x0 > 1.0 and y1 - y0 > 1.0):
            raise MapError(
                f"map {name}: bounds {[x0, y0, x1, y1]} leave no room (x_max > "
                "x_min + 1 m, y_max > y_min + 1 m)"
            )
        box = (x0, y0, x1, y1)
    heading = _number(start_heading)
    if heading is None or not math.isfinite(heading):
        raise MapError(
            f"map {name}: start_heading must be a finite angle [rad] (got {start_heading!r})"
        )
    m = ObstacleMap(
        name=name, start=s, goal=g, obstacles=obs, bounds=box, start_heading=float(heading)
    )
    if math.dist(s, g) < 1.0:
        raise MapError(
            f"map {name}: start {s} and goal {g} are {math.dist(s, g):.2f} m apart; "
            "they must be at least 1 m apart"
        )
    for label, p in (("start", s), ("goal", g)):
        if box is not None:
            wall = min(p[0] - box[0], box[2] - p[0], p[1] - box[1], box[3] - p[1])
            if wall <= keep_out:
                raise MapError(
                    f"map {name}: {label} {p} is {'outside' if wall < 0 else 'too close to'} "
                    f"the map bounds (free distance {wall:.3f} m, needs > {keep_out:.3f} m)"
                )
        dist, idx = m.nearest(np.array(p))
        d, i = float(dist), int(idx)
        if d <= keep_out:
            where = "inside" if d < 0 else "too close to"
            raise MapError(
                f"map {name}: {label} {p} is {where} obstacle {obs[i].name} "
                f"(free distance {d:.3f} m, needs > {keep_out:.3f} m)"
            )
    return m
