"""The robot plant: parameters packed once, stepped over a batch of robots.

``Plant.step(states, commands)`` maps a ``(B, n)`` state array and a ``(B, 2)`` command array
(u1 steering-rate command [rad/s], u2 drive voltage [V]) to the states one control period
later. ``Plant.rollout`` runs a whole open-loop command sequence inside compiled code.
A single robot is a batch of one: there is no separate scalar path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit, prange

from . import dynamics as dyn
from .params import (
    GRAVITY,
    AsymmetryParams,
    GroundParams,
    ParameterError,
    RobotParams,
    SurfaceParams,
)

PlantKind = Literal["kinematic", "dynamic"]
PLANT_KINDS: tuple[str, ...] = ("kinematic", "dynamic")
PARALLEL_MIN_BATCH = 64  # below this, threads cost more than they save
MAX_SUBSTEPS = 1000  # RK4 sub-steps per control period a plant may need (sim.substeps's cap)

SLIP_SPEED = 0.15  # [m/s] slip angles' floor under the contact speed (dynamic plant)
ROUGHNESS_SPEED_LOW = 0.05  # [m/s] the ground's unevenness fades in from here ...
ROUGHNESS_SPEED_HIGH = 0.25  # [m/s] ... to full above this
BRANCH_BLEND = 0.005  # [rad/s] width of the steering-branch blend in u1 + omega
ROLLING_SMOOTHING = 0.01  # [m/s] width of the rolling-resistance sign smoothing


@dataclass(frozen=True)
class PlantSettings:
    """Physics fidelity (the ``plant`` config group): ``kinematic`` (paper eq. 1, no lateral
    slip) or ``dynamic`` (tire slip, adhesion limit)."""

    kind: PlantKind = "kinematic"

    def __post_init__(self) -> None:
        if self.kind not in PLANT_KINDS:
            raise ParameterError(
                "kind", f"must be one of {', '.join(PLANT_KINDS)} (got {self.kind!r})"
            )


def pack_parameters(
    robot: RobotParams,
    asymmetry: AsymmetryParams,
    ground: GroundParams,
    surface: SurfaceParams | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Pack the parameter objects into the float vector the kernels read (see dyn.P_*).

    The surface's random fields are drawn from ``seed``: same seed, same ground.
    """
    p = np.zeros(dyn.N_PARAMS)
    p[dyn.P_WHEELBASE] = robot.wheelbase
    p[dyn.P_REAR_DIST] = robot.rear_distance
    p[dyn.P_FRONT_DIST] = robot.front_distance
    p[dyn.P_TRACK] = robot.track
    p[dyn.P_CG_HEIGHT] = robot.cg_height
    p[dyn.P_MASS] = robot.mass
    p[dyn.P_INERTIA] = robot.inertia
    p[dyn.P_AXLE_INERTIA] = robot.rear_axle_inertia
    p[dyn.P_DRIVE_GAIN] = robot.drive_force_gain
    p[dyn.P_DRIVE_DAMPING] = robot.drive_force_damping
    p[dyn.P_ROLLING] = robot.rolling_resistance
    p[dyn.P_GRAVITY] = GRAVITY
    p[dyn.P_FRONT_STIFF] = robot.front_cornering_stiffness
    p[dyn.P_REAR_STIFF_L] = robot.rear_cornering_stiffness * asymmetry.rear_stiffness_left
    p[dyn.P_REAR_STIFF_R] = robot.rear_cornering_stiffness * asymmetry.rear_stiffness_right
    p[dyn.P_FRICTION] = ground.friction
    p[dyn.P_TORQUE_L] = asymmetry.drive_torque_left
    p[dyn.P_TORQUE_R] = asymmetry.drive_torque_right

    def nominal(value: float | None, default: float) -> float:
        return default if value is None else value

    p[dyn.P_TAU_L] = nominal(asymmetry.steer_time_constant_left, robot.steer_time_constant)
    p[dyn.P_TAU_R] = nominal(asymmetry.steer_time_constant_right, robot.steer_time_constant)
    p[dyn.P_GAIN_L] = nominal(asymmetry.steer_gain_left, robot.steer_gain)
    p[dyn.P_GAIN_R] = nominal(asymmetry.steer_gain_right, robot.steer_gain)
    p[dyn.P_MISALIGN] = math.radians(asymmetry.steer_misalignment_deg)
    p[dyn.P_MAX_STEER] = robot.max_steer
    p[dyn.P_MAX_STEER_CMD] = robot.max_steer_rate_command
    p[dyn.P_MAX_VOLTAGE] = robot.max_drive_voltage
    p[dyn.P_SLIP_SPEED] = SLIP_SPEED
    p[dyn.P_BLEND_LO] = ROUGHNESS_SPEED_LOW
    p[dyn.P_BLEND_HI] = ROUGHNESS_SPEED_HIGH
    p[dyn.P_BRANCH_EPS] = BRANCH_BLEND
    p[dyn.P_ROLLING_EPS] = ROLLING_SMOOTHING
    p[dyn.P_MOTOR_MASS] = robot.reflected_motor_mass
    surface = surface or SurfaceParams()
    p[dyn.P_ROUGH_LAT] = surface.lateral_per_friction * ground.friction
    p[dyn.P_ROUGH_YAW] = surface.yaw_per_friction * ground.friction
    rng = np.random.default_rng(seed)
    modes = np.empty((2 * dyn.N_MODES, 3))
    modes[:, :2] = rng.normal(0.0, 1.0 / surface.correlation_length, (2 * dyn.N_MODES, 2))
    modes[:, 2] = rng.uniform(0.0, 2 * math.pi, 2 * dyn.N_MODES)
    p[dyn.P_FIELD :] = modes.ravel()
    return p


