"""The compiled rules of the hose task (docs/spec.md §1.2–§1.5): geometry, the joint move, violations, flags, codes.

Everything here is a numba function over plain arrays and a :class:`Layout` (a NamedTuple of
scalars and arrays built once by :meth:`drrql.HoseTask.layout`). There is one rule set: a
round-robin (local) move of robot i is the joint move with ``none`` for everybody else, so the
paper's Definition 2 (sequential realization) holds by construction.

Geometry. The hose is the polyline V_0 = source, V_1 … V_N = robots; segment k joins V_{k-1} and
V_k. Kernel functions take the (N + 1, 2) int64 *vertex array* ``verts`` (row 0 the source, row k
robot k); robot positions are ``verts[1:]``. All coordinates are integers, so every geometric test
below is exact integer arithmetic.

The classes, each evaluated on its own after the move (all violated classes are reported):

1. ``out_of_bounds`` — a robot outside −half_width ≤ x ≤ half_width, −half_height ≤ y ≤ half_height.
2. ``collision`` — two robots in one cell, or two moving robots swapping cells. The source is not
   an obstacle.
3. ``overstretch`` — a segment with |V_k − V_{k-1}|² > L² (compared exactly: ``max_d2`` is the
   largest integer not above L²).
4. ``hose_crossing`` (when ``check_crossing``) — the new polyline is not simple (two non-adjacent
   closed segments share a point, or two adjacent segments are collinear and point the same way
   from their joint, i.e. the hose folds back), or a robot that moved has a path (closed segment
   old cell → new cell) sharing a point with a segment of the *old* polyline not attached to it
   (robot k is attached to segments k and k+1). A robot "moved" when its cell changed; the
   area swept by the hose between old and new polyline is not otherwise checked (docs/spec.md §1.9 as
   written).

The kernel trusts its inputs (shapes, dtypes, cells): validation is the shell's job
(:class:`drrql.HoseTask` and the environments), and a wrongly shaped array here is undefined
behaviour, not an error.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from .constants import (
    ACTION_DELTAS,
    COLLISION_BIT,
    FIRST_VIOLATION_OUTCOME,
    GOAL,
    HOSE_CROSSING_BIT,
    N_CLASSES,
    OK,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
)

#: Violations an obstacle flag reports (docs/spec.md §1.5: collision or hose_crossing).
OBSTACLE_BITS = COLLISION_BIT | HOSE_CROSSING_BIT


class Layout(NamedTuple):
    """Everything the rules need to know about a task, as numba-friendly scalars.

    Scalars only, on purpose: numba passes a NamedTuple by value and reference-counts every array
    inside it at each call, which costs more than the rules themselves. The offset disc used by
    the state codes is passed separately (``disc``, ``disc_index``).
    """

    n_robots: int
    half_width: int  # cells −half_width … half_width in x
    half_height: int  # cells −half_height … half_height in y
    source_x: int  # V_0
    source_y: int
    goal_x: int  # the tip's goal cell
    goal_y: int
    max_d2: int  # largest integer squared segment length allowed (⌊L²⌋)
    check_crossing: bool
    max_cycles: int  # training cap in cycles (N local moves or one joint step)
    slip: float  # probability that an acting robot's action is replaced by a uniform one
    goal_reward: float
    violation_reward: float
    penalty_per_class: bool  # violation reward counted once per violated class
    disc_radius: int  # R = ⌊√max_d2⌋: offsets have |dx|, |dy| ≤ R
    n_offsets: int  # D, the number of integer offsets o with |o|² ≤ max_d2


def build_disc(max_d2: int) -> tuple[np.ndarray, np.ndarray, int]:
    """The integer offsets within squared length ``max_d2``, row-major in (dx, dy), and their index."""
    radius = int(np.floor(np.sqrt(max_d2)))
    while (radius + 1) ** 2 <= max_d2:
        radius += 1
    while radius * radius > max_d2:
        radius -= 1
    offsets = [
        (dx, dy)
        for dx in range(-radius, radius + 1)
        for dy in range(-radius, radius + 1)
        if dx * dx + dy * dy <= max_d2
    ]
    disc = np.array(offsets, dtype=np.int64).reshape(-1, 2)
    index = np.full((2 * radius + 1, 2 * radius + 1), -1, dtype=np.int64)
    for i, (dx, dy) in enumerate(offsets):
        index[dx + radius, dy + radius] = i
    return disc, index, radius


# --------------------------------------------------------------------------- geometry


@njit(cache=True, inline="always")
def _orientation(ax, ay, bx, by, cx, cy):
    """Sign of the cross product (b − a) × (c − a): 1 left turn, −1 right turn, 0 collinear."""
    cross = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    return int(cross > 0) - int(cross < 0)


@njit(cache=True, inline="always")
def _within_box(px, py, ax, ay, bx, by):
    """Whether p lies in the bounding box of segment a–b (p assumed collinear with it)."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@njit(cache=True)
