"""Physical parameters of the robot, its asymmetries and the ground.

Every parameter is a field of a frozen dataclass with its unit and source in the comment
(Table N = Knights et al. 2025; "assumed" = not in the paper, chosen and documented in
``docs/model.md``). Derived quantities (lr, Jeq, drive gains, ...) are properties, so they
can never disagree with the values they are derived from.

Range checks run in ``__post_init__``; each raises :class:`ParameterError` naming the field
and the allowed range, which the CLI prefixes with the config group (``robot.mass ...``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

GRAVITY = 9.81  # [m/s^2]
MAX_SEED = 2**63 - 1  # every seed (run, data, training) fits a signed 64-bit integer


class ParameterError(ValueError):
    """A parameter outside its allowed range. ``key`` is the field name."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(f"{key} {message}")
        self.key = key
        self.detail = message


def check_range(
    obj: object,
    key: str,
    low: float | None,
    high: float | None,
    *,
    low_open: bool = False,
    high_open: bool = False,
    optional: bool = False,
) -> None:
    """Check ``low <= obj.key <= high`` (open ends where asked); None passes if optional."""
    value = getattr(obj, key)
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(key, f"must be a finite number (got {value!r})")
    too_low = low is not None and (value <= low if low_open else value < low)
    too_high = high is not None and (value >= high if high_open else value > high)
    if too_low or too_high:
        lo = "-inf" if low is None else f"{low:g}"
        hi = "inf" if high is None else f"{high:g}"
        left = "(" if low_open or low is None else "["
        right = ")" if high_open or high is None else "]"
        interval = f"{left}{lo}, {hi}{right}"
        raise ParameterError(key, f"must be in {interval} (got {value:g})")


# RobotParams' derived quantities that must come out finite and >= 0: (property, the key
# that may give it instead, what it is derived from)
_DERIVED = (
    ("inertia", "yaw_inertia", "track, wheelbase, mass"),
    ("rear_axle_inertia", "equivalent_inertia", "yaw inertia, mass, distance_ratio, wheelbase"),
    (
        "drive_force_gain",
        "drive_gain",
        "gear teeth, torque_constant, armature_resistance, wheel_radius",
    ),
    (
        "drive_force_damping",
        "drive_damping",
        "gear teeth, torque_constant, back_emf_constant, "
        "armature_resistance, motor_damping, wheel_radius",
    ),
    ("reflected_motor_mass", "motor_inertia", "motor_inertia, gear teeth, wheel_radius"),
)


