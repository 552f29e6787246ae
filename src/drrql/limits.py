"""The limit under noise (docs/spec.md §3.11): the highest probability that any policy reaches the goal
within the evaluation cap under the slip model, computed exactly by finite-horizon value iteration.

:mod:`drrql.search` gives the limit without noise (fewest moves); this module gives it with the
slip noise of docs/spec.md §1: each acting robot's commanded action is replaced, with probability
p = ``task.slip``, by a uniform random one of the five, so the executed action is the commanded
one with probability 1 − p + p/5 and each other one with probability p/5. No policy, however
trained (history-dependent or randomized included), does better than the probability computed
here: a learner's evaluated success rate (the fraction of evaluation episodes reaching the goal
within ``eval_cycles``) has at most this expectation.

Round-robin (:func:`success_limit`, ``mode="round_robin"``). A node is (state code, turn i);
at local step t robot i = t mod N commands an action a, the executed action b is drawn as above
and the move is :func:`drrql.rules.local_move_into`: ``goal`` is success (value 1), any violation
failure (value 0), ``ok`` continues at (new code, (i + 1) mod N). With H = eval_cycles · N local
moves, V_0 = 0 and

    V_k(node) = max_a Σ_b P(b | a) · u_b,   u_b = 1 (goal), 0 (violation), V_{k−1}(next_b) (ok),

and since the slip part does not depend on a, V_k = (1 − p) · max_b u_b + p · mean_b u_b. The
result is V_H(start, turn 0). ``by_cycle[c]`` = V_{cN}(start, turn 0) is the limit with a cap of
c cycles (c = 0 … eval_cycles), recorded on the way.

Joint (``mode="joint"``). A node is a state code; at each step all N robots command actions and
each slips independently; the move is :func:`drrql.rules.joint_move_into` and the horizon is
eval_cycles joint steps. The 5^N executed outcomes are contracted with the per-robot slip matrix
(1 − p) I + (p/5) J one robot at a time (N · 5^{N+1} operations instead of 25^N), then maximized
over the 5^N commanded joint actions. At most :data:`MAX_JOINT_ROBOTS` robots, and the worst case
(every state code reachable) must fit the memory budget: the paper's task needs 13.5 GiB
(``python -m drrql.limits --mode joint --memory-budget-gb 16``: 98.49 % at slip 0.05, 93.23 % at
0.1, 37 min on 2 cores).

Reachable nodes are found by breadth-first search with the rules kernel (nothing here decides a
move's outcome), their successors stored as int32, renumbered into one block per turn so that each
update is one contiguous parallel loop over the nodes that turn needs; docs/spec.md §3.11 gives
the details and the measured limits (paper's task: 99.09 % at slip 0.05, 95.70 % at slip 0.1,
over 14,660,696 nodes). Run ``python -m drrql.limits`` for the JSON.
"""

from __future__ import annotations

import argparse
import json
import numbers
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numba
import numpy as np
from numba import njit, prange

from . import rules
from .constants import ACTION_NAMES, GOAL, N_ACTIONS, OK
from .errors import MemoryBudgetError
from .hashset import EMPTY, grown, slot_of
from .results import peak_memory_mb
from .search import joint_actions
from .task import HoseTask

#: Largest dense node index (bytes) kept as an array; above it the index is a hash set.
DENSE_LIMIT_BYTES = 1 << 30
#: Default memory budget (bytes) for the reachable set, its successors and the values.
DEFAULT_MEMORY_BUDGET = 4 << 30
#: Joint mode refuses tasks with more robots than this (5^N joint actions per state).
MAX_JOINT_ROBOTS = 4
MODES = ("round_robin", "joint")
#: Value updates on fewer successors than this run on one thread (thread start-up costs more).
PARALLEL_MIN_WORK = 1 << 18

_UNSEEN = -1  # index value of a node not reached yet
_GOAL = -1  # successor marker: the move reaches the goal (value 1)
_FAIL = -2  # successor marker: the move violates a rule (value 0)
_CUT = -3  # successor marker: a node first reached at depth H (value V_0 = 0)