def segments_touch(ax, ay, bx, by, cx, cy, dx, dy) -> bool:
    """Whether the closed segments a–b and c–d share at least one point (degenerate ones too)."""
    if (
        max(ax, bx) < min(cx, dx)
        or max(cx, dx) < min(ax, bx)
        or max(ay, by) < min(cy, dy)
        or max(cy, dy) < min(ay, by)
    ):
        return False  # disjoint bounding boxes: the cheap, common case
    o1 = _orientation(ax, ay, bx, by, cx, cy)
    o2 = _orientation(ax, ay, bx, by, dx, dy)
    o3 = _orientation(cx, cy, dx, dy, ax, ay)
    o4 = _orientation(cx, cy, dx, dy, bx, by)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    return (
        (o1 == 0 and _within_box(cx, cy, ax, ay, bx, by))
        or (o2 == 0 and _within_box(dx, dy, ax, ay, bx, by))
        or (o3 == 0 and _within_box(ax, ay, cx, cy, dx, dy))
        or (o4 == 0 and _within_box(bx, by, cx, cy, dx, dy))
    )


@njit(cache=True, inline="always")
def _folds_back(ax, ay, bx, by, cx, cy) -> bool:
    """Whether segments a–b and b–c overlap beyond their joint b (collinear, same side of b)."""
    ux, uy = ax - bx, ay - by
    vx, vy = cx - bx, cy - by
    return ux * vy - uy * vx == 0 and ux * vx + uy * vy > 0


@njit(cache=True)
def polyline_is_simple(verts) -> bool:
    """docs/spec.md §1.3 class 4, first half: no two non-adjacent segments touch, no adjacent pair folds back."""
    n = verts.shape[0] - 1
    for k in range(1, n + 1):
        ax, ay, bx, by = verts[k - 1, 0], verts[k - 1, 1], verts[k, 0], verts[k, 1]
        if k < n and _folds_back(ax, ay, bx, by, verts[k + 1, 0], verts[k + 1, 1]):
            return False
        for j in range(k + 2, n + 1):
            if segments_touch(
                ax, ay, bx, by, verts[j - 1, 0], verts[j - 1, 1], verts[j, 0], verts[j, 1]
            ):
                return False
    return True


@njit(cache=True)
def path_meets_old_hose(old, new, v) -> bool:
    """docs/spec.md §1.3 class 4, second half: vertex v's path old→new touches an old segment not its own.

    Vertex v (robot v, 1-based) is attached to segments v and v + 1.
    """
    n = old.shape[0] - 1
    px, py, qx, qy = old[v, 0], old[v, 1], new[v, 0], new[v, 1]
    for k in range(1, n + 1):
        if (
            k != v
            and k != v + 1
            and segments_touch(px, py, qx, qy, old[k - 1, 0], old[k - 1, 1], old[k, 0], old[k, 1])
        ):
            return True
    return False


# --------------------------------------------------------------------------- the rule set
#
# Kernel functions work on hose *vertex* arrays ``verts`` of shape (N + 1, 2) int64: row 0 is the
# source, row k is robot k (1-based). The robots' positions are the view ``verts[1:]``.


@njit(cache=True)
def hose_vertices(positions, lay):
    """The (N + 1, 2) vertex array of robot positions (N, 2): the source prepended."""
    verts = np.empty((positions.shape[0] + 1, 2), dtype=np.int64)
    verts[0, 0], verts[0, 1] = lay.source_x, lay.source_y
    for r in range(positions.shape[0]):
        verts[r + 1, 0] = positions[r, 0]
        verts[r + 1, 1] = positions[r, 1]
    return verts


@njit(cache=True, inline="always")
def copy_vertices(src, dst):
    """dst[:] = src for small vertex arrays (explicit loop: numba's slice assignment is slow)."""
    for v in range(src.shape[0]):
        dst[v, 0] = src[v, 0]
        dst[v, 1] = src[v, 1]


