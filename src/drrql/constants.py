"""Names of the task's actions, violation classes and outcomes, defined once.

Everything else imports these; nothing else spells an action order or a bit value.
"""

from __future__ import annotations

import numpy as np

#: Action indices, in the authors' code order (docs/spec.md §1.1).
UP, RIGHT, DOWN, LEFT, NONE = 0, 1, 2, 3, 4
ACTION_NAMES: tuple[str, ...] = ("up", "right", "down", "left", "none")
N_ACTIONS = 5
#: Cell displacement of each action, row = action index: (dx, dy).
ACTION_DELTAS = np.array([[0, 1], [1, 0], [0, -1], [-1, 0], [0, 0]], dtype=np.int64)
#: The four moving actions, in the order of the obstacle-flag bits.
MOVES = (UP, RIGHT, DOWN, LEFT)

#: Violation classes in the spec's order; bit value of class c is 1 << c.
VIOLATION_NAMES: tuple[str, ...] = ("out_of_bounds", "collision", "overstretch", "hose_crossing")
OUT_OF_BOUNDS_BIT = 1 << 0
COLLISION_BIT = 1 << 1
OVERSTRETCH_BIT = 1 << 2
HOSE_CROSSING_BIT = 1 << 3
N_CLASSES = len(VIOLATION_NAMES)

#: Outcome codes: `ok`, `goal`, then one per violation class in the spec's order.
OK, GOAL, OUTCOME_OUT_OF_BOUNDS, OUTCOME_COLLISION, OUTCOME_OVERSTRETCH, OUTCOME_HOSE_CROSSING = (
    range(6)
)
OUTCOME_NAMES: tuple[str, ...] = ("ok", "goal", *VIOLATION_NAMES)
#: Outcome code of the violation class with bit index c is FIRST_VIOLATION_OUTCOME + c.
FIRST_VIOLATION_OUTCOME = OUTCOME_OUT_OF_BOUNDS


def violation_names(bits: int) -> tuple[str, ...]:
    """The names of the classes set in a violation bitmask, in the spec's order."""
    return tuple(name for c, name in enumerate(VIOLATION_NAMES) if bits >> c & 1)
