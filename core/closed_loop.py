"""Closed loop: reference -> tracking law -> plant, for a batch of robots.

Without a correction the whole loop runs in compiled code. With a correction hook (any user
compensator) the loop runs step by step in Python and calls
``correction(k, states, references, commands) -> delta_commands`` before the plant step; both
paths use the same compiled law and plant step. The residual network and the classical
compensators run in compiled code instead (:mod:`ackermann.core.compensation`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit

from .controller import track
from .plant import Plant, _step_batch

Correction = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class ClosedLoopRun:
    """Result of a closed-loop run.

    Attributes:
        t: ``(K+1,)`` [s].
        states: ``(K+1, B, n_states)``.
        commands: ``(K, B, 2)`` applied (after any correction): u1 [rad/s], u2 [V].
        corrections: ``(K, B, 2)`` the correction's part of ``commands`` (zeros without one).
        references: ``(K+1, B, 6)`` x, y, dx, dy, ddx, ddy of the reference.
        steer_demand: ``(K, B)`` the law's steering-angle demand delta_des [rad].
        state_names: names of the physical state columns.
        estimates: ``(K, B, 4)`` residual estimates a compensator used (None without one;
            see :mod:`ackermann.core.compensation`).
    """

    t: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    corrections: np.ndarray
    references: np.ndarray
    steer_demand: np.ndarray
    state_names: tuple[str, ...]
    estimates: np.ndarray | None = None

    def state(self, name: str) -> np.ndarray:
        return self.states[:, :, self.state_names.index(name)]


@njit(cache=True)
def _control_batch(states, refs, nominal, gains, commands, demand):
    """The tracking law for every robot of a batch at one step (into commands, demand)."""
    for b in range(states.shape[0]):
        u1, u2, d = track(states[b], refs[b], nominal, gains)
        commands[b, 0] = u1
        commands[b, 1] = u2
        demand[b] = d


@njit(cache=True)
def _closed_loop_kernel(initial, refs, params, nominal, gains, dynamic, n_delay, dt, substeps):
    n_steps = refs.shape[1] - 1
    batch = initial.shape[0]
    states = np.empty((n_steps + 1,) + initial.shape)
    commands = np.empty((n_steps, batch, 2))
    demand = np.empty((n_steps, batch))
    states[0] = initial
    for k in range(n_steps):
        _control_batch(states[k], refs[:, k], nominal, gains, commands[k], demand[k])
        states[k + 1] = _step_batch(states[k], commands[k], params, dynamic, n_delay, dt, substeps)
    return states, commands, demand


def run_closed_loop(plant: Plant, nominal: np.ndarray, gains: np.ndarray, initial: np.ndarray,
                    references: np.ndarray, *, correction: Correction | None = None
                    ) -> ClosedLoopRun:  # fmt: skip
    """Track ``references`` ``(B, K+1, 6)`` from ``initial`` ``(B, n)``.

    ``nominal`` is the packed parameter vector the law is designed on (the symmetric robot);
    ``gains`` the packed :class:`ControllerGains`.
    """
    initial = np.ascontiguousarray(initial, dtype=float)
    refs = np.ascontiguousarray(references, dtype=float)
    if refs.ndim != 3 or refs.shape[0] != initial.shape[0] or refs.shape[2] != 6:
        raise ValueError(f"references must be (B, K+1, 6) with B = {initial.shape[0]}, "
                         f"got {refs.shape}")  # fmt: skip
    dynamic = plant.kind == "dynamic"
    nominal = np.ascontiguousarray(nominal, dtype=float)
    if correction is None:
        states, commands, demand = _closed_loop_kernel(
            initial, refs, plant.params, nominal, gains, dynamic, plant.delay_steps, plant.dt,
            plant.substeps)  # fmt: skip
        corrections = np.zeros_like(commands)
    else:
        n_steps, batch = refs.shape[1] - 1, initial.shape[0]
        states = np.empty((n_steps + 1,) + initial.shape)
        commands = np.empty((n_steps, batch, 2))
        corrections = np.zeros((n_steps, batch, 2))
        demand = np.empty((n_steps, batch))
        states[0] = initial
        for k in range(n_steps):
            _control_batch(states[k], refs[:, k], nominal, gains, commands[k], demand[k])
            corrections[k] = correction(k, states[k], refs[:, k], commands[k].copy())
            commands[k] += corrections[k]
            states[k + 1] = plant.step(states[k], commands[k])
    t = plant.dt * np.arange(states.shape[0])
    return ClosedLoopRun(t=t, states=states, commands=commands, corrections=corrections,
                         references=np.swapaxes(refs, 0, 1), steer_demand=demand,
                         state_names=plant.state_names)  # fmt: skip