@njit(cache=True)
def violated_classes(old, new, lay) -> int:
    """Bitmask of every class violated by the move old → new (docs/spec.md §1.3, classes 1–4)."""
    n = new.shape[0] - 1
    bits = 0
    for v in range(1, n + 1):
        if abs(new[v, 0]) > lay.half_width or abs(new[v, 1]) > lay.half_height:
            bits |= OUT_OF_BOUNDS_BIT
            break
    for v in range(1, n + 1):
        for w in range(v + 1, n + 1):
            same_cell = new[v, 0] == new[w, 0] and new[v, 1] == new[w, 1]
            swapped = (
                new[v, 0] == old[w, 0]
                and new[v, 1] == old[w, 1]
                and new[w, 0] == old[v, 0]
                and new[w, 1] == old[v, 1]
                and (new[v, 0] != old[v, 0] or new[v, 1] != old[v, 1])
            )
            if same_cell or swapped:
                bits |= COLLISION_BIT
    for k in range(1, n + 1):
        ddx = new[k, 0] - new[k - 1, 0]
        ddy = new[k, 1] - new[k - 1, 1]
        if ddx * ddx + ddy * ddy > lay.max_d2:
            bits |= OVERSTRETCH_BIT
            break
    if lay.check_crossing:
        crossing = not polyline_is_simple(new)
        mover = np.int64(1)  # not the literal 1: one specialization of path_meets_old_hose
        while not crossing and mover <= n:
            moved = new[mover, 0] != old[mover, 0] or new[mover, 1] != old[mover, 1]
            crossing = moved and path_meets_old_hose(old, new, mover)
            mover += 1
        if crossing:
            bits |= HOSE_CROSSING_BIT
    return bits


@njit(cache=True)
def _mover_collides(new, v) -> bool:
    """Whether vertex v shares its cell with another robot (class 2 for a single mover)."""
    for w in range(1, new.shape[0]):
        if w != v and new[w, 0] == new[v, 0] and new[w, 1] == new[v, 1]:
            return True
    return False


@njit(cache=True)
def _mover_crosses(old, new, v) -> bool:
    """Class 4 for a move of vertex v alone from a simple ``old``: its path, the folds at the joints
    of its two segments and those segments against every non-adjacent one."""
    n = new.shape[0] - 1
    if path_meets_old_hose(old, new, v):
        return True
    for j in range(max(v - 1, 1), min(v + 1, n - 1) + 1):  # joints j (segments j, j + 1)
        if _folds_back(
            new[j - 1, 0], new[j - 1, 1], new[j, 0], new[j, 1], new[j + 1, 0], new[j + 1, 1]
        ):
            return True
    for s in range(v, min(v + 1, n) + 1):  # changed segment s against every non-adjacent one
        for k in range(1, n + 1):
            if abs(k - s) >= 2 and segments_touch(
                new[s - 1, 0], new[s - 1, 1], new[s, 0], new[s, 1],
                new[k - 1, 0], new[k - 1, 1], new[k, 0], new[k, 1],
            ):  # fmt: skip
                return True
    return False


@njit(cache=True)
def single_mover_classes(old, new, v, lay) -> int:
    """:func:`violated_classes` for a move of vertex v alone from a state ``old`` violating nothing.

    The same rules, checked incrementally: pairs of unchanged segments were already fine in
    ``old``, so only the mover's cell, its two segments and its path are tested — O(N) instead
    of O(N²). The learners' hot loops use it (their states are valid by construction); the tests
    check it against :func:`violated_classes` on every move of many valid states.
    """
    n = new.shape[0] - 1
    x, y = new[v, 0], new[v, 1]
    if x == old[v, 0] and y == old[v, 1]:
        return 0
    bits = 0
    if abs(x) > lay.half_width or abs(y) > lay.half_height:
        bits |= OUT_OF_BOUNDS_BIT
    if _mover_collides(new, v):
        bits |= COLLISION_BIT
    for k in range(v, min(v + 1, n) + 1):  # the mover's segments v and v + 1
        ddx, ddy = new[k, 0] - new[k - 1, 0], new[k, 1] - new[k - 1, 1]
        if ddx * ddx + ddy * ddy > lay.max_d2:
            bits |= OVERSTRETCH_BIT
            break
    if lay.check_crossing and _mover_crosses(old, new, v):
        bits |= HOSE_CROSSING_BIT
    return bits


@njit(cache=True)
def outcome_of(bits, new, lay) -> int:
    """The first violated class in the spec's order, else ``goal`` when the tip is on it, else ``ok``."""
    for c in range(N_CLASSES):
        if bits >> c & 1:
            return FIRST_VIOLATION_OUTCOME + c
    tip = new.shape[0] - 1
    if new[tip, 0] == lay.goal_x and new[tip, 1] == lay.goal_y:
        return GOAL
    return OK


@njit(cache=True)
def reward_of(outcome, bits, lay) -> float:
    """Global reward: ``violation_reward`` on a UTS (per class when ``penalty_per_class``),
    ``goal_reward`` on the goal, 0 otherwise. A move that violates and reaches the goal is a UTS."""
    if bits:
        if lay.penalty_per_class:
            count = 0
            for c in range(N_CLASSES):
                count += bits >> c & 1
            return lay.violation_reward * count
        return lay.violation_reward
    if outcome == GOAL:
        return lay.goal_reward
    return 0.0


