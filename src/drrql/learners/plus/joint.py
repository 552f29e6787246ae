"""drrql-plus's joint lookahead for the composed policy under noise (docs/spec.md §6.4).

A joint step commits all N commands before any slip is seen; the round-robin values Q^e price
each robot's own slip but let the robots after it answer that slip, which a joint step does
not. So once a robot has seen its own action slip, it values each joint command c at the
step's start node s over its own model of the round-robin game:

    Q_J(s, c) = Σ_b Π_k P(b_k | c_k) W(s, b),   P(b | c) = (1 − p̂)[b = c] + p̂/5,
    W(s, b)   = the return of the chain of N local moves b_1 … b_N in the model
                + γ_p^N V_d−1(s′) at the turn-0 node s′ where the chain ends,
    V_d(s)    = max_c Q_J(s, c) looking d joint steps ahead,  V_0 = V^e.

A chain step through an entry never seen is inferred as the robot's own inference would fill it
(:func:`unseen_entry`); where nothing is known beyond, the chain ends with 0 there, as Q^e
counts a proven move to a node of unknown value. The
values V_d of the nodes one to d − 1 steps on are memoized per robot for as long as its model
does not change (no training in between); the memo is filled depth first with an explicit
stack, as numba caches no mutually recursive functions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import ACTION_DELTAS, N_ACTIONS, NONE
from ...tables import find_row
from .arrays import TERMINAL, UNKNOWN
from .kernel import displaced_code
from .values import cell_xy, node_values


@njit(cache=True, inline="always")
def unseen_entry(a, i, row, b, lay):
    """(where, reward) of an entry robot i never saw, as :func:`.kernel.infer_entry` would fill
    it: a move its modules do not prove safe may fail (TERMINAL, the violation reward); a proven
    tip move onto the goal cell it saw ends there (TERMINAL, R_goal); a proven move to a node it
    has a row for leads there; else nothing is known (UNKNOWN, 0)."""
    if not (a.proven[i, row] >> b & 1):
        return TERMINAL, lay.violation_reward
    n = lay.n_robots
    turn = a.turn[i, row]
    goal = a.goal_cell[i]
    if goal >= 0 and turn == n - 1 and b != NONE:
        x, y = cell_xy(a.tip[i, row], lay)
        x += ACTION_DELTAS[b, 0]
        y += ACTION_DELTAS[b, 1]
        if (x + lay.half_width) * (2 * lay.half_height + 1) + y + lay.half_height == goal:
            return TERMINAL, lay.goal_reward
    code = displaced_code(a, a.code[i, row], turn, b)
    if code < 0:
        return UNKNOWN, 0.0
    nxt = find_row(a.keys, a.rowmap, i, code * n + (turn + 1) % n)
    return (nxt, 0.0) if nxt >= 0 else (UNKNOWN, 0.0)


@njit(cache=True, inline="always")
def chain_end(a, i, row, idx, n, gamma, lay):
    """Executed joint action ``idx`` (digit k: robot k's action) from robot i's turn-0 ``row``
    through its model: (the turn-0 row where the chain ends, −1 when it ended on a terminal or
    unknown entry; the chain's return; γ_p^N when it ran to the end)."""
    ret, disc = 0.0, 1.0
    for _ in range(n):
        b = idx % N_ACTIONS
        idx //= N_ACTIONS
        nxt, reward = np.int64(a.nxt[i, row, b]), np.float64(a.rew[i, row, b])
        if nxt == UNKNOWN:
            nxt, reward = unseen_entry(a, i, row, b, lay)
        ret += disc * reward
        if nxt < 0:  # terminal, or nothing known beyond (worth 0, as Q^e counts it)
            return -1, ret, disc
        row = nxt
        disc *= gamma
    return row, ret, disc


@njit(cache=True)
def slip_mix(values, n, p_slip):
    """W(b) → Q_J(c) in place: the slip model's expectation applied along each robot's digit."""
    stride = 1
    for _ in range(n):
        for base in range(values.shape[0]):
            if (base // stride) % N_ACTIONS != 0:
                continue
            total = 0.0
            for b in range(N_ACTIONS):
                total += values[base + b * stride]
            for b in range(N_ACTIONS):
                k = base + b * stride
                values[k] = (1.0 - p_slip) * values[k] + p_slip / N_ACTIONS * total
        stride *= N_ACTIONS


@njit(cache=True)
def command_values(a, i, row, level, p, p_slip, lay, memo, values):
    """Q_J(row, c) for every joint command c into ``values`` (5^N), looking ``level`` joint
    steps ahead; the nodes one step on must hold their V_{level−1} in ``memo``."""
    n = lay.n_robots
    for idx in range(values.shape[0]):
        end, ret, disc = chain_end(a, i, row, idx, n, p.plan_gamma, lay)
        if end >= 0:
            if level == 1:
                ret += disc * node_values(a, i, end, p, p_slip, lay)[0]
            else:
                ret += disc * memo[level - 2, end]
        values[idx] = ret
    slip_mix(values, n, p_slip)


@njit(cache=True)
def memoize(a, i, root, level, p, p_slip, lay, memo, stack, values):
    """memo[level − 1, root] = V_level(root), each node it needs memoized first (depth first on
    ``stack``, (2, 1 + (level − 1) · 5^N) rows and levels)."""
    n = lay.n_robots
    top = 0
    stack[0, 0], stack[1, 0] = root, level
    while top >= 0:
        row, lv = stack[0, top], stack[1, top]
        if not np.isnan(memo[lv - 1, row]):
            top -= 1
            continue
        pending = False
        if lv > 1:
            for idx in range(values.shape[0]):
                end = chain_end(a, i, row, idx, n, p.plan_gamma, lay)[0]
                if end >= 0 and np.isnan(memo[lv - 2, end]):
                    top += 1
                    stack[0, top], stack[1, top] = end, lv - 1
                    pending = True
        if pending:
            continue
        command_values(a, i, row, lv, p, p_slip, lay, memo, values)
        memo[lv - 1, row] = values.max()
        top -= 1


@njit(cache=True)
def lookahead_action(a, i, root, prefix, allowed, p, p_slip, lay, memo, stack, values) -> int:
    """Robot i's command at its turn-0 ``root``: its digit of the joint command of highest
    Q_J (``p.joint_lookahead`` steps ahead) among those that start with the commands its
    predecessors chose (``prefix[:i]``) and give it an ``allowed`` action; ties to the lowest
    joint index."""
    depth = p.joint_lookahead
    if depth > 1:
        memoize(a, i, root, depth, p, p_slip, lay, memo, stack, values)
    command_values(a, i, root, depth, p, p_slip, lay, memo, values)
    low = 0
    scale = 1
    for k in range(i):
        low += prefix[k] * scale
        scale *= N_ACTIONS
    best, top = -1, -np.inf
    for c in range(low, values.shape[0], scale):  # every command with that prefix
        if allowed >> ((c // scale) % N_ACTIONS) & 1 and values[c] > top:
            best, top = c, values[c]
    return (best // scale) % N_ACTIONS


def lookahead_buffers(n_robots: int, depth: int, rows: int) -> tuple[np.ndarray, ...]:
    """(memo, stack, values) for :func:`lookahead_action`: each robot's memo of V_1 … V_depth
    over ``rows`` rows (NaN: not yet), the depth-first stack and a 5^N value buffer."""
    memo = np.full((n_robots, max(depth, 1), rows), np.nan)
    stack = np.empty((2, 1 + max(depth - 1, 0) * N_ACTIONS**n_robots), dtype=np.int64)
    return memo, stack, np.empty(N_ACTIONS**n_robots)
