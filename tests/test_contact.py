"""Bumper rays and footprint clearance against hand-computed geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ackermann.core.contact import (
    FIELD_OF_VIEW_DEG,
    MAX_RANGE,
    N_BUMPER,
    blocks_near,
    bumper_ranges,
    edge_blocks,
    edges_near,
    fan_of,
    footprint_clearance,
    pack_obstacles,
    ray_fan,
    ray_fan_blocks,
    wall_edges,
)
from ackermann.core.geometry import make_map
from ackermann.core.params import RobotParams

R = RobotParams()


def _map(obstacles):
    return make_map("t", [-5.0, -5.0], [5.0, 5.0], obstacles, keep_out=0.1)


def _clearance(m, poses):
    c, e, s = pack_obstacles(m)
    return footprint_clearance(
        np.asarray(poses, dtype=float), R.rear_distance, R.front_distance, R.track / 2, c, e, s
    )


def test_footprint_clearance_to_a_circle_ahead_and_beside():
    m = _map([{"type": "circle", "center": [R.front_distance + 0.5, 0.0], "radius": 0.2}])
    assert _clearance(m, [[0, 0, 0]])[0] == pytest.approx(0.3, abs=1e-12)
    # turned by 90 degrees the circle is beside the robot: distance to the side face
    side = math.hypot(R.front_distance + 0.5, 0) - R.track / 2 - 0.2
    assert _clearance(m, [[0, 0, math.pi / 2]])[0] == pytest.approx(side, abs=1e-12)
    # and overlapping by 5 cm reads -0.05
    assert _clearance(m, [[0.35, 0, 0]])[0] == pytest.approx(-0.05, abs=1e-12)


def test_footprint_clearance_to_a_polygon():
    square = [[1.0, -0.5], [2.0, -0.5], [2.0, 0.5], [1.0, 0.5]]
    m = _map([{"type": "polygon", "vertices": square}])
    assert _clearance(m, [[0, 0, 0]])[0] == pytest.approx(1.0 - R.front_distance, abs=1e-12)
    # a corner of the footprint inside the square: depth of that corner
    d = _clearance(m, [[1.0 - R.front_distance + 0.04, 0.0, 0.0]])[0]
    assert d == pytest.approx(-0.04, abs=1e-12)
    # a thin bar crossing the footprint without a vertex inside it still collides
    bar = [[-2.0, -0.01], [2.0, -0.01], [2.0, 0.01], [-2.0, 0.01]]
    assert _clearance(_map([{"type": "polygon", "vertices": bar}]), [[0, 0, 0.3]])[0] < 0


def test_polygons_far_from_the_footprint_are_skipped_without_changing_the_clearance():
    """The clearance to several obstacles is exactly the least of the clearances to each
    alone (where nothing is skipped): poses near, touching and inside each of them."""
    obstacles = [
        {"type": "circle", "center": [-2.0, 2.0], "radius": 0.4},
        {"type": "polygon", "vertices": [[1.0, -0.5], [2.0, -0.5], [2.0, 0.5], [1.0, 0.5]]},
        {"type": "polygon", "vertices": [[-3.0, -3.0], [-1.0, -2.5], [-2.0, -1.0]]},
        {"type": "polygon", "vertices": [[2.5, 2.0], [3.5, 2.2], [3.0, 3.5], [2.4, 3.0]]},
    ]
    rng = np.random.default_rng(3)
    centres = np.array([[-2.0, 2.0], [1.5, 0.0], [-2.0, -2.2], [3.0, 2.7], [0.0, 0.0]])
    poses = np.column_stack(
        [
            centres[rng.integers(0, 5, 2000)] + rng.normal(0, 0.6, (2000, 2)),
            rng.uniform(-math.pi, math.pi, 2000),
        ]
    )
    together = _clearance(_map(obstacles), poses)
    alone = np.min([_clearance(_map([o]), poses) for o in obstacles], axis=0)
    assert (together < 0).any() and (together > 0.5).any()  # overlaps and free poses both
    np.testing.assert_array_equal(together, alone)


def test_edges_no_ray_can_reach_are_left_out_without_changing_the_ranges():
    """The agent's observation tests only the edges within a ray's reach of the bumper: its
    ranges equal the full test's at poses near, facing and far from every obstacle."""
    m = _map(
        [
            {"type": "polygon", "vertices": [[1.0, -0.5], [2.0, -0.5], [2.0, 0.5], [1.0, 0.5]]},
            {"type": "polygon", "vertices": [[-3.0, -3.0], [-1.0, -2.5], [-2.0, -1.0]]},
            {"type": "circle", "center": [-2.0, 2.0], "radius": 0.4},
        ]
    )
    c, e, _ = pack_obstacles(m)
    edges = np.ascontiguousarray(np.vstack([e, wall_edges(m)]))
    fov = math.radians(FIELD_OF_VIEW_DEG)
    rng = np.random.default_rng(5)
    poses = np.column_stack([rng.uniform(-4.5, 4.5, (500, 2)), rng.uniform(-math.pi, math.pi, 500)])
    full = bumper_ranges(poses, R.front_distance, R.bumper_width, fov, MAX_RANGE, c, edges)
    near = np.empty(edges.shape[0], dtype=bool)
    row = np.empty(N_BUMPER)
    left_out = 0
    reach = 0.5 * R.bumper_width + MAX_RANGE
    for k, (x, y, psi) in enumerate(poses):
        edges_near(x, y, psi, R.front_distance, reach, edges, near)
        left_out += (~near).sum()
        ray_fan(x, y, psi, R.front_distance, R.bumper_width, fov, MAX_RANGE, c, edges, near, row)
        np.testing.assert_array_equal(row, full[k])
    assert (full < MAX_RANGE).any() and left_out > 0.5 * poses.shape[0] * edges.shape[0]


