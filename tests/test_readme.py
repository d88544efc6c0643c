"""The README's Python example runs as printed, and gives the command's numbers."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from ackermann.cli.build import build_simulation
from ackermann.cli.runner import compose

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


@pytest.mark.slow
def test_the_python_example_runs_and_matches_the_command():
    (block,) = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {})  # noqa: S102 (the README's own code)
    lines = out.getvalue().splitlines()
    assert len(lines) == 5
    overrides = ["obstacles=dense", "plant=dynamic", "asymmetry=asymmetric"]
    setup = build_simulation(compose("simulate", overrides))
    assert setup.experiment is not None
    command = setup.experiment.run().metrics["max_error"]
    assert float(lines[0]) == command
    assert float(lines[3]) == command  # the batch's mu = 0.8 robot is the command's robot
    assert float(lines[1]) != command  # mu = 0.2 is another robot
    population = [float(v) for v in lines[4].split()]  # the same three as a population
    assert population == pytest.approx([float(v) for v in lines[1:4]], rel=1e-9)
