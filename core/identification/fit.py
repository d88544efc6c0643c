"""Fit a robot's asymmetry parameters to a log: weighted least squares on the multiple-shooting
simulation error (:mod:`.model`), with confidence intervals and an identifiability report.

1. Which parameters the log excites: the Jacobian's columns at the start (a parameter whose
   column is zero, e.g. the left branch's lag in a log that never steers left, keeps its start
   value and is reported with the reason).
2. Starts for the dead time and the steering lags, which trade against each other: a grid of
   dead times (every whole sample up to ``max_dead_time``) times three lags a branch,
   evaluated as one population; its ``starts`` best rows are each refined a few steps (3.)
   and the lowest cost goes on.
3. Levenberg-Marquardt within each parameter's bounds, on a Jacobian of finite differences
   (every column one row of one population). Every segment's start is fitted too (a few
   values a segment: :mod:`.model`), which a general solver (scipy's ``least_squares``)
   would carry as hundreds of dense columns, an SVD of all of them each iteration; a start
   moves only its own segment and the next, so the normal equations are sparse and each step
   is one sparse solve (:meth:`Jacobian.step`).
4. Each channel's residuals are weighted by their own rms after the first fit, and the fit
   repeated (the log's noise is not known in advance).
5. A left/right pair swapped and refined (:mod:`.pairs`): where the mirror fits better it is
   taken; where it fits almost as well, or the plant shows the split too weakly for a local
   interval to hold (the no-slip plant's torque shares), neither side is pinned.
6. Confidence intervals: the Jacobian by central differences, the segment starts projected
   out, and a covariance robust to the residuals' correlation within a segment and to
   segments of unequal weight: the cluster jackknife over the segments
   (:func:`.intervals.cluster_covariance`), and Student's t with one degree of freedom fewer
   than the parameter's effective number of segments (:func:`.intervals.effective_clusters`:
   a parameter that only a few segments show gets the wider interval those few allow).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from ackermann.core.params import AsymmetryParams, GroundParams, ParameterError, RobotParams

from .estimate import Estimate
from .intervals import cluster_covariance, cluster_sandwich, effective_clusters
from .log import UNITS, Log
from .pairs import PAIRS, mirrors, unsplit
from .problem import NOISE_GUESS, Problem
from .settings import DEFAULT_FIT, PARAMETERS, IdentifySettings, Parameter, start_values
from .solver import TRIAL_STEPS, levenberg_marquardt

__all__ = [
    "DEFAULT_FIT",
    "PARAMETERS",
    "Estimate",
    "Identification",
    "IdentifySettings",
    "Parameter",
    "Problem",
    "identify",
    "start_values",
]

Say = Callable[[str], object]

LEFT_OVER = 3.0  # a channel's residual rms above this many typical noises is said so
PINNED = 0.5  # identifiable: its 95% interval's half-width is at most this of its scale
CORRELATED = 0.95  # |r| from which a poorly pinned parameter is said to trade with another
LAG_STARTS = (0.005, 0.02, 0.06)  # [s] the steering lags of the start grid
GRID_DEAD_TIMES = 26  # dead times in the start grid at most (every sample up to 0.25 s at 100 Hz)


@dataclass(frozen=True)
class Identification:
    """What :func:`identify` found. ``asymmetry``: the start with every pinned-down value
    (``Estimate.identifiable``) put in; ``friction`` likewise. ``signals``: the sample times
    ``t`` and, per measured
    channel, the measurement and the identified model's multiple-shooting simulation at the
    scored samples (``{channel: (measured, simulated)}``); ``fit``: per channel its residual
    rms, the samples it has, and its unit."""

    estimates: tuple[Estimate, ...]
    asymmetry: AsymmetryParams
    friction: float
    fit: dict[str, tuple[float, int, str]]
    t: np.ndarray
    signals: dict[str, tuple[np.ndarray, np.ndarray]]
    segments: int
    samples: int
    evaluations: int
    seconds: float
    plant_kind: str
    notes: tuple[str, ...] = ()  # what the asymmetry took otherwise than an estimate says

    def estimate(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


def identify(
    log: Log,
    robot: RobotParams,
    asymmetry: AsymmetryParams,
    ground: GroundParams,
    plant_kind: str,
    settings: IdentifySettings = IdentifySettings(),
    say: Say = lambda _: None,
) -> Identification:
    """Fit the parameters ``settings.fitted(plant_kind)`` to ``log`` starting from the robot
    given (module docstring); ``say`` gets a line at each stage."""
    from scipy.stats import t as student  # noqa: PLC0415 (scipy: only when fitting)

    began = time.perf_counter()
    names = settings.fitted(plant_kind)
    problem = Problem(log, robot, asymmetry, ground, plant_kind, settings, names)
    start = problem.initial()[0]
    low, high = problem.lower_upper()
    # 1. what the log excites
    norms = np.sqrt(np.sum(problem.jacobian(start).named ** 2, axis=0))
    held = low[: len(names)] >= high[: len(names)]  # bounds that leave no room
    excited = (norms > 1e-9 * max(float(norms.max()), 1e-300)) & ~held
    reasons = {
        n: (
            f"held at {start[j]:g} by its bounds (identify.max_dead_time = 0)"
            if held[j]
            else _reason(n, log, plant_kind)
        )
        for j, n in enumerate(names)
        if not excited[j]
    }
    free = [j for j in range(len(names)) if excited[j]]
    if not free:
        raise ParameterError(
            "fit",
            "names no parameter this log excites: "
            + "; ".join(f"{n}: {r}" for n, r in reasons.items()),
        )
    seg = float(np.median(problem.seg_stop - problem.seg_start)) * log.dt
    say(
        f"identify: {log.duration:.1f} s of log, {problem.segments} segments of about "
        f"{seg:.3g} s, channels {', '.join(problem.channels)}; fitting {len(free)} of "
        f"{len(names)} parameters"
    )
    for c in problem.ignored:
        say(f"identify: note: {c} is not a state of the {plant_kind} plant: not used")
    sub = Problem(
        log, robot, asymmetry, ground, plant_kind, settings, tuple(names[j] for j in free)
    )
    kept = free + list(range(len(names), start.size))  # and every segment's start
    theta = start[kept]
    lo, hi = low[kept], high[kept]
    # 2. the start grid (dead time x each branch's lag), its best rows refined, the best kept
    grid = _start_grid(sub, theta, lo, hi)
    if len(grid) > 1:
        costs = sub.costs(grid)
        order = [int(i) for i in np.argsort(costs)][: settings.starts]
        say(
            f"identify: start grid of {len(grid)} dead times and lags, the best "
            f"{len(order)} refined ({_clock(began)})"
        )
        trials = [levenberg_marquardt(sub, grid[i], lo, hi, TRIAL_STEPS) for i in order]
        theta = min(trials, key=lambda f: f[1])[0]
    # 3-4. least squares, then reweighted
    for fit in range(settings.reweight + 1):
        theta, cost, used = levenberg_marquardt(sub, theta, lo, hi, settings.max_iterations)
        e = sub.errors(sub.simulate(theta))[0]
        rms = np.sqrt(np.sum(e**2, axis=0) / np.maximum(sub.mask.sum(axis=0), 1))
        say(
            f"identify: fit {fit + 1} of {settings.reweight + 1}: cost {cost:.4g} over "
            f"{e.size} residuals, {used} steps tried ({_clock(began)})"
        )
        if fit < settings.reweight:
            sub.sigma = np.maximum(rms, 1e-6 * sub.sigma)  # (an exact log: rms ~ 1e-15)
    # 5. a left/right pair's mirror (the two sides swapped), refined: a log can pin the two
    # values but not which side has which (the no-slip plant's drive shows its weaker wheel
    # at the adhesion limit, hardly which wheel it is)
    theta, cost, mirrored = mirrors(sub, theta, cost, lo, hi, say)
    # 6. intervals
    final_jac = sub.jacobian(theta, central=True)
    profiled = final_jac.profiled()
    cov = cluster_covariance(profiled, final_jac.r, sub.residual_owner, sub.segments)
    # the jackknife leaves a parameter no shift where one segment holds all of its
    # information (that segment left out, nothing is left to fit it): never below the
    # cluster sandwich's variance
    sandwich = cluster_sandwich(profiled, final_jac.r, sub.residual_owner, sub.segments)
    floor = np.sqrt(np.maximum(np.diag(sandwich), 0.0) / np.maximum(np.diag(cov), 1e-300))
    scale_up = np.maximum(floor, 1.0)
    cov = cov * np.outer(scale_up, scale_up)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    clusters = effective_clusters(profiled, sub.residual_owner, sub.segments)
    quantiles = student.ppf(0.975, np.maximum(clusters - 1.0, 1.0))
    corr = cov / np.outer(np.maximum(se, 1e-300), np.maximum(se, 1e-300))
    values = dict(problem.start)
    estimates = []
    for j, name in enumerate(names):
        par = PARAMETERS[name]
        if j not in free:
            estimates.append(
                Estimate(
                    name,
                    par.key,
                    problem.start[name],
                    math.nan,
                    math.nan,
                    math.nan,
                    False,
                    reasons[name],
                    problem.start[name],
                    par.unit,
                )
            )
            continue
        i = free.index(j)
        value = float(theta[i])
        values[name] = value
        half = float(quantiles[i]) * float(se[i])
        pinned = math.isfinite(half) and half <= PINNED * par.scale
        reason = ""
        if not pinned and clusters[i] < 2.0:
            reason = (
                f"about one segment shows it ({clusters[i]:.2g} effectively): 95% interval "
                f"+-{half:.3g} {par.unit}"
            )
        elif not pinned:
            others = [(abs(corr[i, k]), sub.names[k]) for k in range(len(sub.names)) if k != i]
            best = max(others, default=(0.0, ""))
            if best[0] >= CORRELATED:
                reason = f"trades against {best[1]} (correlation {best[0]:.3f})"
            else:
                reason = (
                    f"the log excites it too little (95% interval +-{half:.3g} {par.unit}; "
                    f"pinned needs +-{PINNED * par.scale:g})"
                )
        bound_low, bound_high = low[j], high[j]
        estimates.append(
            Estimate(
                name,
                par.key,
                value,
                max(value - half, bound_low),
                min(value + half, bound_high),
                float(se[i]),
                pinned,
                reason,
                problem.start[name],
                par.unit,
                float(clusters[i]),
            )
        )
    # a pair whose sides the log does not tell apart: neither pinned, each interval both ways
    estimates = unsplit(
        estimates, names, sub, (theta, cost, profiled), mirrored, cov, clusters, plant_kind
    )
    # the robot identified: the values the log pins down; the others keep their start (a
    # value the log cannot pin down, e.g. the no-slip plant's torque split, is noise)
    pinned_down = {e.name for e in estimates if e.identifiable}
    written = {n: values[n] for n in names if n != "friction" and n in pinned_down}
    notes: list[str] = []
    # a pair whose split the log does not show but whose mean it does (the no-slip plant's
    # torque shares: the total drive shows in the speed, the split hardly): both sides get
    # the fitted mean
    for left, right in PAIRS:
        if {left, right} <= set(sub.names) and not {left, right} & pinned_down:
            i, k = sub.names.index(left), sub.names.index(right)
            var = (cov[i, i] + cov[k, k] + 2 * cov[i, k]) / 4
            clusters_mean = min(clusters[i], clusters[k])
            half = float(student.ppf(0.975, max(clusters_mean - 1, 1.0))) * math.sqrt(max(var, 0))
            if half <= PINNED * PARAMETERS[left].scale:
                mean = 0.5 * (values[left] + values[right])
                written[left] = written[right] = mean
                notes.append(
                    f"{left} and {right}: the log pins their mean ({mean:.4g} +- {half:.2g}) "
                    "but not the split: both sides take the mean"
                )
    identified = replace(asymmetry, **written)
    starts = theta[len(sub.names) :]
    final = problem.simulate(np.array([values[n] for n in names] + list(starts)))[0]
    e = problem.errors(final[None])[0]
    fit_table = {
        c: (
            float(np.sqrt(np.sum(e[:, k] ** 2) / max(int(problem.mask[:, k].sum()), 1))),
            int(problem.mask[:, k].sum()),
            UNITS[c],
        )
        for k, c in enumerate(problem.channels)
    }
    for c, (rms, _, unit) in fit_table.items():
        if rms > LEFT_OVER * NOISE_GUESS[c]:
            say(
                f"identify: note: the fit leaves {rms:.3g} {unit} rms in {c}, "
                f"{rms / NOISE_GUESS[c]:.3g} times typical sensors' noise: a robot the "
                "plant does not describe, noisier sensors, or a local minimum (try other "
                "asymmetry.* starts or plant=dynamic)"
            )
    signals = {
        c: (log.measured[c][problem.scored], final[:, problem.index[c]]) for c in problem.channels
    }
    return Identification(
        estimates=tuple(estimates),
        asymmetry=identified,
        friction=values["friction"] if "friction" in pinned_down else problem.start["friction"],
        fit=fit_table,
        t=log.t[problem.scored],
        signals=signals,
        segments=problem.segments,
        samples=int(problem.scored.size),
        evaluations=problem.evaluations + sub.evaluations,
        seconds=time.perf_counter() - began,
        plant_kind=plant_kind,
        notes=tuple(notes),
    )


def _start_grid(sub: Problem, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Rows of dead time (each whole sample to its bound, at most GRID_DEAD_TIMES) times each
    fitted branch's lag
    (LAG_STARTS, the branches apart: a dead time trades against the lags, so a start far
    along that valley may end in the wrong dip); the start itself if none is fitted."""
    names = sub.names
    dead = names.index("steer_dead_time") if "steer_dead_time" in names else -1
    lags = [
        names.index(n)
        for n in ("steer_time_constant_left", "steer_time_constant_right")
        if n in names
    ]
    if dead < 0:
        dts = [0.0]
    else:  # every whole sample, or GRID_DEAD_TIMES of them spread to the bound
        n_max = int(math.floor(hi[dead] / sub.log.dt + 1e-9))
        samples = np.unique(np.round(np.linspace(0, n_max, min(n_max + 1, GRID_DEAD_TIMES))))
        dts = list(samples * sub.log.dt)
    rows = []
    for d in dts:
        for taus in itertools.product(LAG_STARTS, repeat=len(lags)):
            row = theta.copy()
            if dead >= 0:
                row[dead] = min(max(d, lo[dead]), hi[dead])
            for j, tau in zip(lags, taus, strict=True):
                row[j] = min(max(tau, lo[j]), hi[j])
            rows.append(row)
    return np.array(rows)


