"""Study design and analysis: the points a sampled study runs, which of them can share one
compiled batch, and how much of a metric's spread each sampled key explains.

A study samples ``d`` keys, each a :class:`Dimension` (a uniform, whole-number or log-uniform
interval, or a choice). :func:`draw` gives each point's values by one of ``METHODS``:

- ``random``: independent uniform quantiles (numpy, seeded);
- ``lhs``: a Latin hypercube (scipy's ``qmc``): each key's range cut into as many strata as
  points, one point in each;
- ``sobol``: Saltelli's scheme (SALib) for first-order and total Sobol' indices: ``N`` base
  samples give ``N (d + 2)`` points, and :func:`sobol_indices` apportions a metric's variance
  over them among the keys, with bootstrap 95 % half-widths.

The points of a population share one compiled loop: they may differ only in the keys the loop
takes per robot (:func:`batches`; :func:`ackermann.core.population.run_population` checks the
rest is shared). Used by ``ackermann sweep --batch`` and ``ackermann tune``, and from Python::

    dims = [Dimension.interval("friction", 0.1, 0.9), Dimension.choice("obstacles", ("a", "b"))]
    rows = draw(dims, 64, "sobol", seed=0)          # 64 * (2 + 2) points
    ...                                              # run them, one metric value each
    indices = sobol_indices([d.key for d in dims], values, seed=0)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .params import ParameterError

METHODS = ("random", "lhs", "sobol")
# the fewest Sobol' base samples N taken: SALib's confidence half-widths are bootstrap
# estimates over the N base rows (100 resamples of them); with N = 1 every resample is the
# same row (S1 = ST = 2, half-width 0: nonsense with no warning), and with a handful of rows
# the resamples' spread does not estimate the estimator's. 16 is also a power of 2 (the
# Sobol' sequence's balance).
MIN_SOBOL_SAMPLES = 16
SOBOL_COLUMNS = ("S1", "S1_conf", "ST", "ST_conf")

# keys whose values the compiled loop takes per robot: points that differ only in these run
# in one batch (every other key, and any group choice, makes a group of its own)
BATCH_KEYS = ("friction", "seed")
BATCH_GROUPS = ("robot", "asymmetry", "surface", "controller")
BATCH_SCENARIO = (
    "steady_start",
    "goal_tolerance",
    "home_tolerance",
    "initial_offset",
    "initial_heading_offset",
    "stop_at_collision",  # closed loop
    "drive_voltage",
    "steer_rate_command",
    "steer_duration",
    "fit_start",
)

_INT64 = np.iinfo(np.int64)


def batches(key: str) -> bool:
    """Whether points that differ in ``key`` (a config key, ``robot.mass``) can share one
    compiled batch: the top-level per-robot keys, a scenario's per-robot settings and the
    plain values of the per-robot parameter groups."""
    top, _, rest = key.partition(".")
    if not rest:
        return key in BATCH_KEYS
    if top == "scenario":
        return rest in BATCH_SCENARIO
    return top in BATCH_GROUPS and "." not in rest


@dataclass(frozen=True)
class Dimension:
    """One sampled key: an interval (uniform; ``integer`` whole numbers; ``log`` log-uniform)
    or a choice among ``options`` (each equally likely). ``prefix`` is the override's ``+`` or
    ``++`` where the key is added to a config (kept to write the point's override back)."""

    key: str
    prefix: str = ""  # "+", "++" or ""
    low: float = 0.0  # an int, exactly as written, for whole numbers
    high: float = 1.0
    integer: bool = False
    log: bool = False
    options: tuple[Any, ...] = ()

    @classmethod
    def interval(
        cls,
        key: str,
        low: float,
        high: float,
        *,
        integer: bool = False,
        log: bool = False,
        prefix: str = "",
    ) -> Dimension:
        """A checked interval: ParameterError naming ``key`` unless low < high (and low > 0
        for a log interval)."""
        if not low < high:
            raise ParameterError(key, f"needs an interval with low < high (got [{low}, {high}])")
        if log and low <= 0:
            raise ParameterError(key, f"needs low > 0 for a log interval (got {low})")
        if integer:
            return cls(key, prefix, int(low), int(high), True, log)
        return cls(key, prefix, float(low), float(high), False, log)

    @classmethod
    def choice(cls, key: str, options: Sequence[Any], *, prefix: str = "") -> Dimension:
        """A checked choice: ParameterError naming ``key`` when there is no option."""
        if not options:
            raise ParameterError(key, "needs at least one option (got an empty choice)")
        return cls(key, prefix, options=tuple(options))

    @property
    def is_choice(self) -> bool:
        return bool(self.options)

    def value(self, u: float) -> Any:
        """The key's value at ``u`` in [0, 1) (a quantile), never outside [low, high]: a
        rounding of the float arithmetic is clamped, and whole numbers are mapped exactly
        (``u``'s binary fraction times the span, in integers), however wide the range."""
        if self.is_choice:
            return self.options[min(int(u * len(self.options)), len(self.options) - 1)]
        if self.integer and self.log:  # log-uniform over [low, high + 1), floored
            value = math.exp(
                math.log(self.low) + u * (math.log(self.high + 1) - math.log(self.low))
            )
            return max(int(self.low), min(int(value), int(self.high)))
        if self.integer:
            low, span = int(self.low), int(self.high) - int(self.low) + 1
            num, den = float(u).as_integer_ratio()
            return low + min(span * num // den, span - 1)
        if self.log:
            value = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            value = self.low + u * (self.high - self.low)
        return min(max(value, self.low), self.high)

    @property
    def is_whole_uniform(self) -> bool:
        """Uniform whole numbers (``int(interval(a, b))``), drawn as integers by ``random``."""
        return self.integer and not self.log

    def describe(self) -> dict[str, Any]:
        """The dimension as plain data (a plan's ``sampled`` entry)."""
        if self.is_choice:
            return {"key": self.key, "choice": list(self.options)}
        return {
            "key": self.key,
            "interval": [self.low, self.high],
            "integer": self.integer,
            "log": self.log,
        }


def check_method(method: str, samples: int | None) -> None:
    """ParameterError unless ``method`` is one of ``METHODS`` and ``samples`` (base samples;
    None: none drawn) suits it."""
    if method not in METHODS:
        raise ParameterError("method", f"must be one of {', '.join(METHODS)} (got {method!r})")
    if method == "sobol" and samples is not None and samples < MIN_SOBOL_SAMPLES:
        raise ParameterError(
            "samples",
            f"must be >= {MIN_SOBOL_SAMPLES} with method sobol (got "
            f"{samples}): fewer base samples give no meaningful Sobol' "
            "indices or confidence half-widths",
        )


def points_drawn(count: int, d: int, method: str) -> int:
    """How many points ``count`` samples of ``d`` keys give (Saltelli's: ``count (d + 2)``)."""
    return count * (d + 2) if method == "sobol" else count


def draw(dims: Sequence[Dimension], count: int, method: str, seed: int) -> list[list[Any]]:
    """Each point's values of ``dims``: from :func:`quantiles`, except that ``random`` draws
    uniform whole numbers as integers (numpy's exact draws, after the quantiles from the same
    generator: the other keys' values stay those of the quantiles alone); a Latin hypercube's
    or Saltelli's whole numbers come from their quantiles, mapped exactly, to keep the design."""
    names = [d.key for d in dims]
    whole: dict[int, list[int]] = {}
    if method == "random":
        rng = np.random.default_rng(seed)
        u = rng.random((count, len(dims)))
        for j, d in enumerate(dims):
            if d.is_whole_uniform and _INT64.min <= d.low and d.high <= _INT64.max:
                whole[j] = rng.integers(
                    int(d.low), int(d.high), size=count, dtype=np.int64, endpoint=True
                ).tolist()
    else:
        u = quantiles(count, len(dims), method, seed, names)
    return [
        [
            whole[j][i] if j in whole else d.value(float(q))
            for j, (d, q) in enumerate(zip(dims, row, strict=True))
        ]
        for i, row in enumerate(u)
    ]


def quantiles(count: int, d: int, method: str, seed: int, names: Sequence[str]) -> np.ndarray:
    """``(points, d)`` quantiles in [0, 1): ``random`` (independent uniform), ``lhs`` (Latin
    hypercube, scipy) or ``sobol`` (Saltelli's scheme for first and total Sobol indices,
    SALib: ``count`` base samples give ``count * (d + 2)`` points)."""
    check_method(method, None)
    if method == "random":
        return np.random.default_rng(seed).random((count, d))
    if method == "lhs":
        from scipy.stats import qmc  # noqa: PLC0415 (scipy: heavy, only for this method)

        return np.asarray(qmc.LatinHypercube(d=d, seed=seed).random(count))
    from SALib.sample import sobol  # noqa: PLC0415 (SALib imports pandas and scipy: heavy)

    with warnings.catch_warnings():  # N not a power of 2: the caller may say so
        warnings.simplefilter("ignore")
        u = sobol.sample(sobol_problem(names), count, calc_second_order=False, seed=seed)
    return np.clip(np.asarray(u, dtype=float), 0.0, np.nextafter(1.0, 0.0))


def sobol_problem(names: Sequence[str]) -> dict[str, Any]:
    """SALib's problem over the quantiles of the sampled keys."""
    return {"num_vars": len(names), "names": list(names), "bounds": [[0.0, 1.0]] * len(names)}


def sobol_indices(names: Sequence[str], y: np.ndarray, seed: int) -> dict[str, np.ndarray]:
    """First-order and total Sobol' indices of ``y`` (one value per point of a
    :func:`draw` with ``sobol`` over keys ``names``, in its order) with their bootstrap 95 %
    half-widths: ``{"S1", "S1_conf", "ST", "ST_conf"}``, each ``(len(names),)``. ``seed`` seeds
    the bootstrap (SALib reads 0 as unseeded: 0 is given a fixed seed of its own, so the same
    values always give the same half-widths)."""
    from SALib.analyze import sobol  # noqa: PLC0415 (SALib imports pandas and scipy: heavy)

    y = np.asarray(y, dtype=float)
    if y.ndim != 1 or len(y) == 0 or len(y) % (len(names) + 2):
        raise ParameterError(
            "values",
            f"need N ({len(names)} + 2) of them, one per point of the design (got {y.shape})",
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        found = sobol.analyze(sobol_problem(names), y, calc_second_order=False, seed=seed or 2**32)
    return {c: np.asarray(found[c], dtype=float) for c in SOBOL_COLUMNS}


def sensitivity_table(
    names: Sequence[str], metrics: dict[str, list[float | None]], base_samples: int, seed: int
) -> dict[str, list[Any]]:
    """Sobol' indices of each metric (``metrics``: its value at each point, None where the
    point failed or has none) for each sampled key, as columns ``metric, parameter, S1,
    S1_conf, ST, ST_conf, points, note``. A metric with a missing value, or with the same
    value everywhere, or a design of fewer than ``MIN_SOBOL_SAMPLES`` base samples, gets NaN
    indices and a note saying why."""
    table: dict[str, list[Any]] = {
        c: [] for c in ("metric", "parameter", *SOBOL_COLUMNS, "points", "note")
    }
    for metric, values in metrics.items():
        missing = sum(v is None for v in values)
        y = np.array([np.nan if v is None else v for v in values], dtype=float)
        indices: dict[str, np.ndarray] = {}
        note = ""
        if base_samples < MIN_SOBOL_SAMPLES:
            note = (
                f"{base_samples} base samples: too few for meaningful indices (at least "
                f"{MIN_SOBOL_SAMPLES}): not computed"
            )
        elif missing:
            note = f"{missing} points failed or have no value: not computed"
        elif np.ptp(y) == 0:
            note = "the metric is the same at every point: no variance to apportion"
        else:
            indices = sobol_indices(names, y, seed)
        for j, name in enumerate(names):
            table["metric"].append(metric)
            table["parameter"].append(name)
            for col in SOBOL_COLUMNS:
                table[col].append(float(indices[col][j]) if indices else float("nan"))
            table["points"].append(len(values) - missing)
            table["note"].append(note)
    return table


def shards_of(members: Sequence[int], size: int) -> list[list[int]]:
    """``members`` (a batch's points, in order) cut into shards of at most ``size``."""
    if size < 1:
        raise ParameterError("shard_size", f"must be >= 1 (got {size})")
    return [list(members[start : start + size]) for start in range(0, len(members), size)]
