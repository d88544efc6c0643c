"""Structured-config schema: types for every key, range checks before anything runs.

Every group's schema is generated from the core dataclass it configures (same fields, types
and defaults, but mutable so Hydra can merge overrides), so the two cannot drift apart. The
few keys that only the CLI has (``residual.enabled``, ``residual.path``, ``data.path``,
``data.cache``) live in small subclasses of the generated schemas.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Optional

from hydra.core.config_store import ConfigStore

from ackermann.core.compensation import CompensationSettings, ResidualSettings
from ackermann.core.controller import ControllerGains
from ackermann.core.estimation import EstimatorSettings
from ackermann.core.experiment import MapSpec, SimSettings
from ackermann.core.geometry import SHAPE_KEYS
from ackermann.core.identification import IdentifySettings
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import AsymmetryParams, RobotParams, SurfaceParams
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import PlantSettings
from ackermann.core.predictor import PredictorSettings
from ackermann.core.trackers import TRACKERS, keys_of
from ackermann.core.training import NetworkSettings, TrainSettings
from ackermann.core.training_data import DataSettings

# the schema's type of a boolean key: untyped, so that OmegaConf keeps the value as given
# (its BooleanNode would turn 3 or "yes" into true); the builder accepts only true or false
# (``ackermann.conf.assembly.make`` and ``flag``)
FLAG_TYPE: Any = Any


def _config_type(tp: Any) -> Any:
    """The OmegaConf-friendly type of a field: ``X | None`` -> Optional[X], tuples -> lists,
    ``Literal["a", "b"]`` -> the values' type (the dataclass checks the value itself), a
    boolean untyped (``FLAG_TYPE``)."""
    if tp is bool:
        return FLAG_TYPE
    if typing.get_origin(tp) is typing.Literal:
        return type(typing.get_args(tp)[0])
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return Optional[_config_type(args[0])] if len(args) == 1 else Any  # noqa: UP045
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        return list[args[0]] if len(set(args)) == 1 else list[Any]  # type: ignore[valid-type]
    if typing.get_origin(tp) is list:
        item = typing.get_args(tp)[0]  # a list of dicts untyped: the core checks each item
        return list[Any] if item is dict or typing.get_origin(item) is dict else tp
    if typing.get_origin(tp) is dict:  # untyped: OmegaConf cannot merge a dict into a typed
        return Any  # Optional[Dict] that is None (the dataclass checks the value itself)
    return tp


def _default(f: dataclasses.Field) -> Any:
    """A field() spec with ``f``'s default (mutable defaults by factory, tuples as lists)."""
    if f.default_factory is not dataclasses.MISSING:
        factory = f.default_factory
        return field(
            default_factory=lambda: list(factory()) if isinstance(factory(), tuple) else factory()
        )
    if isinstance(f.default, tuple):
        value = list(f.default)
        return field(default_factory=lambda: list(value))
    return field(default=f.default)


def schema_of(
    cls: type, cli_first: tuple[tuple[str, Any, Any], ...] = (), name: str | None = None
) -> type:
    """A mutable dataclass with the fields, types and defaults of frozen dataclass ``cls``,
    after the CLI-only fields ``cli_first`` ((name, type, default), ...) if any."""
    hints = typing.get_type_hints(cls)
    specs = [(n, _config_type(tp), field(default=default)) for n, tp, default in cli_first]
    specs += [(f.name, _config_type(hints[f.name]), _default(f)) for f in dataclasses.fields(cls)]
    return dataclasses.make_dataclass(name or f"{cls.__name__}Schema", specs)


