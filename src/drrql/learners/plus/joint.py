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

from ...constants import N_ACTIONS
from .arrays import TERMINAL, UNKNOWN
from .kernel import NO_ROW_NODE, proven_successor
from .values import node_values


@njit(cache=True, inline="always")
def unseen_entry(a, i, row, b, lay):
    """(where, reward) of an entry robot i never saw, as :func:`.kernel.infer_entry` would fill
    it (:func:`.kernel.proven_successor`), except that a move its modules do not prove safe may
    fail (TERMINAL, the violation reward) and a proven one it cannot follow leads to nothing
    known (UNKNOWN, 0)."""
    if not (a.proven[i, row] >> b & 1):
        return TERMINAL, lay.violation_reward
    target, reward = proven_successor(a, i, row, b, lay)
    return (UNKNOWN, 0.0) if target == NO_ROW_NODE else (target, reward)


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
def lookahead_action(a, i, root, prefix, allowed, p, p_slip, lay, memo, stack, values) -> int:
    """Robot i's command at its turn-0 ``root``: its digit of the joint command of highest
    Q_J (``p.joint_lookahead`` steps ahead) among those that start with the commands its
    predecessors chose (``prefix[:i]``) and give it an ``allowed`` action; ties to the lowest
    joint index. ``values`` (5^N) is left holding Q_J(root, ·).

    Depth first on ``stack`` ((2, 1 + (d − 1) · 5^N): rows and levels, the root at the bottom):
    a node's W needs V_{level−1} of every node its chains end on, so a node whose ends are not
    all memoized pushes them and waits; once they are, its W is summed, mixed over the slips,
    and memoized as V_level = max_c Q_J (the root keeps its Q_J instead)."""
    n = lay.n_robots
    top = 0
    stack[0, 0], stack[1, 0] = root, p.joint_lookahead
    while top >= 0:
        row, level = stack[0, top], stack[1, top]
        if top > 0 and not np.isnan(memo[level - 1, row]):
            top -= 1
            continue
        pending = False
        for idx in range(values.shape[0]):  # the chain of each executed joint action
            node, ret, disc, rest = row, 0.0, 1.0, idx
            for _ in range(n):
                b = rest % N_ACTIONS
                rest //= N_ACTIONS
                nxt, reward = np.int64(a.nxt[i, node, b]), np.float64(a.rew[i, node, b])
                if nxt == UNKNOWN:
                    nxt, reward = unseen_entry(a, i, node, b, lay)
                ret += disc * reward
                node = nxt
                if node < 0:  # terminal, or nothing known beyond (worth 0, as Q^e counts it)
                    break
                disc *= p.plan_gamma
            if node >= 0:  # γ_p^N V_{level−1} of the turn-0 node it ends on
                if level == 1:
                    ret += disc * node_values(a, i, node, p, p_slip, lay)[0]
                elif np.isnan(memo[level - 2, node]):
                    top += 1
                    stack[0, top], stack[1, top] = node, level - 1
                    pending = True
                else:
                    ret += disc * memo[level - 2, node]
            values[idx] = ret
        if pending:
            continue
        slip_mix(values, n, p_slip)
        if top > 0:
            memo[level - 1, row] = values.max()
        top -= 1
    low = 0
    scale = 1
    for k in range(i):
        low += prefix[k] * scale
        scale *= N_ACTIONS
    best, most = -1, -np.inf
    for c in range(low, values.shape[0], scale):  # every command with that prefix
        if allowed >> ((c // scale) % N_ACTIONS) & 1 and values[c] > most:
            best, most = c, values[c]
    return (best // scale) % N_ACTIONS


def lookahead_buffers(n_robots: int, depth: int, rows: int) -> tuple[np.ndarray, ...]:
    """(memo, stack, values) for :func:`lookahead_action`: each robot's memo of V_1 … V_depth−1
    over ``rows`` rows (NaN: not yet), the depth-first stack and a 5^N value buffer."""
    memo = np.full((n_robots, max(depth, 1), rows), np.nan)
    stack = np.empty((2, 1 + max(depth - 1, 0) * N_ACTIONS**n_robots), dtype=np.int64)
    return memo, stack, np.empty(N_ACTIONS**n_robots)
