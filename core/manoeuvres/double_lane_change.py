"""``double_lane_change``: the ISO 3888-1 cone track, scaled to the robot, driven closed loop.

The track (ISO 3888-1:2018, its lengths and the fixed parts of its widths times ``scale``;
W is the robot's width, its track b):

| section | length | lane width | lane |
|---|---|---|---|
| 1 entry | 15 m | 1.1 W + 0.25 m | centred on the start line |
| 2 | 30 m | (open) | |
| 3 side lane | 25 m | W + 1 m | its near cone line 3.5 m across from section 1's |
| 4 | 25 m | (open) | |
| 5, 6 exit | 15 + 15 m | 1.3 W + 0.25 m | its near cone line in line with section 1's |

Our reading where the standard's drawing leaves room: lane widths run between the cones'
centres, the 3.5-m offset runs between the two lanes' cone lines on the side the robot
leaves from (the right-hand line for the left-first run), and cones stand every
``cone_spacing`` (times ``scale``) along each gated section, both ends included. Each cone
is a circle of ``cone_radius``: a cone is hit when the robot's footprint touches it.

The reference runs along the lane centres at the entry speed, straight through the gated
sections and over each open one by a quintic step (zero slope and curvature at both ends);
the robot starts on it ``approach`` before the track at the entry speed. The left run
changes to the left first; the right run is its mirror image. Metrics, over the track:

- ``cones_hit`` [-]: cones the footprint touched;
- ``lane_departures`` [-]: gated sections (of the three) where the CG left the lane between
  their cone lines (a robot that slips between cones, or skips the side lane, does);
- ``passed`` = 1 when neither happened (0 otherwise);
- ``max_error`` [m]: the CG's largest distance from the reference point;
- ``max_lateral_acceleration`` [m/s^2] and ``max_yaw_rate`` [rad/s]: their largest size;
- ``min_cone_clearance`` [m]: the footprint's least distance to a cone (negative: a hit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ackermann.core.contact import footprint_clearance
from ackermann.core.geometry import ObstacleMap, make_obstacle
from ackermann.core.params import ParameterError, RobotParams, check_range
from ackermann.core.planner import Reference

from .signals import Signals

# ISO 3888-1 in metres (before ``scale``): section ends along the track
SECTIONS = (0.0, 15.0, 45.0, 70.0, 95.0, 125.0)
OFFSET = 3.5  # [m] the side lane's near cone line across from the entry's
CONSTANT = {1: 0.25, 3: 1.0, 5: 0.25}  # [m] the fixed part of each gated lane's width
FACTOR = {1: 1.1, 3: 1.0, 5: 1.3}  # times the vehicle's width


def smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The quintic 10u^3 - 15u^4 + 6u^5 on [0, 1] (clipped outside) and its first two
    derivatives in u."""
    u = np.clip(u, 0.0, 1.0)
    return (
        u**3 * (10 - 15 * u + 6 * u * u),
        30 * u * u * (1 - u) ** 2,
        60 * u * (1 - u) * (1 - 2 * u),
    )


