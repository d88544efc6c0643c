"""The residual model of the paper's section 2.3.2 (eq. 12): features, targets, the map to
command corrections, and the network's forward pass in compiled code.

Target (the paper leaves it open; docs/residual.md gives the reasons): the one-step residual
between the true plant and the nominal (symmetric, no-slip) model's prediction from the same
state under the same command,

    r_k = x_{k+1} - f_nom(x_k, u_k)   for (x, y, psi, v_x),

with the position part turned into the robot's frame at step k (``d_long``, ``d_lat``): a
steering offset then gives a constant ``d_psi`` and ``d_lat`` whatever the heading, where the
world-frame residual would rotate with psi.

Map to commands (derived from the nominal model, tested to cancel an injected bias):
- heading: the nominal yaw rate is psi' = v_x tan(delta) / l, so a heading residual r_psi per
  period is cancelled by a wheel-angle change d_delta = -r_psi l cos^2(delta) / (v_x dt)
  (a steering offset m gives d_delta = -m). The tracking law then runs on its estimate of
  the true wheel angle, delta - d_delta, in place of the servo angle: its steering loop
  u1 = k_steer (delta_des - delta) gains k_steer d_delta and settles the wheels on delta_des,
  and its sideslip (hence CG velocity) estimate is the corrected one; adding k_steer d_delta
  to u1 alone would leave the law's velocity feedback biased by the offset;
- speed: the nominal drive gains v_x' dt = F dt / (M zoh) over one period, so a speed residual
  r_vx is cancelled by dF = -M zoh r_vx / dt, du2 = dF / Cu2 (zoh: the drive-lag factor of
  the tracking law, controller.py).
The position residuals are predicted and reported but not mapped: over one period they are
the integrals of the heading and speed residuals, with no actuator path of their own.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np
from numba import njit

from . import dynamics as dyn
from .controller import G_DT

MAX_LAG = 10  # longest command history a feature can ask for [samples]
PAPER_FEATURES = (
    "x_ref",
    "y_ref",
    "dx_ref",
    "dy_ref",
    "ddx_ref",
    "ddy_ref",
    "e_x",
    "e_y",
    "de_x",
    "de_y",
    "psi",
    "v_x",
    "delta",
)
_EXTRA = ("u1", "u2", "omega_delta", "sin_psi", "cos_psi", "v_y", "yaw_rate")
TARGETS = ("d_long", "d_lat", "d_psi", "d_vx")
TARGET_UNITS = ("m", "m", "rad", "m/s")
# the adaptive features: the one-step residual measured over each past period (as the
# disturbance observer measures it), through first-order low-passes of these time constants
ADAPTIVE_TIME_CONSTANTS = (3.0, 1.0, 0.3)  # [s]
_TAGS = ("3s", "1s", "300ms")
ADAPTIVE_FEATURES = tuple(f"{t}_lp{tag}" for tag in _TAGS for t in TARGETS)
FEATURES = (
    PAPER_FEATURES
    + _EXTRA
    + tuple(f"u1_lag{i}" for i in range(1, MAX_LAG + 1))
    + tuple(f"u2_lag{i}" for i in range(1, MAX_LAG + 1))
    + ADAPTIVE_FEATURES
)
FEATURE_IDS = {name: i for i, name in enumerate(FEATURES)}
_LAG1 = FEATURE_IDS["u1_lag1"]
_LAG2 = FEATURE_IDS["u2_lag1"]
ADAPTIVE_FIRST = FEATURE_IDS[ADAPTIVE_FEATURES[0]]
_TAUS = np.array(ADAPTIVE_TIME_CONSTANTS)
FEATURE_SETS = {
    "paper": PAPER_FEATURES,
    # the commands and the steering commands still in the servo's dead-time line
    "extended": PAPER_FEATURES
    + ("u1", "u2", "omega_delta")
    + tuple(f"u1_lag{i}" for i in range(1, 7))
    + ("u2_lag1",),
}
# extended + the measured residual, low-passed: what lets one network tell robots apart
FEATURE_SETS["adaptive"] = FEATURE_SETS["extended"] + ADAPTIVE_FEATURES


def feature_names(spec: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """A named feature set (``paper``, ``extended``) or a list of feature names."""
    if isinstance(spec, str):
        if spec not in FEATURE_SETS:
            raise ValueError(
                f"must be one of {', '.join(FEATURE_SETS)} or a list of feature "
                f"names (got {spec!r})"
            )
        return FEATURE_SETS[spec]
    names = tuple(str(n) for n in spec)
    unknown = [n for n in names if n not in FEATURE_IDS]
    if unknown or not names:
        raise ValueError(
            f"unknown feature {unknown[0] if unknown else '(empty list)'!r}; "
            f"known: {', '.join(FEATURES[:20])}, u1_lag1..{MAX_LAG}, "
            f"u2_lag1..{MAX_LAG}, {', '.join(ADAPTIVE_FEATURES)}"
        )
    if len(set(names)) != len(names):
        raise ValueError(f"features repeat a name: {list(names)}")
    return names


def feature_set_name(names: tuple[str, ...]) -> str | None:
    """``paper`` / ``extended`` when ``names`` is exactly that set, else None."""
    return next((k for k, v in FEATURE_SETS.items() if tuple(v) == tuple(names)), None)


def feature_ids(names: tuple[str, ...]) -> np.ndarray:
    return np.array([FEATURE_IDS[n] for n in names], dtype=np.int64)


@njit(cache=True, error_model="numpy")
def update_adaptive(memory: np.ndarray, r: np.ndarray, dt: float) -> None:
    """One period of the adaptive features' low-passes ``memory`` ``(3, 4)`` on the residual
    ``r`` measured over it."""
    for j in range(memory.shape[0]):
        alpha = dt / (_TAUS[j] + dt)
        for i in range(4):
            memory[j, i] = dyn.flush(memory[j, i] + alpha * (r[i] - memory[j, i]))


@njit(cache=True, error_model="numpy")
def features_at(
    state: np.ndarray,
    ref: np.ndarray,
    u1: float,
    u2: float,
    commands: np.ndarray,
    k: int,
    b: int,
    ids: np.ndarray,
    nominal: np.ndarray,
    dynamic: bool,
    adaptive: np.ndarray,
    out: np.ndarray,
) -> None:
    """Features of robot ``b`` at step ``k`` into ``out``.

    ``state``: what the controller measures. ``u1, u2``: the tracking law's commands at this
    step; ``commands[k - j, b]`` the commands applied j steps back (zero before the start).
    Errors are the tracking law's own: the reference minus the CG position and the nominal CG
    velocity (controller.py). ``adaptive`` ``(3, 4)``: the low-passed measured residuals up to
    the period that ended at step k (:func:`update_adaptive`).
    """
    cl = nominal[dyn.P_REAR_DIST] / nominal[dyn.P_WHEELBASE]
    psi = state[dyn.PSI]
    vx = state[dyn.VX]
    beta = math.atan(cl * math.tan(state[dyn.DELTA]))
    speed = vx / math.cos(beta)
    for j in range(ids.shape[0]):
        f = ids[j]
        if f >= ADAPTIVE_FIRST:
            v = adaptive[(f - ADAPTIVE_FIRST) // 4, (f - ADAPTIVE_FIRST) % 4]
        elif f < 6:
            v = ref[f]
        elif f == 6:
            v = ref[0] - state[dyn.X]
        elif f == 7:
            v = ref[1] - state[dyn.Y]
        elif f == 8:
            v = ref[2] - speed * math.cos(psi + beta)
        elif f == 9:
            v = ref[3] - speed * math.sin(psi + beta)
        elif f == 10:
            v = psi
        elif f == 11:
            v = vx
        elif f == 12:
            v = state[dyn.DELTA]
        elif f == 13:
            v = u1
        elif f == 14:
            v = u2
        elif f == 15:
            v = state[dyn.OMEGA]
        elif f == 16:
            v = math.sin(psi)
        elif f == 17:
            v = math.cos(psi)
        elif f == 18:
            v = state[dyn.VY] if dynamic else 0.0
        elif f == 19:
            v = (
                state[dyn.YAW_RATE]
                if dynamic
                else vx * math.tan(state[dyn.DELTA]) / (nominal[dyn.P_WHEELBASE])
            )
        elif f < _LAG2:
            lag = f - _LAG1 + 1
            v = commands[k - lag, b, dyn.STEER_CMD] if k - lag >= 0 else 0.0
        else:
            lag = f - _LAG2 + 1
            v = commands[k - lag, b, dyn.DRIVE_CMD] if k - lag >= 0 else 0.0
        out[j] = v


class NominalModel(NamedTuple):
    """The law's model as :func:`nominal_step` steps it one period, with its scratch."""

    params: np.ndarray  # (1, N_PARAMS) its packed parameters
    substeps: int  # RK4 sub-steps of the period
    dt: float  # [s] the period
    work_in: np.ndarray  # (1, 6)
    work_cmd: np.ndarray  # (1, 2)
    work_out: np.ndarray  # (1, 6) where the step lands


