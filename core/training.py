"""Training the residual network (paper section 2.3.2): a small dense network, Adam, MSE on
z-scored targets, split by trajectory. PyTorch is imported here only, when a command trains
or loads a network; the closed loop runs the trained weights in compiled code
(:class:`ackermann.core.residual.Network`).

The artifact is written twice, with the same content: ``residual.pt`` (plain tensors, strings
and numbers only, so it loads with ``torch.load(weights_only=True)``) and ``residual.npz``
beside it (numpy arrays and a JSON string, read with ``allow_pickle=False``). Loading never
runs code from either file; the ``.npz`` needs no PyTorch, so a base install without the
``train`` extra runs ``residual=on``.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .params import MAX_SEED, ParameterError, check_range
from .residual import TARGETS, Network, feature_names

if TYPE_CHECKING:
    import torch

ARTIFACT_FORMAT = "ackermann-residual"
ARTIFACT_VERSION = 1
ACTIVATIONS = ("tanh", "relu")


@dataclass(frozen=True)
class NetworkSettings:
    """Layer widths and activation (paper: 13 -> 16 -> 8 -> 4, tanh)."""

    hidden: tuple[int, ...] = field(default=(16, 8))
    activation: str = "tanh"

    def __post_init__(self) -> None:
        if not self.hidden or any(int(h) < 1 or int(h) > 4096 for h in self.hidden):
            raise ParameterError(
                "hidden", f"must list layer widths in [1, 4096] (got {list(self.hidden)})"
            )
        if self.activation not in ACTIVATIONS:
            raise ParameterError(
                "activation", f"must be one of {', '.join(ACTIVATIONS)} (got {self.activation!r})"
            )


@dataclass(frozen=True)
class TrainSettings:
    """Optimizer and split (paper: Adam, MSE, batch 32, 100 epochs, 70/30)."""

    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3  # Adam learning rate (the paper does not give it)
    weight_decay: float = 0.0
    test_fraction: float = 0.3  # share of trajectories held out for the test metrics
    validation_fraction: float = 0.15  # share of the training trajectories for validation
    seed: int = 0

    def __post_init__(self) -> None:
        check_range(self, "epochs", 1, 100_000)
        check_range(self, "batch_size", 1, 1_000_000)
        check_range(self, "lr", 0.0, 1.0, low_open=True)
        check_range(self, "weight_decay", 0.0, 1.0)
        check_range(self, "test_fraction", 0.0, 0.9, low_open=True)
        check_range(self, "validation_fraction", 0.0, 0.5)
        check_range(self, "seed", 0, MAX_SEED)


@dataclass(frozen=True)
class Split:
    """Sample indices of each part; every trajectory is in exactly one part."""

    train: np.ndarray
    validation: np.ndarray
    test: np.ndarray


def split_by_trajectory(
    trajectory: np.ndarray, test_fraction: float, validation_fraction: float, seed: int
) -> Split:
    """Shuffle the trajectory ids (seeded) and cut them: test first, then validation."""
    ids = np.unique(trajectory)
    rng = np.random.default_rng(seed)
    rng.shuffle(ids)
    n_test = max(1, int(round(test_fraction * len(ids))))
    rest = ids[n_test:]
    n_val = int(round(validation_fraction * len(rest)))
    if validation_fraction > 0:
        n_val = max(1, n_val)
    if len(rest) - n_val < 1:
        raise ParameterError("test_fraction", f"leaves no training trajectory of {len(ids)}")
    test, val, train = ids[:n_test], rest[:n_val], rest[n_val:]
    part = {
        int(t): name
        for name, group in (("test", test), ("validation", val), ("train", train))
        for t in group
    }
    where = np.array([part[int(t)] for t in trajectory])
    return Split(
        train=np.flatnonzero(where == "train"),
        validation=np.flatnonzero(where == "validation"),
        test=np.flatnonzero(where == "test"),
    )


def r2_scores(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Coefficient of determination per output column."""
    ss_res = np.sum((y - pred) ** 2, axis=0)
    ss_tot = np.sum((y - y.mean(axis=0)) ** 2, axis=0)
    return 1.0 - ss_res / np.where(ss_tot > 0, ss_tot, np.nan)


