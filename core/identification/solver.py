"""The fit's least-squares steps: Levenberg-Marquardt within bounds on a :class:`.Problem`'s
sparse Jacobian (each step one sparse solve of the normal equations)."""

from __future__ import annotations

import numpy as np

from .problem import Problem

TRIAL_STEPS = 12  # residual evaluations a start (or a mirror) gets before one is kept


def levenberg_marquardt(
    problem: Problem, theta: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_evaluations: int
) -> tuple[np.ndarray, float, int]:
    """Minimise the sum of squared residuals within the bounds: Levenberg-Marquardt steps,
    each clipped to the bounds and kept only if it lowers the cost. Returns (values, cost,
    residual evaluations)."""
    p = len(problem.names)
    jac = problem.jacobian(theta)
    cost = float(jac.r @ jac.r)
    lam, used = 1e-3, 1
    while used < max_evaluations:
        step, starts = jac.step(lam)
        trial = theta.copy()
        trial[:p] += step
        trial[p:] += starts
        trial = np.clip(trial, lo, hi)
        r = problem.residuals(trial[None])[0]
        used += 1
        new = float(r @ r)
        if new < cost:
            gain = (cost - new) / cost
            moved = float(np.max(np.abs(trial - theta) / problem.scales()))
            theta, cost = trial, new
            if (gain < 1e-12 and lam < 1.0) or moved < 1e-10 or cost < 1e-20 * r.size:
                break  # a full Gauss-Newton step gains nothing more, or moves nothing
            lam = max(lam / 3.0, 1e-9)
            jac = problem.jacobian(theta)
        else:
            lam *= 4.0
            if lam > 1e10:
                break
    return theta, cost, used
