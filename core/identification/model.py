"""The identification model: the plant over a log, shot segment by segment, for a population
of parameter rows at once.

Multiple shooting: the log is cut into segments of ``segment`` seconds; each starts from its
own initial state and runs the logged commands open loop to its end. Every segment's start
in the measured integrators (position, heading, steering angle) is fitted with the
parameters: one measured sample would carry its noise through the segment (a steering angle
0.003 rad off turns the heading by 0.02 rad in 2 s at 1 m/s). The stable states (the speed,
the slip plant's lateral speed and yaw rate, the servo's rate) and any channel not measured
carry on from the previous segment's end; a record's first segment starts from the
measurement. An error in the
parameters then shows within every segment, and a segment's error in position cannot grow
over the whole log (a misalignment's heading drift would otherwise swamp every other effect).

The steering dead time is each row's own: d = (n + f) dt with 0 < f <= 1 runs the row's
steering commands n samples late through the plant's one-sample line, whose fraction f switches
the command at f dt of the period (:func:`ackermann.core.dynamics.advance`); d is continuous in
(n, f), so the least-squares fit can move it by fractions of a sample.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ackermann.core import dynamics as dyn

DEAD_TIME_FLOOR = 1e-9  # [samples] a dead time below this runs as this (the line's f > 0)


def dead_time_rows(dead_times: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(shift, fraction)`` per row for dead times [s]: d = (shift + fraction) dt with
    0 < fraction <= 1 (a whole number of samples n runs as n - 1 whole and one line sample)."""
    steps = np.maximum(np.asarray(dead_times, dtype=float) / dt, DEAD_TIME_FLOOR)
    shift = np.ceil(steps - 1e-12) - 1.0
    fraction = steps - shift
    return shift.astype(np.int64), fraction


@njit(cache=True, parallel=True, error_model="numpy")
def shoot(
    params: np.ndarray,
    shifts: np.ndarray,
    commands: np.ndarray,
    seg_start: np.ndarray,
    seg_stop: np.ndarray,
    seg_record: np.ndarray,
    record_start: np.ndarray,
    init: np.ndarray,
    slot: np.ndarray,
    dynamic: bool,
    dt: float,
    substeps: int,
    out: np.ndarray,
) -> None:
    """Simulate every parameter row over every segment, into ``out`` ``(R, slots, n_phys)``.

    Args:
        params: ``(R, N_PARAMS)`` one packed parameter row a robot hypothesis.
        shifts: ``(R,)`` whole samples the row's steering commands run late.
        commands: ``(K+1, 2)`` the log's commands (u1, u2) held from each sample.
        seg_start, seg_stop: ``(S,)`` each segment's first and last sample.
        seg_record: ``(S,)`` 1 for a record's first segment, -1 for the others.
        record_start: ``(S,)`` the first sample of each segment's record.
        init: ``(R, S, n_phys)`` the state a row's segment starts from, NaN where it carries
            on from the previous segment's end (the servo's rate always does).
        slot: ``(K+1,)`` where a sample's simulated state goes in ``out`` (-1: not kept). A
            segment's own start is never written; the sample where one segment ends and the
            next starts is the ending one's.
    """
    n_rows = params.shape[0]
    n_phys = out.shape[2]
    for i in prange(n_rows):
        r = np.int64(i)
        state = np.zeros((1, n_phys + 1))
        nxt = np.zeros((1, n_phys + 1))
        cmd = np.zeros((1, 2))
        row = params[r : r + 1]
        shift = shifts[r]
        for s in range(seg_start.shape[0]):
            k0 = seg_start[s]
            first = record_start[s]
            rec = seg_record[s]
            if rec >= 0:  # a record's first segment: nothing to carry on from (0 unmeasured)
                for j in range(n_phys):
                    state[0, j] = 0.0
            for j in range(n_phys):
                if not np.isnan(init[r, s, j]):
                    state[0, j] = init[r, s, j]
            if rec >= 0:
                if dynamic:  # the no-slip lateral motion where not measured
                    t = np.tan(state[0, dyn.DELTA] + row[0, dyn.P_MISALIGN])
                    lr_over_l = row[0, dyn.P_REAR_DIST] / row[0, dyn.P_WHEELBASE]
                    if np.isnan(init[r, s, dyn.VY]):
                        state[0, dyn.VY] = lr_over_l * t * state[0, dyn.VX]
                    if np.isnan(init[r, s, dyn.YAW_RATE]):
                        state[0, dyn.YAW_RATE] = t * state[0, dyn.VX] / row[0, dyn.P_WHEELBASE]
            state[0, n_phys] = commands[max(k0 - 1 - shift, first), 0]
            for k in range(k0, seg_stop[s]):
                cmd[0, 0] = commands[max(k - shift, first), 0]
                cmd[0, 1] = commands[k, 1]
                dyn.advance(state, cmd, row, 0, dynamic, 1, dt, substeps, nxt)
                for j in range(n_phys + 1):
                    state[0, j] = nxt[0, j]
                if slot[k + 1] >= 0:
                    for j in range(n_phys):
                        out[r, slot[k + 1], j] = state[0, j]


# the compiled entry points a caller waits for on a cold cache, by what they run
COMPILED = {"identification": shoot}
