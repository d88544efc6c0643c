"""Task functions run by ``hydra.main``, and the config -> core-object builders they share
with the pre-flight check."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from .runner import UsageError, unknown_key_message

SCENARIO_KINDS = ("closed_loop", "turn_test")


@dataclass(frozen=True)
class SimulationSetup:
    """Everything a simulate run needs, built and validated from the composed config.

    For ``closed_loop`` runs ``course`` holds the obstacle map, the planned reference, the
    controller gains and the nominal parameters the law is designed on; else it is None.
    """

    kind: str
    robot: Any
    asymmetry: Any
    ground: Any
    plant: Any
    sim: Any
    scenario: Any
    course: Any = None
    seed: int = 0


@dataclass(frozen=True)
class Course:
    obstacle_map: Any
    reference: Any
    gains: Any
    nominal: Any
    compensation: Any = None  # core.compensation.Compensation
    network: Any = None  # core.residual.Network when residual=on


def _node(cfg: Any, key: str) -> dict:
    from omegaconf import OmegaConf

    value = OmegaConf.to_container(cfg[key], resolve=True)
    if not isinstance(value, dict):
        raise UsageError(f"{key}: must be a config group, got {value!r}")
    return value


def _make(cls: type, key: str, values: dict) -> Any:
    """Instantiate ``cls`` from config ``values``; unknown keys and range errors -> UsageError."""
    from ackermann.core.params import ParameterError, field_names

    allowed = field_names(cls)
    for name in values:
        if name not in allowed:
            if key:
                where = f"keys in {key}: {', '.join(allowed)}"
                raise UsageError(f"{key}.{name}: unknown key '{name}'; {where}")
            raise UsageError(unknown_key_message(name))
    try:
        return cls(**values)
    except ParameterError as exc:
        raise UsageError(f"{key + '.' if key else ''}{exc}") from exc


# planned references, or why planning failed (a sweep's jobs then fail at once), by map +
# planner + timing (one process)
_REFERENCES: dict[str, Any] = {}


def _plan(obstacle_map: Any, spec: dict, planner: Any, dt: float, duration: float) -> Any:
    from ackermann.core.geometry import MapError
    from ackermann.core.planner import make_reference

    key = json.dumps([spec, repr(planner), dt, duration], sort_keys=True, default=str)
    if key not in _REFERENCES:
        try:
            _REFERENCES[key] = make_reference(obstacle_map, planner, dt=dt, duration=duration)
        except MapError as exc:
            _REFERENCES[key] = UsageError(f"obstacles: {exc}")
    if isinstance(_REFERENCES[key], UsageError):
        raise UsageError(str(_REFERENCES[key]))
    return _REFERENCES[key]


def build_simulation(cfg: Any, plan: bool = True) -> SimulationSetup:
    """Validate a composed ``simulate`` config and build its core objects; ``plan=False``
    leaves a closed loop's ``course.reference`` unplanned (None)."""
    from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams, SurfaceParams
    from ackermann.core.plant import Plant

    from .schema import PlantConfig, SimConfig, group_fields

    top = set(group_fields(""))
    for name in cfg:
        if name not in top and name != "hydra":
            raise UsageError(unknown_key_message(str(name)))
    robot = _make(RobotParams, "robot", _node(cfg, "robot"))
    asymmetry = _make(AsymmetryParams, "asymmetry", _node(cfg, "asymmetry"))
    ground = _make(GroundParams, "", {"friction": cfg.friction})
    plant_cfg = _make(PlantConfig, "plant", _node(cfg, "plant"))
    sim = _make(SimConfig, "sim", _node(cfg, "sim"))
    surface = _make(SurfaceParams, "surface", _node(cfg, "surface"))
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise UsageError(f"seed must be an integer >= 0 (got {cfg.seed!r})")
    if abs(sim.delta0) > robot.max_steer:
        raise UsageError(
            f"sim.delta0 must be within the steering limit +-{robot.max_steer:.4g} rad "
            f"(robot.max_steer_deg = {robot.max_steer_deg:g}); got {sim.delta0:g}"
        )
    try:
        plant = Plant.create(robot, asymmetry, ground, kind=plant_cfg.kind, dt=sim.dt,
                             substeps=sim.substeps, surface=surface, seed=cfg.seed)  # fmt: skip
    except ValueError as exc:  # dead time that is not a whole number of samples
        raise UsageError(f"asymmetry.{exc}") from exc
    scenario_values = _node(cfg, "scenario")
    kind = scenario_values.pop("kind", None)
    if kind not in SCENARIO_KINDS:
        raise UsageError(f"scenario.kind must be one of {', '.join(SCENARIO_KINDS)} "
                         f"(got {kind!r})")  # fmt: skip
    common = dict(robot=robot, asymmetry=asymmetry, ground=ground, plant=plant, sim=sim,
                  seed=cfg.seed)  # fmt: skip
    if kind == "turn_test":
        if cfg.residual.enabled or cfg.compensation.kind != "none":
            raise UsageError("residual=on and compensation=... correct the tracking law: "
                             "use them with scenario=closed_loop (the turn test is open "
                             "loop)")  # fmt: skip
        return _turn_test_setup(scenario_values, common)
    return _closed_loop_setup(cfg, scenario_values, common, plan)