@pytest.mark.parametrize("name", ["shapes", "dense"])
def test_edges_visited_by_block_give_the_full_ranges(name):
    """The agent's rays visit a polygon's edges in blocks of eight, skipping a block whose
    bounding circle is out of the bumper's reach, behind it or off the ray before its nearest
    hit, and meet the arena walls by two divisions: on each shipped map,
    at poses all over it, the ranges equal the full test's (to 1e-12 m: the rays' directions
    come by angle addition), and on the shapes map most blocks are skipped."""
    from importlib.resources import files

    import yaml

    spec = yaml.safe_load(files("ackermann.conf").joinpath(f"obstacles/{name}.yaml").read_text())
    m = make_map(
        name, spec["start"], spec["goal"], spec["obstacles"], keep_out=0.1,
        bounds=spec.get("bounds"),
    )  # fmt: skip
    c, e, starts = pack_obstacles(m)
    edges = np.ascontiguousarray(np.vstack([e, wall_edges(m)]))
    blocks, spans = edge_blocks(e, starts)
    bounds = np.array(m.bounds if m.bounds is not None else (np.nan,) * 4)
    # every edge lies inside its block's circle, and the blocks hold every edge once
    covered = []
    for (cx, cy, r), (j0, j1) in zip(blocks, spans, strict=True):
        ends = e[j0:j1].reshape(-1, 2)
        assert (np.hypot(ends[:, 0] - cx, ends[:, 1] - cy) <= r + 1e-12).all()
        covered.extend(range(j0, j1))
    assert covered == list(range(len(e)))
    fov = math.radians(FIELD_OF_VIEW_DEG)
    rng = np.random.default_rng(7)
    x0, y0, x1, y1 = m.bounds if m.bounds is not None else (-1.0, -1.0, 6.0, 6.0)
    x0, y0, x1, y1 = x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5  # (some poses outside the walls)
    poses = np.column_stack(
        [rng.uniform(x0, x1, 400), rng.uniform(y0, y1, 400), rng.uniform(-math.pi, math.pi, 400)]
    )
    full = bumper_ranges(poses, R.front_distance, R.bumper_width, fov, MAX_RANGE, c, edges)
    active = np.empty(blocks.shape[0], dtype=bool)
    row = np.empty(N_BUMPER)
    fan = fan_of(R.bumper_width, fov)
    skipped = 0
    reach = 0.5 * R.bumper_width + MAX_RANGE
    for k, (x, y, psi) in enumerate(poses):
        blocks_near(x, y, psi, R.front_distance, reach, blocks, active)
        skipped += (~active).sum()
        ray_fan_blocks(
            x, y, psi, R.front_distance, fan, MAX_RANGE, c, e, blocks, spans, active, bounds, row
        )
        np.testing.assert_allclose(row, full[k], rtol=0, atol=1e-12)
    assert (full < MAX_RANGE).any()
    if name == "shapes":  # (the dense map's circles are tested whole; its walls are one block)
        assert skipped > 0.3 * poses.shape[0] * blocks.shape[0]