@dataclass(frozen=True)
class RobotParams:
    """Geometry, mass, drive train and steering servo of the robot (paper Tables 1-3).

    ``equivalent_inertia``, ``drive_gain`` and ``drive_damping`` are None in the default
    (derived) preset, meaning "compute from the other parameters"; the ``paper_literal``
    preset sets them to the paper's Table 2 numbers, which do not follow from Tables 1 and 3.
    """

    wheelbase: float = 0.254  # l [m], Table 1
    track: float = 0.1651  # b [m], Table 1
    cg_height: float = 0.0762  # H [m], Table 1 "half height", used as CG height (load transfer)
    wheel_radius: float = 0.03175  # Rw [m], Table 1
    bumper_width: float = 0.127  # [m], Table 1 (16 bumper sensors)
    mass: float = 1.4175  # m [kg], Table 1
    distance_ratio: float = 0.5512  # Cl = lr/l [-], Table 2 (gives lr = 0.140 m)
    yaw_inertia: float | None = None  # J [kg m^2]; None: J = b*l*m (Table 1 formula, 0.0594)
    equivalent_inertia: float | None = None  # Jeq [kg m^2]; None: J + m*lr^2 (0.0872); paper 0.0739
    armature_resistance: float = 1.9  # Ra [ohm], Table 3
    armature_inductance: float = 1.064e-4  # La [H], Table 3 (quasi-static: La/Ra = 5.6e-5 s << T)
    torque_constant: float = 0.068  # Km [N m/A], Table 3
    back_emf_constant: float = 0.068  # Kb [V s/rad], Table 3
    motor_damping: float = 3.397e-5  # bm [N m s/rad], Table 3
    motor_inertia: float = 0.002  # Jm [kg m^2], Table 3; counted only if reflect_motor_inertia
    reflect_motor_inertia: bool = False  # add Jm N^2/Rw^2 (~29 kg!) to the drive's inertia
    gear_teeth_wheel: int = 81  # Nw [-], Table 3
    gear_teeth_motor: int = 21  # Nm [-], Table 3
    drive_gain: float | None = None  # [N/V]; None: N Km/(Ra Rw) = 4.35; paper Cu2 = 819.6
    drive_damping: float | None = None  # [N s/m]; None: N^2 (Km Kb/Ra + bm)/Rw^2 = 36.4; paper CVx
    steer_gain: float = 1.0  # ca [-], eq. 6 (nominal, both directions)
    steer_time_constant: float = 0.01  # tau_a [s], eq. 6 (nominal, both directions)
    max_steer_deg: float = 30.0  # |delta| limit [deg], assumed (paper gives none)
    max_steer_rate_command: float = 5.0  # |u1| limit [rad/s], assumed
    max_drive_voltage: float = 12.0  # |u2| limit [V], assumed from the 12 V top-speed reading
    rolling_resistance: float = 0.015  # c_rr [-], F_rr = c_rr m g, assumed
    front_cornering_stiffness: float = 35.0  # C_f [N/rad], front axle, assumed (C/Fz ~ 5 /rad)
    rear_cornering_stiffness: float = 17.5  # C_s [N/rad], each rear wheel, assumed

    def __post_init__(self) -> None:
        for key in (
            "wheelbase",
            "track",
            "wheel_radius",
            "bumper_width",
            "armature_resistance",
            "armature_inductance",
            "torque_constant",
            "steer_gain",
            "steer_time_constant",
            "max_steer_rate_command",
            "max_drive_voltage",
            "front_cornering_stiffness",
            "rear_cornering_stiffness",
        ):
            check_range(self, key, 0.0, None, low_open=True)
        check_range(self, "mass", 0.0, 1000.0, low_open=True)
        check_range(self, "cg_height", 0.0, None)
        check_range(self, "distance_ratio", 0.0, 1.0, low_open=True, high_open=True)
        check_range(self, "yaw_inertia", 0.0, None, low_open=True, optional=True)
        check_range(self, "equivalent_inertia", 0.0, None, low_open=True, optional=True)
        check_range(self, "back_emf_constant", 0.0, None)
        check_range(self, "motor_damping", 0.0, None)
        check_range(self, "motor_inertia", 0.0, None)
        if not isinstance(self.reflect_motor_inertia, bool):
            raise ParameterError("reflect_motor_inertia", "must be true or false")
        check_range(self, "gear_teeth_wheel", 1, None)
        check_range(self, "gear_teeth_motor", 1, None)
        check_range(self, "drive_gain", 0.0, None, low_open=True, optional=True)
        check_range(self, "drive_damping", 0.0, None, optional=True)
        check_range(self, "max_steer_deg", 0.0, 60.0, low_open=True)
        check_range(self, "rolling_resistance", 0.0, 0.3)
        # each in range, together they may still give a quantity the model cannot use (an
        # inertia of inf, a drive gain divided by a wheel radius of 1e-300)
        for prop, key, inputs in _DERIVED:
            try:
                value = float(getattr(self, prop))
            except ArithmeticError:  # ZeroDivisionError, OverflowError
                value = math.nan
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(
                    key,
                    f"(derived from {inputs} unless given) comes out as "
                    f"{value:g}: these values are beyond what the model can "
                    "compute with",
                )

    @property
    def top_speed(self) -> float:
        """[m/s] steady speed at full drive voltage on flat ground, driving straight:
        Cu2 u2_max = CVx v + c_rr m g (the fastest a reference can ask the robot to go)."""
        drive = self.drive_force_gain * self.max_drive_voltage
        net = drive - self.rolling_resistance * self.mass * GRAVITY
        damping = self.drive_force_damping
        if damping > 0:
            return net / damping
        return math.inf if net > 0 else 0.0  # no damping: nothing bounds the speed

    @property
    def rear_distance(self) -> float:
        """lr [m]: CG to rear axle, lr = Cl*l."""
        return self.distance_ratio * self.wheelbase

    @property
    def front_distance(self) -> float:
        """lf [m]: CG to front axle, lf = l - lr."""
        return self.wheelbase - self.rear_distance

    @property
    def inertia(self) -> float:
        """J [kg m^2]: yaw inertia about the CG (Table 1: J = b*l*m unless given)."""
        if self.yaw_inertia is not None:
            return self.yaw_inertia
        return self.track * self.wheelbase * self.mass

    @property
    def rear_axle_inertia(self) -> float:
        """Jeq [kg m^2]: yaw inertia about the rear axle, J + m lr^2 (Table 2 formula)."""
        if self.equivalent_inertia is not None:
            return self.equivalent_inertia
        return self.inertia + self.mass * self.rear_distance**2

    @property
    def gear_ratio(self) -> float:
        """N = Nw/Nm [-]: motor revolutions per wheel revolution."""
        return self.gear_teeth_wheel / self.gear_teeth_motor

    @property
    def drive_force_gain(self) -> float:
        """Cu2/CFD [N/V]: wheel force per volt at standstill (quasi-static armature)."""
        if self.drive_gain is not None:
            return self.drive_gain
        n = self.gear_ratio
        return n * self.torque_constant / (self.armature_resistance * self.wheel_radius)

    @property
    def drive_force_damping(self) -> float:
        """CVx/CFD [N s/m]: back-EMF plus motor viscous damping, reflected to the wheel."""
        if self.drive_damping is not None:
            return self.drive_damping
        n = self.gear_ratio
        emf = self.torque_constant * self.back_emf_constant / self.armature_resistance
        return n**2 * (emf + self.motor_damping) / self.wheel_radius**2

    @property
    def reflected_motor_mass(self) -> float:
        """Jm N^2 / Rw^2 [kg] if ``reflect_motor_inertia``, else 0 (see docs/model.md)."""
        if not self.reflect_motor_inertia:
            return 0.0
        return self.motor_inertia * self.gear_ratio**2 / self.wheel_radius**2

    @property
    def max_steer(self) -> float:
        """|delta| limit [rad]."""
        return math.radians(self.max_steer_deg)