def _turn_test_setup(values: dict, common: dict) -> SimulationSetup:
    from ackermann.core.scenarios import TurnTest

    robot, sim = common["robot"], common["sim"]
    scenario = _make(TurnTest, "scenario", values)
    if scenario.steer_rate_command > robot.max_steer_rate_command:
        raise UsageError(
            f"scenario.steer_rate_command must be <= robot.max_steer_rate_command "
            f"({robot.max_steer_rate_command:g} rad/s); got {scenario.steer_rate_command:g}"
        )
    if sim.duration <= scenario.fit_start + 10 * sim.dt:
        raise UsageError(
            f"sim.duration ({sim.duration:g} s) must exceed scenario.fit_start "
            f"({scenario.fit_start:g} s) by at least 10 steps"
        )
    return SimulationSetup(kind="turn_test", scenario=scenario, **common)


def _closed_loop_setup(cfg: Any, values: dict, common: dict, plan: bool) -> SimulationSetup:
    from ackermann.core.controller import ControllerGains
    from ackermann.core.geometry import MapError, make_map
    from ackermann.core.params import AsymmetryParams, GroundParams
    from ackermann.core.planner import PlannerParams
    from ackermann.core.plant import pack_parameters
    from ackermann.core.scenarios import ClosedLoop

    from .schema import ObstacleMapConfig

    robot, sim = common["robot"], common["sim"]
    scenario = _make(ClosedLoop, "scenario", values)
    planner = _make(PlannerParams, "planner", _node(cfg, "planner"))
    gains = _make(ControllerGains, "controller", _node(cfg, "controller"))
    spec = _node(cfg, "obstacles")
    _make(ObstacleMapConfig, "obstacles", spec)
    name = str(_choices(cfg).get("obstacles", "map"))
    # start and goal need room for the footprint (its half diagonal) and for the planner (its
    # clearance plus one grid cell)
    half_diagonal = math.hypot(max(robot.rear_distance, robot.front_distance), robot.track / 2)
    keep_out = max(half_diagonal, planner.clearance + planner.grid)
    try:
        obstacle_map = make_map(name, spec["start"], spec["goal"], spec["obstacles"],
                                keep_out=keep_out, bounds=spec.get("bounds"))  # fmt: skip
    except MapError as exc:
        raise UsageError(f"obstacles: {exc}") from exc
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        raise UsageError(f"obstacles: malformed map entry ({type(exc).__name__}: {exc})") from exc
    reference = _plan(obstacle_map, spec, planner, sim.dt, sim.duration) if plan else None
    # the model the law is designed on, and the residual's reference: symmetric, at the
    # default mu (the law itself does not read mu; training data use the same nominal)
    nominal = pack_parameters(robot, AsymmetryParams(), GroundParams())
    compensation, network = _compensation(cfg, robot, sim)
    course = Course(obstacle_map=obstacle_map, reference=reference, gains=gains, nominal=nominal,
                    compensation=compensation, network=network)  # fmt: skip
    return SimulationSetup(kind="closed_loop", scenario=scenario, course=course, **common)


COMPENSATION_KINDS = ("none", "integral", "observer", "observer_integral", "oracle")
_NETWORKS: dict[tuple, Any] = {}  # loaded residual networks, by path and modification time


