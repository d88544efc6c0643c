"""The shipped presets (the YAML files of the installed ``ackermann.conf`` package) as core
objects, for the benchmark scripts: no CLI. OmegaConf reads and merges the YAML (a Hydra
composition takes ~0.15 s, and a study builds thousands of runs; ``tests/test_presets.py``
holds the result equal to Hydra's), and the config's own assembly
(:mod:`ackermann.conf.assembly`, what every command uses) builds and checks the core objects.

A run is named as on the command line, by overrides: ``group=option`` picks a preset
(``obstacles=dense``, ``asymmetry=asymmetric``, ``plant=dynamic``, ...), ``group.key=value``
sets one value (``planner.max_acceleration=0.15``), ``friction=0.2`` and ``seed=3`` the
top-level keys. The rest are the command's defaults, read from its primary config
(``conf/simulate.yaml``: robot=derived, plant=kinematic, asymmetry=symmetric, sim=table4,
surface=flat, obstacles=shapes, planner=potential_field, controller=feedback_linearization,
scenario=closed_loop (sim.duration = 100 s), residual=off, compensation=none, friction 0.8,
seed 0). Composition follows Hydra's rules as far as the shipped files use them: each
primary's defaults list in order (a group file's own defaults list too), ``# @package
_global_`` files merged at the top level, dicts merged key by key, everything else replaced.

    experiment(["obstacles=dense", "asymmetry=asymmetric"]).run().metrics

gives the metrics of ``ackermann simulate obstacles=dense asymmetry=asymmetric``.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Iterable
from dataclasses import dataclass
from importlib.resources import files
from typing import Any

from omegaconf import OmegaConf

from ackermann.conf import assembly, train_setup, values
from ackermann.core.controller import ControllerGains
from ackermann.core.experiment import ClosedLoopExperiment, SimSettings
from ackermann.core.params import (
    AsymmetryParams,
    RobotParams,
    SurfaceParams,
)
from ackermann.core.planner import PlannerParams
from ackermann.core.plant import PlantKind
from ackermann.core.residual import Network
from ackermann.core.training import NetworkSettings, TrainSettings, load_artifact
from ackermann.core.training_data import DataSettings

CONF = "ackermann.conf"
SCHEMAS = ("simulate_schema", "train_residual_schema")  # structured configs, not files


def parse_value(text: str) -> Any:
    """A command-line value as YAML, read as OmegaConf reads it (``1e-3`` is a float too):
    ``0.2`` -> float, ``null`` -> None, ``[16,8]`` -> list."""
    return _read_yaml(f"v: {text}")["v"]


def _read_yaml(text: str) -> dict[str, Any]:
    value = OmegaConf.to_container(OmegaConf.create(text))
    return {str(k): v for k, v in value.items()} if isinstance(value, dict) else {}


@functools.cache
def _read(path: str) -> tuple[dict[str, Any], bool]:
    """(content, whether it is ``@package _global_``) of a file of ``ackermann.conf``."""
    text = files(CONF).joinpath(path).read_text()
    return _read_yaml(text), "# @package _global_" in text


def _merge(into: dict[str, Any], values: dict[str, Any]) -> None:
    """Hydra's merge (OmegaConf's): dicts key by key, everything else replaced."""
    merged = OmegaConf.to_container(OmegaConf.merge(into, values))
    assert isinstance(merged, dict)
    into.clear()
    into.update(merged)


def preset(group: str, name: str) -> tuple[dict[str, Any], bool]:
    """(values, global?) of ``conf/<group>/<name>.yaml``, its own defaults list resolved."""
    data, is_global = _read(f"{group}/{name}.yaml")
    data = copy.deepcopy(data)
    defaults = data.pop("defaults", None)
    if not defaults:
        return data, is_global
    out: dict[str, Any] = {}
    for entry in defaults:
        if entry == "_self_":
            _merge(out, data)
        else:  # another option of the same group
            _merge(out, preset(group, str(entry))[0])
    if "_self_" not in defaults:
        _merge(out, data)
    return out, is_global


@dataclass(frozen=True)
class Config:
    """A composed config: the options picked per group and the merged values."""

    name: str
    choices: dict[str, str]
    values: dict[str, Any]

    def group(self, key: str, *drop: str) -> dict[str, Any]:
        """A copy of one group's values, without the keys ``drop``."""
        return {k: v for k, v in copy.deepcopy(self.values[key]).items() if k not in drop}


