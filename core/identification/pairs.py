"""Left/right pairs (the drive's torque shares, the rear stiffness): whether a log tells their
sides apart. Each pair is also fitted with its two values swapped (:func:`mirrors`); where
the mirror fits almost as well, or the plant shows the split too weakly for a local interval
to hold (WEAK_SPLITS), neither side is pinned and each side's interval spans both
(:func:`unsplit`).

"Almost": a cost gap, in units of the residuals' variance, under t^2 (95%, the pair's
effective segments less one, as its intervals take) times how much the residuals'
correlation widens the variance of the pair's difference. Where a log shows the sign only
through a weak term this names the wrong side for at most about 2.5% of logs (in the
linearised picture: the gap over the widening is about 4 m z with z ~ N(m, 1)).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from .estimate import Estimate
from .problem import Problem
from .settings import PARAMETERS
from .solver import TRIAL_STEPS, levenberg_marquardt

Say = Callable[[str], object]

PAIRS = (
    ("drive_torque_left", "drive_torque_right"),
    ("rear_stiffness_left", "rear_stiffness_right"),
)
# pairs whose split a plant shows too weakly for a local interval to hold, by plant, with the
# half-width [their unit] under which their intervals are taken as they are (a log with
# little noise). On the no-slip plant the drive's two torques differ only in the small
# turning term, (b/2) tan(delta) / l times their difference, and in where each wheel meets
# its adhesion limit, a corner the local interval does not see: in the identification study
# every split it gave +-0.1 or less missed the truth by two to four times that, and the
# fitted split's sign changed with the noise's draw. A fifth of the usual bar (0.1).
WEAK_SPLITS = {
    "kinematic": {
        ("drive_torque_left", "drive_torque_right"): (
            0.02,
            "the no-slip plant shows which wheel drives harder only in its small turning "
            "term and at the adhesion limit: the split is not pinned (the mean is)",
        )
    }
}


def mirrors(
    sub: Problem, theta: np.ndarray, cost: float, lo: np.ndarray, hi: np.ndarray, say: Say
) -> tuple[np.ndarray, float, dict[tuple[str, str], float]]:
    """Each fitted pair with its two values swapped and refined (:func:`mirror_fit`): where a
    mirror fits better it is taken and the other pairs are tried again from there (the taken
    pair's mirror is then the fit it left, its cost known). Returns the fit, its cost, and per
    pair whose mirror is a minimum of its own the cost gap to it in units of the residuals'
    variance."""
    pairs = [(left, right) for left, right in PAIRS if {left, right} <= set(sub.names)]
    dof = max(int(sub.mask.sum()) - theta.size, 1)
    gaps: dict[tuple[str, str], float] = {}
    known: dict[tuple[str, str], float] = {}  # the taken pair: the cost of the fit it left
    for _ in range(len(pairs) + 1):
        gaps, taken = {}, False
        for left, right in pairs:
            if (left, right) in known:
                gaps[(left, right)] = (known[(left, right)] - cost) / max(cost / dof, 1e-300)
                continue
            i, k = sub.names.index(left), sub.names.index(right)
            other = mirror_fit(sub, theta, i, k, lo, hi)
            if other is None:
                continue
            if other[1] < cost:
                say(f"identify: {left} and {right} swapped fit better: taken")
                known = {(left, right): cost}
                theta, cost, taken = other[0], other[1], True
                break
            gaps[(left, right)] = (other[1] - cost) / max(cost / dof, 1e-300)
        if not taken:
            break
    return theta, cost, gaps


def mirror_fit(
    sub: Problem, theta: np.ndarray, i: int, k: int, lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, float] | None:
    """The fit with parameters ``i`` and ``k`` swapped, refined TRIAL_STEPS and then fully;
    None where the two are equal or the refinement goes back to the fit's side (the mirror is
    no minimum of its own)."""
    split = theta[i] - theta[k]
    if abs(split) < 1e-6 * PARAMETERS[sub.names[i]].scale:
        return None
    trial = theta.copy()
    trial[i], trial[k] = theta[k], theta[i]
    trial = np.clip(trial, lo, hi)
    for steps in (TRIAL_STEPS, sub.settings.max_iterations):
        trial, trial_cost, _ = levenberg_marquardt(sub, trial, lo, hi, steps)
        if (trial[i] - trial[k]) * split >= 0:
            return None
    return trial, trial_cost


def unsplit(
    estimates: list[Estimate],
    names: tuple[str, ...],
    sub: Problem,
    fit: tuple[np.ndarray, float, np.ndarray],
    mirrored: dict[tuple[str, str], float],
    cov: np.ndarray,
    clusters: np.ndarray,
    plant_kind: str,
) -> list[Estimate]:
    """``estimates`` (indexed as ``names``; ``cov`` and ``clusters`` as ``sub.names``) with
    each pair whose sides the log does not tell apart not pinned and each side's interval
    spanning both. ``fit``: the fitted values, their cost, and the Jacobian's parameter
    columns with the segment starts projected out."""
    from scipy.stats import t as student  # noqa: PLC0415 (scipy: only when fitting)

    theta, cost, profiled = fit
    estimates = list(estimates)
    dof = max(int(sub.mask.sum()) - theta.size, 1)
    naive = np.linalg.pinv(profiled.T @ profiled) * max(cost / dof, 1e-300)
    for left, right in PAIRS:
        if not {left, right} <= set(sub.names):
            continue
        i, k = sub.names.index(left), sub.names.index(right)
        why = ""
        if (left, right) in mirrored:
            gap = mirrored[(left, right)]
            d_robust = cov[i, i] + cov[k, k] - 2 * cov[i, k]
            d_naive = naive[i, i] + naive[k, k] - 2 * naive[i, k]
            widening = d_robust / d_naive if d_naive > 0 else math.inf
            t = float(student.ppf(0.975, max(min(clusters[i], clusters[k]) - 1.0, 1.0)))
            needed = t * t * max(widening, 1.0) if math.isfinite(widening) else math.inf
            if gap < needed:
                why = (
                    f"left and right swapped fit the log as well (cost gap {gap:.2g}; telling "
                    f"them apart needs {needed:.2g}): the log does not show which side is which"
                )
        j_l, j_r = names.index(left), names.index(right)
        a, b = estimates[j_l], estimates[j_r]
        weak = WEAK_SPLITS.get(plant_kind, {}).get((left, right))
        if not why and weak is not None:
            half = max(a.ci_high - a.ci_low, b.ci_high - b.ci_low) / 2
            why = weak[1] if not half <= weak[0] else ""
        if why:
            for j, e in ((j_l, a), (j_r, b)):
                estimates[j] = replace(
                    e,
                    ci_low=min(a.ci_low, b.ci_low),
                    ci_high=max(a.ci_high, b.ci_high),
                    identifiable=False,
                    reason=why,
                )
    return estimates