@dataclass(frozen=True)
class AsymmetryParams:
    """Left/right imperfections of the real robot (paper section 2.3.2 and docs/model.md).

    Steering branches (eq. 7) follow the direction the servo is driven, u1 + omega_delta, with
    the convention delta > 0 = left: the ``left`` branch steers toward delta > 0 (u1 > 0).
    (Section 2.5 assigns tau_left to u1 < 0; that contradicts delta > 0 = left, see docs.)
    A None steering value means "the robot's nominal value" (robot.steer_gain /
    robot.steer_time_constant).
    """

    steer_time_constant_left: float | None = None  # tau_1 [s], eq. 7 branch toward delta > 0
    steer_time_constant_right: float | None = None  # tau_2 [s], eq. 7 branch toward delta < 0
    steer_gain_left: float | None = None  # ca_1 [-]
    steer_gain_right: float | None = None  # ca_2 [-]
    steer_dead_time: float = 0.0  # [s], any value (the plant splits a period at an arrival)
    steer_misalignment_deg: float = 0.0  # [deg], wheel angle = delta + offset (> 0: pulls left)
    drive_torque_left: float = 1.0  # [-], left rear wheel's share of the nominal half torque
    drive_torque_right: float = 1.0  # [-], right rear wheel's share
    rear_stiffness_left: float = 1.0  # Cs_left / nominal rear_cornering_stiffness [-]
    rear_stiffness_right: float = 1.0  # Cs_right / nominal [-]

    def __post_init__(self) -> None:
        for key in ("steer_time_constant_left", "steer_time_constant_right"):
            check_range(self, key, 0.0, 1.0, low_open=True, optional=True)
        for key in ("steer_gain_left", "steer_gain_right"):
            check_range(self, key, 0.0, 10.0, low_open=True, optional=True)
        check_range(self, "steer_dead_time", 0.0, 1.0)
        check_range(self, "steer_misalignment_deg", -10.0, 10.0)
        for key in ("drive_torque_left", "drive_torque_right"):
            check_range(self, key, 0.0, 2.0)
        for key in ("rear_stiffness_left", "rear_stiffness_right"):
            check_range(self, key, 0.0, 10.0, low_open=True)

    @property
    def is_symmetric(self) -> bool:
        """True when every knob is neutral (left and right behave as mirror images)."""
        return (
            self.steer_time_constant_left == self.steer_time_constant_right
            and self.steer_gain_left == self.steer_gain_right
            and self.steer_dead_time == 0.0
            and self.steer_misalignment_deg == 0.0
            and self.drive_torque_left == self.drive_torque_right
            and self.rear_stiffness_left == self.rear_stiffness_right
        )


