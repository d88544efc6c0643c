"""Experiment assembly, one way for every caller (the CLI, the training data, benchmarks):

    map spec -> keep-out -> obstacle map -> planned reference -> nominal law -> closed loop
    -> evaluation

:class:`SimSettings` is the ``sim`` config group and :class:`MapSpec` the ``obstacles`` group;
:class:`ClosedLoopExperiment` holds everything one closed-loop run needs and runs it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .closed_loop import run_closed_loop
from .compensation import Compensation
from .controller import ControllerGains, TrackingLaw
from .estimation import EstimatorSettings
from .evaluation import clearance_of, course_of
from .geometry import MapError, ObstacleMap, make_map
from .measurement import SensorNoise
from .params import (
    GRAVITY,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
    check_range,
)
from .planner import PlannerParams, Reference, Traction, make_reference
from .plant import Plant, PlantKind, dead_time_steps
from .predictor import PredictorSettings
from .residual import Network
from .scenarios import ClosedLoop, ClosedLoopResult, evaluate_closed_loop

MAX_STEPS = 10_000_000  # duration / dt
# [s] sim.duration of scenario=closed_loop (conf/scenario/closed_loop.yaml): the course takes
# ~35 s, then the robot rests at home
CLOSED_LOOP_DURATION = 100.0

__all__ = [
    "ClosedLoopExperiment",
    "MapSpec",
    "SimSettings",
    "build_map",
    "check_start",
    "check_start_pose",
    "course_start",
    "dead_time_steps",
    "initial_state",
    "keep_out",
    "pad_references",
    "reference_samples",
    "start_pose",
    "traction_of",
]


@dataclass(frozen=True)
class SimSettings:
    """Simulation settings and initial state (paper Table 4; the ``sim`` config group)."""

    dt: float = 0.01  # T [s], Table 4
    duration: float = 20.0  # [s]
    substeps: int | None = None  # RK4 sub-steps per dt; None: from the stiffness
    # the initial pose; None: the course's start and heading (the map's ``start``,
    # ``start_heading``), the origin for the turn test. Table 4: 0, 0, 0 (the shipped maps
    # start there)
    x0: float | None = None  # [m]
    y0: float | None = None  # [m]
    psi0: float | None = None  # [rad]
    v_x0: float = 0.5  # [m/s], Table 4
    delta0: float = 0.0  # [rad], Table 4

    def __post_init__(self) -> None:
        check_range(self, "dt", 0.0, 0.1, low_open=True)
        check_range(self, "duration", 0.0, 3600.0, low_open=True)
        if self.substeps is not None:
            check_range(self, "substeps", 1, 1000)
        check_range(self, "v_x0", -2.0, 2.0)
        check_range(self, "delta0", -1.0, 1.0)
        for key in ("x0", "y0", "psi0"):
            check_range(self, key, None, None, optional=True)
        if self.duration / self.dt > MAX_STEPS:
            raise ParameterError(
                "duration", f"/ dt must give at most 1e7 steps (got {self.duration / self.dt:.3g})"
            )


@dataclass(frozen=True)
class MapSpec:
    """A course as a config gives it (the ``obstacles`` group): start, goal, obstacles (each a
    dict: name, type and its shape's keys, see :func:`ackermann.core.geometry.make_obstacle`)
    and optional arena walls."""

    start: list[float] | None = None  # [x, y] [m]; a map must give it
    goal: list[float] | None = None  # [x, y] [m]; a map must give it
    start_heading: float = 0.0  # [rad] the robot's heading at the start
    obstacles: list[dict[str, Any]] = field(default_factory=list)
    bounds: list[float] | None = None  # arena walls [x_min, y_min, x_max, y_max]


def keep_out(robot: RobotParams, planner: PlannerParams) -> float:
    """Free distance [m] start and goal need from every obstacle: room for the footprint (its
    half diagonal) and for the planner (its clearance plus one grid cell)."""
    half_diagonal = math.hypot(max(robot.rear_distance, robot.front_distance), robot.track / 2)
    return max(half_diagonal, planner.clearance + planner.grid)


def build_map(name: str, spec: MapSpec, robot: RobotParams, planner: PlannerParams) -> ObstacleMap:
    """The checked obstacle map of ``spec`` (:class:`~ackermann.core.geometry.MapError` when
    start or goal is missing or lacks room, or an obstacle is malformed)."""
    for key in ("start", "goal"):
        if getattr(spec, key) is None:
            raise MapError(
                f"map {name}: no {key} (a map gives start: [x, y] and goal: [x, y]; "
                "an empty map file gives neither)"
            )
    return make_map(
        name,
        spec.start,
        spec.goal,
        spec.obstacles,
        keep_out=keep_out(robot, planner),
        bounds=spec.bounds,
        start_heading=spec.start_heading,
    )


def reference_samples(reference: Reference, n_steps: int | None = None) -> np.ndarray:
    """``(K+1, 6)``: one reference sample per state of a K-step run (K = ``n_steps``, by default
    the reference's own length), the last sample repeated where the reference is shorter."""
    values = reference.values
    n = len(values) if n_steps is None else int(n_steps)
    out = values[: n + 1]
    if len(out) < n + 1:
        out = np.concatenate([out, np.repeat(values[-1:], n + 1 - len(out), axis=0)])
    return out


def pad_references(refs: list[np.ndarray]) -> np.ndarray:
    """``(B, K+1, 6)`` from references of different lengths, each padded with its resting end
    (last position, zero velocity and acceleration)."""
    out = np.empty((len(refs), max(len(r) for r in refs), 6))
    for b, values in enumerate(refs):
        out[b, : len(values)] = values
        out[b, len(values) :] = values[-1]
        out[b, len(values) :, 2:] = 0.0
    return out


def check_start(sim: SimSettings, robot: RobotParams) -> None:
    """ParameterError (``delta0``) unless the initial steering angle is within the robot's
    steering limit."""
    if abs(sim.delta0) > robot.max_steer:
        raise ParameterError(
            "delta0",
            f"must be within the steering limit +-{robot.max_steer:.4g} "
            f"rad (robot.max_steer_deg = {robot.max_steer_deg:g}); got "
            f"{sim.delta0:g}",
        )


def start_pose(
    sim: SimSettings, start: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> tuple[float, float, float]:
    """(x [m], y [m], psi [rad]) the run starts from: ``sim.x0``, ``y0``, ``psi0`` where
    given, else the course's ``start`` pose."""
    given = (sim.x0, sim.y0, sim.psi0)
    return tuple(
        float(g) if g is not None else float(d)  # type: ignore[return-value]
        for g, d in zip(given, start, strict=True)
    )


def initial_state(
    plant: Plant,
    sim: SimSettings,
    offset: tuple[float, float, float] = (0, 0, 0),
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """``(1, n)`` the initial state of ``sim`` (its pose, or ``start`` where it gives none),
    moved by ``offset`` (dx [m], dy [m], dpsi [rad])."""
    dx, dy, dpsi = offset
    x, y, psi = start_pose(sim, start)
    return plant.initial_state(
        1, x=x + dx, y=y + dy, psi=psi + dpsi, v_x=sim.v_x0, delta=sim.delta0
    )


def check_start_pose(sim: SimSettings, obstacle_map: ObstacleMap, robot: RobotParams) -> None:
    """ParameterError (``x0``) when an initial pose given by ``sim`` puts the robot's
    footprint on an obstacle or outside the arena walls (the map's own start is checked when
    the map is built)."""
    if sim.x0 is None and sim.y0 is None and sim.psi0 is None:
        return
    x, y, psi = start_pose(sim, course_start(obstacle_map))
    pose = np.array([[x, y, psi]])
    footprint = np.array([robot.rear_distance, robot.front_distance, 0.5 * robot.track])
    clear = float(clearance_of(pose, footprint, course_of(obstacle_map))[0])
    if clear <= 0:
        given = [k for k in ("x0", "y0", "psi0") if getattr(sim, k) is not None]
        rest = f"(with {', '.join(given[1:])}) " if given[1:] else ""
        raise ParameterError(
            given[0],
            f"{rest}gives the pose ({x:.4g}, {y:.4g}, {psi:.4g}), "
            "which puts the robot's footprint on an obstacle or outside the "
            f"walls of map {obstacle_map.name} (clearance {clear:.3g} m); "
            f"leave it null to start at the map's start "
            f"{obstacle_map.start}",
        )


def course_start(obstacle_map: ObstacleMap) -> tuple[float, float, float]:
    """The pose a course starts the robot from: its ``start`` and ``start_heading``."""
    return (*obstacle_map.start, obstacle_map.start_heading)


Planner = Callable[[ObstacleMap, PlannerParams, SimSettings, Traction | None], Reference | None]


def plan(
    obstacle_map: ObstacleMap,
    planner: PlannerParams,
    sim: SimSettings,
    traction: Traction | None = None,
) -> Reference:
    """The planned reference of a course, sampled at ``sim.dt`` over ``sim.duration``."""
    return make_reference(
        obstacle_map, planner, dt=sim.dt, duration=sim.duration, traction=traction
    )


def traction_of(
    robot: RobotParams, ground: GroundParams, gains: ControllerGains
) -> Traction | None:
    """What a traction-aware reference knows (None when ``gains.traction_aware`` is off)."""
    if not gains.traction_aware:
        return None
    return Traction(
        grip=ground.friction * GRAVITY, drive_load=robot.front_distance / robot.wheelbase
    )


@dataclass(frozen=True, eq=False)
class ClosedLoopExperiment:
    """One closed-loop course run: out to the goal around the obstacles and home (paper
    sections 3.1-3.2). Build with :meth:`create`; ``reference`` is None until planned."""

    plant: Plant
    law: TrackingLaw
    robot: RobotParams
    sim: SimSettings
    scenario: ClosedLoop
    obstacle_map: ObstacleMap
    reference: Reference | None
    compensation: Compensation = field(default_factory=Compensation)
    network: Network | None = None
    seed: int = 0
    sensors: SensorNoise = field(default_factory=SensorNoise)
    predictor: PredictorSettings = field(default_factory=PredictorSettings)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)

    @classmethod
    def create(
        cls,
        course: MapSpec | ObstacleMap,
        *,
        map_name: str = "map",
        robot: RobotParams | None = None,
        asymmetry: AsymmetryParams | None = None,
        ground: GroundParams | None = None,
        plant_kind: PlantKind = "kinematic",
        sim: SimSettings | None = None,
        surface: SurfaceParams | None = None,
        planner: PlannerParams | None = None,
        gains: ControllerGains | None = None,
        scenario: ClosedLoop | None = None,
        compensation: Compensation | None = None,
        network: Network | None = None,
        seed: int = 0,
        planning: Planner = plan,
        sensors: SensorNoise | None = None,
        predictor: PredictorSettings | None = None,
        estimator: EstimatorSettings | None = None,
    ) -> ClosedLoopExperiment:
        """Assemble a run from parameter objects; the defaults are ``ackermann simulate``'s
        (``sim`` with the closed-loop scenario's ``CLOSED_LOOP_DURATION``).

        Args:
            course: the map, built (an ObstacleMap) or as the config gives it (a MapSpec,
                built here with :func:`build_map` under ``map_name``).
            planning: ``(map, planner, sim, traction) -> Reference`` (default :func:`plan`;
                ``traction`` is :func:`traction_of` the run's robot, ground and gains; the CLI
                passes its per-process cache, or a planner that returns None to check a
                configuration without planning).
            sensors: the noise on what the controller measures (default: none), drawn from
                ``seed``.
            predictor: the tracking law's dead-time predictor (default: none).
            estimator: what the controller makes of the measurement (default: none).
        Raises:
            ParameterError: an initial steering angle beyond the limit, a traction-aware
                reference on a ground too slippery to plan on (``friction``); MapError: a
                map without room for the robot.
        """
        robot = robot or RobotParams()
        sim = sim or SimSettings(duration=CLOSED_LOOP_DURATION)
        planner = planner or PlannerParams()
        ground = ground or GroundParams()
        gains = gains or ControllerGains()
        compensation = compensation or Compensation()
        compensation.check_stable(gains.kp, gains.kd)
        if network is not None and gains.model != "nominal":
            raise ParameterError(
                "model",
                "the residual network predicts the nominal "
                "model's residual: a run with a network needs "
                "model nominal",
            )
        check_start(sim, robot)
        plant = Plant.create(
            robot,
            asymmetry or AsymmetryParams(),
            ground,
            kind=plant_kind,
            dt=sim.dt,
            substeps=sim.substeps,
            surface=surface,
            seed=seed,
        )
        if isinstance(course, MapSpec):
            course = build_map(map_name, course, robot, planner)
        check_start_pose(sim, course, robot)
        traction = traction_of(robot, ground, gains)
        if traction is not None:
            traction.check(planner)
        return cls(
            plant=plant,
            robot=robot,
            sim=sim,
            scenario=scenario or ClosedLoop(),
            law=TrackingLaw.design(
                robot,
                gains,
                sim.dt,
                friction=ground.friction,
                slip=plant_kind == "dynamic",
                asymmetry=asymmetry,
            ),
            obstacle_map=course,
            reference=planning(course, planner, sim, traction),
            compensation=compensation,
            network=network,
            seed=seed,
            sensors=sensors or SensorNoise(),
            predictor=predictor or PredictorSettings(),
            estimator=estimator or EstimatorSettings(),
        )

    def initial_state(self) -> np.ndarray:
        """``(1, n)``: the ``sim`` initial state, offset as the scenario draws it from the seed."""
        return initial_state(
            self.plant,
            self.sim,
            self.scenario.start_offset(self.seed),
            course_start(self.obstacle_map),
        )

    def references(self) -> np.ndarray:
        """``(1, K+1, 6)`` the reference, one sample per state."""
        if self.reference is None:
            raise ValueError("the experiment's reference is not planned")
        return reference_samples(self.reference)[None]

    def run(self) -> ClosedLoopResult:
        """Run the loop and evaluate it (error, sensors, collisions, metrics)."""
        refs = self.references()
        assert self.reference is not None
        t0 = time.perf_counter()
        run = run_closed_loop(
            self.plant,
            self.law,
            self.initial_state(),
            refs,
            compensation=self.compensation,
            network=self.network,
            sensors=self.sensors,
            seed=self.seed,
            predictor=self.predictor,
            estimator=self.estimator,
        )
        elapsed = time.perf_counter() - t0
        return evaluate_closed_loop(
            run, self.reference, self.obstacle_map, self.robot, self.scenario, elapsed
        )
