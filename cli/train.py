"""``ackermann train-residual``: simulate (or load) the training data, fit the residual
network, and write its files into the run directory:

  ``dataset.npz`` (+ ``dataset.json``: the settings that made it) all features and targets;
  ``history.csv`` per-epoch training and validation loss;
  ``residual.pt`` the artifact (weights, features, normalization, config, versions);
  ``residual.onnx`` the same network with its z-scoring, for use outside Python;
  ``fig8.png/.svg`` loss curves and predicted vs actual residuals on the test split;
  ``metrics.csv`` (last) per-output and mean R^2 and MSE on the test split.
The artifact is also copied to ``output`` (by default results/residual/<plant>-<asymmetry>.pt,
where ``simulate residual=on`` looks for it).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .runner import UsageError, unknown_key_message
from .tasks import _choices, _make, _node


@dataclass(frozen=True)
class TrainingSetup:
    robot: Any
    asymmetry: Any
    kind: str
    dt: float
    surface: Any
    planner: Any
    gains: Any
    data: Any  # core.training_data.DataSettings
    data_path: str | None
    cache: bool
    features: tuple[str, ...]
    network: Any  # core.training.NetworkSettings
    train: Any  # core.training.TrainSettings
    output: str | None


def build_training(cfg: Any) -> TrainingSetup:
    """Validate a composed ``train_residual`` config and build its settings."""
    from omegaconf import OmegaConf

    from ackermann.core.controller import ControllerGains
    from ackermann.core.params import AsymmetryParams, RobotParams, SurfaceParams
    from ackermann.core.planner import PlannerParams
    from ackermann.core.residual import feature_names
    from ackermann.core.training import NetworkSettings, TrainSettings
    from ackermann.core.training_data import DataSettings

    from .schema import PlantConfig, SimConfig, group_fields

    top = set(group_fields("", "train_residual"))
    for name in cfg:
        if name not in top and name != "hydra":
            raise UsageError(unknown_key_message(str(name), "train_residual"))
    robot = _make(RobotParams, "robot", _node(cfg, "robot"))
    asymmetry = _make(AsymmetryParams, "asymmetry", _node(cfg, "asymmetry"))
    plant = _make(PlantConfig, "plant", _node(cfg, "plant"))
    sim = _make(SimConfig, "sim", _node(cfg, "sim"))
    surface = _make(SurfaceParams, "surface", _node(cfg, "surface"))
    planner = _make(PlannerParams, "planner", _node(cfg, "planner"))
    gains = _make(ControllerGains, "controller", _node(cfg, "controller"))
    data = _node(cfg, "data")
    data_path, cache = data.pop("path"), bool(data.pop("cache"))
    data["frictions"] = tuple(float(v) for v in data["frictions"])
    data_settings = _make(DataSettings, "data", data)
    if data_path is not None and not Path(data_path).is_file():
        raise UsageError(f"data.path: {data_path}: no such dataset file")
    spec = OmegaConf.to_container(cfg.features, resolve=True) if OmegaConf.is_config(
        cfg.features) else cfg.features  # fmt: skip
    try:
        features = feature_names(spec)  # type: ignore[arg-type]
    except ValueError as exc:
        raise UsageError(f"features: {exc}") from exc
    net = _node(cfg, "network")
    net["hidden"] = tuple(int(h) for h in net["hidden"])
    network = _make(NetworkSettings, "network", net)
    train = _make(TrainSettings, "train", _node(cfg, "train"))
    if abs(asymmetry.steer_dead_time / sim.dt - round(asymmetry.steer_dead_time / sim.dt)) > 1e-9:
        raise UsageError(f"asymmetry.steer_dead_time ({asymmetry.steer_dead_time:g} s) must be "
                         f"a whole number of samples of sim.dt = {sim.dt:g} s")  # fmt: skip
    output = cfg.output
    return TrainingSetup(robot=robot, asymmetry=asymmetry, kind=plant.kind, dt=sim.dt,
                         surface=surface, planner=planner, gains=gains, data=data_settings,
                         data_path=data_path, cache=cache, features=features, network=network,
                         train=train, output=None if output is None else str(output))  # fmt: skip


def _data_key(setup: TrainingSetup) -> str:
    """Content hash of everything that determines the simulated dataset."""
    parts = [dataclasses.asdict(x) for x in (setup.robot, setup.asymmetry, setup.surface,
                                              setup.planner, setup.gains, setup.data)]  # fmt: skip
    from ackermann.core import source_hash

    # the core sources too: a dataset simulated before a change to the dynamics is not reused
    parts.append({"kind": setup.kind, "dt": setup.dt, "format": 2, "core": source_hash()})
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _cache_dir() -> Path:
    import os

    return Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "residual" / "datasets"


def dataset_for(setup: TrainingSetup, say=print) -> tuple[Any, str]:
    """(dataset, where it came from): ``data.path``, the cache, or a new simulation."""
    from ackermann.core.training_data import generate

    if setup.data_path is not None:
        return _load_dataset(setup.data_path, setup), setup.data_path
    key = _data_key(setup)
    cached = _cache_dir() / f"{key}.npz"
    if setup.cache and cached.is_file():
        return _load_dataset(str(cached), setup), str(cached)
    t0 = time.perf_counter()
    say(f"simulating {setup.data.trajectories} random courses for the training data ...")
    dataset = generate(setup.data, setup.robot, setup.asymmetry, kind=setup.kind, dt=setup.dt,
                       surface=setup.surface, planner=setup.planner, gains=setup.gains)  # fmt: skip
    dataset = dataclasses.replace(dataset, info=json.dumps(_dataset_info(setup, key),
                                                           default=str))  # fmt: skip
    say(f"  {len(dataset.targets)} samples in {time.perf_counter() - t0:.1f} s")
    if setup.cache:
        cached.parent.mkdir(parents=True, exist_ok=True)
        dataset.save(cached)
        _write_json(cached.with_suffix(".json"), _dataset_info(setup, key))
        return dataset, str(cached)
    return dataset, "simulated"


def _load_dataset(path: str, setup: TrainingSetup) -> Any:
    """A saved dataset, checked against the config: it must come from the same plant (robot,
    asymmetry, fidelity, dt) and hold every requested feature."""
    from ackermann.core.residual import FEATURES, TARGETS
    from ackermann.core.training_data import Dataset

    try:
        dataset = Dataset.load(path)
    except Exception as exc:  # noqa: BLE001 (any unreadable file: one line)
        raise UsageError(f"data.path: {path}: not a readable dataset ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0] if str(exc) else ''})") from exc  # fmt: skip
    if dataset.target_names != TARGETS or not set(dataset.feature_names) <= set(FEATURES):
        raise UsageError(f"data.path: {path}: dataset of another format (targets "
                         f"{list(dataset.target_names)})")  # fmt: skip
    missing = [f for f in setup.features if f not in dataset.feature_names]
    if missing:
        raise UsageError(f"data.path: {path} has no feature {missing[0]!r} (features: "
                         f"{', '.join(dataset.feature_names)})")  # fmt: skip
    try:
        info = json.loads(dataset.info)
    except ValueError:
        info = None
    if not isinstance(info, dict):
        raise UsageError(f"data.path: {path} does not record the plant it was simulated on")
    mine = json.loads(json.dumps(_dataset_info(setup, ""), default=str))
    for key in ("plant", "dt", "robot", "asymmetry"):
        if info.get(key) != mine[key]:
            theirs = info.get(key)
            if isinstance(theirs, dict) and isinstance(mine[key], dict):
                diff = next(k for k in mine[key] if theirs.get(k) != mine[key][k])
                theirs, ours = f"{key}.{diff} = {theirs.get(diff)}", mine[key][diff]
            else:
                theirs, ours = f"{key} = {theirs}", mine[key]
            raise UsageError(f"data.path: {path} was simulated with {theirs}, this config has "
                             f"{ours}: set the same plant, or simulate anew")  # fmt: skip
    return dataset


def _dataset_info(setup: TrainingSetup, key: str) -> dict:
    return {"key": key, "plant": setup.kind, "dt": setup.dt,
            "robot": dataclasses.asdict(setup.robot),
            "asymmetry": dataclasses.asdict(setup.asymmetry),
            "surface": dataclasses.asdict(setup.surface),
            "planner": dataclasses.asdict(setup.planner),
            "controller": dataclasses.asdict(setup.gains),
            "data": dataclasses.asdict(setup.data)}  # fmt: skip


def _write_json(path: Path, value: dict) -> None:
    from .output import write_atomic

    write_atomic(path, lambda tmp: tmp.write_text(json.dumps(value, indent=2, default=str)
                                                  + "\n"))  # fmt: skip


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("ackermann", "torch", "numpy", "numba", "onnx"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "unknown"
    return out


class _Progress:
    """Progress over epochs: a bar on a terminal, a line every tenth of the run elsewhere."""

    def __init__(self, total: int) -> None:
        self.total = total
        self.bar = None
        if sys.stderr.isatty():
            from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

            self.bar = Progress(TextColumn("training"), BarColumn(),
                                TextColumn("{task.fields[info]}"), TimeRemainingColumn(),
                                transient=False)  # fmt: skip
            self.task = self.bar.add_task("train", total=total, info="")
            self.bar.start()

    def __call__(self, epoch: int, total: int, train_loss: float, val_loss: float) -> None:
        info = f"epoch {epoch}/{total} train {train_loss:.4f} validation {val_loss:.4f}"
        if self.bar is not None:
            self.bar.update(self.task, completed=epoch, info=info)
        elif epoch == total or epoch % max(1, total // 10) == 0:
            print(f"  {info}", file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


def train_and_write(setup: TrainingSetup, cfg: Any, run_dir: Path, choices: dict,
                    say=print) -> dict:  # fmt: skip
    """Data, training and every file of the run directory (metrics.csv last)."""
    from omegaconf import OmegaConf

    from ackermann.core.training import export_onnx, save_artifact, train

    from . import figures
    from .output import write_csv

    dataset, source = dataset_for(setup, say)
    run_dir.mkdir(parents=True, exist_ok=True)
    dataset.save(run_dir / "dataset.npz")
    info = {"source": source, **_dataset_info(setup, _data_key(setup))}
    _write_json(run_dir / "dataset.json", info)
    x = dataset.select(setup.features)
    progress = _Progress(setup.train.epochs)
    t0 = time.perf_counter()
    try:
        result = train(x, dataset.targets, dataset.trajectory, setup.features, setup.network,
                       setup.train, progress=progress)  # fmt: skip
    finally:
        progress.close()
    train_time = time.perf_counter() - t0
    write_csv(run_dir / "history.csv", result.history)
    container = {
        str(k): OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k])
        else cfg[k] for k in cfg if k != "hydra"
    }  # fmt: skip
    meta = {
        "robot": dataclasses.asdict(setup.robot),
        "asymmetry": dataclasses.asdict(setup.asymmetry),
        "plant": setup.kind,
        "dt": setup.dt,
        "choices": {k: str(v) for k, v in choices.items()},
        "config": OmegaConf.to_yaml(OmegaConf.create(container)),
        "versions": _versions(),
        "metrics": {k: float(v) for k, v in result.metrics.items()},
    }
    save_artifact(run_dir / "residual.pt", result, setup.network, meta)
    export_onnx(run_dir / "residual.onnx", result, setup.network)
    fig = figures.training_figure(result, setup.features, choices)
    figures.save(fig, run_dir / "fig8")
    metrics = {**result.metrics, "train_time": train_time, "n_features": len(setup.features),
               "features": "+".join(setup.features) if len(setup.features) < 6
               else _feature_label(setup.features),
               "plant": setup.kind, "asymmetry": choices.get("asymmetry", "?"),
               "hidden": "x".join(str(h) for h in setup.network.hidden),
               "activation": setup.network.activation, "lr": setup.train.lr,
               "seed": setup.train.seed}  # fmt: skip
    write_csv(run_dir / "metrics.csv", {k: [v] for k, v in metrics.items()})
    return metrics


def _feature_label(features: tuple[str, ...]) -> str:
    from ackermann.core.residual import feature_set_name

    return feature_set_name(features) or f"{len(features)} custom"


def train_residual_task(cfg: Any) -> None:
    """``ackermann train-residual``: train, write the run directory, publish the artifact."""
    from hydra.core.hydra_config import HydraConfig

    from . import output

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    try:
        setup = build_training(cfg)
        metrics = train_and_write(setup, cfg, run_dir, dict(hc.runtime.choices))
    except UsageError as exc:
        output.mark_failed(run_dir, str(exc))
        print(f"ackermann train-residual: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    except Exception as exc:  # noqa: BLE001 (recorded, then reported on one line)
        output.mark_failed(run_dir, f"{type(exc).__name__}: {exc}")
        print(f"ackermann train-residual: failed: {type(exc).__name__}: {exc} "
              f"(details in {run_dir})", file=sys.stderr)  # fmt: skip
        raise SystemExit(1) from None
    print(f"test R^2 (mean of 4 outputs) {metrics['r2_mean']:.3f}: " + ", ".join(
        f"{k[3:]} {metrics[k]:.3f}" for k in metrics if k.startswith("r2_d_")))  # fmt: skip
    r2 = metrics["r2_mean"]
    if not r2 >= 0.5:  # also NaN
        print(f"ackermann train-residual: note: test R^2 {r2:.3f}: the network explains little "
              "of the residual (on a plant equal to the nominal model there is nothing to "
              "learn); residual=on will still use it", file=sys.stderr)  # fmt: skip
    if setup.output:
        dest = Path(setup.output)
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = dest.with_name(dest.name + ".part")
        shutil.copyfile(run_dir / "residual.pt", tmp)
        tmp.replace(dest)
        print(f"network: {dest} (simulate residual=on uses it for plant={setup.kind} "
              f"asymmetry={_choices(cfg).get('asymmetry', '?')})")  # fmt: skip
    print(f"run directory: {run_dir}")


def train_sweep_job_task(cfg: Any) -> str:
    """One job of ``ackermann sweep --task train-residual``: never raises (siblings go on) and
    does not publish the artifact (the grid search picks one by validation loss)."""
    from .tasks import _sweep_job

    return _sweep_job(cfg, lambda run_dir, choices: train_and_write(
        build_training(cfg), cfg, run_dir, choices))  # fmt: skip
