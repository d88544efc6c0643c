"""``ackermann train-residual`` end to end on a small dataset, the artifact (safe loading,
clear errors, ONNX), training determinism, and ``simulate residual=on`` with the result."""

from __future__ import annotations

import os
import pickle
import shutil

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app

runner = CliRunner()
SMALL = ["data.trajectories=6", "data.samples=600", "train.epochs=3", "data.max_distance=5"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """One small training run: (results root, run directory, published artifact)."""
    root = tmp_path_factory.mktemp("results")
    old = os.environ.get("ACKERMANN_RESULTS")
    os.environ["ACKERMANN_RESULTS"] = str(root)
    try:
        out = runner.invoke(app, ["train-residual", *SMALL])
    finally:
        if old is None:
            os.environ.pop("ACKERMANN_RESULTS")
        else:
            os.environ["ACKERMANN_RESULTS"] = old
    assert out.exit_code == 0, out.output
    (run_dir,) = list((root / "train-residual").iterdir())
    return root, run_dir, root / "residual" / "kinematic-asymmetric.pt"


def test_training_run_writes_its_files(trained):
    root, run_dir, published = trained
    for name in (
        "dataset.npz",
        "dataset.json",
        "history.csv",
        "metrics.csv",
        "residual.pt",
        "residual.onnx",
        "fig8.png",
        "fig8.svg",
        ".hydra/config.yaml",
    ):
        assert (run_dir / name).is_file(), name
    assert published.is_file()
    history = pd.read_csv(run_dir / "history.csv")
    assert list(history.columns) == ["epoch", "train_loss", "validation_loss"]
    assert list(history.epoch) == [1, 2, 3]
    m = pd.read_csv(run_dir / "metrics.csv").iloc[0]
    for key in (
        "r2_d_long",
        "r2_d_lat",
        "r2_d_psi",
        "r2_d_vx",
        "r2_mean",
        "nmse_mean",
        "mse_d_psi",
        "best_validation_loss",
        "n_train",
        "n_test",
    ):
        assert key in m.index
    assert m.n_train + m.n_validation + m.n_test == len(np.load(run_dir / "dataset.npz")["targets"])
    assert m.features == "extended" and m.hidden == "16x8"


def test_artifact_loads_safely_and_matches_onnx(trained):
    onnx = pytest.importorskip("onnx")
    from onnx.reference import ReferenceEvaluator

    from ackermann.core.training import load_artifact

    _, run_dir, _ = trained
    network, meta = load_artifact(run_dir / "residual.pt")
    assert meta["plant"] == "kinematic" and meta["dt"] == 0.01
    assert "mass" in meta["robot"] and meta["versions"]["torch"]
    assert list(network.features) == meta["features"]
    x = np.load(run_dir / "dataset.npz")["features"][:20]
    names = list(np.load(run_dir / "dataset.npz")["feature_names"])
    x = x[:, [names.index(f) for f in network.features]]
    model = onnx.load(run_dir / "residual.onnx")
    onnx.checker.check_model(model)
    (got,) = ReferenceEvaluator(model).run(None, {"features": x.astype(np.float32)})
    want = network.predict(x)
    scale = np.abs(want).max(axis=0)  # float32 in ONNX: compare relative to each output's size
    np.testing.assert_allclose(got / scale, want / scale, atol=1e-4)


class _Boom:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_loading_never_executes_code_from_the_file(tmp_path, monkeypatch):
    import torch

    from ackermann.core.training import ArtifactError, load_artifact

    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "evil.pt"
    torch.save({"format": "ackermann-residual", "payload": _Boom()}, evil)
    with pytest.raises(ArtifactError, match="not a readable residual artifact"):
        load_artifact(evil)
    assert not (tmp_path / "pwned").exists()
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps(_Boom()))
    with pytest.raises(ArtifactError):
        load_artifact(raw)
    assert not (tmp_path / "pwned").exists()


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda p: p.update(x_mean=p["x_mean"][:3]), "x_mean has shape (3,)"),
        (
            lambda p: p["state_dict"].update({"2.weight": p["state_dict"]["2.weight"][:, :5]}),
            "layer 1 takes 5 inputs but layer 0 gives 16",
        ),
        (lambda p: p.update(activation="sigmoid"), "activation 'sigmoid' is not one of"),
        (lambda p: p["x_std"].__setitem__(0, float("nan")), "not finite"),
        (lambda p: p.update(features=p["features"][:-1]), "expected 22 features"),
    ],
)
def test_inconsistent_artifacts_are_refused(trained, tmp_path, damage, message):
    import torch

    from ackermann.core.training import ArtifactError, load_artifact

    _, run_dir, _ = trained
    payload = torch.load(run_dir / "residual.pt", weights_only=True)
    damage(payload)
    bad = tmp_path / "bad.pt"
    torch.save(payload, bad)
    with pytest.raises(ArtifactError, match="incomplete or inconsistent artifact") as err:
        load_artifact(bad)
    assert message in str(err.value)


