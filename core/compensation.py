"""Compensation in the closed loop: the residual network and the classical alternatives it is
measured against, all inside one compiled loop (no per-step Python or framework overhead).

Residual sources (``source``), each giving a per-period residual estimate mapped to command
corrections by :func:`ackermann.core.residual.residual_to_corrections`:
- ``network``: the trained residual network on this step's features (paper eq. 12);
- ``observer``: a causal disturbance observer, the residual measured over the last period
  (the state now minus the nominal model's prediction from the state before), low-pass
  filtered with time constant ``observer_time_constant``;
- ``oracle``: the exact one-step residual (the true plant stepped from the true state, minus
  the nominal model): what a perfect network would predict; a reference and a check (not an
  upper bound on tracking: a filtered observer can track better).
Integral action (``integral_gain`` > 0) is independent of the source: the tracking law's
acceleration demand gets k_i times the integral of the position error, integrated in the
robot's frame (PID on the feedback-linearized double integrator, stable for k_i < k_p k_d;
the body frame keeps a body-fixed bias where it belongs when the robot turns around), each
integral clamped to ``integral_limit``; it is off (held, not applied) while the reference
rests, where it would hold the robot off its resting point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import dynamics as dyn
from .controller import G_DT, track
from .params import _check
from .plant import Plant, _step_batch, automatic_substeps
from .residual import (
    Network,
    features_at,
    mlp_forward,
    nominal_step,
    residual_of,
    residual_to_corrections,
)

SOURCES = ("none", "network", "observer", "oracle")
# settings vector
(S_SOURCE, S_KI, S_ILIMIT, S_OBS_ALPHA, S_STEER_GAIN, S_DRIVE_GAIN, S_MAX_DSTEER, S_MAX_DU2,
 S_VMIN, S_FILTER_ALPHA) = range(10)  # fmt: skip
N_SETTINGS = 10


@dataclass(frozen=True)
class Compensation:
    """What corrects the tracking law's commands, and how strongly."""

    source: str = "none"  # none | network | observer | oracle
    integral_gain: float = 0.0  # k_i [1/s^3]; 0: no integral action
    integral_limit: float = 1.0  # [m s] clamp on each integral of the position error
    observer_time_constant: float = 3.0  # [s] low-pass of the disturbance observer
    steer_gain: float = 1.0  # share of the heading residual cancelled through the steering
    drive_gain: float = 1.0  # share of the speed residual cancelled through the drive
    max_steer_correction: float = 0.1  # [rad] bound on the wheel-angle correction
    max_voltage_correction: float = 3.0  # [V] bound on the drive-voltage correction
    min_speed: float = 0.1  # [m/s] floor under v_x where the heading map divides by it
    filter_time_constant: float = 3.0  # [s] low-pass on the network's / oracle's estimate

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            from .params import ParameterError

            raise ParameterError("source", f"must be one of {', '.join(SOURCES)} "
                                           f"(got {self.source!r})")  # fmt: skip
        _check(self, "integral_gain", 0.0, 10.0)
        for key in ("integral_limit", "observer_time_constant", "max_steer_correction",
                    "max_voltage_correction", "min_speed"):  # fmt: skip
            _check(self, key, 0.0, None, low_open=True)
        _check(self, "filter_time_constant", 0.0, 60.0)
        _check(self, "steer_gain", 0.0, 2.0)
        _check(self, "drive_gain", 0.0, 2.0)

    @property
    def active(self) -> bool:
        return self.source != "none" or self.integral_gain > 0

    def pack(self, dt: float) -> np.ndarray:
        s = np.zeros(N_SETTINGS)
        s[S_SOURCE] = SOURCES.index(self.source)
        s[S_KI], s[S_ILIMIT] = self.integral_gain, self.integral_limit
        s[S_OBS_ALPHA] = dt / (self.observer_time_constant + dt)
        s[S_STEER_GAIN], s[S_DRIVE_GAIN] = self.steer_gain, self.drive_gain
        s[S_MAX_DSTEER], s[S_MAX_DU2] = self.max_steer_correction, self.max_voltage_correction
        s[S_VMIN] = self.min_speed
        s[S_FILTER_ALPHA] = dt / (self.filter_time_constant + dt)
        return s


