"""Legal-looking but absurd input: a boolean key given a number, settings whose data would not
fit in memory, a map too large to plan, values at the far ends of their ranges. Each is run or
refused on one line naming the key; none ends in a traceback or a warning's source line."""

from __future__ import annotations

import pytest
from omegaconf import OmegaConf
from typer.testing import CliRunner

from ackermann.cli.app import app
from ackermann.cli.build import build_simulation, build_training, flag
from ackermann.cli.runner import UsageError, compose, composing

runner = CliRunner()


def _boolean_keys(cfg) -> list[str]:
    """Every key of a composed config (Hydra's own node left out) whose value is a boolean."""
    found = []

    def walk(node, prefix):
        for key, value in node.items():
            if isinstance(value, dict):
                walk(value, f"{prefix}{key}.")
            elif isinstance(value, bool):
                found.append(f"{prefix}{key}")

    walk({str(k): OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k])
          else cfg[k] for k in cfg if k != "hydra"}, "")  # fmt: skip
    return found


SIMULATE_FLAGS = _boolean_keys(compose("simulate", []))
TRAIN_FLAGS = _boolean_keys(compose("train_residual", []))


def test_the_boolean_keys_are_all_found():
    assert {"controller.traction_aware", "robot.reflect_motor_inertia", "residual.enabled",
            "scenario.stop_at_collision"} <= set(SIMULATE_FLAGS)  # fmt: skip
    assert {"controller.traction_aware", "data.cache"} <= set(TRAIN_FLAGS)


@pytest.mark.parametrize("config", ["simulate", "train_residual"])
def test_a_boolean_key_takes_only_true_or_false(config):
    keys = SIMULATE_FLAGS if config == "simulate" else TRAIN_FLAGS
    with composing(config) as compose_one:
        for key in keys:

            def build(value, key=key):
                cfg = compose_one([f"{key}={value}"])
                return (build_simulation(cfg, plan=False) if config == "simulate"
                        else build_training(cfg))  # fmt: skip

            for value, shown in (("3", "3"), ("yes", "'yes'")):  # (OmegaConf: both true)
                with pytest.raises(UsageError) as err:
                    build(value)
                assert str(err.value) == f"{key} must be true or false (got {shown})"
            try:
                build("false")  # still accepted (true: the presets' values, or the default)
            except UsageError as exc:  # another check may object
                assert "must be true or false" not in str(exc)


@pytest.mark.parametrize("value", [0, 1, 1.0, "true", "on", None, [True]])
def test_flag_takes_a_boolean_only(value):
    with pytest.raises(UsageError, match=r"^data.cache must be true or false \(got "):
        flag("data.cache", value)
    assert flag("data.cache", True) is True and flag("data.cache", False) is False
    assert flag("x", None, optional=True) is None


def test_a_boolean_key_given_a_number_is_one_line_exit_2(tmp_path, monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path))
    out = runner.invoke(app, ["simulate", "controller.traction_aware=3", "obstacles=none"])
    assert out.exit_code == 2
    assert out.output.strip() == (
        "ackermann simulate: controller.traction_aware must be true or false (got 3)")
    assert not (tmp_path / "simulate").exists()
