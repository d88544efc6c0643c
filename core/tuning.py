"""The objective of a tuning study: one number from a population's metric.

A tuned configuration is judged on a population of robots, not on one: the objective is a
statistic (the mean, the median, the worst robot or a quantile such as the 90th percentile)
of a metric over every robot of the population. A robot that diverged or collided, or whose
metric is not finite, counts with a penalty value: it is never left out, so a gain that
makes some robots fail cannot look better for it.
"""

from __future__ import annotations

import re

import numpy as np

from .params import ParameterError

STATISTICS = ("mean", "median", "max", "min", "qNN (a percentile, e.g. q90)")
_QUANTILE = re.compile(r"q(\d{1,2}(?:\.\d+)?|100)")
FAILED_OUTCOMES = ("diverged", "collided")  # the robots counted with the penalty


def check_statistic(statistic: str) -> None:
    """ParameterError unless ``statistic`` is one of ``STATISTICS`` (``q0`` ... ``q100``)."""
    if statistic in ("mean", "median", "max", "min"):
        return
    found = _QUANTILE.fullmatch(statistic)
    if found is None or not 0.0 <= float(found.group(1)) <= 100.0:
        raise ParameterError(
            "statistic", f"must be one of {', '.join(STATISTICS)} (got {statistic!r})"
        )


def penalized(values: np.ndarray, failed: np.ndarray, penalty: float) -> np.ndarray:
    """``(B,)`` the metric of each robot, ``penalty`` where the robot ``failed`` (``(B,)``
    bool: diverged, collided, not built) or its value is not finite."""
    values = np.asarray(values, dtype=float)
    bad = np.asarray(failed, dtype=bool) | ~np.isfinite(values)
    return np.where(bad, penalty, values)


def objective(values: np.ndarray, statistic: str) -> float:
    """The ``statistic`` of ``values`` ``(B,)`` (penalties already in: :func:`penalized`);
    ``qNN`` is numpy's linear-interpolated percentile NN."""
    check_statistic(statistic)
    values = np.asarray(values, dtype=float)
    if values.size == 0:
        raise ParameterError("values", "must hold one value a robot, at least one (got none)")
    if statistic == "mean":
        return float(values.mean())
    if statistic == "median":
        return float(np.median(values))
    if statistic == "max":
        return float(values.max())
    if statistic == "min":
        return float(values.min())
    return float(np.percentile(values, float(statistic[1:])))