@njit(cache=True)
def _compensated_kernel(initial, refs, params, nominal, gains, dynamic, n_delay, dt, substeps,
                        nominal_substeps, settings, ids, layer_sizes, weights, relu, x_mean,
                        x_std, y_mean, y_std):  # fmt: skip
    n_steps = refs.shape[1] - 1
    batch = initial.shape[0]
    n = initial.shape[1]
    states = np.empty((n_steps + 1, batch, n))
    commands = np.zeros((n_steps, batch, 2))
    corrections = np.zeros((n_steps, batch, 2))
    estimates = np.zeros((n_steps, batch, 4))
    demand = np.empty((n_steps, batch))
    states[0] = initial
    source = int(settings[S_SOURCE])
    ki = settings[S_KI]
    ilimit = settings[S_ILIMIT]
    alpha = settings[S_OBS_ALPHA]
    integral = np.zeros((batch, 2))
    observed = np.zeros((batch, 4))
    filtered = np.zeros((batch, 4))
    beta_f = settings[S_FILTER_ALPHA]
    ref = np.empty(6)
    corrected = np.empty(n)
    feats = np.empty(ids.shape[0])
    width = max(layer_sizes.max(), 1) if layer_sizes.shape[0] > 0 else 1
    buf_a = np.empty(width)
    buf_b = np.empty(width)
    r = np.empty(4)
    nominal2 = nominal.reshape(1, -1)
    work_in = np.empty((1, 6))
    work_cmd = np.empty((1, 2))
    work_out = np.empty((1, 6))
    true_in = np.empty((1, n))
    true_cmd = np.empty((1, 2))
    true_out = np.empty((1, n))
    true_params = np.empty((1, params.shape[1]))
    for k in range(n_steps):
        for b in range(batch):
            state = states[k, b]
            u1_plain, u2_plain, d_plain = track(state, refs[b, k], nominal, gains)
            for i in range(6):
                ref[i] = refs[b, k, i]
            if ki > 0.0:
                # the integral lives in the robot's frame: a body-fixed bias (a steering
                # offset) stays put there while the robot turns around
                c = math.cos(state[dyn.PSI])
                s = math.sin(state[dyn.PSI])
                ex = ref[0] - state[dyn.X]
                ey = ref[1] - state[dyn.Y]
                if math.hypot(ref[2], ref[3]) > settings[S_VMIN]:  # off while it rests
                    integral[b, 0] += dt * (c * ex + s * ey)
                    integral[b, 1] += dt * (-s * ex + c * ey)
                    for i in range(2):
                        integral[b, i] = min(max(integral[b, i], -ilimit), ilimit)
                    ref[4] += ki * (c * integral[b, 0] - s * integral[b, 1])
                    ref[5] += ki * (s * integral[b, 0] + c * integral[b, 1])
                u1, u2, d = track(state, ref, nominal, gains)
            else:
                u1, u2, d = u1_plain, u2_plain, d_plain
            demand[k, b] = d
            for i in range(4):
                r[i] = 0.0
            if source == 1:  # network
                features_at(state, refs[b, k], u1_plain, u2_plain, commands, k, b, ids,
                            nominal, dynamic, feats)  # fmt: skip
                for i in range(ids.shape[0]):
                    buf_a[i] = (feats[i] - x_mean[i]) / x_std[i]
                out = mlp_forward(layer_sizes, weights, relu, buf_a, buf_b)
                for i in range(4):
                    r[i] = out[i] * y_std[i] + y_mean[i]
            elif source == 2:  # observer: last period's measured residual, filtered
                for i in range(4):
                    r[i] = observed[b, i]
            elif source == 3:  # oracle: the true plant's step minus the nominal one
                for i in range(n):
                    true_in[0, i] = state[i]
                true_cmd[0, 0] = u1
                true_cmd[0, 1] = u2
                pr = b if params.shape[0] > 1 else 0
                for i in range(params.shape[1]):
                    true_params[0, i] = params[pr, i]
                dyn.advance(true_in, true_cmd, true_params, 0, dynamic, n_delay, dt, substeps,
                            true_out)  # fmt: skip
                nominal_step(state, u1, u2, nominal2, nominal_substeps, dt, work_in,
                             work_cmd, work_out)  # fmt: skip
                residual_of(state, work_out[0], true_out[0], r)
            if source == 1 or source == 3:  # optional low-pass: the persistent part
                for i in range(4):
                    filtered[b, i] = dyn.flush(filtered[b, i] + beta_f * (r[i] - filtered[b, i]))
                    r[i] = filtered[b, i]
            du2 = 0.0
            if source > 0:
                d_delta, du2 = residual_to_corrections(
                    r[2], r[3], state, nominal, gains, settings[S_STEER_GAIN],
                    settings[S_DRIVE_GAIN], settings[S_MAX_DSTEER], settings[S_MAX_DU2],
                    settings[S_VMIN])  # fmt: skip
                for i in range(n):
                    corrected[i] = state[i]
                corrected[dyn.DELTA] = state[dyn.DELTA] - d_delta
                u1, u2, d = track(corrected, ref, nominal, gains)
                demand[k, b] = d
            max_cmd = nominal[dyn.P_MAX_STEER_CMD]
            u1 = min(max(u1, -max_cmd), max_cmd)
            u2 = min(max(u2 + du2, 0.0), nominal[dyn.P_MAX_VOLTAGE])
            commands[k, b, 0] = u1
            commands[k, b, 1] = u2
            corrections[k, b, 0] = u1 - u1_plain
            corrections[k, b, 1] = u2 - u2_plain
            for i in range(4):
                estimates[k, b, i] = r[i]
        states[k + 1] = _step_batch(states[k], commands[k], params, dynamic, n_delay, dt, substeps)
        if source == 2:
            for b in range(batch):
                nominal_step(states[k, b], commands[k, b, 0], commands[k, b, 1], nominal2,
                             nominal_substeps, dt, work_in, work_cmd, work_out)  # fmt: skip
                residual_of(states[k, b], work_out[0], states[k + 1, b], r)
                for i in range(4):
                    observed[b, i] = dyn.flush(observed[b, i] + alpha * (r[i] - observed[b, i]))
    return states, commands, corrections, estimates, demand


