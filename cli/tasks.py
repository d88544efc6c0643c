"""Task functions run by ``hydra.main``, and the config -> core-object builders they share
with the pre-flight check."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .runner import UsageError, unknown_key_message


@dataclass(frozen=True)
class SimulationSetup:
    """Everything a simulate run needs, built and validated from the composed config."""

    robot: Any
    asymmetry: Any
    ground: Any
    plant: Any
    sim: Any
    scenario: Any


def _node(cfg: Any, key: str) -> dict:
    from omegaconf import OmegaConf

    value = OmegaConf.to_container(cfg[key], resolve=True)
    if not isinstance(value, dict):
        raise UsageError(f"{key}: must be a config group, got {value!r}")
    return value


def _make(cls: type, key: str, values: dict) -> Any:
    """Instantiate ``cls`` from config ``values``; unknown keys and range errors -> UsageError."""
    from ackermann.core.params import ParameterError, field_names

    allowed = field_names(cls)
    for name in values:
        if name not in allowed:
            raise UsageError(unknown_key_message(f"{key}.{name}" if key else name))
    try:
        return cls(**values)
    except ParameterError as exc:
        raise UsageError(f"{key + '.' if key else ''}{exc}") from exc


def build_simulation(cfg: Any) -> SimulationSetup:
    """Validate a composed ``simulate`` config and build its core objects."""
    from ackermann.core.params import AsymmetryParams, GroundParams, RobotParams
    from ackermann.core.plant import Plant
    from ackermann.core.scenarios import TurnTest

    from .schema import PlantConfig, SimConfig, group_fields

    top = set(group_fields(""))
    for name in cfg:
        if name not in top and name != "hydra":
            raise UsageError(unknown_key_message(str(name)))
    robot = _make(RobotParams, "robot", _node(cfg, "robot"))
    asymmetry = _make(AsymmetryParams, "asymmetry", _node(cfg, "asymmetry"))
    ground = _make(GroundParams, "", {"friction": cfg.friction})
    plant_cfg = _make(PlantConfig, "plant", _node(cfg, "plant"))
    sim = _make(SimConfig, "sim", _node(cfg, "sim"))
    scenario = _make(TurnTest, "scenario", _node(cfg, "scenario"))
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise UsageError(f"seed must be an integer >= 0 (got {cfg.seed!r})")
    if abs(sim.delta0) > robot.max_steer:
        raise UsageError(
            f"sim.delta0 must be within the steering limit +-{robot.max_steer:.4g} rad "
            f"(robot.max_steer_deg = {robot.max_steer_deg:g}); got {sim.delta0:g}"
        )
    if scenario.steer_rate_command > robot.max_steer_rate_command:
        raise UsageError(f"scenario.steer_rate_command must be <= robot.max_steer_rate_command "
                         f"({robot.max_steer_rate_command:g} rad/s); got "
                         f"{scenario.steer_rate_command:g}")  # fmt: skip
    if sim.duration <= scenario.fit_start + 10 * sim.dt:
        raise UsageError(
            f"sim.duration ({sim.duration:g} s) must exceed scenario.fit_start "
            f"({scenario.fit_start:g} s) by at least 10 steps"
        )
    try:
        plant = Plant.create(
            robot, asymmetry, ground, kind=plant_cfg.kind, dt=sim.dt, substeps=sim.substeps
        )
    except ValueError as exc:  # dead time that is not a whole number of samples
        raise UsageError(f"asymmetry.{exc}") from exc
    return SimulationSetup(
        robot=robot, asymmetry=asymmetry, ground=ground, plant=plant, sim=sim, scenario=scenario
    )


def identifiers(cfg: Any, choices: dict) -> dict[str, Any]:
    """Config identifiers written beside every metric (what produced this row)."""
    from ackermann.core.params import surface_name

    return {
        "scenario": choices.get("scenario", "?"),
        "robot": choices.get("robot", "?"),
        "plant": choices.get("plant", "?"),
        "asymmetry": choices.get("asymmetry", "?"),
        "friction": float(cfg.friction),
        "surface": surface_name(float(cfg.friction)),
        "seed": int(cfg.seed),
    }


def simulate_task(cfg: Any) -> None:
    """``ackermann simulate``: run the configured scenario and write its results."""
    from hydra.core.hydra_config import HydraConfig

    from ackermann.core.scenarios import run_turn_test

    from . import output

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    try:
        setup = build_simulation(cfg)
    except UsageError as exc:
        output.mark_failed(run_dir, str(exc))
        print(f"ackermann simulate: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    ids = identifiers(cfg, dict(hc.runtime.choices))
    sim = setup.sim
    initial = setup.plant.initial_state(
        1, x=sim.x0, y=sim.y0, psi=sim.psi0, v_x=sim.v_x0, delta=sim.delta0
    )
    try:
        result = run_turn_test(setup.plant, setup.scenario, duration=sim.duration, initial=initial)
        output.write_turn_test(run_dir, result, ids, setup.plant)
    except Exception as exc:  # noqa: BLE001 (recorded, then reported on one line)
        output.mark_failed(run_dir, f"{type(exc).__name__}: {exc}")
        print(
            f"ackermann simulate: run failed: {type(exc).__name__}: {exc} (details in {run_dir})",
            file=sys.stderr,
        )
        raise SystemExit(1) from None
    print(f"run directory: {run_dir}")


TASKS = {"simulate": (simulate_task, "simulate", build_simulation)}
