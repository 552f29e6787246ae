"""The optimum by search (docs/spec.md §3): fewest moves from the start to the goal under the rules.

A* search over configurations. A configuration is a state code (the offset tuple; the source is
fixed, so the code determines every robot's cell). Every move is made by the compiled kernel
(:func:`drrql.rules.local_move_into`, :func:`drrql.rules.joint_move_into`); nothing here decides
whether a move is allowed. A move whose outcome is a violation is a dead end (an undesired terminal
state); a move whose outcome is ``goal`` ends a path.

Two searches, one per way of moving:

* :func:`fewest_round_robin_moves` — the round-robin C-RR-SG: robot ``t mod N`` makes the local
  move at local step t (``none`` allowed), starting with robot 1. A node is (state code, whose
  turn), so there are N · D^N nodes. The length is in local moves; ``cycles = ceil(moves / N)``.
* :func:`fewest_joint_steps` — concurrent joint moves: every one of the 5^N joint actions per step.
  A node is a state code. The length is in joint steps.

The heuristic. Let d be the tip's Manhattan distance to the goal. A move displaces the tip by at
most one cell, so every move changes d by at most 1 — and in the round-robin only the tip's own
moves (robot N, 0-based turn N − 1) change it. Joint: h = d. Round-robin, robot ``turn`` to move:
the tip's next turn is (N − 1 − turn) mod N local moves away and it moves every N-th move after,
so h = (N − 1 − turn) mod N + 1 + (d − 1) · N (0 when d = 0). Both are admissible (the tip needs
d moves of its own) and consistent, h(u) ≤ 1 + h(v) on every move u → v: joint, |d(u) − d(v)| ≤ 1;
round-robin, a move that is not the tip's keeps d and lowers h by exactly 1, and the tip's move
gives h(u) = 1 + (d − 1) · N ≤ 1 + d(v) · N = 1 + h(v) with d(v) ≥ d − 1. So f = g + h never
decreases along a path, nodes are expanded in order of f with their g already least (a closed
set suffices: a node is expanded once), and the first goal found — from a node whose tip is one
cell away, h = 1, so its length g + 1 is that node's f, the least f still open — is optimal: the
same length as breadth-first search, which the tests check on many small tasks. The start never
has the tip on the goal (:class:`HoseTask` refuses it), nor does any non-terminal node. An
unreachable goal exhausts the reachable nodes: length −1, as by breadth-first search.

The open list is a bucket queue over (f, h) — integers in a small range — each bucket a stack;
the least f is taken first and, among equal f, the least h (the deepest node), which dives to the
goal when h is tight. On the paper's task it is tight: the optimum meets the lower bound h(start)
(the tip is 11 cells from the goal: 44 local moves = 11 cycles, 11 joint steps, with and without
the crossing check), so only nodes with f = h(start) are expanded — tens of them — and each
search takes milliseconds once compiled (``benchmarks/bench_search.py``,
``docs/benchmarks/search.json``), where breadth-first search took ~6 s (round-robin) and ~1.5–2
minutes (joint) on two cores. Proving a goal unreachable still expands every reachable node, at
about breadth-first search's cost per node on one thread (the paper's grid with the goal on the
source, unreachable with the crossing check: ~25 s round-robin, ~8 minutes joint).

Memory. The visited set stores, per node, g and the move that last lowered it (one int64); one
optimal action sequence is read back from it: the parent's cells are the child's minus the move's
displacement, and each step read back is checked by replaying it through the kernel. The set is a
dense array when its N · D^N (round-robin) or D^N (joint) entries fit :data:`DENSE_LIMIT_BYTES`
(the paper's round-robin task: 8 · 4 · 49^4 bytes = 184 MB of address space, zeroed by the
operating system on demand, so only the pages of nodes reached cost memory), otherwise an
open-addressing hash set whose memory grows with the nodes actually reached. The search is
sequential, so its result does not depend on the number of threads.

Run ``python -m drrql.search`` for the paper's task, with and without the crossing check.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numba import njit

from . import rules
from .constants import ACTION_DELTAS, GOAL, N_ACTIONS, OK
from .hashset import EMPTY, grown, slot_of
from .task import HoseTask

#: Largest visited array (bytes) kept dense; above it the visited set is a hash set.
DENSE_LIMIT_BYTES = 1 << 30

_UNSEEN = 0  # visited value of a node not reached yet (a zeroed dense table costs no pages)


class SearchLimitError(RuntimeError):
    """The search reached more nodes than ``max_nodes`` allows before finding the goal."""


@dataclass(frozen=True)
class SearchResult:
    """The fewest moves to the goal and one sequence of actions that achieves it.

    ``length`` is in local moves (round-robin) or joint steps (joint); −1 when the goal cannot be
    reached. ``cycles`` is ``ceil(length / N)`` for the round-robin search, None for the joint one.
    ``actions``: one action per local move (round-robin: robot ``t mod N`` does ``actions[t]``) or
    one N-tuple per joint step. ``states_expanded``: nodes whose moves were tried (round-robin
    nodes are (state, turn) pairs). ``seconds``: wall time of the search, compilation included
    when it was the first call of the process without a numba cache.
    """

    kind: str  # "round_robin" or "joint"
    length: int
    cycles: int | None
    actions: tuple[Any, ...]
    states_expanded: int
    seconds: float
    reachable: bool

    def to_dict(self) -> dict[str, Any]:
        """A JSON-friendly dict (actions as lists)."""
        out = asdict(self)
        out["actions"] = [list(a) if isinstance(a, tuple) else a for a in self.actions]
        return out


# --------------------------------------------------------------------------- the visited set
#
# Dense: ``table[node]`` (0 unseen). Sparse: ``keys``/``vals``, a power-of-two open-addressing
# table with linear probing (load kept ≤ 1/2), grown inside the kernel by doubling.


@njit(cache=True, inline="always")
def _get(dense, table, keys, vals, node):
    """The visited value of ``node``, ``_UNSEEN`` when not reached."""
    if dense:
        return table[node]
    slot = slot_of(keys, node)
    if keys[slot] == EMPTY:
        return _UNSEEN
    return vals[slot]


@njit(cache=True, inline="always")
def _g_of(value, width):
    """The moves from the start stored in a visited value, −1 for a node not reached."""
    return value // width - 1


@njit(cache=True)
def _doubled(buf, n):
    """A copy of ``buf[:n]`` in an array twice as long."""
    bigger = np.empty(2 * buf.shape[0], dtype=buf.dtype)
    bigger[:n] = buf[:n]
    return bigger


# --------------------------------------------------------------------------- the search
#
# One driver for both searches. A node is ``code * N + turn`` (round-robin, ``rr``) or ``code``
# (joint); its moves are m = 0 … 4 by the robot whose turn it is, or the joint actions
# ``joint[m]``. The visited set maps a node to ``(g + 1) * (n_moves + 1) + m``: the fewest moves
# known from the start (g) and the move m that achieved it (``n_moves`` marks the start); 0 is a
# node not reached.
#
# The open list is a bucket queue: bucket k = (f − f0) · h_span + h holds the nodes pushed with
# f = g + h (f0 = h(start) ≤ every f, h < h_span), each bucket a stack (a linked list in a pool of
# entries, freed entries reused). Popping the lowest nonempty bucket takes the least f and, among
# equal f, the least h (the deepest node); a child with the parent's f has a smaller h, hence a
# lower bucket, so the cursor moves back to it. A popped entry whose g is no longer the node's
# best is stale and skipped; a node is pushed only when its g improves.


@njit(cache=True, inline="always")
def _split(node, rr, n):
    """(code, turn) of a node."""
    if rr:
        code = node // n
        return code, node - code * n
    return node, 0


@njit(cache=True, inline="always")
def _heuristic(verts, rr, turn, lay):
    """Admissible, consistent lower bound on the moves left from ``verts`` (robot ``turn`` to move).

    d = the tip's Manhattan distance to the goal; the tip moves at most one cell per move, and only
    on its own turn in the round-robin: its next turn is (N − 1 − turn) mod N local moves away,
    then every N-th one.
    """
    tip = verts.shape[0] - 1
    d = abs(verts[tip, 0] - lay.goal_x) + abs(verts[tip, 1] - lay.goal_y)
    if not rr or d == 0:
        return d
    n = lay.n_robots
    return (n - 1 - turn) % n + 1 + (d - 1) * n


@njit(cache=True, inline="always")
def _apply(verts, rr, turn, m, joint, lay, out):
    """The kernel's move m from ``verts`` into ``out``: (outcome, bits)."""
    if rr:
        return rules.local_move_into(verts, turn, m, lay, out)
    return rules.joint_move_into(verts, joint[m], lay, out)


