"""``ackermann identify LOG``: fit the robot's asymmetry parameters to its log and write, in the
run directory:

  ``asymmetry/<identify.name>.yaml`` the asymmetry group with the fitted values the log pins
      down (every other key as the config gave it, the fit's value in a comment), usable as
      ``ackermann simulate hydra.searchpath=[file://RUN_DIR] asymmetry=<name>``;
  ``identify.csv`` one row per fitted parameter: its config key, value, 95% interval, whether
      the log pins it down, and why not;
  ``fit.csv`` the residual rms per measured channel;
  ``identify.png/.svg`` the measured signals against the identified model's;
  ``metrics.csv`` (last: marks the run complete) the fitted values in one row.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from ackermann.conf.identify_setup import IdentifySetup, build_identification
from ackermann.core.identification import Identification, identify
from ackermann.core.params import AsymmetryParams, ParameterError, field_names

from . import figures
from .errors import UsageError
from .files import one_row, write_atomic, write_csv
from .jobs import run_task, say

IDENTIFY_COLUMNS = [
    "parameter",
    "value",
    "ci_low",
    "ci_high",
    "identifiable",
    "std_error",
    "start",
    "unit",
    "reason",
    "segments",
]
FIT_COLUMNS = ["channel", "rms", "unit", "samples"]
PANELS = ("delta", "psi", "v_x", "yaw_rate", "x", "y")  # the figure's channels, in order


def run_identification(setup: IdentifySetup) -> Identification:
    """Fit the setup's parameters to its log, printing each stage."""
    try:
        return identify(
            setup.log,
            setup.robot,
            setup.asymmetry,
            setup.ground,
            setup.plant_kind,
            setup.settings,
            say=say,
        )
    except ParameterError as exc:
        raise UsageError(f"identify.{exc}") from None


def asymmetry_yaml(result: Identification, setup: IdentifySetup) -> str:
    """The asymmetry group file: every key, each fitted one with its interval."""
    fitted = {e.name: e for e in result.estimates}
    lines = [
        f"# Asymmetry identified by `ackermann identify` from {setup.log.path}",
        f"# ({setup.plant_kind} plant, {result.segments} segments, {result.samples} samples).",
        f"# Use: ackermann simulate hydra.searchpath=[file://RUN_DIR] asymmetry={setup.name}",
    ]
    for name in field_names(AsymmetryParams):
        value = getattr(result.asymmetry, name)
        text = "null" if value is None else f"{float(value):.10g}"
        e = fitted.get(name)
        if e is None:
            note = "not fitted: as the config gave it"
        elif not math.isfinite(e.ci_low):
            note = f"not fitted ({e.reason}): kept at {e.start:g}"
        elif not e.identifiable and value != e.start:
            note = (
                f"the mean of both sides: the fit's {e.value:.6g} [{e.ci_low:.6g}, "
                f"{e.ci_high:.6g}] is NOT pinned down ({e.reason}), the two sides' mean is"
            )
        else:
            note = f"95% interval [{e.ci_low:.6g}, {e.ci_high:.6g}]"
            if not e.identifiable:
                note = (
                    f"kept at the start: the fit's {e.value:.6g} {note} is NOT pinned down "
                    f"({e.reason})"
                )
        lines.append(f"{name}: {text}  # {note}")
    lines += [f"# {note}" for note in result.notes]
    if "friction" in fitted and fitted["friction"].identifiable:
        e = fitted["friction"]
        lines.append(
            f"# friction (mu) fitted {e.value:.6g} [{e.ci_low:.6g}, {e.ci_high:.6g}]: give it as "
            f"friction={e.value:.4g}"
        )
    return "\n".join(lines) + "\n"


