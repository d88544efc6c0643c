"""Compensation in the closed loop: the residual network and the classical alternatives it is
measured against, run inside the one compiled closed loop (no per-step Python overhead).

Residual sources (``source``), each giving a per-period residual estimate mapped to command
corrections by :func:`ackermann.core.residual.residual_to_corrections`:
- ``network``: the trained residual network on this step's features (paper eq. 12);
- ``observer``: a causal disturbance observer, the residual measured over the last period
  (the state now minus the nominal model's prediction from the state before), low-pass
  filtered with time constant ``observer_time_constant``;
- ``oracle``: the exact one-step residual (the true plant stepped from the true state, minus
  the nominal model): what a perfect network would predict; a reference and a check (not an
  upper bound on tracking: a filtered observer can track better).
Integral action (``integral_gain`` > 0) is independent of the source: the tracking law's
acceleration demand gets k_i times the integral of the position error, integrated in the
robot's frame (PID on the feedback-linearized double integrator, stable for k_i < k_p k_d;
the body frame keeps a body-fixed bias where it belongs when the robot turns around), each
integral clamped to ``integral_limit``; it is off (held, not applied) while the reference
rests, where it would hold the robot off its resting point.

The loop itself is :func:`ackermann.core.closed_loop.run_closed_loop`; this module holds what
it is told: :class:`Compensation`, and the user-facing settings it is made from
(:class:`CompensationSettings`, the ``compensation`` config group, and
:class:`ResidualSettings`, the numeric part of the ``residual`` group).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ParameterError, check_range

SOURCES = ("none", "network", "observer", "oracle")
KINDS = ("none", "integral", "observer", "observer_integral", "oracle")
# settings vector
(
    S_SOURCE,
    S_KI,
    S_ILIMIT,
    S_OBS_ALPHA,
    S_STEER_GAIN,
    S_DRIVE_GAIN,
    S_MAX_DSTEER,
    S_MAX_DU2,
    S_VMIN,
    S_FILTER_ALPHA,
) = range(10)
N_SETTINGS = 10


@dataclass(frozen=True)
class CompensationSettings:
    """The classical compensation a run asks for (the ``compensation`` config group).

    The defaults were tuned with the tracking law's gains on training robots the evaluation
    never uses (benchmarks/tune_defaults.sh); ``integral_gain`` acts only in the kinds with
    integral action, ``observer_time_constant`` only in the observer kinds.
    """

    kind: str = "none"  # none | integral | observer | observer_integral | oracle
    integral_gain: float = 3.5  # k_i [1/s^3] of the kinds with integral action (tuned)
    integral_limit: float = 0.3  # [m s] clamp on each integral of the position error
    observer_time_constant: float = 0.44  # [s] low-pass of the disturbance observer (tuned)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError("kind", f"must be one of {', '.join(KINDS)} (got {self.kind!r})")
        check_range(self, "integral_gain", 0.0, 10.0)
        check_range(self, "integral_limit", 0.0, None, low_open=True)
        check_range(self, "observer_time_constant", 0.0, None, low_open=True)

    @property
    def source(self) -> str:
        """The residual source this kind uses (``none`` for integral action alone)."""
        if self.kind == "oracle":
            return "oracle"
        return "observer" if self.kind.startswith("observer") else "none"


@dataclass(frozen=True)
class ResidualSettings:
    """How a residual estimate (the network's, the observer's, the oracle's) becomes command
    corrections (the numeric part of the ``residual`` config group)."""

    steer_gain: float = 1.0  # share of the heading residual cancelled through the steering
    drive_gain: float = 1.0  # share of the speed residual cancelled through the drive
    max_steer_correction: float = 0.1  # [rad] bound on the wheel-angle correction
    max_voltage_correction: float = 3.0  # [V] bound on the drive-voltage correction
    filter_time_constant: float = 3.0  # [s] low-pass on the network's / oracle's estimate

    def __post_init__(self) -> None:
        check_range(self, "steer_gain", 0.0, 2.0)
        check_range(self, "drive_gain", 0.0, 2.0)
        check_range(self, "max_steer_correction", 0.0, None, low_open=True)
        check_range(self, "max_voltage_correction", 0.0, None, low_open=True)
        check_range(self, "filter_time_constant", 0.0, 60.0)


_C, _R = CompensationSettings, ResidualSettings


@dataclass(frozen=True)
class Compensation:
    """What corrects the tracking law's commands, and how strongly (see the module docstring).

    The defaults of the shared knobs are those of :class:`CompensationSettings` and
    :class:`ResidualSettings`; ``integral_gain`` = 0 (the default here) means no integral
    action. Build one from the config groups' settings with :meth:`from_settings`.
    """

    source: str = "none"  # none | network | observer | oracle
    integral_gain: float = 0.0  # k_i [1/s^3]; 0: no integral action
    integral_limit: float = _C.integral_limit  # [m s] clamp on each integral
    observer_time_constant: float = _C.observer_time_constant  # [s]
    steer_gain: float = _R.steer_gain
    drive_gain: float = _R.drive_gain
    max_steer_correction: float = _R.max_steer_correction  # [rad]
    max_voltage_correction: float = _R.max_voltage_correction  # [V]
    min_speed: float = 0.1  # [m/s] floor under v_x where the heading map divides by it
    filter_time_constant: float = _R.filter_time_constant  # [s]

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise ParameterError(
                "source", f"must be one of {', '.join(SOURCES)} (got {self.source!r})"
            )
        check_range(self, "integral_gain", 0.0, 10.0)
        for key in (
            "integral_limit",
            "observer_time_constant",
            "max_steer_correction",
            "max_voltage_correction",
            "min_speed",
        ):
            check_range(self, key, 0.0, None, low_open=True)
        check_range(self, "filter_time_constant", 0.0, 60.0)
        check_range(self, "steer_gain", 0.0, 2.0)
        check_range(self, "drive_gain", 0.0, 2.0)

    @classmethod
    def from_settings(
        cls, settings: CompensationSettings, residual: ResidualSettings, *, network: bool = False
    ) -> Compensation:
        """The compensation of a ``compensation`` kind, or of the residual network
        (``network=True``, with kind ``none`` or ``integral``)."""
        source = settings.source
        if network:
            if source != "none":
                raise ParameterError(
                    "kind",
                    f"{settings.kind} corrects with a residual estimate "
                    "of its own: with the network use none or "
                    "integral",
                )
            source = "network"
        return cls(
            source=source,
            integral_gain=settings.integral_gain if "integral" in settings.kind else 0.0,
            integral_limit=settings.integral_limit,
            observer_time_constant=settings.observer_time_constant,
            steer_gain=residual.steer_gain,
            drive_gain=residual.drive_gain,
            max_steer_correction=residual.max_steer_correction,
            max_voltage_correction=residual.max_voltage_correction,
            filter_time_constant=residual.filter_time_constant,
        )

    def check_stable(self, kp: float, kd: float) -> None:
        """ParameterError (key ``integral_gain``) unless integral action keeps the law's
        linearized loop s^3 + kd s^2 + kp s + k_i stable: k_i < kp kd (Routh)."""
        if self.integral_gain >= kp * kd:
            raise ParameterError(
                "integral_gain",
                f"must be below controller.kp x "
                f"controller.kd = {kp * kd:.4g} (got {self.integral_gain:g}): "
                "above it the loop s^3 + kd s^2 + kp s + ki is unstable (the "
                "paper's gains, controller=paper_fl, take "
                "compensation.integral_gain=0.3)",
            )

    @property
    def active(self) -> bool:
        return self.source != "none" or self.integral_gain > 0

    def pack(self, dt: float) -> np.ndarray:
        """The settings vector (``S_*``) the compiled loop reads, for control period ``dt``."""
        s = np.zeros(N_SETTINGS)
        s[S_SOURCE] = SOURCES.index(self.source)
        s[S_KI], s[S_ILIMIT] = self.integral_gain, self.integral_limit
        s[S_OBS_ALPHA] = dt / (self.observer_time_constant + dt)
        s[S_STEER_GAIN], s[S_DRIVE_GAIN] = self.steer_gain, self.drive_gain
        s[S_MAX_DSTEER], s[S_MAX_DU2] = self.max_steer_correction, self.max_voltage_correction
        s[S_VMIN] = self.min_speed
        s[S_FILTER_ALPHA] = dt / (self.filter_time_constant + dt)
        return s
