"""``ackermann/Track-v0``: the closed-loop course as a Gymnasium environment.

An agent drives the robot of a ``simulate`` config (its map, planned reference, plant,
asymmetry, sensors and tracker) around the course. :class:`TrackVectorEnv` steps ``num_envs``
robots in one compiled call a step (:mod:`ackermann.core.episodes`); :class:`TrackEnv` is one
robot. Each robot runs its own episode (Gymnasium 1.x next-step autoreset).

Spaces (SI units, float64):

- action: (u1 [rad/s] steering-rate command, u2 [V] drive voltage), within
  [-max_steer_rate_command, max_steer_rate_command] x [0, max_drive_voltage] of the robot;
- observation: the measured physical state (x [m], y [m], psi [rad], v_x [m/s], delta [rad],
  omega [rad/s], and on ``plant=dynamic`` v_y [m/s], yaw rate [rad/s]; ``sensors=typical``
  adds its noise), then the reference's position ``preview`` seconds ahead (default 0, 0.25,
  0.5, 1.0 s) in the robot's frame (forward, left) [m], then the 16 bumper ranges [m].

Reward per step: ``- reward_error * e dt + reward_progress * (CG displacement along the
reference's direction) - reward_collision * [contact]`` with e [m] the distance from the
reference point of the step (defaults 10 /m/s, 1 /m, 10). Termination: contact with an
obstacle or wall, or home (past the reference's arrival, within the scenario's
``home_tolerance`` of the reference's last point and slower than 0.05 m/s;
``home_ends_episode=False`` runs to the duration). Truncation: ``sim.duration``.

``reset(seed=s)`` draws each robot's start offset and noise stream from ``s`` (and, with
``asymmetry_ranges``, its asymmetry: domain randomisation, a new robot each episode); the same
seed gives the same episodes. ``infos["tracker_action"]`` holds the configured tracker's
commands for the observation returned (the baseline an agent is compared with); with
``evaluate=True`` a robot's episode end carries its ``metrics`` (those of ``metrics.csv``,
by the one evaluation): stepping with ``tracker_action`` and ``home_ends_episode=False``
gives ``ackermann simulate``'s (an episode that ends at home is shorter than simulate's run).
It keeps each robot's episode for that, about 300 bytes a robot-step.

A step runs its compiled kernels over chunks of ``chunk`` robots on ``threads`` threads
(default: the cores this process may use; :class:`~ackermann.core.chunks.ChunkPool`): the
calling thread and its helpers take chunks as they come free, so another process on a core
slows a step by that core's share and no more. ``close()`` ends the helpers.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import weakref
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from ackermann.conf.assembly import SimulationSetup, build_simulation
from ackermann.core import dynamics as dyn
from ackermann.core.chunks import ChunkPool
from ackermann.core.contact import (
    FIELD_OF_VIEW_DEG,
    MAX_RANGE,
    N_BUMPER,
    edge_blocks,
)
from ackermann.core.episodes import observe_batch, step_chunk, tracker_batch
from ackermann.core.evaluation import course_of
from ackermann.core.experiment import ClosedLoopExperiment, course_start, initial_state
from ackermann.core.params import AsymmetryParams, ParameterError
from ackermann.core.plant import Plant
from ackermann.core.rollout import Trajectory
from ackermann.core.scenarios import evaluate_closed_loop
from ackermann.core.trackers.gains import TRACKER_MEMORY
from ackermann.core.training_data import draw_asymmetry

PREVIEW = (0.0, 0.25, 0.5, 1.0)  # [s]
STILL = 0.05  # [m/s] home: slower than this
SEEDS = 2**31 - 1  # each episode's own seed is drawn below this
MAX_ENVS = 100_000  # robots in one vector env (each keeps about 1.5 kB: its tracker memory)
MAX_PREVIEW = 60.0  # [s] the farthest preview (the reference is held after its end)


class EnvError(ValueError):
    """A bad environment argument: the message names it and what it takes."""


def setup_of(overrides: Sequence[str]) -> SimulationSetup:
    """The closed-loop run of ``ackermann simulate <overrides>``, built and checked by the
    config's own assembly (a bad key or value raises its one-line UsageError)."""
    from ackermann.cli.runner import compose  # noqa: PLC0415 (Hydra: when an env is made)

    if isinstance(overrides, str):
        raise EnvError(f"overrides must be a list of KEY=VALUE strings (got {overrides!r})")
    setup = build_simulation(compose("simulate", list(overrides)))
    if setup.experiment is None:
        raise EnvError("overrides: the environment runs scenario=closed_loop")
    return setup