RobotSchema = schema_of(RobotParams)
AsymmetrySchema = schema_of(AsymmetryParams)
PlannerSchema = schema_of(PlannerParams)
SurfaceSchema = schema_of(SurfaceParams)
ControllerSchema = schema_of(ControllerGains)
PlantConfig = schema_of(PlantSettings)
SimConfig = schema_of(SimSettings)
ObstacleMapConfig = schema_of(MapSpec)
CompensationConfig = schema_of(CompensationSettings)
EstimatorConfig = schema_of(EstimatorSettings)
NetworkConfig = schema_of(NetworkSettings)
TrainSchema = schema_of(TrainSettings)
SensorsSchema = schema_of(SensorNoise)
PredictorConfig = schema_of(PredictorSettings)
# ``residual=on``: the trained network (``path``: residual.pt from train-residual) corrects the
# tracking law's commands; the CLI-only keys lead, as users read them in --cfg job
ResidualConfig = schema_of(
    ResidualSettings,
    (
        ("enabled", bool, False),
        ("path", str, "results/residual/kinematic-asymmetric.pt"),
    ),
    name="ResidualConfig",
)
_DataSchema = schema_of(DataSettings)
# ``identify``: the log (the command's LOG argument) and the name of the asymmetry file lead
IdentifySchema = schema_of(
    IdentifySettings,
    (("log", str, "???"), ("name", str, "identified")),
    name="IdentifySchema",
)


@dataclass
class DataConfig(_DataSchema):  # type: ignore[valid-type,misc]
    """Training data of ``train-residual``."""

    path: Optional[str] = None  # load this dataset (.npz) instead of simulating  # noqa: UP045
    cache: Any = True  # (a bool: FLAG_TYPE) keep simulated datasets by content hash and reuse them


@dataclass
class RobotAndLawConfig:
    """The groups every command shares: the robot, its plant, and the nominal law."""

    robot: RobotSchema = field(default_factory=RobotSchema)  # type: ignore[valid-type]
    plant: PlantConfig = field(default_factory=PlantConfig)  # type: ignore[valid-type]
    asymmetry: AsymmetrySchema = field(default_factory=AsymmetrySchema)  # type: ignore[valid-type]
    sim: SimConfig = field(default_factory=SimConfig)  # type: ignore[valid-type]
    surface: SurfaceSchema = field(default_factory=SurfaceSchema)  # type: ignore[valid-type]
    planner: PlannerSchema = field(default_factory=PlannerSchema)  # type: ignore[valid-type]
    controller: ControllerSchema = field(default_factory=ControllerSchema)  # type: ignore[valid-type]
    sensors: SensorsSchema = field(default_factory=SensorsSchema)  # type: ignore[valid-type]


@dataclass
class OutputConfig:
    """What a run writes besides metrics.csv, run.json and its config (always written)."""

    # (bools: FLAG_TYPE, so that OmegaConf keeps a non-boolean as given for build to refuse)
    figures: FLAG_TYPE = True  # the Fig. 10/11 panels or the turn test's figure (PNG and SVG)
    timeseries: FLAG_TYPE = True  # timeseries.csv, one row per step (animate needs it)


@dataclass
class SimulateConfig(RobotAndLawConfig):
    """Primary config of ``ackermann simulate``."""

    obstacles: ObstacleMapConfig = field(default_factory=ObstacleMapConfig)  # type: ignore[valid-type]
    scenario: Any = field(default_factory=dict)  # fields depend on scenario.kind
    residual: ResidualConfig = field(default_factory=ResidualConfig)  # type: ignore[valid-type]
    compensation: CompensationConfig = field(default_factory=CompensationConfig)  # type: ignore[valid-type]
    predictor: PredictorConfig = field(default_factory=PredictorConfig)  # type: ignore[valid-type]
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)  # type: ignore[valid-type]
    friction: float = 0.8  # mu [-], Table 5
    seed: int = 0
    output: OutputConfig = field(default_factory=OutputConfig)


@dataclass
class TrainResidualConfig(RobotAndLawConfig):
    """Primary config of ``ackermann train-residual``."""

    features: Any = "extended"  # paper | extended | adaptive | a list of feature names
    data: DataConfig = field(default_factory=DataConfig)
    network: NetworkConfig = field(default_factory=NetworkConfig)  # type: ignore[valid-type]
    train: TrainSchema = field(default_factory=TrainSchema)  # type: ignore[valid-type]
    output: Optional[str] = None  # where the artifact is also copied; null: run dir only  # noqa: UP045


