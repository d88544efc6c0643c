"""``identify``'s assembly: the robot, the plant, the fit's start and settings from a composed
config, and the log, read and checked (a bad log: one line, exit 2, before any run
directory)."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass

import numpy as np

from ackermann.core.identification import IdentifySettings, Log, LogError, read_log
from ackermann.core.identification.problem import Problem
from ackermann.core.params import AsymmetryParams, GroundParams, ParameterError, RobotParams
from ackermann.core.plant import PlantSettings

from .errors import UsageError
from .schema import group_fields, unknown_key_message
from .values import Config, make, node, values_of

STEER_SLACK = 0.02  # [rad] a measured angle may pass the stop by this (its sensor's noise)
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")  # a config option's file name


@dataclass(frozen=True)
class IdentifySetup:
    """Everything an identify run needs, built and checked."""

    robot: RobotParams
    asymmetry: AsymmetryParams
    ground: GroundParams
    plant_kind: str
    settings: IdentifySettings
    fitted: tuple[str, ...]
    log: Log
    name: str


_READ: dict[tuple[str, float, int, int], Log] = {}  # the last log read, by path and file stamp


def _read(path: str, min_duration: float) -> Log:
    """:func:`read_log`, kept for the run's task after its pre-flight read the same file
    (unchanged: same size and modification time), so that a large log is read once."""
    try:
        info = os.stat(path)
        key = (os.path.realpath(path), min_duration, info.st_size, info.st_mtime_ns)
    except OSError:
        return read_log(path, min_duration=min_duration)  # its own one-line error
    if key not in _READ:
        _READ.clear()
        _READ[key] = read_log(path, min_duration=min_duration)
    return _READ[key]


def build_identification(cfg: Config) -> IdentifySetup:
    """Validate a composed ``identify`` config and read its log."""
    values = values_of(cfg)
    known = set(group_fields("", "identify"))
    for key in values:
        if key not in known:
            raise UsageError(unknown_key_message(str(key), "identify"))
    robot = make(RobotParams, "robot", node(values, "robot"))
    asymmetry = make(AsymmetryParams, "asymmetry", node(values, "asymmetry"))
    plant = make(PlantSettings, "plant", node(values, "plant"))
    ground = make(GroundParams, "", {"friction": values["friction"]})
    keys = node(values, "identify")
    log_path, name = keys.pop("log"), keys.pop("name")
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise UsageError(
            f"identify.name must be a file name of letters, digits, '_', '-' and '.' "
            f"(starting with a letter or digit, at most 100); got {name!r}"
        )
    fit = keys.get("fit")
    if fit is not None:
        if not isinstance(fit, list):
            raise UsageError(
                f"identify.fit must be a list of parameter names or null (got {fit!r})"
            )
        keys["fit"] = tuple(str(f) for f in fit)
    settings = make(IdentifySettings, "identify", keys)
    try:
        fitted = settings.fitted(plant.kind)
    except ParameterError as exc:
        raise UsageError(f"identify.{exc}") from None
    try:
        log = _read(str(log_path), 2 * settings.segment)
    except LogError as exc:
        raise UsageError(f"log {exc}") from None
    if "delta" in log.measured:
        reach = float(np.nanmax(np.abs(log.measured["delta"])))
        if reach > robot.max_steer + STEER_SLACK:
            raise UsageError(
                f"log {log.path}: its delta reaches {math.degrees(reach):.3g} deg, beyond "
                f"robot.max_steer_deg ({robot.max_steer_deg:g}): give the robot's own stop "
                "(robot.max_steer_deg=...)"
            )
    try:  # the segments and their scoring, before any run directory
        Problem(log, robot, asymmetry, ground, plant.kind, settings, fitted)
    except ParameterError as exc:
        raise UsageError(f"identify.{exc}") from None
    return IdentifySetup(
        robot=robot,
        asymmetry=asymmetry,
        ground=ground,
        plant_kind=plant.kind,
        settings=settings,
        fitted=fitted,
        log=log,
        name=name,
    )
