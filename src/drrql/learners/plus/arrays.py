"""drrql-plus's arrays (docs/spec.md §6): the kernel's parameters and each robot's model of the
round-robin game — rows of (state, turn) nodes with Q^e, Q^x, the observed and inferred entries,
predecessor edges for the sweeps — and the priority queue of rows to back up (a binary max-heap
per robot with a position index, so that a queued row is raised, never queued twice).
"""

from __future__ import annotations

from typing import NamedTuple

from numba import njit

from ...constants import N_ACTIONS
from ...kernel_struct import KernelStruct, KernelStructType, define_kernel_struct

#: Exploration codes: the paper's two, and directed (optimism).
DIRECTED = 2
#: Planning codes.
PLAN_NONE, PLAN_DYNA, PLAN_PRIORITIZED = 0, 1, 2
UNKNOWN = -1  # an entry never seen executed
TERMINAL = -2  # an entry that ended the episode
UNSENSED = -1  # a node's obstacle flags that no sensor gave its robot (``sensed_flags``)
ALL_ACTIONS = (1 << N_ACTIONS) - 1
#: Most edges one local move adds to a robot's model: the entry seen, the entries inferred at
#: the node (see_safe) and into a new node (infer_into).
EDGES_PER_MOVE = 1 + 2 * N_ACTIONS


class PlusParams(NamedTuple):
    """Scalar parameters of the drrql-plus kernel (see ``shell.make_plus_params``)."""

    variant: int  # REPLICATED (for the shared evaluation kernels)
    vetoes: bool
    gamma: float  # the task's γ (evaluations' returns)
    plan_gamma: float  # γ_p per local move
    fear_slips: bool  # after the goal, Q^x's slip term: an unproven unseen move is a violation
    imagine: bool  # create the rows that a proven-safe move of a real node leads to
    imagine_depth: int  # … and the rows up to this many proven moves from a real node
    plan: int
    budget: int  # nodes swept, or entries replayed, between two turns of a robot
    threshold: float  # smallest priority that is queued
    optimism: float  # U: an untried move that aims at no new tip cell
    caution: float  # the factor on a sweeping bonus whose move no veto pair has proven safe
    optimism_after_goal: bool  # after the goal: act on the bounded optimistic value (else on Q^e)
    on_policy_noise: bool  # once its own action slipped: after the goal, act on Q^e
    greedy_unseen: bool  # greedy policy at a node without a row: value the proven moves
    simultaneous_safe: bool  # composed: an action must pass the collision module at the start too
    sensed_flags: bool  # flags only where the robot sensed them (its own, in real states)
    joint_trials: int  # composed, once noise and the goal were seen: planner trials per choice
    joint_gamma: float  # the joint planner's discount per local move
    infer_safe: bool  # fill entries the robot's own vetoes prove safe (displacement model)
    exploration: int
    temp0: float
    temp_min: float
    n_episodes: int
    veto_threshold: float
    veto_z: float
    veto_executed: bool  # blame the executed action (read off the displacement), not the command
    lowest_ties: bool


class PlusArrays(KernelStruct):
    """Every array of a drrql-plus learner; axis 0 is the robot (each robot's part is its own).
    Rows are nodes, keyed by state code · N + turn. A kernel struct (one pointer, see
    :mod:`drrql.kernel_struct`); build it with ``of``."""

    FIELDS = (
        "keys",  # (N, slots) int64 hash index of node keys
        "rowmap",  # (N, slots) int64
        "size",  # (N,) int64 rows used
        "q",  # (N, rows, 5) float64 Q^e of executing each action
        "qx",  # (N, rows, 5) float64 Q^x
        "nxt",  # (N, rows, 5) int32 row reached by executing the action, UNKNOWN, TERMINAL
        "rew",  # (N, rows, 5) float32 its reward
        "code",  # (N, rows) int64 the node's state code
        "turn",  # (N, rows) int8 the node's turn (0-based robot to move)
        "flags",  # (N, rows) int8 the mover's obstacle flags in the node's state
        "tip",  # (N, rows) int32 the tip's cell index in the node's state
        "tip_next",  # (N, rows) int32 next row with the same tip cell (−1 none)
        "safe",  # (N, rows) int8 the mover's safe set at robot i's last sight of the node
        "proven",  # (N, rows) int8 … and the actions whose every veto pair has succeeded
        "taken",  # (N, rows) int8 actions the robot commanded at its node this episode
        "real",  # (N, rows) int8 1 once robot i saw the node in a real move (else imagined)
        "pred_head",  # (N, rows) int32 first edge into the row (−1 none)
        "edge_row",  # (N, edges) int32 the predecessor row of an edge
        "edge_next",  # (N, edges) int32 next edge into the same row
        "edge_count",  # (N,) int64 edges used
        "heap_row",  # (N, rows) int32 priority queue of rows (binary max-heap)
        "heap_pri",  # (N, rows) float64
        "heap_size",  # (N,) int64
        "heap_pos",  # (N, rows) int32 a row's place in the heap (−1 when absent)
        "tip_count",  # (N, cells) int32 each robot's count of tip cells seen
        "tip_head",  # (N, cells) int32 first row with that tip cell (−1 none)
        "goal_cell",  # (N,) int64 the tip cell where robot i saw the goal reward (−1 none)
        "slips",  # (N, 2) int64 own moves, own moves executed other than commanded
        "own_exec",  # (N, 5, 5) int64 own moves commanded c and executed b
        "team_fails",  # (N, N, keys, 5) int32 robot i's model of robot j's veto failures
        "team_tries",  # (N, N, keys, 5) int32 … and tries
        "veto_fails",  # (N, keys, 5) int32 the robot's own vetoes
        "veto_tries",  # (N, keys, 5) int32
        "veto_base",  # (modules,) int64
        "veto_noisy",  # (N,) bool the robot has seen its own action slip
        "tip_seen",  # (2w+1, 2h+1) bool
        "counters",  # (N_COUNTERS,) int64
        "disc",  # (D, 2) int64 the offset of each digit of a state code
        "disc_index",  # (2R+1, 2R+1) int64 the digit of each offset (−1 outside the disc)
        "scratch",  # (2, N + 1, 2) int64 vertex buffers for imagined nodes
    )