def test_a_dataset_of_another_plant_is_refused(trained, monkeypatch, tmp_path):
    _, run_dir, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    data = f"data.path={run_dir / 'dataset.npz'}"
    for override, message in (
        ("asymmetry=symmetric", "asymmetry.steer_time_constant_left"),
        ("plant=dynamic", "plant = kinematic"),
        ("robot.mass=2.0", "robot.mass = "),
    ):
        out = runner.invoke(app, ["train-residual", data, override])
        assert out.exit_code == 2, out.output
        assert message in out.output and "was simulated with" in out.output, out.output


def test_same_seed_same_network(trained):
    from ackermann.core.training import NetworkSettings, TrainSettings, train

    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 5))
    y = np.column_stack([x @ rng.normal(size=5) for _ in range(4)]) + 0.01 * rng.normal(
        size=(400, 4)
    )
    traj = np.repeat(np.arange(20), 20)
    names = ("v_x", "delta", "psi", "u1", "u2")
    a = train(x, y, traj, names, NetworkSettings(), TrainSettings(epochs=40, lr=3e-3))
    b = train(x, y, traj, names, NetworkSettings(), TrainSettings(epochs=40, lr=3e-3))
    np.testing.assert_array_equal(a.network.weights, b.network.weights)
    assert a.metrics["r2_mean"] > 0.95  # a linear map is learnt from held-out trajectories
    c = train(x, y, traj, names, NetworkSettings(), TrainSettings(epochs=40, lr=3e-3, seed=1))
    assert not np.array_equal(a.network.weights, c.network.weights)


def test_split_is_by_trajectory():
    from ackermann.core.training import split_by_trajectory

    traj = np.repeat(np.arange(40), 25)
    s = split_by_trajectory(traj, 0.3, 0.15, seed=0)
    parts = [set(traj[p]) for p in (s.train, s.validation, s.test)]
    assert len(parts[2]) == 12 and not parts[0] & parts[2] and not parts[1] & parts[2]
    assert not parts[0] & parts[1]
    assert sum(len(p) for p in (s.train, s.validation, s.test)) == len(traj)


def test_simulate_with_the_trained_network(trained, monkeypatch):
    root, _, published = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    out = runner.invoke(
        app,
        [
            "simulate",
            "residual=on",
            "asymmetry=asymmetric",
            "sim.duration=15",
            "hydra.run.dir=" + str(root / "sim"),
        ],
    )
    assert out.exit_code == 0, out.output
    ts = pd.read_csv(root / "sim" / "timeseries.csv")
    assert {"du1", "du2"} <= set(ts.columns)
    assert ts.du1.abs().max() > 0
    m = pd.read_csv(root / "sim" / "metrics.csv").iloc[0]
    assert m.residual == "on" and m.compensation == "none"


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["residual.path=/nonexistent/r.pt"], "residual.path: /nonexistent/r.pt: no such file"),
        (["robot.mass=2.0"], "trained for another robot (robot.mass"),
        (["sim.dt=0.005"], "was trained at sim.dt = 0.01"),
        (["compensation=observer"], "residual=on and compensation=observer both correct"),
        (
            ["controller.model=known"],
            "controller.model: the residual network predicts the residual",
        ),
    ],
)
def test_residual_errors_are_one_line(trained, monkeypatch, overrides, message):
    root, _, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    out = runner.invoke(app, ["simulate", "residual=on", "asymmetry=asymmetric", *overrides])
    assert out.exit_code == 2, out.output
    assert message in out.output and "Traceback" not in out.output
    assert len(out.output.strip().splitlines()) == 1