def compose(overrides: Iterable[str] = (), config: str = "simulate") -> Config:
    """The ``config`` primary (``simulate`` or ``train_residual``) with ``overrides``."""
    overrides = list(overrides)
    primary, _ = _read(f"{config}.yaml")
    primary = copy.deepcopy(primary)
    defaults = primary.pop("defaults")
    primary.pop("hydra", None)
    picked: dict[str, str] = {}
    # Hydra's own groups (``override hydra/job_logging: ...``) configure Hydra, not the task
    defaults = [
        e
        for e in defaults
        if not (isinstance(e, dict) and next(iter(e)).startswith("override hydra/"))
    ]
    for entry in defaults:
        if isinstance(entry, dict):
            ((group, option),) = entry.items()
            picked[group] = str(option)
    sets: list[tuple[str, Any]] = []
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"override {item!r}: expected key=value")
        if key in picked:
            picked[key] = text
        else:
            sets.append((key, parse_value(text)))
    values: dict[str, Any] = {}
    for entry in defaults:
        if entry == "_self_":
            _merge(values, primary)
        elif isinstance(entry, dict):
            ((group, _),) = entry.items()
            data, is_global = preset(group, picked[group])
            _merge(values, data if is_global else {group: data})
        elif entry not in SCHEMAS:
            raise ValueError(f"{config}.yaml: unexpected defaults entry {entry!r}")
    for key, value in sets:
        *path, last = key.split(".")
        node = values
        for part in path:
            node = node[part]
        if last not in node:
            raise ValueError(f"override {key}: no such key in the {config} config")
        node[last] = value
    return Config(name=config, choices=picked, values=values)


# --- simulate ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Shared:
    """The groups both commands share, as core objects."""

    robot: RobotParams
    asymmetry: AsymmetryParams
    kind: PlantKind
    sim: SimSettings
    surface: SurfaceParams
    planner: PlannerParams
    gains: ControllerGains


def shared(cfg: Config) -> Shared:
    """The shared groups of ``cfg``, built and checked by the CLI's own assembly."""
    s = assembly.build_robot(cfg.values, cfg.name)
    return Shared(
        robot=s.robot,
        asymmetry=s.asymmetry,
        kind=s.plant.kind,
        sim=s.sim,
        surface=s.surface,
        planner=s.planner,
        gains=s.gains,
    )


@functools.cache
def load_network(path: str) -> tuple[Network, float]:
    """(network, the sim.dt it was trained at) of a ``residual.pt``."""
    network, meta = load_artifact(path)
    return network, float(meta["dt"])


def experiment(
    overrides: Iterable[str] = (), *, network: Network | None = None
) -> ClosedLoopExperiment:
    """The closed-loop run of ``ackermann simulate <overrides>`` (scenario=closed_loop), built
    and checked by the CLI's own assembly (:func:`ackermann.conf.assembly.build_simulation`;
    a bad value raises its UsageError).

    With ``residual=on`` the network is ``network`` or, if that is None, the artifact at
    ``residual.path`` (which must then be given)."""
    cfg = compose(overrides)
    if (
        network is None
        and cfg.values["residual"]["enabled"]
        and "${" in str(cfg.values["residual"]["path"])
    ):
        raise ValueError("residual=on: pass the network or set residual.path")
    setup = assembly.build_simulation(cfg.values, picked=cfg.choices, network=network)
    if setup.experiment is None:
        raise ValueError("experiment(): only scenario=closed_loop runs a ClosedLoopExperiment")
    return setup.experiment


def setup(overrides: Iterable[str] = ()) -> assembly.SimulationSetup:
    """What ``ackermann simulate <overrides>`` runs, any scenario (a standard manoeuvre's
    ``manoeuvre`` and, closed loop, its two ``experiments``), built and checked by the CLI's
    own assembly."""
    cfg = compose(overrides)
    return assembly.build_simulation(cfg.values, picked=cfg.choices)


def identifiers(overrides: Iterable[str] = ()) -> dict[str, Any]:
    """What the CLI writes beside every metric of ``ackermann simulate <overrides>`` (but for
    its ``overrides`` and ``config_hash``, which are the command line's)."""
    cfg = compose(overrides)
    ids = values.identifiers(cfg.values, cfg.choices, overrides=[])
    return {k: v for k, v in ids.items() if k not in ("overrides", "config_hash")}


# --- train-residual ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Training:
    """What ``ackermann train-residual <overrides>`` trains, as core objects."""

    shared: Shared
    choices: dict[str, str]
    data: DataSettings
    features: tuple[str, ...]
    network: NetworkSettings
    train: TrainSettings


def training(overrides: Iterable[str] = ()) -> Training:
    """What ``ackermann train-residual <overrides>`` trains, built and checked by the CLI's
    own assembly (:func:`ackermann.conf.train_setup.build_training`)."""
    cfg = compose(overrides, "train_residual")
    setup = train_setup.build_training(cfg.values, libraries=False)
    return Training(
        shared=shared(cfg),
        choices=cfg.choices,
        data=setup.data,
        features=setup.features,
        network=setup.network,
        train=setup.train,
    )


def markdown(rows: Any, digits: int = 4) -> str:
    """A Markdown table of a pandas DataFrame (floats to ``digits`` places), for the
    benchmark scripts' printed results."""

    def cell(v: object) -> str:
        return f"{v:.{digits}f}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(map(str, rows.columns)) + " |", "|" + "---|" * len(rows.columns)]
    lines += [
        "| " + " | ".join(cell(v) for v in row) + " |" for row in rows.itertuples(index=False)
    ]
    return "\n".join(lines)
