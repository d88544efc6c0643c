"""Run a command's task under Hydra for real, after a pre-flight validation.

Pre-flight: the overrides are composed with Hydra's Compose API and every group is built
into its core object, so a bad key or value gives one line naming the key and the allowed
values, exit code 2, and no run directory. Only then does ``hydra.main`` run the task with
Hydra's run directory, ``.hydra/`` snapshot and logging.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import hydra
import yaml
from hydra import compose as hydra_compose
from hydra import initialize_config_module
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.errors import MissingConfigException, OverrideParseException
from omegaconf import DictConfig
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

from ackermann.conf.schema import register, unknown_key_message
from ackermann.core.geometry import MAX_OBSTACLES

from . import commands
from .errors import UsageError
from .files import disk_error
from .jobs import check_results_root, claim, output_closed, say_if_first_run

# the open-loop scenarios (no tracking law: only the plant's kernels compile); the same as
# ackermann.conf.assembly.OPEN_LOOP, here without importing the numerics (tested)
OPEN_LOOP = ("turn_test", "step_steer", "sine_with_dwell")

__all__ = ["UsageError", "compose", "composing", "run", "run_hydra", "split_args"]

CONFIG_MODULE = "ackermann.conf"
# Hydra flags that take a value / take none. They are not overrides: pre-flight skips them.
FLAGS_WITH_VALUE = {"--cfg", "-c", "--package", "-p", "--info", "-i", "--experimental-rerun"}
FLAGS_ALONE = {"--resolve", "--hydra-help"}
INFO_CHOICES = {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}
# Flags that would make Hydra run a config other than the one pre-flight checks.
UNSUPPORTED = {
    "--config-name": "the command picks its config",
    "-cn": "the command picks its config",
    "--config-path": "the command picks its config",
    "-cp": "the command picks its config",
    "--config-dir": "add config folders with hydra.searchpath=[file:///path/to/dir]",
    "-cd": "add config folders with hydra.searchpath=[file:///path/to/dir]",
    "--multirun": "use `ackermann sweep` for multiruns",
    "-m": "use `ackermann sweep` for multiruns",
    "--experimental-rerun": "it reruns into the recorded run directory, over a finished run",
    # Hydra's completion needs its own app script; ackermann's commands and options complete
    # through Typer's
    "--shell-completion": "for completion run `ackermann --install-completion` (bash, zsh, "
    "fish, PowerShell) once, then open a new shell",
    "-sc": "for completion run `ackermann --install-completion` (bash, zsh, fish, PowerShell) "
    "once, then open a new shell",
}


def override_key(override: str) -> str:
    """The key or group an override sets (``++hydra.run.dir=X`` -> ``hydra.run.dir``)."""
    return override.split("=", 1)[0].lstrip("+~")


def split_overrides(args: list[str]) -> tuple[list[str], bool]:
    """(overrides without Hydra's flags, whether a flag asks Hydra to only print)."""
    overrides, _, info_only = split_args(args)
    return overrides, info_only


def split_args(args: list[str]) -> tuple[list[str], list[str], bool]:
    """(overrides, Hydra's flags with their values, whether a flag asks Hydra to only print)."""
    overrides: list[str] = []
    flags: list[str] = []
    info_only = False
    # --flag=value is the same as --flag value
    args = [
        part for a in args for part in (a.split("=", 1) if a.startswith("-") and "=" in a else [a])
    ]
    i = 0
    while i < len(args):
        a = args[i]
        if a in UNSUPPORTED:
            raise UsageError(f"{a} is not supported here: {UNSUPPORTED[a]}")
        if override_key(a) == "hydra.mode":
            raise UsageError(
                f"{a} is not supported here: the command sets Hydra's mode (use "
                "`ackermann sweep` for multiruns)"
            )
        if a in FLAGS_WITH_VALUE:
            info_only = info_only or a in {"--cfg", "-c", "--info", "-i"}
            takes = a not in {"--info", "-i"} or (i + 1 < len(args) and args[i + 1] in INFO_CHOICES)
            flags.extend(args[i : i + (2 if takes else 1)])
            i += 2 if takes else 1
            continue
        if a in FLAGS_ALONE:
            info_only = info_only or a == "--hydra-help"
            flags.append(a)
            i += 1
            continue
        overrides.append(a)
        i += 1
    return overrides, flags, info_only


def compose(config_name: str, overrides: list[str]) -> DictConfig:
    """Compose a config as a run would see it (tests, pre-flight, scripts), made the current
    Hydra config so that ``${hydra:...}`` interpolations resolve."""
    with composing(config_name) as compose_one:
        return compose_one(overrides)


# config options that come with a package of their own, and how to get it
RAY_NEEDS = (
    "install Ray's launcher in an environment of its own: pip install -e '.[ray]' in a clone "
    "(it pins cloudpickle<3, which the joblib launcher's joblib cannot use)"
)
OPTIONAL_PLUGINS = {"hydra/launcher": {"ray": RAY_NEEDS, "ray_cluster": RAY_NEEDS}}


MAX_CONFIG_FILE = 1_000_000  # [bytes] a user's config file (a map: ~100 bytes an obstacle)


YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's, where installed


def check_map_size(path: Path, node: yaml.Node | None) -> None:
    """Refuse a map file (a YAML mapping with an ``obstacles`` list) of more than
    ``MAX_OBSTACLES`` obstacles."""
    if not isinstance(node, yaml.MappingNode):
        return
    for key, value in node.value:
        if (
            getattr(key, "value", None) == "obstacles"
            and isinstance(value, yaml.SequenceNode)
            and len(value.value) > MAX_OBSTACLES
        ):
            raise UsageError(
                f"{path}: {len(value.value)} obstacles; a map holds at most "
                f"{MAX_OBSTACLES} (the planner and the bumper rays visit "
                "each)"
            )


def check_user_configs(overrides: list[str]) -> None:
    """The config files a user's ``hydra.searchpath`` brings (the group options picked from
    it, e.g. a map) are read by Hydra in full, with every YAML alias expanded: refuse, before
    Hydra reads them, a file over MAX_CONFIG_FILE bytes or one with YAML anchors or aliases
    (an alias bomb of 400 bytes expands to gigabytes)."""
    chosen = [
        (override_key(o), o.split("=", 1)[1].strip())
        for o in overrides
        if "=" in o and "." not in override_key(o) and not override_key(o).startswith("hydra")
    ]  # group=option
    folders: list[str] = []
    for o in overrides:
        if override_key(o) == "hydra.searchpath" and "=" in o:
            value = o.split("=", 1)[1].strip().strip("[]")
            folders += [p.strip().strip("'\"") for p in value.split(",") if p.strip()]
    for folder in folders:
        if not folder.startswith("file://"):
            continue
        root = Path(folder.removeprefix("file://"))
        # what Hydra reads there: the options picked (and primary configs it could shadow)
        files = [root / group / f"{option}.yaml" for group, option in chosen]
        files += sorted(root.glob("*.yaml"))[:100] if root.is_dir() else []
        for path in (f for f in files if f.is_file()):
            size = path.stat().st_size
            if size > MAX_CONFIG_FILE:
                raise UsageError(
                    f"{path}: {size / 1e6:.1f} MB; config files of a search path "
                    f"may hold at most {MAX_CONFIG_FILE / 1e6:g} MB"
                )
            text = path.read_text(errors="replace")
            try:
                if any(
                    isinstance(t, (yaml.AliasToken, yaml.AnchorToken))
                    for t in yaml.scan(text, Loader=YAML_LOADER)
                ):
                    raise UsageError(
                        f"{path}: YAML anchors and aliases (& and *) are not "
                        "accepted in config files of a search path"
                    )
                # its syntax, nothing expanded; and a map's size, before Hydra reads it (it
                # takes seconds an obstacle hundred)
                check_map_size(path, yaml.compose(text, Loader=YAML_LOADER))
            except yaml.YAMLError as exc:
                first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise UsageError(f"{path}: not valid YAML ({first})") from None


class Composer:
    """``compose_one(overrides)`` of :func:`composing`, with the config ``groups`` it knows."""

    def __init__(
        self, config_name: str, groups: set[str], options: Callable[[str], list[str]]
    ) -> None:
        self.config_name = config_name
        self.groups = groups
        self.options = options

    def __call__(self, overrides: list[str]) -> DictConfig:
        for o in overrides:  # a run needs every group: deleting one ran on bare schema defaults
            key = o.split("=", 1)[0]
            if key.startswith("~") and key[1:] in self.groups and key[1:] != "hydra":
                group = key[1:]
                choices = "|".join(self.options(group))
                raise UsageError(
                    f"{o}: the {group} group cannot be deleted (every run needs "
                    f"one); pick an option instead: {group}={choices}"
                )
        try:
            cfg = hydra_compose(
                config_name=self.config_name, overrides=overrides, return_hydra_config=True
            )
        except Exception as exc:  # noqa: BLE001 (every composition error: one line)
            raise UsageError(describe_composition_error(exc, overrides, self.config_name)) from exc
        return as_run(cfg)


@contextmanager
def composing(config_name: str) -> Iterator[Composer]:
    """One Hydra initialization; yields ``compose_one(overrides)``, which composes (errors:
    UsageError, one line) and makes the result the current Hydra config. ``compose_one.groups``
    names the config groups (``robot``, ``plant``, ..., ``hydra``)."""
    register()
    GlobalHydra.instance().clear()
    try:
        with initialize_config_module(config_module=CONFIG_MODULE, version_base="1.3"):
            loader = GlobalHydra.instance().config_loader()
            yield Composer(
                config_name,
                set(loader.list_groups("")),
                lambda group: sorted(loader.get_group_options(group)),
            )
    finally:
        GlobalHydra.instance().clear()


def as_run(cfg: DictConfig) -> DictConfig:
    """Make ``cfg`` the current Hydra config, as in a run, so ``${hydra:...}`` interpolations
    (e.g. the config-group choices in ``residual.path``) resolve in pre-flight too."""
    HydraConfig.instance().set_config(cfg)
    return cfg


def describe_composition_error(
    exc: BaseException, overrides: list[str], config: str = "simulate"
) -> str:
    """One line for a Hydra/OmegaConf composition error, naming the key and what is allowed."""
    chain: list[BaseException] = []
    e: BaseException | None = exc
    while e is not None and len(chain) < 10:
        chain.append(e)
        e = e.__cause__ or e.__context__
    for err in chain:
        if isinstance(err, MissingConfigException):
            group = (err.missing_cfg_file or "").rpartition("/")[0]  # hydra/launcher/ray
            wanted = next(
                (
                    o.split("=", 1)[1]
                    for o in overrides
                    if o.lstrip("+~").split("=", 1)[0] == group and "=" in o
                ),
                "?",
            )
            options = ", ".join(sorted(err.options or [])) or "none"
            if group in OPTIONAL_PLUGINS and wanted in OPTIONAL_PLUGINS[group]:
                need = OPTIONAL_PLUGINS[group][wanted]
                return f"{group}={wanted}: not installed here ({need}); installed: {options}"
            if group and err.options:
                return f"{group}={wanted}: unknown option for '{group}'; choose one of: {options}"
            return _first_line(err)
        if isinstance(err, OverrideParseException):
            return f"cannot parse override: {_first_line(err)}"
        full_key = getattr(err, "full_key", None)
        text = str(err)
        if full_key and (
            isinstance(err, ConfigKeyError) or "not in '" in text or "is not in struct" in text
        ):
            return unknown_key_message(str(full_key), config)
        if full_key and isinstance(err, OmegaConfBaseException):
            msg = getattr(err, "msg", None) or _first_line(err)
            return f"{full_key}: {str(msg).splitlines()[0]}"
    return _first_line(exc)


# a launcher's error that a setting of ours answers: (what its message says, the setting)
LAUNCHER_HINTS = (
    (
        "object_store_memory must not be provided",
        "to join a running Ray cluster use hydra/launcher=ray_cluster (or add "
        "+hydra.launcher.ray.init.object_store_memory=null)",
    ),
)


def launcher_hint(message: str) -> str:
    """`` (what to do)`` for a launcher's error that one of our settings answers, else ""."""
    for said, hint in LAUNCHER_HINTS:
        if said in message:
            return f" ({hint})"
    return ""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.split("\n")[0] if text else type(exc).__name__


def run(command: str, args: list[str]) -> int:
    """Validate, then run ``command``'s task under ``hydra.main``; returns the exit code."""
    spec = commands.task(command)
    try:
        overrides, flags, info_only = split_args(args)
        check_results_root()
        check_user_configs(overrides)
        cfg = compose(spec.config_name, overrides)
        if not info_only:
            try:
                spec.build(as_run(cfg))
                run_dir = Path(str(cfg.hydra.run.dir))
            except OmegaConfBaseException as exc:  # e.g. an interpolation that cannot resolve
                raise UsageError(
                    describe_composition_error(exc, overrides, spec.config_name)
                ) from exc
            # the run's directory, claimed now (Hydra would compute its timestamp anew), once
            # it is known that Hydra can be given it
            given = [o for o in overrides if override_key(o) == "hydra.run.dir"]
            hydra_path(run_dir, "hydra.run.dir" if given else "ACKERMANN_RESULTS")
            run_dir = claim(run_dir, "hydra.run.dir", unique=not given)
            overrides = [o for o in overrides if o not in given]
            args = [*overrides, f"hydra.run.dir={hydra_path(run_dir, 'hydra.run.dir')}", *flags]
    except UsageError as exc:
        print(f"ackermann {command}: {exc}", file=sys.stderr)
        return 2
    if not info_only:
        say_if_first_run(command, kernel_families(command, cfg))
    return run_hydra(spec.task, spec.config_name, args)


def kernel_families(command: str, cfg: DictConfig) -> tuple[str, ...]:
    """The compiled kernel families a run of ``command`` with ``cfg`` waits for."""
    if command == "identify":
        return ("identification",)
    kind = cfg.scenario.get("kind") if "scenario" in cfg else None
    if command == "simulate" and kind == "identification":
        return ("excitation",)
    if command == "simulate" and kind in OPEN_LOOP:
        return ("plant",)
    return ("closed loop",)


def hydra_path(path: Path, key: str) -> str:
    """``path`` as one quoted Hydra override value; where it cannot be one, UsageError naming
    ``key`` (the setting it came from: called before the directory is claimed)."""
    try:
        return quote(str(path))
    except UsageError as exc:
        raise UsageError(f"{key}: {exc}") from None


def quote(value: str) -> str:
    """``value`` as one quoted Hydra override value (commas, spaces and '=' kept as text)."""
    if "\\" in value or "${" in value:
        raise UsageError(
            f"{value}: a results path with a backslash or '${{' cannot be given "
            "to Hydra (it reads them as escapes and interpolations); choose one "
            "without"
        )
    if "'" not in value:
        return f"'{value}'"
    if '"' not in value:
        return f'"{value}"'
    raise UsageError(f"{value}: a path with both kinds of quote cannot be given to Hydra")


def run_hydra(task: Callable[[Any], Any], config_name: str, args: list[str]) -> int:
    """Run ``task`` under ``hydra.main`` with command-line ``args``; returns the exit code."""
    register()
    main = hydra.main(
        version_base="1.3", config_path=f"pkg://{CONFIG_MODULE}", config_name=config_name
    )(task)
    saved = sys.argv
    sys.argv = ["ackermann", *args]
    # Hydra's own errors (its files on a full disk, a launcher that fails) come back to here
    # as exceptions, not as Hydra's printed stack trace
    full_error = os.environ.get("HYDRA_FULL_ERROR")  # a user's own "1" keeps Hydra's trace
    os.environ["HYDRA_FULL_ERROR"] = "1"
    try:
        main()
    except SystemExit as exc:
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else 1)
    except BrokenPipeError:  # a line to stdout whose reader went away (`... | head`)
        output_closed()
        return 141
    except OSError as exc:  # Hydra's own files (.hydra/, the log) on a full or read-only disk
        where = exc.filename or "the results directory"
        print(
            f"ackermann: {disk_error(exc, where)} (Hydra writing the run's .hydra/ files)",
            file=sys.stderr,
        )
        return 1
    except (KeyboardInterrupt, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 (Hydra's or a launcher's error: one line)
        if full_error == "1":  # asked for: the whole trace
            raise
        print(
            f"ackermann: Hydra could not run the job: {type(exc).__name__}: {_first_line(exc)}"
            + launcher_hint(str(exc)),
            file=sys.stderr,
        )
        return 1
    finally:
        sys.argv = saved
        if full_error is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = full_error
    return 0
