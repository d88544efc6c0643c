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
import os
import shutil
import sys
import time
import uuid
from collections.abc import Callable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from ackermann.conf.train_setup import TrainingSetup, build_training
from ackermann.core import source_hash
from ackermann.core.measurement import SensorNoise
from ackermann.core.residual import ADAPTIVE_FEATURES, FEATURES, TARGETS, feature_set_name
from ackermann.core.training import (
    WEIGHTS_SUFFIX,
    export_onnx,
    save_artifact,
    train,
    weights_path,
)
from ackermann.core.training_data import Dataset, generate

from . import DISTRIBUTION, figures
from .errors import UsageError
from .files import write_csv, write_json
from .jobs import run_task, sweep_job

Say = Callable[[str], Any]


def _data_key(setup: TrainingSetup) -> str:
    """Content hash of everything that determines the simulated dataset."""
    parts = [
        dataclasses.asdict(x)
        for x in (
            setup.robot,
            setup.asymmetry,
            setup.surface,
            setup.planner,
            setup.gains,
            setup.data,
            setup.sensors,
        )
    ]
    # the core sources too: a dataset simulated before a change to the dynamics is not reused
    parts.append({"kind": setup.plant_kind, "dt": setup.dt, "format": 2, "core": source_hash()})
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _cache_dir() -> Path:
    return Path(os.environ.get("ACKERMANN_RESULTS", "results")) / "residual" / "datasets"


def dataset_for(setup: TrainingSetup, say: Say = print) -> tuple[Dataset, str]:
    """(dataset, where it came from): ``data.path``, the cache, or a new simulation."""
    if setup.data_path is not None:
        return _load_dataset(setup.data_path, setup), setup.data_path
    key = _data_key(setup)
    cached = _cache_dir() / f"{key}.npz"
    if setup.cache and cached.is_file():
        return _load_dataset(str(cached), setup), str(cached)
    t0 = time.perf_counter()
    say(f"simulating {setup.data.trajectories} random courses for the training data ...")
    dataset = generate(
        setup.data,
        setup.robot,
        setup.asymmetry,
        plant_kind=setup.plant_kind,
        dt=setup.dt,
        surface=setup.surface,
        planner=setup.planner,
        gains=setup.gains,
        sensors=setup.sensors,
    )
    dataset = dataclasses.replace(dataset, info=json.dumps(_dataset_info(setup, key), default=str))
    say(f"  {len(dataset.targets)} samples in {time.perf_counter() - t0:.1f} s")
    if setup.cache:
        cached.parent.mkdir(parents=True, exist_ok=True)
        dataset.save(cached)
        write_json(cached.with_suffix(".json"), _dataset_info(setup, key))
        return dataset, str(cached)
    return dataset, "simulated"


def _load_dataset(path: str, setup: TrainingSetup) -> Dataset:
    """A saved dataset, checked against the config: it must come from the same plant (robot,
    asymmetry, fidelity, dt) and hold every requested feature."""
    try:
        dataset = Dataset.load(path)
    except Exception as exc:  # noqa: BLE001 (any unreadable file: one line)
        raise UsageError(
            f"data.path: {path}: not a readable dataset ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''})"
        ) from exc
    if dataset.target_names != TARGETS or not set(dataset.feature_names) <= set(FEATURES):
        raise UsageError(
            f"data.path: {path}: dataset of another format (targets {list(dataset.target_names)})"
        )
    missing = [f for f in setup.features if f not in dataset.feature_names]
    if missing:
        raise UsageError(
            f"data.path: {path} has no feature {missing[0]!r} (features: "
            f"{', '.join(dataset.feature_names)})"
        )
    try:
        info = json.loads(dataset.info)
    except ValueError:
        info = None
    if not isinstance(info, dict):
        raise UsageError(f"data.path: {path} does not record the plant it was simulated on")
    mine = json.loads(json.dumps(_dataset_info(setup, ""), default=str))
    # (a dataset from before the sensors group was measured exactly, of one robot, on one-step
    # targets)
    info.setdefault("sensors", dataclasses.asdict(SensorNoise()))
    recorded = info.get("data")
    theirs_data: dict[str, Any] = recorded if isinstance(recorded, dict) else {}
    info = {
        **info,
        "data": {
            "asymmetry_ranges": theirs_data.get("asymmetry_ranges"),
            "target_horizon": theirs_data.get("target_horizon", 1),
        },
    }
    mine["data"] = {k: mine["data"][k] for k in ("asymmetry_ranges", "target_horizon")}
    for key in ("plant", "dt", "robot", "asymmetry", "sensors", "data"):
        if info.get(key) != mine[key]:
            theirs = info.get(key)
            if isinstance(theirs, dict) and isinstance(mine[key], dict):
                diff = next(k for k in mine[key] if theirs.get(k) != mine[key][k])
                theirs, ours = f"{key}.{diff} = {_shown(theirs.get(diff))}", mine[key][diff]
            else:
                theirs, ours = f"{key} = {_shown(theirs)}", mine[key]
            raise UsageError(
                f"data.path: {path} was simulated with {theirs}, this config has "
                f"{_shown(ours)}: set the same values, or simulate anew"
            )
    return dataset


