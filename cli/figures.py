"""Figures from result objects. Functions return matplotlib figures; :func:`save` writes them
(PNG for viewing, SVG for papers). Nothing here calls ``plt.show()``."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from ackermann.core.geometry import ObstacleMap
from ackermann.core.params import surface_name
from ackermann.core.residual import TARGETS, feature_set_name
from ackermann.core.scenarios import DIRECTIONS, ClosedLoopResult, TurnTestResult
from ackermann.core.training import TrainResult

from .files import as_number, write_atomic

COLORS = {"left": "#1f77b4", "right": "#d62728"}


def _pyplot() -> Any:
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
    plt = _pyplot()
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
    plt = _pyplot()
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


def _thin(n: int) -> slice:
    """Every k-th sample so that a line has at most MAX_POINTS points (keeps the last one)."""
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _obstacles(ax: Any, obstacle_map: ObstacleMap) -> None:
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
    k = _thin(len(run.t))
    _obstacles(ax, result.obstacle_map)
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
    k = _thin(len(result.run.t))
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
    k = _thin(len(result.run.t))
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
    k = _thin(len(run.t))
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
    plt = _pyplot()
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
    plt = _pyplot()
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
METRIC_UNITS = {m: unit for m, (_, unit) in METRIC_LABELS.items()}


def metric_words(metric: str) -> str:
    """A metric's name in words (no unit), e.g. ``rms_error_steady`` -> "steady RMS
    tracking error"; a column without an entry reads with its underscores as spaces."""
    return METRIC_LABELS.get(metric, (metric.replace("_", " "), ""))[0]


def metric_label(metric: str, unit: str | None = None) -> str:
    """A metric as an axis label: its words and unit, e.g. "steady RMS tracking error [m]"
    (``unit`` given: the unit it is drawn in, e.g. "cm")."""
    unit = unit or _unit(metric)
    return f"{metric_words(metric)} [{unit}]" if unit else metric_words(metric)


