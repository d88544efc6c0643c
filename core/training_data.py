"""Training data for the residual network: closed-loop runs of the (asymmetric) plant under
the nominal tracking law on random courses, recorded as features and one-step residuals.

Each trajectory is its own random course: a goal 4-9 m away in a random direction, up to
``max_obstacles`` circles and rectangles near the straight line (obstacle avoidance; none:
straight out, Dubins turn-around, straight home), a random peak speed, friction drawn from
``frictions``, its own surface seed and a random initial offset. With ``asymmetry_ranges``
each course also has its own robot: those asymmetry keys drawn uniformly from their ranges
(a population), the others the given asymmetry's; without, every course is the one robot.
The controller may measure with noise (:class:`~ackermann.core.measurement.SensorNoise`):
the features and the targets are then what it measured, as a real robot's log would be.
The courses are never the ``shapes`` or ``dense`` maps, which stay held out for the
evaluation. All trajectories run in compiled code (one batch per dead time); every feature
of :data:`ackermann.core.residual.FEATURES` is stored, so a training run can pick any feature
set without re-simulating.
"""

from __future__ import annotations

import math
import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .closed_loop import run_closed_loop
from .controller import ControllerGains, TrackingLaw
from .experiment import MapSpec, build_map, pad_references, reference_samples
from .geometry import MapError
from .measurement import SensorNoise, measured_states
from .params import (
    MAX_SEED,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
    check_range,
)
from .planner import PlannerParams, Reference, make_reference
from .plant import Plant, PlantKind
from .residual import FEATURE_IDS, FEATURES, TARGETS, dataset_arrays
from .scenarios import uniform_in_disc

__all__ = [
    "DataSettings",
    "Dataset",
    "draw_asymmetry",
    "generate",
    "pad_references",
    "plan_random_course",
]
# the asymmetry keys a population may draw (the numeric ones)
DRAWABLE = tuple(f.name for f in fields(AsymmetryParams))  # every one is a number


@dataclass(frozen=True)
class DataSettings:
    """How many random courses, and how they vary."""

    trajectories: int = 40  # random courses (the 70/30 split is by course)
    samples: int = 10_000  # about this many samples in all, evenly strided in time
    frictions: tuple[float, ...] = (0.4, 0.6, 0.8, 0.9)  # mu, drawn per course (Table 5)
    max_obstacles: int = 3  # per course, 0..max_obstacles (circles and rectangles)
    min_distance: float = 4.0  # [m] start to goal
    max_distance: float = 9.0  # [m]
    min_speed: float = 0.6  # [m/s] range of the course's peak reference speed
    max_speed: float = 1.0  # [m/s]
    initial_offset: float = 0.15  # [m] random start offset of the robot from the path
    initial_heading_offset: float = 0.2  # [rad] random heading offset from the path's
    seed: int = 0
    # {asymmetry key: [low, high]}: each course's robot draws these uniformly (a population;
    # steer_dead_time at any value); None or empty: every course is the configured robot
    asymmetry_ranges: dict[str, list[float]] | None = None
    # periods the target averages over: 1, the one-step residual (paper); H > 1, the mean
    # per-period residual of the next H periods (less of one measurement's noise in it)
    target_horizon: int = 1

    def __post_init__(self) -> None:
        check_range(self, "trajectories", 4, 100_000)
        check_range(self, "samples", 100, 10_000_000)
        check_range(self, "max_obstacles", 0, 10)
        check_range(self, "min_distance", 1.5, 50.0)
        check_range(self, "max_distance", self.min_distance, 50.0)
        check_range(self, "min_speed", 0.05, 2.0)
        check_range(self, "max_speed", self.min_speed, 2.0)
        check_range(self, "initial_offset", 0.0, 1.0)
        check_range(self, "initial_heading_offset", 0.0, 1.0)
        check_range(self, "seed", 0, MAX_SEED)
        if isinstance(self.target_horizon, bool) or not isinstance(self.target_horizon, int):
            raise ParameterError(
                "target_horizon", f"must be a whole number of periods (got {self.target_horizon!r})"
            )
        check_range(self, "target_horizon", 1, 10_000)
        if not self.frictions:
            raise ParameterError("frictions", "must list at least one friction value")
        for mu in self.frictions:
            GroundParams(friction=float(mu))
        if self.asymmetry_ranges is not None and not isinstance(self.asymmetry_ranges, dict):
            raise ParameterError(
                "asymmetry_ranges",
                "must be a mapping {asymmetry key: [low, "
                f"high]}} or null (got {self.asymmetry_ranges!r})",
            )
        for key, bounds in (self.asymmetry_ranges or {}).items():
            where = f"asymmetry_ranges.{key}"
            if key not in DRAWABLE:
                raise ParameterError(
                    where,
                    f"is not an asymmetry key that can be drawn; choose from {', '.join(DRAWABLE)}",
                )
            ok = (
                isinstance(bounds, list | tuple)
                and len(bounds) == 2
                and all(
                    isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                    for v in bounds
                )
            )
            if not ok or bounds[0] > bounds[1]:
                raise ParameterError(
                    where,
                    f"must be [low, high], two finite numbers with low <= high (got {bounds!r})",
                )
            for v in bounds:
                try:
                    AsymmetryParams(**{key: float(v)})
                except ParameterError as exc:
                    raise ParameterError(where, f"end {v:g}: {exc}") from exc


