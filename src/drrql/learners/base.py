"""What every learner provides (:class:`Learner`) and the pieces every learner's kernel shares:
the counters' layout and the tip-cell record."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numba import njit

#: Slots of every learner's ``counters`` array.
LOCAL_MOVES, TIP_CELLS, FIRST_TRAIN_GOAL, TRAIN_GOALS = range(4)
N_COUNTERS = 4


@njit(cache=True)
def mark_tip(verts, lay, tip_seen, counters):
    """Count the tip's cell if it is new (docs/spec.md §3: distinct tip cells in non-violating states)."""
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


@runtime_checkable
class Learner(Protocol):
    """The interface the protocol (:func:`drrql.protocol.train`), the run files and the plots use.

    A learner is built as ``cls(task, cfg, **options)`` from a :class:`drrql.HoseTask`, a
    :class:`drrql.config.LearnerConfig` and its registry row's options. Most learners get the
    record below by subclassing :class:`TrainingRecord`.
    """

    POLICIES: tuple[str, ...]
    """The greedy policies it is evaluated with: ``round_robin``, ``composed``, ``joint``."""

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        """Run training episodes first_episode … last_episode − 1 (their exploration schedule
        follows the episode numbers); randomness only from ``rng``."""

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy episode without learning: (discounted return on the local clock, outcome
        code, length in local moves for round_robin, in joint steps otherwise)."""

    @property
    def tip_cells(self) -> int:
        """Distinct tip cells met in non-violating training states."""

    @property
    def local_moves(self) -> int:
        """Local moves trained so far."""

    @property
    def first_train_goal(self) -> int:
        """The first training episode (1-based) that reached the goal, else −1."""

    def visited_states(self) -> int:
        """Table rows in use."""

    def nbytes(self) -> int:
        """Bytes of every array the learner holds."""

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the learner (saved as tables.npz and in checkpoints)."""

    def load_state_arrays(self, arrays: Mapping[str, Any]) -> None:
        """Restore :meth:`state_arrays`; training then continues exactly where it stopped."""