def _ray_circle(o, d, c, r):
    f = o - c
    b = f @ d
    disc = b * b - (f @ f - r * r)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def test_bumper_rays_read_the_distance_to_a_circle():
    centre, radius = np.array([1.2, 0.3]), 0.4
    m = _map([{"type": "circle", "center": list(centre), "radius": radius}])
    c, e, _ = pack_obstacles(m)
    fov = math.radians(FIELD_OF_VIEW_DEG)
    ranges = bumper_ranges(
        np.array([[0.0, 0.0, 0.0]]), R.front_distance, R.bumper_width, fov, MAX_RANGE, c, e
    )[0]
    assert ranges.shape == (N_BUMPER,)
    hits = 0
    for i in range(N_BUMPER):
        frac = i / (N_BUMPER - 1) - 0.5
        origin = np.array([R.front_distance, -frac * R.bumper_width])
        ang = -frac * fov
        expected = min(
            _ray_circle(origin, np.array([math.cos(ang), math.sin(ang)]), centre, radius), MAX_RANGE
        )
        assert ranges[i] == pytest.approx(expected, abs=1e-12)
        hits += expected < MAX_RANGE
    assert 0 < hits < N_BUMPER  # some rays see it, the outer ones do not


def test_bumper_rays_read_the_distance_to_a_wall():
    """A straight wall x = 1 ahead: each ray's range is the wall distance over cos(angle)."""
    wall = [[1.0, -3.0], [1.5, -3.0], [1.5, 3.0], [1.0, 3.0]]
    m = _map([{"type": "polygon", "vertices": wall}])
    c, e, _ = pack_obstacles(m)
    fov = math.radians(FIELD_OF_VIEW_DEG)
    ranges = bumper_ranges(
        np.array([[0.0, 0.0, 0.0]]), R.front_distance, R.bumper_width, fov, 10.0, c, e
    )[0]
    angles = np.linspace(fov / 2, -fov / 2, N_BUMPER)  # sensor 0 at the left end
    expected = (1.0 - R.front_distance) / np.cos(angles)
    assert ranges == pytest.approx(expected, rel=1e-12)


def test_arena_walls_count_for_clearance_and_rays():
    from ackermann.core.contact import wall_edges
    from ackermann.core.evaluation import clearance_of, course_of

    m = make_map("w", [0.0, 0.0], [3.0, 0.0], [], keep_out=0.1, bounds=[-1.0, -1.0, 5.0, 1.0])
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.95, 0.0]])
    footprint = np.array([R.rear_distance, R.front_distance, R.track / 2])
    d = clearance_of(poses, footprint, course_of(m))
    # nearest: the rear corners to the wall x = -1 (0.86 m), the sides to y = +-1 (0.917 m)
    assert d[0] == pytest.approx(min(1.0 - R.rear_distance, 1.0 - R.track / 2))
    assert d[1] < 0  # the left side is through the wall
    ranges = bumper_ranges(
        np.array([[0.0, 0.0, math.pi / 2]]),
        R.front_distance,
        R.bumper_width,
        math.radians(FIELD_OF_VIEW_DEG),
        MAX_RANGE,
        np.zeros((0, 3)),
        wall_edges(m),
    )[0]
    assert ranges.min() == pytest.approx(1.0 - R.front_distance, rel=0.05)


def test_the_earlier_module_name_still_imports_the_same_functions():
    from ackermann.core import contact, sensors

    assert sensors.bumper_ranges is contact.bumper_ranges
    assert sensors.footprint_clearance is contact.footprint_clearance
    assert sensors.N_BUMPER == contact.N_BUMPER == 16
