"""From a composed config to typed core objects, for every command: one place that validates
a config (a bad key or value -> :class:`UsageError` naming it) and assembles the experiment
with :mod:`ackermann.core.experiment`."""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.util
import json
import math
import os
import time
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ackermann.core.compensation import Compensation, CompensationSettings, ResidualSettings
from ackermann.core.controller import ControllerGains
from ackermann.core.estimation import EstimatorSettings
from ackermann.core.experiment import (
    ClosedLoopExperiment,
    MapSpec,
    SimSettings,
    build_map,
    check_start,
    check_start_pose,
    initial_state,
    keep_out,
    traction_of,
)
from ackermann.core.geometry import MapError, ObstacleMap
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import (
    MAX_SEED,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
    field_names,
    surface_name,
)
from ackermann.core.planner import PlannerParams, Reference, Traction, make_reference
from ackermann.core.plant import (
    MAX_SUBSTEPS,
    Plant,
    PlantKind,
    PlantSettings,
    automatic_substeps,
    pack_parameters,
)
from ackermann.core.predictor import PredictorSettings
from ackermann.core.residual import FEATURES, TARGETS, Network, feature_names
from ackermann.core.scenarios import ClosedLoop, TurnTest
from ackermann.core.training import ArtifactError, NetworkSettings, TrainSettings, load_artifact
from ackermann.core.training_data import DataSettings

from .errors import UsageError
from .schema import group_fields, unknown_key_message


@dataclass(frozen=True)
class Outputs:
    """Which of a run's optional files it writes (the ``output`` keys); metrics.csv, run.json
    and the config are always written."""

    figures: bool = True
    timeseries: bool = True


SCENARIO_KINDS = ("closed_loop", "turn_test")
T = TypeVar("T")


# --- the config's parts ---------------------------------------------------------------------


Config = DictConfig | dict[str, Any]  # a composed config, or its plain values (values_of)


def values_of(cfg: Config) -> dict[str, Any]:
    """The task part of a composed config as plain values (interpolations resolved, Hydra's
    own node left out): what every builder reads, and what ``config_hash`` hashes. A plain
    dict is returned as it is (a batch point: a group's values with the point's set)."""
    if isinstance(cfg, dict):
        return cfg
    out: dict[str, Any] = {}
    for k in cfg:
        if k == "hydra":
            continue
        value = cfg[k]
        out[str(k)] = (
            OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value
        )
    return out


def node(cfg: Config, key: str) -> dict[str, Any]:
    """The config group at ``key`` as a plain dict (interpolations resolved; a copy)."""
    value = (
        (dict(cfg[key]) if isinstance(cfg[key], dict) else cfg[key])
        if isinstance(cfg, dict)
        else OmegaConf.to_container(cfg[key], resolve=True)
    )
    if not isinstance(value, dict):
        raise UsageError(f"{key}: must be a config group, got {value!r}")
    return {str(k): v for k, v in value.items()}


def flag(key: str, value: Any, optional: bool = False) -> bool | None:
    """A boolean config value, as given: ``true`` or ``false`` (None where ``optional``);
    anything else (``3``, ``"yes"``, ``1.0``) -> UsageError naming ``key``. The schema keeps
    boolean keys untyped (``schema.FLAG_TYPE``) so that OmegaConf does not turn 3 into true
    before this check sees it."""
    if isinstance(value, bool | np.bool_) or (optional and value is None):
        return None if value is None else bool(value)
    raise UsageError(f"{key} must be true or false (got {value!r})")


_BOOLEAN_FIELDS: dict[type, dict[str, bool]] = {}  # by class: its fields do not change


def boolean_fields(cls: type) -> dict[str, bool]:
    """{name: optional} of the fields of dataclass ``cls`` typed ``bool`` (or ``bool | None``);
    worked out once per class (a robot's build asks for each of its groups)."""
    if cls not in _BOOLEAN_FIELDS:
        _BOOLEAN_FIELDS[cls] = _boolean_fields(cls)
    return _BOOLEAN_FIELDS[cls]