@dataclass
class IdentifyConfig:
    """Primary config of ``ackermann identify``."""

    robot: RobotSchema = field(default_factory=RobotSchema)  # type: ignore[valid-type]
    plant: PlantConfig = field(default_factory=PlantConfig)  # type: ignore[valid-type]
    asymmetry: AsymmetrySchema = field(default_factory=AsymmetrySchema)  # type: ignore[valid-type]
    friction: float = 0.8  # mu [-], Table 5
    identify: IdentifySchema = field(default_factory=IdentifySchema)  # type: ignore[valid-type]


def register() -> None:
    """Put the schema in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="simulate_schema", node=SimulateConfig)
    cs.store(name="train_residual_schema", node=TrainResidualConfig)
    cs.store(name="identify_schema", node=IdentifyConfig)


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
    "predictor": PredictorConfig,
    "estimator": EstimatorConfig,
    "data": DataConfig,
    "network": NetworkConfig,
    "train": TrainSchema,
    "sensors": SensorsSchema,
    "identify": IdentifySchema,
}
# the core dataclass each group configures (tests check every preset against it)
CORE_CLASSES: dict[str, type] = {
    "robot": RobotParams,
    "plant": PlantSettings,
    "asymmetry": AsymmetryParams,
    "sim": SimSettings,
    "surface": SurfaceParams,
    "obstacles": MapSpec,
    "planner": PlannerParams,
    "controller": ControllerGains,
    "residual": ResidualSettings,
    "compensation": CompensationSettings,
    "predictor": PredictorSettings,
    "estimator": EstimatorSettings,
    "data": DataSettings,
    "network": NetworkSettings,
    "train": TrainSettings,
    "sensors": SensorNoise,
    "identify": IdentifySettings,
}
CLI_ONLY: dict[str, tuple[str, ...]] = {
    "residual": ("enabled", "path"),
    "data": ("path", "cache"),
    "identify": ("log", "name"),
}
TOP_LEVEL: dict[str, type] = {
    "simulate": SimulateConfig,
    "train_residual": TrainResidualConfig,
    "identify": IdentifyConfig,
}


def group_fields(key: str, config: str = "simulate") -> list[str]:
    """Field names of the config node at ``key`` ('' = the top level of ``config``); [] if
    unknown."""
    if key == "":
        return [f.name for f in dataclasses.fields(TOP_LEVEL[config])]
    cls = SCHEMAS.get(key)
    return [f.name for f in dataclasses.fields(cls)] if cls else []


def unknown_key_message(full_key: str, config: str = "simulate") -> str:
    """'<key>: unknown key; keys in <group>: ...' using the schema's field names."""
    parent, _, leaf = full_key.rpartition(".")
    known = group_fields(parent, config)
    where = parent or "the top level"
    if known:
        return f"{full_key}: unknown key '{leaf}'; keys in {where}: {', '.join(known)}"
    if parent == "data.asymmetry_ranges":
        return (
            f"{full_key}: give the ranges as one mapping, "
            f"data.asymmetry_ranges='{{{leaf}: [low, high], ...}}' (or add a key with "
            f"+{full_key}=[low,high])"
        )
    if parent == "controller.params":
        keys = "; ".join(
            f"{name}: {', '.join(keys_of(name))}" for name in TRACKERS if keys_of(name)
        )
        return f"{full_key}: unknown key '{leaf}'; a tracker's keys ({keys})"
    if parent.startswith("obstacles.obstacles"):
        keys = ", ".join(f"{shape}: {', '.join(k)}" for shape, k in SHAPE_KEYS.items())
        return f"{full_key}: unknown key '{leaf}'; an obstacle has name, type and ({keys})"
    return f"{full_key}: unknown key '{leaf}'"