def nominal_model(nominal: np.ndarray, substeps: int, dt: float) -> NominalModel:
    """A :class:`NominalModel` of packed parameters ``nominal`` with scratch of its own."""
    params = np.ascontiguousarray(nominal, dtype=float).reshape(1, -1)
    return NominalModel(
        params, int(substeps), float(dt), np.empty((1, 6)), np.empty((1, 2)), np.empty((1, 6))
    )


@njit(cache=True, error_model="numpy")
def nominal_step(state: np.ndarray, u1: float, u2: float, model: NominalModel) -> np.ndarray:
    """The law's model's (kinematic, no dead time; the symmetric robot unless the law is on
    the robot's own model) state one period on from the first six components of ``state``
    under (u1, u2): ``model.work_out[0]``, returned."""
    for i in range(6):
        model.work_in[0, i] = state[i]
    model.work_cmd[0, dyn.STEER_CMD] = u1
    model.work_cmd[0, dyn.DRIVE_CMD] = u2
    dyn.advance(
        model.work_in,
        model.work_cmd,
        model.params,
        0,
        False,
        0,
        model.dt,
        model.substeps,
        model.work_out,
    )
    return model.work_out[0]


@njit(cache=True, error_model="numpy")
def residual_of(
    state: np.ndarray, predicted: np.ndarray, actual: np.ndarray, out: np.ndarray
) -> None:
    """Residual (d_long, d_lat, d_psi, d_vx) of ``actual`` over ``predicted`` [next states],
    the position part in the robot's frame at ``state``."""
    c = math.cos(state[dyn.PSI])
    s = math.sin(state[dyn.PSI])
    dx = actual[dyn.X] - predicted[dyn.X]
    dy = actual[dyn.Y] - predicted[dyn.Y]
    out[0] = c * dx + s * dy
    out[1] = -s * dx + c * dy
    out[2] = actual[dyn.PSI] - predicted[dyn.PSI]
    out[3] = actual[dyn.VX] - predicted[dyn.VX]