@dataclass(frozen=True)
class DoubleLaneChange:
    """Settings of the double lane change (the ``scenario`` keys of
    ``scenario=double_lane_change``)."""

    name: ClassVar[str] = "double_lane_change"
    loop: ClassVar[str] = "closed"
    METRICS: ClassVar[tuple[str, ...]] = (
        "cones_hit",
        "lane_departures",
        "passed",
        "max_error",
        "max_lateral_acceleration",
        "max_yaw_rate",
        "min_cone_clearance",
    )
    HEADLINE: ClassVar[tuple[str, ...]] = (
        "passed",
        "min_cone_clearance",
        "max_error",
    )  # shown first
    LABELS: ClassVar[dict[str, tuple[str, str]]] = {  # each metric's words and unit
        "cones_hit": ("cones hit", "-"),
        "lane_departures": ("lane departures", "-"),
        "passed": ("passed", "-"),
        "max_error": ("largest tracking error", "m"),
        "max_lateral_acceleration": ("largest lateral acceleration", "m/s²"),
        "max_yaw_rate": ("largest yaw rate", "rad/s"),
        "min_cone_clearance": ("smallest cone clearance", "m"),
    }

    entry_speed: float = 1.0  # [m/s] the reference's speed, and the robot's at the start
    scale: float = 0.1  # [-] the standard's lengths times this (0.1: a 12.5-m track)
    approach: float = 2.0  # [m] straight ahead before the track's first cones
    cone_spacing: float = 2.5  # [m] between cones along a gated section (before ``scale``)
    cone_radius: float = 0.005  # [m] each cone's footprint circle

    def __post_init__(self) -> None:
        check_range(self, "entry_speed", 0.0, 2.0, low_open=True)
        check_range(self, "scale", 0.0, 10.0, low_open=True)
        check_range(self, "approach", 0.0, 100.0)
        check_range(self, "cone_spacing", 0.0, 125.0, low_open=True)
        check_range(self, "cone_radius", 0.0, 1.0)

    @property
    def length(self) -> float:
        """[m] of the track, first cone to last."""
        return SECTIONS[-1] * self.scale

    def lanes(self, robot: RobotParams) -> dict[int, tuple[float, float]]:
        """Each gated section's cone lines (right, left) [m] across the track, left-first."""
        width = robot.track
        w = {k: FACTOR[k] * width + CONSTANT[k] * self.scale for k in FACTOR}
        right1 = -0.5 * w[1]
        right3 = right1 + OFFSET * self.scale
        return {1: (right1, -right1), 3: (right3, right3 + w[3]), 5: (right1, right1 + w[5])}

    def check(self, robot: RobotParams, duration: float, dt: float) -> None:
        """ParameterError (its key) for cones that close a lane to the robot or a run too
        short to clear the track."""
        room = min(right_left[1] - right_left[0] for right_left in self.lanes(robot).values())
        room = 0.5 * (room - robot.track)  # the narrowest lane's margin each side [m]
        if self.cone_radius >= room:
            raise ParameterError(
                "cone_radius",
                f"({self.cone_radius:g} m) must be below the narrowest lane's margin beside the "
                f"robot ({room:.3g} m at scale {self.scale:g})",
            )
        need = (self.approach + self.length + robot.rear_distance) / self.entry_speed
        if duration < need + 10 * dt:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must let the robot clear the track at the entry speed: at "
                f"least {need + 10 * dt:.3g} s",
            )

    def cones(self, robot: RobotParams, direction: int) -> np.ndarray:
        """``(N, 2)`` the cones' centres [m] (``direction`` +1: left first; -1: mirrored)."""
        lanes = self.lanes(robot)
        out = []
        for k, (i0, i1) in ((1, (0, 1)), (3, (2, 3)), (5, (4, 5))):
            x0, x1 = SECTIONS[i0] * self.scale, SECTIONS[i1] * self.scale
            n = max(int(round((x1 - x0) / (self.cone_spacing * self.scale))), 1)
            for x in np.linspace(x0, x1, n + 1):
                for y in lanes[k]:
                    out.append((x, direction * y))
        return np.array(out)

    def course(self, name: str, robot: RobotParams, direction: int) -> ObstacleMap:
        """The cone track of one run, the start ``approach`` before it."""
        obstacles = tuple(
            make_obstacle(
                {
                    "name": f"cone{i + 1}",
                    "type": "circle",
                    "center": [x, y],
                    "radius": max(self.cone_radius, 1e-6),
                }
            )
            for i, (x, y) in enumerate(self.cones(robot, direction))
        )
        return ObstacleMap(
            name=name,
            start=(-self.approach, 0.0),
            goal=(self.length + self.approach, direction * self._centre(robot, 5)),
            obstacles=obstacles,
        )

    def _centre(self, robot: RobotParams, k: int) -> float:
        right, left = self.lanes(robot)[k]
        return 0.5 * (right + left)

    def lateral(
        self, robot: RobotParams, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference's lateral position y(x) [m], dy/dx and d2y/dx2 (left first)."""
        sc = self.scale
        c3, c5 = self._centre(robot, 3), self._centre(robot, 5)
        l2 = (SECTIONS[2] - SECTIONS[1]) * sc
        l4 = (SECTIONS[4] - SECTIONS[3]) * sc
        a, da, dda = smoothstep((x - SECTIONS[1] * sc) / l2)
        b, db, ddb = smoothstep((x - SECTIONS[3] * sc) / l4)
        y = c3 * a + (c5 - c3) * b
        return y, c3 * da / l2 + (c5 - c3) * db / l4, c3 * dda / l2**2 + (c5 - c3) * ddb / l4**2

    def reference(
        self, robot: RobotParams, dt: float, duration: float, direction: int
    ) -> Reference:
        """The lane centres at the entry speed, sampled every ``dt`` (the path runs on
        straight past the exit for as long as the run lasts)."""
        n = int(round(duration / dt))
        t = dt * np.arange(n)
        v = self.entry_speed
        end = -self.approach + v * duration + 1.0
        xs = np.linspace(-self.approach, end, max(int((end + self.approach) / 0.001), 2) + 1)
        _, slope, _ = self.lateral(robot, xs)
        seg = 0.5 * (np.hypot(1, slope[1:]) + np.hypot(1, slope[:-1])) * np.diff(xs)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        x = np.interp(v * t, arc, xs)
        y, dy, ddy = self.lateral(robot, x)
        x_dot = v / np.hypot(1.0, dy)
        x_ddot = -v * dy * ddy / (1.0 + dy * dy) ** 1.5 * x_dot
        y_dot = dy * x_dot
        y_ddot = ddy * x_dot**2 + dy * x_ddot
        values = np.column_stack(
            [x, direction * y, x_dot, direction * y_dot, x_ddot, direction * y_ddot]
        )
        path_y, _, _ = self.lateral(robot, xs)
        path = np.column_stack([xs, direction * path_y])
        return Reference(
            t=t,
            values=values,
            path=path,
            s=arc,
            arrival_time=float(t[-1]),
            goal_time=(self.approach + self.length) / v,
        )

    def metrics(self, s: Signals, robot: RobotParams) -> dict[str, float]:
        """The metrics of one (mirrored) run, from the footprint's front reaching the first
        cones to its rear passing the last ones."""
        x = s.x - self.approach  # along the track (the run starts ``approach`` before it)
        on = (x + robot.front_distance >= 0.0) & (x - robot.rear_distance <= self.length)
        on &= np.isfinite(x)
        idx = np.flatnonzero(on)
        if not idx.size:  # it never reached the track: not passed, nothing measured
            return dict.fromkeys(self.METRICS, math.nan) | {"passed": 0.0}
        k = slice(int(idx[0]), int(idx[-1]) + 1)
        poses = np.ascontiguousarray(np.column_stack([x[k], s.y[k], s.psi[k]]))
        cones = self.cones(robot, +1)
        rear, front, half = robot.rear_distance, robot.front_distance, 0.5 * robot.track
        empty_edges, starts = np.zeros((0, 4)), np.zeros(1, dtype=np.int64)
        least = np.empty(len(cones))
        for j, (cx, cy) in enumerate(cones):
            circle = np.array([[cx, cy, self.cone_radius]])
            least[j] = float(
                np.min(footprint_clearance(poses, rear, front, half, circle, empty_edges, starts))
            )
        hit = int(np.count_nonzero(least < 0.0))
        departures = 0
        for lane, (i0, i1) in ((1, (0, 1)), (3, (2, 3)), (5, (4, 5))):
            right, left = self.lanes(robot)[lane]
            inside = (x >= SECTIONS[i0] * self.scale) & (x <= SECTIONS[i1] * self.scale)
            y = s.y[inside]
            departures += int(bool(np.any((y < right) | (y > left))) or not y.size)
        return {
            "cones_hit": float(hit),
            "lane_departures": float(departures),
            "passed": 1.0 if hit == 0 and departures == 0 else 0.0,
            "max_error": _largest(s.error[k]),
            "max_lateral_acceleration": _largest(np.abs(s.a_lat[k])),
            "max_yaw_rate": _largest(np.abs(s.yaw_rate[k])),
            "min_cone_clearance": float(np.min(least)),
        }


def _largest(values: np.ndarray) -> float:
    """The largest finite value; NaN where there is none."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan
