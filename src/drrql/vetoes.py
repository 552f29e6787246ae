"""MSAV — Modular State-Action Vetoes (paper Eq. 6; Fernandez-Gauna et al. 2015, ref. [8]).

Each robot has three veto modules, each keyed by its own small state subspace and the action
(SPEC §2), and fed by the decomposed UTS signals R_c^U of the classes it watches:

| module    | key                                                       | fed by                      |
|-----------|-----------------------------------------------------------|-----------------------------|
| stretch   | offsets predecessor − robot and successor − robot          | overstretch                 |
| collision | the four obstacle flags                                   | collision, hose_crossing    |
| bounds    | the robot's absolute cell                                 | out_of_bounds               |

Key spaces: stretch (D + 1)·D keys (digit of the predecessor offset × (D + 1) + digit of the
successor offset, D = "no successor" for the tip); collision 16; bounds (2w + 1)(2h + 1); the
three are laid end to end in one (N, keys, 5) array of failures and one of tries.

When a robot's own move ends in a UTS, every module fed by a violated class counts a failure of
(its key before the move, the commanded action); every move counts a try. A pair is vetoed once
it has failed and its failure rate reaches ``threshold`` (0 = at the first failure, which is proof
in the deterministic task) [ours]. ``none`` is never vetoed: a robot that does not move breaks
nothing. The arrays are dense per robot (small: 2,827 keys × 5 actions on the paper's task).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .constants import (
    COLLISION_BIT,
    HOSE_CROSSING_BIT,
    N_ACTIONS,
    NONE,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
)
from .rules import offset_index

MODULE_NAMES = ("stretch", "collision", "bounds")
#: The violation bits that feed each module, in MODULE_NAMES order.
ALL_ACTIONS = (1 << N_ACTIONS) - 1


class Vetoes(NamedTuple):
    """Failure and try counts of all three modules of every robot: (N, K, 5) int32 each.

    The modules' key spaces are laid end to end along axis 1: stretch keys first, then the
    16 collision keys (from :func:`collision_base`), then the cells (from :func:`bounds_base`).
    """

    fails: np.ndarray
    tries: np.ndarray


def module_sizes(task) -> tuple[int, int, int]:
    """Key-space sizes of the stretch, collision and bounds modules for a HoseTask."""
    d = task.n_offsets
    return (d + 1) * d, 16, (2 * task.half_width + 1) * (2 * task.half_height + 1)


def new_vetoes(task) -> Vetoes:
    """Empty modules for every robot of ``task`` (a HoseTask)."""
    shape = (task.n_robots, sum(module_sizes(task)), N_ACTIONS)
    return Vetoes(np.zeros(shape, dtype=np.int32), np.zeros(shape, dtype=np.int32))


@njit(cache=True, inline="always")
def collision_base(lay) -> int:
    return (lay.n_offsets + 1) * lay.n_offsets


@njit(cache=True, inline="always")
def bounds_base(lay) -> int:
    return collision_base(lay) + 16


@njit(cache=True, inline="always")
def stretch_key(verts, robot, lay, disc_index) -> int:
    """Digit of V_{r−1} − V_r times (D + 1) plus digit of V_{r+1} − V_r (D for the tip)."""
    v = robot + 1
    pred = offset_index(
        verts[v - 1, 0] - verts[v, 0], verts[v - 1, 1] - verts[v, 1], lay, disc_index
    )
    if v == verts.shape[0] - 1:
        succ = lay.n_offsets
    else:
        succ = offset_index(
            verts[v + 1, 0] - verts[v, 0], verts[v + 1, 1] - verts[v, 1], lay, disc_index
        )
    return pred * (lay.n_offsets + 1) + succ


@njit(cache=True, inline="always")
def collision_key(flags, lay) -> int:
    """The four obstacle flags as a number 0 … 15, after the stretch keys."""
    return collision_base(lay) + flags


@njit(cache=True, inline="always")
def bounds_key(verts, robot, lay) -> int:
    """Row-major index of the robot's absolute cell, after the collision keys."""
    v = robot + 1
    cell = (
        (verts[v, 0] + lay.half_width) * (2 * lay.half_height + 1) + verts[v, 1] + lay.half_height
    )
    return bounds_base(lay) + cell


@njit(cache=True, inline="always")
def _vetoed(fails, tries, robot, key, a, threshold) -> bool:
    f = fails[robot, key, a]
    return f > 0 and f >= threshold * tries[robot, key, a]


@njit(cache=True)
def allowed_actions(fails, tries, robot, verts, flags, lay, disc_index, threshold) -> int:
    """Bit mask of the actions no module of robot vetoes in state ``verts`` (``none`` always)."""
    sk = stretch_key(verts, robot, lay, disc_index)
    ck = collision_key(flags, lay)
    bk = bounds_key(verts, robot, lay)
    allowed = 1 << NONE
    for a in range(NONE):
        if not (
            _vetoed(fails, tries, robot, sk, a, threshold)
            or _vetoed(fails, tries, robot, ck, a, threshold)
            or _vetoed(fails, tries, robot, bk, a, threshold)
        ):
            allowed |= 1 << a
    return allowed


@njit(cache=True)
def record(fails, tries, robot, verts, flags, lay, disc_index, action, bits) -> None:
    """After robot's move from ``verts``: a try of (key, action) in each module, and a failure in
    each module fed by a violated class. ``none`` is never counted (never vetoed)."""
    if action == NONE:
        return
    sk = stretch_key(verts, robot, lay, disc_index)
    ck = collision_key(flags, lay)
    bk = bounds_key(verts, robot, lay)
    tries[robot, sk, action] += 1
    tries[robot, ck, action] += 1
    tries[robot, bk, action] += 1
    if bits & OVERSTRETCH_BIT:
        fails[robot, sk, action] += 1
    if bits & (COLLISION_BIT | HOSE_CROSSING_BIT):
        fails[robot, ck, action] += 1
    if bits & OUT_OF_BOUNDS_BIT:
        fails[robot, bk, action] += 1


def count_vetoes(vetoes: Vetoes, task, threshold: float) -> dict[str, int]:
    """Number of vetoed (key, action) pairs per module, all robots together."""
    vetoed = (vetoes.fails > 0) & (vetoes.fails >= threshold * vetoes.tries)
    bounds = np.cumsum((0, *module_sizes(task)))
    return {
        name: int(vetoed[:, bounds[m] : bounds[m + 1]].sum()) for m, name in enumerate(MODULE_NAMES)
    }