@njit(cache=True, inline="always")
def _displaced_code(verts, rr, turn, m, joint, lay, disc_index, out):
    """State code of the cells move m leads to, before any rule is checked (−1 off the disc).

    Used only to skip moves into nodes already reached as cheaply, never to decide an outcome.
    """
    rules.copy_vertices(verts, out)
    if rr:
        out[turn + 1, 0] += ACTION_DELTAS[m, 0]
        out[turn + 1, 1] += ACTION_DELTAS[m, 1]
    else:
        for r in range(out.shape[0] - 1):
            out[r + 1, 0] += ACTION_DELTAS[joint[m, r], 0]
            out[r + 1, 1] += ACTION_DELTAS[joint[m, r], 1]
    return rules.encode_state(out, lay, disc_index)


@njit(cache=True)
def _astar(start_verts, rr, joint, lay, disc, disc_index, dense, table, keys, vals, max_nodes,
           skip_seen, h_span):  # fmt: skip
    """(status, depth, last_node, last_move, expanded, table, keys, vals).

    status 1: the goal is ``depth`` moves away, the last being ``last_move`` from ``last_node``;
    0: unreachable (every reachable node expanded); 2: more than ``max_nodes`` nodes reached
    first (``depth``: the f being expanded then); 3: a goal found above the least f (impossible
    with this heuristic: a bug).
    """
    n = lay.n_robots
    n_moves = N_ACTIONS if rr else joint.shape[0]
    width = n_moves + 1  # visited value (g + 1) * width + move
    verts = np.empty((n + 1, 2), dtype=np.int64)
    child = np.empty((n + 1, 2), dtype=np.int64)
    rules.copy_vertices(start_verts, verts)
    start = rules.encode_state(verts, lay, disc_index) * (n if rr else 1)  # turn 0
    f0 = _heuristic(verts, rr, 0, lay)
    if dense:
        table[start] = width + n_moves
    else:
        s = slot_of(keys, start)
        keys[s] = start
        vals[s] = width + n_moves
    seen = 1
    # the bucket queue
    head = np.full(64 * h_span, EMPTY, dtype=np.int64)
    pool_node = np.empty(1024, dtype=np.int64)
    pool_next = np.empty(1024, dtype=np.int64)
    pool_node[0] = start
    pool_next[0] = EMPTY
    n_pool = 1
    free = EMPTY  # first reusable entry
    head[f0] = 0  # the start: f = f0, h = f0
    queued = 1
    cursor = f0
    expanded = 0
    while queued > 0:
        while head[cursor] == EMPTY:
            cursor += 1
        f = f0 + cursor // h_span
        g = f - cursor % h_span
        entry = head[cursor]
        head[cursor] = pool_next[entry]
        pool_next[entry] = free
        free = entry
        queued -= 1
        node = pool_node[entry]
        if _g_of(_get(dense, table, keys, vals, node), width) < g:
            continue  # stale: the node was reached in fewer moves since
        expanded += 1
        code, turn = _split(node, rr, n)
        next_turn = (turn + 1) % n if rr else 0
        rules.decode_state_into(code, lay, disc, verts)
        for m in range(n_moves):
            if skip_seen:
                guess = _displaced_code(verts, rr, turn, m, joint, lay, disc_index, child)
                if guess >= 0:
                    v = _get(dense, table, keys, vals, guess * n + next_turn if rr else guess)
                    if 0 <= _g_of(v, width) <= g + 1:
                        continue
            outcome, _ = _apply(verts, rr, turn, m, joint, lay, child)
            if outcome == GOAL:
                # The tip was one cell away on its own move: h = 1, so g + 1 = f, and no node
                # left open (every f ≥ this f) leads to the goal in fewer moves.
                status = 1 if g + 1 == f else 3
                return status, g + 1, node, m, expanded, table, keys, vals
            if outcome != OK:
                continue
            ccode = rules.encode_state(child, lay, disc_index)
            cnode = ccode * n + next_turn if rr else ccode
            value = (g + 2) * width + m  # g + 1 moves
            if dense:
                v = table[cnode]
                if 0 <= _g_of(v, width) <= g + 1:
                    continue
                table[cnode] = value
            else:
                slot = slot_of(keys, cnode)
                v = _UNSEEN if keys[slot] == EMPTY else vals[slot]
                if 0 <= _g_of(v, width) <= g + 1:
                    continue
                vals[slot] = value
                if v == _UNSEEN:
                    keys[slot] = cnode
                    if 2 * (seen + 1) > keys.shape[0]:
                        keys, vals = grown(keys, vals)
            if v == _UNSEEN:
                seen += 1
                if max_nodes > 0 and seen > max_nodes:
                    return 2, f, -1, -1, expanded, table, keys, vals
            h = _heuristic(child, rr, next_turn, lay)
            bucket = (g + 1 + h - f0) * h_span + h
            if bucket >= head.shape[0]:
                bigger = np.full(max(2 * head.shape[0], bucket + 1), EMPTY, dtype=np.int64)
                bigger[: head.shape[0]] = head
                head = bigger
            if free != EMPTY:
                entry = free
                free = pool_next[entry]
            else:
                if n_pool == pool_node.shape[0]:
                    pool_node = _doubled(pool_node, n_pool)
                    pool_next = _doubled(pool_next, n_pool)
                entry = n_pool
                n_pool += 1
            pool_node[entry] = cnode
            pool_next[entry] = head[bucket]
            head[bucket] = entry
            queued += 1
            cursor = min(cursor, bucket)
    return 0, -1, -1, -1, expanded, table, keys, vals


