"""Figures from result objects. Functions return matplotlib figures; :func:`save` writes them
(PNG for viewing, SVG for papers). Nothing here calls ``plt.show()``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

COLORS = {"left": "#1f77b4", "right": "#d62728"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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


def save(fig: Any, stem: Path) -> list[Path]:
    """Write ``stem.png`` and ``stem.svg``; returns the paths."""
    from .output import write_atomic

    paths = []
    for ext in ("png", "svg"):
        path = stem.with_suffix(f".{ext}")
        write_atomic(path, lambda tmp, ext=ext: fig.savefig(tmp, format=ext, bbox_inches="tight"))
        paths.append(path)
    _pyplot().close(fig)
    return paths


def turn_test_figure(result: Any, ids: dict[str, Any]) -> Any:
    """Paths of the left and right turns, steering angle and speed over time."""
    import numpy as np

    from ackermann.core.scenarios import DIRECTIONS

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
        ax_speed.plot(traj.t, traj.state("v_x")[:, b], color=COLORS[d], label=d)
    ax_path.plot([traj.state("x")[0, 0]], [traj.state("y")[0, 0]], "ko", ms=4, label="start")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_title(f"Paths (|R_L - R_R| / R = {result.radius_asymmetry:.2e})", fontsize=9)
    ax_path.legend(loc="best")
    ax_delta.set_ylabel("steering angle δ [deg]")
    ax_delta.legend(loc="best")
    ax_speed.set_ylabel("speed $V_x$ [m/s]")
    ax_speed.set_xlabel("time t [s]")
    ax_speed.legend(loc="best")
    fig.suptitle(
        f"Turn test: plant={ids['plant']}, asymmetry={ids['asymmetry']}, "
        f"μ={ids['friction']:g} ({ids['surface']})",
        fontsize=10,
    )
    return fig


FAST_PNG = {"compress_level": 3}  # zlib level: files ~10% larger, written ~3x faster
MAX_POINTS = 1200  # per plotted line: more than one per pixel column at paper size


def _thin(n: int) -> slice:
    """Every k-th sample so that a line has at most MAX_POINTS points (keeps the last one)."""
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _obstacles(ax: Any, obstacle_map: Any) -> None:
    if obstacle_map.bounds is not None:
        x0, y0, x1, y1 = obstacle_map.bounds
        ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.35", lw=1.5,
                label="arena walls")  # fmt: skip
    for ob in obstacle_map.obstacles:
        outline = ob.outline
        ax.fill(outline[:, 0], outline[:, 1], color="0.75", ec="0.35", lw=0.8, zorder=1)
        ax.text(*ob.label_point, ob.name, ha="center", va="center", fontsize=8, zorder=5)


def _trajectory(ax: Any, result: Any, ids: dict[str, Any]) -> None:
    run = result.run
    k = _thin(len(run.t))
    _obstacles(ax, result.obstacle_map)
    ax.plot(run.references[k, 0, 0], run.references[k, 0, 1], "--", color="0.2", lw=1.0,
            label="reference")  # fmt: skip
    ax.plot(run.state("x")[k, 0], run.state("y")[k, 0], color="#1f77b4", lw=1.4,
            label="robot (CG)")  # fmt: skip
    s, g = result.obstacle_map.start, result.obstacle_map.goal
    ax.plot(*s, "o", color="#2ca02c", ms=7, label="start / home", zorder=6)
    ax.plot(*g, "*", color="#d62728", ms=11, label="goal", zorder=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"(a) Trajectory and obstacles ({ids['map']})", fontsize=9)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)


def _error(ax: Any, result: Any) -> None:
    k = _thin(len(result.run.t))
    t = result.run.t[k]
    ax.plot(t, result.error[k] * 100, color="#1f77b4", lw=1.0, label="tracking error (eq. 14)")
    ax.axvline(result.reference.goal_time, color="#d62728", ls=":", lw=1, label="at goal")
    ax.axvline(result.reference.arrival_time, color="#2ca02c", ls=":", lw=1, label="home")
    m = result.metrics
    ax.set_title(f"(b) Tracking error: RMS {m['rms_error'] * 100:.2f} cm, "
                 f"steady {m['rms_error_steady'] * 100:.2f} cm", fontsize=9)  # fmt: skip
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("error [cm]")
    ax.legend(loc="upper right")


def _reference_panels(axes: Any, result: Any) -> None:
    k = _thin(len(result.run.t))
    t = result.run.t[k]
    ref = result.run.references[k, 0]
    labels = [("dx_ref [m/s]", 2), ("dy_ref [m/s]", 3), ("ddx_ref [m/s²]", 4),
              ("ddy_ref [m/s²]", 5)]  # fmt: skip
    for ax, (label, j) in zip(axes.ravel(), labels, strict=True):
        ax.plot(t, ref[:, j], color="#9467bd", lw=1.0, label=label.split(" ")[0])
        ax.set_ylabel(label)
        ax.set_xlabel("time t [s]")
        ax.legend(loc="upper right")


def _positions(ax: Any, result: Any) -> None:
    run = result.run
    k = _thin(len(run.t))
    t = run.t[k]
    ax.plot(t, run.state("x")[k, 0], color="#1f77b4", label="x (robot)")
    ax.plot(t, run.state("y")[k, 0], color="#ff7f0e", label="y (robot)")
    ax.plot(t, run.references[k, 0, 0], "--", color="#1f77b4", lw=0.8, label="x_ref")
    ax.plot(t, run.references[k, 0, 1], "--", color="#ff7f0e", lw=0.8, label="y_ref")
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("position [m]")
    ax.set_title("(d) Robot x and y positions", fontsize=9)
    ax.legend(loc="upper right")


def closed_loop_figures(result: Any, ids: dict[str, Any]) -> tuple[Any, dict[str, list]]:
    """The paper's Fig. 10/11 as one composite, and the axes of each panel (a)-(d)."""
    plt = _pyplot()
    title = (f"plant={ids['plant']}, asymmetry={ids['asymmetry']}, "
             f"μ={ids['friction']:g} ({ids['surface']})")  # fmt: skip
    fig = plt.figure(figsize=(11.0, 8.0), layout="constrained")
    grid = fig.add_gridspec(3, 4, height_ratios=[1.4, 1.0, 1.0])
    ax_a = fig.add_subplot(grid[0, :2])
    _trajectory(ax_a, result, ids)
    ax_b = fig.add_subplot(grid[0, 2:])
    _error(ax_b, result)
    axes = np.array([[fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[1, 1])],
                     [fig.add_subplot(grid[2, 0]), fig.add_subplot(grid[2, 1])]])  # fmt: skip
    _reference_panels(axes, result)
    axes[0, 0].set_title("(c) Reference velocity and acceleration", fontsize=9, loc="left")
    ax_d = fig.add_subplot(grid[1:, 2:])
    _positions(ax_d, result)
    fig.suptitle(f"Closed loop on '{ids['map']}': {title}", fontsize=11)
    panels = {"fig_a_trajectory": [ax_a], "fig_b_error": [ax_b],
              "fig_c_reference": list(axes.ravel()), "fig_d_positions": [ax_d]}  # fmt: skip
    return fig, panels


def save_with_panels(fig: Any, stem: Path, panels: dict[str, list]) -> list[Path]:
    """Write the composite (PNG + SVG) and each panel as a PNG cut from the same rendering
    (one draw instead of one per panel: the panels look exactly as in the composite)."""
    from .output import write_atomic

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
        write_atomic(path, lambda tmp, crop=crop: plt.imsave(tmp, crop, format="png",
                                                             pil_kwargs=FAST_PNG))  # fmt: skip
        paths.append(path)
    png = stem.with_suffix(".png")
    write_atomic(png, lambda tmp: plt.imsave(tmp, image, format="png", pil_kwargs=FAST_PNG))
    svg = stem.with_suffix(".svg")
    fig.set_layout_engine("none")  # keep the layout just drawn: the SVG matches the PNG
    write_atomic(svg, lambda tmp: fig.savefig(tmp, format="svg"))
    plt.close(fig)
    return [*paths, png, svg]