@dataclass(frozen=True)
class Dataset:
    """Samples of all features and the four residual targets, with their trajectory ids."""

    features: np.ndarray  # (N, len(FEATURES))
    targets: np.ndarray  # (N, 4)
    trajectory: np.ndarray  # (N,) int course index
    time: np.ndarray  # (N,) [s] sample time within its course
    feature_names: tuple[str, ...]
    target_names: tuple[str, ...]
    info: str = ""  # JSON: the settings and plant that produced it (written by train-residual)

    def select(self, names: tuple[str, ...]) -> np.ndarray:
        idx = [self.feature_names.index(n) for n in names]
        return self.features[:, idx]

    def save(self, path: str | Path) -> None:
        """Write ``path`` atomically: through a temporary file of this writer's own, so two
        runs that simulate the same dataset at once (a cache both fill) do not collide."""
        path = Path(path)
        # (created by numpy with the umask's permissions, unlike mkstemp's 0600)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.part.npz")
        try:
            np.savez_compressed(
                tmp,
                features=self.features,
                targets=self.targets,
                trajectory=self.trajectory,
                time=self.time,
                feature_names=np.array(self.feature_names),
                target_names=np.array(self.target_names),
                info=np.array(self.info),
            )
            tmp.replace(path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: str | Path) -> Dataset:
        with np.load(path, allow_pickle=False) as z:
            return cls(
                features=z["features"],
                targets=z["targets"],
                trajectory=z["trajectory"],
                time=z["time"],
                feature_names=tuple(str(s) for s in z["feature_names"]),
                target_names=tuple(str(s) for s in z["target_names"]),
                info=str(z["info"]) if "info" in z else "",
            )


def random_course(rng: np.random.Generator, s: DataSettings) -> tuple[dict[str, Any], float]:
    """(map spec, peak speed) of one random course from the origin."""
    angle = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(s.min_distance, s.max_distance)
    ux, uy = math.cos(angle), math.sin(angle)
    goal = [dist * ux, dist * uy]
    obstacles = []
    for j in range(int(rng.integers(0, s.max_obstacles + 1))):
        along = rng.uniform(0.3, 0.7) * dist
        side = rng.uniform(-0.8, 0.8)
        cx, cy = along * ux - side * uy, along * uy + side * ux
        if rng.random() < 0.5:
            obstacles.append(
                {
                    "name": f"C{j}",
                    "type": "circle",
                    "center": [cx, cy],
                    "radius": float(rng.uniform(0.25, 0.6)),
                }
            )
        else:
            obstacles.append(
                {
                    "name": f"R{j}",
                    "type": "rectangle",
                    "center": [cx, cy],
                    "size": [float(rng.uniform(0.3, 0.8)), float(rng.uniform(0.4, 1.2))],
                    "angle_deg": float(rng.uniform(0, 180)),
                }
            )
    return {"start": [0.0, 0.0], "goal": goal, "obstacles": obstacles}, float(
        rng.uniform(s.min_speed, s.max_speed)
    )


def plan_random_course(
    rng: np.random.Generator,
    settings: DataSettings,
    planner: PlannerParams,
    robot: RobotParams,
    dt: float,
    name: str,
) -> Reference | None:
    """The planned reference of one random course, or None when its map cannot be planned
    (the draw is spent either way)."""
    spec, speed = random_course(rng, settings)
    try:
        m = build_map(name, MapSpec(**spec), robot, planner)
        return make_reference(m, replace(planner, max_speed=speed), dt=dt, duration=600.0)
    except MapError:
        return None


def forward_mean(targets: np.ndarray, horizon: int) -> np.ndarray:
    """``(K, B, 4)``: at each step the mean of ``targets`` over it and the next ``horizon`` - 1
    steps (fewer at the end of the run); ``targets`` itself for a horizon of 1."""
    if horizon <= 1:
        return targets
    n = targets.shape[0]
    total = np.concatenate([np.zeros((1, *targets.shape[1:])), np.cumsum(targets, axis=0)])
    end = np.minimum(np.arange(n) + horizon, n)
    count = (end - np.arange(n)).reshape(-1, *([1] * (targets.ndim - 1)))
    return (total[end] - total[:-1]) / count


def draw_asymmetry(
    rng: np.random.Generator, base: AsymmetryParams, ranges: dict[str, list[float]], dt: float
) -> AsymmetryParams:
    """``base`` with each key of ``ranges`` drawn uniformly from its [low, high] (in sorted
    key order; ``steer_dead_time`` too, at any value: the plant splits the period where a
    delayed command arrives). ``dt`` is kept for callers' sake; no key depends on it."""
    drawn: dict[str, float] = {}
    for key in sorted(ranges):
        low, high = (float(v) for v in ranges[key])
        drawn[key] = float(rng.uniform(low, high))
    return replace(base, **drawn)