# --------------------------------------------------------------------------- reading the path back
#
# Node t + 1 of the path (t moves from the start) holds g = t + 1 and the move m into it from its
# parent; the parent's cells are the node's minus that move's displacement. Each step read back is
# replayed through the kernel: ok is False if one does not reproduce the stored child, if a g is
# not the one expected, or if the walk does not end at the start (a bug here, not in the rules).


@njit(cache=True)
def _path_round_robin(last_node, last_action, depth, lay, disc, disc_index, dense, table, keys,
                      vals):  # fmt: skip
    """The actions of the path start → last_node, then ``last_action``; (actions, ok)."""
    n = lay.n_robots
    width = N_ACTIONS + 1
    actions = np.empty(depth, dtype=np.int64)
    actions[depth - 1] = last_action
    verts = np.empty((n + 1, 2), dtype=np.int64)
    prev = np.empty_like(verts)
    check = np.empty_like(verts)
    node = last_node
    for t in range(depth - 2, -1, -1):
        v = _get(dense, table, keys, vals, node)
        a = v % width
        if _g_of(v, width) != t + 1 or a >= N_ACTIONS:
            return actions, False
        actions[t] = a
        code = node // n
        robot = (node - code * n + n - 1) % n  # the robot that moved into this node
        rules.decode_state_into(code, lay, disc, verts)
        rules.copy_vertices(verts, prev)
        prev[robot + 1, 0] -= ACTION_DELTAS[a, 0]
        prev[robot + 1, 1] -= ACTION_DELTAS[a, 1]
        pcode = rules.encode_state(prev, lay, disc_index)
        if pcode < 0:
            return actions, False
        outcome, _ = rules.local_move_into(prev, robot, a, lay, check)
        if outcome != OK or rules.encode_state(check, lay, disc_index) != code:
            return actions, False
        node = pcode * n + robot
    return actions, node % n == 0 and _get(dense, table, keys, vals, node) == width + N_ACTIONS


