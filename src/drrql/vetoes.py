"""MSAV — Modular State-Action Vetoes (paper Eq. 6; docs/spec.md §2.3).

Each robot has veto modules, each keyed by its own small state subspace and the action, and fed
by the decomposed UTS signals R_c^U of the violation classes it watches. The modules are the rows
of :data:`MODULES`:

| module    | key                                                 | fed by                   |
|-----------|-----------------------------------------------------|--------------------------|
| stretch   | offsets predecessor − robot and successor − robot    | overstretch              |
| collision | the four obstacle flags                             | collision, hose_crossing |
| bounds    | the robot's absolute cell                           | out_of_bounds            |

Key spaces: stretch (D + 1)·D keys (digit of the predecessor offset × (D + 1) + digit of the
successor offset, D = "no successor" for the tip); collision 2^4 (one bit per flag); bounds
(2w + 1)(2h + 1). They are laid end to end in one (N, keys, 5) array of failures and one of
tries; module m's keys start at ``base[m]`` (:func:`module_bases`), and :func:`key_layout` is
saved with the tables so that a file records which key is which.

When a robot's own move ends in a UTS, every module fed by a violated class counts a failure of
(its key before the move, the commanded action); every move counts a try. ``none`` is never
vetoed: a robot that does not move breaks nothing. The arrays are dense per robot (small: 2,827
keys × 5 actions on the paper's task). Two rules decide whether a pair is vetoed [ours]:

* **threshold** (``z = 0``; the D-RR-QL family): vetoed once it has failed and its failure rate
  f/n reaches ``threshold`` (0 = at the first failure, which is proof in the deterministic task);
* **confidence** (``z > 0``; drrql-plus, docs/spec.md §6): while the robot has seen no sign of
  noise, the first failure vetoes (proof); once it has (``noisy``: the same own move from the same
  state gave two outcomes), a pair is vetoed only while the Wilson lower bound of its failure
  rate at ``z`` standard deviations reaches ``threshold``, so one slip does not veto a safe action
  forever and a pair vetoed on thin evidence is tried again.

Adding a module: one row of :data:`MODULES` (name, the classes that feed it, its key-space size)
and one key function, called in :func:`module_keys` at the row's position.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from .constants import (
    COLLISION_BIT,
    HOSE_CROSSING_BIT,
    MOVES,
    N_ACTIONS,
    NONE,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
)
from .rules import offset_index

ALL_ACTIONS = (1 << N_ACTIONS) - 1
#: Keys of the collision module: one bit per obstacle flag.
N_FLAG_KEYS = 1 << len(MOVES)


class VetoModule(NamedTuple):
    """One veto module: its name, the violation bits that feed it, its key-space size."""

    name: str
    feeds: int  # bitmask of the violation classes whose signal the module consumes
    size: Callable[[Any], int]  # task -> number of keys


MODULES: tuple[VetoModule, ...] = (
    VetoModule("stretch", OVERSTRETCH_BIT, lambda task: (task.n_offsets + 1) * task.n_offsets),
    VetoModule("collision", COLLISION_BIT | HOSE_CROSSING_BIT, lambda task: N_FLAG_KEYS),
    VetoModule(
        "bounds",
        OUT_OF_BOUNDS_BIT,
        lambda task: (2 * task.half_width + 1) * (2 * task.half_height + 1),
    ),
)
MODULE_NAMES = tuple(m.name for m in MODULES)
#: The collision module's place in MODULES.
COLLISION_MODULE = MODULE_NAMES.index("collision")
N_MODULES = len(MODULES)
#: The feeding bits of each module, in MODULES order (a kernel-friendly array).
MODULE_FEEDS = np.array([m.feeds for m in MODULES], dtype=np.int64)


class Vetoes(NamedTuple):
    """Failure and try counts of every module of every robot: (N, K, 5) int32 each, with the
    first key of each module in ``base`` ((modules,) int64)."""

    fails: np.ndarray
    tries: np.ndarray
    base: np.ndarray


def module_sizes(task) -> tuple[int, ...]:
    """Key-space sizes of the modules (MODULES order) for a HoseTask."""
    return tuple(int(m.size(task)) for m in MODULES)


def module_bases(task) -> np.ndarray:
    """The first key of each module: the modules are laid end to end."""
    return np.cumsum((0, *module_sizes(task)[:-1]), dtype=np.int64)


def key_layout(task) -> dict[str, np.ndarray]:
    """What the saved veto arrays' key axis holds: module names, their first keys and sizes."""
    return {
        "veto_layout.names": np.array(MODULE_NAMES),
        "veto_layout.base": module_bases(task),
        "veto_layout.size": np.array(module_sizes(task), dtype=np.int64),
    }


def check_key_layout(task, arrays) -> None:
    """Refuse saved vetoes whose key layout differs from this task's (format 1 files have none
    saved: they were written with the three modules above in this order)."""
    if "veto_layout.names" not in arrays:
        return
    want = key_layout(task)
    for name, value in want.items():
        if not np.array_equal(np.asarray(arrays[name]), value):
            raise ValueError(f"{name}: the saved veto key layout differs from this task's")


