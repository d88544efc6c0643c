"""From a composed config to typed core objects, for every command: one place that validates
a config (a bad key or value -> :class:`UsageError` naming it) and assembles the experiment
with :mod:`ackermann.core.experiment`."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from omegaconf import DictConfig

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
from ackermann.core.identification.excitation import Excitation
from ackermann.core.manoeuvres import MANOEUVRES, Manoeuvre
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import (
    MAX_SEED,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
)
from ackermann.core.planner import PlannerParams, Reference, Traction, make_reference
from ackermann.core.plant import (
    MAX_SUBSTEPS,
    Plant,
    PlantSettings,
    automatic_substeps,
    pack_parameters,
)
from ackermann.core.predictor import PredictorSettings
from ackermann.core.residual import Network
from ackermann.core.scenarios import ClosedLoop, TurnTest
from ackermann.core.training import ArtifactError, load_artifact

from .errors import UsageError
from .schema import group_fields, unknown_key_message
from .values import (
    Config,
    choices,
    flag,
    make,
    node,
    values_of,
)


@dataclass(frozen=True)
class Outputs:
    """Which of a run's optional files it writes (the ``output`` keys); metrics.csv, run.json
    and the config are always written."""

    figures: bool = True
    timeseries: bool = True


SCENARIO_KINDS = ("closed_loop", "turn_test", *MANOEUVRES, "identification")
# the open-loop scenarios: the commands are the scenario's, no tracking law runs
OPEN_LOOP = ("turn_test", *(name for name, m in MANOEUVRES.items() if m.loop == "open"))
T = TypeVar("T")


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
    ``scenario_kind == "closed_loop"``; ``turn_test`` the scenario for ``"turn_test"``;
    ``manoeuvre`` a standard manoeuvre's settings, with ``experiments`` its left and right
    closed-loop runs where it is closed loop.
    """

    scenario_kind: str
    shared: RobotSetup
    ground: GroundParams
    plant: Plant
    seed: int
    experiment: ClosedLoopExperiment | None = None
    turn_test: TurnTest | None = None
    manoeuvre: Manoeuvre | None = None
    experiments: tuple[ClosedLoopExperiment, ...] = ()
    excitation: Excitation | None = None  # scenario=identification's settings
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
    check_memory(sim, robots=1 if kind == "closed_loop" else 2)
    predictor = make(PredictorSettings, "predictor", node(cfg, "predictor"))
    estimator = make(
        EstimatorSettings, "estimator", node(cfg, "estimator") if "estimator" in cfg else {}
    )
    if kind == "identification":
        return _identification(
            cfg, scenario_values, shared, ground, seed, outputs, predictor, estimator
        )
    if kind in OPEN_LOOP:
        what = "the turn test" if kind == "turn_test" else f"scenario={kind}"
        if predictor.kind != "none":
            raise UsageError(
                f"predictor={predictor.kind}: the dead-time predictor is part of the "
                "tracking law: use it with scenario=closed_loop or a closed-loop manoeuvre "
                f"({what} is open loop; predictor=none)"
            )
        residual_on = flag("residual.enabled", cfg["residual"]["enabled"])
        if residual_on or cfg["compensation"]["kind"] != "none":
            raise UsageError(
                "residual=on and compensation=... correct the tracking law: "
                "use them with scenario=closed_loop or a closed-loop manoeuvre "
                f"({what} is open loop)"
            )
        if shared.sensors.active:
            raise UsageError(
                "sensors: measurement noise is what the tracking law reads: use "
                "it with scenario=closed_loop or a closed-loop manoeuvre "
                f"({what} is open loop; sensors=ideal)"
            )
        if estimator.active:
            raise UsageError(
                "estimator: the state estimator feeds the tracking law: use it "
                "with scenario=closed_loop or a closed-loop manoeuvre "
                f"({what} is open loop; estimator=none)"
            )
        turn_test, manoeuvre = None, None
        if kind == "turn_test":
            turn_test = _turn_test(scenario_values, shared)
        else:
            manoeuvre = _manoeuvre(kind, scenario_values, shared)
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
            scenario_kind=kind,
            shared=shared,
            ground=ground,
            plant=plant,
            seed=seed,
            turn_test=turn_test,
            manoeuvre=manoeuvre,
            notes=_substep_notes(plant, sim),
            outputs=outputs,
        )
    closed_manoeuvre: Any = None
    if kind == "closed_loop":
        scenario = make(ClosedLoop, "scenario", scenario_values)
        spec = make(MapSpec, "obstacles", node(cfg, "obstacles"))
        name = str(picked.get("obstacles", "map"))
        obstacle_map = _obstacle_map(name, spec, robot, shared.planner)
    else:  # a closed-loop manoeuvre: its own course and reference, driven through
        placed = [key for key in ("x0", "y0", "psi0") if getattr(sim, key) is not None]
        if placed:
            raise UsageError(
                f"sim.{placed[0]}: scenario={kind} starts on its own course (the start of its "
                "reference, mirrored for the right run); leave sim.x0, y0, psi0 at null"
            )
        closed_manoeuvre = _manoeuvre(kind, scenario_values, shared)
        scenario = ClosedLoop(stop_at_collision=False)
        sim = dataclasses.replace(sim, v_x0=closed_manoeuvre.entry_speed)
        obstacle_map = closed_manoeuvre.course(kind, robot, +1)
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
        if closed_manoeuvre is not None:  # the left run's (the right one is its mirror)
            return closed_manoeuvre.reference(robot, s.dt, s.duration, +1) if plan else None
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
    if closed_manoeuvre is not None:
        mirrored = dataclasses.replace(
            experiment,
            obstacle_map=closed_manoeuvre.course(kind, robot, -1),
            reference=closed_manoeuvre.reference(robot, sim.dt, sim.duration, -1) if plan else None,
        )
        return SimulationSetup(
            scenario_kind=kind,
            shared=shared,
            ground=ground,
            plant=experiment.plant,
            seed=seed,
            manoeuvre=closed_manoeuvre,
            experiments=(experiment, mirrored),
            notes=notes,
            outputs=outputs,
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

    fields = {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}  # (plain values)
    key = json.dumps([name, fields, keep_out(robot, planner)], sort_keys=True, default=repr)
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
        if setup.scenario_kind == "turn_test"
        else f"scenario={setup.scenario_kind} is open loop"
        if setup.experiment is None and not setup.experiments
        else "controller.traction_aware=false"
    )
    return f"friction acts on plant=dynamic only here (the no-slip plant never slides; {why})"


