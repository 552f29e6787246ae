"""Pieces every learner's kernel shares: the counters' layout and the tip-cell record."""

from __future__ import annotations

from numba import njit

#: Slots of every learner's ``counters`` array.
LOCAL_MOVES, TIP_CELLS, FIRST_TRAIN_GOAL, TRAIN_GOALS = range(4)
N_COUNTERS = 4


@njit(cache=True)
def mark_tip(verts, lay, tip_seen, counters):
    """Count the tip's cell if it is new (SPEC §3: distinct tip cells in non-violating states)."""
    tip = verts.shape[0] - 1
    x, y = verts[tip, 0] + lay.half_width, verts[tip, 1] + lay.half_height
    if not tip_seen[x, y]:
        tip_seen[x, y] = True
        counters[TIP_CELLS] += 1