@dataclass
class TrainResult:
    network: Network
    history: dict[str, list[float]]  # epoch, train_loss, validation_loss
    metrics: dict[str, float]
    test_targets: np.ndarray
    test_predictions: np.ndarray
    state_dict: dict[str, Any]
    features: tuple[str, ...]


def train(
    x: np.ndarray,
    y: np.ndarray,
    trajectory: np.ndarray,
    features: tuple[str, ...],
    net: NetworkSettings,
    settings: TrainSettings,
    progress: Callable[[int, int, float, float], None] | None = None,
) -> TrainResult:
    """Fit the network; deterministic for a given seed on CPU."""
    import torch  # noqa: PLC0415 (torch: heavy)

    torch.manual_seed(settings.seed)
    was_deterministic = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # tiny matrices: threads only add nondeterminism and overhead
    try:
        split = split_by_trajectory(
            trajectory, settings.test_fraction, settings.validation_fraction, settings.seed
        )
        xt, yt = x[split.train], y[split.train]
        x_mean, x_std = xt.mean(axis=0), xt.std(axis=0)
        x_std = np.where(x_std > 1e-12, x_std, 1.0)  # a constant feature: leave it at zero
        y_mean, y_spread = yt.mean(axis=0), yt.std(axis=0)
        # an output that never varies (e.g. every residual of a plant equal to the nominal
        # model) is predicted as its mean: y_std = 0 there, unit scale while training
        y_std = np.where(y_spread > 1e-12, y_spread, 0.0)
        y_scale = np.where(y_std > 0, y_std, 1.0)

        def tensors(idx: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
            return (
                torch.tensor((x[idx] - x_mean) / x_std, dtype=torch.float32),
                torch.tensor((y[idx] - y_mean) / y_scale, dtype=torch.float32),
            )

        (xtr, ytr), (xva, yva), (xte, yte) = (
            tensors(i) for i in (split.train, split.validation, split.test)
        )
        model = build_model(len(features), net)
        opt = torch.optim.Adam(
            model.parameters(), lr=settings.lr, weight_decay=settings.weight_decay
        )
        loss_fn = torch.nn.MSELoss()
        gen = torch.Generator().manual_seed(settings.seed)
        history: dict[str, list[float]] = {"epoch": [], "train_loss": [], "validation_loss": []}
        for epoch in range(1, settings.epochs + 1):
            model.train()
            order = torch.randperm(len(xtr), generator=gen)
            total = 0.0
            for start in range(0, len(order), settings.batch_size):
                batch = order[start : start + settings.batch_size]
                opt.zero_grad()
                loss = loss_fn(model(xtr[batch]), ytr[batch])
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(batch)
            model.eval()
            with torch.no_grad():
                val = float(loss_fn(model(xva), yva)) if len(xva) else math.nan
            history["epoch"].append(epoch)
            history["train_loss"].append(total / len(xtr))
            history["validation_loss"].append(val)
            if progress is not None:
                progress(epoch, settings.epochs, history["train_loss"][-1], val)
        with torch.no_grad():
            pred_z = model(xte).numpy().astype(float)
        state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    finally:
        torch.set_num_threads(threads)
        torch.use_deterministic_algorithms(was_deterministic)
    network = network_from_state(state, features, net.activation, x_mean, x_std, y_mean, y_std)
    pred = pred_z * y_std + y_mean
    y_test = y[split.test]
    r2 = r2_scores(y_test, pred)
    r2[y_std == 0] = np.nan  # nothing to explain in an output that never varied
    nmse = np.mean(((pred - y_test) / y_scale) ** 2, axis=0)
    metrics: dict[str, float] = {}
    for i, name in enumerate(TARGETS):
        metrics[f"r2_{name}"] = float(r2[i])
    metrics["r2_mean"] = float(np.nanmean(r2)) if np.isfinite(r2).any() else math.nan
    for i, name in enumerate(TARGETS):
        metrics[f"nmse_{name}"] = float(nmse[i])
    metrics["nmse_mean"] = float(np.mean(nmse))
    for i, name in enumerate(TARGETS):
        metrics[f"mse_{name}"] = float(np.mean((pred[:, i] - y_test[:, i]) ** 2))
    metrics["train_loss"] = history["train_loss"][-1]
    metrics["validation_loss"] = history["validation_loss"][-1]
    metrics["best_validation_loss"] = (
        float(np.nanmin(history["validation_loss"])) if len(xva) else math.nan
    )
    metrics["n_train"] = int(len(split.train))
    metrics["n_validation"] = int(len(split.validation))
    metrics["n_test"] = int(len(split.test))
    metrics["n_parameters"] = int(network.weights.size)
    return TrainResult(
        network=network,
        history=history,
        metrics=metrics,
        test_targets=y_test,
        test_predictions=pred,
        state_dict=state,
        features=features,
    )


def build_model(n_inputs: int, net: NetworkSettings) -> torch.nn.Sequential:
    import torch  # noqa: PLC0415 (torch: heavy)

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[net.activation]
    layers: list[Any] = []
    width = n_inputs
    for h in net.hidden:
        layers += [torch.nn.Linear(width, int(h)), act()]
        width = int(h)
    layers.append(torch.nn.Linear(width, len(TARGETS)))
    return torch.nn.Sequential(*layers)


def network_from_state(
    state: dict[str, Any],
    features: tuple[str, ...],
    activation: str,
    x_mean: np.ndarray,
    x_std: np.ndarray,
    y_mean: np.ndarray,
    y_std: np.ndarray,
) -> Network:
    """Network (numpy) from a Sequential's state dict (``<index>.weight``/``.bias``)."""
    idx = sorted({int(k.split(".")[0]) for k in state})
    layers = [
        (np.asarray(state[f"{i}.weight"], float), np.asarray(state[f"{i}.bias"], float))
        for i in idx
    ]
    return Network(features, layers, activation == "relu", x_mean, x_std, y_mean, y_std)


# --- the artifact -----------------------------------------------------------------------------


class ArtifactError(ValueError):
    """A residual artifact that is missing, unreadable or does not fit the run."""


def save_artifact(
    path: str | os.PathLike[str], result: TrainResult, net: NetworkSettings, meta: dict[str, Any]
) -> None:
    """``residual.pt``: weights, feature names, normalization, config and versions."""
    import torch  # noqa: PLC0415 (torch: heavy)

    n = result.network
    payload = {
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "state_dict": result.state_dict,
        "features": list(result.features),
        "targets": list(TARGETS),
        "hidden": [int(h) for h in net.hidden],
        "activation": net.activation,
        "x_mean": torch.tensor(n.x_mean),
        "x_std": torch.tensor(n.x_std),
        "y_mean": torch.tensor(n.y_mean),
        "y_std": torch.tensor(n.y_std),
        **meta,
    }
    path = Path(path)
    tmp = _part(path)
    torch.save(payload, tmp)
    tmp.replace(path)
    save_weights(
        weights_path(path),
        n,
        {k: v for k, v in payload.items() if k not in WEIGHTS_KEYS},
        pt_digest=_sha256(path),
    )


def _part(path: Path) -> Path:
    """A temporary name beside ``path`` of this writer's own (two writers never share one)."""
    return path.with_name(f".{path.name}.{os.getpid()}-{id(path):x}.part")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


WEIGHTS_SUFFIX = ".npz"
# payload entries the weights file stores as arrays (everything else goes in its JSON)
WEIGHTS_KEYS = ("state_dict", "x_mean", "x_std", "y_mean", "y_std")


def weights_path(path: str | os.PathLike[str]) -> Path:
    """The torch-free twin of an artifact: ``residual.pt`` -> ``residual.npz``."""
    return Path(path).with_suffix(WEIGHTS_SUFFIX)


def save_weights(
    path: str | os.PathLike[str],
    network: Network,
    meta: dict[str, Any],
    pt_digest: str | None = None,
) -> None:
    """The network as ``.npz`` (no PyTorch needed to read it): each layer's weight and bias,
    the z-score statistics, and ``meta`` (JSON: features, activation, robot, dt, ...);
    ``pt_digest`` is the sha256 of the ``.pt`` written with it (a later, different ``.pt``
    beside it is then noticed)."""
    sizes = [int(s) for s in network.layer_sizes]
    arrays: dict[str, np.ndarray] = {}
    at = 0
    for i in range(len(sizes) - 1):
        n_in, n_out = sizes[i], sizes[i + 1]
        arrays[f"layer{i}_weight"] = network.weights[at : at + n_in * n_out].reshape(n_out, n_in)
        at += n_in * n_out
        arrays[f"layer{i}_bias"] = network.weights[at : at + n_out].copy()
        at += n_out
    info = {
        **{k: v for k, v in meta.items() if k not in WEIGHTS_KEYS},
        "format": ARTIFACT_FORMAT,
        "version": ARTIFACT_VERSION,
        "features": list(network.features),
        "targets": list(TARGETS),
        "activation": "relu" if network.relu else "tanh",
        "layers": len(sizes) - 1,
        "pt_sha256": pt_digest,
    }
    arrays.update(
        x_mean=network.x_mean,
        x_std=network.x_std,
        y_mean=network.y_mean,
        y_std=network.y_std,
        meta=np.array(json.dumps(info, default=str)),
    )
    path = Path(path)
    tmp = _part(path)
    with open(tmp, "wb") as f:
        np.savez(f, **arrays)  # type: ignore[arg-type]
    tmp.replace(path)


def _check_header(path: Path, payload: Any) -> None:
    """ArtifactError unless ``payload`` is an ackermann residual artifact of this version."""
    if not isinstance(payload, dict) or payload.get("format") != ARTIFACT_FORMAT:
        raise ArtifactError(f"{path}: not an ackermann residual artifact")
    if payload.get("version") != ARTIFACT_VERSION:
        raise ArtifactError(
            f"{path}: artifact version {payload.get('version')!r}; this "
            f"ackermann reads version {ARTIFACT_VERSION}"
        )


def _check_activation(payload: dict[str, Any]) -> None:
    if payload.get("activation") not in ACTIVATIONS:
        raise ValueError(
            f"activation {payload.get('activation')!r} is not one of {', '.join(ACTIVATIONS)}"
        )


def load_weights(path: str | os.PathLike[str]) -> tuple[Network, dict[str, Any]]:
    """(network, metadata) from a ``.npz`` of :func:`save_weights`, with numpy alone;
    ArtifactError with one line if it is missing, corrupt or not a residual network."""
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: no such file (train one with `ackermann train-residual`)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        info = json.loads(str(arrays.pop("meta")))
    except Exception as exc:  # noqa: BLE001 (a foreign or broken file may raise anything)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "pickle" in first.lower():  # numpy advises loading it unsafely: not ours to give
            first = "it holds pickled objects, which are never loaded: not plain arrays"
        raise ArtifactError(f"{path}: not a readable residual artifact ({first[:160]})") from exc
    _check_header(path, info)
    try:
        _check_activation(info)
        n_layers = int(info["layers"])
        layers = [(arrays[f"layer{i}_weight"], arrays[f"layer{i}_bias"]) for i in range(n_layers)]
        network = Network(
            feature_names(list(info["features"])),
            layers,
            info["activation"] == "relu",
            *(arrays[k] for k in ("x_mean", "x_std", "y_mean", "y_std")),
        )
    except Exception as exc:  # noqa: BLE001 (any malformed content: one line)
        raise ArtifactError(f"{path}: incomplete or inconsistent artifact ({exc})") from exc
    return network, info


def load_artifact(path: str | os.PathLike[str]) -> tuple[Network, dict[str, Any]]:
    """(network, metadata) from ``residual.pt`` or its ``residual.npz``; ArtifactError with one
    line if it is missing, corrupt or not a residual artifact. Never executes code from the
    file.

    A ``.npz`` path, or a ``.pt`` with its ``.npz`` beside it (written with it: the digest it
    records matches), is read with numpy alone; a ``.pt`` without one needs PyTorch (the
    ``train`` extra)."""
    path = Path(path)
    if path.suffix == WEIGHTS_SUFFIX:
        return load_weights(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: no such file (train one with `ackermann train-residual`)")
    twin = weights_path(path)
    if twin.is_file():
        network, info = load_weights(twin)
        if info.get("pt_sha256") == _sha256(path):
            return network, info
    try:
        import torch  # noqa: PLC0415 (torch: heavy)
    except ImportError:
        why = (
            f"{twin.name} beside it was written with another {path.name}"
            if twin.is_file()
            else f"no {twin.name} lies beside it"
        )
        raise ArtifactError(
            f"{path}: reading a .pt needs PyTorch and {why}; install the train "
            "extra (pip install 'ackermann-runner[train]'; in a clone "
            ".venv/bin/pip install -e '.[train]') or point "
            "residual.path at the network's .npz"
        ) from None

    try:
        with warnings.catch_warnings():  # a foreign pickle may warn before it is refused
            warnings.simplefilter("ignore")
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 (a foreign or broken file may raise anything)
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "weights only load failed" in first.lower():  # torch's long explanation
            first = "weights-only loading refused it: not plain tensors and data"
        raise ArtifactError(f"{path}: not a readable residual artifact ({first[:160]})") from exc
    _check_header(path, payload)
    try:
        _check_activation(payload)
        features = feature_names(list(payload["features"]))
        stats = [payload[k].numpy() for k in ("x_mean", "x_std", "y_mean", "y_std")]
        network = network_from_state(payload["state_dict"], features, payload["activation"], *stats)
    except Exception as exc:  # noqa: BLE001 (any malformed content: one line)
        raise ArtifactError(f"{path}: incomplete or inconsistent artifact ({exc})") from exc
    return network, payload


def export_onnx(path: str | os.PathLike[str], result: TrainResult, net: NetworkSettings) -> None:
    """The network with its z-scoring built in: raw features in, residuals out (ONNX
    opset 17), for use outside Python (the paper moved its network into MATLAB)."""
    import torch  # noqa: PLC0415 (torch: heavy)

    n = result.network
    model = build_model(len(result.features), net)
    model.load_state_dict(result.state_dict)

    class Scaled(torch.nn.Module):
        x_mean: torch.Tensor  # buffers (register_buffer below)
        x_std: torch.Tensor
        y_mean: torch.Tensor
        y_std: torch.Tensor

        def __init__(self) -> None:
            super().__init__()
            self.net = model
            self.register_buffer("x_mean", torch.tensor(n.x_mean, dtype=torch.float32))
            self.register_buffer("x_std", torch.tensor(n.x_std, dtype=torch.float32))
            self.register_buffer("y_mean", torch.tensor(n.y_mean, dtype=torch.float32))
            self.register_buffer("y_std", torch.tensor(n.y_std, dtype=torch.float32))

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.net((x - self.x_mean) / self.x_std) * self.y_std + self.y_mean

    path = Path(path)
    tmp = _part(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            Scaled().eval(),
            (torch.zeros(1, len(result.features)),),
            str(tmp),
            input_names=["features"],
            output_names=["residual"],
            dynamic_axes={"features": {0: "batch"}, "residual": {0: "batch"}},
            opset_version=17,
            dynamo=False,
        )
    tmp.replace(path)
