"""The packed gain vector every tracker reads: the shared part (``G_*``) and a tracker's block.

The shared part holds what every tracker of the slot uses the same way: the steering-angle
loop, the steering limit's share, the speed floor, the acceleration bound, the adhesion it may
use, the control period and which model it inverts. The flatness law reads all of it; the
others read what they need. After it comes the tracker's kind (``G_TRACKER``, an index into
:data:`ackermann.core.trackers.TRACKERS`) and its own parameters, ``N_TRACKER_PARAMS`` slots
from ``G_TRACKER_PARAMS`` (each tracker's module names its slots, zeros beyond them).
"""

from __future__ import annotations

(
    G_KP,
    G_KD,
    G_KSTEER,
    G_VMIN,
    G_STEER_USE,
    G_AMAX,
    G_CREEP,
    G_DT,
    G_GRIP,
    G_SHARE,
    G_LAW,
    G_SLIP,
    G_MODEL,
    G_TRACKER,
) = range(14)
G_TRACKER_PARAMS = 14  # the tracker's own block starts here
N_TRACKER_PARAMS = 64
N_GAINS = G_TRACKER_PARAMS + N_TRACKER_PARAMS
LAWS = ("sideslip", "paper")  # G_LAW: 0 = the sideslip dynamics, 1 = the paper's quasi-static
MODELS = ("nominal", "known")  # G_MODEL: 0 = the symmetric robot, 1 = its known asymmetry
# what a tracker keeps per robot from step to step (the loop's Memory.tracker row): the path
# index it is nearest to, then the tracker's own
TRACKER_MEMORY = 128  # (MPPI's mean sequence of up to 126 periods)
M_NEAREST = 0