def _read_columns(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Columns ``names`` of a CSV as float arrays (numpy's C reader: ~15 ms for 10^4 rows,
    and no pandas import for a sweep's summary)."""
    with path.open() as fh:
        header = next(csv.reader(fh))
    columns = [header.index(n) for n in names]
    data = np.loadtxt(path, delimiter=",", quotechar='"', skiprows=1, usecols=columns, ndmin=2)
    return {n: data[:, i] for i, n in enumerate(names)}


FIG12_STEM = "fig12_lateral_acceleration"
FIGURE_SUFFIXES = (".png", ".svg")


def sweep_figure_stem(key: str) -> str:
    """The file stem of the figure of one swept key: ``sweep_<key>`` (``.`` and ``/`` as
    ``_``)."""
    return f"sweep_{key.replace('/', '_').replace('.', '_')}"


def sweep_figures(sweep_dir: Path, summary: dict[str, Any]) -> list[str]:
    """Fig. 12 when friction is swept (closed loop); a metric-vs-key figure for each swept key.
    A row's ``dir`` is its job's directory (summary.csv's). Returns the stems written."""
    rows = [r for r in summary["rows"] if r["status"] == "ok"]
    swept = summary["swept"]
    drawn = set()
    written = []
    if "friction" in swept and all((Path(r["dir"]) / "timeseries.csv").is_file() for r in rows):
        header = (Path(rows[0]["dir"]) / "timeseries.csv").open().readline()
        if "a_lat" in header.split(","):
            # 10 in wide: 150 dpi gives 1500 px, and draws in half the time of 200
            failed = [r for r in summary["rows"] if r["status"] != "ok" and "friction" in r]
            save(fig12(rows, swept, failed), sweep_dir / FIG12_STEM, dpi=150)
            drawn.add("friction")  # Fig. 12 has the metrics against mu already
            written.append(FIG12_STEM)
    for key in (k for k in swept if k not in drawn):
        fig = sweep_metric_figure(rows, swept, key)
        if fig is not None:
            save(fig, sweep_dir / sweep_figure_stem(key))
            written.append(sweep_figure_stem(key))
    return written


def remove_stale_figures(sweep_dir: Path, ours: list[str], written: list[str]) -> list[Path]:
    """Delete the figures (PNG and SVG) named ``ours`` that this aggregation did not write
    (``written``): a figure of an earlier aggregation or of a key no longer swept would
    show what the summary no longer says. Only these names: a user's own files stay.
    Returns the paths removed."""
    removed = []
    for stem in dict.fromkeys(ours):
        if stem in written:
            continue
        for suffix in FIGURE_SUFFIXES:
            path = sweep_dir / f"{stem}{suffix}"
            if path.is_file():
                path.unlink()
                removed.append(path)
    return removed


def _moving_until(rows: list[dict]) -> float | None:
    """[s] when the course's reference comes to rest home (run.json), plus 5 s; None if not
    recorded. After it the robot stands still: Fig. 12's time axis ends there."""
    ends = []
    for r in rows:
        try:
            info = json.loads((Path(r["dir"]) / "run.json").read_text())
            ends.append(float(info["reference"]["arrival_time"]) + 5.0)
        except (OSError, ValueError, KeyError, TypeError):
            return None
    return max(ends) if ends else None


def fig12(rows: list[dict], swept: list[str], failed: list[dict] | None = None) -> Any:
    """Lateral acceleration over time for each mu (with Table 5's names on its uneven
    ground, ``surface=table5``), and the summary panels; the μ of failed runs marked on them."""
    plt = _pyplot()
    table5 = bool(rows) and all(r.get("unevenness") == "table5" for r in rows)
    mus = sorted({float(r["friction"]) for r in rows})
    others = [k for k in swept if k != "friction"]
    width, height = 10.0, 1.3 * max(len(mus), 2) + 2.0
    fig = plt.figure(figsize=(width, height))
    # A fixed layout (margins in inches): its axes and labels are the same for any sweep, and
    # it draws in half the time of constrained layout (text extents solved twice per file).
    grid = fig.add_gridspec(
        max(len(mus), 2),
        2,
        width_ratios=[1.6, 1.0],
        wspace=0.22,
        hspace=0.42,
        left=0.75 / width,
        right=1 - 0.15 / width,
        bottom=0.55 / height,
        top=1 - 0.62 / height,
    )
    # a colour per combination of the other keys; seeds are replicates in that colour (the
    # summary panels show their mean): a legend entry per series, never one per seed
    series_keys = [o for o in others if o != "seed"]
    seeds = len({r["seed"] for r in rows}) if "seed" in others else 1

    def series(r: dict) -> str:
        return " ".join(f"{o}={r[o]}" for o in series_keys)

    names = list(dict.fromkeys(series(r) for r in rows))
    color = {name: f"C{n % 10}" for n, name in enumerate(names)}
    first = None
    for i, mu in enumerate(mus):
        ax = fig.add_subplot(grid[i, 0] if len(mus) > 1 else grid[:, 0], sharex=first, sharey=first)
        first = first or ax
        labelled: set[str] = set()
        for r in (r for r in rows if float(r["friction"]) == mu):
            ts = _read_columns(Path(r["dir"]) / "timeseries.csv", ("t", "a_lat"))
            k = _thin(len(ts["t"]))
            name = series(r)
            label = "_nolegend_" if name in labelled or not name else name
            labelled.add(name)
            ax.plot(
                ts["t"][k],
                ts["a_lat"][k],
                lw=0.8,
                color=color[name],
                label=label,
                alpha=0.6 if seeds > 1 else 1.0,
            )
        ax.set_ylabel("$a_{lat}$ [m/s²]")
        # y given: a fixed title height (no tick labels or offsets above these axes), which
        # spares matplotlib's search for them, half of this figure's draw
        name = surface_name(mu) if table5 else "custom"
        ax.set_title(
            f"μ = {mu:g}" + (f": {name}" if name != "custom" else ""), fontsize=8, loc="left", y=1.0
        )
        if i < len(mus) - 1:
            ax.tick_params(labelbottom=False)  # one time axis, at the bottom
        if i == 0 and series_keys:  # the colours, once
            ax.legend(loc="upper right", fontsize=6, ncol=1 + (len(names) - 1) // 5)
    ax.set_xlabel("time t [s]")  # the last (lowest) of the stacked axes
    until = _moving_until(rows)
    if until is not None:  # the moving part (the panels share the time axis)
        ax.set_xlim(0.0, until)
    half = max(len(mus), 2) // 2
    ax_err = fig.add_subplot(grid[:half, 1])
    ax_lat = fig.add_subplot(grid[half:, 1], sharex=ax_err)
    mean = f" (mean of {seeds} seeds)" if seeds > 1 else ""
    for n, name in enumerate(names):
        at: dict[float, list[dict]] = {}
        for r in (r for r in rows if series(r) == name):
            at.setdefault(float(r["friction"]), []).append(r)
        mu_values = sorted(at)
        for ax_sum, panel, scale in (
            (ax_err, (("rms_error", "o-"), ("rms_error_steady", "s--")), 100.0),
            (ax_lat, (("a_lat_oscillation", "o-"), ("a_lat_rms", "s--")), 1.0),
        ):
            for metric, style in panel:
                if metric in rows[0]:
                    y = [
                        scale * float(np.mean([float(r[metric]) for r in at[m]])) for m in mu_values
                    ]
                    ax_sum.plot(
                        mu_values,
                        y,
                        style,
                        color=color[name],
                        ms=4,
                        label=f"{metric_words(metric)}{mean}" if n == 0 else "_nolegend_",
                    )
    marks = [m for m in (as_number(r.get("friction")) for r in failed or []) if m is not None]
    for n, mu in enumerate(marks):  # a failed run has no metrics: its μ is marked
        for ax_sum in (ax_err, ax_lat):
            label = "failed run" if n == 0 and ax_sum is ax_err else "_nolegend_"
            ax_sum.axvline(mu, color="#d62728", ls=":", lw=1.0, label=label)
    ax_err.tick_params(labelbottom=False)  # shares the μ axis of the panel below
    ax_err.set_ylabel("tracking error [cm]")
    for ax_sum in (ax_err, ax_lat):
        plain_decimal_axis(ax_sum)
    ax_err.legend(loc="best", fontsize=7)
    ax_err.set_title("Tracking error against μ", fontsize=9, y=1.0)
    ax_lat.set_ylabel("lateral acceleration [m/s²]")
    ax_lat.set_xlabel("friction coefficient μ" + (" (Table 5)" if table5 else " [-]"))
    ax_lat.legend(loc="best", fontsize=7)
    ax_lat.set_title("Lateral-acceleration spread against μ", fontsize=9, y=1.0)
    ground = "surfaces of different friction" if table5 else "a flat floor, friction μ swept"
    fig.suptitle(f"Fig. 12: lateral acceleration on {ground}", fontsize=10)
    return fig


def plain_decimal_axis(ax: Any) -> None:
    """The y axis of a summary panel, its tick labels plain decimals (0.2, 0.5, 1, 2), never
    powers like 9e-01: linear while its lines span less than a factor of 5, else
    logarithmic with ticks at 1, 2 and 5 of each decade (each labelled)."""
    from matplotlib.ticker import (  # noqa: PLC0415 (matplotlib: heavy)
        FuncFormatter,
        LogLocator,
        NullFormatter,
        ScalarFormatter,
    )

    # the data's lines (not the failed runs' marks, drawn across the axes)
    data = [
        np.asarray(line.get_ydata(), float)
        for line in ax.get_lines()
        if line.get_transform() == ax.transData
    ]
    values = np.concatenate(data) if data else np.array([])
    values = values[np.isfinite(values) & (values > 0)]
    if values.size == 0 or values.max() < 5 * values.min():
        formatter = ScalarFormatter(useOffset=False)
        formatter.set_scientific(False)
        ax.yaxis.set_major_formatter(formatter)
        return
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:.10g}"))
    ax.yaxis.set_minor_formatter(NullFormatter())


def sweep_metric_figure(rows: list[dict], swept: list[str], key: str) -> Any:
    """Each metric against one swept key; one line per combination of the other keys. Seeds
    are replicates, not series: with ``seed`` among the other keys each line is the mean over
    the seeds with their range shaded. One legend, under the panels."""
    metrics = [m for m in SWEEP_METRICS if rows and m in rows[0]]
    if not metrics:
        return None
    plt = _pyplot()
    others = [k for k in swept if k != key]
    replicates = "seed" in others
    series_keys = [k for k in others if k != "seed"]
    labels = sorted(
        {r[key] for r in rows}, key=lambda v: (as_number(v) is None, as_number(v) or 0.0, v)
    )
    numeric = all(as_number(v) is not None for v in labels)
    ncols = min(len(metrics), 4)
    nrows = -(-len(metrics) // ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.0 * ncols, 2.6 * nrows + 0.6), layout="constrained", squeeze=False
    )
    for ax in axes.flat[len(metrics) :]:
        ax.set_visible(False)
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(" ".join(f"{o}={r[o]}" for o in series_keys), []).append(r)
    handles: list[Any] = []
    for ax, metric in zip(axes.flat, metrics, strict=False):
        handles = []
        for n, (name, group) in enumerate(groups.items()):
            at: dict[str, list[float]] = {}
            for r in group:
                value = as_number(r.get(metric))
                if value is not None:
                    at.setdefault(r[key], []).append(value)
            keys = [v for v in labels if v in at]
            x = [float(v) if numeric else labels.index(v) for v in keys]
            mean = [float(np.mean(at[v])) for v in keys]
            color = f"C{n % 10}"
            seeds = max((len(at[v]) for v in keys), default=1)
            label = name or metric_words(metric)
            if replicates and seeds > 1:
                ax.fill_between(
                    x,
                    [min(at[v]) for v in keys],
                    [max(at[v]) for v in keys],
                    color=color,
                    alpha=0.2,
                    lw=0,
                )
                label = (
                    f"{name} (mean of {seeds} seeds, range shaded)"
                    if name
                    else (f"mean of {seeds} seeds, range shaded")
                )
            # categories are not a scale: markers only, no line joining them
            (h,) = ax.plot(
                x, mean, "o-" if numeric else "o", color=color, ms=3 if numeric else 5, label=label
            )
            handles.append(h)
        ax.set_xlabel(key_label(key))
        ax.set_ylabel(metric_label(metric), fontsize=8)
        if not numeric:
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=7)
    if len(handles) > 1 or replicates:
        shown = handles[:12]
        fig.legend(
            shown,
            [h.get_label() for h in shown],
            loc="outside lower center",
            ncol=min(3, len(shown)),
            fontsize=7,
            frameon=False,
        )
    fig.suptitle(f"Sweep over {key}", fontsize=10)
    return fig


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
    plt = _pyplot()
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
    thin = _thin(len(result.test_targets))
    for i, name in enumerate(TARGETS):
        ax = fig.add_subplot(grid[i // 2, 1 + i % 2])
        label, unit, scale = _RESIDUAL_AXES[name]
        y = result.test_targets[thin, i] * scale
        p = result.test_predictions[thin, i] * scale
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


# --- populations (``ackermann sweep --batch``) ----------------------------------------------

POPULATION_METRICS = {
    "closed_loop": ("rms_error_steady", "max_error", "min_clearance", "a_lat_oscillation"),
    "turn_test": ("turn_radius_left", "turn_radius_right", "turn_radius_asymmetry"),
}
MAX_SERIES = 10  # groups drawn with a legend entry each; the rest together as "other groups"


def _population_groups(summary: dict[str, Any]) -> tuple[list[str], list[int]]:
    """(a label per group: its swept structural overrides, or its dead time), and each ok
    row's group index."""
    plan = summary["plan"]
    swept = set(summary["swept"])
    labels = [
        " ".join(o.lstrip("+") for o in g.structural if o.split("=", 1)[0].lstrip("+") in swept)
        or "all points"
        for g in plan.groups
    ]
    if len(set(labels)) < len(labels):  # groups split by the dead time alone
        labels = [
            f"{label} (dead-time line {g.delay_steps} samples)"
            for label, g in zip(labels, plan.groups, strict=True)
        ]
    index = [int(plan.points[int(r["job"])].group) for r in summary["rows"] if r["status"] == "ok"]
    return labels, index


def _metric_values(rows: list[dict], metric: str) -> np.ndarray:
    out = []
    for r in rows:
        v = r.get(metric, "")
        out.append(
            float(v == "True")
            if v in ("True", "False")
            else (as_number(v) if as_number(v) is not None else np.nan)
        )
    return np.asarray(out, dtype=float)


def _unit(metric: str) -> str:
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


POPULATION_STEMS = ("population_distributions", "population_scatter", "population_heatmap")


def population_figures(sweep_dir: Path, summary: dict[str, Any]) -> list[str]:
    """The distributions of the main metrics per group (ECDF), each metric against each
    numeric swept key (scatter with a binned median), and a heat map when two numeric keys
    are swept on a grid. Returns the stems written (of ``POPULATION_STEMS``)."""
    rows = [r for r in summary["rows"] if r["status"] == "ok"]
    if not rows:
        return []
    scenario = summary["plan"].groups[0].scenario
    metrics = [m for m in POPULATION_METRICS.get(scenario, ()) if m in rows[0]]
    if not metrics:
        return []
    labels, group_of = _population_groups(summary)
    numeric = [
        k for k in summary["swept"] if all(as_number(r.get(k, "")) is not None for r in rows)
    ]
    distributions, scatter, heatmap = POPULATION_STEMS
    save(ecdf_figure(rows, metrics, labels, group_of), sweep_dir / distributions)
    written = [distributions]
    if numeric:
        save(scatter_figure(rows, metrics, numeric[:6], labels, group_of), sweep_dir / scatter)
        written.append(scatter)
    grid = [k for k in numeric if k != "seed"]  # seeds are replicates: averaged in a cell
    if len(grid) == 2 and not summary["plan"].options.samples and len(set(group_of)) <= 4:
        save(heatmap_figure(rows, metrics, grid, labels, group_of), sweep_dir / heatmap)
        written.append(heatmap)
    return written


def _legend_below(fig: Any, handles: list, labels: list[str]) -> None:
    """One legend for the whole figure, under its panels (never over the data), in as many
    columns as the figure's width holds (7-pt text: ~16 characters an inch)."""
    if len(labels) > 1:
        longest = max(len(label) for label in labels) + 6  # the line sample and the gap
        ncol = int(max(1, min(3, len(labels), fig.get_figwidth() * 16 // longest)))
        fig.legend(
            handles, labels, loc="outside lower center", ncol=ncol, fontsize=7, frameon=False
        )


def _series(labels: list[str], group_of: list[int]) -> list[tuple[str, np.ndarray]]:
    """(label, row mask) per drawn series: the largest groups, the rest merged."""
    group_of_arr = np.asarray(group_of)
    sizes = np.bincount(group_of_arr, minlength=len(labels))
    order = [g for g in np.argsort(-sizes, kind="stable") if sizes[g] > 0]
    series = [(labels[g], group_of_arr == g) for g in order[:MAX_SERIES]]
    rest = order[MAX_SERIES:]
    if rest:
        series.append((f"{len(rest)} other groups", np.isin(group_of_arr, rest)))
    return series


def ecdf_figure(
    rows: list[dict], metrics: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """Empirical distribution of each metric over the population, one line per group."""
    plt = _pyplot()
    series = _series(labels, group_of)
    fig, axes = plt.subplots(
        1,
        len(metrics),
        figsize=(2.6 * len(metrics) + 0.4, 2.9),
        layout="constrained",
        squeeze=False,
    )
    handles: list[Any] = []
    for ax, metric in zip(axes[0], metrics, strict=True):
        values = _metric_values(rows, metric)
        handles = []
        for label, mask in series:
            v = np.sort(values[mask][np.isfinite(values[mask])])
            if v.size == 0:
                continue
            # at most 2,000 steps a line: the same picture at paper size, drawn in a tenth
            k = np.unique(np.linspace(0, v.size - 1, min(v.size, 2000)).astype(int))
            (h,) = ax.step(
                v[k], (k + 1) / v.size, where="post", lw=1.2, label=f"{label} (n={v.size})"
            )
            handles.append(h)
        ax.set_xlabel(metric_label(metric), fontsize=8)
        ax.set_ylim(0, 1.02)
    axes[0][0].set_ylabel("fraction of robots ≤ value")
    _legend_below(fig, handles, [h.get_label() for h in handles])
    title = f"Population: distributions of the metrics ({len(rows)} robots)"
    fig.suptitle(title if len(metrics) > 2 else title.replace(" (", "\n("), fontsize=10)
    return fig


def _binned_median(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The median of y in quantile bins of x (the trend of a scatter): at least 25 points a
    bin, 4 to 12 bins."""
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    bins = int(np.clip(x.size // 25, 4, 12))
    if np.unique(x).size <= bins:  # a grid: the median at each value
        xs = np.unique(x)
        return xs, np.array([np.median(y[x == v]) for v in xs])
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    centres, medians = [], []
    for b in range(len(edges) - 1):
        if np.any(which == b):
            centres.append(np.median(x[which == b]))
            medians.append(np.median(y[which == b]))
    return np.asarray(centres), np.asarray(medians)


def scatter_figure(
    rows: list[dict], metrics: list[str], keys: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """Each metric (rows of panels) against each swept numeric key (columns): the robots as
    dots, the binned median as a line, a colour per group."""
    plt = _pyplot()
    series = _series(labels, group_of)
    fig, axes = plt.subplots(
        len(metrics),
        len(keys),
        figsize=(2.5 * len(keys) + 0.6, 1.9 * len(metrics) + 0.8),
        layout="constrained",
        squeeze=False,
        sharex="col",
        sharey="row",
    )
    alpha = float(np.clip(30.0 / max(len(rows), 1) ** 0.5, 0.05, 0.8))
    handles: list[Any] = []
    for j, key in enumerate(keys):
        x_all = _metric_values(rows, key)
        for i, metric in enumerate(metrics):
            ax = axes[i][j]
            y_all = _metric_values(rows, metric)
            handles = []
            for n, (label, mask) in enumerate(series):
                color = f"C{n % 10}"
                ax.scatter(
                    x_all[mask], y_all[mask], s=4, color=color, alpha=alpha, lw=0, rasterized=True
                )
                xs, ys = _binned_median(x_all[mask], y_all[mask])
                (h,) = ax.plot(xs, ys, "-", color=color, lw=1.4, label=label)
                handles.append(h)
            if i == len(metrics) - 1:
                ax.set_xlabel(key_label(key))
            if j == 0:
                ax.set_ylabel(metric_label(metric).replace(" [", "\n["), fontsize=8)
    _legend_below(fig, handles, [h.get_label() for h in handles])
    fig.suptitle(
        f"Population: metrics against the swept keys\n({len(rows)} robots; lines: binned medians)",
        fontsize=10,
    )
    return fig


def heatmap_figure(
    rows: list[dict], metrics: list[str], keys: list[str], labels: list[str], group_of: list[int]
) -> Any:
    """The mean of each metric over the points of each cell of a two-key grid (over the
    seeds, where seeds are swept): a row of panels per group."""
    plt = _pyplot()
    a, b = (_metric_values(rows, k) for k in keys)
    xa, xb = np.unique(a), np.unique(b)
    groups = sorted(set(group_of))
    member = np.asarray(group_of)
    size = (2.9 * len(metrics) + 0.4, 2.5 * len(groups) + 0.5)
    fig, axes = plt.subplots(
        len(groups), len(metrics), figsize=size, layout="constrained", squeeze=False
    )
    for row, g in enumerate(groups):
        for ax, metric in zip(axes[row], metrics, strict=True):
            y = _metric_values(rows, metric)
            grid = np.full((xb.size, xa.size), np.nan)
            for p, va in enumerate(xa):
                for q, vb in enumerate(xb):
                    cell = y[(a == va) & (b == vb) & (member == g)]
                    if cell.size and np.isfinite(cell).any():
                        grid[q, p] = np.nanmean(cell)
            image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(xa.size), [f"{v:g}" for v in xa], rotation=45, fontsize=7)
            ax.set_yticks(range(xb.size), [f"{v:g}" for v in xb], fontsize=7)
            ax.set_xlabel(key_label(keys[0]))
            ax.set_ylabel(key_label(keys[1]))
            ax.grid(False)
            if len(groups) > 1:
                ax.set_title(labels[g], fontsize=7)
            fig.colorbar(image, ax=ax, label=f"mean {metric_label(metric)}", shrink=0.9)
    seeds = "seeds" if any("seed" in r for r in rows) else "points"
    fig.suptitle(
        f"Population: {key_label(keys[0])} × {key_label(keys[1])} (each cell: the "
        f"mean over its {seeds})",
        fontsize=10,
    )
    return fig


def sensitivity_figure(table: dict[str, list]) -> Any:
    """Sobol indices per metric: first-order S1 and total ST of each sampled key, with their
    95 % confidence half-widths (horizontal bars: the keys' names read across)."""
    plt = _pyplot()
    finite = list(
        dict.fromkeys(
            m for m, st in zip(table["metric"], table["ST"], strict=True) if np.isfinite(st)
        )
    )
    main = [m for group in POPULATION_METRICS.values() for m in group if m in finite]
    metrics = main or finite[:4]
    params = list(dict.fromkeys(table["parameter"]))
    ncols = min(4, len(metrics))
    nrows = -(-len(metrics) // ncols)
    name_width = 0.06 * max(len(p) for p in params)  # [in] the keys' names, at 7 pt
    fig, axes = plt.subplots(
        nrows,
        ncols,
        figsize=(2.3 * ncols + name_width + 0.4, (0.32 * len(params) + 0.9) * nrows + 0.8),
        layout="constrained",
        squeeze=False,
        sharey=True,
    )
    y = np.arange(len(params))
    handles: list[Any] = []
    for ax in axes.flat[len(metrics) :]:
        ax.set_visible(False)
    for ax, metric in zip(axes.flat, metrics, strict=False):
        rows = [k for k, m in enumerate(table["metric"]) if m == metric]
        h1 = ax.barh(
            y - 0.2,
            [table["S1"][k] for k in rows],
            0.4,
            xerr=[table["S1_conf"][k] for k in rows],
            capsize=2,
            label="first order S1",
        )
        h2 = ax.barh(
            y + 0.2,
            [table["ST"][k] for k in rows],
            0.4,
            xerr=[table["ST_conf"][k] for k in rows],
            capsize=2,
            label="total ST",
        )
        handles = [h1, h2]
        ax.set_yticks(y, params, fontsize=7)
        ax.invert_yaxis()  # the first sampled key on top
        ax.set_title(metric_words(metric), fontsize=9)
        ax.axvline(0, color="k", lw=0.5)
        ax.set_xlabel("Sobol index [-]")
    _legend_below(fig, handles, [h.get_label() for h in handles])
    fig.suptitle(
        "Sensitivity: share of each metric's variance due to each sampled key", fontsize=10
    )
    return fig


def tune_figure(
    trials: dict[str, Any],
    keys: list[str],
    units: dict[str, str],
    metric: str,
    statistic: str,
    minimize: bool = True,
    log: frozenset[str] = frozenset(),
) -> Any:
    """A tuning study: the objective of each finished trial with the running best (left), and
    each searched key's values against the objective (a panel per key, on a log axis for the
    keys in ``log``; the best trial ringed). ``trials``: ``number``, ``objective`` (NaN: not
    finished) and one list per key."""
    plt = _pyplot()
    from matplotlib.ticker import (  # noqa: PLC0415 (matplotlib only inside figures)
        FuncFormatter,
        LogLocator,
        NullFormatter,
    )

    number = np.asarray(trials["number"], dtype=float)
    value = np.asarray(trials["objective"], dtype=float)
    done = np.isfinite(value)
    panels = 1 + len(keys)
    cols = min(panels, 3)
    rows = -(-panels // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.4 * cols, 2.8 * rows), squeeze=False, layout="constrained"
    )
    flat = axes.ravel()
    unit = METRIC_UNITS.get(metric, "-")
    y_label = f"{statistic} of {metric} [{unit}]"
    ax = flat[0]
    ax.plot(number[done], value[done], "o", ms=3, color="#1f77b4", label="trial")
    if done.any():
        running = (np.fmin.accumulate if minimize else np.fmax.accumulate)(value[done])
        ax.step(number[done], running, where="post", color="#d62728", label="best so far")
    ax.set_xlabel("trial [-]")
    ax.xaxis.get_major_locator().set_params(integer=True)  # trial numbers are whole
    ax.set_ylabel(y_label)
    ax.set_title("objective per trial")
    ax.legend(loc="best")
    best = int(np.nanargmin(value) if minimize else np.nanargmax(value)) if done.any() else -1
    for i, (ax, key) in enumerate(zip(flat[1:], keys, strict=False)):
        x = np.asarray(trials[key], dtype=float)
        ax.plot(x[done], value[done], "o", ms=3, color="#1f77b4", label="trial")
        if best >= 0:
            ax.plot(
                [x[best]],
                [value[best]],
                "o",
                ms=9,
                mfc="none",
                color="#d62728",
                label=f"best (trial {int(number[best])})",
            )
        if i == 0:
            ax.legend(loc="best")
        ax.set_xlabel(f"{key} [{units.get(key, '-')}]")
        if key in log:  # searched log-uniformly: the values spread evenly on a log axis
            ax.set_xscale("log")
            # plain numbers at the decades and at 2 and 5 between them (no crowded 2x10^0)
            ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(y_label)
    finite = value[done]
    if finite.size and finite.min() > 0 and finite.max() > 20 * np.median(finite):
        for ax in flat[:panels]:  # a few bad trials would flatten the rest: log objective
            ax.set_yscale("log")
    for ax in flat[panels:]:
        ax.set_visible(False)
    return fig
