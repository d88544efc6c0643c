"""Bumper range sensors and footprint collision checks, over whole trajectories.

Obstacles are packed once into arrays the compiled kernels read: circles ``(nc, 3)``
(x, y, r) and polygon edges ``(ne, 4)`` (x1, y1, x2, y2) with ``starts`` giving each polygon's
first edge. The robot's footprint is the rectangle of length l (rear to front axle) and
width b (track) around the axles, i.e. body x in [-lr, lf], body y in [-b/2, b/2].

Bumper (paper Table 4: 16 sensors; Table 1: 0.127 m bumper): 16 range rays from points spread
evenly across the bumper at the front edge (body x = lf), fanned evenly over +-FIELD_OF_VIEW/2
about the heading; each reads the distance to the first obstacle or arena wall hit, or
``max_range``. Collisions count obstacles and walls alike.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .geometry import ObstacleMap

N_BUMPER = 16
FIELD_OF_VIEW_DEG = 120.0  # assumed: the paper gives the count, not the geometry
MAX_RANGE = 1.5  # [m] assumed


def wall_edges(m: ObstacleMap) -> np.ndarray:
    """``(4, 4)`` segments of the arena walls (none if the map has no bounds)."""
    if m.bounds is None:
        return np.zeros((0, 4))
    x0, y0, x1, y1 = m.bounds
    return np.array([[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]])


def pack_obstacles(m: ObstacleMap) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(circles (nc, 3), edges (ne, 4), polygon start indices (np + 1,)) of a map."""
    circles = np.array(
        [[*o.center, o.radius] for o in m.obstacles if o.kind == "circle"], dtype=float
    ).reshape(-1, 3)
    edges, starts = [], [0]
    for o in m.obstacles:
        if o.kind == "polygon":
            v = o.vertices
            edges.append(np.hstack([v, np.roll(v, -1, axis=0)]))
            starts.append(starts[-1] + len(v))
    e = np.vstack(edges) if edges else np.zeros((0, 4))
    return circles, e, np.array(starts, dtype=np.int64)


@njit(cache=True, error_model="numpy")
def _ray_circle(
    ox: float, oy: float, dx: float, dy: float, cx: float, cy: float, r: float
) -> float:
    fx, fy = ox - cx, oy - cy
    b = fx * dx + fy * dy
    c = fx * fx + fy * fy - r * r
    disc = b * b - c
    if disc < 0.0:
        return np.inf
    sq = math.sqrt(disc)
    t = -b - sq
    if t < 0.0:
        t = -b + sq
    return t if t >= 0.0 else np.inf


@njit(cache=True, error_model="numpy")
def _ray_segment(
    ox: float, oy: float, dx: float, dy: float, x1: float, y1: float, x2: float, y2: float
) -> float:
    ex, ey = x2 - x1, y2 - y1
    den = dx * ey - dy * ex
    if abs(den) < 1e-15:
        return np.inf
    wx, wy = x1 - ox, y1 - oy
    t = (wx * ey - wy * ex) / den
    u = (wx * dy - wy * dx) / den
    if t >= 0.0 and 0.0 <= u <= 1.0:
        return t
    return np.inf


@njit(cache=True, error_model="numpy")
def bumper_ranges(
    poses: np.ndarray,
    front: float,
    width: float,
    fov: float,
    max_range: float,
    circles: np.ndarray,
    edges: np.ndarray,
) -> np.ndarray:
    """``(K, 16)`` ranges [m] for poses ``(K, 3)`` (x, y, psi of the CG)."""
    out = np.empty((poses.shape[0], N_BUMPER))
    near = np.ones(edges.shape[0], dtype=np.bool_)
    for k in range(poses.shape[0]):
        x, y, psi = poses[k, 0], poses[k, 1], poses[k, 2]
        ray_fan(x, y, psi, front, width, fov, max_range, circles, edges, near, out[k])
    return out


@njit(cache=True, error_model="numpy")
def ray_fan(
    x: float,
    y: float,
    psi: float,
    front: float,
    width: float,
    fov: float,
    max_range: float,
    circles: np.ndarray,
    edges: np.ndarray,
    near: np.ndarray,
    out: np.ndarray,
) -> None:
    """The 16 ranges [m] of the pose (x, y, psi) into ``out``, against the circles and the
    edges where ``near`` is true (an edge no ray can reach may be left out: the ranges are
    the same)."""
    n = N_BUMPER
    c, s = math.cos(psi), math.sin(psi)
    for i in range(n):
        frac = i / (n - 1) - 0.5  # sensor 0 at frac -0.5: the left end (lat = +width/2)
        lat = -frac * width
        ox = x + c * front - s * lat
        oy = y + s * front + c * lat
        ang = psi - frac * fov
        dx, dy = math.cos(ang), math.sin(ang)
        best = max_range
        for j in range(circles.shape[0]):
            best = min(
                best, _ray_circle(ox, oy, dx, dy, circles[j, 0], circles[j, 1], circles[j, 2])
            )
        for j in range(edges.shape[0]):
            if near[j]:
                best = min(
                    best,
                    _ray_segment(
                        ox, oy, dx, dy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
                    ),
                )
        out[i] = best