def _boolean_fields(cls: type) -> dict[str, bool]:
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        args = (
            set(typing.get_args(tp))
            if typing.get_origin(tp) in (typing.Union, types.UnionType)
            else {tp}
        )
        if bool in args and args <= {bool, type(None)}:
            out[f.name] = type(None) in args
    return out


def make(cls: type[T], key: str, values: dict[str, Any]) -> T:
    """Instantiate ``cls`` from config ``values``; unknown keys, a boolean key given anything
    but true or false, and range errors -> UsageError."""
    allowed = field_names(cls)
    for name in values:
        if name not in allowed:
            if key:
                where = f"keys in {key}: {', '.join(allowed)}"
                raise UsageError(f"{key}.{name}: unknown key '{name}'; {where}")
            raise UsageError(unknown_key_message(name))
    for name, optional in boolean_fields(cls).items():
        if name in values:
            flag(f"{key + '.' if key else ''}{name}", values[name], optional)
    try:
        return cls(**values)
    except ParameterError as exc:
        raise UsageError(f"{key + '.' if key else ''}{exc}") from exc


def choices(cfg: Config) -> dict[str, Any]:
    """The config-group options picked for this run (``obstacles=dense`` -> "dense")."""
    if HydraConfig.initialized():
        return dict(HydraConfig.get().runtime.choices)
    hydra_node = cfg.get("hydra") if isinstance(cfg, DictConfig) else None
    return dict(hydra_node.runtime.choices) if hydra_node is not None else {}


# the identifier columns beside the metrics (identifiers())
IDENTIFIER_KEYS = (
    "scenario",
    "map",
    "robot",
    "plant",
    "asymmetry",
    "friction",
    "surface",
    "unevenness",
    "seed",
    "residual",
    "compensation",
    "overrides",
    "config_hash",
)


def identifiers(
    cfg: Config, picked: dict[str, Any], overrides: list[str] | None = None
) -> dict[str, Any]:
    """Config identifiers written beside every metric (what produced this row): the options
    picked, then ``overrides`` (the run's own, as given; default the current Hydra run's) and
    ``config_hash`` (of the whole resolved config: equal hashes, equal configs)."""
    if overrides is None:
        overrides = list(HydraConfig.get().overrides.task) if HydraConfig.initialized() else []
    friction = cfg["friction"] if isinstance(cfg, dict) else cfg.friction
    return {
        "scenario": picked.get("scenario", "?"),
        "map": picked.get("obstacles", "?"),
        "robot": picked.get("robot", "?"),
        "plant": picked.get("plant", "?"),
        "asymmetry": picked.get("asymmetry", "?"),
        "friction": float(friction),
        "surface": surface_name(float(friction)),
        "unevenness": picked.get("surface", "?"),
        "seed": int(cfg["seed"] if isinstance(cfg, dict) else cfg.seed),
        "residual": picked.get("residual", "?"),
        "compensation": picked.get("compensation", "?"),
        "overrides": " ".join(overrides),
        "config_hash": config_hash(cfg),
    }


def config_hash(cfg: Config) -> str:
    """``cfg-`` and 16 hex digits of the resolved config's SHA-256, Hydra's own node and the
    ``output`` keys left out: which files a run writes does not change its numbers, so the
    same run with and without its figures hashes alike (and as before those keys existed)."""
    values = {k: v for k, v in values_of(cfg).items() if k != "output"}
    text = json.dumps(values, sort_keys=True, default=str)
    return "cfg-" + hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass(frozen=True)
class RobotSetup:
    """The groups every command shares, built and checked (the robot, its plant, the law)."""

    robot: RobotParams
    asymmetry: AsymmetryParams
    plant: PlantSettings
    sim: SimSettings
    surface: SurfaceParams
    planner: PlannerParams
    gains: ControllerGains
    sensors: SensorNoise


