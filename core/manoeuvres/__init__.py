"""Standard manoeuvres, each run to the left and mirrored to the right: where an asymmetry
shows.

A manoeuvre is one module of this package: a frozen settings dataclass (its ``scenario``
keys, range-checked where made) with a ``name``, a ``loop`` (``"open"``: it gives the
commands; ``"closed"``: it gives a course and a reference for the tracker), its ``METRICS``,
``check(robot, duration, dt)`` and ``metrics(signals, robot)``, which reads one run mirrored
onto the left (:mod:`.signals`). Open-loop ones add ``commands(n_steps, dt)`` (row 0 left,
row 1 right); closed-loop ones ``course(name, robot, direction)``, ``reference(robot, dt,
duration, direction)`` and ``entry_speed``.

- ``step_steer``: the yaw rate's response to a steering step (ISO 7401), :mod:`.step_steer`;
- ``sine_with_dwell``: the steering reversal of FMVSS 126, :mod:`.sine_with_dwell`;
- ``constant_radius``: steady cornering with a speed ramp, the understeer gradient (ISO
  4138), :mod:`.constant_radius`;
- ``double_lane_change``: the ISO 3888-1 cone track at the robot's scale,
  :mod:`.double_lane_change`.

Every metric comes as ``<metric>_left``, ``<metric>_right`` and ``<metric>_asymmetry``,
(left - right) / mean(|left|, |right|) (:func:`.signals.asymmetry_index`): zero for a
mirror-symmetric robot. Adding one: its module here and its line in :data:`MANOEUVRES`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ackermann.core.experiment import ClosedLoopExperiment
from ackermann.core.geometry import ObstacleMap
from ackermann.core.params import RobotParams
from ackermann.core.plant import Plant
from ackermann.core.rollout import Trajectory, rollout

from .constant_radius import ConstantRadius
from .double_lane_change import DoubleLaneChange
from .signals import DIRECTIONS, Signals, asymmetry_index, signals_of
from .sine_with_dwell import SineWithDwell
from .step_steer import StepSteer

Manoeuvre = StepSteer | SineWithDwell | ConstantRadius | DoubleLaneChange
MANOEUVRES: dict[str, type[Manoeuvre]] = {
    m.name: m for m in (StepSteer, SineWithDwell, ConstantRadius, DoubleLaneChange)
}

__all__ = [
    "DIRECTIONS",
    "MANOEUVRES",
    "ConstantRadius",
    "DoubleLaneChange",
    "Manoeuvre",
    "ManoeuvreResult",
    "Signals",
    "SineWithDwell",
    "StepSteer",
    "asymmetry_index",
    "metric_columns",
    "run_closed",
    "run_open",
]


def metric_columns(manoeuvre: Manoeuvre | type[Manoeuvre]) -> list[str]:
    """The metrics.csv columns of a manoeuvre, in order: each metric's left, right and
    asymmetry."""
    return [f"{m}_{side}" for m in manoeuvre.METRICS for side in (*DIRECTIONS, "asymmetry")]


@dataclass(frozen=True)
class ManoeuvreResult:
    """Both runs of a manoeuvre: each as run (``runs``, batch 1 each; ``signals`` in its start
    frame) and its metrics (``metrics``, of the run mirrored onto the left); ``robot`` the robot
    that ran them; ``courses`` the closed-loop runs' courses (None open loop)."""

    manoeuvre: Manoeuvre
    runs: tuple[Trajectory, Trajectory]
    signals: tuple[Signals, Signals]
    metrics: tuple[dict[str, float], dict[str, float]]
    robot: RobotParams
    courses: tuple[ObstacleMap, ObstacleMap] | None = None
    tracker: str | None = None  # the closed-loop runs' tracker (``controller.tracker``)

    def table(self) -> dict[str, float]:
        """``metric_columns`` with their values."""
        left, right = self.metrics
        out: dict[str, float] = {}
        for m in self.manoeuvre.METRICS:
            out[f"{m}_left"], out[f"{m}_right"] = left[m], right[m]
            out[f"{m}_asymmetry"] = asymmetry_index(left[m], right[m])
        return out


def _result(
    manoeuvre: Manoeuvre,
    runs: Sequence[Trajectory],
    robot: RobotParams,
    errors: Sequence[np.ndarray | None] = (None, None),
    courses: tuple[ObstacleMap, ObstacleMap] | None = None,
    tracker: str | None = None,
) -> ManoeuvreResult:
    signals = tuple(signals_of(run, 0, error) for run, error in zip(runs, errors, strict=True))
    views = (signals[0], signals[1].mirrored())
    return ManoeuvreResult(
        manoeuvre=manoeuvre,
        runs=(runs[0], runs[1]),
        signals=(signals[0], signals[1]),
        metrics=(manoeuvre.metrics(views[0], robot), manoeuvre.metrics(views[1], robot)),
        robot=robot,
        courses=courses,
        tracker=tracker,
    )


def _row(run: Trajectory, b: int) -> Trajectory:
    return Trajectory(
        t=run.t,
        states=run.states[:, b : b + 1],
        commands=run.commands[:, b : b + 1],
        state_names=run.state_names,
    )


def run_open(
    manoeuvre: StepSteer | SineWithDwell,
    plant: Plant,
    robot: RobotParams,
    *,
    duration: float,
    initial: np.ndarray,
) -> ManoeuvreResult:
    """An open-loop manoeuvre's left and right runs from the same ``(1, n)`` initial state,
    as one batch of two."""
    manoeuvre.check(robot, duration, plant.dt)
    n_steps = int(round(duration / plant.dt))
    start = np.repeat(np.asarray(initial, dtype=float).reshape(1, -1), 2, axis=0)
    run = rollout(plant, start, manoeuvre.commands(n_steps, plant.dt))
    return _result(manoeuvre, [_row(run, 0), _row(run, 1)], robot)


def run_closed(
    manoeuvre: ConstantRadius | DoubleLaneChange, experiments: Sequence[ClosedLoopExperiment]
) -> ManoeuvreResult:
    """A closed-loop manoeuvre from its left and right experiments
    (:class:`~ackermann.core.experiment.ClosedLoopExperiment`, each on the manoeuvre's
    course and reference for its direction)."""
    results = [experiment.run() for experiment in experiments]
    robot = experiments[0].robot
    return _result(
        manoeuvre,
        [r.run for r in results],
        robot,
        errors=[r.error for r in results],
        courses=(results[0].obstacle_map, results[1].obstacle_map),
        tracker=experiments[0].law.gains.tracker,
    )