def generate(
    settings: DataSettings,
    robot: RobotParams,
    asymmetry: AsymmetryParams,
    *,
    plant_kind: PlantKind,
    dt: float,
    surface: SurfaceParams | None,
    planner: PlannerParams,
    gains: ControllerGains,
    progress: Callable[[int, int], None] | None = None,
    sensors: SensorNoise | None = None,
) -> Dataset:
    """Simulate ``settings.trajectories`` random courses and record the dataset (the robots of
    the courses are drawn from ``settings.asymmetry_ranges`` when it gives any; what the
    controller measures has the noise of ``sensors``)."""
    if gains.model != "nominal":
        raise ParameterError(
            "model",
            f"the residual's targets are the nominal model's: "
            f"training needs model nominal "
            f"(got {gains.model})",
        )
    rng = np.random.default_rng(settings.seed)
    robots = np.random.default_rng([settings.seed, 1])  # apart: the courses stay the same
    sensors = sensors or SensorNoise()
    refs: list[np.ndarray] = []
    plants: list[Plant] = []
    initials: list[tuple[float, float, float, float]] = []
    lengths: list[int] = []
    tries = 0
    while len(refs) < settings.trajectories:
        tries += 1
        if tries > 20 * settings.trajectories:
            raise RuntimeError("could not plan enough random courses (maps too crowded)")
        ref = plan_random_course(rng, settings, planner, robot, dt, f"random{len(refs)}")
        if ref is None:
            continue
        n = int(math.ceil((ref.arrival_time + 2.0) / dt))
        refs.append(reference_samples(ref, n))
        lengths.append(n)
        mu = float(settings.frictions[int(rng.integers(len(settings.frictions)))])
        mine = (
            draw_asymmetry(robots, asymmetry, settings.asymmetry_ranges, dt)
            if settings.asymmetry_ranges
            else asymmetry
        )
        plants.append(
            Plant.create(
                robot,
                mine,
                GroundParams(friction=mu),
                kind=plant_kind,
                dt=dt,
                surface=surface,
                seed=int(rng.integers(2**31)),
            )
        )
        v = ref.values[0]
        heading = math.atan2(v[3], v[2]) + rng.uniform(-1, 1) * settings.initial_heading_offset
        dx, dy = uniform_in_disc(rng, settings.initial_offset)
        initials.append((v[0] + dx, v[1] + dy, heading, math.hypot(v[2], v[3])))
        if progress is not None:
            progress(len(refs), settings.trajectories)
    ref_arr = pad_references(refs)
    law = TrackingLaw.design(robot, gains, dt, slip=plant_kind == "dynamic")
    all_ids = np.array([FEATURE_IDS[f] for f in FEATURES], dtype=np.int64)
    feats = np.empty((ref_arr.shape[1] - 1, len(refs), len(FEATURES)))
    targets = np.empty((ref_arr.shape[1] - 1, len(refs), 4))
    # one batch per dead-time line length and sub-step count (a stacked plant shares both: the
    # line is part of the state; each robot keeps its own fraction of a period); all one
    # without a population. Each course's noise is its own stream of the data seed, by its
    # index among all the courses
    groups: dict[tuple[int, int], list[int]] = {}
    for b, p in enumerate(plants):
        groups.setdefault((p.delay_steps, p.substeps), []).append(b)
    for key in sorted(groups):
        group = groups[key]
        plant = plants[group[0]].stack([plants[b] for b in group[1:]])
        initial = np.vstack(
            [
                plants[b].initial_state(
                    1, x=initials[b][0], y=initials[b][1], psi=initials[b][2], v_x=initials[b][3]
                )
                for b in group
            ]
        )
        group_refs = np.ascontiguousarray(ref_arr[group])
        run = run_closed_loop(
            plant,
            law,
            initial,
            group_refs,
            record=(),
            sensors=sensors,
            seed=settings.seed,
            robots=group,
        )
        seen = run.states
        if sensors.active:
            rows = sensors.rows(settings.seed, group, gyro=plant_kind == "dynamic")
            seen = measured_states(run.states, rows)
        f, t = dataset_arrays(
            seen,
            group_refs,
            run.commands,
            run.commands,
            law.nominal,
            law.packed_gains,
            all_ids,
            plant_kind == "dynamic",
            law.nominal_substeps,
        )
        feats[:, group], targets[:, group] = f, forward_mean(t, settings.target_horizon)
    stride = max(1, int(sum(lengths) // settings.samples))
    xs, ys, ts, ks = [], [], [], []
    for b, n in enumerate(lengths):
        # random phase so courses are not all sampled at the same instants
        idx = np.arange(int(rng.integers(stride)), n, stride)
        xs.append(feats[idx, b])
        ys.append(targets[idx, b])
        ts.append(np.full(len(idx), b))
        ks.append(idx * dt)
    return Dataset(
        features=np.concatenate(xs),
        targets=np.concatenate(ys),
        trajectory=np.concatenate(ts),
        time=np.concatenate(ks),
        feature_names=FEATURES,
        target_names=TARGETS,
    )