def build_robot(cfg: Config, config: str) -> RobotSetup:
    """Check the top-level keys of ``config`` and build the shared groups."""
    known = set(group_fields("", config))
    for name in cfg:
        if name not in known and name != "hydra":
            raise UsageError(unknown_key_message(str(name), config))
    setup = RobotSetup(
        robot=make(RobotParams, "robot", node(cfg, "robot")),
        asymmetry=make(AsymmetryParams, "asymmetry", node(cfg, "asymmetry")),
        plant=make(PlantSettings, "plant", node(cfg, "plant")),
        sim=make(SimSettings, "sim", node(cfg, "sim")),
        surface=make(SurfaceParams, "surface", node(cfg, "surface")),
        planner=make(PlannerParams, "planner", node(cfg, "planner")),
        gains=make(ControllerGains, "controller", node(cfg, "controller")),
        sensors=make(SensorNoise, "sensors", node(cfg, "sensors")),
    )
    if setup.sim.substeps is None:  # the automatic sub-steps: bounded, or the run never ends
        packed = pack_parameters(setup.robot, setup.asymmetry, GroundParams())
        needed = automatic_substeps(packed, setup.plant.kind, setup.sim.dt)
        if needed > MAX_SUBSTEPS:
            raise UsageError(
                f"robot: these parameters make the model too stiff to integrate: "
                f"{needed:.3g} RK4 sub-steps per sim.dt = {setup.sim.dt:g} s (at "
                f"most {MAX_SUBSTEPS}); a mass or inertia near zero?"
            )
    top = setup.robot.top_speed
    for key in ("max_speed", "start_speed"):
        value = getattr(setup.planner, key)
        if value > top:
            raise UsageError(
                f"planner.{key} must be <= the robot's top speed at "
                f"robot.max_drive_voltage ({top:.4g} m/s); got {value:g}"
            )
    return setup


# --- simulate ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulationSetup:
    """Everything a simulate run needs, built and validated from the composed config.

    ``experiment`` is the closed-loop run (its reference None when not planned yet) for
    ``scenario_kind == "closed_loop"``; ``turn_test`` the scenario for ``"turn_test"``.
    """

    scenario_kind: str
    shared: RobotSetup
    ground: GroundParams
    plant: Plant
    seed: int
    experiment: ClosedLoopExperiment | None = None
    turn_test: TurnTest | None = None
    notes: tuple[str, ...] = ()  # one-line notes on settings that act otherwise than asked
    outputs: Outputs = Outputs()  # the optional files the run writes (the output keys)

    @property
    def robot(self) -> RobotParams:
        return self.shared.robot

    @property
    def asymmetry(self) -> AsymmetryParams:
        return self.shared.asymmetry

    @property
    def sim(self) -> SimSettings:
        return self.shared.sim