def new_vetoes(task) -> Vetoes:
    """Empty modules for every robot of ``task`` (a HoseTask)."""
    shape = (task.n_robots, sum(module_sizes(task)), N_ACTIONS)
    return Vetoes(
        np.zeros(shape, dtype=np.int32), np.zeros(shape, dtype=np.int32), module_bases(task)
    )


# --------------------------------------------------------------------------- the key functions


@njit(cache=True, inline="always")
def stretch_key(verts, robot, flags, lay, disc_index) -> int:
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
def collision_key(verts, robot, flags, lay, disc_index) -> int:
    """The four obstacle flags as a number 0 … 15."""
    return flags


@njit(cache=True, inline="always")
def bounds_key(verts, robot, flags, lay, disc_index) -> int:
    """Row-major index of the robot's absolute cell."""
    v = robot + 1
    return (
        (verts[v, 0] + lay.half_width) * (2 * lay.half_height + 1) + verts[v, 1] + lay.half_height
    )


@njit(cache=True, inline="always")
def module_keys(verts, robot, flags, lay, disc_index, base):
    """The global key of each module (MODULES order) for robot in ``verts``, as a tuple; with
    ``flags`` < 0 (not sensed: drrql-plus's model of a state its robot was never in) the
    collision module's key is unknown, −1."""
    return (
        base[0] + stretch_key(verts, robot, flags, lay, disc_index),
        base[1] + collision_key(verts, robot, flags, lay, disc_index) if flags >= 0 else -1,
        base[2] + bounds_key(verts, robot, flags, lay, disc_index),
    )


# --------------------------------------------------------------------------- the veto rule


@njit(cache=True, inline="always")
def wilson_lower(failures, trials, z) -> float:
    """The Wilson score interval's lower end for failures/trials at z standard deviations."""
    if trials == 0:
        return 0.0
    n = float(trials)
    p = failures / n
    z2 = z * z
    centre = p + z2 / (2.0 * n)
    spread = z * np.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n))
    return (centre - spread) / (1.0 + z2 / n)


@njit(cache=True, inline="always")
def is_vetoed(f, n, threshold, z, noisy) -> bool:
    """The veto rule on one pair's failures f of n tries (see the module docstring)."""
    if f == 0:
        return False
    if z == 0.0:
        return f >= threshold * n
    if not noisy:
        return True
    return wilson_lower(f, n, z) >= threshold


@njit(cache=True)
def allowed_actions(
    fails, tries, base, robot, verts, flags, lay, disc_index, threshold, z, noisy
) -> int:
    """Bit mask of the actions no module of robot vetoes in state ``verts`` (``none`` always); a
    module whose key is unknown vetoes nothing."""
    keys = module_keys(verts, robot, flags, lay, disc_index, base)
    allowed = 1 << NONE
    for a in range(NONE):
        vetoed = False
        for m in range(len(keys)):
            k = keys[m]
            if k >= 0 and is_vetoed(fails[robot, k, a], tries[robot, k, a], threshold, z, noisy):
                vetoed = True
                break
        if not vetoed:
            allowed |= 1 << a
    return allowed


@njit(cache=True)
def key_allowed(fails, tries, robot, key, threshold, z, noisy) -> int:
    """Bit mask of the actions one module's global ``key`` does not veto (``none`` always)."""
    allowed = 1 << NONE
    for a in range(NONE):
        if not is_vetoed(fails[robot, key, a], tries[robot, key, a], threshold, z, noisy):
            allowed |= 1 << a
    return allowed


@njit(cache=True)
def record(fails, tries, base, robot, verts, flags, lay, disc_index, action, bits) -> None:
    """After robot's move from ``verts``: a try of (key, action) in each module, and a failure in
    each module fed by a violated class (none under an unknown key). ``none`` is never counted
    (never vetoed)."""
    if action == NONE:
        return
    keys = module_keys(verts, robot, flags, lay, disc_index, base)
    for m in range(len(keys)):
        if keys[m] < 0:
            continue
        tries[robot, keys[m], action] += 1
        if bits & MODULE_FEEDS[m]:
            fails[robot, keys[m], action] += 1


def vetoed_pairs(vetoes: Vetoes, threshold: float, z: float = 0.0, noisy: Any = None) -> np.ndarray:
    """(N, K, 5) bool: the pairs the rule vetoes (``noisy``: (N,) flags, for ``z > 0``)."""
    f, n = vetoes.fails, vetoes.tries
    if z == 0.0:
        return (f > 0) & (f >= threshold * n)
    noisy = np.zeros(f.shape[0], dtype=bool) if noisy is None else np.asarray(noisy, dtype=bool)
    lower = np.vectorize(wilson_lower.py_func, otypes=[float])(f, n, z)
    return (f > 0) & (~noisy[:, None, None] | (lower >= threshold))


def count_vetoes(
    vetoes: Vetoes, task, threshold: float, z: float = 0.0, noisy: Any = None
) -> dict[str, int]:
    """Number of vetoed (key, action) pairs per module, all robots together."""
    vetoed = vetoed_pairs(vetoes, threshold, z, noisy)
    ends = np.cumsum((0, *module_sizes(task)))
    return {
        name: int(vetoed[:, ends[m] : ends[m + 1]].sum()) for m, name in enumerate(MODULE_NAMES)
    }
