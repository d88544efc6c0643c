"""The environment's ``rgb_array`` frame, drawn as ``ackermann animate`` draws a run: the
course's obstacles, start and goal, the reference, and each robot's footprint."""

from __future__ import annotations

import numpy as np

from ackermann.core.experiment import ClosedLoopExperiment

SIZE = (6.4, 4.8)  # [in] at 100 dpi: 640 x 480 pixels


def frame(e: ClosedLoopExperiment, states: np.ndarray, refs_now: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8: the course with every robot of ``states`` and its reference point
    of now (``refs_now``, one row per robot)."""
    # matplotlib (and the CLI's drawing, which imports it) only when a frame is asked for
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: PLC0415
    from matplotlib.figure import Figure  # noqa: PLC0415

    from ackermann.cli import figures  # noqa: PLC0415
    from ackermann.cli.animate import _outline, _place  # noqa: PLC0415

    fig = Figure(figsize=SIZE, dpi=100, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    figures.obstacles(ax, e.obstacle_map)
    ax.plot(*e.obstacle_map.start, "o", color="#2ca02c", ms=6, label="start / home")
    ax.plot(*e.obstacle_map.goal, "*", color="#d62728", ms=10, label="goal")
    assert e.reference is not None
    values = e.reference.values
    ax.plot(values[:, 0], values[:, 1], "--", color="0.2", lw=1.0, label="reference")
    outline = _outline(e.robot)
    for b in range(states.shape[0]):
        body = _place(outline, states[b, 0], states[b, 1], states[b, 2])
        ax.plot(body[:, 0], body[:, 1], color="#1f77b4", lw=1.2, label="robot" if b == 0 else None)
    ax.plot(refs_now[:, 0], refs_now[:, 1], "x", color="k", ms=5, label="reference now")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    fig.legend(loc="outside lower center", ncol=4, fontsize=7, frameon=False)
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3])