# Table 5: friction coefficient and the paper's surface description.
SURFACES: dict[float, str] = {
    0.10: "very smooth",
    0.20: "smooth",
    0.40: "medium-friction",
    0.60: "rough",
    0.80: "very rough",
    0.90: "extremely uneven",
}

FRICTION_RANGE = (0.0, 1.5)  # allowed mu: (0, 1.5]


def surface_name(friction: float) -> str:
    """Table 5's name for ``friction`` (mu), or ``"custom"`` for a value not in the table."""
    for mu, name in SURFACES.items():
        if abs(friction - mu) < 1e-9:
            return name
    return "custom"


@dataclass(frozen=True)
class GroundParams:
    """Tire-ground contact: mu is the adhesion limit |F_tire| <= mu F_z (Table 5 values)."""

    friction: float = 0.8  # mu [-], Table 5

    def __post_init__(self) -> None:
        check_range(self, "friction", *FRICTION_RANGE, low_open=True)


@dataclass(frozen=True)
class SurfaceParams:
    """Unevenness of the ground (paper Table 5 / Fig. 12: rougher surfaces give larger, more
    oscillatory lateral acceleration, which the adhesion limit alone cannot produce).

    Modelled on the slip plant as lateral-force and yaw-moment disturbances from two random
    fields of the ground (Gaussian correlation ``correlation_length``), with rms
    ``lateral_per_friction * mu`` [m/s^2] and ``yaw_per_friction * mu`` [rad/s^2]: Table 5
    orders its surfaces by mu from "very smooth" (0.1) to "extremely uneven" (0.9), so the
    unevenness is tied to mu. The fields are drawn from the run's ``seed``.
    """

    lateral_per_friction: float = 0.0  # [m/s^2 per unit mu]; 0: a flat floor
    yaw_per_friction: float = 0.0  # [rad/s^2 per unit mu]
    correlation_length: float = 0.1  # [m] size of the bumps

    def __post_init__(self) -> None:
        check_range(self, "lateral_per_friction", 0.0, 10.0)
        check_range(self, "yaw_per_friction", 0.0, 100.0)
        check_range(self, "correlation_length", 0.0, 10.0, low_open=True)


def field_names(cls: type) -> list[str]:
    """Names of a dataclass's fields, in order."""
    return [f.name for f in fields(cls)]
