"""The closed-loop evaluation written plainly in numpy, one array operation per formula: the
reference the compiled evaluation (``core/evaluation.py``) is held to. It reads a finished,
finite run the way ``evaluate_closed_loop`` does and returns its metrics and signals."""

from __future__ import annotations

import math

import numpy as np

from ackermann.core.contact import footprint_clearance, pack_obstacles


def wall_clearance(bounds, poses: np.ndarray, rear: float, front: float, half: float) -> np.ndarray:
    """``(K,)`` least distance [m] from the footprint's corners to the arena walls (inf if
    none); negative once a corner is outside the arena."""
    if bounds is None:
        return np.full(len(poses), np.inf)
    x0, y0, x1, y1 = bounds
    c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
    bx = np.array([-rear, front, front, -rear])
    by = np.array([-half, -half, half, half])
    wx = poses[:, :1] + c * bx - s * by
    wy = poses[:, 1:2] + s * bx + c * by
    inside = np.minimum(np.minimum(wx - x0, x1 - wx), np.minimum(wy - y0, y1 - wy))
    return inside.min(axis=1)


def clearance(obstacle_map, robot, poses: np.ndarray) -> np.ndarray:
    circles, edges, starts = pack_obstacles(obstacle_map)
    rear, front, half = robot.rear_distance, robot.front_distance, 0.5 * robot.track
    return np.minimum(
        footprint_clearance(poses, rear, front, half, circles, edges, starts),
        wall_clearance(obstacle_map.bounds, poses, rear, front, half),
    )


def count_contacts(clearance: np.ndarray) -> int:
    """Number of collision events: entries into overlap (clearance < 0)."""
    hit = clearance < 0
    return int(hit[0]) + int(np.sum(hit[1:] & ~hit[:-1]))


def lateral_acceleration(t, x, y, psi) -> np.ndarray:
    """Body-lateral component of the CG's acceleration, by second differences of the path."""
    ax = np.gradient(np.gradient(x, t), t)
    ay = np.gradient(np.gradient(y, t), t)
    return -np.sin(psi) * ax + np.cos(psi) * ay


def oscillation(t, signal, window, span: float = 0.5) -> float:
    """RMS of ``signal`` about its centred ``span``-second moving average, over ``window``."""
    n = min(max(1, int(round(span / (t[1] - t[0])))), len(signal))
    smooth = np.convolve(signal, np.ones(n) / n, mode="same")
    return float(np.sqrt(np.mean((signal - smooth)[window] ** 2)))


def evaluate(run, reference, obstacle_map, robot, scenario) -> tuple[dict, dict]:
    """(metrics but sim_time and outcome, signals error / a_lat / clearance) of robot 0 of a
    finite ``run``, cut at its first contact when the scenario stops there."""
    t = run.t
    poses = np.column_stack([run.state("x")[:, 0], run.state("y")[:, 0], run.state("psi")[:, 0]])
    clear = clearance(obstacle_map, robot, poses)
    contact = np.flatnonzero(clear < 0)
    first_contact = float(t[contact[0]]) if contact.size else math.nan
    end = len(t) - 1
    if scenario.stop_at_collision and contact.size:
        end = int(contact[0])
    t, poses, clear = t[: end + 1], poses[: end + 1], clear[: end + 1]
    commands = run.commands[:end, 0]
    x, y, psi = poses[:, 0], poses[:, 1], poses[:, 2]
    ref = run.references[: end + 1, 0]
    error = np.hypot(x - ref[:, 0], y - ref[:, 1])
    a_lat = lateral_acceleration(t, x, y, psi) if len(t) > 1 else np.zeros(len(t))
    steady = (t >= scenario.steady_start) & (t <= reference.arrival_time)
    if not steady.any():
        steady = np.ones_like(t, dtype=bool)
    goal, start = np.asarray(obstacle_map.goal), np.asarray(obstacle_map.start)
    reached = bool(np.min(np.hypot(x - goal[0], y - goal[1])) <= scenario.goal_tolerance)
    home = math.hypot(x[-1] - start[0], y[-1] - start[1]) <= scenario.home_tolerance
    saturated = np.abs(commands[:, 0]) >= 0.999 * robot.max_steer_rate_command
    metrics = {
        "rms_error": float(np.sqrt(np.mean(error**2))),
        "rms_error_steady": float(np.sqrt(np.mean(error[steady] ** 2))),
        "max_error": float(error.max()),
        "mean_error": float(error.mean()),
        "final_error": float(error[-1]),
        "collisions": count_contacts(clear),
        "min_clearance": float(clear.min()) if np.isfinite(clear.min()) else math.inf,
        "goal_reached": reached,
        "returned_home": reached and home,
        "steer_saturation": float(np.mean(saturated)) if len(commands) else 0.0,
        "a_lat_rms": float(np.sqrt(np.mean(a_lat[steady] ** 2))),
        "a_lat_oscillation": oscillation(t, a_lat, steady) if len(t) > 1 else 0.0,
        "first_collision_time": first_contact,
    }
    return metrics, {"error": error, "a_lat": a_lat, "clearance": clear}
