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
class SimulateConfig:
    """Primary config of ``ackermann simulate``."""

    robot: RobotSchema = field(default_factory=RobotSchema)  # type: ignore[valid-type]
    plant: PlantConfig = field(default_factory=PlantConfig)
    asymmetry: AsymmetrySchema = field(default_factory=AsymmetrySchema)  # type: ignore[valid-type]
    sim: SimConfig = field(default_factory=SimConfig)
    surface: SurfaceSchema = field(default_factory=SurfaceSchema)  # type: ignore[valid-type]
    obstacles: ObstacleMapConfig = field(default_factory=ObstacleMapConfig)
    planner: PlannerSchema = field(default_factory=PlannerSchema)  # type: ignore[valid-type]
    controller: ControllerSchema = field(default_factory=ControllerSchema)  # type: ignore[valid-type]
    scenario: Any = field(default_factory=dict)  # fields depend on scenario.kind
    friction: float = 0.8  # mu [-], Table 5
    seed: int = 0


def register() -> None:
    """Put the schema in Hydra's ConfigStore (idempotent)."""
    from hydra.core.config_store import ConfigStore

    cs = ConfigStore.instance()
    cs.store(name="simulate_schema", node=SimulateConfig)


SCHEMAS: dict[str, type] = {
    "robot": RobotSchema,
    "plant": PlantConfig,
    "asymmetry": AsymmetrySchema,
    "sim": SimConfig,
    "surface": SurfaceSchema,
    "obstacles": ObstacleMapConfig,
    "planner": PlannerSchema,
    "controller": ControllerSchema,
}


def group_fields(key: str) -> list[str]:
    """Field names of the config node at ``key`` ('' = the top level); [] if unknown."""
    if key == "":
        return [f.name for f in dataclasses.fields(SimulateConfig)]
    cls = SCHEMAS.get(key)
    return [f.name for f in dataclasses.fields(cls)] if cls else []
