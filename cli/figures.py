"""Figures of a run from result objects: the turn test, the closed loop (the paper's Figs 10
and 11), training (Fig. 8), and what the figure modules share (saving, metric labels).
Functions return matplotlib figures; :func:`save` writes them (PNG for viewing, SVG for
papers). Nothing here calls ``plt.show()``."""

from __future__ import annotations

import csv
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ackermann.core.geometry import ObstacleMap
from ackermann.core.manoeuvres import MANOEUVRES
from ackermann.core.params import surface_name
from ackermann.core.residual import TARGETS, feature_set_name
from ackermann.core.scenarios import DIRECTIONS, ClosedLoopResult, TurnTestResult
from ackermann.core.training import TrainResult

from .files import write_atomic

COLORS = {"left": "#1f77b4", "right": "#d62728"}


def pyplot() -> Any:
    # its font cache, built on first use, would log an INFO line into every run's output
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    import matplotlib  # noqa: PLC0415 (matplotlib: heavy)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415 (matplotlib: heavy)

    plt.rcParams.update(
        {
            "font.size": 9,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "legend.fontsize": 8,
            "savefig.dpi": 200,
        }
    )
    return plt


def save(fig: Any, stem: Path, dpi: float | None = None) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg``; returns the paths. One raster draw solves the
    layout and gives the PNG (written from the canvas, not drawn again); the SVG keeps that
    layout."""
    plt = pyplot()
    fig.set_dpi(dpi or plt.rcParams["savefig.dpi"])
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())
    png, svg = stem.with_suffix(".png"), stem.with_suffix(".svg")
    write_atomic(png, lambda tmp: plt.imsave(tmp, image, format="png", pil_kwargs=FAST_PNG))
    fig.set_layout_engine("none")  # both files share the layout just drawn
    write_atomic(svg, lambda tmp: fig.savefig(tmp, format="svg"))
    plt.close(fig)
    return [png, svg]


def ground_words(ids: dict[str, Any]) -> str:
    """The ground of a run as a title says it. Table 5's surface name (which ties the ground's
    unevenness to μ) only on that ground, ``surface=table5``; on a flat floor μ is the tires'
    adhesion limit alone; the no-slip plant never slides, so neither acts on it."""
    mu = f"μ={float(ids['friction']):g}"
    uneven = str(ids.get("unevenness", "?"))
    name = surface_name(float(ids["friction"]))
    if uneven == "table5":
        ground = f"{mu}, surface=table5" + (f" (Table 5: {name})" if name != "custom" else "")
    elif uneven == "flat":
        ground = f"{mu} (adhesion limit), flat floor"
    else:
        ground = f"{mu}, surface={uneven}"
    if ids.get("plant") == "kinematic":
        ground = ground.replace(" (adhesion limit)", "") + " (neither acts on the no-slip plant)"
    return ground


def turn_test_figure(result: TurnTestResult, ids: dict[str, Any], misalignment: float = 0.0) -> Any:
    """Paths of the left and right turns, steering angle and speed over time; with a steering
    misalignment [rad], the wheels' angle δ + misalignment too (what the turn follows)."""
    plt = pyplot()
    traj = result.trajectory
    fig = plt.figure(figsize=(7.0, 3.6), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.1, 1.0])
    ax_path = fig.add_subplot(grid[:, 0])
    ax_delta = fig.add_subplot(grid[0, 1])
    ax_speed = fig.add_subplot(grid[1, 1], sharex=ax_delta)
    radii = {"left": result.radius_left, "right": result.radius_right}
    for b, d in enumerate(DIRECTIONS):
        ax_path.plot(
            traj.state("x")[:, b],
            traj.state("y")[:, b],
            color=COLORS[d],
            label=f"{d} turn, R = {radii[d]:.4f} m",
        )
        ax_delta.plot(traj.t, np.degrees(traj.state("delta")[:, b]), color=COLORS[d], label=d)
        if misalignment:
            ax_delta.plot(
                traj.t,
                np.degrees(traj.state("delta")[:, b] + misalignment),
                "--",
                color=COLORS[d],
                lw=0.9,
                label=f"{d}: δ + misalignment",
            )
        ax_speed.plot(traj.t, traj.state("v_x")[:, b], color=COLORS[d], label=d)
    ax_path.plot([traj.state("x")[0, 0]], [traj.state("y")[0, 0]], "ko", ms=4, label="start")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_title(f"Paths ($|R_L - R_R|\\,/\\,R$ = {result.radius_asymmetry:.3g})", fontsize=9)
    ax_path.legend(
        loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2, frameon=False, fontsize=7
    )  # below the circles, never on them
    ax_delta.set_ylabel("steering angle δ [deg]")
    ax_delta.legend(loc="best", fontsize=6)
    ax_speed.set_ylabel("speed $V_x$ [m/s]")
    ax_speed.set_xlabel("time t [s]")
    ax_speed.legend(loc="best")
    fig.suptitle(  # two lines: the ground's words would not fit the width beside the rest
        f"Turn test: plant={ids['plant']}, asymmetry={ids['asymmetry']}\n{ground_words(ids)}",
        fontsize=10,
    )
    return fig


