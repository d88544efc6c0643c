"""``scenario=identification``: a command sequence that pins every parameter of the model.

A cycle, repeated to fill ``sim.duration``, of one part per drive voltage in
``drive_voltages`` (each a speed: about 0.12 m/s a volt on the derived robot), each:

1. ``settle_time`` straight ahead: the speed settles, but for the dither's ripple below (the
   drive);
2. a steering step to the left and back, then to the right and back, for each angle of
   ``step_angles_deg``, each held ``hold_time``: the steering ramps at ``steer_rate`` in both
   directions (each branch's gain, from the angle reached, and lag, from the ramp's start and
   end), the commands' timing (the dead time), and the yaw rate while turning at the held
   angle (the misalignment, from the turn to the left against the turn to the right);
3. a chirp: the steering angle swept through ``chirp_amplitude_deg`` from
   ``chirp_start_hz`` to ``chirp_end_hz`` over ``chirp_time`` (the lags at rising frequency
   and, on the slip plant, the tires' lateral response).

Throughout, the drive voltage alternates ``drive_dither_volts`` above and below the part's,
each level held ``drive_dither_hold``: the speed's response to each small step (about 40 ms on
the derived robot) shows the drive's strength, the total of the torque shares, which the big
steps between the parts hide (they drive the wheels into their adhesion limit, and a settled
speed hardly depends on it). The default +-0.3 V keeps each wheel under its adhesion on the
default ground (mu 0.8); on a slippery floor a smaller dither does the same.

The steering is commanded as a rate (u1): open loop, a gain that differs between directions
would walk the angle into its stop step by step. So the sequence is an angle reference, and
u1 its rate plus ``angle_gain`` times the measured angle's error (a proportional loop on the
servo's sensor, as a real robot's steering loop sends it); the log records the u1 sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from ackermann.core import dynamics as dyn
from ackermann.core.measurement import measure
from ackermann.core.params import ParameterError, RobotParams, check_range
from ackermann.core.plant import Plant
from ackermann.core.rollout import Trajectory

# the angle loop's gain times the steering's delay (dead time + lag + a period) at most this:
# the loop k/s with a delay L keeps a phase margin of pi/2 - k L, about 33 deg at 1 (the
# attribution study's slowest robot, 0.08 s dead time and 0.1 s lag, takes the default 5 /s)
LOOP_MARGIN = 1.0


@dataclass(frozen=True)
class Excitation:
    """Settings of the excitation (the ``scenario`` keys of ``scenario=identification``)."""

    name: ClassVar[str] = "identification"

    drive_voltages: tuple[float, ...] = (3.0, 6.0, 9.0)  # u2 [V] of the parts (~0.35-1.07 m/s)
    settle_time: float = 1.0  # [s] straight at the start of each part
    step_angles_deg: tuple[float, ...] = (5.0, 12.0)  # [deg] steps left and right, each part
    steer_rate: float = 4.0  # [rad/s] the steps' ramp rate (<= robot.max_steer_rate_command)
    hold_time: float = 0.8  # [s] each step's hold, out and back
    chirp_amplitude_deg: float = 8.0  # [deg]
    chirp_start_hz: float = 0.2  # [Hz]
    chirp_end_hz: float = 2.0  # [Hz]
    chirp_time: float = 6.0  # [s]
    angle_gain: float = 5.0  # [1/s] u1 = reference rate + angle_gain (reference - measured)
    drive_dither_volts: float = 0.3  # [V] u2 alternates this above and below the part's
    drive_dither_hold: float = 0.1  # [s] each level of the dither

    def __post_init__(self) -> None:
        if not self.drive_voltages:
            raise ParameterError("drive_voltages", "must list at least one voltage")
        for v in self.drive_voltages:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v <= 100:
                raise ParameterError("drive_voltages", f"must be in (0, 100] V (got {v!r})")
        for a in self.step_angles_deg:
            if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0 < a <= 60:
                raise ParameterError("step_angles_deg", f"must be in (0, 60] deg (got {a!r})")
        check_range(self, "settle_time", 0.0, 600.0)
        check_range(self, "steer_rate", 0.0, 100.0, low_open=True)
        check_range(self, "hold_time", 0.0, 600.0, low_open=True)
        check_range(self, "chirp_amplitude_deg", 0.0, 60.0)
        check_range(self, "chirp_start_hz", 0.0, 50.0, low_open=True)
        check_range(self, "chirp_end_hz", 0.0, 50.0, low_open=True)
        check_range(self, "chirp_time", 0.0, 600.0)
        check_range(self, "angle_gain", 0.0, 50.0)
        check_range(self, "drive_dither_volts", 0.0, 10.0)
        check_range(self, "drive_dither_hold", 0.0, 60.0, low_open=True)
        if self.chirp_end_hz < self.chirp_start_hz:
            raise ParameterError(
                "chirp_end_hz",
                f"must be >= chirp_start_hz ({self.chirp_start_hz:g}); got {self.chirp_end_hz:g}",
            )
        if not self.step_angles_deg and self.chirp_amplitude_deg == 0:
            raise ParameterError(
                "step_angles_deg", "and chirp_amplitude_deg leave nothing that steers"
            )

    @property
    def part_time(self) -> float:
        """[s] one drive voltage's part (the steps' ramps at their own lengths)."""
        ramps = sum(4 * math.radians(a) / self.steer_rate for a in self.step_angles_deg)
        return (
            self.settle_time
            + 4 * self.hold_time * len(self.step_angles_deg)
            + ramps
            + self.chirp_time
        )

    @property
    def cycle_time(self) -> float:
        """[s] one pass through every drive voltage."""
        return self.part_time * len(self.drive_voltages)

    def check(self, robot: RobotParams, duration: float, dt: float, delay: float = 0.0) -> None:
        """ParameterError (its key) for a sequence beyond the robot's limits, an angle loop
        that would oscillate (``delay``: the robot's steering dead time plus its slowest lag
        [s]), or a run that holds less than one cycle."""
        lag = delay + dt  # the loop reads the angle a period late
        if self.angle_gain * lag > LOOP_MARGIN:
            raise ParameterError(
                "angle_gain",
                f"({self.angle_gain:g} /s) with this robot's steering delay ({lag:.3g} s: dead "
                f"time, lag and a period) would make the angle loop oscillate; at most "
                f"{LOOP_MARGIN / lag:.3g} /s",
            )
        if self.steer_rate > robot.max_steer_rate_command:
            raise ParameterError(
                "steer_rate",
                f"must be <= robot.max_steer_rate_command ({robot.max_steer_rate_command:g} "
                f"rad/s); got {self.steer_rate:g}",
            )
        widest = max([*self.step_angles_deg, self.chirp_amplitude_deg])
        if widest >= robot.max_steer_deg:
            raise ParameterError(
                "step_angles_deg",
                f"and chirp_amplitude_deg must stay below robot.max_steer_deg "
                f"({robot.max_steer_deg:g}) so that the angle loop keeps off the stops; got "
                f"{widest:g}",
            )
        chirp_rate = 2 * math.pi * self.chirp_end_hz * math.radians(self.chirp_amplitude_deg)
        if chirp_rate > robot.max_steer_rate_command:
            raise ParameterError(
                "chirp_end_hz",
                f"with chirp_amplitude_deg asks a steering rate of {chirp_rate:.3g} rad/s, "
                f"above robot.max_steer_rate_command ({robot.max_steer_rate_command:g}); "
                "lower either",
            )
        top, low = max(self.drive_voltages), min(self.drive_voltages)
        dither = self.drive_dither_volts
        if top + dither > robot.max_drive_voltage:
            raise ParameterError(
                "drive_voltages",
                f"plus drive_dither_volts must stay <= robot.max_drive_voltage "
                f"({robot.max_drive_voltage:g} V); got {top:g} + {dither:g} V",
            )
        if low - dither <= 0:
            raise ParameterError(
                "drive_dither_volts",
                f"({dither:g} V) must stay below the slowest of drive_voltages ({low:g} V) so "
                "that the drive keeps forward",
            )
        if dither > 0 and self.drive_dither_hold < 2 * dt - 1e-12:
            raise ParameterError(
                "drive_dither_hold",
                f"({self.drive_dither_hold:g} s) must hold each level at least two periods "
                f"of sim.dt ({2 * dt:g} s)",
            )
        if duration + 1e-9 < self.cycle_time:
            raise ParameterError(
                "duration",
                f"({duration:g} s) must hold one cycle of the excitation: at least "
                f"{self.cycle_time:.3g} s",
            )
        if dt > 0.1 * min(self.hold_time, 1.0 / self.chirp_end_hz):
            raise ParameterError(
                "dt", f"({dt:g} s) is too coarse for the excitation's holds and chirp"
            )

    def reference(self, n_steps: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(angle (K+1,), rate (K,), u2 (K,))``: the steering-angle reference [rad], its
        rate over each period [rad/s] and the drive voltage [V], the cycle repeated."""
        t = dt * np.arange(n_steps + 1)
        phase = np.mod(t, self.cycle_time)
        part = np.minimum((phase // self.part_time).astype(int), len(self.drive_voltages) - 1)
        local = phase - part * self.part_time
        angle = np.zeros_like(t)
        clock = self.settle_time
        for a in np.radians(self.step_angles_deg):
            ramp = a / self.steer_rate
            for sign in (1.0, -1.0):
                out = np.clip((local - clock) / ramp, 0.0, 1.0)
                clock += ramp + self.hold_time
                back = np.clip((local - clock) / ramp, 0.0, 1.0)
                clock += ramp + self.hold_time
                angle += sign * a * (out - back)
        s = local - clock
        inside = (s >= 0) & (s < self.chirp_time)
        f0, f1, span = self.chirp_start_hz, self.chirp_end_hz, max(self.chirp_time, 1e-12)
        cycles = f0 * s + 0.5 * (f1 - f0) * s**2 / span
        window = np.sin(math.pi * np.clip(s / span, 0.0, 1.0)) ** 2  # starts and ends at rest
        chirp = math.radians(self.chirp_amplitude_deg) * window * np.sin(2 * math.pi * cycles)
        angle += np.where(inside, chirp, 0.0)
        volts = np.asarray(self.drive_voltages, dtype=float)[part]
        # the dither's level over each period, from the period's start (1e-9: a hold of a
        # whole number of periods switches on the period, not one late from rounding)
        level = np.floor(t / self.drive_dither_hold + 1e-9) % 2
        volts = volts + self.drive_dither_volts * (1.0 - 2.0 * level)
        return angle, np.diff(angle) / dt, volts[:-1]


@njit(cache=True, error_model="numpy")
def _excite(
    initial: np.ndarray,
    angle: np.ndarray,
    rate: np.ndarray,
    volts: np.ndarray,
    params: np.ndarray,
    dynamic: bool,
    n_delay: int,
    dt: float,
    substeps: int,
    noise: np.ndarray,
    gain: float,
    limit: float,
    states: np.ndarray,
    measured: np.ndarray,
    commands: np.ndarray,
) -> None:
    states[0, 0] = initial[0]
    cmd = np.zeros((1, 2))
    for k in range(rate.shape[0]):
        measure(states[k, 0], noise, k, measured[k, 0])
        u1 = rate[k] + gain * (angle[k] - measured[k, 0, dyn.DELTA])
        cmd[0, 0] = min(max(u1, -limit), limit)
        cmd[0, 1] = volts[k]
        commands[k, 0, 0] = cmd[0, 0]
        commands[k, 0, 1] = cmd[0, 1]
        dyn.advance(states[k], cmd, params, 0, dynamic, n_delay, dt, substeps, states[k + 1])
    last = rate.shape[0]
    measure(states[last, 0], noise, last, measured[last, 0])


@dataclass(frozen=True)
class ExcitationResult:
    """The excitation as run: the true ``run`` and what the sensors ``measured`` of it
    (``(K+1, 1, n_states)``, the true state where ``sensors=ideal``), and the reference angle."""

    excitation: Excitation
    run: Trajectory
    measured: np.ndarray
    reference: np.ndarray


def run_excitation(
    excitation: Excitation,
    plant: Plant,
    robot: RobotParams,
    *,
    duration: float,
    initial: np.ndarray,
    noise: np.ndarray,
) -> ExcitationResult:
    """Run the excitation on ``plant`` (one robot) from the ``(1, n)`` ``initial`` state, the
    angle loop reading the state through the sensor ``noise`` row
    (:meth:`ackermann.core.measurement.SensorNoise.pack`)."""
    excitation.check(robot, duration, plant.dt)
    n_steps = int(round(duration / plant.dt))
    angle, rate, volts = excitation.reference(n_steps, plant.dt)
    states = np.zeros((n_steps + 1, 1, plant.n_states))
    measured = np.zeros_like(states)
    commands = np.zeros((n_steps, 1, 2))
    _excite(
        np.ascontiguousarray(initial, dtype=float).reshape(1, -1),
        angle,
        rate,
        volts,
        plant.params,
        plant.kind == "dynamic",
        plant.delay_steps,
        plant.dt,
        plant.substeps,
        np.ascontiguousarray(noise, dtype=float),
        excitation.angle_gain,
        robot.max_steer_rate_command,
        states,
        measured,
        commands,
    )
    run = Trajectory(
        t=plant.dt * np.arange(n_steps + 1),
        states=states,
        commands=commands,
        state_names=plant.state_names,
    )
    return ExcitationResult(excitation=excitation, run=run, measured=measured, reference=angle)


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"excitation": _excite}