def test_corrupt_or_foreign_artifact_is_a_clear_error(trained, tmp_path, monkeypatch):
    root, _, published = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    bad = tmp_path / "corrupt.pt"
    bad.write_bytes(published.read_bytes()[:200])
    foreign = tmp_path / "foreign.pt"
    import torch

    torch.save({"weights": torch.zeros(3)}, foreign)
    for path, message in (
        (bad, "not a readable residual artifact"),
        (foreign, "not an ackermann residual artifact"),
    ):
        out = runner.invoke(app, ["simulate", "residual=on", f"residual.path={path}"])
        assert out.exit_code == 2, out.output
        assert message in out.output and len(out.output.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["features=[v_x,speed]"], "features: unknown feature 'speed'"),
        (["network.activation=sigmoid"], "network.activation must be one of tanh, relu"),
        (["train.lr=0"], "train.lr must be in (0, 1]"),
        (["data.trajectories=2"], "data.trajectories must be in [4, 100000]"),
        (["data.frictions=[0.5,3]"], "friction"),
        (["data.path=/no/such.npz"], "data.path: /no/such.npz: no such dataset file"),
        (["train.nope=1"], "train.nope"),
        (["output=/tmp"], "output: /tmp is a directory; give a file path"),
    ],
)
def test_training_config_errors(overrides, message, tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    out = runner.invoke(app, ["train-residual", *overrides])
    assert out.exit_code == 2, out.output
    assert message in out.output, out.output
    assert not (tmp_path / "r").exists()


def test_training_from_a_saved_dataset(trained, tmp_path, monkeypatch):
    _, run_dir, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    data = tmp_path / "data.npz"
    shutil.copyfile(run_dir / "dataset.npz", data)
    out = runner.invoke(
        app,
        ["train-residual", f"data.path={data}", "features=paper", "train.epochs=2", "output=null"],
    )
    assert out.exit_code == 0, out.output
    (new,) = list((tmp_path / "train-residual").iterdir())
    m = pd.read_csv(new / "metrics.csv").iloc[0]
    assert m.features == "paper" and m.n_features == 13
    assert not (tmp_path / "residual").exists()  # output=null: nothing published


def test_grid_search_sweeps_train_residual(trained, tmp_path, monkeypatch):
    """``sweep --task train-residual``: one training job per point, validated up front,
    summarized with the validation loss, the best job named; nothing published."""
    _, run_dir, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    data = f"data.path={run_dir / 'dataset.npz'}"
    bad = runner.invoke(app, ["sweep", "--task", "train-residual", "train.lr=0.001,-1", data])
    assert bad.exit_code == 2 and "sweep point 1 (train.lr=-1): train.lr must be in" in bad.output
    assert not (tmp_path / "sweeps").exists()
    out = runner.invoke(
        app,
        [
            "sweep",
            "--task",
            "train-residual",
            "network.hidden=[8],[16,8]",
            "train.lr=0.001,0.01",
            "train.epochs=2",
            data,
        ],
    )
    assert out.exit_code == 0, out.output
    assert "best by validation loss: job" in out.output
    (sweep,) = list((tmp_path / "sweeps").iterdir())
    summary = pd.read_csv(sweep / "summary.csv")
    assert len(summary) == 4 and set(summary.status) == {"ok"}
    assert {"network.hidden", "train.lr", "best_validation_loss", "r2_mean"} <= set(summary)
    assert sorted(summary.hidden) == ["16x8", "16x8", "8", "8"]
    assert (sweep / "sweep_train_lr.png").is_file()
    assert not (tmp_path / "residual").exists()


def test_normalization_comes_from_the_training_split_only():
    from ackermann.core.training import NetworkSettings, TrainSettings, split_by_trajectory, train

    rng = np.random.default_rng(2)
    traj = np.repeat(np.arange(20), 30)
    x = rng.normal(size=(600, 3)) + traj[:, None]  # each course has its own offset
    y = np.column_stack([x.sum(1)] * 4)
    names = ("v_x", "delta", "psi")
    settings = TrainSettings(epochs=1)
    result = train(x, y, traj, names, NetworkSettings(), settings)
    split = split_by_trajectory(traj, settings.test_fraction, settings.validation_fraction, 0)
    np.testing.assert_allclose(result.network.x_mean, x[split.train].mean(axis=0))
    np.testing.assert_allclose(result.network.y_std, y[split.train].std(axis=0))
    assert not np.allclose(result.network.x_mean, x.mean(axis=0))


def test_a_publish_failure_leaves_the_run_complete(trained, tmp_path, monkeypatch):
    """The artifact cannot be copied to ``output`` (its folder is a file): one line, exit 1,
    and the run directory stays a finished run (metrics.csv, no FAILED)."""
    _, run_dir, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    blocker = tmp_path / "blocker"
    blocker.write_text("not a folder")
    out = runner.invoke(
        app,
        [
            "train-residual",
            f"data.path={run_dir / 'dataset.npz'}",
            "train.epochs=2",
            f"output={blocker / 'net.pt'}",
        ],
    )
    assert out.exit_code == 1, out.output
    line = out.output.strip().splitlines()[-1]
    assert line.startswith("ackermann train-residual: could not publish the result: ")
    assert "the run itself is complete in" in line and "Traceback" not in out.output
    (new,) = list((tmp_path / "train-residual").iterdir())
    assert (new / "metrics.csv").is_file() and (new / "residual.pt").is_file()
    assert not (new / "FAILED").exists()


def test_a_network_from_another_plant_is_noted(trained, tmp_path):
    _, _, published = trained
    out = runner.invoke(
        app,
        [
            "simulate",
            "residual=on",
            f"residual.path={published}",
            "asymmetry=asymmetric",
            "plant=dynamic",
            "sim.duration=10",
            f"hydra.run.dir={tmp_path / 'r'}",
        ],
    )
    assert out.exit_code == 0, out.output
    assert (
        "note: residual.path was trained on plant=kinematic; this run is plant=dynamic"
        in out.output
    )


def test_retraining_keeps_the_network_it_replaces(trained, tmp_path, monkeypatch):
    """train-residual publishes where simulate residual=on looks; the network there before is
    kept beside it (not lost), and simulate says which one it uses."""
    root, run_dir, _ = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    dest = tmp_path / "net.pt"
    args = [
        "train-residual",
        f"data.path={run_dir / 'dataset.npz'}",
        "train.epochs=2",
        f"output={dest}",
    ]
    first = runner.invoke(app, args)
    assert first.exit_code == 0, first.output
    before = dest.read_bytes()
    second = runner.invoke(app, [*args, "train.seed=1"])
    assert second.exit_code == 0, second.output
    (kept,) = list(tmp_path.glob("net.*.pt"))
    assert kept.read_bytes() == before and dest.read_bytes() != before
    assert f"network: the one it replaces is kept as {kept}" in second.output
    out = runner.invoke(
        app,
        [
            "simulate",
            "residual=on",
            f"residual.path={dest}",
            "asymmetry=asymmetric",
            "sim.duration=5",
            f"hydra.run.dir={tmp_path / 'sim'}",
        ],
    )
    assert out.exit_code == 0, out.output
    note = next(line for line in out.output.splitlines() if "note: residual network" in line)
    assert str(dest) in note and "test R^2" in note and "1 earlier version kept" in note


def test_the_torch_free_weights_are_the_same_network(trained, tmp_path):
    """Training writes residual.npz beside residual.pt (and publishes both); read with numpy
    alone it is the network torch.load gives, to the bit."""
    from ackermann.core.training import load_artifact, load_weights

    _, run_dir, published = trained
    assert (run_dir / "residual.npz").is_file() and published.with_suffix(".npz").is_file()
    alone = tmp_path / "alone.pt"
    shutil.copyfile(run_dir / "residual.pt", alone)  # no .npz beside it: torch reads it
    by_torch, meta_torch = load_artifact(alone)
    by_numpy, meta_numpy = load_weights(run_dir / "residual.npz")
    assert by_numpy.features == by_torch.features and by_numpy.relu == by_torch.relu
    np.testing.assert_array_equal(by_numpy.weights, by_torch.weights)
    np.testing.assert_array_equal(by_numpy.layer_sizes, by_torch.layer_sizes)
    for k in ("x_mean", "x_std", "y_mean", "y_std"):
        np.testing.assert_array_equal(getattr(by_numpy, k), getattr(by_torch, k))
    for k in ("plant", "dt", "robot", "asymmetry", "metrics", "trained_at"):
        assert meta_numpy[k] == meta_torch[k], k


def _without_torch(monkeypatch):
    """Imports of torch and onnx fail, as in a base install."""
    import importlib.util
    import sys

    for name in ("torch", "onnx"):
        monkeypatch.setitem(sys.modules, name, None)  # `import torch` raises ImportError
    real = importlib.util.find_spec

    def find_spec(name, *args):
        return None if name in ("torch", "onnx") else real(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)


def test_residual_on_runs_without_torch(trained, tmp_path, monkeypatch):
    """A base install (no PyTorch) runs simulate residual=on from the .npz, with the numbers the
    torch-read network gives; a .pt alone is then refused on one line naming the extra."""
    root, _, published = trained
    monkeypatch.setenv("ACKERMANN_RESULTS", str(root))
    args = ["simulate", "residual=on", "asymmetry=asymmetric", "sim.duration=8"]
    with_torch = runner.invoke(app, [*args, f"hydra.run.dir={tmp_path / 'a'}"])
    assert with_torch.exit_code == 0, with_torch.output
    alone = tmp_path / "alone.pt"
    shutil.copyfile(published, alone)
    _without_torch(monkeypatch)
    out = runner.invoke(app, [*args, f"hydra.run.dir={tmp_path / 'b'}"])
    assert out.exit_code == 0, out.output
    a = pd.read_csv(tmp_path / "a" / "metrics.csv").iloc[0]
    b = pd.read_csv(tmp_path / "b" / "metrics.csv").iloc[0]
    assert a.rms_error_steady == b.rms_error_steady and a.max_error == b.max_error
    refused = runner.invoke(app, [*args, f"residual.path={alone}"])
    assert refused.exit_code == 2, refused.output
    line = refused.output.strip()
    assert len(line.splitlines()) == 1 and "needs PyTorch" in line
    assert "ackermann-runner[train]" in line and "Traceback" not in line


def test_a_stale_npz_beside_a_replaced_pt_is_not_used(trained, tmp_path):
    """A .pt copied over by hand (its .npz not): the .npz records another .pt's digest, so
    the .pt itself is read (with torch) rather than the stale weights."""
    import torch

    from ackermann.core.training import load_artifact

    _, run_dir, _ = trained
    shutil.copyfile(run_dir / "residual.npz", tmp_path / "net.npz")
    payload = torch.load(run_dir / "residual.pt", weights_only=True)
    payload["state_dict"]["0.bias"] = payload["state_dict"]["0.bias"] + 1.0
    torch.save(payload, tmp_path / "net.pt")
    network, _ = load_artifact(tmp_path / "net.pt")
    stale, _ = load_artifact(tmp_path / "net.npz")
    assert not np.array_equal(network.weights, stale.weights)


@pytest.mark.parametrize("damage", ["truncate", "pickle", "foreign", "version"])
def test_a_broken_npz_is_one_clear_error(trained, tmp_path, damage):
    """A weights file that is cut short, holds a pickled object, is some other .npz or of
    another format version: ArtifactError (one line), nothing executed."""
    import json

    from ackermann.core.training import ArtifactError, load_weights

    _, run_dir, _ = trained
    good = (run_dir / "residual.npz").read_bytes()
    path = tmp_path / "net.npz"
    if damage == "truncate":
        path.write_bytes(good[: len(good) // 2])
    elif damage == "pickle":
        np.savez(path, meta=np.array([_Boom()], dtype=object))
    elif damage == "foreign":
        np.savez(path, meta=np.array(json.dumps({"format": "other"})))
    else:
        with np.load(run_dir / "residual.npz") as data:
            arrays = {k: data[k] for k in data.files}
        info = json.loads(str(arrays["meta"]))
        arrays["meta"] = np.array(json.dumps({**info, "version": 99}))
        np.savez(path, **arrays)
    monkey = tmp_path / "pwned"
    with pytest.raises(ArtifactError) as err:
        load_weights(path)
    assert len(str(err.value).splitlines()) == 1 and not monkey.exists()


def test_training_without_torch_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    _without_torch(monkeypatch)
    out = runner.invoke(app, ["train-residual", *SMALL])
    assert out.exit_code == 2, out.output
    line = out.output.strip()
    assert len(line.splitlines()) == 1 and "training needs PyTorch and ONNX" in line
    assert "pip install 'ackermann-runner[train]'" in line
    assert not (tmp_path / "r").exists()


def test_a_pickle_in_place_of_weights_is_refused_without_advice_to_load_it(tmp_path):
    from ackermann.core.training import ArtifactError, load_weights

    path = tmp_path / "net.npz"
    np.save(path.with_suffix(".npy"), np.array([_Boom()], dtype=object), allow_pickle=True)
    path.write_bytes(path.with_suffix(".npy").read_bytes())  # a pickle where an .npz belongs
    with pytest.raises(ArtifactError) as err:
        load_weights(path)
    assert "holds pickled objects, which are never loaded" in str(err.value)
    assert "allow_pickle" not in str(err.value) and not (tmp_path / "pwned").exists()


def test_training_on_the_known_model_is_refused_in_one_line(tmp_path, monkeypatch):
    # the targets are the nominal model's residual: on the robot's own model there is none
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    out = runner.invoke(app, ["train-residual", "controller.model=known"])
    assert out.exit_code == 2, out.output
    assert "controller.model: the network learns the residual of the nominal model" in out.output
    assert len(out.output.strip().splitlines()) == 1 and "Traceback" not in out.output
    assert not (tmp_path / "r").exists()