FAST_PNG = {"compress_level": 3}  # zlib level: files ~10% larger, written ~3x faster
MAX_POINTS = 1200  # per plotted line: more than one per pixel column at paper size


def thin(n: int) -> slice:
    """Every k-th sample so that a line has at most MAX_POINTS points (keeps the last one)."""
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def obstacles(ax: Any, obstacle_map: ObstacleMap) -> None:
    if obstacle_map.bounds is not None:
        x0, y0, x1, y1 = obstacle_map.bounds
        ax.plot(
            [x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.35", lw=1.5, label="arena walls"
        )
    for ob in obstacle_map.obstacles:
        outline = ob.outline
        ax.fill(outline[:, 0], outline[:, 1], color="0.75", ec="0.35", lw=0.8, zorder=1)
        ax.text(*ob.label_point, ob.name, ha="center", va="center", fontsize=8, zorder=5)


def _trajectory(ax: Any, result: ClosedLoopResult, ids: dict[str, Any]) -> None:
    run = result.run
    k = thin(len(run.t))
    obstacles(ax, result.obstacle_map)
    # over the path: visible where the robot tracks it
    ax.plot(
        result.references[k, 0, 0],
        result.references[k, 0, 1],
        "--",
        color="0.1",
        lw=0.9,
        label="reference",
        zorder=4,
    )
    x, y = run.state("x")[k, 0], run.state("y")[k, 0]
    legs = result.legs[k]
    for leg, color in (("outbound", "#1f77b4"), ("return", "#ff7f0e"), ("home", "#2ca02c")):
        mask = legs == leg
        moved = float(np.hypot(np.ptp(x[mask]), np.ptp(y[mask]))) if mask.any() else 0.0
        if moved > 0.01:  # a leg the robot stands still in draws nothing: no legend entry
            ax.plot(
                np.where(mask, x, np.nan),
                np.where(mask, y, np.nan),
                color=color,
                lw=1.4,
                label=f"robot (CG), {leg}",
            )
    s, g = result.obstacle_map.start, result.obstacle_map.goal
    ax.plot(*s, "o", color="#2ca02c", ms=7, label="start / home", zorder=6)
    ax.plot(*g, "*", color="#d62728", ms=11, label="goal", zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"(a) Trajectory and obstacles ({ids['map']})", fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)


def _error(ax: Any, result: ClosedLoopResult) -> None:
    k = thin(len(result.run.t))
    t = result.run.t[k]
    ax.plot(t, result.error[k] * 100, color="#1f77b4", lw=1.0, label="tracking error (eq. 14)")
    ax.axvline(result.reference.goal_time, color="#d62728", ls=":", lw=1, label="at goal")
    ax.axvline(result.reference.arrival_time, color="#2ca02c", ls=":", lw=1, label="home")
    m = result.metrics
    ax.set_title(
        f"(b) Tracking error: RMS {m['rms_error'] * 100:.2f} cm, "
        f"steady {m['rms_error_steady'] * 100:.2f} cm",
        fontsize=9,
    )
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("error [cm]")
    ax.legend(loc="upper right")


def _reference_panels(axes: Any, result: ClosedLoopResult) -> None:
    k = thin(len(result.run.t))
    t = result.run.t[k]
    ref = result.references[k, 0]
    # (symbol [unit], words, column of the reference)
    labels = [
        ("$\\dot{x}_{ref}$ [m/s]", "reference velocity, x", 2),
        ("$\\dot{y}_{ref}$ [m/s]", "reference velocity, y", 3),
        ("$\\ddot{x}_{ref}$ [m/s²]", "reference acceleration, x", 4),
        ("$\\ddot{y}_{ref}$ [m/s²]", "reference acceleration, y", 5),
    ]
    for ax, (label, words, j) in zip(axes.ravel(), labels, strict=True):
        ax.plot(t, ref[:, j], color="#9467bd", lw=1.0, label=words)
        ax.set_ylabel(label)
        ax.set_xlabel("time t [s]")
        ax.legend(loc="upper right", fontsize=7)


def _positions(ax: Any, result: ClosedLoopResult) -> None:
    run = result.run
    k = thin(len(run.t))
    t = run.t[k]
    ax.plot(t, run.state("x")[k, 0], color="#1f77b4", label="x (robot)")
    ax.plot(t, run.state("y")[k, 0], color="#ff7f0e", label="y (robot)")
    ax.plot(t, result.references[k, 0, 0], "--", color="k", lw=0.9, label="x reference", zorder=3)
    ax.plot(t, result.references[k, 0, 1], ":", color="k", lw=0.9, label="y reference", zorder=3)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position [m]")
    ax.set_title("(d) Robot x and y positions", fontsize=9)
    ax.legend(loc="upper right")


def closed_loop_figures(
    result: ClosedLoopResult, ids: dict[str, Any]
) -> tuple[Any, dict[str, list]]:
    """The paper's Fig. 10/11 as one composite, and the axes of each panel (a)-(d)."""
    plt = pyplot()
    title = f"plant={ids['plant']}, asymmetry={ids['asymmetry']}, {ground_words(ids)}"
    fig = plt.figure(figsize=(11.0, 8.0), layout="constrained")
    grid = fig.add_gridspec(3, 4, height_ratios=[1.4, 1.0, 1.0])
    ax_a = fig.add_subplot(grid[0, :2])
    _trajectory(ax_a, result, ids)
    ax_b = fig.add_subplot(grid[0, 2:])
    _error(ax_b, result)
    axes = np.array(
        [
            [fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])],
            [fig.add_subplot(grid[2, 0]), fig.add_subplot(grid[2, 1])],
        ]
    )
    _reference_panels(axes, result)
    axes[0, 0].set_title("(c) Reference velocity and acceleration", fontsize=9, loc="left")
    ax_d = fig.add_subplot(grid[1:, 2:])
    _positions(ax_d, result)
    fig.suptitle(f"Closed loop on '{ids['map']}': {title}", fontsize=11)
    panels = {
        "fig_a_trajectory": [ax_a],
        "fig_b_error": [ax_b],
        "fig_c_reference": list(axes.ravel()),
        "fig_d_positions": [ax_d],
    }
    return fig, panels