class PlusArraysType(KernelStructType):
    """numba's type of :class:`PlusArrays`."""


_pack_plus_arrays = define_kernel_struct(PlusArraysType, PlusArrays)


@njit(cache=True)
def _new_plus_arrays(arrays):
    return _pack_plus_arrays(arrays)


PlusArrays.build = _new_plus_arrays


@njit(cache=True)
def row_headroom(max_cycles: int, n_robots: int, slip: float, imagine: bool, depth: int) -> int:
    """The most rows one training episode adds to a robot's table: one per local move, and with
    ``imagine`` up to 5 + 5² + … + 5^depth per node it sees (each proven move of each imagined
    row, ``depth`` moves deep). Without noise (``slip`` 0) no robot ever sees its action slip,
    so none imagines: the room is not kept (at depth 3 it would be 156 rows per move)."""
    per_move = 1
    if imagine and slip > 0.0:
        for k in range(1, depth + 1):
            per_move += N_ACTIONS**k
    return (max_cycles * n_robots + 2) * per_move


# --------------------------------------------------------------------------- the priority queue


@njit(cache=True, inline="always")
def _swap(a, i, x, y):
    rx, ry = a.heap_row[i, x], a.heap_row[i, y]
    a.heap_row[i, x], a.heap_row[i, y] = ry, rx
    px, py = a.heap_pri[i, x], a.heap_pri[i, y]
    a.heap_pri[i, x], a.heap_pri[i, y] = py, px
    a.heap_pos[i, ry] = x
    a.heap_pos[i, rx] = y


@njit(cache=True)
def heap_push(a, i, row, priority):
    """Raise ``row`` to ``priority`` in robot i's queue (insert it when absent)."""
    pos = a.heap_pos[i, row]
    if pos >= 0:
        if priority <= a.heap_pri[i, pos]:
            return
        a.heap_pri[i, pos] = priority
    else:
        pos = a.heap_size[i]
        a.heap_size[i] = pos + 1
        a.heap_row[i, pos] = row
        a.heap_pri[i, pos] = priority
        a.heap_pos[i, row] = pos
    while pos > 0:
        parent = (pos - 1) // 2
        if a.heap_pri[i, parent] >= a.heap_pri[i, pos]:
            break
        _swap(a, i, parent, pos)
        pos = parent


@njit(cache=True)
def heap_pop(a, i) -> int:
    """Remove and return the row of highest priority from robot i's queue (−1 when empty)."""
    n = a.heap_size[i]
    if n == 0:
        return -1
    top = a.heap_row[i, 0]
    n -= 1
    a.heap_size[i] = n
    a.heap_pos[i, top] = -1
    if n > 0:
        last = a.heap_row[i, n]
        a.heap_row[i, 0] = last
        a.heap_pri[i, 0] = a.heap_pri[i, n]
        a.heap_pos[i, last] = 0
        pos = 0
        while True:
            left, right, best = 2 * pos + 1, 2 * pos + 2, pos
            if left < n and a.heap_pri[i, left] > a.heap_pri[i, best]:
                best = left
            if right < n and a.heap_pri[i, right] > a.heap_pri[i, best]:
                best = right
            if best == pos:
                break
            _swap(a, i, pos, best)
            pos = best
    return top
