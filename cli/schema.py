"""Structured-config schema: types for every key, range checks before anything runs.

The physical parameter classes live in ``ackermann.core.params`` as frozen dataclasses with
their own range checks. Their config schemas are generated from them (same fields, types
and defaults, but mutable so Hydra can merge overrides), so the two can never drift apart.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from ackermann.core.controller import ControllerGains
from ackermann.core.params import (
    AsymmetryParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
    _check,
)
from ackermann.core.planner import PlannerParams
from ackermann.core.training import TrainSettings


def schema_of(cls: type) -> type:
    """A mutable dataclass with the fields, types and defaults of frozen dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    specs = []
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            tp = Optional[args[0]] if len(args) == 1 else Any  # noqa: UP045 (OmegaConf)
        specs.append((f.name, tp, field(default=f.default)))
    return dataclasses.make_dataclass(f"{cls.__name__}Schema", specs)


RobotSchema = schema_of(RobotParams)
AsymmetrySchema = schema_of(AsymmetryParams)
PlannerSchema = schema_of(PlannerParams)
SurfaceSchema = schema_of(SurfaceParams)
ControllerSchema = schema_of(ControllerGains)


@dataclass
class ObstacleMapConfig:
    """A course: start, goal and obstacles (each a dict: name, type and its shape's keys)."""

    start: list[float] = field(default_factory=lambda: [0.0, 0.0])
    goal: list[float] = field(default_factory=lambda: [1.0, 0.0])
    obstacles: list[Any] = field(default_factory=list)
    bounds: Optional[list[float]] = None  # arena walls [x_min, y_min, x_max, y_max]  # noqa: UP045


@dataclass
class PlantConfig:
    """Physics fidelity: ``kinematic`` (paper eq. 1, no lateral slip) or ``dynamic`` (slip)."""

    kind: str = "kinematic"

    def __post_init__(self) -> None:
        from ackermann.core.plant import PLANT_KINDS

        if self.kind not in PLANT_KINDS:
            raise ParameterError(
                "kind", f"must be one of {', '.join(PLANT_KINDS)} (got {self.kind!r})"
            )


@dataclass
class SimConfig:
    """Simulation settings and initial state (paper Table 4)."""

    dt: float = 0.01  # T [s], Table 4
    duration: float = 20.0  # [s]
    substeps: Optional[int] = None  # RK4 sub-steps per dt; None: from the stiffness  # noqa: UP045
    x0: float = 0.0  # [m], Table 4
    y0: float = 0.0  # [m], Table 4
    psi0: float = 0.0  # [rad], Table 4
    v_x0: float = 0.5  # [m/s], Table 4
    delta0: float = 0.0  # [rad], Table 4

    def __post_init__(self) -> None:
        _check(self, "dt", 0.0, 0.1, low_open=True)
        _check(self, "duration", 0.0, 3600.0, low_open=True)
        if self.substeps is not None:
            _check(self, "substeps", 1, 1000)
        _check(self, "v_x0", -2.0, 2.0)
        _check(self, "delta0", -1.0, 1.0)
        for key in ("x0", "y0", "psi0"):
            _check(self, key, None, None)
        if self.duration / self.dt > 10_000_000:
            raise ParameterError(
                "duration", f"/ dt must give at most 1e7 steps (got {self.duration / self.dt:.3g})"
            )


@dataclass
class ResidualConfig:
    """``residual=on``: the trained network corrects the tracking law's commands."""

    enabled: bool = False
    path: str = "results/residual/kinematic-asymmetric.pt"  # residual.pt from train-residual
    steer_gain: float = 1.0  # share of the heading residual cancelled by steering
    drive_gain: float = 1.0  # share of the speed residual cancelled by the drive
    max_steer_correction: float = 0.1  # [rad]
    max_voltage_correction: float = 3.0  # [V]
    filter_time_constant: float = 3.0  # [s] low-pass on the estimate (also compensation=oracle)