def _reason(name: str, log: Log, plant_kind: str) -> str:
    """Why a parameter's column is zero in this log, in the user's words."""
    u1 = np.concatenate([log.commands[a : b - 1, 0] for a, b in log.records])
    has = set(log.measured)
    if name.endswith("_left") and name.startswith("steer"):
        return (
            "the log never steers left (no u1 > 0)"
            if not np.any(u1 > 0)
            else "no measured channel shows the left steering branch"
        )
    if name.endswith("_right") and name.startswith("steer"):
        return (
            "the log never steers right (no u1 < 0)"
            if not np.any(u1 < 0)
            else "no measured channel shows the right steering branch"
        )
    if name == "steer_dead_time":
        return (
            "the steering command never changes"
            if np.ptp(u1) == 0
            else "no measured channel shows the steering's timing"
        )
    if name == "steer_misalignment_deg":
        return "needs psi, x and y or yaw_rate measured while the robot moves"
    if name.startswith("drive_torque"):
        return (
            "needs v_x (or the path) measured while u2 drives the robot"
            if "v_x" in has
            else "v_x is not measured"
        )
    if name.startswith("rear_stiffness"):
        return "needs the slip plant's lateral motion (yaw_rate, v_y or the path) in turns"
    return (
        "the log never reaches the adhesion limit"
        if plant_kind == "dynamic"
        else "the no-slip plant has no adhesion limit in its steering"
    )


def _clock(began: float) -> str:
    return f"{time.perf_counter() - began:.1f} s"