def _advice(setup: TrainingSetup) -> list[str]:
    """Notes on settings the transfer study found to work badly (docs/residual.md)."""
    notes = []
    if setup.sensors.active and setup.data.target_horizon == 1:
        notes.append(
            "one-step residuals of noisy measurements hold the noise the features "
            "hold: the network can learn it and destabilize the loop; "
            "data.target_horizon=100 averages it out (docs/residual.md)"
        )
    if set(setup.features) & set(ADAPTIVE_FEATURES) and not setup.data.asymmetry_ranges:
        notes.append(
            "adaptive features on one robot: their measured residual hardly varies; "
            "draw a population with data.asymmetry_ranges (docs/residual.md)"
        )
    return notes


def _shown(value: Any) -> str:
    """A config value as the config writes it (None as null)."""
    return "null" if value is None else str(value)


def _dataset_info(setup: TrainingSetup, key: str) -> dict[str, Any]:
    return {
        "key": key,
        "plant": setup.plant_kind,
        "dt": setup.dt,
        "robot": dataclasses.asdict(setup.robot),
        "asymmetry": dataclasses.asdict(setup.asymmetry),
        "surface": dataclasses.asdict(setup.surface),
        "planner": dataclasses.asdict(setup.planner),
        "controller": dataclasses.asdict(setup.gains),
        "data": dataclasses.asdict(setup.data),
        "sensors": dataclasses.asdict(setup.sensors),
    }


def _versions() -> dict[str, str]:
    out = {}
    for pkg in (DISTRIBUTION, "torch", "numpy", "numba", "onnx"):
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
            self.bar = Progress(
                TextColumn("training"),
                BarColumn(),
                TextColumn("{task.fields[info]}"),
                TimeRemainingColumn(),
                transient=False,
            )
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


def train_and_write(
    setup: TrainingSetup, cfg: DictConfig, run_dir: Path, picked: dict[str, Any], say: Say = print
) -> dict[str, Any]:
    """Data, training and every file of the run directory (metrics.csv last)."""
    for note in _advice(setup):
        print(f"ackermann train-residual: note: {note}", file=sys.stderr)
    dataset, source = dataset_for(setup, say)
    run_dir.mkdir(parents=True, exist_ok=True)
    dataset.save(run_dir / "dataset.npz")
    info = {"source": source, **_dataset_info(setup, _data_key(setup))}
    write_json(run_dir / "dataset.json", info)
    x = dataset.select(setup.features)
    progress = _Progress(setup.train.epochs)
    t0 = time.perf_counter()
    try:
        result = train(
            x,
            dataset.targets,
            dataset.trajectory,
            setup.features,
            setup.network,
            setup.train,
            progress=progress,
        )
    finally:
        progress.close()
    train_time = time.perf_counter() - t0
    write_csv(run_dir / "history.csv", result.history)
    container = {
        str(k): OmegaConf.to_container(cfg[k], resolve=True)
        if OmegaConf.is_config(cfg[k])
        else cfg[k]
        for k in cfg
        if k != "hydra"
    }
    meta = {
        "robot": dataclasses.asdict(setup.robot),
        "asymmetry": dataclasses.asdict(setup.asymmetry),
        "plant": setup.plant_kind,
        "dt": setup.dt,
        "choices": {k: str(v) for k, v in picked.items()},
        "config": OmegaConf.to_yaml(OmegaConf.create(container)),
        "versions": _versions(),
        "metrics": {k: float(v) for k, v in result.metrics.items()},
        "trained_at": time.strftime("%Y-%m-%d %H:%M:%S"),
        "run_dir": str(run_dir),
    }
    save_artifact(run_dir / "residual.pt", result, setup.network, meta)
    export_onnx(run_dir / "residual.onnx", result, setup.network)
    fig = figures.training_figure(result, setup.features, picked)
    figures.save(fig, run_dir / "fig8")
    metrics = {
        **result.metrics,
        "train_time": train_time,
        "n_features": len(setup.features),
        "features": "+".join(setup.features)
        if len(setup.features) < 6
        else _feature_label(setup.features),
        "plant": setup.plant_kind,
        "asymmetry": picked.get("asymmetry", "?"),
        "hidden": "x".join(str(h) for h in setup.network.hidden),
        "activation": setup.network.activation,
        "lr": setup.train.lr,
        "seed": setup.train.seed,
    }
    write_csv(run_dir / "metrics.csv", {k: [v] for k, v in metrics.items()})
    return metrics