def figure(result: Identification, ids: dict[str, Any]) -> Any:
    """Measured against the identified model's signals, one panel a channel."""
    plt = figures.pyplot()
    shown = [c for c in PANELS if c in result.signals][:4] or list(result.signals)[:4]
    fig, axes = plt.subplots(
        len(shown), 1, figsize=(7.2, 1.6 + 1.5 * len(shown)), sharex=True, layout="constrained"
    )
    axes = np.atleast_1d(axes)
    units = {c: unit for c, (_, _, unit) in result.fit.items()}
    for ax, channel in zip(axes, shown, strict=True):
        measured, simulated = result.signals[channel]
        scale, unit = (180 / math.pi, "deg") if units[channel] == "rad" else (1.0, units[channel])
        if units[channel] == "rad/s":
            scale, unit = 180 / math.pi, "deg/s"
        ax.plot(result.t, scale * measured, ".", ms=1.2, color="0.55", label="measured")
        ax.plot(result.t, scale * simulated, "-", lw=0.8, color="#1f77b4", label="identified model")
        rms = result.fit[channel][0] * scale
        ax.set_ylabel(f"{channel} [{unit}]")
        ax.set_title(f"{channel}: residual rms {rms:.3g} {unit}", fontsize=8, loc="left")
    axes[0].legend(loc="upper right", markerscale=6)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(
        f"Identified from {Path(str(ids['log'])).name} ({ids['plant']} plant; "
        f"{result.segments} segments of multiple shooting)",
        fontsize=9,
    )
    return fig


def write_identification(run_dir: Path, result: Identification, setup: IdentifySetup) -> None:
    """The run's files (module docstring), metrics.csv last."""
    folder = run_dir / "asymmetry"
    folder.mkdir(parents=True, exist_ok=True)
    text = asymmetry_yaml(result, setup)
    write_atomic(folder / f"{setup.name}.yaml", lambda tmp: tmp.write_text(text))
    rows: dict[str, list[Any]] = {c: [] for c in IDENTIFY_COLUMNS}
    for e in result.estimates:
        for column, value in zip(
            IDENTIFY_COLUMNS,
            (
                e.key,
                e.value,
                e.ci_low,
                e.ci_high,
                e.identifiable,
                e.std_error,
                e.start,
                e.unit,
                e.reason,
                e.segments,
            ),
            strict=True,
        ):
            rows[column].append(value)
    write_csv(run_dir / "identify.csv", rows)
    fit: dict[str, list[Any]] = {c: [] for c in FIT_COLUMNS}
    for channel, (rms, samples, unit) in result.fit.items():
        for column, value in zip(FIT_COLUMNS, (channel, rms, unit, samples), strict=True):
            fit[column].append(value)
    write_csv(run_dir / "fit.csv", fit)
    ids = {"log": setup.log.path, "plant": setup.plant_kind}
    figures.save(figure(result, ids), run_dir / "identify")
    metrics: dict[str, Any] = {e.name: e.value for e in result.estimates}
    metrics.update({f"rms_{c}": rms for c, (rms, _, _) in result.fit.items()})
    metrics.update(
        {
            "identifiable": sum(e.identifiable for e in result.estimates),
            "fitted": len(result.estimates),
            "segments": result.segments,
            "samples": result.samples,
            "log_duration": setup.log.duration,
            "seconds": result.seconds,
            "plant": setup.plant_kind,
            "log": setup.log.path,
        }
    )
    write_csv(run_dir / "metrics.csv", one_row(metrics))


def report(result: Identification, setup: IdentifySetup, run_dir: Path) -> None:
    """The fitted values, a line each, and how to use them."""
    for e in result.estimates:
        if math.isfinite(e.ci_low):
            line = f"  {e.key} = {e.value:.5g} {e.unit} [{e.ci_low:.5g}, {e.ci_high:.5g}]"
        else:
            line = f"  {e.key}: kept at {e.start:.5g} {e.unit}"
        if not e.identifiable:
            written = getattr(result.asymmetry, e.name, None)
            kept = (
                f"; {setup.name}.yaml has {float(written):.5g}"
                if math.isfinite(e.ci_low) and written is not None
                else ""
            )
            line += f"  (not pinned down: {e.reason}{kept})"
        print(line)
    for note in result.notes:
        print(f"  note: {note}")
    print(
        f"identified in {result.seconds:.1f} s; use it: ackermann simulate "
        f"hydra.searchpath=[file://{run_dir.resolve()}] asymmetry={setup.name}"
    )


def identify_task(cfg: DictConfig) -> None:
    """``ackermann identify``: fit, write the run directory."""

    def work(run_dir: Path, picked: dict[str, Any]) -> None:
        setup = build_identification(cfg)
        result = run_identification(setup)
        write_identification(run_dir, result, setup)
        report(result, setup, run_dir)

    run_task("identify", work)


def identify_sweep_job_task(cfg: DictConfig) -> str:  # pragma: no cover (not sweepable)
    raise UsageError("identify runs one log a run; sweeps run simulate or train-residual")
