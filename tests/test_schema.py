"""The structured configs are generated from the core dataclasses: every group's schema has
the dataclass's fields and defaults (plus the few CLI-only keys), and every shipped preset
equals the dataclass defaults where it is the group's default (the compensation kinds each
equal their kind's defaults). A library user calling core gets the CLI's numbers."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from ackermann.cli.runner import compose
from ackermann.conf.schema import CLI_ONLY, CORE_CLASSES, SCHEMAS
from ackermann.core.compensation import KINDS, Compensation, CompensationSettings, ResidualSettings
from ackermann.core.plant import PlantSettings
from ackermann.core.predictor import KINDS as PREDICTOR_KINDS
from ackermann.core.predictor import PredictorSettings
from ackermann.core.training import NetworkSettings, TrainSettings
from ackermann.core.training_data import DataSettings

CONF = Path(__file__).resolve().parents[1] / "conf"


def _as_core(cls: type, values: dict) -> object:
    """``cls`` from config values (lists -> tuples where the dataclass holds a tuple)."""
    defaults = cls()
    return cls(
        **{k: tuple(v) if isinstance(getattr(defaults, k), tuple) else v for k, v in values.items()}
    )


@pytest.mark.parametrize("group", sorted(SCHEMAS))
def test_each_schema_is_its_core_dataclass_plus_the_cli_keys(group):
    schema, core = SCHEMAS[group], CORE_CLASSES[group]
    cli_only = CLI_ONLY.get(group, ())
    schema_fields = [f.name for f in dataclasses.fields(schema)]
    assert [n for n in schema_fields if n not in cli_only] == [
        f.name for f in dataclasses.fields(core)
    ]
    defaults = dataclasses.asdict(schema())
    values = {k: v for k, v in defaults.items() if k not in cli_only}
    assert _as_core(core, values) == core()


def _preset(path: str) -> dict:
    return yaml.safe_load((CONF / path).read_text())


@pytest.mark.parametrize(
    "path, cls",
    [
        ("plant/kinematic.yaml", PlantSettings),
        ("surface/flat.yaml", CORE_CLASSES["surface"]),
        ("residual/off.yaml", ResidualSettings),
        ("residual/on.yaml", ResidualSettings),
    ],
)
def test_default_presets_equal_the_dataclass_defaults(path, cls):
    values = {k: v for k, v in _preset(path).items() if k not in ("enabled", "path")}
    assert set(values) == {f.name for f in dataclasses.fields(cls)}
    assert cls(**values) == cls()


@pytest.mark.parametrize("kind", KINDS)
def test_every_compensation_preset_is_its_kinds_defaults(kind):
    values = _preset(f"compensation/{kind}.yaml")
    assert CompensationSettings(**values) == CompensationSettings(kind=kind)


@pytest.mark.parametrize("kind", PREDICTOR_KINDS)
def test_every_predictor_preset_is_its_kinds_defaults(kind):
    values = _preset(f"predictor/{kind}.yaml")
    assert PredictorSettings(**values) == PredictorSettings(kind=kind)


def test_train_residual_blocks_equal_the_dataclass_defaults():
    top = _preset("../conf/train_residual.yaml")
    data = {k: v for k, v in top["data"].items() if k not in CLI_ONLY["data"]}
    assert _as_core(DataSettings, data) == DataSettings()
    assert _as_core(NetworkSettings, top["network"]) == NetworkSettings()
    assert TrainSettings(**top["train"]) == TrainSettings()


def test_the_two_former_drifts_have_one_value():
    """data.frictions and the integral clamp were one value in the CLI and another in core."""
    train_cfg = compose("train_residual", [])
    assert tuple(train_cfg.data.frictions) == DataSettings().frictions == (0.4, 0.6, 0.8, 0.9)
    sim_cfg = compose("simulate", ["compensation=integral"])
    assert sim_cfg.compensation.integral_limit == Compensation().integral_limit == 0.3
    built = Compensation.from_settings(CompensationSettings(kind="integral"), ResidualSettings())
    assert built == Compensation(integral_gain=3.5, integral_limit=0.3)


def test_from_settings_maps_kinds_to_sources():
    residual = ResidualSettings()
    source = {
        k: Compensation.from_settings(CompensationSettings(kind=k), residual).source for k in KINDS
    }
    assert source == {
        "none": "none",
        "integral": "none",
        "observer": "observer",
        "observer_integral": "observer",
        "oracle": "oracle",
    }
    assert (
        Compensation.from_settings(CompensationSettings(kind="observer"), residual).integral_gain
        == 0.0
    )
    net = Compensation.from_settings(CompensationSettings(kind="integral"), residual, network=True)
    assert (net.source, net.integral_gain) == ("network", 3.5)
    with pytest.raises(ValueError, match="with the network use none or integral"):
        Compensation.from_settings(CompensationSettings(kind="oracle"), residual, network=True)