@njit(cache=True, error_model="numpy")
def residual_to_corrections(
    r_psi: float,
    r_vx: float,
    state: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    steer_gain: float,
    drive_gain: float,
    max_dsteer: float,
    max_du2: float,
    v_min: float,
) -> tuple[float, float]:
    """(d_delta [rad], du2 [V]) that cancel a heading residual r_psi [rad] and a speed
    residual r_vx [m/s] per control period, through the nominal model (module docstring).

    d_delta is the wheel-angle correction: the tracking law then runs on the servo angle
    shifted by -d_delta (its estimate of the true wheel angle), so its steering command
    gains k_steer d_delta and its sideslip estimate is the corrected one."""
    dt = gains[G_DT]
    l = nominal[dyn.P_WHEELBASE]
    vx = max(state[dyn.VX], v_min)
    delta = state[dyn.DELTA]
    c = math.cos(delta)
    d_delta = -steer_gain * r_psi * l * c * c / (vx * dt)
    d_delta = min(max(d_delta, -max_dsteer), max_dsteer)
    mass = dyn.mass_at(math.tan(delta), nominal)
    ratio = dt * nominal[dyn.P_DRIVE_DAMPING] / mass
    zoh = ratio / -math.expm1(-ratio) if ratio > 1e-9 else 1.0
    du2 = -drive_gain * mass * zoh * r_vx / (dt * nominal[dyn.P_DRIVE_GAIN])
    du2 = min(max(du2, -max_du2), max_du2)
    return d_delta, du2


