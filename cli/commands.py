"""The command registry: what ``ackermann <command>`` runs, named by ``"module:function"``
strings and resolved with importlib when used, so that nothing here (and nothing that reads
the registry: the runner, the sweep) imports the commands' modules.

Each command has its Hydra task and primary config, the pre-flight builder of a run
(validates and builds everything, plans the reference), the task of one sweep job, and the
check of one sweep point (validates everything; the reference is planned by the job, where a
course the planner cannot solve fails that job alone).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


def resolve(ref: str) -> Callable[..., Any]:
    """The function named by ``"package.module:function"``."""
    module, _, name = ref.partition(":")
    function: Callable[..., Any] = getattr(importlib.import_module(module), name)
    return function


@dataclass(frozen=True)
class Command:
    """One command of the registry (the callables by name; see the module docstring)."""

    config_name: str
    task_ref: str
    build_ref: str
    sweep_job_ref: str
    check_ref: str
    seed_draws_ref: str = ""  # what in a checked point draws from ``seed`` ("": not known)

    @property
    def task(self) -> Callable[[Any], Any]:
        return resolve(self.task_ref)

    @property
    def build(self) -> Callable[[Any], Any]:
        return resolve(self.build_ref)

    @property
    def sweep_job(self) -> Callable[[Any], Any]:
        return resolve(self.sweep_job_ref)

    @property
    def check(self) -> Callable[[Any], Any]:
        return resolve(self.check_ref)

    @property
    def seed_draws(self) -> Callable[[Any], list[str]] | None:
        return resolve(self.seed_draws_ref) if self.seed_draws_ref else None


_CLI = "ackermann.cli"
COMMANDS: dict[str, Command] = {
    "simulate": Command(
        config_name="simulate",
        task_ref=f"{_CLI}.tasks:simulate_task",
        build_ref="ackermann.conf.assembly:build_simulation",
        sweep_job_ref=f"{_CLI}.tasks:sweep_job_task",
        check_ref="ackermann.conf.assembly:check_simulation",
        seed_draws_ref=f"{_CLI}.tasks:seed_draws",
    ),
    "train-residual": Command(
        config_name="train_residual",
        task_ref=f"{_CLI}.train:train_residual_task",
        build_ref="ackermann.conf.train_setup:build_training",
        sweep_job_ref=f"{_CLI}.train:train_sweep_job_task",
        check_ref="ackermann.conf.train_setup:build_training",
    ),
    "identify": Command(
        config_name="identify",
        task_ref=f"{_CLI}.identify:identify_task",
        build_ref="ackermann.conf.identify_setup:build_identification",
        sweep_job_ref=f"{_CLI}.identify:identify_sweep_job_task",
        check_ref="ackermann.conf.identify_setup:build_identification",
    ),
}
CONFIG_COMMANDS = {c.config_name: name for name, c in COMMANDS.items()}  # config -> command


def task(command: str) -> Command:
    """The :class:`Command` behind ``ackermann <command>`` (KeyError if there is none)."""
    return COMMANDS[command]
