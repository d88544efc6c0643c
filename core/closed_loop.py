"""The closed loop: reference -> tracking law (+ compensation) -> plant, for a batch of robots.

One entry point, :func:`run_closed_loop`, and one compiled kernel. What the loop does is
chosen by the objects passed, not by the function called: a :class:`TrackingLaw` (nominal
model, gains, period), a :class:`~ackermann.core.compensation.Compensation` (none by default:
the plain loop *is* the compensated loop with nothing to compensate), a residual
:class:`~ackermann.core.residual.Network` for ``source="network"``, what to record, and an
optional Python per-step ``correction`` hook
``correction(k, states, references, commands) -> delta_commands`` (any user compensator).
Without a hook the whole loop runs in compiled code; with one, the same compiled control and
observer steps run one period at a time from Python and the hook's output is added to the
commands before the plant step.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import NamedTuple

import numpy as np
from numba import njit

from . import dynamics as dyn
from .compensation import (
    S_DRIVE_GAIN,
    S_FILTER_ALPHA,
    S_ILIMIT,
    S_KI,
    S_MAX_DSTEER,
    S_MAX_DU2,
    S_OBS_ALPHA,
    S_SOURCE,
    S_STEER_GAIN,
    S_VMIN,
    Compensation,
)
from .controller import TrackingLaw, within_traction
from .estimation import EstimatorSettings, estimate_state
from .estimation import pack as pack_estimator
from .measurement import SensorNoise, measure, measure_batch
from .plant import Plant
from .predictor import (
    PredictorArrays,
    PredictorSettings,
    predict,
    predictor_arrays,
    predicts,
)
from .residual import (
    ADAPTIVE_FIRST,
    ADAPTIVE_TIME_CONSTANTS,
    Network,
    NominalModel,
    features_at,
    mlp_forward,
    nominal_step,
    residual_of,
    residual_to_corrections,
    update_adaptive,
)
from .rollout import Trajectory
from .trackers import command, drive
from .trackers.gains import TRACKER_MEMORY

Correction = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
RECORDABLE = ("corrections", "steer_demand", "estimates", "state_estimates")
SLICE = 5000  # steps of one compiled call (Python sees Ctrl-C between calls)


class NetworkArrays(NamedTuple):
    """A residual network as the kernel reads it (:func:`network_arrays`; empty: none)."""

    feature_ids: np.ndarray  # (F,) int64
    layer_sizes: np.ndarray  # (L + 1,) int64
    weights: np.ndarray  # every layer's weights and biases, flat
    relu: bool  # ReLU (else tanh) hidden activations
    x_mean: np.ndarray  # (F,) feature scaling
    x_std: np.ndarray
    y_mean: np.ndarray  # (4,) output scaling
    y_std: np.ndarray


class LoopPlant(NamedTuple):
    """The true robots as the loop steps them."""

    params: np.ndarray  # (1 or B, N_PARAMS) packed parameters (one row: all robots)
    dynamic: bool  # the slip plant
    n_delay: int  # whole periods of steering dead time (the state's command line)
    dt: float  # [s] the control period
    substeps: int  # RK4 sub-steps of a period


class LoopLaw(NamedTuple):
    """The controller's side of the loop: what it measures, estimates, predicts and inverts."""

    nominal: np.ndarray  # (N_PARAMS,) the law's model, packed
    gains: np.ndarray  # the law's packed gains (controller.G_*)
    nominal_substeps: int  # RK4 sub-steps of the law's model over a period
    noise: np.ndarray  # (B, ...) each robot's measurement noise row (measurement.py)
    estimator: np.ndarray  # the state estimator's packed row (estimation.py)
    pred: PredictorArrays  # the dead-time predictor's rows, bank and scratch (predictor.py)


class LoopCompensation(NamedTuple):
    """What corrects the law's commands: the packed settings and the network's arrays."""

    settings: np.ndarray  # compensation.S_*
    net: NetworkArrays


class Memory(NamedTuple):
    """What the loop carries from step to step, per robot (:func:`memories`)."""

    integral: np.ndarray  # (B, 2) the position error's integrals (robot frame)
    observed: np.ndarray  # (B, 4) the disturbance observer's estimate
    filtered: np.ndarray  # (B, 4) the low-pass of the network's / oracle's estimate
    adaptive: np.ndarray  # (B, len(ADAPTIVE_TIME_CONSTANTS), 4) the adaptive features
    intended: np.ndarray  # (B,) the law's intended steering angle (NaN: not yet)
    last_estimate: np.ndarray  # (B, 6) the state estimator's last estimate
    tracker: np.ndarray  # (B, TRACKER_MEMORY) what the tracker keeps (its nearest path point)