class TrackVectorEnv(VectorEnv):
    """``num_envs`` robots on the course of ``overrides`` (a ``simulate`` config), stepped in
    one compiled call a step. See the module docstring for the spaces, reward and episodes."""

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        overrides: Sequence[str] = (),
        *,
        preview: Sequence[float] = PREVIEW,
        reward_error: float = 10.0,
        reward_progress: float = 1.0,
        reward_collision: float = 10.0,
        asymmetry_ranges: dict[str, Sequence[float]] | None = None,
        home_ends_episode: bool = True,
        evaluate: bool = False,
        render_mode: str | None = None,
        threads: int | None = None,
        chunk: int = 64,
    ) -> None:
        if (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, int | np.integer)
            or not 1 <= num_envs <= MAX_ENVS
        ):
            raise EnvError(f"num_envs must be a whole number in [1, {MAX_ENVS}] (got {num_envs!r})")
        num_envs = int(num_envs)
        for name, value in (
            ("reward_error", reward_error),
            ("reward_progress", reward_progress),
            ("reward_collision", reward_collision),
        ):
            if not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
                raise EnvError(f"{name} must be a finite number >= 0 (got {value!r})")
        if render_mode not in (None, "rgb_array"):
            raise EnvError(f"render_mode must be None or 'rgb_array' (got {render_mode!r})")
        if threads is None and isinstance(num_envs, int) and isinstance(chunk, int):
            threads = 1 if num_envs <= chunk else None  # (one chunk: no helper to keep)
        try:
            self.pool = ChunkPool(threads, chunk)
        except ValueError as exc:
            raise EnvError(str(exc)) from None
        weakref.finalize(self, self.pool.close)
        self.setup: SimulationSetup = setup_of(overrides)
        e = self.setup.experiment
        assert e is not None
        if e.compensation.active or e.estimator.active or e.predictor.kind != "none":
            raise EnvError(
                "overrides: the environment runs the plain loop (the agent is the "
                "compensation): leave compensation, estimator and predictor at none"
            )
        if e.network is not None:
            raise EnvError("overrides: the environment runs the plain loop: residual=off")
        self.experiment: ClosedLoopExperiment = e
        self.num_envs = num_envs
        self.render_mode = render_mode
        self.home_ends_episode = bool(home_ends_episode)
        self.evaluate = bool(evaluate)
        self.weights = (float(reward_error), float(reward_progress), float(reward_collision))
        self.ranges = ranges_of(asymmetry_ranges, self.setup.shared.asymmetry)
        plant, robot = e.plant, e.robot
        self.dt = plant.dt
        self.refs = np.ascontiguousarray(e.references()[0])
        self.n_steps = self.refs.shape[0] - 1
        self.n_physical = plant.n_physical
        times = list(preview) if isinstance(preview, list | tuple | np.ndarray) else None
        if (
            not times
            or not all(isinstance(t, numbers.Real) and not isinstance(t, bool) for t in times)
            or not all(0.0 <= float(t) <= MAX_PREVIEW for t in times)
        ):
            raise EnvError(
                f"preview must be a list of times in [0, {MAX_PREVIEW:g}] [s] (got {preview!r})"
            )
        self.preview = np.array([round(float(t) / self.dt) for t in times], dtype=np.int64)
        course = course_of(e.obstacle_map)
        self.course = course
        self.blocks, self.spans = edge_blocks(course.edges, course.starts)
        self.bumper = np.array(
            [robot.front_distance, robot.bumper_width, math.radians(FIELD_OF_VIEW_DEG), MAX_RANGE]
        )
        self.footprint = np.array([robot.rear_distance, robot.front_distance, 0.5 * robot.track])
        reference = e.reference
        assert reference is not None
        # outcome_batch's settings: the reward weights, dt, arrival, home tolerance, rest speed
        self.outcome_settings = np.array(
            [
                *self.weights,
                self.dt,
                reference.arrival_time,
                e.scenario.home_tolerance,
                STILL,
                1.0 if self.home_ends_episode else 0.0,
            ]
        )
        n_obs = self.n_physical + 2 * len(self.preview) + N_BUMPER
        low = np.full(n_obs, -np.inf)
        high = np.full(n_obs, np.inf)
        low[n_obs - N_BUMPER :], high[n_obs - N_BUMPER :] = 0.0, MAX_RANGE
        self.single_observation_space = spaces.Box(low, high, dtype=np.float64)
        p = e.law.nominal
        self.action_low = np.array([-p[dyn.P_MAX_STEER_CMD], 0.0])
        self.action_high = np.array([p[dyn.P_MAX_STEER_CMD], p[dyn.P_MAX_VOLTAGE]])
        self.single_action_space = spaces.Box(self.action_low, self.action_high, dtype=np.float64)
        self.observation_space = gym.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, num_envs)
        n = plant.n_states
        self.states = np.zeros((num_envs, n))
        self.after = np.zeros((num_envs, n))
        self.measured = np.zeros((num_envs, n))
        self.obs = np.zeros((num_envs, n_obs))
        self.tracked = np.zeros((num_envs, 2))
        self.steps = np.zeros(num_envs, dtype=np.int64)
        self.params = np.repeat(plant.params[:1], num_envs, axis=0)
        self.substeps = np.full(num_envs, plant.substeps, dtype=np.int64)
        self.noise = np.zeros((num_envs, e.sensors.rows(0, [0]).shape[1]))
        self.memory = np.zeros((num_envs, TRACKER_MEMORY))
        self.intended = np.full(num_envs, np.nan)
        self.done = np.zeros(num_envs, dtype=bool)
        self.rng: np.random.Generator = np.random.default_rng()
        self.episode_seeds: np.ndarray = np.zeros(num_envs, dtype=np.int64)
        self.history: list[list[np.ndarray]] = [[] for _ in range(num_envs)]
        self.actions: list[list[np.ndarray]] = [[] for _ in range(num_envs)]

    # --- episodes -------------------------------------------------------------------------

    def _start(self, b: int) -> None:
        """Robot b's new episode: its seed, start, noise stream and (if drawn) its robot."""
        e = self.experiment
        seed = int(self.rng.integers(SEEDS))
        self.episode_seeds[b] = seed
        plant = e.plant
        if self.ranges:
            asym = draw_asymmetry(
                np.random.default_rng([seed, 11]), self.setup.shared.asymmetry, self.ranges, self.dt
            )
            plant = Plant.create(
                e.robot,
                asym,
                self.setup.ground,
                kind=plant.kind,
                dt=self.dt,
                substeps=e.sim.substeps,
                surface=self.setup.shared.surface,
                seed=e.seed,
            )
        self.params[b] = plant.params[0]
        self.substeps[b] = plant.substeps
        start = e.scenario.start_offset(seed)
        self.states[b] = initial_state(plant, e.sim, start, course_start(e.obstacle_map))[0]
        self.noise[b] = e.sensors.rows(seed, [b], gyro=plant.kind == "dynamic")[0]
        self.steps[b] = 0
        self.memory[b] = 0.0
        self.intended[b] = np.nan
        self.done[b] = False
        self.history[b] = [self.states[b].copy()] if self.evaluate else []
        self.actions[b] = []

    def _observe(self) -> None:
        law = self.experiment.law
        self.pool.map(
            lambda i, j: self._observe_chunk(i, j, self.states, self.steps, law), self.num_envs
        )

    def _observe_chunk(
        self, i: int, j: int, states: np.ndarray, steps: np.ndarray, law: Any
    ) -> None:
        """Robots i..j's observation of ``states`` at ``steps``, and the tracker's commands."""
        observe_batch(
            states[i:j],
            self.noise[i:j],
            steps[i:j],
            self.refs,
            self.preview,
            self.n_physical,
            self.bumper,
            self.course.circles,
            self.course.edges,
            self.blocks,
            self.spans,
            self.course.bounds,
            self.measured[i:j],
            self.obs[i:j],
        )
        tracker_batch(
            self.measured[i:j],
            steps[i:j],
            self.refs,
            law.nominal,
            law.packed_gains,
            self.memory[i:j],
            self.intended[i:j],
            self.tracked[i:j],
        )

    def _infos(self) -> dict[str, Any]:
        return {"tracker_action": self.tracked, "seed": self.episode_seeds.copy()}

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if isinstance(seed, list):  # (one seed draws every robot's episode)
            seed = seed[0]
        super().reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        for b in range(self.num_envs):
            self._start(b)
        self.obs, self.tracked = np.empty_like(self.obs), np.empty_like(self.tracked)
        self._observe()
        return self.obs, self._infos()

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        try:
            actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2)
        except (TypeError, ValueError):
            raise EnvError(
                f"actions must be ({self.num_envs}, 2): u1 [rad/s], u2 [V] per robot (got "
                f"{np.shape(actions)})"
            ) from None
        if not np.isfinite(actions).all():
            raise EnvError("actions must be finite (u1 [rad/s], u2 [V] per robot)")
        actions = np.maximum(np.minimum(actions, self.action_high), self.action_low)
        # next-step autoreset: a robot whose episode ended last step starts anew (its action
        # is not taken: its state, reward and flags are those of its new start)
        restart = self.done.copy()
        for b in np.flatnonzero(restart):
            self._start(int(b))
        ahead = self.steps + 1 - restart  # the step each robot is observed at
        dynamic = self.experiment.plant.kind == "dynamic"
        delay = self.experiment.plant.delay_steps
        course, law = self.course, self.experiment.law
        # this step's outputs, fresh (the caller keeps them; no copies)
        rewards, terminated = np.empty(self.num_envs), np.empty(self.num_envs, dtype=bool)
        truncated = np.empty(self.num_envs, dtype=bool)
        self.obs, self.tracked = np.empty_like(self.obs), np.empty_like(self.tracked)

        args = (
            self.states,
            actions,
            self.params,
            self.substeps,
            dynamic,
            delay,
            self.dt,
            restart,
            self.after,
            self.steps,
            ahead,
            self.refs,
            self.footprint,
            course.circles,
            course.edges,
            course.starts,
            course.bounds,
            self.outcome_settings,
            rewards,
            terminated,
            truncated,
            self.noise,
            self.preview,
            self.n_physical,
            self.bumper,
            self.blocks,
            self.spans,
            self.measured,
            self.obs,
            law.nominal,
            law.packed_gains,
            self.memory,
            self.intended,
            self.tracked,
        )

        def chunk(i: int, j: int) -> None:  # a chunk's period, outcome and observation
            step_chunk(i, j, *args)

        self.pool.map(chunk, self.num_envs)
        self.states, self.after = self.after, self.states
        self.steps = ahead
        infos: dict[str, Any] = {}
        if self.evaluate:
            for b in np.flatnonzero(~restart):
                self.history[b].append(self.states[b].copy())
                self.actions[b].append(actions[b].copy())
        ended = (terminated | truncated) & ~restart
        if self.evaluate and ended.any():
            metrics = np.empty(self.num_envs, dtype=object)
            for b in np.flatnonzero(ended):
                metrics[b] = self._metrics(int(b))
            infos["metrics"] = metrics
            infos["_metrics"] = ended.copy()
        self.done = terminated | truncated
        infos.update(self._infos())
        return self.obs, rewards, terminated, truncated, infos

    def close_extras(self, **kwargs: Any) -> None:
        """End the step's helper threads."""
        self.pool.close()

    def _arrival(self) -> float:
        reference = self.experiment.reference
        assert reference is not None
        return float(reference.arrival_time)

    def _metrics(self, b: int) -> dict[str, Any]:
        """Robot b's episode by the one evaluation: the metrics of ``metrics.csv``."""
        e = self.experiment
        states = np.stack(self.history[b])[:, None, :]
        commands = np.stack(self.actions[b])[:, None, :]
        n = states.shape[0]
        run = Trajectory(
            t=self.dt * np.arange(n),
            states=states,
            commands=commands,
            state_names=e.plant.state_names,
            references=self.refs[:n, None, :],
        )
        assert e.reference is not None
        return evaluate_closed_loop(
            run, e.reference, e.obstacle_map, e.robot, e.scenario, math.nan
        ).metrics

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """An RGB image (H, W, 3) of the course with every robot, as the animation draws it."""
        if self.render_mode != "rgb_array":
            return None
        from .render import frame  # noqa: PLC0415 (matplotlib: only to render)

        return frame(self.experiment, self.states, self.refs[np.minimum(self.steps, self.n_steps)])


