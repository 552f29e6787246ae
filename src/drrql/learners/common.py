"""Pieces every learner's kernel shares: the counters' layout and the tip-cell record."""

from __future__ import annotations

import numpy as np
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


class TrainingRecord:
    """What every learner records while training: the tip cells met and the counters above.

    Learners call :meth:`_new_record` in their constructor and pass ``tip_seen`` and ``counters``
    to their kernels; the protocol reads the properties.
    """

    tip_seen: np.ndarray  # (2w+1, 2h+1) bool
    counters: np.ndarray  # (N_COUNTERS,) int64

    def _new_record(self, task) -> None:
        self.tip_seen = np.zeros((2 * task.half_width + 1, 2 * task.half_height + 1), dtype=bool)
        self.counters = np.zeros(N_COUNTERS, dtype=np.int64)
        self.counters[FIRST_TRAIN_GOAL] = -1

    @property
    def tip_cells(self) -> int:
        """Distinct tip cells met in non-violating training states (start included)."""
        return int(self.counters[TIP_CELLS])

    @property
    def local_moves(self) -> int:
        """Local moves trained so far (a joint step counts N)."""
        return int(self.counters[LOCAL_MOVES])

    @property
    def train_goals(self) -> int:
        """Training episodes that reached the goal."""
        return int(self.counters[TRAIN_GOALS])

    @property
    def first_train_goal(self) -> int:
        """The number of the first training episode (1-based) whose tip reached the goal, else −1."""
        first = int(self.counters[FIRST_TRAIN_GOAL])
        return first + 1 if first >= 0 else -1
