"""What ``ackermann identify`` can fit and how it runs: the parameters (their config keys,
bounds and scales), the plant's default set, and the ``identify`` keys."""

from __future__ import annotations

from dataclasses import dataclass

from ackermann.core.params import (
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    check_range,
)


@dataclass(frozen=True)
class Parameter:
    """A parameter the fit can move: its config key, bounds, the width of its plausible range
    (``scale``: what "pinned down" is measured against) and its unit."""

    name: str
    key: str
    low: float
    high: float
    scale: float
    unit: str


PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter(
            "steer_time_constant_left", "asymmetry.steer_time_constant_left", 1e-3, 1.0, 0.05, "s"
        ),
        Parameter(
            "steer_time_constant_right", "asymmetry.steer_time_constant_right", 1e-3, 1.0, 0.05, "s"
        ),
        Parameter("steer_gain_left", "asymmetry.steer_gain_left", 0.05, 10.0, 0.2, "-"),
        Parameter("steer_gain_right", "asymmetry.steer_gain_right", 0.05, 10.0, 0.2, "-"),
        Parameter("steer_dead_time", "asymmetry.steer_dead_time", 0.0, 1.0, 0.05, "s"),
        Parameter(
            "steer_misalignment_deg", "asymmetry.steer_misalignment_deg", -10.0, 10.0, 2.0, "deg"
        ),
        Parameter("drive_torque_left", "asymmetry.drive_torque_left", 0.05, 2.0, 0.2, "-"),
        Parameter("drive_torque_right", "asymmetry.drive_torque_right", 0.05, 2.0, 0.2, "-"),
        Parameter("rear_stiffness_left", "asymmetry.rear_stiffness_left", 0.05, 10.0, 0.5, "-"),
        Parameter("rear_stiffness_right", "asymmetry.rear_stiffness_right", 0.05, 10.0, 0.5, "-"),
        Parameter("friction", "friction", 0.02, 1.5, 0.2, "-"),
    )
}
SLIP_ONLY = ("rear_stiffness_left", "rear_stiffness_right")
# what is fitted unless identify.fit says otherwise (friction: only where the log reaches the
# adhesion limit, which a user asks for)
DEFAULT_FIT = {
    "kinematic": tuple(n for n in PARAMETERS if n not in (*SLIP_ONLY, "friction")),
    "dynamic": tuple(n for n in PARAMETERS if n != "friction"),
}


@dataclass(frozen=True)
class IdentifySettings:
    """How the fit runs (the ``identify`` keys)."""

    fit: tuple[str, ...] | None = None  # the parameters fitted; None: the plant's DEFAULT_FIT
    segment: float = 2.0  # [s] multiple-shooting segment length
    max_dead_time: float = 0.1  # [s] the longest dead time considered
    max_scored: int = 60000  # samples scored at most (a longer log is scored at a stride)
    starts: int = 4  # the start grid's best rows refined (the lowest cost is kept)
    reweight: int = 1  # fits after the first, each with the channels reweighted
    max_iterations: int = 100  # Levenberg-Marquardt steps a fit may try

    def __post_init__(self) -> None:
        check_range(self, "segment", 0.0, 600.0, low_open=True)
        check_range(self, "max_dead_time", 0.0, 1.0)
        check_range(self, "max_scored", 100, 10_000_000)
        check_range(self, "starts", 1, 100)
        check_range(self, "reweight", 0, 10)
        check_range(self, "max_iterations", 1, 100_000)
        if self.fit is not None:
            if not self.fit:
                raise ParameterError("fit", "must name at least one parameter (or be null)")
            for name in self.fit:
                if name not in PARAMETERS:
                    raise ParameterError(
                        "fit", f"has {name!r}; choose from {', '.join(PARAMETERS)}"
                    )
            if len(set(self.fit)) != len(self.fit):
                raise ParameterError("fit", "names a parameter twice")

    def fitted(self, plant_kind: str) -> tuple[str, ...]:
        """The fitted parameters on ``plant_kind``; ParameterError for a slip-plant one on the
        no-slip plant."""
        names = DEFAULT_FIT[plant_kind] if self.fit is None else self.fit
        if plant_kind == "kinematic":
            slip = [n for n in names if n in SLIP_ONLY]
            if slip:
                raise ParameterError(
                    "fit",
                    f"has {slip[0]}, which acts on the slip plant only (plant=dynamic); the "
                    "no-slip plant has no tire stiffness",
                )
        return tuple(names)


def start_values(
    robot: RobotParams, asymmetry: AsymmetryParams, ground: GroundParams
) -> dict[str, float]:
    """Every parameter's value in the given robot (a None steering value: the nominal one)."""

    def nominal(value: float | None, default: float) -> float:
        return default if value is None else float(value)

    a = asymmetry
    return {
        "steer_time_constant_left": nominal(a.steer_time_constant_left, robot.steer_time_constant),
        "steer_time_constant_right": nominal(
            a.steer_time_constant_right, robot.steer_time_constant
        ),
        "steer_gain_left": nominal(a.steer_gain_left, robot.steer_gain),
        "steer_gain_right": nominal(a.steer_gain_right, robot.steer_gain),
        "steer_dead_time": a.steer_dead_time,
        "steer_misalignment_deg": a.steer_misalignment_deg,
        "drive_torque_left": a.drive_torque_left,
        "drive_torque_right": a.drive_torque_right,
        "rear_stiffness_left": a.rear_stiffness_left,
        "rear_stiffness_right": a.rear_stiffness_right,
        "friction": ground.friction,
    }
