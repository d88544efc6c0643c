"""``sine_with_dwell``: the steering reversal of FMVSS 126 / UN R140, at the robot's scale.

Open loop, at a held drive voltage: after ``settle_time`` straight ahead (the beginning of
steer, BOS), the nominal steering angle follows A sin(2 pi f tau) for three quarters of a
period, holds -A for ``dwell``, and returns to zero over the last quarter (the completion of
steer, COS, 1/f + dwell after BOS). Metrics (the standard's, with its times as keys):

- ``yaw_rate_peak`` [rad/s]: the largest yaw rate between the reversal and COS, in the
  dwell's direction (the standard's second peak);
- ``yaw_rate_ratio_early`` [-]: the yaw rate ``ratio_time_early`` after COS over the peak
  (FMVSS 126: 1.0 s, at most 0.35 for a stable car); ``yaw_rate_ratio_late`` the same at
  ``ratio_time_late`` (1.75 s, at most 0.20);
- ``lateral_displacement`` [m]: the CG's displacement ``displacement_time`` after BOS
  (1.07 s) toward the first steer, across the heading it had at BOS;
- ``heading_change`` [rad]: the heading at the run's end relative to that at BOS (a robot
  that comes out straight ends near zero).

The steering input is the command u1, the nominal angle's rate: the nominal servo follows
the profile; a lagging or direction-dependent servo steers otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ackermann.core.params import ParameterError, RobotParams, check_range

from .signals import Signals, mirrored_commands


@dataclass(frozen=True)
class SineWithDwell:
    """Settings of the sine with dwell (the ``scenario`` keys of ``scenario=sine_with_dwell``)."""

    name: ClassVar[str] = "sine_with_dwell"
    loop: ClassVar[str] = "open"
    METRICS: ClassVar[tuple[str, ...]] = (
        "yaw_rate_peak",
        "yaw_rate_ratio_early",
        "yaw_rate_ratio_late",
        "lateral_displacement",
        "heading_change",
    )
    HEADLINE: ClassVar[tuple[str, ...]] = (
        "yaw_rate_peak",
        "yaw_rate_ratio_early",
        "lateral_displacement",
    )  # shown first
    LABELS: ClassVar[dict[str, tuple[str, str]]] = {  # each metric's words and unit
        "yaw_rate_peak": ("peak yaw rate after the reversal", "rad/s"),
        "yaw_rate_ratio_early": ("early yaw-rate ratio", "-"),
        "yaw_rate_ratio_late": ("late yaw-rate ratio", "-"),
        "lateral_displacement": ("lateral displacement", "m"),
        "heading_change": ("heading change", "rad"),
    }

    drive_voltage: float = 6.0  # u2 [V] held throughout (~0.7 m/s on the derived robot)
    settle_time: float = 2.0  # [s] straight ahead before the beginning of steer
    amplitude_deg: float = 15.0  # [deg] A, the nominal steering amplitude
    frequency: float = 0.7  # [Hz] f of the sine (FMVSS 126: 0.7 Hz)
    dwell: float = 0.5  # [s] held at -A (FMVSS 126: 500 ms)
    ratio_time_early: float = 1.0  # [s] after COS (FMVSS 126: 1.0 s)
    ratio_time_late: float = 1.75  # [s] after COS (FMVSS 126: 1.75 s)
    displacement_time: float = 1.07  # [s] after BOS (FMVSS 126: 1.07 s)

    def __post_init__(self) -> None:
        check_range(self, "drive_voltage", 0.0, 100.0, low_open=True)
        check_range(self, "settle_time", 0.0, 600.0)
        check_range(self, "amplitude_deg", 0.0, 90.0, low_open=True)
        check_range(self, "frequency", 0.0, 100.0, low_open=True)
        check_range(self, "dwell", 0.0, 600.0)
        check_range(self, "ratio_time_early", 0.0, 600.0)
        check_range(self, "ratio_time_late", 0.0, 600.0)
        check_range(self, "displacement_time", 0.0, 600.0)

    @property
    def completion(self) -> float:
        """[s] the completion of steer (COS)."""
        return self.settle_time + 1.0 / self.frequency + self.dwell

    def angle(self, t: np.ndarray) -> np.ndarray:
        """The nominal steering angle [rad] at times ``t`` (the left-first run)."""
        a = math.radians(self.amplitude_deg)
        tau = np.asarray(t, dtype=float) - self.settle_time
        quarter3 = 0.75 / self.frequency
        out = np.where(tau < quarter3, a * np.sin(2 * math.pi * self.frequency * tau), -a)
        back = tau >= quarter3 + self.dwell
        out = np.where(back, a * np.sin(2 * math.pi * self.frequency * (tau - self.dwell)), out)
        return np.where((tau <= 0.0) | (tau >= 1.0 / self.frequency + self.dwell), 0.0, out)

    def check(self, robot: RobotParams, duration: float, dt: float) -> None:
        """ParameterError (its key) for a profile the robot cannot steer or a run too short
        for the last measurement."""
        peak_rate = 2 * math.pi * self.frequency * math.radians(self.amplitude_deg)
        if peak_rate > robot.max_steer_rate_command:
            raise ParameterError(
                "frequency",
                f"and amplitude_deg ask for a steering rate of {peak_rate:.3g} rad/s, beyond "
                f"robot.max_steer_rate_command ({robot.max_steer_rate_command:g} rad/s)",
            )
        if self.amplitude_deg > robot.max_steer_deg:
            raise ParameterError(
                "amplitude_deg",
                f"must be <= robot.max_steer_deg ({robot.max_steer_deg:g}); got "
                f"{self.amplitude_deg:g}",
            )
        if not self.ratio_time_early <= self.ratio_time_late:
            raise ParameterError(
                "ratio_time_early",
                f"({self.ratio_time_early:g} s) must not exceed ratio_time_late "
                f"({self.ratio_time_late:g} s)",
            )
        last = max(
            self.completion + self.ratio_time_late, self.settle_time + self.displacement_time
        )
        if duration < last + dt:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must reach the last measurement, {last:.3g} s after the start",
            )

    def commands(self, n_steps: int, dt: float) -> np.ndarray:
        """``(n_steps, 2, 2)``: row 0 steers left first, row 1 right first (mirrored); each
        period's u1 is the nominal angle's change over it divided by dt."""
        return mirrored_commands(self.angle(dt * np.arange(n_steps + 1)), dt, self.drive_voltage)

    def metrics(self, s: Signals, robot: RobotParams) -> dict[str, float]:
        """The metrics of one (mirrored) run; displacement and heading in the frame of the
        pose at BOS (a misaligned robot's straight run already curves)."""
        bos = s.at(self.settle_time)
        reversal = s.at(self.settle_time + 0.5 / self.frequency)  # the angle crosses zero
        cos = s.at(self.completion)
        dwell_side = -s.yaw_rate  # the dwell steers to the right of a left-first run
        # the standard's peak: the yaw rate's between the reversal and COS (not a later one of
        # a robot that spins on: that would make its ratios look small)
        peak = float(np.max(dwell_side[reversal : cos + 1]))
        at_early = s.at(self.completion + self.ratio_time_early)
        at_late = s.at(self.completion + self.ratio_time_late)
        k = s.at(self.settle_time + self.displacement_time)
        c, n = math.cos(s.psi[bos]), math.sin(s.psi[bos])
        lateral = -n * (s.x[k] - s.x[bos]) + c * (s.y[k] - s.y[bos])
        if not math.isfinite(peak):
            peak = math.nan
        return {
            "yaw_rate_peak": peak,
            "yaw_rate_ratio_early": float(dwell_side[at_early]) / peak if peak > 0 else math.nan,
            "yaw_rate_ratio_late": float(dwell_side[at_late]) / peak if peak > 0 else math.nan,
            "lateral_displacement": float(lateral),
            "heading_change": float(s.psi[-1] - s.psi[bos]),
        }