@dataclass(frozen=True)
class LimitResult:
    """The highest success probability within the cap, and how it was computed.

    ``probability``: V_H(start), the best any policy can do. ``by_cycle[c]``: the same with a cap
    of c cycles (round-robin) or joint steps (joint), c = 0 … ``horizon_cycles``;
    ``by_cycle[-1] == probability``. ``first_action``: an optimal action of robot 1 at the start
    (round-robin, an int; joint, an N-tuple; the lowest index among ties), None when the
    probability is 0. ``first_action_values``: round-robin only, the success probability of
    commanding each of the five actions first, then acting optimally. ``reachable_nodes``: nodes
    ((state, turn) pairs round-robin, states joint) reachable within ``horizon_moves`` − 1 moves;
    ``cut_by_horizon``: whether some node first reachable at depth ``horizon_moves`` was left out
    (harmless: it could only be needed with horizon 0). ``max_depth``: the deepest BFS layer
    stored. ``memory_bytes``: the largest total of the arrays alive at once (estimated from
    their sizes); ``peak_rss_bytes``: the process's peak resident set after the computation (an
    upper bound that includes everything else the process holds). ``seconds``: the whole call
    (compilation included on a first call without a numba cache); ``reach_seconds`` the BFS and
    renumbering, ``iterate_seconds`` the value iteration.
    """

    mode: str
    slip: float
    probability: float
    horizon_cycles: int
    horizon_moves: int
    first_action: int | tuple[int, ...] | None
    first_action_name: str | None
    first_action_values: tuple[float, ...] | None
    reachable_nodes: int
    max_depth: int
    cut_by_horizon: bool
    dense_index: bool
    memory_bytes: int
    peak_rss_bytes: int
    seconds: float
    reach_seconds: float
    iterate_seconds: float
    by_cycle: tuple[float, ...]

    def to_dict(self, curve: bool = True) -> dict[str, Any]:
        """A JSON-friendly dict (without ``by_cycle`` when ``curve`` is false)."""
        out = asdict(self)
        if isinstance(self.first_action, tuple):
            out["first_action"] = list(self.first_action)
        if self.first_action_values is not None:
            out["first_action_values"] = list(self.first_action_values)
        out["by_cycle"] = list(self.by_cycle)
        if not curve:
            del out["by_cycle"]
        return out


# --------------------------------------------------------------------------- reachability


# The node index when it is not dense: a power-of-two open-addressing table (keys int64, values
# int32), linear probing, load kept ≤ 1/2 by doubling inside the kernel.


@njit(cache=True, inline="always")
def _index_of(dense, index, hkeys, hvals, key):
    """The index of node ``key``, or _UNSEEN."""
    if dense:
        return index[key]
    slot = slot_of(hkeys, key)
    if hkeys[slot] == EMPTY:
        return _UNSEEN
    return hvals[slot]