def dead_time_split(dead_time: float, dt: float) -> tuple[int, float]:
    """(n, f) with dead_time = (n + f) dt, n whole, 0 <= f < 1; a dead time within 1e-9
    samples of a whole number is that number (f = 0), so 0.03 s is 3 samples of 0.01 s."""
    steps = dead_time / dt
    whole = round(steps)
    if abs(steps - whole) <= 1e-9:
        return int(whole), 0.0
    n = math.floor(steps)
    return int(n), float(steps - n)


def dead_time_steps(asymmetry: AsymmetryParams, dt: float) -> int:
    """The length in samples of the steering dead time's line of delayed commands:
    ceil(steer_dead_time / dt) (:func:`dead_time_split`: n, or n + 1 with a fraction)."""
    n, fraction = dead_time_split(asymmetry.steer_dead_time, dt)
    return n + 1 if fraction > 0.0 else n


def automatic_substeps(p: np.ndarray, plant_kind: str, dt: float) -> int:
    """RK4 sub-steps per control period so that |lambda| h <= 1 for the fastest mode.

    Fastest modes: the drive's mechanical pole CVx/(CFD m) (1000 /s for the paper's literal
    gains) and, on the slip plant, the lateral tire pole (C_f + C_rl + C_rr)/(m v) at the
    slip angles' speed floor, where it is fastest.
    """

    def per(a: float, b: float) -> float:  # a mass near zero: inf (refused by the caller)
        return float(a) / float(b) if b > 0 else math.inf

    rate = per(p[dyn.P_DRIVE_DAMPING], p[dyn.P_MASS] + p[dyn.P_MOTOR_MASS])
    if plant_kind == "dynamic":
        stiffness = p[dyn.P_FRONT_STIFF] + p[dyn.P_REAR_STIFF_L] + p[dyn.P_REAR_STIFF_R]
        rate = max(rate, per(stiffness, p[dyn.P_MASS] * p[dyn.P_SLIP_SPEED]))
    needed = rate * dt - 1e-9
    return max(1, math.ceil(needed)) if needed < 2**62 else 2**62


@njit(cache=True, error_model="numpy")
def step_batch(
    states: np.ndarray,
    commands: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
) -> np.ndarray:
    out = np.empty_like(states)
    for b in range(states.shape[0]):
        dyn.advance(states, commands, params, b, dynamic, n_delay, dt, substeps, out)
    return out


