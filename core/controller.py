"""The tracking law: its settings (the ``controller`` group) and its design on a model.

The tracker itself is chosen by ``controller.tracker`` from the tracker slot
(:mod:`ackermann.core.trackers`): the default ``flatness`` law (flatness feedforward +
feedback linearization at the CG, :mod:`ackermann.core.trackers.flatness`, with the sideslip
law or the paper's, ``controller.law``), pure pursuit, Stanley or LQR. :class:`ControllerGains`
holds the keys every tracker shares and the chosen tracker's own (``controller.params``);
:class:`TrackingLaw` is a law as designed: the model it inverts, its packed gain vector and its
period. The compiled pieces (:func:`track`, :func:`sideslip`, :func:`invert_servo`, ...) live
in the slot's modules and are named here too.
The gains live in the config (``controller``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import dynamics as dyn
from .params import AsymmetryParams, GroundParams, ParameterError, RobotParams, check_range
from .plant import automatic_substeps, pack_parameters
from .trackers import TRACKERS, pack_block, settings_of
from .trackers.actuation import (
    drive_room,
    drive_share,
    drive_voltage,
    invert_servo,
    sideslip,
    within_traction,
)
from .trackers.flatness import track
from .trackers.gains import (
    G_AMAX,
    G_CREEP,
    G_DT,
    G_GRIP,
    G_KD,
    G_KP,
    G_KSTEER,
    G_LAW,
    G_MODEL,
    G_SHARE,
    G_SLIP,
    G_STEER_USE,
    G_TRACKER,
    G_TRACKER_PARAMS,
    G_VMIN,
    LAWS,
    MODELS,
    N_GAINS,
)

__all__ = [
    "G_AMAX",
    "G_CREEP",
    "G_DT",
    "G_GRIP",
    "G_KD",
    "G_KP",
    "G_KSTEER",
    "G_LAW",
    "G_MODEL",
    "G_SHARE",
    "G_SLIP",
    "G_STEER_USE",
    "G_TRACKER",
    "G_TRACKER_PARAMS",
    "G_VMIN",
    "LAWS",
    "MODELS",
    "N_GAINS",
    "TRACKERS",
    "ControllerGains",
    "TrackingLaw",
    "drive_room",
    "drive_share",
    "drive_voltage",
    "invert_servo",
    "sideslip",
    "track",
    "within_traction",
]


@dataclass(frozen=True)
class ControllerGains:
    """Gains of the tracking law (position loop at the CG, steering-angle loop)."""

    kp: float = 7.8  # [1/s^2] position gain (omega_n = 2.8 rad/s; tuned, docs/controller.md)
    kd: float = 5.6  # [1/s] velocity gain (zeta = 1.0)
    k_steer: float = 4.9  # [1/s] steering-angle loop (the paper's law: 10)
    min_speed: float = 0.1  # [m/s] floor under V where it divides (at standstill)
    steer_use: float = 0.9  # share of the steering limit the law may ask for
    max_acceleration: float = 1.5  # [m/s^2] bound on |p''_des| (a tracker's comfort limit)
    creep_distance: float = 0.3  # [m] farther than this from its reference point, never stall
    traction_aware: bool = True  # the law and the reference's speed profile respect mu
    friction_share: float = 0.8  # share of the adhesion the law may ask of the tires
    law: str = "sideslip"  # sideslip (beta' and the servo) | paper (quasi-static sideslip)
    model: str = "nominal"  # nominal (the symmetric robot) | known (the robot's asymmetry)
    tracker: str = "flatness"  # the tracker slot's law (core/trackers): flatness | pure_pursuit
    # | stanley | lqr
    params: dict[str, Any] = field(default_factory=dict, hash=False)  # the tracker's own keys

    def __post_init__(self) -> None:
        for key in ("kp", "kd", "k_steer", "min_speed", "max_acceleration", "creep_distance"):
            check_range(self, key, 0.0, None, low_open=True)
        check_range(self, "steer_use", 0.0, 1.0, low_open=True)
        check_range(self, "friction_share", 0.0, 1.0, low_open=True)
        if self.law not in LAWS:
            raise ParameterError("law", f"must be one of {', '.join(LAWS)} (got {self.law!r})")
        if self.model not in MODELS:
            raise ParameterError(
                "model", f"must be one of {', '.join(MODELS)} (got {self.model!r})"
            )
        self.tracker_settings  # noqa: B018 (checked where made)

    @functools.cached_property
    def tracker_settings(self) -> Any:
        """The chosen tracker's checked settings (None for ``flatness``)."""
        return settings_of(self.tracker, self.params)

    def pack(
        self,
        dt: float = 0.01,
        grip: float = 0.0,
        slip: bool = False,
        nominal: np.ndarray | None = None,
    ) -> np.ndarray:
        """Gain vector for :func:`ackermann.core.trackers.command`; ``dt`` [s] is the control
        period, ``grip`` = mu g [m/s^2] the adhesion a traction-aware law respects (0: none),
        ``nominal`` the law's model (packed), which a path tracker's block is designed on
        (default: the symmetric default robot's)."""
        g = np.zeros(N_GAINS)
        g[G_DT] = dt
        g[G_GRIP] = grip if self.traction_aware else 0.0
        g[G_SHARE] = self.friction_share
        g[G_KP], g[G_KD], g[G_KSTEER] = self.kp, self.kd, self.k_steer
        g[G_VMIN], g[G_STEER_USE] = self.min_speed, self.steer_use
        g[G_AMAX], g[G_CREEP] = self.max_acceleration, self.creep_distance
        g[G_LAW] = LAWS.index(self.law)
        g[G_SLIP] = 1.0 if slip else 0.0
        g[G_MODEL] = MODELS.index(self.model)
        g[G_TRACKER] = TRACKERS.index(self.tracker)
        if self.tracker_settings is not None:
            if nominal is None:
                nominal = pack_parameters(RobotParams(), AsymmetryParams(), GroundParams())
            known = self.model == "known"
            g[G_TRACKER_PARAMS:] = pack_block(
                self.tracker, self.tracker_settings, nominal, dt, known
            )
        return g