@njit(cache=True, parallel=True)
def _expand(node_keys, lo, count, rr, joint, n_moves, lay, disc, disc_index, n_chunks, out):
    """Row b of ``out``: the child of node ``lo + b`` under each executed move m — its key
    (code · N + turn round-robin, code joint), or _GOAL / _FAIL — by the rules kernel."""
    n = lay.n_robots
    n_chunks = min(count, n_chunks)
    per = (count + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        verts = np.empty((n + 1, 2), dtype=np.int64)
        child = np.empty((n + 1, 2), dtype=np.int64)
        for b in range(c * per, min(count, (c + 1) * per)):
            key = node_keys[lo + b]
            if rr:
                code = key // n
                turn = key - code * n
            else:
                code = key
                turn = 0
            rules.decode_state_into(code, lay, disc, verts)
            for m in range(n_moves):
                if rr:
                    outcome, _ = rules.local_move_into(verts, turn, m, lay, child)
                else:
                    outcome, _ = rules.joint_move_into(verts, joint[m], lay, child)
                if outcome == GOAL:
                    out[b, m] = _GOAL
                elif outcome != OK:
                    out[b, m] = _FAIL
                else:  # no violation, so no overstretch: the code exists
                    ccode = rules.encode_state(child, lay, disc_index)
                    out[b, m] = ccode * n + (turn + 1) % n if rr else ccode


@njit(cache=True)
def _resized(buf, n, size):
    """A copy of ``buf[:n]`` in a new array of ``size`` elements."""
    bigger = np.empty(size, dtype=buf.dtype)
    bigger[:n] = buf[:n]
    return bigger


@njit(cache=True)
def _reach(start_key, rr, joint, n_moves, lay, disc, disc_index, dense, index, hkeys, hvals,
           max_nodes, cap, horizon, batch, n_chunks):  # fmt: skip
    """Breadth-first search of every node within ``horizon`` − 1 moves of the start.

    Returns (status, count, succ, layer_start, n_layers, cut, hkeys, hvals): nodes are numbered
    0 … count − 1 in BFS order (the start is 0), layer d holds nodes layer_start[d] …
    layer_start[d + 1] − 1, ``succ[i · n_moves + m]`` (i < count) is the child of node i under
    executed move m (an index, _GOAL, _FAIL or _CUT). status 0: done; 2: more than ``max_nodes``
    nodes. ``cap``: the nodes the successor buffer holds at first; it doubles when full.
    """
    node_keys = np.empty(cap, dtype=np.int64)
    succ = np.empty(cap * n_moves, dtype=np.int32)
    layer_start = np.empty(64, dtype=np.int64)
    node_keys[0] = start_key
    if dense:
        index[start_key] = 0
    else:
        s = slot_of(hkeys, start_key)
        hkeys[s] = start_key
        hvals[s] = 0
    count = 1
    layer_start[0] = 0
    layer_start[1] = 1
    n_layers = 1
    out = np.empty((batch, n_moves), dtype=np.int64)
    cut = False
    lo, hi = 0, 1
    depth = 0
    while lo < hi and depth < horizon:
        last = depth == horizon - 1
        for blo in range(lo, hi, batch):
            cnt = min(batch, hi - blo)
            _expand(node_keys, blo, cnt, rr, joint, n_moves, lay, disc, disc_index, n_chunks, out)
            for b in range(cnt):
                base = (blo + b) * n_moves
                for m in range(n_moves):
                    key = out[b, m]
                    if key < 0:
                        succ[base + m] = key
                        continue
                    idx = _index_of(dense, index, hkeys, hvals, key)
                    if idx == _UNSEEN:
                        if last:
                            succ[base + m] = _CUT
                            cut = True
                            continue
                        if count >= max_nodes:
                            return 2, count, succ, layer_start, n_layers, cut, hkeys, hvals
                        if count == cap:
                            cap = min(2 * cap, max_nodes)
                            node_keys = _resized(node_keys, count, cap)
                            succ = _resized(succ, count * n_moves, cap * n_moves)
                        idx = count
                        node_keys[count] = key
                        if dense:
                            index[key] = idx
                        else:
                            s = slot_of(hkeys, key)
                            hkeys[s] = key
                            hvals[s] = idx
                            if 2 * (count + 1) > hkeys.shape[0]:
                                hkeys, hvals = grown(hkeys, hvals)
                        count += 1
                    succ[base + m] = idx
        if count == hi:
            break  # nothing new: every reachable node is stored
        if n_layers + 1 == layer_start.shape[0]:
            layer_start = _resized(layer_start, n_layers + 1, 2 * layer_start.shape[0])
        n_layers += 1
        layer_start[n_layers] = count
        lo, hi = hi, count
        depth += 1
    return 0, count, succ, layer_start[: n_layers + 1].copy(), n_layers, cut, hkeys, hvals


@njit(cache=True, parallel=True)
def _renumber(succ, count, n_moves, layer_start, n_layers, n_blocks):
    """Nodes renumbered into one block per turn (layer d holds turn d mod N), BFS order inside.

    Returns (succ, block_start, prefix): block t holds nodes block_start[t] … block_start[t + 1]
    − 1; ``prefix[d]`` is the number of nodes of block d mod N at depth ≤ d. The start stays 0.
    """
    block_start = np.zeros(n_blocks + 1, dtype=np.int64)
    for d in range(n_layers):
        block_start[d % n_blocks + 1] += layer_start[d + 1] - layer_start[d]
    for t in range(n_blocks):
        block_start[t + 1] += block_start[t]
    prefix = np.empty(n_layers, dtype=np.int64)
    fill = block_start[:n_blocks].copy()
    new = np.empty(count, dtype=np.int32)
    for d in range(n_layers):
        t = d % n_blocks
        for i in range(layer_start[d], layer_start[d + 1]):
            new[i] = fill[t]
            fill[t] += 1
        prefix[d] = fill[t] - block_start[t]
    if n_blocks == 1:  # BFS order is already the block order
        return succ, block_start, prefix
    out = np.empty_like(succ)
    for i in prange(count):
        src = i * n_moves
        dst = np.int64(new[i]) * n_moves
        for m in range(n_moves):
            s = succ[src + m]
            out[dst + m] = new[s] if s >= 0 else s
    return out, block_start, prefix


# --------------------------------------------------------------------------- value iteration


@njit(cache=True, inline="always")
def _value(s, prev):
    """u of one successor: 1 on the goal, 0 on a violation (or a cut node), else its value."""
    if s >= 0:
        return prev[s]
    return 1.0 if s == _GOAL else 0.0


@njit(cache=True, inline="always")
def _backup_node(succ, i, prev, keep, spread):
    """(1 − p) · max_b u_b + (p/5) · Σ_b u_b of round-robin node i."""
    base = np.int64(i) * N_ACTIONS
    best = 0.0
    total = 0.0
    for b in range(N_ACTIONS):
        u = _value(succ[base + b], prev)
        best = max(best, u)
        total += u
    return keep * best + spread * total


@njit(cache=True, parallel=True)
def _backup_round_robin(succ, lo, hi, prev, cur, p):
    """cur[i] = V_k of round-robin nodes lo … hi − 1 from V_{k−1} in ``prev`` (in parallel)."""
    keep, spread = 1.0 - p, p / N_ACTIONS
    for i in prange(lo, hi):
        cur[i] = _backup_node(succ, i, prev, keep, spread)


@njit(cache=True)
def _backup_round_robin_serial(succ, lo, hi, prev, cur, p):
    """:func:`_backup_round_robin` on one thread (small blocks: no thread start-up)."""
    keep, spread = 1.0 - p, p / N_ACTIONS
    for i in range(lo, hi):
        cur[i] = _backup_node(succ, i, prev, keep, spread)


@njit(cache=True, inline="always")
def contract_slips(w, n_robots, keep, spread):
    """Apply the slip matrix keep · I + spread · J along each robot's axis of w (robot r has
    stride 5^r), in place: w[j] becomes Σ_b P(b | j) u_b for commanded joint action j."""
    size = w.shape[0]
    stride = 1
    for _ in range(n_robots):
        block = stride * N_ACTIONS
        for base in range(0, size, block):
            for off in range(stride):
                first = base + off
                total = 0.0
                for c in range(N_ACTIONS):
                    total += w[first + c * stride]
                for c in range(N_ACTIONS):
                    w[first + c * stride] = keep * w[first + c * stride] + spread * total
        stride = block


@njit(cache=True, inline="always")
def _backup_joint_range(succ, lo, hi, prev, cur, n_robots, keep, spread, w):
    """cur[i] = max_a Σ_b P(b | a) u_b over commanded joint actions a, for nodes lo … hi − 1."""
    n_moves = w.shape[0]
    for i in range(lo, hi):
        base = np.int64(i) * n_moves
        for m in range(n_moves):
            w[m] = _value(succ[base + m], prev)
        contract_slips(w, n_robots, keep, spread)
        best = 0.0
        for m in range(n_moves):
            best = max(best, w[m])
        cur[i] = best


@njit(cache=True, parallel=True)
def _backup_joint(succ, lo, hi, prev, cur, p, n_robots, n_chunks):
    """V_k of joint nodes lo … hi − 1 (in parallel chunks, one scratch row each)."""
    keep, spread = 1.0 - p, p / N_ACTIONS
    count = hi - lo
    n_chunks = max(1, min(count, n_chunks))
    per = (count + n_chunks - 1) // n_chunks
    for c in prange(n_chunks):
        w = np.empty(N_ACTIONS**n_robots, dtype=np.float64)
        a = lo + c * per
        _backup_joint_range(succ, a, min(hi, a + per), prev, cur, n_robots, keep, spread, w)


@njit(cache=True)
def _backup_joint_serial(succ, lo, hi, prev, cur, p, n_robots):
    """:func:`_backup_joint` on one thread."""
    w = np.empty(N_ACTIONS**n_robots, dtype=np.float64)
    _backup_joint_range(succ, lo, hi, prev, cur, n_robots, 1.0 - p, p / N_ACTIONS, w)


@njit(cache=True)
def _iterate(succ, rr, n_robots, block_start, prefix, horizon, per_cycle, p, prev, cur,
             by_cycle, n_chunks):  # fmt: skip
    """V_1 … V_H on the nodes that need them; by_cycle[k / per_cycle] = V_k(start) when
    per_cycle divides k. Returns (V_H, V_{H−1}) buffers (only the needed entries are valid)."""
    n_blocks = block_start.shape[0] - 1
    n_layers = prefix.shape[0]
    for k in range(1, horizon + 1):
        rem = horizon - k  # nodes at depth ≤ rem need V_k
        t = rem % n_blocks
        lo = block_start[t]
        hi = lo + prefix[rem] if rem < n_layers else block_start[t + 1]
        parallel = (hi - lo) * (succ.shape[0] // prev.shape[0]) >= PARALLEL_MIN_WORK
        if rr and parallel:
            _backup_round_robin(succ, lo, hi, prev, cur, p)
        elif rr:
            _backup_round_robin_serial(succ, lo, hi, prev, cur, p)
        elif parallel:
            _backup_joint(succ, lo, hi, prev, cur, p, n_robots, n_chunks)
        else:
            _backup_joint_serial(succ, lo, hi, prev, cur, p, n_robots)
        if k % per_cycle == 0:
            by_cycle[k // per_cycle] = cur[0]
        prev, cur = cur, prev
    return prev, cur


# --------------------------------------------------------------------------- the Python API


@dataclass
class _Reachable:
    """The reachable nodes of one task and horizon, shared by several slip values."""

    rr: bool
    n_moves: int
    horizon: int
    succ: np.ndarray
    block_start: np.ndarray
    prefix: np.ndarray
    count: int
    max_depth: int
    cut: bool
    dense: bool
    memory_bytes: int
    seconds: float


def _check_int(value: Any, name: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < lo:
        raise ValueError(f"{name}: {value!r} is not allowed; must be an integer ≥ {lo}")
    return int(value)


def _check_args(task: Any, eval_cycles: Any, mode: Any, memory_budget: Any, dense: Any):
    if not isinstance(task, HoseTask):
        raise ValueError(f"task: {type(task).__name__} is not allowed; expected a drrql.HoseTask")
    eval_cycles = _check_int(eval_cycles, "eval_cycles", 1)
    if mode not in MODES:
        raise ValueError(f"mode: {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    memory_budget = _check_int(memory_budget, "memory_budget", 1)
    if dense is not None and not isinstance(dense, bool | np.bool_):
        raise ValueError(f"dense: {dense!r} is not allowed; must be None, true or false")
    return eval_cycles, memory_budget


def _reachable(
    task: HoseTask, eval_cycles: int, mode: str, memory_budget: int, dense: bool | None
) -> _Reachable:
    t0 = time.perf_counter()
    n = task.n_robots
    rr = mode == "round_robin"
    if not rr and n > MAX_JOINT_ROBOTS:
        raise ValueError(
            f"mode: 'joint' is limited to {MAX_JOINT_ROBOTS} robots ({N_ACTIONS}^N commanded and "
            f"executed joint actions per state); this task has {n}. Use mode='round_robin'"
        )
    n_moves = N_ACTIONS if rr else N_ACTIONS**n
    horizon = eval_cycles * n if rr else eval_cycles
    n_keys = task.n_states * (n if rr else 1)
    if n_keys >= 2**63:
        raise ValueError(f"task: {n_keys} {mode} nodes do not fit 64-bit keys")
    # Bytes per stored node, at the largest phase: BFS (key, successors), renumbering (two
    # successor arrays and the map; only with several turns), iteration (successors, two float64
    # values).
    per_node = max(8 + 4 * n_moves, 4 * n_moves + 16)
    if rr and n > 1:
        per_node = max(per_node, 8 * n_moves + 4)
    if dense is None:
        dense = 4 * n_keys <= min(DENSE_LIMIT_BYTES, memory_budget // 4)
    index_bytes = 4 * n_keys if dense else 0
    if not dense:
        per_node += 48  # hash keys (int64) and values (int32) at load 1/4 … 1/2
    if not rr and task.n_states * per_node + index_bytes > memory_budget:
        raise MemoryBudgetError(
            f"mode: 'joint' on this task could need {task.n_states} states × {per_node} bytes "
            f"+ {index_bytes} bytes of index = "
            f"{(task.n_states * per_node + index_bytes) / 2**30:.2f} GiB, over the memory_budget "
            f"of {memory_budget / 2**30:.2f} GiB; raise memory_budget, or use mode='round_robin' "
            "or a smaller task"
        )
    max_nodes = min((memory_budget - index_bytes) // per_node, 2**31 - 1)
    if max_nodes < 1:
        raise MemoryBudgetError(
            f"memory_budget: {memory_budget} bytes do not hold the dense node index "
            f"({index_bytes} bytes); pass dense=False or a larger budget"
        )
    if dense:
        index = np.full(n_keys, _UNSEEN, dtype=np.int32)
        hkeys, hvals = np.full(1, EMPTY, dtype=np.int64), np.empty(1, dtype=np.int32)
    else:
        index = np.empty(1, dtype=np.int32)
        hkeys, hvals = np.full(1 << 10, EMPTY, dtype=np.int64), np.empty(1 << 10, dtype=np.int32)
    joint = joint_actions(n) if not rr else np.zeros((1, n), dtype=np.int64)
    lay, disc, disc_index = task.layout, task.disc, task.disc_index
    start_key = int(rules.encode_state(task.start_vertices, lay, disc_index)) * (n if rr else 1)
    batch = max(256, (1 << 20) // n_moves)
    n_chunks = 8 * numba.get_num_threads()
    # Joint mode reserves the successors of every state code at once (the check above proved they
    # fit): the pages are only committed when written, and growing by doubling would hold the old
    # and the new buffer together (2.5 kB per node at N = 4). Round-robin nodes start small.
    cap = n_keys if not rr else 1024
    status, count, succ, layer_start, n_layers, cut, hkeys, hvals = _reach(
        start_key, rr, joint, n_moves, lay, disc, disc_index, dense, index, hkeys, hvals,
        max_nodes, cap, horizon, batch, n_chunks,
    )  # fmt: skip
    # A view of the reserved buffer (joint), or a copy without the growth's slack (round-robin).
    succ = succ[: count * n_moves] if not rr else succ[: count * n_moves].copy()
    if status == 2:
        raise MemoryBudgetError(
            f"memory_budget: more than {max_nodes} {mode} nodes are reachable "
            f"(≈ {per_node} bytes each{' + a dense index of ' + str(index_bytes) + ' bytes' if dense else ''}), "
            f"over the budget of {memory_budget / 2**30:.2f} GiB"
        )
    bfs_bytes = index.nbytes + hkeys.nbytes + hvals.nbytes + 8 * count + succ.nbytes
    del index, hkeys, hvals
    renumbered, block_start, prefix = _renumber(
        succ, count, n_moves, layer_start, n_layers, n if rr else 1
    )
    renumber_bytes = succ.nbytes + (renumbered.nbytes + 4 * count if rr and n > 1 else 0)
    memory = max(bfs_bytes, renumber_bytes, renumbered.nbytes + 16 * count)
    return _Reachable(
        rr=rr,
        n_moves=n_moves,
        horizon=horizon,
        succ=renumbered,
        block_start=block_start,
        prefix=prefix,
        count=int(count),
        max_depth=int(n_layers) - 1,
        cut=bool(cut),
        dense=bool(dense),
        memory_bytes=int(memory),
        seconds=time.perf_counter() - t0,
    )


def _solve(task: HoseTask, reach: _Reachable, eval_cycles: int, slip: float) -> LimitResult:
    t0 = time.perf_counter()
    n = task.n_robots
    prev = np.zeros(reach.count, dtype=np.float64)
    cur = np.zeros(reach.count, dtype=np.float64)
    by_cycle = np.zeros(eval_cycles + 1, dtype=np.float64)
    v_h, v_before = _iterate(
        reach.succ, reach.rr, n, reach.block_start, reach.prefix, reach.horizon,
        n if reach.rr else 1, slip, prev, cur, by_cycle, 8 * numba.get_num_threads(),
    )  # fmt: skip
    probability = float(v_h[0])
    # The start's successors hold V_{H−1} in the other buffer: the best first command.
    u = np.array([_value(int(s), v_before) for s in reach.succ[: reach.n_moves]])
    first: int | tuple[int, ...] | None = None
    name = None
    values = None
    if reach.rr:
        commanded = (1.0 - slip) * u + (slip / N_ACTIONS) * u.sum()
        values = tuple(float(v) for v in commanded)
        if probability > 0.0:
            first = int(np.argmax(commanded))
            name = ACTION_NAMES[first]
    else:
        w = u.copy()
        contract_slips(w, n, 1.0 - slip, slip / N_ACTIONS)
        if probability > 0.0:
            j = int(np.argmax(w))
            first = tuple(int(j // N_ACTIONS**r % N_ACTIONS) for r in range(n))
            name = ",".join(ACTION_NAMES[a] for a in first)
    iterate_seconds = time.perf_counter() - t0
    return LimitResult(
        mode="round_robin" if reach.rr else "joint",
        slip=float(slip),
        probability=probability,
        horizon_cycles=eval_cycles,
        horizon_moves=reach.horizon,
        first_action=first,
        first_action_name=name,
        first_action_values=values,
        reachable_nodes=reach.count,
        max_depth=reach.max_depth,
        cut_by_horizon=reach.cut,
        dense_index=reach.dense,
        memory_bytes=reach.memory_bytes,
        peak_rss_bytes=int(peak_memory_mb() * 2**20),
        seconds=reach.seconds + iterate_seconds,
        reach_seconds=reach.seconds,
        iterate_seconds=iterate_seconds,
        by_cycle=tuple(float(v) for v in by_cycle),
    )


def success_limits(
    task: HoseTask,
    slips: Any,
    eval_cycles: int = 120,
    *,
    mode: str = "round_robin",
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    dense: bool | None = None,
) -> tuple[LimitResult, ...]:
    """:func:`success_limit` for each slip probability in ``slips`` (``task.slip`` is ignored),
    sharing one search of the reachable nodes (it does not depend on the slip). Each result's
    ``seconds`` counts the shared search once per result."""
    eval_cycles, memory_budget = _check_args(task, eval_cycles, mode, memory_budget, dense)
    if isinstance(slips, (str, bytes)) or not hasattr(slips, "__iter__"):
        raise ValueError(f"slips: {slips!r} is not a sequence of probabilities")
    checked = []
    for k, p in enumerate(slips):
        if isinstance(p, bool) or not isinstance(p, numbers.Real) or not 0.0 <= float(p) <= 1.0:
            raise ValueError(f"slips[{k}]: {p!r} is not allowed; must be a number in [0, 1]")
        checked.append(float(p))
    if not checked:
        raise ValueError("slips: is empty; give at least one probability")
    reach = _reachable(task, eval_cycles, mode, memory_budget, dense)
    return tuple(_solve(task, reach, eval_cycles, p) for p in checked)


def success_limit(
    task: HoseTask,
    eval_cycles: int = 120,
    *,
    mode: str = "round_robin",
    memory_budget: int = DEFAULT_MEMORY_BUDGET,
    dense: bool | None = None,
) -> LimitResult:
    """The highest probability that any policy reaches the goal within ``eval_cycles`` under the
    task's slip noise (docs/spec.md §1), by exact finite-horizon value iteration (docs/spec.md §3.11).

    ``mode``: "round_robin" (the C-RR-SG: robot t mod N moves at local step t, H = eval_cycles · N
    local moves, as the learners are evaluated) or "joint" (all robots move at once and slip
    independently, H = eval_cycles joint steps; at most :data:`MAX_JOINT_ROBOTS` robots).
    ``memory_budget``: bytes the reachable nodes, their successors and the values may take
    (approximately: the arrays, not transient copies); more raises :class:`MemoryBudgetError`.
    ``dense``: force (True) or forbid (False) the dense node index; None picks it when it takes at
    most :data:`DENSE_LIMIT_BYTES` and a quarter of the budget.
    """
    eval_cycles, memory_budget = _check_args(task, eval_cycles, mode, memory_budget, dense)
    reach = _reachable(task, eval_cycles, mode, memory_budget, dense)
    return _solve(task, reach, eval_cycles, task.slip)


def main(argv: list[str] | None = None) -> int:
    """``python -m drrql.limits``: the paper task's limit under noise (check_crossing on) at each
    slip probability, as JSON on stdout."""
    parser = argparse.ArgumentParser(prog="python -m drrql.limits", description=main.__doc__)
    parser.add_argument("--slip", type=float, nargs="+", default=[0.05, 0.1])
    parser.add_argument("--eval-cycles", type=int, default=120)
    parser.add_argument("--no-crossing", action="store_true", help="the authors' code's rules")
    parser.add_argument("--no-curve", action="store_true", help="omit by_cycle")
    parser.add_argument("--mode", choices=MODES, default="round_robin")
    parser.add_argument(
        "--memory-budget-gb",
        type=float,
        default=DEFAULT_MEMORY_BUDGET / 2**30,
        help="GiB the nodes, successors and values may take (joint on the paper's task: 16)",
    )
    args = parser.parse_args(argv)
    task = HoseTask(check_crossing=not args.no_crossing)
    budget = int(args.memory_budget_gb * 2**30)
    try:
        results = success_limits(
            task, args.slip, args.eval_cycles, mode=args.mode, memory_budget=budget
        )
    except (ValueError, MemoryBudgetError) as exc:  # exit 2 / 1, as drrql's own commands
        print(f"python -m drrql.limits: error: {exc}", file=sys.stderr)
        return 1 if isinstance(exc, MemoryBudgetError) else 2
    out: dict[str, Any] = {}
    for result in results:
        entry = {"task": repr(task.replace(slip=result.slip)), **result.to_dict(not args.no_curve)}
        entry["percent"] = round(100.0 * result.probability, 1)
        out[f"slip_{result.slip:g}"] = entry
    print(json.dumps(out, indent=1))
    return 0


__all__ = [
    "DEFAULT_MEMORY_BUDGET",
    "DENSE_LIMIT_BYTES",
    "MAX_JOINT_ROBOTS",
    "MODES",
    "LimitResult",
    "MemoryBudgetError",
    "success_limit",
    "success_limits",
]

if __name__ == "__main__":
    raise SystemExit(main())