def _compensation(cfg: Any, robot: Any, sim: Any) -> tuple[Any, Any]:
    """The run's Compensation (residual group + compensation group) and network, checked."""
    from ackermann.core.compensation import Compensation
    from ackermann.core.params import ParameterError

    from .schema import CompensationConfig, ResidualConfig

    res = _make(ResidualConfig, "residual", _node(cfg, "residual"))
    comp = _make(CompensationConfig, "compensation", _node(cfg, "compensation"))
    if comp.kind not in COMPENSATION_KINDS:
        raise UsageError(f"compensation.kind must be one of {', '.join(COMPENSATION_KINDS)} "
                         f"(got {comp.kind!r})")  # fmt: skip
    source = "oracle" if comp.kind == "oracle" else (
        "observer" if comp.kind.startswith("observer") else "none")  # fmt: skip
    network = None
    if res.enabled:
        if source != "none":
            raise UsageError(f"residual=on and compensation={comp.kind} both correct with a "
                             "residual estimate; pick one (compensation=none or integral "
                             "go with residual=on)")  # fmt: skip
        source = "network"
        network = load_network(res.path, robot, sim.dt)
    try:
        compensation = Compensation(
            source=source,
            integral_gain=comp.integral_gain if "integral" in comp.kind else 0.0,
            integral_limit=comp.integral_limit,
            observer_time_constant=comp.observer_time_constant,
            steer_gain=res.steer_gain, drive_gain=res.drive_gain,
            max_steer_correction=res.max_steer_correction,
            max_voltage_correction=res.max_voltage_correction,
            filter_time_constant=res.filter_time_constant,
        )  # fmt: skip
    except ParameterError as exc:
        group = "compensation" if exc.key in {"integral_gain", "integral_limit",
                                              "observer_time_constant"} else "residual"  # fmt: skip
        # filter_time_constant, steer_gain, ...: residual.*
        raise UsageError(f"{group}.{exc}") from exc
    return compensation, network


def load_network(path: str, robot: Any, dt: float) -> Any:
    """The residual network at ``path``, checked against this run's robot and period."""
    import dataclasses
    import os

    from ackermann.core.training import ArtifactError, load_artifact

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
        raise UsageError(f"residual.path: {path} was trained at sim.dt = {trained_dt}; this run "
                         f"has sim.dt = {dt:g} (the residual is per control period)")  # fmt: skip
    trained_robot = meta.get("robot") or {}
    for f in dataclasses.fields(robot):
        mine, theirs = getattr(robot, f.name), trained_robot.get(f.name, "missing")
        same = mine == theirs or (
            isinstance(mine, (int, float)) and isinstance(theirs, (int, float))
            and math.isclose(float(mine), float(theirs), rel_tol=1e-9, abs_tol=1e-12))  # fmt: skip
        if not same:
            raise UsageError(f"residual.path: {path} was trained for another robot "
                             f"(robot.{f.name} = {theirs}, this run has {mine}); train one for "
                             "this robot with `ackermann train-residual`")  # fmt: skip
    return network


def _choices(cfg: Any) -> dict:
    """The config-group options picked for this run (``obstacles=dense`` -> "dense")."""
    from hydra.core.hydra_config import HydraConfig

    if HydraConfig.initialized():
        return dict(HydraConfig.get().runtime.choices)
    node = cfg.get("hydra") if hasattr(cfg, "get") else None
    return dict(node.runtime.choices) if node is not None else {}


def identifiers(cfg: Any, choices: dict) -> dict[str, Any]:
    """Config identifiers written beside every metric (what produced this row)."""
    from ackermann.core.params import surface_name

    return {
        "scenario": choices.get("scenario", "?"),
        "map": choices.get("obstacles", "?"),
        "robot": choices.get("robot", "?"),
        "plant": choices.get("plant", "?"),
        "asymmetry": choices.get("asymmetry", "?"),
        "friction": float(cfg.friction),
        "surface": surface_name(float(cfg.friction)),
        "unevenness": choices.get("surface", "?"),
        "seed": int(cfg.seed),
        "residual": choices.get("residual", "?"),
        "compensation": choices.get("compensation", "?"),
    }


def run_setup(setup: SimulationSetup) -> Any:
    """Run a built setup; returns the scenario's result object."""
    from ackermann.core.closed_loop import run_closed_loop
    from ackermann.core.scenarios import evaluate_closed_loop, run_turn_test

    sim = setup.sim
    dx = dy = dpsi = 0.0
    if setup.kind == "closed_loop":
        dx, dy, dpsi = setup.scenario.start_offset(setup.seed)
    initial = setup.plant.initial_state(
        1, x=sim.x0 + dx, y=sim.y0 + dy, psi=sim.psi0 + dpsi, v_x=sim.v_x0, delta=sim.delta0
    )
    if setup.kind == "turn_test":
        return run_turn_test(setup.plant, setup.scenario, duration=sim.duration, initial=initial)
    import numpy as np

    course = setup.course
    values = course.reference.values
    refs = np.concatenate([values, values[-1:]])[None]  # K + 1 samples: one per state
    t0 = time.perf_counter()
    if course.compensation is not None and course.compensation.active:
        from ackermann.core.compensation import run_compensated

        run = run_compensated(setup.plant, course.nominal, course.gains.pack(sim.dt), initial,
                              refs, course.compensation, course.network)  # fmt: skip
    else:
        run = run_closed_loop(setup.plant, course.nominal, course.gains.pack(sim.dt), initial,
                              refs)  # fmt: skip
    elapsed = time.perf_counter() - t0
    return evaluate_closed_loop(run, course.reference, course.obstacle_map, setup.robot,
                                setup.scenario, elapsed)  # fmt: skip


