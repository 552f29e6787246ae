"""The compiled rules of the hose task (SPEC §1): geometry, the joint move, violations, flags, codes.

Everything here is a numba function over plain arrays and a :class:`Layout` (a NamedTuple of
scalars and arrays built once by :meth:`drrql.HoseTask.layout`). There is one rule set: a
round-robin (local) move of robot i is the joint move with ``none`` for everybody else, so the
paper's Definition 2 (sequential realization) holds by construction.

Geometry. The hose is the polyline V_0 = source, V_1 … V_N = robots; segment k joins V_{k-1} and
V_k. All coordinates are integers, so every geometric test below is exact integer arithmetic.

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
   area swept by the hose between old and new polyline is not otherwise checked (SPEC §1 as
   written).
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

#: Violations an obstacle flag reports (SPEC §1: "collision or hose_crossing").
OBSTACLE_BITS = COLLISION_BIT | HOSE_CROSSING_BIT


class Layout(NamedTuple):
    """Everything the kernel needs to know about a task, as numba-friendly values."""

    n_robots: int
    half_width: int  # cells −half_width … half_width in x
    half_height: int  # cells −half_height … half_height in y
    source: np.ndarray  # (2,) int64, V_0
    goal: np.ndarray  # (2,) int64, the tip's goal cell
    max_d2: int  # largest integer squared segment length allowed (⌊L²⌋)
    check_crossing: bool
    slip: float  # probability that an acting robot's action is replaced by a uniform one
    goal_reward: float
    violation_reward: float
    penalty_per_class: bool  # violation reward counted once per violated class
    disc: np.ndarray  # (D, 2) int64: the integer offsets o with |o|² ≤ max_d2
    disc_index: np.ndarray  # (2R+1, 2R+1) int64: index of offset (dx+R, dy+R) in disc, else −1
    disc_radius: int  # R = ⌊√max_d2⌋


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
    return (cross > 0) - (cross < 0)


@njit(cache=True, inline="always")
def _within_box(px, py, ax, ay, bx, by):
    """Whether p lies in the bounding box of segment a–b (p assumed collinear with it)."""
    return min(ax, bx) <= px <= max(ax, bx) and min(ay, by) <= py <= max(ay, by)


@njit(cache=True)
def segments_touch(ax, ay, bx, by, cx, cy, dx, dy) -> bool:
    """Whether the closed segments a–b and c–d share at least one point (degenerate ones too)."""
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


@njit(cache=True, inline="always")
def vertex_x(pos, source, v):
    """x of polyline vertex v (0 = source, k = robot k − 1 in 0-based rows of ``pos``)."""
    return source[0] if v == 0 else pos[v - 1, 0]


@njit(cache=True, inline="always")
def vertex_y(pos, source, v):
    """y of polyline vertex v."""
    return source[1] if v == 0 else pos[v - 1, 1]


@njit(cache=True)
def polyline_is_simple(pos, source) -> bool:
    """SPEC §1 class 4, first half: no two non-adjacent segments touch, no adjacent pair folds back."""
    n = pos.shape[0]
    for k in range(1, n + 1):
        ax, ay = vertex_x(pos, source, k - 1), vertex_y(pos, source, k - 1)
        bx, by = vertex_x(pos, source, k), vertex_y(pos, source, k)
        if k < n and _folds_back(
            ax, ay, bx, by, vertex_x(pos, source, k + 1), vertex_y(pos, source, k + 1)
        ):
            return False
        for j in range(k + 2, n + 1):
            cx, cy = vertex_x(pos, source, j - 1), vertex_y(pos, source, j - 1)
            dx, dy = vertex_x(pos, source, j), vertex_y(pos, source, j)
            if segments_touch(ax, ay, bx, by, cx, cy, dx, dy):
                return False
    return True


@njit(cache=True)
def path_meets_old_hose(old, new, robot, source) -> bool:
    """SPEC §1 class 4, second half: robot's path old→new touches an old segment not its own."""
    n = old.shape[0]
    px, py = old[robot, 0], old[robot, 1]
    qx, qy = new[robot, 0], new[robot, 1]
    own = robot + 1  # the robot is vertex `own`, attached to segments own and own + 1
    for k in range(1, n + 1):
        if k == own or k == own + 1:
            continue
        if segments_touch(
            px,
            py,
            qx,
            qy,
            vertex_x(old, source, k - 1),
            vertex_y(old, source, k - 1),
            vertex_x(old, source, k),
            vertex_y(old, source, k),
        ):
            return True
    return False


# --------------------------------------------------------------------------- the rule set


