"""The base install: what it holds, and what runs without the extras (training's PyTorch and
ONNX, the Sobol analysis's SALib and its pandas)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from ackermann.cli.app import app

ROOT = Path(__file__).resolve().parents[1]
runner = CliRunner()
EXTRA_ONLY = ("torch", "onnx", "salib", "pandas", "optuna", "gymnasium")


def _name(requirement: str) -> str:
    for sep in "=<>[ ;~!":
        requirement = requirement.split(sep, 1)[0]
    return requirement.strip().lower()


def test_the_base_install_leaves_the_heavy_extras_out():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 and later
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    base = {_name(r) for r in project["dependencies"]}
    assert not base & set(EXTRA_ONLY)
    extras = project["optional-dependencies"]
    assert {"torch", "onnx"} <= {_name(r) for r in extras["train"]}
    assert "salib" in {_name(r) for r in extras["sensitivity"]}
    assert "optuna" in {_name(r) for r in extras["tune"]}
    assert "gymnasium" in {_name(r) for r in extras["env"]}
    assert "ackermann-runner[train,sensitivity,tune,env]" in extras["dev"]  # the suite: them all


def test_a_simulation_and_a_batch_sweep_load_none_of_the_extras(tmp_path):
    """The commands of the base install never import torch, onnx, SALib, pandas, Optuna or
    Gymnasium."""
    code = (
        "import sys, os\n"
        "os.environ['ACKERMANN_RESULTS'] = sys.argv[1]\n"
        "from typer.testing import CliRunner\n"
        "from ackermann.cli.app import app\n"
        "r = CliRunner()\n"
        "for args in (['simulate', 'obstacles=none', 'sim.duration=3'],\n"
        "             ['sweep', '--batch', 'obstacles=none', 'sim.duration=3', 'seed=0,1'],\n"
        "             ['sweep', '--batch', '--samples', '4', '--method', 'lhs',\n"
        "              'obstacles=none', 'sim.duration=3', 'friction=interval(0.2,0.9)']):\n"
        "    out = r.invoke(app, args)\n"
        "    assert out.exit_code == 0, out.output\n"
        "print(sorted(m for m in ('torch', 'onnx', 'SALib', 'pandas', 'optuna', 'gymnasium')\n"
        "             if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_sobol_without_salib_is_one_line(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "r"))
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "SALib" else real(name, *a)
    )
    out = runner.invoke(
        app,
        [
            "sweep",
            "--batch",
            "--samples",
            "16",
            "--method",
            "sobol",
            "obstacles=none",
            "friction=interval(0.2,0.9)",
        ],
    )
    assert out.exit_code == 2, out.output
    line = out.output.strip()
    assert len(line.splitlines()) == 1 and "--method sobol needs SALib" in line
    assert "pip install 'ackermann-runner[sensitivity]'" in line
    assert not (tmp_path / "r").exists()
