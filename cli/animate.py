"""``ackermann animate RUN_DIR``: a GIF of a finished run, from its own files.

The robot's footprint with its steered front wheels, the path so far, the reference (closed
loop), the obstacles and the 16 bumper rays, at ``--fps`` frames per second of simulated
time (a frame every ``1 / fps`` s; ``--speed`` plays faster). Read from the run directory
alone: ``timeseries.csv`` and the run's composed config ``.hydra/config.yaml`` (robot
geometry and map). Written atomically as ``animation.gif`` (or ``--output``).
"""

from __future__ import annotations

import csv
import math
import os
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ackermann.conf.assembly import physical_memory
from ackermann.conf.values import make
from ackermann.core.contact import FIELD_OF_VIEW_DEG, N_BUMPER
from ackermann.core.experiment import MapSpec, build_map
from ackermann.core.geometry import MapError, ObstacleMap
from ackermann.core.params import ParameterError, RobotParams
from ackermann.core.planner import PlannerParams

from . import figures
from .errors import UsageError

MAX_FRAMES = 3000  # a GIF of more is slow to write and to view: raise --speed
DPI = 100  # a 100-m course: ~1200 px wide, its 8-pt labels ~11 px high (readable on a page)
CSV_MEMORY_FACTOR = 12  # [B per byte of timeseries.csv] its rows as Python strings, then floats
WHEEL_COLOR = "0.15"


def _read_run(run_dir: Path) -> tuple[dict[str, np.ndarray], list[str], dict[str, Any]]:
    """(numeric columns, directions, the composed config) of a finished run."""
    if not run_dir.is_dir():
        raise UsageError(f"{run_dir}: no such run directory")
    if (run_dir / "FAILED").is_file():
        raise UsageError(f"{run_dir}: the run failed (FAILED); animate a finished run")
    ts, cfg_path = run_dir / "timeseries.csv", run_dir / ".hydra" / "config.yaml"
    if not ts.is_file() and cfg_path.is_file() and "timeseries: false" in cfg_path.read_text():
        raise UsageError(
            f"{run_dir}: no timeseries.csv: the run was made with "
            "output.timeseries=false (run it again without that to animate it)"
        )
    for path in (ts, cfg_path):
        if not path.is_file():
            raise UsageError(
                f"{run_dir}: no {path.relative_to(run_dir)} (animate takes a "
                "run directory of `ackermann simulate`, a sweep job's or a batch "
                "sweep's recorded point)"
            )
    size, memory = ts.stat().st_size, physical_memory()
    if size * CSV_MEMORY_FACTOR > 0.5 * memory:  # read as rows of strings before the columns
        raise UsageError(
            f"{ts}: {size / 1e9:.3g} GB is too large to animate here (at most "
            f"{0.5 * memory / CSV_MEMORY_FACTOR / 1e9:.3g} GB on this machine's "
            f"{memory / 1e9:.0f} GB)"
        )
    try:
        cfg = yaml.safe_load(cfg_path.read_text())
        with ts.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader)
            rows = list(reader)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, csv.Error, StopIteration) as exc:
        raise UsageError(f"{run_dir}: unreadable run files ({type(exc).__name__})") from None
    need = ("t", "direction", "x", "y", "psi", "delta")
    if not isinstance(cfg, dict) or any(n not in header for n in need) or not rows:
        raise UsageError(f"{ts}: not a simulate timeseries (needs columns {', '.join(need)})")
    rows = [r for r in rows if r]  # blank lines
    cols: dict[str, np.ndarray] = {}
    index = {n: i for i, n in enumerate(header)}
    try:
        for name in header:
            if name != "direction":
                cols[name] = np.array([float(r[index[name]] or "nan") for r in rows])
    except (ValueError, IndexError) as exc:
        raise UsageError(f"{ts}: garbled ({type(exc).__name__})") from None
    directions = [r[index["direction"]] for r in rows]
    for name in ("t", "x", "y", "psi", "delta"):
        if not rows or not np.isfinite(cols[name]).all():
            raise UsageError(
                f"{ts}: column {name} is empty or not finite (a diverged run cannot be drawn)"
            )
    if not (np.diff(cols["t"][np.array(directions) == directions[0]]) > 0).all() or (
        cols["t"][0] < 0
    ):
        raise UsageError(f"{ts}: column t must start at 0 or later and increase")
    if ("left" in directions) != ("right" in directions):
        raise UsageError(f"{ts}: a turn test has both a left and a right turn")
    return cols, directions, cfg


