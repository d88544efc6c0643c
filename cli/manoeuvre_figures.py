"""The figure of a standard manoeuvre: both runs, the right one mirrored onto the left (so that
any difference between them is the robot's asymmetry), and the manoeuvre's own signals."""

from __future__ import annotations

from typing import Any

import numpy as np

from ackermann.core.manoeuvres import ManoeuvreResult, Signals
from ackermann.core.manoeuvres.constant_radius import ConstantRadius
from ackermann.core.manoeuvres.double_lane_change import DoubleLaneChange
from ackermann.core.manoeuvres.sine_with_dwell import SineWithDwell
from ackermann.core.manoeuvres.step_steer import StepSteer

from .figures import COLORS, ground_words, pyplot

TITLES = {
    "step_steer": "Step steer (ISO 7401)",
    "sine_with_dwell": "Sine with dwell (FMVSS 126)",
    "constant_radius": "Constant radius (ISO 4138)",
    "double_lane_change": "Double lane change (ISO 3888-1, scaled)",
}


def _views(result: ManoeuvreResult) -> tuple[Signals, Signals]:
    return result.signals[0], result.signals[1].mirrored()


def _line(ax: Any, x: np.ndarray, y: np.ndarray, side: str, **kw: Any) -> None:
    label = "left" if side == "left" else "right (mirrored)"
    ax.plot(x, y, color=COLORS[side], ls="-" if side == "left" else "--", label=label, **kw)


def _metric_lines(result: ManoeuvreResult) -> str:
    table = result.table()
    return "\n".join(
        f"{m}: {table[m + '_left']:.4g} left, {table[m + '_right']:.4g} right "
        f"(asymmetry index {table[m + '_asymmetry']:+.2f})"
        for m in result.manoeuvre.HEADLINE
    )


def figure(result: ManoeuvreResult, ids: dict[str, Any]) -> Any:
    """Path (left panel) and two time or fit panels (right) of a manoeuvre's runs."""
    plt = pyplot()
    m = result.manoeuvre
    fig = plt.figure(figsize=(7.2, 4.8), layout="constrained")
    grid = fig.add_gridspec(2, 2, width_ratios=[1.15, 1.0])
    ax_path = fig.add_subplot(grid[:, 0])
    ax_top = fig.add_subplot(grid[0, 1])
    ax_bottom = fig.add_subplot(grid[1, 1])
    views = _views(result)
    if isinstance(m, DoubleLaneChange):
        cones = m.cones(result.robot, +1)
        ax_path.plot(
            cones[:, 0] + m.approach, cones[:, 1], "^", color="#ff7f0e", ms=3, label="cones"
        )
    for side, s in zip(("left", "right"), views, strict=True):
        _line(ax_path, s.x, s.y, side, lw=1.1)
    if not np.isnan(views[0].x_ref).all():
        ax_path.plot(views[0].x_ref, views[0].y_ref, ":", color="0.35", lw=0.9, label="reference")
    ax_path.plot([0.0], [0.0], "ko", ms=4, label="start")
    ax_path.set_xlabel("x [m] (start frame)")
    ax_path.set_ylabel("y [m] (start frame)")
    if not isinstance(m, DoubleLaneChange):
        ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.legend(loc="best", fontsize=7)
    if isinstance(m, StepSteer | SineWithDwell):
        for side, s in zip(("left", "right"), views, strict=True):
            _line(ax_top, s.t, np.degrees(s.delta), side)
            _line(ax_bottom, s.t, s.yaw_rate, side)
        ax_top.set_ylabel("steering angle δ [deg]")
        ax_bottom.set_ylabel("yaw rate r [rad/s]")
        ax_bottom.set_xlabel("time t [s]")
        marks = (
            [m.origin]
            if isinstance(m, StepSteer)
            else [m.completion + m.ratio_time_early, m.completion + m.ratio_time_late]
        )
        for t in marks:
            ax_bottom.axvline(t, color="0.5", lw=0.7, ls=":")
    elif isinstance(m, ConstantRadius):
        for side, s in zip(("left", "right"), views, strict=True):
            keep = s.t >= m.settle_time
            _line(ax_top, s.a_lat[keep], np.degrees(s.delta[keep]), side, lw=0.8)
            _line(ax_bottom, s.t, 1e3 * (np.hypot(s.x, s.y - m.radius) - m.radius), side, lw=0.8)
        ax_top.set_xlabel("lateral acceleration $a_y$ [m/s²]")
        ax_top.set_ylabel("steering angle δ [deg]")
        ax_bottom.set_ylabel("radius error [mm]")
        ax_bottom.set_xlabel("time t [s]")
    else:
        for side, s in zip(("left", "right"), views, strict=True):
            _line(ax_top, s.x - m.approach, 1e3 * s.error, side)
            _line(ax_bottom, s.x - m.approach, s.yaw_rate, side)
        ax_top.set_ylabel("tracking error [mm]")
        ax_bottom.set_ylabel("yaw rate r [rad/s]")
        ax_bottom.set_xlabel("distance along the track [m]")
    ax_top.legend(loc="best", fontsize=7)
    tracker = f", tracker={result.tracker}" if result.tracker else ""
    fig.suptitle(
        f"{TITLES.get(m.name, m.name)}: plant={ids.get('plant')}, asymmetry={ids.get('asymmetry')}"
        f"{tracker}\n{ground_words(ids)}\n{_metric_lines(result)}",
        fontsize=8,
    )
    return fig
