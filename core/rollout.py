"""The one result type of every run, open- or closed-loop, and the open-loop entry point."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import Plant


@dataclass(frozen=True, eq=False)
class Trajectory:
    """States and commands of a batch of robots over time (open- or closed-loop).

    Attributes:
        t: ``(K+1,)`` times [s] of the states.
        states: ``(K+1, B, n_states)``; columns named by ``state_names`` then the dead-time line.
        commands: ``(K, B, 2)`` commands held over [t_k, t_k+1): u1 [rad/s], u2 [V] (in closed
            loop: applied, after any compensation or correction).
        state_names: names of the physical state columns.
        references: ``(K+1, B, 6)`` x, y, dx, dy, ddx, ddy of the reference (closed loop;
            None open loop).
        corrections: ``(K, B, 2)`` the compensation's and correction hook's part of
            ``commands`` (zeros without either; None open loop or when not recorded).
        steer_demand: ``(K, B)`` the tracking law's steering-angle demand delta_des [rad]
            (the wheels' angle: the servo's plus the misalignment with ``controller.model=known``)
            (None open loop or when not recorded).
        estimates: ``(K, B, 4)`` residual estimates the compensation used (None without
            compensation or when not recorded; see :mod:`ackermann.core.compensation`).
        state_estimates: ``(K, B, 6)`` what the state estimator made of the measurement at
            each control step, x, y, psi, v_x, delta, omega_delta (None without an estimator
            or when not recorded; see :mod:`ackermann.core.estimation`).
    """

    t: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    state_names: tuple[str, ...]
    references: np.ndarray | None = None
    corrections: np.ndarray | None = None
    steer_demand: np.ndarray | None = None
    estimates: np.ndarray | None = None
    state_estimates: np.ndarray | None = None

    def state(self, name: str) -> np.ndarray:
        """``(K+1, B)`` time series of one named state."""
        return self.states[:, :, self.state_names.index(name)]

    @property
    def batch(self) -> int:
        return int(self.states.shape[1])


def rollout(
    plant: Plant, initial: np.ndarray, commands: np.ndarray, *, t0: float = 0.0
) -> Trajectory:
    """Run ``plant`` from ``initial`` ``(B, n)`` under ``commands`` ``(K, B, 2)``."""
    states = plant.rollout(initial, commands)
    t = t0 + plant.dt * np.arange(states.shape[0])
    return Trajectory(
        t=t,
        states=states,
        commands=np.asarray(commands, dtype=float),
        state_names=plant.state_names,
    )