@njit(cache=True)
def _path_joint(last_code, last_j, depth, lay, disc, disc_index, joint, dense, table, keys, vals):
    """Joint-action indices of the path start → last_code, then ``last_j``; (path, ok)."""
    n = lay.n_robots
    n_joint = joint.shape[0]
    width = n_joint + 1
    path = np.empty(depth, dtype=np.int64)
    path[depth - 1] = last_j
    verts = np.empty((n + 1, 2), dtype=np.int64)
    prev = np.empty_like(verts)
    check = np.empty_like(verts)
    code = last_code
    for t in range(depth - 2, -1, -1):
        v = _get(dense, table, keys, vals, code)
        j = v % width
        if _g_of(v, width) != t + 1 or j >= n_joint:
            return path, False
        path[t] = j
        rules.decode_state_into(code, lay, disc, verts)
        rules.copy_vertices(verts, prev)
        for r in range(n):
            prev[r + 1, 0] -= ACTION_DELTAS[joint[j, r], 0]
            prev[r + 1, 1] -= ACTION_DELTAS[joint[j, r], 1]
        pcode = rules.encode_state(prev, lay, disc_index)
        if pcode < 0:
            return path, False
        outcome, _ = rules.joint_move_into(prev, joint[j], lay, check)
        if outcome != OK or rules.encode_state(check, lay, disc_index) != code:
            return path, False
        code = pcode
    return path, _get(dense, table, keys, vals, code) == width + n_joint