def build_simulation(
    cfg: Config,
    plan: bool = True,
    picked: dict[str, Any] | None = None,
    network: Network | None = None,
) -> SimulationSetup:
    """Validate a composed ``simulate`` config (or its plain values) and build its core
    objects; ``plan=False`` leaves a closed loop's reference unplanned (None). ``picked``: the
    config-group choices (default: the current Hydra config's). ``network``: with
    ``residual=on``, the network to use (default: the artifact at ``residual.path``)."""
    picked = choices(cfg) if picked is None else picked
    cfg = values_of(cfg)
    shared = build_robot(cfg, "simulate")
    robot, sim = shared.robot, shared.sim
    ground = make(GroundParams, "", {"friction": cfg["friction"]})
    if (
        isinstance(cfg["seed"], bool)
        or not isinstance(cfg["seed"], int)
        or not 0 <= cfg["seed"] <= MAX_SEED
    ):
        raise UsageError(f"seed must be an integer in [0, 2^63 - 1] (got {cfg['seed']!r})")
    seed = int(cfg["seed"])
    outputs = build_outputs(cfg)
    try:
        check_start(sim, robot)
    except ParameterError as exc:
        raise UsageError(f"sim.{exc}") from exc
    scenario_values = node(cfg, "scenario")
    kind = scenario_values.pop("kind", None)
    if kind not in SCENARIO_KINDS:
        raise UsageError(f"scenario.kind must be one of {', '.join(SCENARIO_KINDS)} (got {kind!r})")
    check_memory(sim, robots=2 if kind == "turn_test" else 1)
    predictor = make(PredictorSettings, "predictor", node(cfg, "predictor"))
    estimator = make(
        EstimatorSettings, "estimator", node(cfg, "estimator") if "estimator" in cfg else {}
    )
    if kind == "turn_test":
        if predictor.kind != "none":
            raise UsageError(
                f"predictor={predictor.kind}: the dead-time predictor is part of the "
                "tracking law: use it with scenario=closed_loop (the turn test is "
                "open loop; predictor=none)"
            )
        residual_on = flag("residual.enabled", cfg["residual"]["enabled"])
        if residual_on or cfg["compensation"]["kind"] != "none":
            raise UsageError(
                "residual=on and compensation=... correct the tracking law: "
                "use them with scenario=closed_loop (the turn test is open "
                "loop)"
            )
        if shared.sensors.active:
            raise UsageError(
                "sensors: measurement noise is what the tracking law reads: use "
                "it with scenario=closed_loop (the turn test is open loop; "
                "sensors=ideal)"
            )
        if estimator.active:
            raise UsageError(
                "estimator: the state estimator feeds the tracking law: use it "
                "with scenario=closed_loop (the turn test is open loop; "
                "estimator=none)"
            )
        turn_test = _turn_test(scenario_values, shared)
        plant = Plant.create(
            robot,
            shared.asymmetry,
            ground,
            kind=shared.plant.kind,
            dt=sim.dt,
            substeps=sim.substeps,
            surface=shared.surface,
            seed=seed,
        )
        return SimulationSetup(
            scenario_kind="turn_test",
            shared=shared,
            ground=ground,
            plant=plant,
            seed=seed,
            turn_test=turn_test,
            notes=_substep_notes(plant, sim),
            outputs=outputs,
        )
    scenario = make(ClosedLoop, "scenario", scenario_values)
    spec = make(MapSpec, "obstacles", node(cfg, "obstacles"))
    name = str(picked.get("obstacles", "map"))
    obstacle_map = _obstacle_map(name, spec, robot, shared.planner)
    given = network is not None
    compensation, network, trained_plant = build_compensation(cfg, robot, sim, network)
    if network is not None and shared.gains.model != "nominal":
        raise UsageError(
            "controller.model: the residual network predicts the residual of "
            "the nominal model; with residual=on use "
            "controller.model=nominal"
        )
    try:
        compensation.check_stable(shared.gains.kp, shared.gains.kd)
    except ParameterError as exc:
        raise UsageError(f"compensation.{exc}") from exc

    def planning(
        m: ObstacleMap, planner: PlannerParams, s: SimSettings, traction: Traction | None
    ) -> Reference | None:
        return plan_reference(m, spec, planner, s, traction) if plan else None

    try:
        check_start_pose(sim, obstacle_map, robot)
    except ParameterError as exc:
        raise UsageError(f"sim.{exc}") from exc
    traction = traction_of(robot, ground, shared.gains)
    try:
        if traction is not None:
            traction.check(shared.planner)
    except ParameterError as exc:
        raise UsageError(str(exc)) from exc
    experiment = ClosedLoopExperiment.create(
        obstacle_map,
        robot=robot,
        asymmetry=shared.asymmetry,
        ground=ground,
        plant_kind=shared.plant.kind,
        sim=sim,
        surface=shared.surface,
        planner=shared.planner,
        gains=shared.gains,
        scenario=scenario,
        compensation=compensation,
        network=network,
        seed=seed,
        planning=planning,
        sensors=shared.sensors,
        predictor=predictor,
        estimator=estimator,
    )
    notes = _substep_notes(experiment.plant, sim)
    if estimator.active and not shared.sensors.active:
        notes += (
            "estimator=kalman with sensors=ideal: the measurement is exact and the "
            "filter passes it through",
        )
    if network is not None:
        notes += () if given else (network_note(str(cfg["residual"]["path"])),)
    if trained_plant is not None and trained_plant != shared.plant.kind:
        notes += (
            f"residual.path was trained on plant={trained_plant}; this run is "
            f"plant={shared.plant.kind}",
        )
    return SimulationSetup(
        scenario_kind="closed_loop",
        shared=shared,
        ground=ground,
        plant=experiment.plant,
        seed=seed,
        experiment=experiment,
        notes=notes,
        outputs=outputs,
    )