def ranges_of(
    ranges: dict[str, Sequence[float]] | None, base: AsymmetryParams
) -> dict[str, list[float]]:
    """The checked ``asymmetry_ranges``: known keys, [low, high] finite with low <= high,
    both ends robots the asymmetry's own checks accept (EnvError naming the key)."""
    if not ranges:
        return {}
    if not isinstance(ranges, dict):
        raise EnvError(f"asymmetry_ranges must be a mapping key: [low, high] (got {ranges!r})")
    keys = [f for f in AsymmetryParams.__dataclass_fields__]
    out = {}
    for key, value in ranges.items():
        if key not in keys:
            raise EnvError(f"asymmetry_ranges.{key}: unknown key; keys: {', '.join(keys)}")
        if key == "steer_dead_time":
            raise EnvError(
                "asymmetry_ranges.steer_dead_time: the dead time sets the state's length, "
                "which a batch shares: set it with asymmetry.steer_dead_time instead"
            )
        pair = list(value) if isinstance(value, list | tuple) else []
        if len(pair) != 2 or not all(
            isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)
            for v in pair
        ):
            raise EnvError(f"asymmetry_ranges.{key}: give [low, high] (got {value!r})")
        if not pair[0] <= pair[1]:
            raise EnvError(f"asymmetry_ranges.{key}: needs low <= high (got {pair})")
        for end in pair:  # both ends are robots the asymmetry's own checks accept
            try:
                dataclasses.replace(base, **{key: float(end)})
            except ParameterError as exc:
                raise EnvError(f"asymmetry_ranges.{key}: at {end:g}: {exc}") from None
        out[key] = [float(pair[0]), float(pair[1])]
    return out


class TrackEnv(gym.Env):
    """One robot of ``ackermann/Track-v0`` (:class:`TrackVectorEnv` with ``num_envs=1``,
    without autoreset: call ``reset`` after an episode ends)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, overrides: Sequence[str] = (), **kwargs: Any) -> None:
        self.vector = TrackVectorEnv(1, overrides, **kwargs)
        self.observation_space = self.vector.single_observation_space
        self.action_space = self.vector.single_action_space
        self.render_mode = self.vector.render_mode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, infos = self.vector.reset(seed=seed, options=options)
        return obs[0], _first(infos)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.vector.done[0]:
            raise gym.error.ResetNeeded("the episode ended: call reset()")
        obs, rewards, terminated, truncated, infos = self.vector.step(np.asarray(action)[None])
        return obs[0], float(rewards[0]), bool(terminated[0]), bool(truncated[0]), _first(infos)

    def render(self) -> np.ndarray | None:
        return self.vector.render()


def _first(infos: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in infos.items():
        if key.startswith("_"):
            continue
        mask = infos.get(f"_{key}")
        if mask is not None and not mask[0]:
            continue
        out[key] = value[0]
    return out
