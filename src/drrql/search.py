"""The optimum by search (SPEC §3): fewest moves from the start to the goal under the task's rules.

Breadth-first search over configurations. A configuration is a state code (the offset tuple; the
source is fixed, so the code determines every robot's cell). Every move is made by the compiled
kernel (:func:`drrql.rules.local_move_into`, :func:`drrql.rules.joint_move_into`); nothing here
decides whether a move is allowed. A move whose outcome is a violation is a dead end (an undesired
terminal state); a move whose outcome is ``goal`` ends the search — the first one found is at the
least depth, because BFS expands the nodes layer by layer.

Two searches, one per way of moving:

* :func:`fewest_round_robin_moves` — the round-robin C-RR-SG: robot ``t mod N`` makes the local
  move at local step t (``none`` allowed), starting with robot 1. A node is (state code, whose
  turn), so there are N · D^N nodes. The length is in local moves; ``cycles = ceil(moves / N)``.
* :func:`fewest_joint_steps` — concurrent joint moves: every one of the 5^N joint actions per step.
  A node is a state code. The length is in joint steps.

Memory. The visited set also stores, per node, the action that first reached it (the BFS tree),
from which one optimal action sequence is read back: the parent's cells are the child's minus the
action's displacement, and each step read back is checked by replaying it through the kernel. The
set is a dense array (one int8 / int16 per node) when that fits :data:`DENSE_LIMIT_BYTES` (the
paper's round-robin task: 4 · 49^4 bytes = 23 MB), otherwise an open-addressing hash set whose
memory grows with the nodes actually reached.

Speed. Each layer is expanded in parallel batches (numba threads), children inserted in sequential
BFS order, so results do not depend on the thread count. On the paper's task the optimum meets the
trivial lower bound (the tip is 11 cells from the goal; it moves on every N-th local move): 44
local moves = 11 cycles, and 11 joint steps, with and without the crossing check. The
round-robin search takes ~10 s; the joint one (625 kernel calls for each of ~2–3 M states) a few
minutes on two cores.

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

import numba
import numpy as np
from numba import njit, prange

from . import rules
from .constants import ACTION_DELTAS, GOAL, N_ACTIONS, OK
from .task import HoseTask

#: Largest visited array (bytes) kept dense; above it the visited set is a hash set.
DENSE_LIMIT_BYTES = 1 << 30

_UNSEEN = -1  # visited-array value of a node not reached yet
_EMPTY = np.int64(-1)  # hash-set key of a free slot
_FIBONACCI = np.uint64(11400714819323198485)  # 2^64 / golden ratio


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
# Dense: ``parent[node]`` (−1 unseen). Sparse: ``keys``/``vals``, a power-of-two open-addressing
# table with linear probing (load kept ≤ 1/2), grown inside the kernel by doubling.


@njit(cache=True, inline="always")
def _slot_of(keys, key):
    """The slot holding ``key``, or the free slot where it would go."""
    mask = keys.shape[0] - 1
    h = np.uint64(key) * _FIBONACCI
    h ^= h >> np.uint64(32)
    slot = np.int64(h & np.uint64(mask))
    while keys[slot] != key and keys[slot] != _EMPTY:
        slot = (slot + 1) & mask
    return slot


@njit(cache=True)
def _grown(keys, vals):
    new_keys = np.full(2 * keys.shape[0], _EMPTY, dtype=np.int64)
    new_vals = np.empty(2 * keys.shape[0], dtype=vals.dtype)
    for s in range(keys.shape[0]):
        if keys[s] != _EMPTY:
            t = _slot_of(new_keys, keys[s])
            new_keys[t] = keys[s]
            new_vals[t] = vals[s]
    return new_keys, new_vals


@njit(cache=True, inline="always")
def _get(dense, parent, keys, vals, node):
    if dense:
        return parent[node]
    slot = _slot_of(keys, node)
    if keys[slot] == _EMPTY:
        return _UNSEEN
    return vals[slot]


@njit(cache=True, inline="always")
def _pushed(buf, n, value):
    """``buf`` with ``value`` at index n (doubled when full)."""
    if n == buf.shape[0]:
        bigger = np.empty(2 * buf.shape[0], dtype=buf.dtype)
        bigger[:n] = buf[:n]
        buf = bigger
    buf[n] = value
    return buf


# --------------------------------------------------------------------------- the searches
#
# One driver for both searches. A node is ``code * N + turn`` (round-robin, ``rr``) or ``code``
# (joint); its moves are m = 0 … 4 by the robot whose turn it is, or the joint actions
# ``joint[m]``. Each layer is expanded in batches: the kernel calls run in parallel over the
# batch's nodes (``_expand_batch``, reading the visited set only), then the children are inserted
# sequentially in (node, move) order — exactly the order of a sequential BFS, so the result
# (length, path, states expanded) does not depend on the number of threads.


@njit(cache=True, inline="always")
def _split(node, rr, n):
    """(code, turn) of a node."""
    if rr:
        code = node // n
        return code, node - code * n
    return node, 0


@njit(cache=True, inline="always")
def _apply(verts, rr, turn, m, joint, lay, out):
    """The kernel's move m from ``verts`` into ``out``: (outcome, bits)."""
    if rr:
        return rules.local_move_into(verts, turn, m, lay, out)
    return rules.joint_move_into(verts, joint[m], lay, out)