def save_with_panels(fig: Any, stem: Path, panels: dict[str, list]) -> list[Path]:
    """Write the composite (PNG + SVG) and each panel as a PNG cut from the same rendering
    (one draw instead of one per panel: the panels look exactly as in the composite)."""
    plt = pyplot()
    dpi = plt.rcParams["savefig.dpi"]
    fig.set_dpi(dpi)
    fig.canvas.draw()
    image = np.asarray(fig.canvas.buffer_rgba())
    height = image.shape[0]
    renderer = fig.canvas.get_renderer()
    paths = []
    for name, axes in panels.items():
        boxes = [ax.get_tightbbox(renderer) for ax in axes]
        x0 = max(int(min(b.x0 for b in boxes)) - 6, 0)
        x1 = min(int(max(b.x1 for b in boxes)) + 6, image.shape[1])
        y0 = max(int(height - max(b.y1 for b in boxes)) - 6, 0)
        y1 = min(int(height - min(b.y0 for b in boxes)) + 6, height)
        crop = np.ascontiguousarray(image[y0:y1, x0:x1])
        path = stem.parent / f"{name}.png"

        def write(tmp: Path, crop: np.ndarray = crop) -> None:
            plt.imsave(tmp, crop, format="png", pil_kwargs=FAST_PNG)

        write_atomic(path, write)
        paths.append(path)
    png = stem.with_suffix(".png")
    write_atomic(png, lambda tmp: plt.imsave(tmp, image, format="png", pil_kwargs=FAST_PNG))
    svg = stem.with_suffix(".svg")
    fig.set_layout_engine("none")  # keep the layout just drawn: the SVG matches the PNG
    write_atomic(svg, lambda tmp: fig.savefig(tmp, format="svg"))
    plt.close(fig)
    return [*paths, png, svg]