class Record(NamedTuple):
    """The series the loop writes, each ``(K, B, ...)`` (zero-length: not recorded)."""

    commands: np.ndarray  # (K, B, 2) always
    corrections: np.ndarray  # (K, B, 2) what the compensation added
    estimates: np.ndarray  # (K, B, 4) the compensation's residual estimate
    demand: np.ndarray  # (K, B) the law's steering demand
    state_estimates: np.ndarray  # (K, B, 6) what the controller read


class Scratch(NamedTuple):
    """Scratch arrays of one control step (:func:`scratch`, allocated once per run)."""

    ref: np.ndarray  # (6,) the reference with integral action's push
    corrected: np.ndarray  # (n,) the state with the compensation's steering correction
    feats: np.ndarray  # (F,) the network's features
    buf_a: np.ndarray  # (width,) the network's layer buffers
    buf_b: np.ndarray
    residual: np.ndarray  # (4,) the residual estimate of this step
    work_in: np.ndarray  # (1, 6) the law's model's step
    work_cmd: np.ndarray  # (1, 2)
    work_out: np.ndarray  # (1, 6)
    true_in: np.ndarray  # (1, n) the true plant's step (the oracle)
    true_cmd: np.ndarray  # (1, 2)
    true_out: np.ndarray  # (1, n)
    true_params: np.ndarray  # (1, N_PARAMS)
    state: np.ndarray  # (n,) what the controller reads now
    after_meas: np.ndarray  # (n,) ... and after the step
    est_work: np.ndarray  # (3, 6) the estimator's scratch


@njit(cache=True, error_model="numpy")
def scratch(n: int, n_features: int, width: int, n_params: int) -> Scratch:
    """The :class:`Scratch` of one robot's loop."""
    return Scratch(
        np.empty(6),
        np.empty(n),
        np.empty(n_features),
        np.empty(width),
        np.empty(width),
        np.empty(4),
        np.empty((1, 6)),
        np.empty((1, 2)),
        np.empty((1, 6)),
        np.empty((1, n)),
        np.empty((1, 2)),
        np.empty((1, n)),
        np.empty((1, n_params)),
        np.empty(n),
        np.empty(n),
        np.empty((3, 6)),
    )


@njit(cache=True, error_model="numpy")
def memories(batch: int) -> Memory:
    """A fresh :class:`Memory` for ``batch`` robots."""
    return Memory(
        np.zeros((batch, 2)),
        np.zeros((batch, 4)),
        np.zeros((batch, 4)),
        np.zeros((batch, len(ADAPTIVE_TIME_CONSTANTS), 4)),
        np.full(batch, np.nan),
        np.zeros((batch, 6)),
        np.zeros((batch, TRACKER_MEMORY)),
    )


@njit(cache=True, error_model="numpy")
def track_ahead(
    state: np.ndarray,
    ref: np.ndarray,
    ahead: np.ndarray,
    ref_ahead: np.ndarray,
    predicting: bool,
    refs: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    memory: np.ndarray,
    intended: float,
    k: int,
) -> tuple[float, float, float]:
    """The tracker's (u1, u2, target angle) at step ``k``: with a dead-time predictor, the
    steering (u1, and the target it steers to) from the state and reference at the command's
    arrival, the drive (u2, undelayed) from those of now; without one,
    :func:`~ackermann.core.trackers.command` of now. ``refs``: the robot's whole reference
    (the path trackers' path); ``memory``: its tracker memory row; ``intended``: the flatness
    law's memory.

    The drive's call comes first, so that what the steering's call leaves in ``memory`` is
    what carries on: the path point found ahead (the search for it goes forward from the
    one found now) and MPPI's sequence, optimised from the predicted state (its drive call
    runs no optimisation: :func:`~ackermann.core.trackers.drive`)."""
    if not predicting:
        return command(state, ref, refs, nominal, gains, memory, intended, k)
    u2 = drive(state, ref, refs, nominal, gains, memory, intended, k)
    u1, _, d = command(ahead, ref_ahead, refs, nominal, gains, memory, intended, k)
    return u1, u2, d


