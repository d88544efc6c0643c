"""The wheel holds ackermann.cli/core/conf (configs included) and no bare top-level
packages, and the installed layout composes and runs from the wheel alone."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    return next(out.glob("ackermann_runner-*.whl"))


@pytest.mark.slow
def test_wheel_layout(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names if not n.startswith("ackermann_runner-")}
    assert tops == {"ackermann"}
    for required in (
        "ackermann/__main__.py",  # python -m ackermann (the namespace's only own file)
        "ackermann/cli/app.py",
        "ackermann/core/plant.py",
        "ackermann/conf/__init__.py",
        "ackermann/conf/simulate.yaml",
        "ackermann/conf/robot/derived.yaml",
        "ackermann/conf/asymmetry/asymmetric.yaml",
    ):
        assert required in names, required
    entry = next(n for n in names if n.endswith("entry_points.txt"))
    assert "ackermann = ackermann.cli.app:main" in zipfile.ZipFile(wheel).read(entry).decode()
    # the distribution is not the public index's unrelated `ackermann`; the licence travels
    meta = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith("/METADATA"))).decode()
    assert "Name: ackermann-runner" in meta and "License-Expression: MIT" in meta
    assert any(n.endswith("licenses/LICENSE") for n in names)


@pytest.mark.slow
def test_wheel_runs_without_the_source_tree(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    deps = sysconfig.get_paths()["purelib"]  # third-party packages, without the editable hook
    code = (
        "import sys; sys.path[:0] = [sys.argv[1], sys.argv[2]];"
        "import ackermann.cli.app as a; assert a.__file__.startswith(sys.argv[1]), a.__file__;"
        "from ackermann.cli.runner import compose;"
        "cfg = compose('simulate', ['asymmetry=asymmetric']);"
        "print(cfg.asymmetry.steer_gain_right)"
    )
    out = subprocess.run(
        [sys.executable, "-S", "-c", code, str(site), deps],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "0.85"
