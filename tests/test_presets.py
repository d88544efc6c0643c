"""The benchmarks' config reader (``benchmarks/presets.py``, core and YAML only: benchmarks do
not import the CLI) composes what Hydra composes for the command."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from ackermann.cli.runner import compose
from ackermann.conf.values import values_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import presets  # noqa: E402 (the benchmarks' folder, added above)


@pytest.mark.parametrize(
    "overrides",
    [
        [],
        ["obstacles=dense", "plant=dynamic", "surface=table5"],
        ["asymmetry=asymmetric", "friction=0.3", "robot=paper_literal"],
        ["scenario=turn_test", "compensation=observer"],
        ["sensors=typical"],
        ["sensors=typical", "estimator=kalman", "compensation=observer"],
    ],
)
def test_presets_compose_what_hydra_composes(overrides):
    mine = presets.compose(overrides)
    hydra = values_of(compose("simulate", overrides))
    for key, value in hydra.items():
        ours = mine.values[key]
        if not isinstance(value, dict):
            assert ours == value, key
            continue
        # the YAML files' keys; a key only the schema adds is its dataclass default, which the
        # benchmarks get from the same dataclass
        for k, v in ours.items():
            if not (key == "residual" and k == "path"):  # interpolates Hydra's choices
                assert v == value[k], f"{key}.{k}"
        assert set(ours) <= set(value), key