# --------------------------------------------------------------------------- the Python API


def _visited_storage(n_nodes: int, dense: bool | None) -> tuple[bool, Any, Any, Any]:
    """(dense, table, keys, vals): a dense int64 table of n_nodes values (0 unseen) when
    ``dense`` or, for None, when it fits :data:`DENSE_LIMIT_BYTES`; else a small hash set."""
    if dense is None:
        dense = 8 * n_nodes <= DENSE_LIMIT_BYTES
    if dense:
        # np.zeros: the pages no node touches are never materialized
        table = np.zeros(n_nodes, dtype=np.int64)
        return True, table, np.full(1, EMPTY, dtype=np.int64), np.empty(1, dtype=np.int64)
    return (
        False,
        np.empty(1, dtype=np.int64),
        np.full(1 << 10, EMPTY, dtype=np.int64),
        np.empty(1 << 10, dtype=np.int64),
    )


def joint_actions(n_robots: int) -> np.ndarray:
    """(5^N, N) int64: joint action j gives robot r the action (j // 5^r) mod 5."""
    j = np.arange(N_ACTIONS**n_robots, dtype=np.int64)
    return np.stack([(j // N_ACTIONS**r) % N_ACTIONS for r in range(n_robots)], axis=1)


def _finish(kind, status, depth, n_robots, actions, expanded, seconds, max_nodes) -> SearchResult:
    if status == 2:
        raise SearchLimitError(
            f"{kind} search reached more than max_nodes = {max_nodes} nodes "
            f"(expanding nodes with f = g + h = {depth}) without finding the goal"
        )
    if status == 0:
        return SearchResult(kind, -1, None, (), expanded, seconds, False)
    cycles = math.ceil(depth / n_robots) if kind == "round_robin" else None
    return SearchResult(kind, depth, cycles, tuple(actions), expanded, seconds, True)


def _search(task: HoseTask, rr: bool, dense: bool | None, max_nodes: int, skip_seen: bool):
    n = task.n_robots
    kind = "round_robin" if rr else "joint"
    joint = joint_actions(n) if not rr else np.zeros((1, n), dtype=np.int64)
    n_nodes = task.n_states * (n if rr else 1)
    if n_nodes >= 2**63:
        raise ValueError(f"{n_nodes} {kind} nodes do not fit 64-bit keys")
    lay, disc, disc_index = task.layout, task.disc, task.disc_index
    goal_far = task.half_width + abs(task.goal[0]) + task.half_height + abs(task.goal[1])
    h_span = (goal_far * n if rr else goal_far) + 1  # every h is < h_span
    t0 = time.perf_counter()
    is_dense, table, keys, vals = _visited_storage(n_nodes, dense)
    status, depth, last, last_move, expanded, table, keys, vals = _astar(
        task.start_vertices, rr, joint, lay, disc, disc_index, is_dense, table, keys, vals,
        max_nodes, skip_seen, h_span,
    )  # fmt: skip
    if status == 3:
        raise AssertionError(f"{kind} search found the goal above the least f (a bug)")
    actions: list[Any] = []
    if status == 1:
        if rr:
            path, ok = _path_round_robin(
                last, last_move, depth, lay, disc, disc_index, is_dense, table, keys, vals
            )
            actions = [int(a) for a in path]
        else:
            path, ok = _path_joint(
                last, last_move, depth, lay, disc, disc_index, joint, is_dense, table, keys, vals
            )
            actions = [tuple(int(a) for a in joint[j]) for j in path]
        if not ok:
            raise AssertionError(f"{kind} path read-back failed (a bug in drrql.search)")
    seconds = time.perf_counter() - t0
    return _finish(kind, status, depth, n, actions, expanded, seconds, max_nodes)


def fewest_round_robin_moves(
    task: HoseTask, *, dense: bool | None = None, max_nodes: int = 0, skip_seen: bool = True
) -> SearchResult:
    """Fewest local moves of the round-robin C-RR-SG from the start (robot 1's turn) to the goal.

    A node is (state code, whose turn); at local step t robot ``t mod N`` makes a local move
    (``none`` included) through :func:`drrql.rules.local_move_into`. ``actions[t]`` is robot
    ``t mod N``'s action; replaying them with :meth:`HoseTask.local_move` reaches the goal on the
    last one and violates nothing on the way.

    Fewest cycles. Every sequence starts with robot 1, so a sequence of M local moves ends in cycle
    ``ceil(M / N)`` (the goal can be reached mid-cycle), and M ↦ ceil(M / N) is non-decreasing:
    the fewest cycles over all sequences is ``ceil(M* / N)`` with M* the fewest moves, the
    ``cycles`` reported here. (A sequence with fewest cycles need not have fewest moves, but
    the move-optimal one always has fewest cycles.)

    ``dense``: force (True) or forbid (False) the dense visited array; None picks it when
    8 · N · D^N bytes ≤ :data:`DENSE_LIMIT_BYTES`. ``max_nodes`` > 0 raises
    :class:`SearchLimitError` once more nodes than that have been reached. ``skip_seen``: do not
    call the kernel for a move whose displaced cells form a node already reached in as few moves
    (it could add nothing: a reached node is never the goal); the result is the same either way,
    only faster. ``states_expanded`` counts the nodes A* expanded (tried every move of).
    """
    return _search(task, True, dense, max_nodes, skip_seen)


def fewest_joint_steps(
    task: HoseTask, *, dense: bool | None = None, max_nodes: int = 0, skip_seen: bool = True
) -> SearchResult:
    """Fewest concurrent joint steps from the start to the goal (all 5^N joint actions per step).

    Every move is :func:`drrql.rules.joint_move_into`. ``actions`` holds one N-tuple per joint
    step; replaying them with :meth:`HoseTask.move` reaches the goal on the last one and violates
    nothing on the way. ``dense``, ``max_nodes`` and ``skip_seen`` as in
    :func:`fewest_round_robin_moves`.
    """
    return _search(task, False, dense, max_nodes, skip_seen)


def optimum_report(task: HoseTask) -> dict[str, Any]:
    """Both searches on ``task`` as a JSON-friendly dict."""
    return {
        "round_robin": fewest_round_robin_moves(task).to_dict(),
        "joint": fewest_joint_steps(task).to_dict(),
    }


def main(argv: list[str] | None = None) -> int:
    """``python -m drrql.search [--no-joint]``: the paper task's optimum, with and without the
    crossing check, as JSON on stdout."""
    parser = argparse.ArgumentParser(prog="python -m drrql.search", description=main.__doc__)
    parser.add_argument("--no-joint", action="store_true", help="skip the joint search")
    args = parser.parse_args(argv)
    tasks = {
        "paper": HoseTask(),
        "authors_code_rules": HoseTask(check_crossing=False, penalty_per_class=True),
    }
    out: dict[str, Any] = {}
    for name, task in tasks.items():
        entry: dict[str, Any] = {"task": repr(task)}
        entry["round_robin"] = fewest_round_robin_moves(task).to_dict()
        if not args.no_joint:
            entry["joint"] = fewest_joint_steps(task).to_dict()
        out[name] = entry
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


__all__ = [
    "DENSE_LIMIT_BYTES",
    "SearchLimitError",
    "SearchResult",
    "fewest_joint_steps",
    "fewest_round_robin_moves",
    "joint_actions",
    "optimum_report",
]

if __name__ == "__main__":
    raise SystemExit(main())
