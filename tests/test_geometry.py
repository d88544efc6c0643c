"""Obstacle geometry: signed distances against closed forms, and map checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ackermann.core.geometry import MapError, make_map, make_obstacle, polygon_signed_distance


def test_circle_signed_distance():
    ob = make_obstacle({"name": "c", "type": "circle", "center": [1, 2], "radius": 0.5})
    pts = np.array([[1, 2], [2, 2], [1, 2.5], [1.3, 2.4]])
    assert ob.signed_distance(pts) == pytest.approx([-0.5, 0.5, 0.0, 0.0], abs=1e-12)


def test_rectangle_signed_distance_and_rotation():
    ob = make_obstacle(
        {"name": "r", "type": "rectangle", "center": [0, 0], "size": [2, 1], "angle_deg": 90}
    )
    # rotated by 90 deg: 1 wide in x, 2 tall in y
    pts = np.array([[0, 0], [1.5, 0], [0, 3], [1.5, 2]])
    assert ob.signed_distance(pts) == pytest.approx([-0.5, 1.0, 2.0, math.hypot(1, 1)], abs=1e-12)


def test_polygon_winding_does_not_matter():
    cw = [[0, 0], [0, 1], [1, 1], [1, 0]]
    a = make_obstacle({"name": "a", "type": "polygon", "vertices": cw})
    b = make_obstacle({"name": "b", "type": "polygon", "vertices": cw[::-1]})
    pts = np.array([[0.5, 0.5], [2, 0.5], [0.5, -0.25]])
    assert a.signed_distance(pts) == pytest.approx(b.signed_distance(pts))
    assert a.signed_distance(pts) == pytest.approx([-0.5, 1.0, 0.25])


def test_ellipse_polygon_hugs_the_ellipse():
    a, b, ang = 0.8, 0.3, 30.0
    ob = make_obstacle(
        {"name": "e", "type": "ellipse", "center": [1, -1], "axes": [a, b], "angle_deg": ang}
    )
    th = np.linspace(0, 2 * math.pi, 1000)
    c, s = math.cos(math.radians(ang)), math.sin(math.radians(ang))
    ex, ey = a * np.cos(th), b * np.sin(th)
    pts = np.column_stack([1 + c * ex - s * ey, -1 + s * ex + c * ey])
    d = ob.signed_distance(pts)
    assert np.all(d >= -1e-12)  # vertices on the ellipse: the polygon is inside it
    assert d.max() < a * (1 - math.cos(math.pi / 96)) * 1.01 + 1e-12


@pytest.mark.parametrize(
    "spec, message",
    [
        ({"type": "circle", "center": [0, 0], "radius": 0}, "radius must be > 0"),
        ({"type": "rectangle", "center": [0, 0], "size": [1, 0]}, "both size must be > 0"),
        ({"type": "polygon", "vertices": [[0, 0], [1, 1]]}, "at least 3 distinct vertices"),
        ({"type": "polygon", "vertices": [[0, 0], [1, 1], [2, 2]]}, "degenerate polygon"),
        ({"type": "polygon", "vertices": [[0, 0], [1, 1], [1, 0], [0, 1]]}, "edges 0 and 2 cross"),
        ({"type": "hexagon", "center": [0, 0]}, "type must be one of"),
        ({"type": "circle", "center": [0], "radius": 1}, "'center' must be two numbers"),
    ],
)
def test_degenerate_shapes_are_refused(spec, message):
    with pytest.raises(MapError, match=message):
        make_obstacle(dict(spec, name="O9"))


def test_start_goal_checks():
    ring = [{"type": "circle", "center": [0.3, 0], "radius": 0.2}]
    with pytest.raises(MapError, match="start .* too close to obstacle O1"):
        make_map("m", [0, 0], [5, 0], ring, keep_out=0.3)
    inside = [{"type": "circle", "center": [5, 0], "radius": 0.5}]
    with pytest.raises(MapError, match="goal .* inside obstacle O1"):
        make_map("m", [0, 0], [5, 0], inside, keep_out=0.3)
    with pytest.raises(MapError, match="at least 1 m apart"):
        make_map("m", [0, 0], [0.5, 0], [], keep_out=0.3)
    twins = [{"name": "A", "type": "circle", "center": [2, 2], "radius": 0.2}] * 2
    with pytest.raises(MapError, match="names must be unique"):
        make_map("m", [0, 0], [5, 0], twins, keep_out=0.3)


def test_a_polygon_closed_on_its_first_vertex_is_fine():
    closed = [[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]
    ob = make_obstacle({"name": "q", "type": "polygon", "vertices": closed})
    assert len(ob.vertices) == 4
    assert ob.signed_distance(np.array([[2.0, 0.5]]))[0] == pytest.approx(1.0)


def test_non_mapping_entries_are_refused():
    with pytest.raises(MapError, match="obstacle 1 must be a mapping"):
        make_map("m", [0, 0], [5, 0], ["foo"], keep_out=0.3)
    with pytest.raises(MapError, match="obstacles must be a list"):
        make_map("m", [0, 0], [5, 0], "foo", keep_out=0.3)


def _naive_polygon_distance(vertices, points):
    """One edge at a time, one point at a time: the plain version the vectorized one must
    equal exactly."""
    out = []
    for px, py in np.asarray(points, dtype=float).reshape(-1, 2):
        best, inside = math.inf, False
        for k in range(len(vertices)):
            (ax, ay), (bx, by) = vertices[k], vertices[(k + 1) % len(vertices)]
            ex, ey = bx - ax, by - ay
            t = min(max(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
            best = min(best, float(np.hypot(px - ax - t * ex, py - ay - t * ey)))
            if (ay > py) != (by > py) and px < ax + (py - ay) * ex / ey:
                inside = not inside
        out.append(-best if inside else best)
    return np.array(out)


def test_the_polygon_distance_equals_its_naive_twin():
    rng = np.random.default_rng(3)
    for spec in (
        {"type": "ellipse", "center": [0.2, -0.1], "axes": [0.5, 0.3], "angle_deg": 9},
        {"type": "polygon", "vertices": [[0, 0], [2, 0], [2, 1], [1, 0.4], [0, 1]]},
    ):
        ob = make_obstacle(dict(spec, name="x"))
        pts = np.vstack([rng.normal(size=(400, 2)), ob.vertices])
        assert np.array_equal(
            polygon_signed_distance(ob.vertices, pts), _naive_polygon_distance(ob.vertices, pts)
        )
        assert polygon_signed_distance(ob.vertices, pts[:400].reshape(2, 200, 2)).shape == (2, 200)


def _crowded_map(count):
    rng = np.random.default_rng(4)
    obstacles = []
    for i in range(count):
        c = [float(v) for v in rng.uniform(1, 14, size=2)]
        angle = float(rng.uniform(0, 180))
        obstacles.append(
            [
                {"type": "circle", "center": c, "radius": 0.1},
                {"type": "rectangle", "center": c, "size": [0.2, 0.1], "angle_deg": angle},
                {"type": "ellipse", "center": c, "axes": [0.12, 0.08], "angle_deg": angle},
            ][i % 3 if i % 8 == 0 else i % 2]
        )
    return make_map("crowded", [0, 0], [15, 15], obstacles, keep_out=0.0, bounds=[-1, -1, 16, 16])


def test_a_capped_distance_is_exact_below_the_cap_and_visits_only_the_neighbourhoods(monkeypatch):
    """The planner's distance field of a map of many small obstacles: exact below the cap,
    the cap beyond it, and each obstacle visits only the points within the cap of it (the
    cost grows with the obstacles' neighbourhoods, not obstacles x the whole grid)."""
    from ackermann.core.geometry import Obstacle

    m = _crowded_map(40)
    xs, ys = np.arange(-1.0, 16.0, 0.15), np.arange(-1.0, 16.0, 0.15)
    gx, gy = np.meshgrid(xs, ys)
    exact = m.signed_distance(np.stack([gx, gy], axis=-1))
    cap = 0.5
    assert np.array_equal(m.distance_grid(xs, ys, cap), np.minimum(exact, cap))
    pts = np.stack([gx, gy], axis=-1)[::7, ::3]
    assert np.array_equal(m.signed_distance(pts, cap=cap), np.minimum(exact[::7, ::3], cap))
    visited = []
    real = Obstacle.signed_distance
    monkeypatch.setattr(
        Obstacle,
        "signed_distance",
        lambda self, p: visited.append(np.asarray(p).size // 2) or real(self, p),
    )
    m.distance_grid(xs, ys, cap)
    assert len(visited) == 40 and sum(visited) < 0.05 * 40 * gx.size
    empty = make_map("empty", [0, 0], [5, 5], [], keep_out=0.0)  # no obstacles, no walls
    assert np.all(empty.distance_grid(xs, ys, cap) == np.inf)  # as uncapped
