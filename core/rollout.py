"""One entry point for open-loop runs, returning a frozen trajectory object."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import Plant


@dataclass(frozen=True)
class Trajectory:
    """States and commands of a batch of robots over time.

    Attributes:
        t: ``(K+1,)`` times [s] of the states.
        states: ``(K+1, B, n_states)``; columns named by ``state_names`` then the dead-time line.
        commands: ``(K, B, 2)`` commands held over [t_k, t_k+1): u1 [rad/s], u2 [V].
        state_names: names of the physical state columns.
    """

    t: np.ndarray
    states: np.ndarray
    commands: np.ndarray
    state_names: tuple[str, ...]

    def state(self, name: str) -> np.ndarray:
        """``(K+1, B)`` time series of one named state."""
        return self.states[:, :, self.state_names.index(name)]

    @property
    def batch(self) -> int:
        return self.states.shape[1]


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