@dataclass(frozen=True, eq=False)
class TrackingLaw:
    """The tracking law as designed: the nominal model it inverts, its gains and its period.

    Build with :meth:`design`; the closed loop reads :attr:`nominal` and :attr:`packed_gains`
    and checks that :attr:`dt` is the plant's period.

    Attributes:
        nominal: packed parameters (``dyn.P_*``) of the model the law is designed on.
        gains: the law's gains.
        dt: control period [s].
    """

    nominal: np.ndarray
    gains: ControllerGains
    dt: float
    friction: float | None = None
    slip: bool = False

    @classmethod
    def design(
        cls,
        robot: RobotParams,
        gains: ControllerGains | None = None,
        dt: float = 0.01,
        friction: float | None = None,
        slip: bool = False,
        asymmetry: AsymmetryParams | None = None,
    ) -> TrackingLaw:
        """The law for ``robot``: designed on its symmetric model (the residual network's
        targets, the observer, the estimator and the predictor use the same model), or, with
        ``gains.model == "known"``, on the robot with ``asymmetry`` (its misalignment,
        steering branches, drive split and rear stiffness; the dead time is the predictor's).
        ``friction``: the ground's mu, which a traction-aware law (``gains.traction_aware``)
        knows as an operating condition; its model keeps the default mu."""
        gains = gains or ControllerGains()
        known = asymmetry if gains.model == "known" and asymmetry is not None else None
        nominal = pack_parameters(robot, known or AsymmetryParams(), GroundParams())
        nominal.flags.writeable = False
        return cls(nominal=nominal, gains=gains, dt=float(dt), friction=friction, slip=slip)

    @functools.cached_property
    def packed_gains(self) -> np.ndarray:
        """The gain vector :func:`track` reads (``G_*``), for this law's period and mu."""
        grip = 0.0 if self.friction is None else self.friction * self.nominal[dyn.P_GRAVITY]
        packed = self.gains.pack(self.dt, grip, self.slip, self.nominal)
        packed.flags.writeable = False
        return packed

    @functools.cached_property
    def nominal_substeps(self) -> int:
        """RK4 sub-steps of the nominal (no-slip) model's one-period prediction."""
        return automatic_substeps(self.nominal, "kinematic", self.dt)