def build_outputs(cfg: Config) -> Outputs:
    """The ``output`` keys: which optional files the run writes (true or false each)."""
    given = dict(cfg.get("output") or {})  # its keys: the schema's (Hydra refuses others)
    return Outputs(**{key: bool(flag(f"output.{key}", value)) for key, value in given.items()})


# built maps by name, content and keep-out distance (one process: a sweep's points share them;
# a polygon map's checks take ~5 ms), or why the map is refused
_MAPS: dict[str, ObstacleMap | UsageError] = {}
V = TypeVar("V")


def _remembered(cache: dict[str, Any], key: str, make: Callable[[], V]) -> V:
    """``make()`` once per process for ``key``; a UsageError it raises is remembered too (the
    points or jobs that share it fail at once, with the same line)."""
    if key not in cache:
        try:
            cache[key] = make()
        except UsageError as exc:
            cache[key] = exc
    found = cache[key]
    if isinstance(found, UsageError):
        raise UsageError(str(found))
    return found


def _obstacle_map(
    name: str, spec: MapSpec, robot: RobotParams, planner: PlannerParams
) -> ObstacleMap:
    """The checked obstacle map of a course, built once per process for the same content and
    keep-out distance."""

    def make() -> ObstacleMap:
        try:
            return build_map(name, spec, robot, planner)
        except MapError as exc:
            raise UsageError(f"obstacles: {exc}") from exc
        except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
            raise UsageError(
                f"obstacles: malformed map entry ({type(exc).__name__}: {exc})"
            ) from exc

    key = json.dumps(
        [name, dataclasses.asdict(spec), keep_out(robot, planner)], sort_keys=True, default=repr
    )
    return _remembered(_MAPS, key, make)


def _substep_notes(plant: Plant, sim: SimSettings) -> tuple[str, ...]:
    """A note where ``sim.substeps`` is below what the model's stiffness needs."""
    needed = automatic_substeps(plant.params[0], plant.kind, plant.dt)
    if sim.substeps is not None and sim.substeps < needed:
        return (
            f"sim.substeps={sim.substeps} is below the {needed} RK4 sub-steps this model's "
            "stiffness needs (sim.substeps=null picks them): results may be inaccurate",
        )
    return ()


BYTES_PER_STEP = 3000  # [B] a run's memory per step and robot: states, evaluation, the CSV text


def physical_memory() -> float:
    """[B] this machine's memory (16 GB where the system does not say)."""
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not a POSIX system
        return 16e9


def check_memory(sim: SimSettings, robots: int = 1) -> None:
    """Refuse, before it starts, a run whose steps would not fit in half this machine's memory
    (the history, its evaluation and the written table grow with sim.duration / sim.dt)."""
    steps = sim.duration / sim.dt
    need = steps * robots * BYTES_PER_STEP
    memory = physical_memory()
    if need > 0.5 * memory:
        fits = 0.5 * memory / (robots * BYTES_PER_STEP)
        raise UsageError(
            f"sim.duration / sim.dt = {steps:.3g} steps would need about "
            f"{need / 1e9:.0f} GB of memory (this machine has {memory / 1e9:.0f} GB; "
            f"at most {fits:.2g} steps fit): shorten sim.duration or raise "
            "sim.dt"
        )


def kinematic_friction_note(setup: SimulationSetup) -> str:
    """What friction does on the no-slip plant (it never slides): nothing in the open-loop
    turn test or without ``controller.traction_aware``; otherwise it sets the limits of the
    traction-aware reference and tracking law."""
    if setup.experiment is not None and setup.shared.gains.traction_aware:
        return (
            "friction acts on plant=kinematic only through the traction-aware reference "
            "and tracking law (controller.traction_aware keeps them within mu); the "
            "no-slip plant itself never slides"
        )
    why = (
        "the open-loop turn test has no traction-aware reference or law"
        if setup.experiment is None
        else "controller.traction_aware=false"
    )
    return f"friction acts on plant=dynamic only here (the no-slip plant never slides; {why})"


