"""The tracker slot of the compiled loop: which law turns the reference into the commands.

A tracker is one module of this package: a frozen ``Settings`` dataclass (its keys,
``controller.params.*``, range-checked where made) with ``pack(nominal, dt)`` (its block of
the gain vector, ``gains.G_TRACKER_PARAMS`` on), and a compiled ``command(state, ref, refs,
nominal, gains, memory) -> (u1, u2, target angle)`` (with the step ``k`` as a last argument
where it needs one, as MPPI does). The loop calls :func:`command`, which
picks the tracker by ``gains[G_TRACKER]``; the shared parts of the gain vector (the angle
loop, the steering limit's share, the adhesion, ``controller.model``) mean the same to every
tracker, and the dead-time predictor, the state estimator and every compensation work with
any of them (they act on the state the tracker reads or on its commands).

- ``flatness`` (the default): flatness feedforward + feedback linearization at the CG, the
  sideslip law or the paper's (``controller.law``), :mod:`.flatness`;
- ``pure_pursuit``: the rear axle on the arc through a look-ahead point, :mod:`.pure_pursuit`;
- ``stanley``: the front axle's heading and cross-track errors, :mod:`.stanley`;
- ``lqr``: LQR on the linearised path-error model with the servo, :mod:`.lqr`;
- ``mppi``: sampling model-predictive steering over the nominal model, :mod:`.mppi`.

Adding one (docs/controller.md): its module here, its name in :data:`TRACKERS` and
:data:`SETTINGS`, and its line in :func:`command` (a compiled dispatch is written out).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
from numba import njit

from ackermann.core.params import ParameterError

from . import flatness, lqr, mppi, pure_pursuit, stanley
from .gains import G_TRACKER, N_TRACKER_PARAMS

TRACKERS = ("flatness", "pure_pursuit", "stanley", "lqr", "mppi")  # G_TRACKER: the index
# each tracker's settings (flatness has none beyond the controller group's own keys)
SETTINGS: dict[str, type | None] = {
    "flatness": None,
    "pure_pursuit": pure_pursuit.Settings,
    "stanley": stanley.Settings,
    "lqr": lqr.Settings,
    "mppi": mppi.Settings,
}


def settings_of(tracker: str, params: dict[str, Any] | None) -> Any:
    """The checked settings of ``tracker`` from ``params`` (``controller.params``); a
    ParameterError names an unknown tracker, an unknown key or a value out of range."""
    if tracker not in TRACKERS:
        raise ParameterError("tracker", f"must be one of {', '.join(TRACKERS)} (got {tracker!r})")
    cls = SETTINGS[tracker]
    if params is not None and not isinstance(params, Mapping):
        raise ParameterError("params", f"must be a mapping of the tracker's keys (got {params!r})")
    params = dict(params or {})
    if cls is None:
        if params:
            raise ParameterError(
                "params", f"the {tracker} tracker has no params (got {', '.join(params)})"
            )
        return None
    names = keys_of(tracker)
    for key in params:
        if key not in names:
            raise ParameterError(
                f"params.{key}", f"unknown key; the {tracker} tracker's: {', '.join(names)}"
            )
    try:
        return cls(**params)
    except ParameterError as exc:
        raise ParameterError(f"params.{exc.key}", exc.detail) from exc


def keys_of(tracker: str) -> list[str]:
    """The keys of ``tracker``'s settings (``controller.params.*``; none for flatness)."""
    cls = SETTINGS[tracker]
    return [] if cls is None else [f.name for f in dataclasses.fields(cls)]


def pack_block(
    tracker: str, settings: Any, nominal: np.ndarray, dt: float, known: bool = False
) -> np.ndarray:
    """The tracker's block of the gain vector, ``N_TRACKER_PARAMS`` long (zeros past its
    own slots; all zeros for flatness); ``known``: the law is on the known model
    (``controller.model=known``), whose servo its commands are inverted through."""
    block = np.zeros(N_TRACKER_PARAMS)
    if settings is not None:
        own = settings.pack(nominal, dt, known)
        block[: own.shape[0]] = own
    return block


@njit(cache=True, error_model="numpy")
def command(
    state: np.ndarray,
    ref: np.ndarray,
    refs: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    intended: float,
    k: int,
) -> tuple[float, float, float]:
    """The commands (u1 [rad/s], u2 [V], the tracker's steering target [rad]) of the tracker
    ``gains[G_TRACKER]`` for one robot.

    Args:
        state: what the tracker reads (the measured or estimated state; the predictor's at
            the command's arrival).
        ref: (x, y, dx, dy, ddx, ddy) of the reference at that time (with the integral
            action's push in its acceleration, which the flatness law reads whole and the
            path trackers along the path).
        refs: the robot's whole reference ``(K+1, 6)``, the path the path trackers follow.
        nominal: the law's model, packed.
        gains: the packed gains (``gains.G_*``, then the tracker's block).
        memory: the robot's tracker memory (``gains.TRACKER_MEMORY``), kept between steps.
        intended: the flatness law's target of the step before (NaN at the start).
        k: the control step (the same for every call of a step).
    """
    kind = int(gains[G_TRACKER])
    if kind == 1:
        return pure_pursuit.command(state, ref, refs, nominal, gains, memory)
    if kind == 2:
        return stanley.command(state, ref, refs, nominal, gains, memory)
    if kind == 3:
        return lqr.command(state, ref, refs, nominal, gains, memory)
    if kind == 4:
        return mppi.command(state, ref, refs, nominal, gains, memory, k)
    return flatness.track(state, ref, nominal, gains, intended)


@njit(cache=True, error_model="numpy")
def drive(
    state: np.ndarray,
    ref: np.ndarray,
    refs: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    intended: float,
    k: int,
) -> float:
    """The drive voltage u2 [V] alone of :func:`command` (its arguments): MPPI's without its
    optimisation (its speed loop reads the state and the reference only), every other
    tracker's from its command."""
    if int(gains[G_TRACKER]) == 4:
        return mppi.drive(state, ref, nominal, gains)
    return command(state, ref, refs, nominal, gains, memory, intended, k)[1]
