"""``train-residual``'s assembly: a composed config's training settings, built and checked
(the robot's groups by :func:`ackermann.conf.assembly.build_robot`), and the memory bound on
the training data it would simulate."""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from pathlib import Path

from ackermann.core.controller import ControllerGains
from ackermann.core.measurement import SensorNoise
from ackermann.core.params import (
    AsymmetryParams,
    RobotParams,
    SurfaceParams,
)
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import (
    PlantKind,
)
from ackermann.core.residual import FEATURES, TARGETS, feature_names
from ackermann.core.training import NetworkSettings, TrainSettings
from ackermann.core.training_data import DataSettings

from .assembly import build_robot, physical_memory
from .errors import UsageError
from .values import Config, flag, make, node, values_of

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
