"""Turn tests as a population: many robots' equal left and right turns in one compiled batch
(one parallel region over the robots, each robot's two turns inside), each robot's radii
those of :func:`ackermann.core.scenarios.run_turn_test` run alone, to rounding."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit, prange

from . import dynamics as dyn
from .plant import Plant, _rollout_kernel
from .scenarios import TurnTest, circle_through, turn_commands


@dataclass(frozen=True, eq=False)
class TurnPopulation:
    """The outcome of a population of turn tests, one entry per robot.

    Attributes:
        radius_left, radius_right: ``(B,)`` [m] the fitted steady turn radii (NaN where the
            run diverged).
        diverged: ``(B,)`` True where a state or a radius is not finite.
        sim_time: [s] wall time of the batch (all robots).
    """

    radius_left: np.ndarray
    radius_right: np.ndarray
    diverged: np.ndarray
    sim_time: float

    @property
    def radius_asymmetry(self) -> np.ndarray:
        """``(B,)`` |R_L - R_R| / mean(R_L, R_R) [-]."""
        return np.abs(self.radius_left - self.radius_right) / (
            0.5 * (self.radius_left + self.radius_right)
        )


@njit(cache=True, parallel=True, error_model="numpy")
def _turn_tests(
    initial: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: np.ndarray,
    n_steps: int,
    tests: np.ndarray,
    radii: np.ndarray,
) -> None:
    """Every robot's left and right turn (batch rows 0, 1 of its own rollout) and the fitted
    radii; ``tests`` rows: :meth:`~ackermann.core.scenarios.TurnTest.pack`."""
    for i in prange(initial.shape[0]):
        b = np.int64(i)  # prange indices are unsigned
        commands = np.zeros((n_steps, 2, 2))
        turn_commands(tests[b], dt, commands)
        start = np.empty((2, initial.shape[1]))
        start[0] = initial[b]
        start[1] = initial[b]
        states = _rollout_kernel(
            start, commands, params[b : b + 1], dynamic, n_delay, dt, substeps[b]
        )
        first = 0
        while dt * first < tests[b, 3]:  # rollout's t >= fit_start
            first += 1
        for side in range(2):
            finite = True
            for k in range(n_steps + 1):
                for j in range(states.shape[2]):
                    finite = finite and math.isfinite(states[k, side, j])
            if not finite or n_steps + 1 - first < 3:
                radii[b, side] = np.nan
                continue
            x = states[first:, side, dyn.X].copy()
            y = states[first:, side, dyn.Y].copy()
            radii[b, side] = circle_through(x, y)[2]


def run_turn_tests(
    plants: Sequence[Plant],
    tests: Sequence[TurnTest],
    *,
    duration: float,
    initial: np.ndarray,
    threads: int | None = None,
) -> TurnPopulation:
    """Run :func:`ackermann.core.scenarios.run_turn_test` for many robots as one compiled
    batch (one parallel region over the robots, each robot's two turns inside).

    Args:
        plants: one single-robot plant per robot; they share kind, dt and dead time and may
            differ in parameters and sub-steps.
        tests: the turn test of each robot.
        duration: [s] of every run.
        initial: ``(B, n)`` or ``(1, n)`` initial states (both turns of a robot start there).
        threads: numba threads (default: ``NUMBA_NUM_THREADS``, all cores).
    Returns:
        A :class:`TurnPopulation`; its radii equal each robot's ``run_turn_test`` to rounding.
    """
    if not plants or len(plants) != len(tests):
        raise ValueError("run_turn_tests needs one test per plant, and at least one")
    first = plants[0]
    for p in plants:
        if p.params.shape[0] != 1:
            raise ValueError("a turn-test population takes one robot per plant")
        for what, mine, theirs in (
            ("plant kind", p.kind, first.kind),
            ("dt", p.dt, first.dt),
            ("steering dead time", p.delay_steps, first.delay_steps),
        ):
            if mine != theirs:
                raise ValueError(f"a population shares its {what}: {mine!r} is not {theirs!r}")
    n_steps = int(round(duration / first.dt))
    for test in tests:
        test.check_duration(duration, first.dt)
    batch = len(plants)
    start = np.ascontiguousarray(
        np.broadcast_to(np.asarray(initial, dtype=float), (batch, first.n_states))
    )
    radii = np.empty((batch, 2))
    args = (
        start,
        np.ascontiguousarray(np.vstack([p.params for p in plants])),
        first.kind == "dynamic",
        first.delay_steps,
        first.dt,
        np.array([p.substeps for p in plants], dtype=np.int64),
        n_steps,
        np.vstack([t.pack() for t in tests]),
        radii,
    )
    saved = numba.get_num_threads()
    t0 = time.perf_counter()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        with numba.parallel_chunksize(1):
            _turn_tests(*args)
    finally:
        numba.set_num_threads(saved)
    elapsed = time.perf_counter() - t0
    diverged = np.asarray(~np.isfinite(radii).all(axis=1))
    return TurnPopulation(
        radius_left=radii[:, 0].copy(),
        radius_right=radii[:, 1].copy(),
        diverged=diverged,
        sim_time=elapsed,
    )
