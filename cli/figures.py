"""Figures from result objects. Functions return matplotlib figures; :func:`save` writes them
(PNG for viewing, SVG for papers). Nothing here calls ``plt.show()``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