BLOCK = 8  # edges per block of :func:`edge_blocks`
BLOCK_MARGIN = 1e-9  # [m] a block is skipped only when it is this much beyond reach


@njit(cache=True, error_model="numpy")
def edge_blocks(edges: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The polygon edges in blocks of at most ``BLOCK`` consecutive edges of one polygon
    (``starts``: each polygon's first edge, and the end): ``(Q, 3)`` each block's bounding
    circle (centre: its endpoints' mean; radius: to the farthest endpoint) and ``(Q, 2)`` its
    edges' span [first, end). Every point of an edge lies within its block's circle (a
    segment lies within any circle holding both its ends)."""
    n = 0
    for pi in range(starts.shape[0] - 1):
        n += (starts[pi + 1] - starts[pi] + BLOCK - 1) // BLOCK
    circles = np.zeros((n, 3))
    spans = np.zeros((n, 2), dtype=np.int64)
    q = 0
    for pi in range(starts.shape[0] - 1):
        for j0 in range(starts[pi], starts[pi + 1], BLOCK):
            j1 = min(j0 + BLOCK, starts[pi + 1])
            cx, cy = 0.0, 0.0
            for j in range(j0, j1):
                cx += edges[j, 0] + edges[j, 2]
                cy += edges[j, 1] + edges[j, 3]
            cx /= 2 * (j1 - j0)
            cy /= 2 * (j1 - j0)
            r = 0.0
            for j in range(j0, j1):
                r = max(
                    r,
                    math.hypot(edges[j, 0] - cx, edges[j, 1] - cy),
                    math.hypot(edges[j, 2] - cx, edges[j, 3] - cy),
                )
            circles[q, 0], circles[q, 1], circles[q, 2] = cx, cy, r
            spans[q, 0], spans[q, 1] = j0, j1
            q += 1
    return circles, spans


@njit(cache=True, error_model="numpy")
def fan_of(width: float, fov: float) -> np.ndarray:
    """``(16, 3)``: each sensor's lateral offset [m] on the bumper and the cosine and sine of
    its ray's angle to the heading (sensor 0 at the left end), as :func:`ray_fan` places
    them."""
    out = np.empty((N_BUMPER, 3))
    for i in range(N_BUMPER):
        frac = i / (N_BUMPER - 1) - 0.5
        out[i, 0] = -frac * width
        out[i, 1], out[i, 2] = math.cos(-frac * fov), math.sin(-frac * fov)
    return out


@njit(cache=True, error_model="numpy")
def ray_fan_blocks(
    x: float,
    y: float,
    psi: float,
    front: float,
    fan: np.ndarray,
    max_range: float,
    circles: np.ndarray,
    edges: np.ndarray,
    blocks: np.ndarray,
    spans: np.ndarray,
    active: np.ndarray,
    bounds: np.ndarray,
    out: np.ndarray,
) -> None:
    """:func:`ray_fan`'s 16 ranges [m] (its sensors and rays by ``fan``, :func:`fan_of`)
    against the circles, the polygon edges by block (:func:`edge_blocks`: only blocks
    ``active`` for this pose, :func:`blocks_near`, and of those only the ones whose bounding
    circle the ray's segment, as far as the nearest hit so far, enters) and the arena walls
    ``bounds`` (x0, y0, x1, y1; NaN: none), met from inside by two divisions (from outside,
    as their four edges). A skipped edge lies where the ray cannot meet it before its
    nearest hit, so the ranges are :func:`ray_fan`'s with the walls' edges to rounding (the
    rays' directions come by angle addition: tested to 1e-12 m)."""
    walls = not math.isnan(bounds[0])
    c, s = math.cos(psi), math.sin(psi)
    for i in range(N_BUMPER):
        lat = fan[i, 0]
        ox = x + c * front - s * lat
        oy = y + s * front + c * lat
        dx = c * fan[i, 1] - s * fan[i, 2]  # cos(psi + a), sin(psi + a)
        dy = s * fan[i, 1] + c * fan[i, 2]
        best = max_range
        for j in range(circles.shape[0]):
            best = min(
                best, _ray_circle(ox, oy, dx, dy, circles[j, 0], circles[j, 1], circles[j, 2])
            )
        if walls:
            best = min(best, _ray_walls(ox, oy, dx, dy, bounds))
        for q in range(blocks.shape[0]):
            if not active[q]:
                continue
            px, py = blocks[q, 0] - ox, blocks[q, 1] - oy
            t = min(max(px * dx + py * dy, 0.0), best)  # the segment's point nearest the centre
            ex, ey = px - t * dx, py - t * dy
            bound = blocks[q, 2] + BLOCK_MARGIN
            if ex * ex + ey * ey > bound * bound:
                continue
            for j in range(spans[q, 0], spans[q, 1]):
                best = min(
                    best,
                    _ray_segment(
                        ox, oy, dx, dy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
                    ),
                )
        out[i] = best


@njit(cache=True, error_model="numpy")
def _ray_walls(ox: float, oy: float, dx: float, dy: float, bounds: np.ndarray) -> float:
    """Where the ray from (ox, oy) along (dx, dy) meets the arena walls ``bounds``: from
    inside, the nearer of its exits across x and y; from outside, its nearest crossing of the
    four wall segments (as :func:`ray_fan` finds it)."""
    x0, y0, x1, y1 = bounds[0], bounds[1], bounds[2], bounds[3]
    if x0 <= ox <= x1 and y0 <= oy <= y1:
        t = np.inf
        if dx > 0.0:
            t = (x1 - ox) / dx
        elif dx < 0.0:
            t = (x0 - ox) / dx
        if dy > 0.0:
            t = min(t, (y1 - oy) / dy)
        elif dy < 0.0:
            t = min(t, (y0 - oy) / dy)
        return t
    return min(
        _ray_segment(ox, oy, dx, dy, x0, y0, x1, y0),
        _ray_segment(ox, oy, dx, dy, x1, y0, x1, y1),
        _ray_segment(ox, oy, dx, dy, x1, y1, x0, y1),
        _ray_segment(ox, oy, dx, dy, x0, y1, x0, y0),
    )


@njit(cache=True, error_model="numpy")
def blocks_near(
    x: float,
    y: float,
    psi: float,
    front: float,
    reach: float,
    blocks: np.ndarray,
    active: np.ndarray,
) -> None:
    """``active[q]``: whether block q's bounding circle comes within ``reach`` [m] of the
    bumper's centre (``front`` ahead of the CG at x, y, psi) and reaches ahead of the bumper's
    line: no ray shorter than ``reach`` from a sensor within it reaches the others, and every
    ray starts on that line and points ahead of it (within the field of view, under 180
    degrees)."""
    c, s = math.cos(psi), math.sin(psi)
    cx, cy = x + front * c, y + front * s
    for q in range(blocks.shape[0]):
        ux, uy = blocks[q, 0] - cx, blocks[q, 1] - cy
        within = reach + BLOCK_MARGIN + blocks[q, 2]  # the circle's gap <= reach
        ahead = ux * c + uy * s + blocks[q, 2] + BLOCK_MARGIN >= 0.0
        active[q] = ahead and ux * ux + uy * uy <= within * within


@njit(cache=True, error_model="numpy")
def edges_near(
    x: float, y: float, psi: float, front: float, reach: float, edges: np.ndarray, near: np.ndarray
) -> None:
    """``near[j]``: whether edge j comes within ``reach`` [m] of the bumper's centre (``front``
    ahead of the CG at x, y, psi): no ray shorter than ``reach`` from a sensor within it
    reaches the others."""
    cx, cy = x + front * math.cos(psi), y + front * math.sin(psi)
    for j in range(edges.shape[0]):
        near[j] = (
            _segment_point(cx, cy, edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]) <= reach
        )


@njit(cache=True, error_model="numpy")
def _box_distance(px: float, py: float, rear: float, front: float, half: float) -> float:
    """Signed distance from a body-frame point to the footprint box."""
    cx = 0.5 * (front - rear)
    hx = 0.5 * (front + rear)
    qx = abs(px - cx) - hx
    qy = abs(py) - half
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    return outside + min(max(qx, qy), 0.0)


@njit(cache=True, error_model="numpy")
def _segment_point(px: float, py: float, x1: float, y1: float, x2: float, y2: float) -> float:
    ex, ey = x2 - x1, y2 - y1
    t = ((px - x1) * ex + (py - y1) * ey) / (ex * ex + ey * ey)
    t = min(max(t, 0.0), 1.0)
    return math.hypot(px - x1 - t * ex, py - y1 - t * ey)


@njit(cache=True, error_model="numpy")
def _segments_cross(
    ax: float, ay: float, bx: float, by: float, cx: float, cy: float, dx: float, dy: float
) -> bool:
    d1 = (dx - cx) * (ay - cy) - (dy - cy) * (ax - cx)
    d2 = (dx - cx) * (by - cy) - (dy - cy) * (bx - cx)
    d3 = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    d4 = (bx - ax) * (dy - ay) - (by - ay) * (dx - ax)
    return d1 * d2 < 0.0 and d3 * d4 < 0.0


PRUNE_MARGIN = 1e-6  # [m] a polygon is skipped only when its bound exceeds the least by this


@njit(cache=True, error_model="numpy")
def _polygon_bounds(edges: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """``(P, 3)`` each polygon's bounding circle: centre (its vertices' mean) and radius (to
    its farthest edge end)."""
    n = max(starts.shape[0] - 1, 0)
    out = np.zeros((n, 3))
    for pi in range(n):
        count = starts[pi + 1] - starts[pi]
        cx, cy = 0.0, 0.0
        for j in range(starts[pi], starts[pi + 1]):
            cx += edges[j, 0]
            cy += edges[j, 1]
        cx /= max(count, 1)
        cy /= max(count, 1)
        radius = 0.0
        for j in range(starts[pi], starts[pi + 1]):
            radius = max(
                radius,
                math.hypot(edges[j, 0] - cx, edges[j, 1] - cy),
                math.hypot(edges[j, 2] - cx, edges[j, 3] - cy),
            )
        out[pi, 0], out[pi, 1], out[pi, 2] = cx, cy, radius
    return out


@njit(cache=True, error_model="numpy")
def footprint_clearance(
    poses: np.ndarray,
    rear: float,
    front: float,
    half: float,
    circles: np.ndarray,
    edges: np.ndarray,
    starts: np.ndarray,
) -> np.ndarray:
    """``(K,)`` least distance [m] from the footprint to any obstacle; < 0 when they overlap
    (for circles the exact penetration depth, for polygons the depth of the deepest point)."""
    out = np.empty(poses.shape[0])
    corners_x = np.array([-rear, front, front, -rear])
    corners_y = np.array([-half, -half, half, half])
    bounds = _polygon_bounds(edges, starts)
    reach = max(math.hypot(rear, half), math.hypot(front, half))  # farthest footprint point
    wx = np.empty(4)
    wy = np.empty(4)
    for k in range(poses.shape[0]):
        x, y, psi = poses[k, 0], poses[k, 1], poses[k, 2]
        c, s = math.cos(psi), math.sin(psi)
        best = np.inf
        for j in range(circles.shape[0]):  # circle centre in the body frame
            rx, ry = circles[j, 0] - x, circles[j, 1] - y
            bx, by = c * rx + s * ry, -s * rx + c * ry
            best = min(best, _box_distance(bx, by, rear, front, half) - circles[j, 2])
        for q in range(4):
            wx[q] = x + c * corners_x[q] - s * corners_y[q]
            wy[q] = y + s * corners_x[q] + c * corners_y[q]
        for pi in range(starts.shape[0] - 1):
            # no point of the polygon is nearer the footprint than its bounding circle is (and
            # an overlap is no deeper than that circle allows): a polygon whose bound is above
            # the least distance found cannot change it, and is skipped (the result is the
            # same; a polygon far away costs one distance instead of its edges)
            lower = math.hypot(bounds[pi, 0] - x, bounds[pi, 1] - y) - bounds[pi, 2] - reach
            if lower > best + PRUNE_MARGIN:
                continue
            d_min = np.inf
            for j in range(starts[pi], starts[pi + 1]):
                x1, y1, x2, y2 = edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
                # polygon vertex against the box (in the body frame)
                rx, ry = x1 - x, y1 - y
                d_min = min(
                    d_min, _box_distance(c * rx + s * ry, -s * rx + c * ry, rear, front, half)
                )
                # box corners against the polygon edge, and box edges crossing it
                for q in range(4):
                    d_min = min(d_min, _segment_point(wx[q], wy[q], x1, y1, x2, y2))
                    r2 = (q + 1) % 4
                    if _segments_cross(wx[q], wy[q], wx[r2], wy[r2], x1, y1, x2, y2):
                        d_min = min(d_min, -1e-9)  # edges cross: overlap (depth ~ 0)
            # a box corner inside the polygon (even-odd rule) means overlap
            for q in range(4):
                inside = False
                for j in range(starts[pi], starts[pi + 1]):
                    y1, y2 = edges[j, 1], edges[j, 3]
                    if (y1 > wy[q]) != (y2 > wy[q]):
                        xi = edges[j, 0] + (wy[q] - y1) * (edges[j, 2] - edges[j, 0]) / (y2 - y1)
                        if wx[q] < xi:
                            inside = not inside
                if inside:
                    d_corner = np.inf
                    for j in range(starts[pi], starts[pi + 1]):
                        d_corner = min(
                            d_corner,
                            _segment_point(
                                wx[q], wy[q], edges[j, 0], edges[j, 1], edges[j, 2], edges[j, 3]
                            ),
                        )
                    d_min = min(d_min, -d_corner)
            best = min(best, d_min)
        out[k] = best
    return out