@njit(cache=True)
def violated_classes(old, new, lay) -> int:
    """Bitmask of every class violated by the move old → new (SPEC §1 classes 1–4)."""
    n = new.shape[0]
    bits = 0
    for r in range(n):
        if abs(new[r, 0]) > lay.half_width or abs(new[r, 1]) > lay.half_height:
            bits |= OUT_OF_BOUNDS_BIT
            break
    for r in range(n):
        for q in range(r + 1, n):
            same_cell = new[r, 0] == new[q, 0] and new[r, 1] == new[q, 1]
            swapped = (
                new[r, 0] == old[q, 0]
                and new[r, 1] == old[q, 1]
                and new[q, 0] == old[r, 0]
                and new[q, 1] == old[r, 1]
                and (new[r, 0] != old[r, 0] or new[r, 1] != old[r, 1])
            )
            if same_cell or swapped:
                bits |= COLLISION_BIT
    for k in range(1, n + 1):
        ddx = vertex_x(new, lay.source, k) - vertex_x(new, lay.source, k - 1)
        ddy = vertex_y(new, lay.source, k) - vertex_y(new, lay.source, k - 1)
        if ddx * ddx + ddy * ddy > lay.max_d2:
            bits |= OVERSTRETCH_BIT
            break
    if lay.check_crossing:
        crossing = not polyline_is_simple(new, lay.source)
        r = 0
        while not crossing and r < n:
            moved = new[r, 0] != old[r, 0] or new[r, 1] != old[r, 1]
            crossing = moved and path_meets_old_hose(old, new, r, lay.source)
            r += 1
        if crossing:
            bits |= HOSE_CROSSING_BIT
    return bits


@njit(cache=True)
def outcome_of(bits, new, lay) -> int:
    """The first violated class in the spec's order, else ``goal`` when the tip is on it, else ``ok``."""
    for c in range(N_CLASSES):
        if bits >> c & 1:
            return FIRST_VIOLATION_OUTCOME + c
    tip = new.shape[0] - 1
    if new[tip, 0] == lay.goal[0] and new[tip, 1] == lay.goal[1]:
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
def joint_move_into(pos, actions, lay, out):
    """Apply the joint action vector to ``pos``, writing the new positions into ``out``.

    Returns (outcome, violation bits). ``pos`` is not modified.
    """
    for r in range(pos.shape[0]):
        out[r, 0] = pos[r, 0] + ACTION_DELTAS[actions[r], 0]
        out[r, 1] = pos[r, 1] + ACTION_DELTAS[actions[r], 1]
    bits = violated_classes(pos, out, lay)
    return outcome_of(bits, out, lay), bits


@njit(cache=True)
def local_move_into(pos, robot, action, lay, out):
    """Round-robin move: robot ``robot`` does ``action``, everybody else ``none``."""
    out[:, :] = pos
    out[robot, 0] += ACTION_DELTAS[action, 0]
    out[robot, 1] += ACTION_DELTAS[action, 1]
    bits = violated_classes(pos, out, lay)
    return outcome_of(bits, out, lay), bits


@njit(cache=True)
def joint_move(pos, actions, lay):
    """Allocating form of :func:`joint_move_into`: returns (new positions, outcome, bits)."""
    out = np.empty_like(pos)
    outcome, bits = joint_move_into(pos, actions, lay, out)
    return out, outcome, bits


@njit(cache=True)
def obstacle_flags(pos, robot, lay, scratch) -> int:
    """Four flag bits (up, right, down, left): bit d set when robot's single move d would cause
    ``collision`` or ``hose_crossing`` (SPEC §1 state variables). ``scratch`` is an (N, 2) buffer."""
    flags = 0
    for d in range(4):
        _, bits = local_move_into(pos, robot, d, lay, scratch)
        if bits & OBSTACLE_BITS:
            flags |= 1 << d
    return flags


@njit(cache=True)
def slip_action(action, lay, rng) -> int:
    """With probability ``slip`` the executed action is a uniform random one of the five."""
    if lay.slip > 0.0 and rng.random() < lay.slip:
        return rng.integers(0, 5)
    return action


# --------------------------------------------------------------------------- state codes


@njit(cache=True)
def offset_index(dx, dy, lay) -> int:
    """Index of offset (dx, dy) in the disc, or −1 when it lies outside."""
    r = lay.disc_radius
    if abs(dx) > r or abs(dy) > r:
        return -1
    return lay.disc_index[dx + r, dy + r]


@njit(cache=True)
def encode_state(pos, lay) -> int:
    """State code Σ_k idx_k · D^(k−1) of the offsets V_k − V_{k−1} (robot 1 least significant).

    Returns −1 when an offset lies outside the disc (an overstretched, hence terminal, state).
    """
    n = pos.shape[0]
    d = lay.disc.shape[0]
    code = 0
    for k in range(n, 0, -1):
        idx = offset_index(
            vertex_x(pos, lay.source, k) - vertex_x(pos, lay.source, k - 1),
            vertex_y(pos, lay.source, k) - vertex_y(pos, lay.source, k - 1),
            lay,
        )
        if idx < 0:
            return -1
        code = code * d + idx
    return code


@njit(cache=True)
def decode_state_into(code, lay, out):
    """Inverse of :func:`encode_state`: positions of the robots for a state code."""
    d = lay.disc.shape[0]
    x, y = lay.source[0], lay.source[1]
    for k in range(out.shape[0]):
        idx = code % d
        code //= d
        x += lay.disc[idx, 0]
        y += lay.disc[idx, 1]
        out[k, 0] = x
        out[k, 1] = y


@njit(cache=True)
def decode_state(code, lay):
    """Allocating form of :func:`decode_state_into`."""
    out = np.empty((lay.n_robots, 2), dtype=np.int64)
    decode_state_into(code, lay, out)
    return out