@njit(cache=True, error_model="numpy")
def phases(
    p0: int,
    p1: int,
    states: np.ndarray,
    refs: np.ndarray,
    plant: LoopPlant,
    law: LoopLaw,
    compensation: LoopCompensation,
    memory: Memory,
    out: Record,
    work: Scratch,
) -> None:
    """Phases ``p0 .. p1-1`` of the loop, the one kernel of every run.

    Step k has two phases: 2k, control (the commands of every robot at step k into ``out``:
    commands, corrections, estimates, demand; a zero-length record is skipped), and 2k + 1,
    physics (the plant step to k + 1, then the disturbance observer's update). The compiled
    run calls all 2K phases at once; the hook path calls phase 0, then after the hook of each
    step k its physics and the next step's control (one call a step). ``memory`` holds the
    integrals and filters across calls (:func:`memories`).

    The controller (law, integral, observer, network) reads the state as measured with the
    noise of ``noise[b]`` (``measurement.py``; exact where it is zero), or the state
    estimator's estimate from it (``estimator``: its packed row, ``estimation.py``; then the
    observer measures its residual between estimates); the plant and the oracle's true step
    the true state. A dead-time predictor (``pred``, :mod:`ackermann.core.predictor`) gives
    the law's steering that state carried to the command's arrival (:func:`track_ahead`).
    """
    params, dynamic, n_delay, dt, substeps = (
        plant.params,
        plant.dynamic,
        plant.n_delay,
        plant.dt,
        plant.substeps,
    )
    nominal, gains, nominal_substeps = law.nominal, law.gains, law.nominal_substeps
    noise, estimator, pred = law.noise, law.estimator, law.pred
    settings, net = compensation.settings, compensation.net
    ids = net.feature_ids
    integral, observed, filtered = memory.integral, memory.observed, memory.filtered
    adaptive, intended, last_estimate = memory.adaptive, memory.intended, memory.last_estimate
    tracked = memory.tracker
    commands, corrections, estimates = out.commands, out.corrections, out.estimates
    demand, state_estimates = out.demand, out.state_estimates
    ref, corrected, feats, r = work.ref, work.corrected, work.feats, work.residual
    true_in, true_cmd, true_out = work.true_in, work.true_cmd, work.true_out
    true_params, state, after_meas = work.true_params, work.state, work.after_meas
    estimating = estimator[0] != 0.0
    uses_adaptive = False
    for i in range(ids.shape[0]):
        uses_adaptive = uses_adaptive or ids[i] >= ADAPTIVE_FIRST
    n = states.shape[2]
    source = int(settings[S_SOURCE])
    ki = settings[S_KI]
    ilimit = settings[S_ILIMIT]
    alpha = settings[S_OBS_ALPHA]
    beta_f = settings[S_FILTER_ALPHA]
    model = NominalModel(
        nominal.reshape(1, -1), nominal_substeps, dt, work.work_in, work.work_cmd, work.work_out
    )
    ahead, ref_ahead, corrected_ahead = pred[6][0], pred[6][1], pred[6][2]
    for p in range(p0, p1):
        k = p // 2
        if p % 2 == 0:  # control
            for b in range(states.shape[1]):
                measure(states[k, b], noise[b], k, state)
                estimate_state(
                    k,
                    estimator,
                    state,
                    last_estimate[b],
                    commands[k - 1, b],
                    observed[b],
                    source == 2,
                    alpha,
                    adaptive[b],
                    uses_adaptive,
                    model,
                    work.est_work,
                )
                if state_estimates.shape[0] > 0:
                    for i in range(6):
                        state_estimates[k, b, i] = state[i]
                # the dead-time predictor: the state and reference at the command's arrival
                # (held over it: the drive the law asks for now, which acts undelayed)
                drive = math.nan
                if predicts(pred, b):
                    drive = command(
                        state, refs[b, k], refs[b], nominal, gains, tracked[b], intended[b], k
                    )[1]
                predicting = predict(
                    state,
                    refs[b],
                    k,
                    commands,
                    b,
                    nominal,
                    dt,
                    nominal_substeps,
                    pred,
                    b,
                    dynamic,
                    drive,
                )
                u1_plain, u2_plain, d_plain = track_ahead(
                    state,
                    refs[b, k],
                    ahead,
                    ref_ahead,
                    predicting,
                    refs[b],
                    nominal,
                    gains,
                    tracked[b],
                    intended[b],
                    k,
                )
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
                        push_x = ki * (c * integral[b, 0] - s * integral[b, 1])
                        push_y = ki * (s * integral[b, 0] + c * integral[b, 1])
                        ref[4] += push_x
                        ref[5] += push_y
                        if predicting:  # the same push at the arrival's reference
                            ref_ahead[4] += push_x
                            ref_ahead[5] += push_y
                    u1, u2, d = track_ahead(
                        state,
                        ref,
                        ahead,
                        ref_ahead,
                        predicting,
                        refs[b],
                        nominal,
                        gains,
                        tracked[b],
                        intended[b],
                        k,
                    )
                else:
                    u1, u2, d = u1_plain, u2_plain, d_plain
                for i in range(4):
                    r[i] = 0.0
                if source == 1:  # network
                    features_at(
                        state,
                        refs[b, k],
                        u1_plain,
                        u2_plain,
                        commands,
                        k,
                        b,
                        ids,
                        nominal,
                        dynamic,
                        adaptive[b],
                        feats,
                    )
                    for i in range(ids.shape[0]):
                        work.buf_a[i] = (feats[i] - net.x_mean[i]) / net.x_std[i]
                    h = mlp_forward(net.layer_sizes, net.weights, net.relu, work.buf_a, work.buf_b)
                    for i in range(4):
                        r[i] = h[i] * net.y_std[i] + net.y_mean[i]
                elif source == 2:  # observer: last period's measured residual, filtered
                    for i in range(4):
                        r[i] = observed[b, i]
                elif source == 3:  # oracle: the true plant's step minus the nominal one,
                    for i in range(n):  # from the true state
                        true_in[0, i] = states[k, b, i]
                    true_cmd[0, dyn.STEER_CMD] = u1
                    true_cmd[0, dyn.DRIVE_CMD] = u2
                    pr = b if params.shape[0] > 1 else 0
                    for i in range(params.shape[1]):
                        true_params[0, i] = params[pr, i]
                    dyn.advance(
                        true_in, true_cmd, true_params, 0, dynamic, n_delay, dt, substeps, true_out
                    )
                    predicted = nominal_step(states[k, b], u1, u2, model)
                    residual_of(states[k, b], predicted, true_out[0], r)
                if source == 1 or source == 3:  # optional low-pass: the persistent part
                    for i in range(4):
                        f = filtered[b, i] + beta_f * (r[i] - filtered[b, i])
                        filtered[b, i] = dyn.flush(f)
                        r[i] = filtered[b, i]
                du2 = 0.0
                if source > 0:
                    d_delta, du2 = residual_to_corrections(
                        r[2],
                        r[3],
                        state,
                        nominal,
                        gains,
                        settings[S_STEER_GAIN],
                        settings[S_DRIVE_GAIN],
                        settings[S_MAX_DSTEER],
                        settings[S_MAX_DU2],
                        settings[S_VMIN],
                    )
                    for i in range(n):
                        corrected[i] = state[i]
                    corrected[dyn.DELTA] = state[dyn.DELTA] - d_delta
                    if predicting:
                        for i in range(n):
                            corrected_ahead[i] = ahead[i]
                        corrected_ahead[dyn.DELTA] = ahead[dyn.DELTA] - d_delta
                    u1, u2, d = track_ahead(
                        corrected,
                        ref,
                        corrected_ahead,
                        ref_ahead,
                        predicting,
                        refs[b],
                        nominal,
                        gains,
                        tracked[b],
                        intended[b],
                        k,
                    )
                max_cmd = nominal[dyn.P_MAX_STEER_CMD]
                u1 = min(max(u1, -max_cmd), max_cmd)
                if du2 != 0.0:  # the correction within the same adhesion as the law's voltage
                    vx = state[dyn.VX]
                    tan_d = math.tan(state[dyn.DELTA])
                    turning = vx * vx * abs(tan_d) / nominal[dyn.P_WHEELBASE]
                    u2 = within_traction(u2 + du2, vx, tan_d, turning, nominal, gains)
                u2 = min(max(u2, 0.0), nominal[dyn.P_MAX_VOLTAGE])
                commands[k, b, dyn.STEER_CMD] = u1
                commands[k, b, dyn.DRIVE_CMD] = u2
                intended[b] = d
                if demand.shape[0] > 0:
                    demand[k, b] = d
                if corrections.shape[0] > 0:
                    corrections[k, b, 0] = u1 - u1_plain
                    corrections[k, b, 1] = u2 - u2_plain
                if estimates.shape[0] > 0:
                    for i in range(4):
                        estimates[k, b, i] = r[i]
            continue
        # physics
        now, after = states[k], states[k + 1]  # the plant step, in place (no allocation)
        for b in range(states.shape[1]):
            dyn.advance(now, commands[k], params, b, dynamic, n_delay, dt, substeps, after)
        if (source == 2 or uses_adaptive) and not estimating:  # the residual measured over this
            # period, filtered (with an estimator: in estimate_state, between estimates)
            for b in range(states.shape[1]):
                measure(states[k, b], noise[b], k, state)
                measure(states[k + 1, b], noise[b], k + 1, after_meas)
                predicted = nominal_step(
                    state, commands[k, b, dyn.STEER_CMD], commands[k, b, dyn.DRIVE_CMD], model
                )
                residual_of(state, predicted, after_meas, r)
                if source == 2:  # the observer
                    for i in range(4):
                        observed[b, i] = dyn.flush(observed[b, i] + alpha * (r[i] - observed[b, i]))
                if uses_adaptive:
                    update_adaptive(adaptive[b], r, dt)