SWEEP_METRICS = (
    "rms_error",
    "rms_error_steady",
    "max_error",
    "a_lat_oscillation",
    "min_clearance",
    "turn_radius_asymmetry",
    "validation_loss",
    "r2_mean",
)
# a CSV column as a reader reads it: (words, unit); figures never show a raw column name
METRIC_LABELS = {
    "rms_error": ("RMS tracking error", "m"),
    "rms_error_steady": ("steady RMS tracking error", "m"),
    "max_error": ("largest tracking error", "m"),
    "mean_error": ("mean tracking error", "m"),
    "final_error": ("final tracking error", "m"),
    "min_clearance": ("smallest clearance to an obstacle", "m"),
    "a_lat_rms": ("RMS lateral acceleration", "m/s²"),
    "a_lat_oscillation": ("lateral-acceleration oscillation", "m/s²"),
    "turn_radius_left": ("left turn radius $R_L$", "m"),
    "turn_radius_right": ("right turn radius $R_R$", "m"),
    "turn_radius_asymmetry": ("turn-radius asymmetry $|R_L - R_R|\\,/\\,R$", "-"),
    "validation_loss": ("validation loss (MSE, z-scored)", "-"),
    "best_validation_loss": ("best validation loss (MSE, z-scored)", "-"),
    "r2_mean": ("test R² (mean of 4 residuals)", "-"),
    "first_collision_time": ("time of the first contact", "s"),
    "steer_saturation": ("share of time at the steering limit", "-"),
    "sim_time": ("simulation wall time", "s"),
}


def _manoeuvre_labels() -> dict[str, tuple[str, str]]:
    """Each side of every manoeuvre's metrics, and their asymmetry index, in words."""
    out = {}
    for manoeuvre in MANOEUVRES.values():
        for metric, (words, unit) in manoeuvre.LABELS.items():
            out[f"{metric}_left"] = (f"{words}, left", unit)
            out[f"{metric}_right"] = (f"{words}, right (mirrored)", unit)
            out[f"{metric}_asymmetry"] = (f"{words}: left/right index", "-")
    return out


METRIC_LABELS = {**_manoeuvre_labels(), **METRIC_LABELS}
METRIC_UNITS = {m: unit for m, (_, unit) in METRIC_LABELS.items()}


def metric_words(metric: str) -> str:
    """A metric's name in words (no unit), e.g. ``rms_error_steady`` -> "steady RMS
    tracking error"; a column without an entry reads with its underscores as spaces."""
    return METRIC_LABELS.get(metric, (metric.replace("_", " "), ""))[0]


def metric_label(metric: str, unit: str | None = None) -> str:
    """A metric as an axis label: its words and unit, e.g. "steady RMS tracking error [m]"
    (``unit`` given: the unit it is drawn in, e.g. "cm")."""
    unit = unit or unit_of(metric)
    return f"{metric_words(metric)} [{unit}]" if unit else metric_words(metric)


def unit_of(metric: str) -> str:
    return METRIC_UNITS.get(metric, "")


def key_label(key: str) -> str:
    """A swept key as an axis label, e.g. ``asymmetry.steer_misalignment_deg`` -> "steer
    misalignment [deg]", with its unit where the key's name gives it."""
    name = key.rsplit(".", 1)[-1]
    unit = (
        "-"
        if key in ("friction", "seed")
        or name.startswith(("rear_stiffness", "steer_gain", "drive_torque"))
        else "deg"
        if name.endswith("_deg")
        else "s"
        if name.endswith(("dead_time", "time_constant", "_left", "_right")) and "time" in name
        else "kg"
        if name == "mass"
        else "V"
        if "voltage" in name
        else "m"
        if name in ("initial_offset", "track", "wheelbase", "wheel_radius")
        else "rad"
        if name == "initial_heading_offset"
        else ""
    )
    if name == "duration":
        unit = "s"
    # the key's own name in words (its group and unit suffix dropped): it reads across a panel
    label = "friction μ" if key == "friction" else name.removesuffix("_deg").replace("_", " ")
    return f"{label} [{unit}]" if unit else label