# [B] per step and course of the training data's simulation: every feature twice (the
# compiled kernel's output and the array it is copied into), the targets twice, the states
# (and what the sensors measured), the reference and the commands
BYTES_PER_COURSE_STEP = 8 * (2 * len(FEATURES) + 2 * len(TARGETS) + 2 * 8 + 6 + 2)
# [B] per kept sample: its features, targets, course and time, the concatenated copy, and the
# network's float32 copy of features and targets
BYTES_PER_SAMPLE = 8 * 2 * (len(FEATURES) + len(TARGETS) + 2) + 4 * (len(FEATURES) + len(TARGETS))


def course_steps(data: DataSettings, planner: PlannerParams, dt: float) -> float:
    """A bound on the steps of the longest random course (all are padded to it): out and back
    over data.max_distance with detours, the turn-around, at half the lowest peak speed, and
    the 2 s of rest the data keeps after arrival."""
    length = 2.5 * data.max_distance + 2 * math.pi * planner.turn_radius + 2.0
    return (length / (0.5 * min(data.min_speed, planner.max_speed)) + 2.0) / dt


def check_training_memory(data: DataSettings, planner: PlannerParams, dt: float) -> None:
    """Refuse, before any course is simulated, training data that would not fit in half this
    machine's memory: the simulation grows with data.trajectories (times the course length),
    the dataset and its training copies with data.samples."""
    steps = course_steps(data, planner, dt)
    simulation = data.trajectories * steps * BYTES_PER_COURSE_STEP
    dataset = min(data.samples, data.trajectories * steps) * BYTES_PER_SAMPLE
    memory = physical_memory()
    if simulation + dataset > 0.5 * memory:
        courses = 0.5 * memory / (steps * (BYTES_PER_COURSE_STEP + BYTES_PER_SAMPLE))
        raise UsageError(
            f"data.trajectories = {data.trajectories} courses of up to {steps:.3g} "
            f"steps and data.samples = {data.samples} would need about "
            f"{(simulation + dataset) / 1e9:.3g} GB of memory (simulation "
            f"{simulation / 1e9:.3g} GB, dataset {dataset / 1e9:.3g} GB; at most "
            f"{0.5 * memory / 1e9:.0f} GB, half of this machine's): lower "
            f"data.trajectories (about {max(int(courses), 0)} fit) or "
            "data.samples"
        )


def check_simulation(cfg: DictConfig) -> SimulationSetup:
    """A sweep point's check: everything but planning (its job plans, and a course the planner
    cannot solve fails that job alone)."""
    return build_simulation(cfg, plan=False)


def _turn_test(values: dict[str, Any], shared: RobotSetup) -> TurnTest:
    robot, sim = shared.robot, shared.sim
    scenario = make(TurnTest, "scenario", values)
    if scenario.steer_rate_command > robot.max_steer_rate_command:
        raise UsageError(
            f"scenario.steer_rate_command must be <= robot.max_steer_rate_command "
            f"({robot.max_steer_rate_command:g} rad/s); got {scenario.steer_rate_command:g}"
        )
    try:
        scenario.check_duration(sim.duration, sim.dt)
    except ParameterError as exc:
        raise UsageError(f"sim.{exc}") from None
    return scenario


# planned references, or why planning failed (a sweep's jobs then fail at once), by map +
# planner + timing (one process)
_REFERENCES: dict[str, Reference | UsageError] = {}


def plan_reference(
    obstacle_map: ObstacleMap,
    spec: MapSpec,
    planner: PlannerParams,
    sim: SimSettings,
    traction: Traction | None = None,
) -> Reference:
    """The course's planned reference (planned once per process for the same map, planner,
    timing and traction; a planning failure is remembered too)."""

    def make() -> Reference:
        try:
            return make_reference(
                obstacle_map, planner, dt=sim.dt, duration=sim.duration, traction=traction
            )
        except MapError as exc:
            raise UsageError(f"obstacles: {exc}") from exc

    key = json.dumps(
        [
            dataclasses.asdict(spec),
            repr(planner),
            sim.dt,
            sim.duration,
            # what of mu the reference depends on: the limits it sets
            None if traction is None else traction.limits(planner),
        ],
        sort_keys=True,
        default=str,
    )
    return _remembered(_REFERENCES, key, make)


