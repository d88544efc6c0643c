"""A composed config's values, read and checked: plain values of a group (``node``), a
boolean key (``flag``), a core dataclass made from a group with its keys checked (``make``),
the group choices, and the identifiers and hash written beside every metric."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import types
import typing
from typing import Any, TypeVar

import numpy as np
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from ackermann.core.params import (
    ParameterError,
    field_names,
    surface_name,
)

from .errors import UsageError
from .schema import unknown_key_message

T = TypeVar("T")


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


def portable_path(path: str) -> str:
    """``path`` with the results root (``ACKERMANN_RESULTS``, default ``results``) written
    ``${results}``: the same file under another root names alike."""
    root = os.path.abspath(os.environ.get("ACKERMANN_RESULTS") or "results")
    full = os.path.abspath(path)
    if full == root or full.startswith(root.rstrip(os.sep) + os.sep):
        return "${results}" + full[len(root.rstrip(os.sep)) :]
    return os.path.normpath(path)


def config_hash(cfg: Config) -> str:
    """``cfg-`` and 16 hex digits of the resolved config's SHA-256, Hydra's own node and the
    ``output`` keys left out: which files a run writes does not change its numbers, so the
    same run with and without its figures hashes alike (and as before those keys existed).
    ``residual.path`` counts only with ``residual.enabled``, and then with the results root
    left out of it (:func:`portable_path`)."""
    values = {k: v for k, v in values_of(cfg).items() if k != "output"}
    residual = values.get("residual")
    if isinstance(residual, dict) and "path" in residual:
        # where the network lies is no part of the numbers when none is used, and under the
        # results root it is named from the root: the same point hashes alike on a laptop
        # and on a cluster (ACKERMANN_RESULTS)
        residual = dict(residual)
        if residual.get("enabled") is not True:
            del residual["path"]
        else:
            residual["path"] = portable_path(str(residual["path"]))
        values["residual"] = residual
    text = json.dumps(values, sort_keys=True, default=str)
    return "cfg-" + hashlib.sha256(text.encode()).hexdigest()[:16]