def read_columns(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns ``names`` of a CSV as float arrays (numpy's C reader: ~15 ms for 10^4 rows,
    and no pandas import for a sweep's summary)."""
    with path.open() as fh:
        header = next(csv.reader(fh))
    columns = [header.index(n) for n in names]
    data = np.loadtxt(path, delimiter=",", quotechar='"', skiprows=1, usecols=columns, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


# per-period residuals are small: shown in µm, mm, mrad, mm/s
_RESIDUAL_AXES = {
    "d_long": ("longitudinal", "µm", 1e6),
    "d_lat": ("lateral", "mm", 1e3),
    "d_psi": ("heading", "mrad", 1e3),
    "d_vx": ("speed", "mm/s", 1e3),
}


def training_figure(result: TrainResult, features: tuple[str, ...], choices: dict[str, Any]) -> Any:
    """Fig. 8: training and validation loss per epoch, and predicted against actual one-step
    residuals on the test split (held-out trajectories), with R^2 and normalized MSE."""
    plt = pyplot()
    fig = plt.figure(figsize=(7.2, 4.4), layout="constrained")
    grid = fig.add_gridspec(2, 3, width_ratios=[1.2, 1.0, 1.0])
    ax_loss = fig.add_subplot(grid[:, 0])
    h = result.history
    ax_loss.semilogy(h["epoch"], h["train_loss"], label="training", color="#1f77b4")
    if np.isfinite(np.asarray(h["validation_loss"], float)).any():
        ax_loss.semilogy(h["epoch"], h["validation_loss"], label="validation", color="#d62728")
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("MSE of z-scored residuals [-]")
    ax_loss.set_title("(a) loss", loc="left", fontsize=9)
    ax_loss.legend()
    m = result.metrics
    every = thin(len(result.test_targets))
    for i, name in enumerate(TARGETS):
        ax = fig.add_subplot(grid[i // 2, 1 + i % 2])
        label, unit, scale = _RESIDUAL_AXES[name]
        y = result.test_targets[every, i] * scale
        p = result.test_predictions[every, i] * scale
        ax.scatter(
            y,
            p,
            s=2,
            alpha=0.3,
            color="#1f77b4",
            rasterized=True,
            label=f"R² {m[f'r2_{name}']:.3f}\nnMSE {m[f'nmse_{name}']:.3f}",
        )
        lo, hi = float(min(y.min(), p.min())), float(max(y.max(), p.max()))
        ax.plot([lo, hi], [lo, hi], color="0.3", lw=0.8, ls="--")
        ax.set_xlabel(f"actual [{unit}]")
        ax.set_ylabel(f"predicted [{unit}]")
        ax.set_title(f"({'bcde'[i]}) {label} residual", loc="left", fontsize=9)
        ax.legend(loc="upper left", handlelength=0, handletextpad=0, markerscale=0)
    set_name = f"{feature_set_name(features) or 'custom'} ({len(features)})"
    fig.suptitle(
        f"Residual network, {set_name} features, plant={choices.get('plant', '?')} "
        f"asymmetry={choices.get('asymmetry', '?')}: test R² {m['r2_mean']:.3f} "
        f"(mean of 4)",
        fontsize=9,
    )
    return fig


def excitation_figure(result: Any, ids: dict[str, Any]) -> Any:
    """scenario=identification: the steering angle against its reference, the commands, and
    the speed over the log."""
    plt = pyplot()
    run = result.run
    fig, axes = plt.subplots(3, 1, figsize=(7.2, 5.6), sharex=True, layout="constrained")
    t = run.t
    axes[0].plot(t, np.degrees(result.reference), color="0.5", lw=0.9, label="reference")
    axes[0].plot(
        t, np.degrees(run.state("delta")[:, 0]), color=COLORS["left"], lw=0.8, label="δ (servo)"
    )
    axes[0].set_ylabel("steering angle δ [deg]")
    axes[0].legend(loc="upper right")
    axes[1].step(
        t[:-1], run.commands[:, 0, 0], where="post", color=COLORS["right"], lw=0.6, label="u1"
    )
    axes[1].set_ylabel("u1 [rad/s]")
    ax2 = axes[1].twinx()
    dither = result.excitation.drive_dither_volts
    ax2.step(
        t[:-1],
        run.commands[:, 0, 1],
        where="post",
        color="0.3",
        lw=0.5,
        alpha=0.8,
        label=f"u2 (±{dither:g} V dither)" if dither > 0 else "u2",
    )
    ax2.set_ylabel("u2 [V]")
    ax2.grid(False)
    lines = axes[1].get_lines() + ax2.get_lines()
    axes[1].legend(lines, [ln.get_label() for ln in lines], loc="upper right")
    axes[2].plot(t, run.state("v_x")[:, 0], color=COLORS["left"], lw=0.9, label="v_x")
    axes[2].set_ylabel("speed v_x [m/s]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(loc="lower right")
    fig.suptitle(
        f"Identification excitation ({ids.get('plant', '?')} plant, asymmetry="
        f"{ids.get('asymmetry', '?')})\n{ground_words(ids)}",
        fontsize=9,
    )
    return fig