def _robot(cfg: dict[str, Any]) -> RobotParams:
    """The run's robot, built and checked as the run built it (:mod:`ackermann.conf.assembly`)."""
    values = cfg.get("robot")
    if not isinstance(values, dict):
        raise UsageError("config.yaml: no robot group")
    try:
        return make(RobotParams, "robot", values)
    except UsageError as exc:
        raise UsageError(f"config.yaml: {exc}") from None


def _map(cfg: dict[str, Any], robot: RobotParams) -> ObstacleMap | None:
    """The run's obstacle map (None for a turn test), built and checked as the run built it."""
    spec, scenario, planner_values = cfg.get("obstacles"), cfg.get("scenario"), cfg.get("planner")
    if not (
        isinstance(scenario, dict)
        and scenario.get("kind") == "closed_loop"
        and isinstance(spec, dict)
    ):
        return None
    try:
        planner = make(
            PlannerParams, "planner", planner_values if isinstance(planner_values, dict) else {}
        )
        map_spec = make(MapSpec, "obstacles", spec)
    except UsageError as exc:
        raise UsageError(f"config.yaml: {exc}") from None
    try:
        return build_map("map", map_spec, robot, planner)
    except (MapError, ParameterError, TypeError, ValueError) as exc:
        raise UsageError(f"config.yaml: obstacles: {exc}") from None


def _outline(robot: RobotParams) -> np.ndarray:
    """The footprint's outline in the body frame (CG at the origin, x forward)."""
    rear, front, half = robot.rear_distance, robot.front_distance, 0.5 * robot.track
    return np.array([[-rear, -half], [front, -half], [front, half], [-rear, half], [-rear, -half]])