# A separate function, not a second compilation of step_batch: numba's on-disk cache keys
# on the Python function and signature, so a parallel twin would load the serial code.
@njit(cache=True, parallel=True, error_model="numpy")
def _step_batch_parallel(
    states: np.ndarray,
    commands: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
) -> np.ndarray:
    out = np.empty_like(states)
    for i in prange(states.shape[0]):
        b = np.int64(i)  # prange indices are unsigned; keep the kernel's index signed
        dyn.advance(states, commands, params, b, dynamic, n_delay, dt, substeps, out)
    return out


@njit(cache=True, error_model="numpy")
def _rollout_kernel(
    initial: np.ndarray,
    commands: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
) -> np.ndarray:
    n_steps = commands.shape[0]
    out = np.empty((n_steps + 1,) + initial.shape)
    out[0] = initial
    for k in range(n_steps):
        out[k + 1] = step_batch(out[k], commands[k], params, dynamic, n_delay, dt, substeps)
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def _rollout_parallel(
    initial: np.ndarray,
    commands: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
) -> np.ndarray:
    """:func:`_rollout_kernel` with threads over robots in one parallel region: each thread
    takes its robots through every step (no region, and no wait for every thread, per step)."""
    n_steps = commands.shape[0]
    out = np.empty((n_steps + 1,) + initial.shape)
    out[0] = initial
    for i in prange(initial.shape[0]):
        b = np.int64(i)  # prange indices are unsigned; keep the kernel's index signed
        for k in range(n_steps):
            dyn.advance(out[k], commands[k], params, b, dynamic, n_delay, dt, substeps, out[k + 1])
    return out


