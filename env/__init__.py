"""ackermann as a Gymnasium environment: importing this package registers ``ackermann/Track-v0``.

    import gymnasium
    import ackermann.env  # noqa: F401 (registers the environment)

    env = gymnasium.make("ackermann/Track-v0", overrides=["obstacles=dense"])
    envs = gymnasium.make_vec(
        "ackermann/Track-v0", num_envs=64, vectorization_mode="vector_entry_point"
    )

``make_vec`` with ``vector_entry_point`` gives :class:`~ackermann.env.track.TrackVectorEnv`,
every robot stepped in one compiled call. Needs the ``env`` extra
(``pip install 'ackermann-runner[env]'``). docs/env.md describes the spaces, the reward and
the episodes.
"""

from __future__ import annotations

import gymnasium

from .track import EnvError, TrackEnv, TrackVectorEnv

ID = "ackermann/Track-v0"

if ID not in gymnasium.registry:
    gymnasium.register(
        id=ID,
        entry_point="ackermann.env.track:TrackEnv",
        vector_entry_point="ackermann.env.track:TrackVectorEnv",
    )

__all__ = ["ID", "EnvError", "TrackEnv", "TrackVectorEnv"]
