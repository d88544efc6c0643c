"""The earlier name of :mod:`ackermann.core.contact` (bumper ranges and footprint collisions),
kept so that scripts importing it still run. The ``sensors`` config group is measurement
noise: :mod:`ackermann.core.measurement`."""

from __future__ import annotations

from .contact import (
    FIELD_OF_VIEW_DEG,
    MAX_RANGE,
    N_BUMPER,
    PRUNE_MARGIN,
    bumper_ranges,
    footprint_clearance,
    pack_obstacles,
    wall_edges,
)

__all__ = [
    "FIELD_OF_VIEW_DEG",
    "MAX_RANGE",
    "N_BUMPER",
    "PRUNE_MARGIN",
    "bumper_ranges",
    "footprint_clearance",
    "pack_obstacles",
    "wall_edges",
]
