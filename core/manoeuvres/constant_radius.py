"""``constant_radius``: steady-state cornering on a circle with a slow speed ramp (after
ISO 4138's constant-radius method), and the understeer gradient from it.

Closed loop: the tracker holds the CG on a circle of ``radius`` (counter-clockwise for the
left run, clockwise for the right) while the reference speed ramps from ``start_speed`` to
``end_speed`` over the run. On a circle the steering angle needed is l/R plus the understeer
gradient times the lateral acceleration, so the gradient is the slope of a straight line
fitted to (lateral acceleration, steering angle) once the start's transient has passed. The
angle fitted is the servo angle delta less the no-slip angle of the circle actually driven,
atan(l / sqrt(R_d^2 - l_r^2)) with R_d = V / r from the CG's speed and the yaw rate, so that a
tracker that lets the radius drift as the speed rises does not read as understeer:

- ``understeer_gradient`` [deg/(m/s^2)]: that slope, against the CG's body-lateral
  acceleration, over ``settle_time`` .. the end where the lateral acceleration is at most
  ``fit_lateral_acceleration`` (positive: understeer; zero for the no-slip plant, whose
  steering angle on a circle does not depend on speed);
- ``steer_at_zero`` [deg]: the servo angle's own line at zero lateral acceleration (the
  circle's geometric angle, less any misalignment);
- ``steer_offset`` [deg]: the first line's value there, the servo angle beyond the geometric
  one (minus the misalignment on the no-slip plant, mirrored for the right run);
- ``max_lateral_acceleration`` [m/s^2]: the largest lateral acceleration of the run (a 0.5-s
  moving average);
- ``rms_radius_error`` [m]: the CG's distance from the circle's centre less the radius, RMS
  over the fitted samples.

The linear single-track model predicts the gradient m/l (l_r/C_f - l_f/C_r) with C_r the
rear axle's stiffness (both wheels): the slip plant's value at low lateral acceleration
(tested).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ackermann.core.geometry import ObstacleMap
from ackermann.core.params import ParameterError, RobotParams, check_range
from ackermann.core.planner import Reference

from .signals import Signals

AVERAGE_SPAN = 0.5  # [s] moving average of the lateral acceleration's peak
MIN_SPREAD = 0.05  # [m/s^2] the least range of lateral accelerations the fit takes
MIN_RAMP = 0.05  # [m/s] the least difference of end_speed and start_speed


@dataclass(frozen=True)
class ConstantRadius:
    """Settings of the constant-radius test (the ``scenario`` keys of
    ``scenario=constant_radius``)."""

    name: ClassVar[str] = "constant_radius"
    loop: ClassVar[str] = "closed"
    METRICS: ClassVar[tuple[str, ...]] = (
        "understeer_gradient",
        "steer_at_zero",
        "steer_offset",
        "max_lateral_acceleration",
        "rms_radius_error",
    )
    HEADLINE: ClassVar[tuple[str, ...]] = (
        "understeer_gradient",
        "steer_offset",
        "rms_radius_error",
    )  # shown first
    LABELS: ClassVar[dict[str, tuple[str, str]]] = {  # each metric's words and unit
        "understeer_gradient": ("understeer gradient", "deg/(m/s²)"),
        "steer_at_zero": ("steering angle at zero lateral acceleration", "deg"),
        "steer_offset": ("steering offset", "deg"),
        "max_lateral_acceleration": ("largest lateral acceleration", "m/s²"),
        "rms_radius_error": ("RMS radius error", "m"),
    }

    radius: float = 1.0  # [m] of the CG's circle
    start_speed: float = 0.3  # [m/s] reference speed at t = 0 (also the start's)
    end_speed: float = 1.1  # [m/s] reference speed at the run's end (ramped linearly)
    settle_time: float = 5.0  # [s] the start's transient, left out of the fit
    fit_lateral_acceleration: float = 1.0  # [m/s^2] the fit's upper end (the linear range)

    def __post_init__(self) -> None:
        check_range(self, "radius", 0.0, 1000.0, low_open=True)
        check_range(self, "start_speed", 0.0, 2.0, low_open=True)
        check_range(self, "end_speed", 0.0, 2.0, low_open=True)
        check_range(self, "settle_time", 0.0, 3600.0)
        check_range(self, "fit_lateral_acceleration", 0.0, 100.0, low_open=True)
        if abs(self.end_speed - self.start_speed) < MIN_RAMP:
            raise ParameterError(
                "end_speed",
                f"must differ from start_speed by at least {MIN_RAMP:g} m/s (the gradient is a "
                f"slope over a range of speeds; got {self.start_speed:g} and {self.end_speed:g})",
            )

    @property
    def entry_speed(self) -> float:
        """[m/s] the robot's speed at the start."""
        return self.start_speed

    def check(self, robot: RobotParams, duration: float, dt: float) -> None:
        """ParameterError (its key) for a circle the robot cannot steer or a run too short
        to fit."""
        needed = math.degrees(
            math.atan(
                robot.wheelbase / math.sqrt(max(self.radius**2 - robot.rear_distance**2, 1e-300))
            )
        )
        if self.radius <= robot.rear_distance or needed > robot.max_steer_deg:
            raise ParameterError(
                "radius",
                f"({self.radius:g} m) needs more steering than robot.max_steer_deg "
                f"({robot.max_steer_deg:g} deg) allows",
            )
        low, high = sorted((self.start_speed, self.end_speed))
        span = min(high**2 / self.radius, self.fit_lateral_acceleration) - low**2 / self.radius
        if span < MIN_SPREAD:
            raise ParameterError(
                "radius",
                f"({self.radius:g} m) and the speeds {self.start_speed:g} .. {self.end_speed:g} "
                f"m/s span {max(span, 0.0):.3g} m/s^2 of lateral acceleration below "
                f"fit_lateral_acceleration; the fit needs at least {MIN_SPREAD:g}",
            )
        if duration < self.settle_time + 100 * dt:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must exceed the constant-radius test's settle_time "
                f"({self.settle_time:g} s) by at least 100 steps",
            )

    def course(self, name: str, robot: RobotParams, direction: int) -> ObstacleMap:
        """The open ground of one run (``direction`` +1 left, -1 right): start at the origin
        heading +x, the goal a quarter turn on."""
        r = self.radius
        return ObstacleMap(name=name, start=(0.0, 0.0), goal=(r, direction * r), obstacles=())

    def reference(
        self, robot: RobotParams, dt: float, duration: float, direction: int
    ) -> Reference:
        """The circle at the ramped speed, sampled every ``dt`` (``direction`` +1: centre
        (0, R), counter-clockwise; -1: mirrored)."""
        n = int(round(duration / dt))
        t = dt * np.arange(n)
        accel = (self.end_speed - self.start_speed) / duration
        v = self.start_speed + accel * t
        s = self.start_speed * t + 0.5 * accel * t * t
        r = self.radius
        theta = s / r
        c, n_ = np.cos(theta), np.sin(theta)
        values = np.column_stack(
            [
                r * n_,
                direction * r * (1.0 - c),
                v * c,
                direction * v * n_,
                accel * c - v * v / r * n_,
                direction * (accel * n_ + v * v / r * c),
            ]
        )
        arc = np.linspace(0.0, float(s[-1]), max(int(s[-1] / 0.01), 2))
        path = np.column_stack([r * np.sin(arc / r), direction * r * (1 - np.cos(arc / r))])
        return Reference(
            t=t,
            values=values,
            path=path,
            s=arc,
            arrival_time=float(t[-1]),
            goal_time=0.5 * math.pi * r / max(self.start_speed, 1e-9),
        )

    def metrics(self, s: Signals, robot: RobotParams) -> dict[str, float]:
        """The metrics of one (mirrored) run."""
        speed = np.hypot(np.gradient(s.x, s.t, edge_order=2), np.gradient(s.y, s.t, edge_order=2))
        curvature = s.yaw_rate / np.maximum(speed, 1e-9)
        # the no-slip angle of the path the robot actually drives: l kappa / sqrt(1 - (l_r
        # kappa)^2) = l / sqrt(R^2 - l_r^2) for R = 1 / kappa
        lr_k = np.clip(robot.rear_distance * curvature, -0.999, 0.999)
        geometric = np.arctan(robot.wheelbase * curvature / np.sqrt(1.0 - lr_k * lr_k))
        excess = s.delta - geometric
        # from the settling to the first sample beyond the fit's lateral acceleration (a robot
        # whose grip gives way below it again does not come back into the fit)
        beyond = np.flatnonzero(
            (s.t >= self.settle_time) & ~(s.a_lat <= self.fit_lateral_acceleration)
        )
        end = s.t[beyond[0]] if beyond.size else np.inf
        window = (s.t >= self.settle_time) & (s.t < end)
        window &= np.isfinite(s.a_lat) & np.isfinite(excess)
        n = max(1, int(round(AVERAGE_SPAN / (s.t[1] - s.t[0]))))
        smooth = np.convolve(s.a_lat, np.ones(n) / n, mode="valid")
        out = dict.fromkeys(self.METRICS, math.nan)
        out["max_lateral_acceleration"] = float(np.max(smooth)) if smooth.size else math.nan
        if np.count_nonzero(window) < 10 or np.ptp(s.a_lat[window]) < MIN_SPREAD:
            return out  # no range of lateral accelerations to fit a slope to
        try:
            slope, offset = np.polyfit(s.a_lat[window], excess[window], 1)
            intercept = np.polyfit(s.a_lat[window], s.delta[window], 1)[1]
        except np.linalg.LinAlgError:
            return out
        distance = np.hypot(s.x[window], s.y[window] - self.radius)
        out["understeer_gradient"] = math.degrees(slope)
        out["steer_at_zero"] = math.degrees(intercept)
        out["steer_offset"] = math.degrees(offset)
        out["rms_radius_error"] = float(np.sqrt(np.mean((distance - self.radius) ** 2)))
        return out