def _place(points: np.ndarray, x: float, y: float, psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.column_stack(
        [x + c * points[:, 0] - s * points[:, 1], y + s * points[:, 0] + c * points[:, 1]]
    )


ZOOM = 1.6  # [m] the side of the panel that follows the robot


def _scene(
    ax: Any,
    obstacle_map: ObstacleMap | None,
    cols: dict[str, np.ndarray],
    robots: list[str],
    rays: bool,
    legend: bool,
) -> dict[str, tuple]:
    """Draw the static picture on ``ax`` (obstacles, start, goal, reference) and create the
    moving artists of each robot: path, footprint, four wheels, bumper rays."""
    if obstacle_map is not None:
        figures.obstacles(ax, obstacle_map)
        ax.plot(*obstacle_map.start, "o", color="#2ca02c", ms=6, label="start / home", zorder=6)
        ax.plot(*obstacle_map.goal, "*", color="#d62728", ms=10, label="goal", zorder=6)
    if "x_ref" in cols:
        ax.plot(
            cols["x_ref"], cols["y_ref"], "--", color="0.2", lw=1.0, label="reference", zorder=4
        )
    colors = {"robot": "#1f77b4", "left": "#1f77b4", "right": "#d62728"}
    made = {}
    for name in robots:
        (path,) = ax.plot(
            [],
            [],
            color=colors[name],
            lw=1.4,
            zorder=5,
            label="path (CG)" if name == "robot" else f"{name} turn",
        )
        (body,) = ax.plot([], [], color=colors[name], lw=1.2, zorder=7)
        wheels = [
            ax.plot([], [], color=WHEEL_COLOR, lw=2.5, solid_capstyle="butt", zorder=8)[0]
            for _ in range(4)
        ]
        beams = (
            [
                ax.plot([], [], color="#9467bd", lw=0.6, alpha=0.8, zorder=6)[0]
                for _ in range(N_BUMPER)
            ]
            if rays
            else []
        )
        if beams and name == robots[0]:
            beams[0].set_label("bumper rays")
        made[name] = (path, body, wheels, beams)
    if legend:  # above the panels, never over the course
        handles, labels = ax.get_legend_handles_labels()
        ncol = len(labels) if ax.figure.get_figwidth() > 9 else -(-len(labels) // 2)
        ax.figure.legend(
            handles,
            labels,
            loc="upper right",
            ncol=ncol,
            fontsize=8,
            frameon=False,
            handlelength=1.5,
            columnspacing=1.0,
        )
    return made


GIF_MAGIC = (b"GIF87a", b"GIF89a")


def _output(run_dir: Path, output: Path | None) -> Path:
    """Where the GIF goes: ``output`` or RUN_DIR/animation.gif. Refused: a name that does not
    end in .gif, a directory, and an existing file that is not a GIF (a run's own data, or
    anything else the animation would destroy); an earlier animation is replaced."""
    out = Path(output) if output is not None else run_dir / "animation.gif"
    if out.suffix.lower() != ".gif":
        raise UsageError(
            f"--output {out}: must be a .gif file (got suffix {out.suffix or 'none'!r})"
        )
    if out.is_dir():
        raise UsageError(f"--output {out}: is a directory; give a .gif file path")
    if out.exists():
        try:
            with out.open("rb") as fh:
                head = fh.read(6)
        except OSError as exc:
            raise UsageError(
                f"--output {out}: cannot read it ({exc.strerror or exc}); refusing to overwrite it"
            ) from None
        if head not in GIF_MAGIC:
            raise UsageError(
                f"--output {out}: exists and is not a GIF; refusing to overwrite "
                "it (give a new .gif path)"
            )
    return out


def animate(
    run_dir: Path, output: Path | None = None, fps: float = 10.0, speed: float = 1.0
) -> tuple[Path, int]:
    """Write the GIF of ``run_dir``; returns (its path, the number of frames)."""
    if not 0.05 <= fps <= 50:  # a GIF's frame delay: 10 ms steps, at most 655 s
        raise UsageError(f"--fps must be in [0.05, 50] (got {fps:g})")
    if not 0 < speed <= 1000:
        raise UsageError(f"--speed must be in (0, 1000] (got {speed:g})")
    out = _output(Path(run_dir), output)
    cols, directions, cfg = _read_run(Path(run_dir))
    robot = _robot(cfg)
    obstacle_map = _map(cfg, robot)
    robots = ["left", "right"] if "left" in directions else ["robot"]
    rows = {
        name: np.array([d == name for d in directions])
        if name != "robot"
        else np.ones(len(directions), dtype=bool)
        for name in robots
    }
    t = cols["t"][rows[robots[0]]]
    # the frame count from the settings, before anything of that size is made
    step = speed / fps  # [s] of simulated time per frame (0 where it underflows)
    span = (float(t[-1]) + 1e-9) / step if step > 0 else math.inf
    count = math.floor(span) + 1 if span <= MAX_FRAMES else math.inf
    if count > MAX_FRAMES:
        least = float(t[-1]) * fps / (MAX_FRAMES - 1)  # the --speed that gives MAX_FRAMES
        raise UsageError(
            f"--speed {speed:g} at --fps {fps:g} makes {span:.3g} frames of "
            f"this {float(t[-1]):g} s run (at most {MAX_FRAMES}): --speed must "
            f"be in [{least:.3g}, 1000] here (or lower --fps)"
        )
    frames = np.arange(count) * step
    steps = np.clip(np.searchsorted(t, frames), 0, len(t) - 1)
    # the course's extent: every robot's path and every obstacle
    xs = np.concatenate([cols["x"][rows[n]] for n in robots])
    ys = np.concatenate([cols["y"][rows[n]] for n in robots])
    pad = robot.front_distance + 0.3
    x0, x1, y0, y1 = xs.min() - pad, xs.max() + pad, ys.min() - pad, ys.max() + pad
    if obstacle_map is not None and obstacle_map.bounds is not None:
        bx0, by0, bx1, by1 = obstacle_map.bounds
        x0, x1, y0, y1 = (
            min(x0, bx0 - 0.1),
            max(x1, bx1 + 0.1),
            min(y0, by0 - 0.1),
            max(y1, by1 + 0.1),
        )
    if obstacle_map is not None and obstacle_map.obstacles:
        every = np.vstack([ob.outline for ob in obstacle_map.obstacles])
        x0, x1 = min(x0, every[:, 0].min() - 0.1), max(x1, every[:, 0].max() + 0.1)
        y0, y1 = min(y0, every[:, 1].min() - 0.1), max(y1, every[:, 1].max() + 0.1)
    plt = figures.pyplot()
    from PIL import Image  # noqa: PLC0415 (Pillow: only here)

    # the course panel sized to its aspect, and a square panel that follows the robot
    height = 3.0
    course_w = float(np.clip(height * (x1 - x0) / max(y1 - y0, 1e-9), 2.5, 8.0))
    width = course_w + height + 0.9
    fig = plt.figure(figsize=(width, height + 1.0), dpi=DPI)
    grid = fig.add_gridspec(
        1,
        2,
        width_ratios=[course_w, height],
        left=0.6 / width,
        right=1 - 0.1 / width,
        bottom=0.5 / (height + 1.0),
        top=1 - 0.5 / (height + 1.0),
        wspace=0.1,
    )
    ax, zoom = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    ax.set_aspect("equal", adjustable="box")
    zoom.set_aspect("equal", adjustable="box")
    zoom.set_box_aspect(1)
    has_rays = "bumper_00" in cols
    main = _scene(ax, obstacle_map, cols, robots, has_rays, legend=True)
    near = _scene(zoom, obstacle_map, cols, robots, has_rays, legend=False)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    zoom.set_xticks([])
    zoom.set_yticks([])
    zoom.grid(False)
    zoom.set_title(f"following the robot ({ZOOM:g} m × {ZOOM:g} m)", fontsize=9)
    zoom.set_xlim(-ZOOM / 2, ZOOM / 2)
    zoom.set_ylim(-ZOOM / 2, ZOOM / 2)
    clock = fig.text(0.01, 0.975, "", fontsize=9, family="monospace", va="top")
    outline = _outline(robot)
    r = robot.wheel_radius
    wheel = np.array([[-r, 0.0], [r, 0.0]])
    half = 0.5 * robot.track
    fov = math.radians(FIELD_OF_VIEW_DEG)
    moving = [a for made in main.values() for a in (made[0], made[1], *made[2], *made[3])]
    # the following panel: its frame is static, everything in it moves (drawn each frame)
    for text in list(zoom.texts):  # obstacle names: the course panel has them
        text.remove()
    obstacles = [p for p in zoom.patches]
    centres = np.array([p.get_path().vertices.mean(axis=0) for p in obstacles]).reshape(-1, 2)
    radii = np.array([np.ptp(p.get_path().vertices, axis=0).max() for p in obstacles])
    lines = [line for line in zoom.lines]
    for a in (*moving, *obstacles, *lines, clock):
        a.set_animated(True)  # not in the static picture: drawn each frame
    reference = next((line for line in lines if line.get_label() == "reference"), None)
    ref_xy = (cols["x_ref"], cols["y_ref"]) if "x_ref" in cols else None
    stride = max(1, len(t) // 2000)  # the course panel's path: at most ~2000 points

    shown: list = []  # the obstacles near the robot (the following panel draws those)

    def update(frame: int) -> None:
        k = int(steps[frame])
        for name in robots:
            sel = rows[name]
            x, y, psi = cols["x"][sel], cols["y"][sel], cols["psi"][sel]
            delta = cols["delta"][sel][k]
            placed = _place(outline, x[k], y[k], psi[k])
            axles = [
                (-robot.rear_distance, half, 0.0),
                (-robot.rear_distance, -half, 0.0),
                (robot.front_distance, half, delta),
                (robot.front_distance, -half, delta),
            ]
            shapes = []
            for ax_x, ax_y, steer in axles:
                c, s = math.cos(steer), math.sin(steer)
                local = np.column_stack([ax_x + c * wheel[:, 0], ax_y + s * wheel[:, 0]])
                shapes.append(_place(local, x[k], y[k], psi[k]))
            beams = []
            if has_rays:
                for i in range(N_BUMPER):
                    frac = i / (N_BUMPER - 1) - 0.5
                    o = _place(
                        np.array([[robot.front_distance, -frac * robot.bumper_width]]),
                        x[k],
                        y[k],
                        psi[k],
                    )[0]
                    ang = psi[k] - frac * fov
                    rng = cols[f"bumper_{i:02d}"][sel][k]
                    beams.append(
                        ([o[0], o[0] + rng * math.cos(ang)], [o[1], o[1] + rng * math.sin(ang)])
                    )
            window = (np.abs(x[: k + 1] - x[k]) < ZOOM) & (np.abs(y[: k + 1] - y[k]) < ZOOM)
            for made, (px, py) in (
                (main[name], (x[: k + 1 : stride], y[: k + 1 : stride])),
                (near[name], (x[: k + 1][window], y[: k + 1][window])),
            ):
                path, body, wheels, rays = made
                path.set_data(px, py)
                body.set_data(placed[:, 0], placed[:, 1])
                for line, w in zip(wheels, shapes, strict=True):
                    line.set_data(w[:, 0], w[:, 1])
                for line, (bx, by) in zip(rays, beams, strict=True):
                    line.set_data(bx, by)
        first = rows[robots[0]]
        cx, cy = cols["x"][first][k], cols["y"][first][k]
        zoom.set_xlim(cx - ZOOM / 2, cx + ZOOM / 2)
        zoom.set_ylim(cy - ZOOM / 2, cy + ZOOM / 2)
        if reference is not None and ref_xy is not None:
            near_ref = (np.abs(ref_xy[0] - cx) < ZOOM) & (np.abs(ref_xy[1] - cy) < ZOOM)
            reference.set_data(ref_xy[0][near_ref], ref_xy[1][near_ref])
        shown[:] = [
            p
            for p, c, r in zip(obstacles, centres, radii, strict=True)
            if abs(c[0] - cx) < ZOOM + r and abs(c[1] - cy) < ZOOM + r
        ]
        delta0 = math.degrees(cols["delta"][first][k])
        clock.set_text(
            f"t = {t[k]:5.1f} s   steering δ = {delta0:+5.1f}°"
            + ("  (left turn)" if len(robots) > 1 else "")
        )

    # Blitting: the static picture (obstacles, reference, axes, legend) is drawn once; each
    # frame restores it and draws the moving artists and the small following panel (~5 ms a
    # frame, where a full draw takes ~0.2 s). One palette for every frame, and Pillow stores
    # each frame as its difference from the last: a 1000-frame run is about 4 MB.
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)

    def render(frame: int) -> Any:
        update(frame)
        fig.canvas.restore_region(background)
        for artist in moving:
            ax.draw_artist(artist)
        fig.draw_artist(clock)
        for artist in (*shown, *lines):
            zoom.draw_artist(artist)
        return Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[:, :, :3])

    palette = render(len(frames) // 2).quantize(colors=64, dither=Image.Dither.NONE)
    images = [
        render(i).quantize(palette=palette, dither=Image.Dither.NONE) for i in range(len(frames))
    ]
    plt.close(fig)
    # a name of this writer's own (two animations of one run at once do not share it); the
    # suffix last: Pillow reads the format from it
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.{uuid.uuid4().hex[:12]}.part{out.suffix}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        images[0].save(
            tmp,
            format="GIF",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
        )
        os.replace(tmp, out)  # complete, or not there
    except OSError as exc:
        raise UsageError(f"--output {out}: cannot write ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)
    return out, len(frames)