@njit(cache=True, error_model="numpy")
def mlp_forward(
    layer_sizes: np.ndarray, weights: np.ndarray, relu: bool, buf_a: np.ndarray, buf_b: np.ndarray
) -> np.ndarray:
    """A dense network on the input in ``buf_a[:layer_sizes[0]]``; returns the buffer that
    holds the output. ``weights``: per layer W (out x in, row-major) then b, flattened;
    tanh (or ReLU) on hidden layers, linear output."""
    n_layers = layer_sizes.shape[0] - 1
    off = 0
    src = buf_a
    dst = buf_b
    for li in range(n_layers):
        n_in = layer_sizes[li]
        n_out = layer_sizes[li + 1]
        bias = off + n_out * n_in
        for o in range(n_out):
            acc = weights[bias + o]
            row = off + o * n_in
            for i in range(n_in):
                acc += weights[row + i] * src[i]
            if li < n_layers - 1:
                acc = max(acc, 0.0) if relu else math.tanh(acc)
            dst[o] = acc
        off = bias + n_out
        src, dst = dst, src
    return src


@njit(cache=True, error_model="numpy")
def dataset_arrays(
    states: np.ndarray,
    refs: np.ndarray,
    commands: np.ndarray,
    law_commands: np.ndarray,
    nominal: np.ndarray,
    gains: np.ndarray,
    ids: np.ndarray,
    dynamic: bool,
    nominal_substeps: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Features ``(K, B, F)`` and one-step residual targets ``(K, B, 4)`` of a recorded run.

    ``states`` ``(K+1, B, n)`` as the controller measured them (the true states when it
    measured them exactly), ``refs`` ``(B, K+1, 6)``, ``commands`` ``(K, B, 2)`` applied,
    ``law_commands`` ``(K, B, 2)`` the tracking law's (equal without compensation). The
    targets are the measured residuals; the adaptive features at step k low-pass the targets
    of the steps before k, as the closed loop computes them.
    """
    n_steps = commands.shape[0]
    batch = commands.shape[1]
    feats = np.empty((n_steps, batch, ids.shape[0]))
    targets = np.empty((n_steps, batch, 4))
    dt = gains[G_DT]
    model = NominalModel(
        nominal.reshape(1, -1),
        nominal_substeps,
        dt,
        np.empty((1, 6)),
        np.empty((1, 2)),
        np.empty((1, 6)),
    )
    adaptive = np.zeros((batch, len(ADAPTIVE_TIME_CONSTANTS), 4))
    for k in range(n_steps):
        for b in range(batch):
            features_at(
                states[k, b],
                refs[b, k],
                law_commands[k, b, dyn.STEER_CMD],
                law_commands[k, b, dyn.DRIVE_CMD],
                commands,
                k,
                b,
                ids,
                nominal,
                dynamic,
                adaptive[b],
                feats[k, b],
            )
            predicted = nominal_step(
                states[k, b], commands[k, b, dyn.STEER_CMD], commands[k, b, dyn.DRIVE_CMD], model
            )
            residual_of(states[k, b], predicted, states[k + 1, b], targets[k, b])
            update_adaptive(adaptive[b], targets[k, b], dt)
    return feats, targets


# --- the network as plain arrays --------------------------------------------------------------


class Network:
    """A trained residual network as numpy arrays, ready for the compiled loop.

    Attributes:
        features: input names; ``feature_ids`` their codes.
        layer_sizes: ``(L+1,)`` widths, input first.
        weights: flat parameters (see :func:`mlp_forward`).
        relu: hidden activation is ReLU (else tanh).
        x_mean, x_std, y_mean, y_std: z-score statistics of inputs and targets (training
            split).
    """

    def __init__(
        self,
        features: Iterable[str],
        layers: Iterable[tuple[np.ndarray, np.ndarray]],
        relu: bool,
        x_mean: np.ndarray,
        x_std: np.ndarray,
        y_mean: np.ndarray,
        y_std: np.ndarray,
    ) -> None:
        self.features = tuple(features)
        self.feature_ids = feature_ids(self.features)
        layers = [(np.asarray(w, float), np.asarray(b, float)) for w, b in layers]
        if not layers:
            raise ValueError("network has no layers")
        # the compiled forward pass does no bounds checks: every shape is checked here
        for i, (w, b) in enumerate(layers):
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(f"layer {i}: weight {w.shape} and bias {b.shape} do not match")
            if i and w.shape[1] != layers[i - 1][0].shape[0]:
                raise ValueError(
                    f"layer {i} takes {w.shape[1]} inputs but layer {i - 1} gives "
                    f"{layers[i - 1][0].shape[0]}"
                )
        self.layer_sizes = np.array(
            [w.shape[1] for w, _ in layers] + [layers[-1][0].shape[0]], dtype=np.int64
        )
        if self.layer_sizes[0] != len(self.features) or self.layer_sizes[-1] != len(TARGETS):
            raise ValueError(
                f"network maps {self.layer_sizes[0]} inputs to "
                f"{self.layer_sizes[-1]} outputs; expected {len(self.features)} "
                f"features to {len(TARGETS)} residuals"
            )
        self.weights = np.concatenate(
            [np.concatenate([np.ravel(w), np.ravel(b)]) for w, b in layers]
        ).astype(float)
        self.relu = bool(relu)
        self.x_mean, self.x_std = np.asarray(x_mean, float), np.asarray(x_std, float)
        self.y_mean, self.y_std = np.asarray(y_mean, float), np.asarray(y_std, float)
        for name, v, n in (
            ("x_mean", self.x_mean, len(self.features)),
            ("x_std", self.x_std, len(self.features)),
            ("y_mean", self.y_mean, len(TARGETS)),
            ("y_std", self.y_std, len(TARGETS)),
        ):
            if v.shape != (n,):
                raise ValueError(f"{name} has shape {v.shape}, expected ({n},)")
        finite = [
            np.isfinite(a).all()
            for a in (self.weights, self.x_mean, self.x_std, self.y_mean, self.y_std)
        ]
        if not all(finite):
            raise ValueError("weights or normalization statistics are not finite")
        if (self.x_std <= 0).any() or (self.y_std < 0).any():
            raise ValueError("x_std must be > 0 and y_std >= 0")

    @property
    def width(self) -> int:
        return int(self.layer_sizes.max())

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Residuals ``(N, 4)`` for raw features ``(N, F)`` (numpy, for checks and tests)."""
        h = (np.asarray(x, float) - self.x_mean) / self.x_std
        off = 0
        n_layers = len(self.layer_sizes) - 1
        for li in range(n_layers):
            n_in, n_out = self.layer_sizes[li], self.layer_sizes[li + 1]
            w = self.weights[off : off + n_out * n_in].reshape(n_out, n_in)
            b = self.weights[off + n_out * n_in : off + n_out * n_in + n_out]
            off += n_out * n_in + n_out
            h = h @ w.T + b
            if li < n_layers - 1:
                h = np.maximum(h, 0.0) if self.relu else np.tanh(h)
        return h * self.y_std + self.y_mean