def check_simulation(cfg: DictConfig) -> SimulationSetup:
    """A sweep point's check: everything but planning (its job plans, and a course the planner
    cannot solve fails that job alone)."""
    return build_simulation(cfg, plan=False)


def _manoeuvre(kind: str, values: dict[str, Any], shared: RobotSetup) -> Manoeuvre:
    """The checked settings of a standard manoeuvre (its keys, the robot's limits, the run's
    duration)."""
    manoeuvre = make(MANOEUVRES[kind], "scenario", values)
    try:
        manoeuvre.check(shared.robot, shared.sim.duration, shared.sim.dt)
    except ParameterError as exc:
        where = "sim" if exc.key == "duration" else "scenario"
        raise UsageError(f"{where}.{exc}") from None
    return manoeuvre


def _identification(
    cfg: dict[str, Any],
    values: dict[str, Any],
    shared: RobotSetup,
    ground: GroundParams,
    seed: int,
    outputs: Outputs,
    predictor: PredictorSettings,
    estimator: EstimatorSettings,
) -> SimulationSetup:
    """``scenario=identification``: the excitation's settings, checked against the robot."""
    for key in ("drive_voltages", "step_angles_deg"):
        if key in values:
            if not isinstance(values[key], list):
                raise UsageError(f"scenario.{key} must be a list of numbers (got {values[key]!r})")
            values[key] = tuple(values[key])
    excitation = make(Excitation, "scenario", values)
    a, robot = shared.asymmetry, shared.robot
    lags = [v for v in (a.steer_time_constant_left, a.steer_time_constant_right) if v is not None]
    delay = a.steer_dead_time + max([robot.steer_time_constant, *lags])
    try:
        excitation.check(robot, shared.sim.duration, shared.sim.dt, delay)
    except ParameterError as exc:
        where = "sim" if exc.key in ("duration", "dt") else "scenario"
        raise UsageError(f"{where}.{exc}") from None
    residual_on = flag("residual.enabled", cfg["residual"]["enabled"])
    if (
        predictor.kind != "none"
        or residual_on
        or cfg["compensation"]["kind"] != "none"
        or estimator.active
    ):
        raise UsageError(
            "scenario=identification steers by its own angle loop: predictor, residual, "
            "compensation and estimator act on the tracking law (leave them at none/off)"
        )
    plant = Plant.create(
        shared.robot,
        shared.asymmetry,
        ground,
        kind=shared.plant.kind,
        dt=shared.sim.dt,
        substeps=shared.sim.substeps,
        surface=shared.surface,
        seed=seed,
    )
    return SimulationSetup(
        scenario_kind="identification",
        shared=shared,
        ground=ground,
        plant=plant,
        seed=seed,
        excitation=excitation,
        notes=_substep_notes(plant, shared.sim),
        outputs=outputs,
    )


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