@dataclass
class CompensationConfig:
    """Classical compensation (``compensation=none|integral|observer|oracle``)."""

    kind: str = "none"
    integral_gain: float = 0.0  # k_i [1/s^3]
    integral_limit: float = 0.3  # [m s]
    observer_time_constant: float = 3.0  # [s]


@dataclass
class RobotAndLawConfig:
    """The groups every command shares: the robot, its plant, and the nominal law."""

    robot: RobotSchema = field(default_factory=RobotSchema)  # type: ignore[valid-type]
    plant: PlantConfig = field(default_factory=PlantConfig)
    asymmetry: AsymmetrySchema = field(default_factory=AsymmetrySchema)  # type: ignore[valid-type]
    sim: SimConfig = field(default_factory=SimConfig)
    surface: SurfaceSchema = field(default_factory=SurfaceSchema)  # type: ignore[valid-type]
    planner: PlannerSchema = field(default_factory=PlannerSchema)  # type: ignore[valid-type]
    controller: ControllerSchema = field(default_factory=ControllerSchema)  # type: ignore[valid-type]


@dataclass
class SimulateConfig(RobotAndLawConfig):
    """Primary config of ``ackermann simulate``."""

    obstacles: ObstacleMapConfig = field(default_factory=ObstacleMapConfig)
    scenario: Any = field(default_factory=dict)  # fields depend on scenario.kind
    residual: ResidualConfig = field(default_factory=lambda: ResidualConfig())
    compensation: CompensationConfig = field(default_factory=lambda: CompensationConfig())
    friction: float = 0.8  # mu [-], Table 5
    seed: int = 0


@dataclass
class DataConfig:
    """Training data of ``train-residual`` (ackermann.core.training_data.DataSettings)."""

    trajectories: int = 40
    samples: int = 10_000
    frictions: list[float] = field(default_factory=lambda: [0.4, 0.6, 0.8, 0.9])
    max_obstacles: int = 3
    min_distance: float = 4.0
    max_distance: float = 9.0
    min_speed: float = 0.6
    max_speed: float = 1.0
    initial_offset: float = 0.15
    initial_heading_offset: float = 0.2
    seed: int = 0
    path: Optional[str] = None  # load this dataset (.npz) instead of simulating  # noqa: UP045
    cache: bool = True  # keep simulated datasets by content hash and reuse them


@dataclass
class NetworkConfig:
    hidden: list[int] = field(default_factory=lambda: [16, 8])
    activation: str = "tanh"


TrainSchema = schema_of(TrainSettings)


@dataclass
class TrainResidualConfig(RobotAndLawConfig):
    """Primary config of ``ackermann train-residual``."""

    features: Any = "extended"  # paper | extended | a list of feature names
    data: DataConfig = field(default_factory=DataConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)
    train: TrainSchema = field(default_factory=TrainSchema)  # type: ignore[valid-type]
    output: Optional[str] = None  # where the artifact is also copied; null: run dir only  # noqa: UP045


def register() -> None:
    """Put the schema in Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="simulate_schema", node=SimulateConfig)
    cs.store(name="train_residual_schema", node=TrainResidualConfig)


SCHEMAS: dict[str, type] = {
    "robot": RobotSchema,
    "plant": PlantConfig,
    "asymmetry": AsymmetrySchema,
    "sim": SimConfig,
    "surface": SurfaceSchema,
    "obstacles": ObstacleMapConfig,
    "planner": PlannerSchema,
    "controller": ControllerSchema,
    "residual": ResidualConfig,
    "compensation": CompensationConfig,
    "data": DataConfig,
    "network": NetworkConfig,
    "train": TrainSchema,
}
TOP_LEVEL: dict[str, type] = {"simulate": SimulateConfig, "train_residual": TrainResidualConfig}


def group_fields(key: str, config: str = "simulate") -> list[str]:
    """Field names of the config node at ``key`` ('' = the top level of ``config``); [] if
    unknown."""
    if key == "":
        return [f.name for f in dataclasses.fields(TOP_LEVEL[config])]
    cls = SCHEMAS.get(key)
    return [f.name for f in dataclasses.fields(cls)] if cls else []
