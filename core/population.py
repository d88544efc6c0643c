"""Populations: many closed-loop robots in one compiled batch, the metrics of each computed in
the loop.

:func:`run_population` takes closed-loop experiments that share their structure (plant
fidelity, period, dead-time line, reference length, obstacle map, compensation) and may
differ in everything the compiled loop takes per robot: the robot's parameters and its
asymmetry, friction, surface seed, tracking-law gains, start offset, scenario tolerances,
sensor noise and state estimator.
One parallel region runs over the robots (numba's ``prange``, threads from
``NUMBA_NUM_THREADS``, default all cores) with each robot's whole time loop inside it: the
loop is the one closed-loop kernel, :func:`ackermann.core.closed_loop.phases`, run on that
robot alone, so a robot in a population follows exactly the states it follows run alone.
A robot's history lives only while its thread works on it: its metrics (the one compiled
evaluation a single run uses too, :func:`ackermann.core.evaluation.evaluate_run`) are
computed from it and it is dropped, so memory does not grow with the population. Robots
that share a reference share its one copy. A robot whose state turns NaN or infinite stops
there and is marked diverged; the others are unaffected.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np
from numba import njit, prange

from .closed_loop import (
    LoopCompensation,
    LoopLaw,
    LoopPlant,
    NetworkArrays,
    Record,
    memories,
    network_arrays,
    phases,
    scratch,
)
from .contact import pack_obstacles
from .estimation import pack as pack_estimator
from .evaluation import (
    BOOLEAN_METRICS,
    INTEGER_METRICS,
    METRICS,
    Course,
    Judging,
    Timing,
    course_of,
    evaluate_run,
    judging_of,
    steady_window,
    timing_of,
)
from .experiment import ClosedLoopExperiment, reference_samples
from .geometry import ObstacleMap
from .predictor import allocate, bank_size
from .scenarios import outcome_of
from .turn_population import TurnPopulation, _turn_tests, run_turn_tests

__all__ = ["Population", "TurnPopulation", "run_population", "run_turn_tests"]

CHUNK = 1000  # steps between divergence checks


@dataclass(frozen=True, eq=False)
class Population:
    """The outcome of a population run, one entry per robot (in the experiments' order).

    Attributes:
        metrics: name -> ``(B,)``: the metric columns of ``metrics.csv`` (``METRICS``: all but
            ``sim_time``, which is the batch's); NaN for a robot that diverged, but
            ``collisions`` (int, -1 there) and ``goal_reached``/``returned_home`` (bool, False
            there); and ``outcome`` (str, of ``scenarios.OUTCOMES``).
        diverged_at: ``(B,)`` [s] the time of the first non-finite state; NaN if none.
        final_states: ``(B, n_states)`` the states at the end of each run (its first contact
            where the run ends there; NaN where diverged).
        sim_time: [s] wall time of the batch (all robots).
    """

    metrics: dict[str, np.ndarray]
    diverged_at: np.ndarray
    final_states: np.ndarray
    sim_time: float

    @property
    def diverged(self) -> np.ndarray:
        """``(B,)`` True where the robot's state turned NaN or infinite."""
        return ~np.isnan(self.diverged_at)


class Robots(NamedTuple):
    """Each robot of a population as the kernel reads it, one row per robot."""

    initial: np.ndarray  # (B, n) initial states
    ref_index: np.ndarray  # (B,) int64: the row of its reference in Shared.refs
    params: np.ndarray  # (B, N_PARAMS) the true robot, packed
    nominals: np.ndarray  # (B, N_PARAMS) the law's model
    gains: np.ndarray  # (B, N_GAINS) the law's packed gains
    substeps: np.ndarray  # (B,) int64 RK4 sub-steps of the plant
    nominal_substeps: np.ndarray  # (B,) int64 ... of the law's model
    noise: np.ndarray  # (B, ...) measurement noise rows
    predictors: np.ndarray  # (B, N_PREDICTOR) packed predictor rows
    estimators: np.ndarray  # (B, ...) packed estimator rows


class Shared(NamedTuple):
    """What every robot of a population shares."""

    refs: np.ndarray  # (R, K+1, 6) the distinct references
    dynamic: bool  # the slip plant
    n_delay: int  # whole periods of steering dead time
    dt: float  # [s] the control period
    compensation: LoopCompensation
    width: int  # the network's widest layer (1 without one)
    bank: tuple[int, int]  # (hypotheses, window) of the dead-time identification bank


class Outcome(NamedTuple):
    """What the kernel writes, one row per robot."""

    metrics: np.ndarray  # (B, len(METRICS))
    final: np.ndarray  # (B, n) the state at the run's end (NaN: diverged)
    diverged_at: np.ndarray  # (B,) [s] the first non-finite state (NaN: none)


@njit(cache=True, parallel=True, error_model="numpy")
def _population(
    robots: Robots,
    shared: Shared,
    course: Course,
    judging: Judging,
    timing: Timing,
    outcome: Outcome,
) -> None:
    """Every robot's run and metrics: one parallel region, each robot's time loop inside."""
    refs, metrics, final = shared.refs, outcome.metrics, outcome.final
    diverged_at = outcome.diverged_at
    n_steps = refs.shape[1] - 1
    initial, params = robots.initial, robots.params
    n = initial.shape[1]
    # the parallel region takes a named tuple only as an argument or as built by its class:
    # the parts of ``shared`` are taken apart here and the network's arrays built anew
    dynamic, n_delay, dt, width = shared.dynamic, shared.n_delay, shared.dt, shared.width
    hypotheses, window = shared.bank
    settings, c = shared.compensation.settings, shared.compensation.net
    net = NetworkArrays(
        c.feature_ids, c.layer_sizes, c.weights, c.relu, c.x_mean, c.x_std, c.y_mean, c.y_std
    )
    n_features = c.feature_ids.shape[0]
    no_traces = np.empty((3, 0))
    for i in prange(initial.shape[0]):
        b = np.int64(i)  # prange indices are unsigned
        states = np.empty((n_steps + 1, 1, n))
        for j in range(n):
            states[0, 0, j] = initial[b, j]
        out = Record(
            np.zeros((n_steps, 1, 2)),
            np.zeros((0, 1, 2)),
            np.zeros((0, 1, 4)),
            np.zeros((0, 1)),
            np.zeros((0, 1, 6)),
        )
        memory = memories(1)
        work = scratch(n, n_features, width, params.shape[1])
        pred = allocate(robots.predictors[b : b + 1], hypotheses, window, n)
        pr = b if params.shape[0] > 1 else 0
        plant = LoopPlant(params[pr : pr + 1], dynamic, n_delay, dt, robots.substeps[b])
        law = LoopLaw(
            robots.nominals[b],
            robots.gains[b],
            robots.nominal_substeps[b],
            robots.noise[b : b + 1],
            robots.estimators[b],
            pred,
        )
        r = robots.ref_index[b]
        ref = refs[r : r + 1]
        bad = -1
        p = 0
        while p < 2 * n_steps and bad < 0:
            q = min(p + 2 * CHUNK, 2 * n_steps)
            phases(
                p, q, states, ref, plant, law, LoopCompensation(settings, net), memory, out, work
            )
            last = q // 2
            for j in range(n):
                if not math.isfinite(states[last, 0, j]):
                    bad = last
            if bad >= 0:  # the first step whose state is not finite
                for k in range(p // 2 + 1, last + 1):
                    finite = True
                    for j in range(n):
                        finite = finite and math.isfinite(states[k, 0, j])
                    if not finite:
                        bad = k
                        break
            p = q
        end = evaluate_run(
            states,
            out.commands,
            refs[r],
            bad if bad >= 0 else n_steps + 1,
            course,
            judging,
            b,
            timing,
            metrics[b],
            no_traces,
        )
        if end < 0:
            diverged_at[b] = bad * dt
            for j in range(metrics.shape[1]):
                metrics[b, j] = np.nan
            for j in range(n):
                final[b, j] = np.nan
            continue
        for j in range(n):
            final[b, j] = states[end, 0, j]


def _map_content(m: ObstacleMap) -> tuple[object, ...]:
    """What of a map the metrics read: start, goal, walls and the packed obstacles."""
    return (m.start, m.goal, m.bounds, *(a.tobytes() for a in pack_obstacles(m)))


def _same_course(experiments: Sequence[ClosedLoopExperiment]) -> None:
    """The structure a population shares (one compiled loop, one map): ValueError if not."""
    first = experiments[0]
    course = _map_content(first.obstacle_map)
    for e in experiments:
        if e.plant.params.shape[0] != 1:
            raise ValueError(
                "a population takes one robot per experiment (a stacked plant's "
                "experiment runs with run_closed_loop)"
            )
        if abs(e.law.dt - e.plant.dt) > 1e-12:
            raise ValueError(
                f"the law was designed for dt = {e.law.dt:g}, the plant steps {e.plant.dt:g}"
            )
        if e.reference is None:
            raise ValueError("every experiment of a population needs its planned reference")
        if e.obstacle_map is not first.obstacle_map and _map_content(e.obstacle_map) != course:
            raise ValueError(
                "a population shares its obstacle map: "
                f"{e.obstacle_map.name} differs from {first.obstacle_map.name}"
            )
    for e in experiments[1:]:
        for what, mine, theirs in (
            ("plant kind", e.plant.kind, first.plant.kind),
            ("dt", e.plant.dt, first.plant.dt),
            ("steering dead time", e.plant.delay_steps, first.plant.delay_steps),
            ("compensation", e.compensation, first.compensation),
            ("network", id(e.network), id(first.network)),
            (
                "reference length",
                len(e.reference.values),  # type: ignore[union-attr]
                len(first.reference.values),  # type: ignore[union-attr]
            ),
        ):
            if mine != theirs:
                raise ValueError(f"a population shares its {what}: {mine!r} is not {theirs!r}")


def run_population(
    experiments: Sequence[ClosedLoopExperiment], *, threads: int | None = None
) -> Population:
    """Run closed-loop experiments that share their structure as one compiled batch.

    Args:
        experiments: the robots, each a planned :class:`ClosedLoopExperiment` (see the module
            docstring for what they may differ in). Experiments whose ``reference`` is the
            same object share its one copy.
        threads: numba threads (default: ``NUMBA_NUM_THREADS``, all cores).
    Returns:
        A :class:`Population`; its metrics equal each experiment's ``run().metrics`` to
        rounding (the sums run in another order).
    """
    if not experiments:
        raise ValueError("a population needs at least one experiment")
    _same_course(experiments)
    first = experiments[0]
    rows: dict[int, int] = {}
    samples: list[np.ndarray] = []
    for e in experiments:
        if id(e.reference) not in rows:
            rows[id(e.reference)] = len(samples)
            samples.append(reference_samples(e.reference))  # type: ignore[arg-type]
    refs = np.ascontiguousarray(np.stack(samples))
    ref_index = np.array([rows[id(e.reference)] for e in experiments], dtype=np.int64)
    n_steps = refs.shape[1] - 1
    t = first.plant.dt * np.arange(n_steps + 1)  # as the single run's Trajectory.t
    judging = judging_of(
        [e.robot for e in experiments],
        [
            (e.scenario.goal_tolerance, e.scenario.home_tolerance, e.scenario.stop_at_collision)
            for e in experiments
        ],
        [
            steady_window(t, e.scenario.steady_start, e.reference.arrival_time)  # type: ignore[union-attr]
            for e in experiments
        ],
    )
    predictors = np.vstack(
        [e.predictor.pack(e.plant.dt, float(e.plant.dead_times[0])) for e in experiments]
    )
    net = network_arrays(first.compensation, first.network)
    width = max(int(net.layer_sizes.max()), 1) if net.layer_sizes.shape[0] > 0 else 1
    batch = len(experiments)
    outcome = Outcome(
        np.empty((batch, len(METRICS))),
        np.empty((batch, first.plant.n_states)),
        np.full(batch, np.nan),
    )
    metrics, diverged_at = outcome.metrics, outcome.diverged_at

    def stacked(rows: list[np.ndarray]) -> np.ndarray:
        return np.ascontiguousarray(np.vstack(rows))

    robots = Robots(
        initial=stacked([e.initial_state() for e in experiments]),
        ref_index=ref_index,
        params=stacked([e.plant.params for e in experiments]),
        nominals=stacked([e.law.nominal for e in experiments]),
        gains=stacked([e.law.packed_gains for e in experiments]),
        substeps=np.array([e.plant.substeps for e in experiments], dtype=np.int64),
        nominal_substeps=np.array([e.law.nominal_substeps for e in experiments], dtype=np.int64),
        noise=stacked(
            [e.sensors.pack(e.seed, robot=0, gyro=e.plant.kind == "dynamic") for e in experiments]
        ),
        predictors=predictors,
        estimators=stacked(
            [
                pack_estimator(
                    e.estimator, e.sensors, e.law.nominal, e.law.nominal_substeps, e.plant.dt
                )
                for e in experiments
            ]
        ),
    )
    shared = Shared(
        refs,
        first.plant.kind == "dynamic",
        first.plant.delay_steps,
        first.plant.dt,
        LoopCompensation(first.compensation.pack(first.plant.dt), net),
        width,
        bank_size(predictors),
    )
    args = (robots, shared, course_of(first.obstacle_map), judging, timing_of(t), outcome)
    saved = numba.get_num_threads()
    t0 = time.perf_counter()
    try:
        if threads is not None:
            numba.set_num_threads(threads)
        with numba.parallel_chunksize(1):  # robots handed out one at a time: a busy core
            _population(*args)  # slows its thread, not the batch
    finally:
        numba.set_num_threads(saved)
    elapsed = time.perf_counter() - t0
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(METRICS):
        col = metrics[:, j]
        if name in INTEGER_METRICS:
            columns[name] = np.where(np.isnan(col), -1, col).astype(np.int64)
        elif name in BOOLEAN_METRICS:
            columns[name] = col == 1.0
        else:
            columns[name] = col.copy()
    columns["outcome"] = np.array(
        [
            "diverged"
            if not math.isnan(diverged_at[b])
            else outcome_of(
                {"returned_home": columns["returned_home"][b]},
                not math.isnan(columns["first_collision_time"][b]),
            )
            for b in range(batch)
        ]
    )
    return Population(
        metrics=columns, diverged_at=diverged_at, final_states=outcome.final, sim_time=elapsed
    )


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"population": _population, "turn tests": _turn_tests}