@dataclass(frozen=True)
class Plant:
    """A robot plant for a given physics fidelity and parameter set.

    Build with :meth:`Plant.create`. ``params`` is ``(1, N_PARAMS)`` for one parameter set
    shared by the batch, or ``(B, N_PARAMS)`` for one set per robot (see :meth:`stack`).
    """

    kind: PlantKind
    params: np.ndarray = field(repr=False)
    dt: float
    substeps: int
    delay_steps: int

    @classmethod
    def create(
        cls,
        robot: RobotParams,
        asymmetry: AsymmetryParams,
        ground: GroundParams,
        *,
        kind: PlantKind = "kinematic",
        dt: float = 0.01,
        substeps: int | None = None,
        surface: SurfaceParams | None = None,
        seed: int = 0,
    ) -> Plant:
        """Plant from parameter objects; ``substeps=None`` picks them from the stiffness."""
        if kind not in PLANT_KINDS:
            raise ValueError(f"plant kind must be one of {PLANT_KINDS} (got {kind!r})")
        if not dt > 0:
            raise ValueError(f"dt must be > 0 (got {dt})")
        p = pack_parameters(robot, asymmetry, ground, surface, seed)
        n = automatic_substeps(p, kind, dt) if substeps is None else int(substeps)
        if n < 1:
            raise ValueError(f"substeps must be >= 1 (got {substeps})")
        if n > MAX_SUBSTEPS:
            raise ParameterError(
                "substeps",
                f"would be {n:.3g} RK4 sub-steps per period of "
                f"{dt:g} s (at most {MAX_SUBSTEPS}): these parameters make the "
                "model too stiff to integrate (a mass near zero?)",
            )
        delay = dead_time_steps(asymmetry, dt)
        p[dyn.P_DEAD_FRACTION] = dead_time_split(asymmetry.steer_dead_time, dt)[1]
        p.flags.writeable = False
        return cls(kind=kind, params=p[None, :], dt=float(dt), substeps=n, delay_steps=delay)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the physical state columns (the dead-time line follows them)."""
        return dyn.DYNAMIC_STATES if self.kind == "dynamic" else dyn.KINEMATIC_STATES

    @property
    def dead_times(self) -> np.ndarray:
        """``(rows,)`` each parameter row's steering dead time [s]: (n + f) dt of a line of
        ``delay_steps`` samples (n + 1 of them when the fraction f > 0)."""
        f = self.params[:, dyn.P_DEAD_FRACTION]
        return self.dt * np.where(f > 0.0, self.delay_steps - 1 + f, self.delay_steps)

    @property
    def n_physical(self) -> int:
        return len(self.state_names)

    @property
    def n_states(self) -> int:
        """Width of the state array: physical states plus the steering dead-time line."""
        return self.n_physical + self.delay_steps

    def initial_state(
        self,
        batch: int = 1,
        *,
        x: float = 0.0,
        y: float = 0.0,
        psi: float = 0.0,
        v_x: float = 0.0,
        delta: float = 0.0,
        omega_delta: float = 0.0,
    ) -> np.ndarray:
        """``(batch, n_states)`` initial states; v_y and yaw rate start on their no-slip values."""
        s = np.zeros((batch, self.n_states))
        s[:, dyn.X], s[:, dyn.Y], s[:, dyn.PSI] = x, y, psi
        s[:, dyn.VX], s[:, dyn.DELTA], s[:, dyn.OMEGA] = v_x, delta, omega_delta
        if self.kind == "dynamic":
            p = self.params[0]
            t = math.tan(delta + p[dyn.P_MISALIGN])
            s[:, dyn.VY] = p[dyn.P_REAR_DIST] / p[dyn.P_WHEELBASE] * t * v_x
            s[:, dyn.YAW_RATE] = t * v_x / p[dyn.P_WHEELBASE]
        return s

    def step(self, states: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """States after one control period dt under zero-order-held commands.

        Args:
            states: ``(B, n_states)``.
            commands: ``(B, 2)``: u1 steering-rate command [rad/s], u2 drive voltage [V].
        Returns:
            ``(B, n_states)`` new array.
        """
        states, commands = self._check(states, commands[None])
        kernel = _step_batch_parallel if states.shape[0] >= PARALLEL_MIN_BATCH else step_batch
        return kernel(
            states,
            commands[0],
            self.params,
            self.kind == "dynamic",
            self.delay_steps,
            self.dt,
            self.substeps,
        )

    def rollout(self, initial: np.ndarray, commands: np.ndarray) -> np.ndarray:
        """Open-loop run: ``(K+1, B, n_states)`` states for ``(K, B, 2)`` commands."""
        initial, commands = self._check(initial, commands)
        kernel = _rollout_parallel if initial.shape[0] >= PARALLEL_MIN_BATCH else _rollout_kernel
        return kernel(
            initial,
            commands,
            self.params,
            self.kind == "dynamic",
            self.delay_steps,
            self.dt,
            self.substeps,
        )

    def stack(self, others: list[Plant]) -> Plant:
        """One plant with a parameter row per robot: ``[self, *others]`` in batch order."""
        for o in others:
            if (o.kind, o.dt, o.substeps, o.delay_steps) != (
                self.kind,
                self.dt,
                self.substeps,
                self.delay_steps,
            ):
                raise ValueError("stacked plants must share kind, dt, substeps and dead time")
        params = np.concatenate([self.params] + [o.params for o in others], axis=0)
        params.flags.writeable = False
        return Plant(
            kind=self.kind,
            params=params,
            dt=self.dt,
            substeps=self.substeps,
            delay_steps=self.delay_steps,
        )

    def _check(self, states: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        states = np.ascontiguousarray(states, dtype=np.float64)
        commands = np.ascontiguousarray(commands, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != self.n_states:
            raise ValueError(f"states must be (B, {self.n_states}), got {states.shape}")
        if commands.ndim != 3 or commands.shape[1:] != (states.shape[0], 2):
            raise ValueError(f"commands must be (K, {states.shape[0]}, 2), got {commands.shape}")
        if self.params.shape[0] not in (1, states.shape[0]):
            raise ValueError(
                f"plant has {self.params.shape[0]} parameter rows for {states.shape[0]} robots"
            )
        return states, commands


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"plant": _rollout_kernel}  # (its parallel twin compiles on first use)