def network_arrays(compensation: Compensation, network: Network | None) -> NetworkArrays:
    if compensation.source == "network":
        if network is None:
            raise ValueError("compensation source 'network' needs a network")
        n = network
        return NetworkArrays(
            n.feature_ids, n.layer_sizes, n.weights, n.relu, n.x_mean, n.x_std, n.y_mean, n.y_std
        )
    empty_i, empty_f = np.zeros(0, dtype=np.int64), np.zeros(0)
    return NetworkArrays(
        empty_i, empty_i, empty_f, False, empty_f, empty_f, np.zeros(4), np.ones(4)
    )


def run_closed_loop(
    plant: Plant,
    law: TrackingLaw,
    initial: np.ndarray,
    references: np.ndarray,
    *,
    compensation: Compensation | None = None,
    network: Network | None = None,
    correction: Correction | None = None,
    record: Collection[str] = RECORDABLE,
    sensors: SensorNoise | None = None,
    seed: int = 0,
    robots: Collection[int] | None = None,
    predictor: PredictorSettings | None = None,
    estimator: EstimatorSettings | None = None,
) -> Trajectory:
    """Track ``references`` from ``initial`` with ``law`` on ``plant``.

    Args:
        plant: the true robot(s); its period must be the law's.
        law: the tracking law (nominal model, gains, period).
        initial: ``(B, n_states)`` initial states.
        references: ``(B, K+1, 6)`` x, y, dx, dy, ddx, ddy [m, m/s, m/s^2], one sample per
            state (K steps).
        compensation: what corrects the law's commands (default: nothing).
        network: the residual network, for ``compensation.source == "network"``.
        correction: a Python hook ``(k, states (B, n), references (B, 6), commands (B, 2))
            -> (B, 2)`` added to the commands each step (the loop then steps from Python).
        record: which optional series to keep, of ``RECORDABLE`` (states and commands are
            always kept); the others come back as None.
        sensors: the measurement noise of what the controller reads (default: none); the
            hook is given the measured states too.
        seed: the noise's seed.
        robots: each robot's index among that seed's noise streams (default 0 .. B-1).
        predictor: the law's dead-time predictor (default: none); ``known`` with
            ``dead_time=None`` predicts over each robot's own dead time (``plant.dead_times``).
        estimator: what turns the measurement into the state the controller reads (default:
            none, the measurement itself); its gains come from ``sensors``.

    Returns:
        A :class:`~ackermann.core.rollout.Trajectory` with ``references`` and the recorded
        series; ``estimates`` only with an active compensation, ``state_estimates`` only with
        an active estimator.
    """
    compensation = compensation or Compensation()
    unknown = set(record) - set(RECORDABLE)
    if unknown:
        raise ValueError(f"record: unknown series {sorted(unknown)}; choose from {RECORDABLE}")
    if abs(law.dt - plant.dt) > 1e-12:
        raise ValueError(f"the law was designed for dt = {law.dt:g}, the plant steps {plant.dt:g}")
    if law.slip and plant.kind != "dynamic":
        raise ValueError(
            "a law designed on the slip model reads the yaw rate: it needs the "
            f"dynamic plant, not the {plant.kind} one"
        )
    initial = np.ascontiguousarray(initial, dtype=float)
    refs = np.ascontiguousarray(references, dtype=float)
    if refs.ndim != 3 or refs.shape[0] != initial.shape[0] or refs.shape[2] != 6:
        raise ValueError(
            f"references must be (B, K+1, 6) with B = {initial.shape[0]}, got {refs.shape}"
        )
    if initial.ndim != 2 or initial.shape[1] != plant.n_states:
        raise ValueError(f"initial must be (B, {plant.n_states}), got {initial.shape}")
    if plant.params.shape[0] not in (1, initial.shape[0]):
        raise ValueError(
            f"the plant holds {plant.params.shape[0]} robots' parameters and "
            f"initial {initial.shape[0]} robots' states: give one plant or one "
            "per robot"
        )
    compensation.check_stable(law.gains.kp, law.gains.kd)
    net = network_arrays(compensation, network)
    n_steps, batch = refs.shape[1] - 1, initial.shape[0]
    states = np.empty((n_steps + 1, batch, plant.n_states))
    states[0] = initial

    def series(name: str, shape: tuple[int, ...]) -> np.ndarray:
        return np.zeros((n_steps if name in record else 0, batch, *shape))

    estimated = compensation.active
    filtering = estimator is not None and estimator.active
    out = Record(
        np.zeros((n_steps, batch, 2)),
        series("corrections", (2,)),
        series("estimates", (4,)) if estimated else np.zeros((0, batch, 4)),
        series("steer_demand", ()),
        series("state_estimates", (6,)) if filtering else np.zeros((0, batch, 6)),
    )
    memory = memories(batch)
    width = max(int(net.layer_sizes.max()), 1) if net.layer_sizes.shape[0] > 0 else 1
    work = scratch(plant.n_states, net.feature_ids.shape[0], width, plant.params.shape[1])
    settings = compensation.pack(plant.dt)
    sensors = sensors or SensorNoise()
    robot_ids = list(range(batch)) if robots is None else [int(r) for r in robots]
    if len(robot_ids) != batch:
        raise ValueError(f"robots: {len(robot_ids)} indices for a batch of {batch}")
    noise = sensors.rows(seed, robot_ids, gyro=plant.kind == "dynamic")
    predictor = predictor or PredictorSettings()
    dead_times = np.broadcast_to(plant.dead_times, (batch,))
    pred = predictor_arrays(
        np.vstack([predictor.pack(plant.dt, float(d)) for d in dead_times]), plant.n_states
    )
    estimator_row = pack_estimator(estimator, sensors, law.nominal, law.nominal_substeps, plant.dt)
    args = (
        LoopPlant(
            plant.params, plant.kind == "dynamic", plant.delay_steps, plant.dt, plant.substeps
        ),
        LoopLaw(law.nominal, law.packed_gains, law.nominal_substeps, noise, estimator_row, pred),
        LoopCompensation(settings, net),
        memory,
        out,
        work,
    )
    if correction is None:  # in slices, so that Ctrl-C is seen between them
        for p0 in range(0, 2 * n_steps, 2 * SLICE):
            phases(p0, min(p0 + 2 * SLICE, 2 * n_steps), states, refs, *args)
    else:
        commands, corrections = out.commands, out.corrections
        seen = np.empty_like(states[0])
        phases(0, min(1, 2 * n_steps), states, refs, *args)  # step 0's control
        for k in range(n_steps):
            measure_batch(states[k], noise, k, seen)  # what the controller reads
            delta = correction(k, seen.copy(), refs[:, k], commands[k].copy())
            commands[k] += delta
            if corrections.shape[0] > 0:
                corrections[k] += delta
            # this step's physics, and the next step's control (none after the last)
            phases(2 * k + 1, min(2 * k + 3, 2 * n_steps), states, refs, *args)
    kept = {
        name: (series_ if name in record else None)
        for series_, name in ((out.corrections, "corrections"), (out.demand, "steer_demand"))
    }
    return Trajectory(
        t=plant.dt * np.arange(n_steps + 1),
        states=states,
        commands=out.commands,
        state_names=plant.state_names,
        references=np.swapaxes(refs, 0, 1),
        estimates=out.estimates if estimated and "estimates" in record else None,
        state_estimates=(
            out.state_estimates if filtering and "state_estimates" in record else None
        ),
        **kept,
    )


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"closed loop": phases}