@njit(cache=True)
def joint_move_into(verts, actions, lay, out):
    """Apply the joint action vector (one action per robot) to ``verts``, writing into ``out``.

    Returns (outcome, violation bits). ``verts`` is not modified.
    """
    out[0, 0], out[0, 1] = verts[0, 0], verts[0, 1]
    for v in range(1, verts.shape[0]):
        out[v, 0] = verts[v, 0] + ACTION_DELTAS[actions[v - 1], 0]
        out[v, 1] = verts[v, 1] + ACTION_DELTAS[actions[v - 1], 1]
    bits = violated_classes(verts, out, lay)
    return outcome_of(bits, out, lay), bits


@njit(cache=True)
def local_move_into(verts, robot, action, lay, out):
    """Round-robin move: 0-based ``robot`` does ``action``, everybody else ``none``."""
    copy_vertices(verts, out)
    out[robot + 1, 0] += ACTION_DELTAS[action, 0]
    out[robot + 1, 1] += ACTION_DELTAS[action, 1]
    bits = violated_classes(verts, out, lay)
    return outcome_of(bits, out, lay), bits


@njit(cache=True)
def valid_local_move_into(verts, robot, action, lay, out):
    """:func:`local_move_into` from a state known to violate nothing (the learners' states):
    the same result, computed incrementally by :func:`single_mover_classes`."""
    copy_vertices(verts, out)
    out[robot + 1, 0] += ACTION_DELTAS[action, 0]
    out[robot + 1, 1] += ACTION_DELTAS[action, 1]
    bits = single_mover_classes(verts, out, robot + 1, lay)
    return outcome_of(bits, out, lay), bits


@njit(cache=True)
def obstacle_flags(verts, robot, lay, scratch) -> int:
    """Four flag bits (up, right, down, left): bit d set when 0-based robot's single move d
    would cause ``collision`` or ``hose_crossing`` (docs/spec.md §1.5). ``scratch``: an (N + 1, 2)
    buffer. :func:`valid_obstacle_flags` gives the same bits faster for a state violating nothing."""
    flags = 0
    for d in range(4):
        _, bits = local_move_into(verts, robot, d, lay, scratch)
        if bits & OBSTACLE_BITS:
            flags |= 1 << d
    return flags


@njit(cache=True)
def valid_obstacle_flags(verts, robot, lay, scratch) -> int:
    """:func:`obstacle_flags` of a state ``verts`` known to violate nothing: only the mover
    changes, so one copy and the two classes a flag reports are checked incrementally."""
    flags = 0
    v = robot + 1
    copy_vertices(verts, scratch)
    for d in range(4):
        scratch[v, 0] = verts[v, 0] + ACTION_DELTAS[d, 0]
        scratch[v, 1] = verts[v, 1] + ACTION_DELTAS[d, 1]
        if _mover_collides(scratch, v) or (
            lay.check_crossing and _mover_crosses(verts, scratch, v)
        ):
            flags |= 1 << d
    return flags


@njit(cache=True)
def slip_action(action, lay, rng) -> int:
    """With probability ``slip`` the executed action is a uniform random one of the five."""
    if lay.slip > 0.0 and rng.random() < lay.slip:
        return rng.integers(0, 5)
    return action


@njit(cache=True, _nrt=True)
def slip_refcounted(action, lay, rng) -> int:
    """:func:`slip_action`, compiled with reference counting, for kernels compiled without it
    (numba compiles a callee with its caller's flags unless the callee sets them, and the
    generator's draws allocate)."""
    return slip_action(action, lay, rng)


# --------------------------------------------------------------------------- state codes


@njit(cache=True, inline="always")
def offset_index(dx, dy, lay, disc_index) -> int:
    """Index of offset (dx, dy) in the disc, or −1 when it lies outside."""
    r = lay.disc_radius
    if abs(dx) > r or abs(dy) > r:
        return -1
    return disc_index[dx + r, dy + r]


@njit(cache=True)
def encode_state(verts, lay, disc_index) -> int:
    """State code Σ_k idx_k · D^(k−1) of the offsets V_k − V_{k−1} (robot 1 least significant).

    Returns −1 when an offset lies outside the disc (an overstretched, hence terminal, state).
    """
    code = 0
    for k in range(verts.shape[0] - 1, 0, -1):
        idx = offset_index(
            verts[k, 0] - verts[k - 1, 0], verts[k, 1] - verts[k - 1, 1], lay, disc_index
        )
        if idx < 0:
            return -1
        code = code * lay.n_offsets + idx
    return code


@njit(cache=True)
def decode_state_into(code, lay, disc, out):
    """Inverse of :func:`encode_state`: the vertex array (N + 1, 2) of a state code."""
    out[0, 0], out[0, 1] = lay.source_x, lay.source_y
    for k in range(1, out.shape[0]):
        idx = code % lay.n_offsets
        code //= lay.n_offsets
        out[k, 0] = out[k - 1, 0] + disc[idx, 0]
        out[k, 1] = out[k - 1, 1] + disc[idx, 1]