def nominal_substeps(nominal: np.ndarray, dt: float) -> int:
    return automatic_substeps(np.asarray(nominal), "kinematic", dt)


def run_compensated(plant: Plant, nominal: np.ndarray, gains: np.ndarray, initial: np.ndarray,
                    references: np.ndarray, compensation: Compensation,
                    network: Network | None = None):  # fmt: skip
    """Like :func:`ackermann.core.closed_loop.run_closed_loop`, with ``compensation``.

    Returns a ClosedLoopRun whose ``corrections`` are the applied commands minus the
    uncompensated law's, and ``estimates`` ``(K, B, 4)`` the residual estimates used.
    """
    from .closed_loop import ClosedLoopRun

    if compensation.source == "network" and network is None:
        raise ValueError("compensation source 'network' needs a network")
    initial = np.ascontiguousarray(initial, dtype=float)
    refs = np.ascontiguousarray(references, dtype=float)
    if refs.ndim != 3 or refs.shape[0] != initial.shape[0] or refs.shape[2] != 6:
        raise ValueError(f"references must be (B, K+1, 6) with B = {initial.shape[0]}, "
                         f"got {refs.shape}")  # fmt: skip
    nominal = np.ascontiguousarray(nominal, dtype=float)
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    net = network
    args = (
        (net.feature_ids, net.layer_sizes, net.weights, net.relu, net.x_mean, net.x_std,
         net.y_mean, net.y_std)
        if net is not None and compensation.source == "network"
        else (empty_i, empty_i, empty_f, False, empty_f, empty_f, np.zeros(4), np.ones(4))
    )  # fmt: skip
    if abs(gains[G_DT] - plant.dt) > 1e-12:
        raise ValueError(f"gains were packed for dt = {gains[G_DT]:g}, the plant steps "
                         f"{plant.dt:g}")  # fmt: skip
    states, commands, corrections, estimates, demand = _compensated_kernel(
        initial, refs, plant.params, nominal, gains, plant.kind == "dynamic", plant.delay_steps,
        plant.dt, plant.substeps, nominal_substeps(nominal, plant.dt),
        compensation.pack(plant.dt), *args)  # fmt: skip
    t = plant.dt * np.arange(states.shape[0])
    return ClosedLoopRun(t=t, states=states, commands=commands, corrections=corrections,
                         references=np.swapaxes(refs, 0, 1), steer_demand=demand,
                         state_names=plant.state_names, estimates=estimates)  # fmt: skip