def _feature_label(features: tuple[str, ...]) -> str:
    return feature_set_name(features) or f"{len(features)} custom"


def train_residual_task(cfg: DictConfig) -> None:
    """``ackermann train-residual``: train, write the run directory, publish the artifact."""
    built: list[TrainingSetup] = []

    def work(run_dir: Path, picked: dict[str, Any]) -> None:
        built.append(build_training(cfg))
        _report(train_and_write(built[0], cfg, run_dir, picked), built[0])

    def publish(run_dir: Path, picked: dict[str, Any]) -> None:
        setup = built[0]
        if setup.output:
            _publish(run_dir / "residual.pt", Path(setup.output), setup, picked)

    run_task("train-residual", work, publish)


def _report(metrics: dict[str, Any], setup: TrainingSetup) -> None:
    print(
        f"test R^2 (mean of 4 outputs) {metrics['r2_mean']:.3f}: "
        + ", ".join(f"{k[3:]} {metrics[k]:.3f}" for k in metrics if k.startswith("r2_d_"))
    )
    r2 = metrics["r2_mean"]
    if not r2 >= 0.5:  # also NaN
        nominal = setup.plant_kind == "kinematic" and setup.asymmetry.is_symmetric
        why = (
            "this plant equals the nominal model: there is nothing to learn"
            if nominal
            else f"with {setup.train.epochs} epochs on {setup.data.samples} samples; more "
            "(train.epochs, data.samples) may help"
        )
        print(
            f"ackermann train-residual: note: test R^2 {r2:.3f}: the network explains little "
            f"of the residual ({why}); residual=on will still use it",
            file=sys.stderr,
        )


def _publish(artifact: Path, dest: Path, setup: TrainingSetup, picked: dict[str, Any]) -> None:
    """Copy the artifact (``.pt`` and its torch-free ``.npz``) to ``output``, atomically: a
    reader never sees half a network. The network it replaces stays, under its time."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    pairs = [(artifact, dest), (weights_path(artifact), weights_path(dest))]
    if dest.suffix == WEIGHTS_SUFFIX:  # output=....npz: the torch-free file alone
        pairs = pairs[1:]
    kept = _kept_names(dest, [target for _, target in pairs])
    for source, target in pairs:
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.part")
        shutil.copyfile(source, tmp)
        if target in kept and target.is_file():
            try:
                os.link(target, kept[target])  # a second name for the old file: replaced below
            except OSError:  # a filesystem without hard links
                shutil.copy2(target, kept[target])
        tmp.replace(target)
    if kept:
        print(f"network: the one it replaces is kept as {kept[dest]}")
    plant, asymmetry = setup.plant_kind, picked.get("asymmetry", "?")
    default = (
        Path(os.environ.get("ACKERMANN_RESULTS") or "results")
        / "residual"
        / (f"{plant}-{asymmetry}.pt")
    )
    if dest.resolve() == default.resolve():
        print(
            f"network: {dest} (simulate residual=on uses it for plant={plant} "
            f"asymmetry={asymmetry})"
        )
    else:
        print(
            f"network: {dest} (use it with: ackermann simulate residual=on "
            f"residual.path={dest} plant={plant} asymmetry={asymmetry})"
        )


def _kept_names(dest: Path, targets: list[Path]) -> dict[Path, Path]:
    """Where the files an existing ``dest`` network is made of stay: ``<name>.<its time>``
    (one free time stamp for all of them); none if there is no network at ``dest``."""
    if not dest.is_file():
        return {}
    stamp = time.strftime("%Y-%m-%d_%H-%M-%S", time.localtime(dest.stat().st_mtime))
    for i in range(1000):
        tag = stamp if i == 0 else f"{stamp}-{i}"
        names = {t: t.with_name(f"{t.stem}.{tag}{t.suffix}") for t in targets}
        if not any(n.exists() for n in names.values()):
            break
    return names


def train_sweep_job_task(cfg: DictConfig) -> str:
    """One job of ``ackermann sweep --task train-residual``: never raises (siblings go on) and
    does not publish the artifact (the grid search picks one by validation loss)."""
    return sweep_job(
        lambda run_dir, picked: train_and_write(build_training(cfg), cfg, run_dir, picked)
    )