@njit(cache=True, inline="always")
def _displaced_code(verts, rr, turn, m, joint, lay, disc_index, out):
    """State code of the cells move m leads to, before any rule is checked (−1 off the disc).

    Used only to skip moves into nodes already reached, never to decide a move's outcome.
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


@njit(cache=True, parallel=True)
def _expand_batch(
    nodes, count, rr, joint, n_moves, lay, disc, disc_index, dense, parent, keys, vals,
    skip_seen, n_chunks, out_nodes, out_moves, out_count, out_goal,
):  # fmt: skip
    """Row b of out_*: the OK moves of ``nodes[b]`` into nodes not yet reached, in move order;
    ``out_goal[b]`` the first move that reaches the goal (−1 none; the row stops there)."""
    n = lay.n_robots
    n_chunks = min(count, n_chunks)
    per = (count + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        verts = np.empty((n + 1, 2), dtype=np.int64)
        child = np.empty((n + 1, 2), dtype=np.int64)
        for b in range(c * per, min(count, (c + 1) * per)):
            code, turn = _split(nodes[b], rr, n)
            next_turn = (turn + 1) % n if rr else 0
            rules.decode_state_into(code, lay, disc, verts)
            cnt = 0
            goal = -1
            for m in range(n_moves):
                if skip_seen:
                    guess = _displaced_code(verts, rr, turn, m, joint, lay, disc_index, child)
                    if guess >= 0:
                        gnode = guess * n + next_turn if rr else guess
                        if _get(dense, parent, keys, vals, gnode) != _UNSEEN:
                            continue
                outcome, _ = _apply(verts, rr, turn, m, joint, lay, child)
                if outcome == GOAL:
                    goal = m
                    break
                if outcome != OK:
                    continue
                ccode = rules.encode_state(child, lay, disc_index)
                cnode = ccode * n + next_turn if rr else ccode
                if _get(dense, parent, keys, vals, cnode) != _UNSEEN:
                    continue
                out_nodes[b, cnt] = cnode
                out_moves[b, cnt] = m
                cnt += 1
            out_count[b] = cnt
            out_goal[b] = goal


@njit(cache=True)
def _bfs(start_verts, rr, joint, lay, disc, disc_index, dense, parent, keys, vals, max_nodes,
         skip_seen, batch, n_chunks):  # fmt: skip
    """(status, depth, last_node, last_move, expanded, parent, keys, vals).

    status 1: the goal is ``depth`` moves away, the last being ``last_move`` from ``last_node``;
    0: unreachable; 2: more than ``max_nodes`` nodes reached first. The visited set holds the
    move that first reached each node; the start holds ``n_moves`` (its marker).
    """
    n = lay.n_robots
    n_moves = N_ACTIONS if rr else joint.shape[0]
    start = rules.encode_state(start_verts, lay, disc_index) * (n if rr else 1)  # turn 0
    if dense:
        parent[start] = n_moves
    else:
        s = _slot_of(keys, start)
        keys[s] = start
        vals[s] = n_moves
    seen = 1
    frontier = np.empty(1024, dtype=np.int64)
    frontier[0] = start
    size = 1
    nxt = np.empty(1024, dtype=np.int64)
    out_nodes = np.empty((batch, n_moves), dtype=np.int64)
    out_moves = np.empty((batch, n_moves), dtype=parent.dtype)
    out_count = np.empty(batch, dtype=np.int64)
    out_goal = np.empty(batch, dtype=np.int64)
    depth = 0
    expanded = 0
    while size > 0:
        n_next = 0
        for lo in range(0, size, batch):
            count = min(batch, size - lo)
            _expand_batch(
                frontier[lo : lo + count], count, rr, joint, n_moves, lay, disc, disc_index,
                dense, parent, keys, vals, skip_seen, n_chunks, out_nodes, out_moves, out_count,
                out_goal,
            )  # fmt: skip
            for b in range(count):
                expanded += 1
                if out_goal[b] >= 0:
                    return 1, depth + 1, frontier[lo + b], out_goal[b], expanded, parent, keys, vals
                for k in range(out_count[b]):
                    cnode = out_nodes[b, k]
                    m = out_moves[b, k]
                    if dense:
                        if parent[cnode] != _UNSEEN:
                            continue
                        parent[cnode] = m
                    else:
                        slot = _slot_of(keys, cnode)
                        if keys[slot] != _EMPTY:
                            continue
                        keys[slot] = cnode
                        vals[slot] = m
                        if 2 * (seen + 1) > keys.shape[0]:
                            keys, vals = _grown(keys, vals)
                    seen += 1
                    if max_nodes > 0 and seen > max_nodes:
                        return 2, depth + 1, -1, -1, expanded, parent, keys, vals
                    nxt = _pushed(nxt, n_next, cnode)
                    n_next += 1
        frontier, nxt = nxt, frontier
        size = n_next
        depth += 1
    return 0, -1, -1, -1, expanded, parent, keys, vals


# --------------------------------------------------------------------------- reading the path back


@njit(cache=True)
def _path_round_robin(
    last_node, last_action, depth, lay, disc, disc_index, dense, parent, keys, vals
):
    """The actions of the BFS-tree path start → last_node, then ``last_action``; (actions, ok).

    Each step read back is replayed through the kernel; ok is False if one does not reproduce
    the stored child (which would be a bug here, not in the rules).
    """
    n = lay.n_robots
    actions = np.empty(depth, dtype=np.int64)
    actions[depth - 1] = last_action
    verts = np.empty((n + 1, 2), dtype=np.int64)
    prev = np.empty_like(verts)
    check = np.empty_like(verts)
    node = last_node
    for t in range(depth - 2, -1, -1):
        a = _get(dense, parent, keys, vals, node)
        if a < 0 or a >= N_ACTIONS:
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
    return actions, _get(dense, parent, keys, vals, node) == N_ACTIONS


@njit(cache=True)
def _path_joint(last_code, last_j, depth, lay, disc, disc_index, joint, dense, parent, keys, vals):
    """Joint-action indices of the BFS-tree path start → last_code, then ``last_j``; (path, ok)."""
    n = lay.n_robots
    n_joint = joint.shape[0]
    path = np.empty(depth, dtype=np.int64)
    path[depth - 1] = last_j
    verts = np.empty((n + 1, 2), dtype=np.int64)
    prev = np.empty_like(verts)
    check = np.empty_like(verts)
    code = last_code
    for t in range(depth - 2, -1, -1):
        j = _get(dense, parent, keys, vals, code)
        if j < 0 or j >= n_joint:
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
    return path, _get(dense, parent, keys, vals, code) == n_joint


# --------------------------------------------------------------------------- the Python API


def _visited_storage(n_nodes: int, dtype: type, dense: bool | None) -> tuple[bool, Any, Any, Any]:
    itemsize = np.dtype(dtype).itemsize
    if dense is None:
        dense = n_nodes * itemsize <= DENSE_LIMIT_BYTES
    if dense:
        parent = np.full(n_nodes, _UNSEEN, dtype=dtype)
        return True, parent, np.full(1, _EMPTY, dtype=np.int64), np.empty(1, dtype=dtype)
    return (
        False,
        np.empty(1, dtype=dtype),
        np.full(1 << 10, _EMPTY, dtype=np.int64),
        np.empty(1 << 10, dtype=dtype),
    )


def joint_actions(n_robots: int) -> np.ndarray:
    """(5^N, N) int64: joint action j gives robot r the action (j // 5^r) mod 5."""
    j = np.arange(N_ACTIONS**n_robots, dtype=np.int64)
    return np.stack([(j // N_ACTIONS**r) % N_ACTIONS for r in range(n_robots)], axis=1)


def _finish(kind, status, depth, n_robots, actions, expanded, seconds, max_nodes) -> SearchResult:
    if status == 2:
        raise SearchLimitError(
            f"{kind} search reached more than max_nodes = {max_nodes} nodes "
            f"(depth {depth}) without finding the goal"
        )
    if status == 0:
        return SearchResult(kind, -1, None, (), expanded, seconds, False)
    cycles = math.ceil(depth / n_robots) if kind == "round_robin" else None
    return SearchResult(kind, depth, cycles, tuple(actions), expanded, seconds, True)


def _search(task: HoseTask, rr: bool, dense: bool | None, max_nodes: int, skip_seen: bool):
    n = task.n_robots
    kind = "round_robin" if rr else "joint"
    joint = joint_actions(n) if not rr else np.zeros((1, n), dtype=np.int64)
    n_moves = N_ACTIONS if rr else joint.shape[0]
    n_nodes = task.n_states * (n if rr else 1)
    if n_nodes >= 2**63:
        raise ValueError(f"{n_nodes} {kind} nodes do not fit 64-bit keys")
    dtype = np.int8 if n_moves < 127 else np.int16 if n_moves < 32767 else np.int32
    t0 = time.perf_counter()
    is_dense, parent, keys, vals = _visited_storage(n_nodes, dtype, dense)
    lay, disc, disc_index = task.layout, task.disc, task.disc_index
    batch = max(256, (1 << 21) // n_moves)
    status, depth, last, last_move, expanded, parent, keys, vals = _bfs(
        task.start_vertices, rr, joint, lay, disc, disc_index, is_dense, parent, keys, vals,
        max_nodes, skip_seen, batch, 8 * numba.get_num_threads(),
    )  # fmt: skip
    actions: list[Any] = []
    if status == 1:
        if rr:
            path, ok = _path_round_robin(
                last, last_move, depth, lay, disc, disc_index, is_dense, parent, keys, vals
            )
            actions = [int(a) for a in path]
        else:
            path, ok = _path_joint(
                last, last_move, depth, lay, disc, disc_index, joint, is_dense, parent, keys, vals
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
    N · D^N bytes ≤ :data:`DENSE_LIMIT_BYTES`. ``max_nodes`` > 0 raises
    :class:`SearchLimitError` once more nodes than that have been reached. ``skip_seen``: do not
    call the kernel for a move whose displaced cells form a node already reached (it could add
    nothing: a reached node is never the goal); the result is the same either way, only faster.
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
    parser.add_argument(
        "--no-joint", action="store_true", help="skip the joint search (minutes on few cores)"
    )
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