def build_compensation(
    cfg: Config, robot: RobotParams, sim: SimSettings, network: Network | None = None
) -> tuple[Compensation, Network | None, str | None]:
    """The run's Compensation (compensation group + residual group), network, and the plant
    the network was trained on, checked. ``network``: with ``residual=on``, this one, not the
    artifact at ``residual.path`` (a network in memory: its training plant is not known)."""
    res = node(cfg, "residual")
    enabled, path = bool(flag("residual.enabled", res.pop("enabled"))), str(res.pop("path"))
    residual = make(ResidualSettings, "residual", res)
    settings = make(CompensationSettings, "compensation", node(cfg, "compensation"))
    if enabled and settings.source != "none":
        raise UsageError(
            f"residual=on and compensation={settings.kind} both correct with a "
            "residual estimate; pick one (compensation=none or integral "
            "go with residual=on)"
        )
    trained_plant = None
    if not enabled:
        network = None
    elif network is None:
        network, trained_plant = load_network(path, robot, sim.dt)
    return Compensation.from_settings(settings, residual, network=enabled), network, trained_plant


_NETWORKS: dict[tuple[str, float], tuple[Network, dict]] = {}  # by path and modification time


def load_network(path: str, robot: RobotParams, dt: float) -> tuple[Network, str | None]:
    """The residual network at ``path``, checked against this run's robot and period, and the
    plant it was trained on."""
    key: tuple[str, float] | None
    try:
        key = (os.path.abspath(path), os.path.getmtime(path))
    except OSError:
        key = None
    if key is None or key not in _NETWORKS:
        try:
            loaded = load_artifact(path)
        except ArtifactError as exc:
            raise UsageError(f"residual.path: {exc}") from exc
        if key is not None:
            _NETWORKS[key] = loaded
    else:
        loaded = _NETWORKS[key]
    network, meta = loaded
    trained_dt = meta.get("dt")
    if trained_dt is None or abs(float(trained_dt) - dt) > 1e-12:
        raise UsageError(
            f"residual.path: {path} was trained at sim.dt = {trained_dt}; this run "
            f"has sim.dt = {dt:g} (the residual is per control period)"
        )
    trained_robot = meta.get("robot") or {}
    for f in dataclasses.fields(robot):
        mine, theirs = getattr(robot, f.name), trained_robot.get(f.name, "missing")
        same = mine == theirs or (
            isinstance(mine, (int, float))
            and isinstance(theirs, (int, float))
            and math.isclose(float(mine), float(theirs), rel_tol=1e-9, abs_tol=1e-12)
        )
        if not same:
            raise UsageError(
                f"residual.path: {path} was trained for another robot "
                f"(robot.{f.name} = {theirs}, this run has {mine}); train one for "
                "this robot with `ackermann train-residual`"
            )
    plant = meta.get("plant")
    return network, None if plant is None else str(plant)


def network_note(path: str) -> str:
    """Which network a ``residual=on`` run uses: its path, when it was trained, its test R^2,
    and the earlier versions train-residual kept beside it."""
    key = (os.path.abspath(path), os.path.getmtime(path))
    meta = _NETWORKS[key][1] if key in _NETWORKS else {}
    when = str(meta.get("trained_at") or time.strftime("%Y-%m-%d %H:%M", time.localtime(key[1])))
    r2 = (meta.get("metrics") or {}).get("r2_mean")
    quality = f", test R^2 {float(r2):.3f}" if isinstance(r2, (int, float)) else ""
    p = Path(path)
    kept = sorted(p.parent.glob(f"{p.stem}.*{p.suffix}"))
    earlier = (
        (
            f"; {len(kept)} earlier version{'s' if len(kept) != 1 else ''} kept beside it "
            f"(residual.path=... picks one)"
        )
        if kept
        else ""
    )
    return f"residual network {path} (trained {when}{quality}){earlier}"