def run_and_write(setup: SimulationSetup, run_dir: Path, ids: dict[str, Any]) -> None:
    """Run a built setup and write its files into ``run_dir`` (metrics.csv last)."""
    from . import output

    result = run_setup(setup)
    if setup.kind == "turn_test":
        output.write_turn_test(run_dir, result, ids, setup.plant)
    else:
        output.write_closed_loop(run_dir, result, ids, setup.plant)


def simulate_task(cfg: Any) -> None:
    """``ackermann simulate``: run the configured scenario and write its results."""
    from hydra.core.hydra_config import HydraConfig

    from . import output

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    try:
        setup = build_simulation(cfg)
    except UsageError as exc:
        output.mark_failed(run_dir, str(exc))
        print(f"ackermann simulate: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    ids = identifiers(cfg, dict(hc.runtime.choices))
    if setup.plant.kind == "kinematic" and ids["unevenness"] != "flat":
        print(
            f"ackermann simulate: note: surface={ids['unevenness']} acts on plant=dynamic "
            "only (the no-slip plant's constraints carry any lateral force)",
            file=sys.stderr,
        )
    ignored = [o for o in hc.overrides.task if o.startswith("residual.")
               and not o.startswith("residual.enabled")]  # fmt: skip
    if ignored and not cfg.residual.enabled:
        print(f"ackermann simulate: note: {ignored[0]} has no effect without residual=on",
              file=sys.stderr)  # fmt: skip
    try:
        run_and_write(setup, run_dir, ids)
    except Exception as exc:  # noqa: BLE001 (recorded, then reported on one line)
        output.mark_failed(run_dir, f"{type(exc).__name__}: {exc}")
        print(
            f"ackermann simulate: run failed: {type(exc).__name__}: {exc} (details in {run_dir})",
            file=sys.stderr,
        )
        raise SystemExit(1) from None
    print(f"run directory: {run_dir}")


def sweep_job_task(cfg: Any) -> str:
    """One job of ``ackermann sweep``: like ``simulate`` but it never raises or exits."""
    return _sweep_job(cfg, lambda run_dir, choices: run_and_write(
        build_simulation(cfg), run_dir, identifiers(cfg, choices)))  # fmt: skip


def _sweep_job(cfg: Any, work: Any) -> str:
    """Run ``work(run_dir, choices)`` as a sweep job: it never raises or exits, so a failure
    cannot stop or kill its siblings (a SystemExit in a joblib worker does); it records
    ``FAILED`` and returns "failed". With ``--resume`` a finished job is skipped."""
    import os

    from hydra.core.hydra_config import HydraConfig

    from . import output
    from .sweep import RESUME_ENV

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    done = (run_dir / "metrics.csv").is_file() and not (run_dir / "FAILED").is_file()
    if os.environ.get(RESUME_ENV) == "1" and done:
        print(f"job {hc.job.num}: finished before, skipped")
        return "skipped"
    for stale in ("FAILED", "metrics.csv", output.JOB_TIME):
        (run_dir / stale).unlink(missing_ok=True)
    start = time.perf_counter()
    try:
        work(run_dir, dict(hc.runtime.choices))
    except Exception as exc:  # noqa: BLE001 (recorded; the sweep reports it on one line)
        reason = str(exc) if isinstance(exc, UsageError) else f"{type(exc).__name__}: {exc}"
        output.mark_failed(run_dir, reason)
        output.write_job_time(run_dir, time.perf_counter() - start)
        print(f"job {hc.job.num} failed: {reason}", file=sys.stderr)
        return "failed"
    output.write_job_time(run_dir, time.perf_counter() - start)
    return "ok"


class Command(NamedTuple):
    """What ``ackermann <command>`` runs: its Hydra task and primary config, the pre-flight
    builder of a run (validates and builds everything, plans the reference), the task of one
    sweep job, and the check of one sweep point (validates everything; the reference is
    planned by the job, where a course the planner cannot solve fails that job alone)."""

    task: Callable[[Any], Any]
    config_name: str
    build: Callable[[Any], Any]
    sweep_job: Callable[[Any], Any]
    check: Callable[[Any], Any]


def task(command: str) -> Command:
    """The :class:`Command` behind ``ackermann <command>``."""
    if command == "simulate":
        return Command(simulate_task, "simulate", build_simulation, sweep_job_task,
                       lambda cfg: build_simulation(cfg, plan=False))  # fmt: skip
    if command == "train-residual":
        from . import train  # imports this module: resolved here, not at import time

        return Command(train.train_residual_task, "train_residual", train.build_training,
                       train.train_sweep_job_task, train.build_training)  # fmt: skip
    raise KeyError(command)
