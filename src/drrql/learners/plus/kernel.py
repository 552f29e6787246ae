"""The compiled loop of drrql-plus (docs/spec.md §6): D-RR-QL's robots, each with a learned model.

**What a robot knows** is what D-RR-QL's robots know: the shared state after every local move,
its own commanded action, and the broadcast rewards with their UTS signals. From the shared
states before and after a move it reads which of the five actions the mover *executed* (the
mover's cell changed by that action's displacement), so each robot i builds, on its own, a
model of the whole round-robin game: a node is (state, turn j), and executing b there leads to

    next(node, b) = (s', j + 1)  with reward r   — or ends the episode (goal or UTS) with r.

Given the executed action the rules are deterministic, so one observation fixes an entry. The
only noise is the actuator's: a commanded action c is executed as b with a probability the robot
estimates from its own moves, ``p̂`` = 5/4 · (its own moves whose executed action differed from
the commanded one) / (its own moves); the same actuator model is assumed for every robot
[ours]. Robot i keeps its own table of nodes, values, counts and vetoes; it never reads another
robot's table and sends no message while learning.

**Values** (two heads), with γ_p the planning discount per local move:

    Q^e(node, b) = r + γ_p V^e(next)              Q^x(node, b) = γ_p [β_e / n(tip(next)) + V^x(next)]
    V(node)      = (1 − p̂) max_{c∈C} Q(node, c) + p̂ · mean_b Q(node, b)

(terminal entries: Q^e = r, Q^x = 0). At its own nodes C is the robot's safe set A^e and an
action it never executed is worth 0 in Q^e and the optimism U_e in Q^x; at a teammate's node C
is the set of actions seen executed there (what the teammate is known to do). n(c) is the
robot's own count of states seen with the tip on cell c, β_e the novelty weight. β_e and U_e
fall linearly to 0 over the first ``explore_episodes`` episodes; then Q^x is no longer used.

**Backups.** Every observed move backs up the entry it revealed; a node whose value moved queues
its predecessors (the entries that lead to it) with priority γ_p |ΔV|, and between its turns
each robot sweeps the ``budget`` highest-priority nodes of its queue (prioritized sweeping,
Moore & Atkeson 1993) or replays ``budget`` random entries (Dyna-Q, Sutton 1990).

**Acting** (``DIRECTED``): at its own node, the argmax over A^e of Q^e + Q^x (untried: U_e), ties
at random. The greedy policy (evaluations) is the argmax over A^e of Q^e, ties to the lowest
action. ``SOFTMAX`` and ``EPSILON`` (the paper's schedules on Q^e) are kept for the ablations.

**Vetoes**: MSAV's modules fed by the robot's own moves (commanded action) with the confidence
rule of :mod:`drrql.vetoes`: the first failure vetoes until the robot has seen its action slip,
a Wilson bound decides afterwards.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ...constants import ACTION_DELTAS, GOAL, N_ACTIONS, OK
from ...explore import EPSILON_GREEDY, SOFTMAX, schedule, select
from ...rules import (
    copy_vertices,
    encode_state,
    obstacle_flags,
    reward_of,
    slip_action,
    valid_local_move_into,
)
from ...tables import find_or_insert
from ...vetoes import record
from ..base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS, mark_tip
from ..round_robin.kernel import REPLICATED, UTS_CODE, safe_actions

#: Exploration codes: the paper's two, and directed (optimism and novelty).
DIRECTED = 2
#: Planning codes.
PLAN_NONE, PLAN_DYNA, PLAN_PRIORITIZED = 0, 1, 2
UNKNOWN = -1  # an entry never seen executed
TERMINAL = -2  # an entry that ended the episode
ALL_ACTIONS = (1 << N_ACTIONS) - 1


class PlusParams(NamedTuple):
    """Scalar parameters of the drrql-plus kernel (see ``shell.make_plus_params``)."""

    variant: int  # REPLICATED (for the shared evaluation kernels)
    vetoes: bool
    gamma: float  # the task's γ (evaluations' returns)
    plan_gamma: float  # γ_p per local move
    plan: int
    budget: int  # nodes swept, or entries replayed, between two turns of a robot
    threshold: float  # smallest priority that is queued
    novelty: float  # β at episode 0
    optimism: float  # U at episode 0, relative to β
    explore_episodes: int  # β and U fall to 0 over these episodes
    exploration: int
    temp0: float
    temp_min: float
    n_episodes: int
    veto_threshold: float
    veto_z: float
    lowest_ties: bool


class PlusArrays(NamedTuple):
    """Every array of a drrql-plus learner; axis 0 is the robot (each robot's part is its own).
    Rows are nodes, keyed by state code · N + turn."""

    keys: np.ndarray  # (N, slots) int64 hash index of node keys
    rowmap: np.ndarray  # (N, slots) int64
    size: np.ndarray  # (N,) int64 rows used
    q: np.ndarray  # (N, rows, 5) float64 Q^e of executing each action
    qx: np.ndarray  # (N, rows, 5) float64 Q^x
    nxt: np.ndarray  # (N, rows, 5) int32 row reached by executing the action, UNKNOWN, TERMINAL
    rew: np.ndarray  # (N, rows, 5) float32 its reward
    turn: np.ndarray  # (N, rows) int8 the node's turn (0-based robot to move)
    flags: np.ndarray  # (N, rows) int8 the mover's obstacle flags in the node's state
    tip: np.ndarray  # (N, rows) int32 the tip's cell index in the node's state
    tip_next: np.ndarray  # (N, rows) int32 next row with the same tip cell (−1 none)
    safe: np.ndarray  # (N, rows) int8 A^e at the robot's last visit of its own node
    tries: np.ndarray  # (N, rows, 5) int32 own commanded tries of the action
    last: np.ndarray  # (N, rows) int8 the action last seen executed at the node (−1 none)
    pred_head: np.ndarray  # (N, rows) int32 first edge into the row (−1 none)
    edge_row: np.ndarray  # (N, edges) int32 the predecessor row of an edge
    edge_next: np.ndarray  # (N, edges) int32 next edge into the same row
    edge_count: np.ndarray  # (N,) int64 edges used
    heap_row: np.ndarray  # (N, rows) int32 priority queue of rows (binary max-heap)
    heap_pri: np.ndarray  # (N, rows) float64
    heap_size: np.ndarray  # (N,) int64
    heap_pos: np.ndarray  # (N, rows) int32 a row's place in the heap (−1 when absent)
    tip_count: np.ndarray  # (N, cells) int32 each robot's count of tip cells seen
    tip_head: np.ndarray  # (N, cells) int32 first row with that tip cell (−1 none)
    slips: np.ndarray  # (N, 2) int64 own moves, own moves executed other than commanded
    own_exec: np.ndarray  # (N, 5, 5) int64 own moves commanded c and executed b
    veto_fails: np.ndarray  # (N, keys, 5) int32
    veto_tries: np.ndarray  # (N, keys, 5) int32
    veto_base: np.ndarray  # (modules,) int64
    veto_noisy: np.ndarray  # (N,) bool the robot has seen its own action slip
    tip_seen: np.ndarray  # (2w+1, 2h+1) bool
    counters: np.ndarray  # (N_COUNTERS,) int64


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


# --------------------------------------------------------------------------- values and backups


@njit(cache=True, inline="always")
def slip_estimate(a, i) -> float:
    """p̂: how often an executed action is a uniformly random one, from the robot's own moves."""
    moves = a.slips[i, 0]
    if moves == 0:
        return 0.0
    return min(1.0, 1.25 * a.slips[i, 1] / moves)


@njit(cache=True, inline="always")
def untried_value(a, i, row, b, optimism, lay) -> float:
    """Q^x of an action robot i never executed at its own node: U times the novelty of the tip
    cell it should lead to — for the tip robot, its cell moved by the displacement its own moves
    with that command showed most often (the current cell while it never commanded it); for the
    other robots, the current tip cell."""
    cell = a.tip[i, row]
    if i == lay.n_robots - 1:
        seen = a.own_exec[i, b]
        if seen.max() > 0:
            d = np.argmax(seen)
            height = 2 * lay.half_height + 1
            x = cell // height - lay.half_width + ACTION_DELTAS[d, 0]
            y = cell % height - lay.half_height + ACTION_DELTAS[d, 1]
            if abs(x) > lay.half_width or abs(y) > lay.half_height:
                return optimism  # a cell never seen: full novelty
            cell = (x + lay.half_width) * height + y + lay.half_height
    return optimism / max(a.tip_count[i, cell], 1)


@njit(cache=True)
def node_values(a, i, row, turn, optimism, p_slip, lay):
    """(V^e, V^x) of robot i's row for the node at ``turn`` (see the module docstring)."""
    own = turn == i
    mask = a.safe[i, row] if own else ALL_ACTIONS
    best_e, best_x = -np.inf, -np.inf
    sum_e, sum_x = 0.0, 0.0
    for b in range(N_ACTIONS):
        known = a.nxt[i, row, b] != UNKNOWN
        e = a.q[i, row, b] if known else 0.0
        x = a.qx[i, row, b] if known else (untried_value(a, i, row, b, optimism, lay) * own)
        sum_e += e
        sum_x += x
        if mask >> b & 1 and (known or own):
            best_e = max(best_e, e)
            best_x = max(best_x, x)
    if not own:  # a teammate explores on its own values: expect what it did there last
        last = a.last[i, row]
        best_x = a.qx[i, row, last] if last >= 0 else 0.0
    if best_e == -np.inf:  # a teammate's node with nothing seen executed yet
        best_e = 0.0
    mean = p_slip / N_ACTIONS
    return (1.0 - p_slip) * best_e + mean * sum_e, (1.0 - p_slip) * best_x + mean * sum_x


@njit(cache=True, inline="always")
def novelty_of(a, i, row) -> float:
    """1 / n(tip cell of the row's state), n the robot's own count of that cell."""
    return 1.0 / max(a.tip_count[i, a.tip[i, row]], 1)


@njit(cache=True)
def backup(a, i, row, b, p, p_slip, lay):
    """Q^e and Q^x of executing b at robot i's row, from the entry and its successor's values."""
    nxt = a.nxt[i, row, b]
    if nxt == UNKNOWN:
        return
    if nxt == TERMINAL:
        a.q[i, row, b] = a.rew[i, row, b]
        a.qx[i, row, b] = 0.0
        return
    ve, vx = node_values(a, i, nxt, a.turn[i, nxt], p.optimism, p_slip, lay)
    a.q[i, row, b] = a.rew[i, row, b] + p.plan_gamma * ve
    a.qx[i, row, b] = p.plan_gamma * (novelty_of(a, i, nxt) + vx)


@njit(cache=True, inline="always")
def row_value(a, i, row, p, beta, p_slip, lay) -> float:
    """What a row's predecessors read of it: V^e + β_e V^x."""
    ve, vx = node_values(a, i, row, a.turn[i, row], p.optimism, p_slip, lay)
    return ve + beta * vx


@njit(cache=True)
def push_predecessors(a, i, row, change, p):
    """Queue every predecessor of ``row`` with priority γ_p · |change|."""
    priority = p.plan_gamma * abs(change)
    if priority <= p.threshold:
        return
    edge = a.pred_head[i, row]
    while edge >= 0:
        heap_push(a, i, a.edge_row[i, edge], priority)
        edge = a.edge_next[i, edge]


@njit(cache=True)
def refresh_row(a, i, row, p, beta, p_slip, lay):
    """Back up every known entry of a row; queue its predecessors if its value moved."""
    before = row_value(a, i, row, p, beta, p_slip, lay)
    for b in range(N_ACTIONS):
        backup(a, i, row, b, p, p_slip, lay)
    push_predecessors(a, i, row, row_value(a, i, row, p, beta, p_slip, lay) - before, p)


@njit(cache=True)
def plan(a, i, p, beta, rng, lay):
    """Spend robot i's budget of backups between its turns."""
    p_slip = slip_estimate(a, i)
    if p.plan == PLAN_PRIORITIZED:
        for _ in range(p.budget):
            row = heap_pop(a, i)
            if row < 0:
                return
            refresh_row(a, i, row, p, beta, p_slip, lay)
    elif p.plan == PLAN_DYNA:
        rows = a.size[i]
        for _ in range(p.budget if rows > 0 else 0):
            row = rng.integers(0, rows)
            backup(a, i, row, rng.integers(0, N_ACTIONS), p, p_slip, lay)


# --------------------------------------------------------------------------- observing


@njit(cache=True)
def node_row(a, i, verts, code, turn, lay, scratch):
    """Robot i's row of the node (state, turn); a new row gets the mover's flags and the tip cell."""
    n = lay.n_robots
    row, inserted = find_or_insert(a.keys, a.rowmap, a.size, i, code * n + turn)
    if inserted:
        a.turn[i, row] = turn
        if turn == i:  # the robot's own node: its flags key its vetoes
            a.flags[i, row] = obstacle_flags(verts, turn, lay, scratch, True)
        tip = verts.shape[0] - 1
        cell = (verts[tip, 0] + lay.half_width) * (2 * lay.half_height + 1) + (
            verts[tip, 1] + lay.half_height
        )
        a.tip[i, row] = cell
        a.tip_next[i, row] = a.tip_head[i, cell]
        a.tip_head[i, cell] = row
        a.safe[i, row] = ALL_ACTIONS
    return row


@njit(cache=True, inline="always")
def executed_of(verts, new, mover) -> int:
    """The action whose displacement took the mover from ``verts`` to ``new``."""
    v = mover + 1
    dx, dy = new[v, 0] - verts[v, 0], new[v, 1] - verts[v, 1]
    for b in range(N_ACTIONS):
        if ACTION_DELTAS[b, 0] == dx and ACTION_DELTAS[b, 1] == dy:
            return b
    return N_ACTIONS - 1


@njit(cache=True)
def observe_move(a, i, row, b, nxt_row, reward, p, beta, lay):
    """Robot i saw executing b at ``row`` lead to ``nxt_row`` (or TERMINAL) with ``reward``."""
    p_slip = slip_estimate(a, i)
    a.last[i, row] = b
    if a.nxt[i, row, b] == UNKNOWN:
        a.nxt[i, row, b] = nxt_row
        a.rew[i, row, b] = reward
        if nxt_row >= 0:  # a new way into nxt_row: remember the predecessor for the sweeps
            edge = a.edge_count[i]
            a.edge_count[i] = edge + 1
            a.edge_row[i, edge] = row
            a.edge_next[i, edge] = a.pred_head[i, nxt_row]
            a.pred_head[i, nxt_row] = edge
    before = row_value(a, i, row, p, beta, p_slip, lay)
    backup(a, i, row, b, p, p_slip, lay)
    push_predecessors(a, i, row, row_value(a, i, row, p, beta, p_slip, lay) - before, p)


@njit(cache=True, inline="always")
def _queue_cell(a, i, cell, change, p):
    """Queue the predecessors of every row of robot i whose tip is on ``cell``."""
    row = a.tip_head[i, cell]
    while row >= 0:
        push_predecessors(a, i, row, change, p)
        row = a.tip_next[i, row]


@njit(cache=True)
def count_tip(a, verts, lay, p):
    """Every robot counts the tip cell of a state it saw. When a cell's count doubles, its
    novelty 1/n has halved: the predecessors of the rows on that cell and on its four
    neighbours (whose untried tip moves aim at it) are queued by the size of the drop, so that
    no value keeps an outdated bonus."""
    tip = verts.shape[0] - 1
    x, y = verts[tip, 0], verts[tip, 1]
    height = 2 * lay.half_height + 1
    cell = (x + lay.half_width) * height + y + lay.half_height
    for i in range(a.tip_count.shape[0]):
        count = a.tip_count[i, cell] + 1
        a.tip_count[i, cell] = count
        if count >= 2 and count & (count - 1) == 0 and p.novelty > 0.0:
            change = p.novelty / count
            _queue_cell(a, i, cell, change, p)
            for d in range(N_ACTIONS - 1):
                nx, ny = x - ACTION_DELTAS[d, 0], y - ACTION_DELTAS[d, 1]
                if abs(nx) <= lay.half_width and abs(ny) <= lay.half_height:
                    _queue_cell(
                        a,
                        i,
                        (nx + lay.half_width) * height + ny + lay.half_height,
                        change * p.optimism,
                        p,
                    )


# --------------------------------------------------------------------------- acting


@njit(cache=True, inline="always")
def _directed_value(a, i, row, b, beta, optimism, lay) -> float:
    if a.nxt[i, row, b] == UNKNOWN:
        return beta * untried_value(a, i, row, b, optimism, lay)
    return a.q[i, row, b] + beta * a.qx[i, row, b]


@njit(cache=True)
def directed_action(a, i, row, allowed, beta, optimism, rng, lay) -> int:
    """argmax over allowed actions of Q^e + β_e Q^x (never executed: 0 + β_e · its untried
    value), ties at random; once exploration is over (β_e = 0), the argmax of Q^e."""
    best, count = -np.inf, 0
    for b in range(N_ACTIONS):
        if allowed >> b & 1:
            v = _directed_value(a, i, row, b, beta, optimism, lay)
            if v > best:
                best, count = v, 1
            elif v == best:
                count += 1
    pick = rng.integers(0, count)
    for b in range(N_ACTIONS):
        if allowed >> b & 1 and _directed_value(a, i, row, b, beta, optimism, lay) == best:
            if pick == 0:
                return b
            pick -= 1
    return N_ACTIONS - 1


# --------------------------------------------------------------------------- training


@njit(cache=True)
def train_episode(lay, disc_index, start, p, episode, rng, a, buffers):
    """One training episode of drrql-plus (see the module docstring)."""
    verts, new, scratch = buffers
    n = lay.n_robots
    explore = max(0.0, 1.0 - episode / p.explore_episodes) if p.explore_episodes > 0 else 0.0
    beta = p.novelty * explore
    temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
    copy_vertices(start, verts)
    code = encode_state(verts, lay, disc_index)
    mark_tip(verts, lay, a.tip_seen, a.counters)
    count_tip(a, verts, lay, p)
    for t in range(lay.max_cycles * n):
        mover = t % n
        row = node_row(a, mover, verts, code, mover, lay, scratch)
        allowed = safe_actions(
            a.veto_fails, a.veto_tries, a.veto_base, a.veto_noisy, p, verts, mover,
            a.flags[mover, row], lay, disc_index,
        )  # fmt: skip
        a.safe[mover, row] = allowed
        plan(a, mover, p, beta, rng, lay)  # between its turns: just before acting
        if p.exploration == DIRECTED:
            action = directed_action(a, mover, row, allowed, beta, p.optimism, rng, lay)
        else:
            action = select(
                a.q[mover, row], allowed, p.exploration, temperature, rng, p.lowest_ties
            )
        a.tries[mover, row, action] += 1
        commanded = action
        action = slip_action(commanded, lay, rng)
        outcome, bits = valid_local_move_into(verts, mover, action, lay, new)
        reward = reward_of(outcome, bits, lay)
        a.counters[LOCAL_MOVES] += 1
        executed = executed_of(verts, new, mover)
        a.own_exec[mover, commanded, executed] += 1
        a.slips[mover, 0] += 1
        if executed != commanded:
            a.slips[mover, 1] += 1
            a.veto_noisy[mover] = True
        if p.vetoes:
            record(
                a.veto_fails, a.veto_tries, a.veto_base, mover, verts, a.flags[mover, row], lay,
                disc_index, commanded, bits,
            )  # fmt: skip
        next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
        for i in range(n):  # every robot sees the move
            seen = row if i == mover else node_row(a, i, verts, code, mover, lay, scratch)
            nxt_row = (
                TERMINAL
                if outcome != OK
                else node_row(a, i, new, next_code, (mover + 1) % n, lay, scratch)
            )
            observe_move(a, i, seen, executed, nxt_row, reward, p, beta, lay)
        if outcome != OK:
            if outcome == GOAL:
                a.counters[TRAIN_GOALS] += 1
                if a.counters[FIRST_TRAIN_GOAL] < 0:
                    a.counters[FIRST_TRAIN_GOAL] = episode
                mark_tip(new, lay, a.tip_seen, a.counters)
            return
        copy_vertices(new, verts)
        code = next_code
        mark_tip(verts, lay, a.tip_seen, a.counters)
        count_tip(a, verts, lay, p)


@njit(cache=True)
def train_episodes(lay, disc_index, start, p, first_episode, last_episode, rng, a):
    """Train episodes first_episode … last_episode − 1; returns the next episode to run (early
    when the tables may not hold another episode's rows or edges: grow and call again)."""
    headroom = lay.max_cycles * lay.n_robots + 2
    row_capacity = min(a.q.shape[1], a.keys.shape[1] // 2)
    edge_capacity = a.edge_row.shape[1]
    buffers = (np.empty_like(start), np.empty_like(start), np.empty_like(start))
    for episode in range(first_episode, last_episode):
        if a.size.max() + headroom > row_capacity or a.edge_count.max() + headroom > edge_capacity:
            return episode
        train_episode(lay, disc_index, start, p, episode, rng, a, buffers)
    return last_episode


__all__ = [
    "DIRECTED",
    "EPSILON_GREEDY",
    "PLAN_DYNA",
    "PLAN_NONE",
    "PLAN_PRIORITIZED",
    "REPLICATED",
    "SOFTMAX",
    "PlusArrays",
    "PlusParams",
    "train_episodes",
]