def start_state(setup: SimulationSetup) -> np.ndarray:
    """``(1, n)`` the run's initial state (a closed loop's offset drawn from its seed)."""
    if setup.experiment is not None:
        return setup.experiment.initial_state()
    return initial_state(setup.plant, setup.sim)


# --- train-residual ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TrainingSetup:
    """Everything a train-residual run needs, built and validated from the composed config."""

    robot: RobotParams
    asymmetry: AsymmetryParams
    plant_kind: PlantKind
    dt: float
    surface: SurfaceParams
    planner: PlannerParams
    gains: ControllerGains
    data: DataSettings
    data_path: str | None
    cache: bool
    features: tuple[str, ...]
    network: NetworkSettings
    train: TrainSettings
    output: str | None
    sensors: SensorNoise = SensorNoise()


TRAIN_EXTRA = (
    "pip install 'ackermann-runner[train]' (in a clone: .venv/bin/pip install -e '.[train]')"
)


def require_training_libraries() -> None:
    """UsageError (one line) if PyTorch or ONNX, which only training needs, is not installed."""
    missing = [
        name
        for name, module in (("PyTorch", "torch"), ("ONNX", "onnx"))
        if importlib.util.find_spec(module) is None
    ]
    if missing:
        raise UsageError(
            f"training needs {' and '.join(missing)}, which the base install leaves "
            f"out: {TRAIN_EXTRA}; README, Installing: PyTorch's CPU-only "
            "build"
        )


def build_training(cfg: Config, *, libraries: bool = True) -> TrainingSetup:
    """Validate a composed ``train_residual`` config (or its plain values) and build its
    settings; ``libraries``: refuse it where PyTorch or ONNX is missing."""
    if libraries:
        require_training_libraries()
    shared = build_robot(cfg, "train_residual")
    if shared.gains.model != "nominal":
        raise UsageError(
            f"controller.model: the network learns the residual of the nominal "
            f"model, so training needs controller.model=nominal (got "
            f"{shared.gains.model})"
        )
    data = node(cfg, "data")
    data_path, cache = data.pop("path"), bool(flag("data.cache", data.pop("cache")))
    data["frictions"] = tuple(float(v) for v in data["frictions"])
    data_settings = make(DataSettings, "data", data)
    if data_settings.max_speed > shared.robot.top_speed:
        raise UsageError(
            f"data.max_speed must be <= the robot's top speed at "
            f"robot.max_drive_voltage ({shared.robot.top_speed:.4g} m/s); got "
            f"{data_settings.max_speed:g}"
        )
    if data_path is not None and not Path(data_path).is_file():
        raise UsageError(f"data.path: {data_path}: no such dataset file")
    if data_path is None:  # it simulates
        check_training_memory(data_settings, shared.planner, shared.sim.dt)
    spec = values_of(cfg)["features"]
    if not isinstance(spec, (str, list)):
        raise UsageError(
            f"features: must be paper, extended, adaptive or a list of names (got {spec!r})"
        )
    try:
        features = feature_names(spec)
    except ValueError as exc:
        raise UsageError(f"features: {exc}") from exc
    net = node(cfg, "network")
    net["hidden"] = tuple(int(h) for h in net["hidden"])
    output = values_of(cfg).get("output")
    if output is not None and Path(str(output)).is_dir():
        raise UsageError(
            f"output: {output} is a directory; give a file path for the network "
            "(e.g. output=results/residual/mine.pt)"
        )
    return TrainingSetup(
        robot=shared.robot,
        asymmetry=shared.asymmetry,
        plant_kind=shared.plant.kind,
        dt=shared.sim.dt,
        surface=shared.surface,
        planner=shared.planner,
        gains=shared.gains,
        data=data_settings,
        data_path=data_path,
        cache=cache,
        features=features,
        network=make(NetworkSettings, "network", net),
        train=make(TrainSettings, "train", node(cfg, "train")),
        output=None if output is None else str(output),
        sensors=shared.sensors,
    )
