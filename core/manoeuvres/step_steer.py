"""``step_steer``: the transient yaw response to a steering step (after ISO 7401).

Open loop, at a held drive voltage: the robot drives straight for ``settle_time`` (its speed
settles), then the steering command ramps the nominal steering angle to ``steer_angle_deg``
at ``steer_rate_command`` and holds it. Metrics of the yaw rate r (ISO 7401's names):

- ``yaw_rate_steady`` [rad/s]: the mean over the last ``steady_window`` of the run;
- ``response_time`` [s]: from the moment the nominal steering angle passes half its step
  (the standard's time origin) to r's first reaching 90% of its steady value;
- ``rise_time`` [s]: r from 10% to 90% of its steady value;
- ``overshoot`` [-]: peak r over steady r, minus 1 (0: none);
- ``settling_time`` [s]: from the same origin until r stays within 5% of its steady value;
- ``lateral_acceleration_steady`` [m/s^2]: the CG's body-lateral acceleration over the same
  window.

The steering input is the command u1 (a steering-rate command, the robot's actuator input):
the nominal servo would follow the ramp exactly; a lagging servo, a steering dead time or a
different gain per direction responds otherwise, and that is what the manoeuvre measures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ackermann.core.params import ParameterError, RobotParams, check_range

from .signals import Signals, crossing_time, mirrored_commands

SETTLE_BAND = 0.05  # settling: within 5% of the steady yaw rate


@dataclass(frozen=True)
class StepSteer:
    """Settings of the step steer (the ``scenario`` keys of ``scenario=step_steer``)."""

    name: ClassVar[str] = "step_steer"
    loop: ClassVar[str] = "open"
    METRICS: ClassVar[tuple[str, ...]] = (
        "yaw_rate_steady",
        "response_time",
        "rise_time",
        "overshoot",
        "settling_time",
        "lateral_acceleration_steady",
    )
    HEADLINE: ClassVar[tuple[str, ...]] = (
        "yaw_rate_steady",
        "response_time",
        "rise_time",
    )  # shown first
    LABELS: ClassVar[dict[str, tuple[str, str]]] = {  # each metric's words and unit
        "yaw_rate_steady": ("steady yaw rate", "rad/s"),
        "response_time": ("yaw-rate response time", "s"),
        "rise_time": ("yaw-rate rise time", "s"),
        "overshoot": ("yaw-rate overshoot", "-"),
        "settling_time": ("yaw-rate settling time", "s"),
        "lateral_acceleration_steady": ("steady lateral acceleration", "m/s²"),
    }

    drive_voltage: float = 4.0  # u2 [V] held throughout (~0.48 m/s on the derived robot)
    settle_time: float = 2.0  # [s] straight ahead before the step
    steer_angle_deg: float = 10.0  # [deg] the nominal steering step
    steer_rate_command: float = 4.0  # |u1| [rad/s] of the step's ramp
    steady_window: float = 1.0  # [s] at the run's end: the steady yaw rate's mean

    def __post_init__(self) -> None:
        check_range(self, "drive_voltage", 0.0, 100.0, low_open=True)
        check_range(self, "settle_time", 0.0, 600.0)
        check_range(self, "steer_angle_deg", 0.0, 90.0, low_open=True)
        check_range(self, "steer_rate_command", 0.0, 100.0, low_open=True)
        check_range(self, "steady_window", 0.0, 600.0, low_open=True)

    @property
    def ramp_time(self) -> float:
        """[s] of the steering ramp."""
        return math.radians(self.steer_angle_deg) / self.steer_rate_command

    @property
    def origin(self) -> float:
        """[s] the standard's time origin: the nominal steering angle at half its step."""
        return self.settle_time + 0.5 * self.ramp_time

    def check(self, robot: RobotParams, duration: float, dt: float) -> None:
        """ParameterError (its key) for a step the robot cannot make or a run too short to
        settle after it."""
        if self.steer_rate_command > robot.max_steer_rate_command:
            raise ParameterError(
                "steer_rate_command",
                f"must be <= robot.max_steer_rate_command ({robot.max_steer_rate_command:g} "
                f"rad/s); got {self.steer_rate_command:g}",
            )
        if self.steer_angle_deg > robot.max_steer_deg:
            raise ParameterError(
                "steer_angle_deg",
                f"must be <= robot.max_steer_deg ({robot.max_steer_deg:g}); got "
                f"{self.steer_angle_deg:g}",
            )
        need = self.settle_time + self.ramp_time + self.steady_window + 10 * dt
        if duration < need:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must cover the settling, the step and the steady window: "
                f"at least {need:.3g} s",
            )

    def commands(self, n_steps: int, dt: float) -> np.ndarray:
        """``(n_steps, 2, 2)``: row 0 steps to the left, row 1 to the right (mirrored). Each
        period's u1 is the nominal angle's change over it divided by dt, so the nominal
        servo's angle meets the ramp at every sample."""
        t = dt * np.arange(n_steps + 1)
        angle = np.radians(self.steer_angle_deg) * np.clip(
            (t - self.settle_time) / self.ramp_time, 0.0, 1.0
        )
        return mirrored_commands(angle, dt, self.drive_voltage)

    def metrics(self, s: Signals, robot: RobotParams) -> dict[str, float]:
        """The metrics of one (mirrored) run. The transient ones read the yaw rate's change
        from its value at the step (a misaligned robot already turns before it)."""
        t = s.t
        steady = t >= t[-1] - self.steady_window
        start = s.at(self.settle_time)
        r_ss = float(np.mean(s.yaw_rate[steady]))
        change = s.yaw_rate - s.yaw_rate[start]
        step = r_ss - float(s.yaw_rate[start])
        out = dict.fromkeys(self.METRICS, math.nan)
        out["yaw_rate_steady"] = r_ss
        out["lateral_acceleration_steady"] = float(np.mean(s.a_lat[steady]))
        if not math.isfinite(step) or step <= 0.0:
            return out  # no step response to time
        t10 = crossing_time(t, change, 0.1 * step, start)
        t90 = crossing_time(t, change, 0.9 * step, start)
        outside = np.flatnonzero(np.abs(change[start:] - step) > SETTLE_BAND * step)
        last = start + int(outside[-1]) + 1 if outside.size else start
        out["response_time"] = t90 - self.origin
        out["rise_time"] = t90 - t10
        out["overshoot"] = max(float(np.max(change[start:])) / step - 1.0, 0.0)
        out["settling_time"] = float(t[last]) - self.origin if last < len(t) else math.nan
        return out
