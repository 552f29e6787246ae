"""Joint-policy composition from D-RR-QL tables by greedy message passing (paper Eq. 14–15;
docs/spec.md §2.5).

Robot δ(1) picks a_1 = argmax_{a∈A^e} Q_1(s_0, a) and sends the predicted next states with their
probabilities under its learned model P̂_1(s_0, a_1, ·) to δ(2), which picks
a_2 = argmax_a Σ_j P̂(s_1^j) (R̂(s_1^j) + γ² Q_2(s_1^j, a)), and so on; then all N actions are
executed at once with the joint rule set. R̂ and γ^i are constant in a and drop out of each
argmax; R̂ marks the goal states (positive reward), which are terminal.

Choices where the paper is brief [ours, documented]:
- a message entry whose (state, chosen action) has no transition in the model is passed on
  unchanged (paper: "leaving unaltered the entries … for which no transition probability is
  available"); so is a terminal entry (goal or UTS), and a robot whose message holds only
  terminal entries does ``none``;
- the safe set A^e of a robot is the intersection of its safe sets over the non-terminal entries;
- an unvisited state has Q = 0; ties go to the lowest action (evaluations are deterministic).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import N_ACTIONS, NONE, OK
from ...rules import (
    copy_vertices,
    decode_state_into,
    encode_state,
    joint_move_into,
    obstacle_flags,
    reward_of,
    slip_action,
)
from ...tables import find_row
from .kernel import UTS_CODE, key_of, owner_of, safe_actions

MAX_MESSAGE = 1 << 15


@njit(cache=True, inline="always")
def add_entry(codes, probs, terminal, m, code, prob, is_terminal):
    """Add probability mass to ``code`` in the message (merging duplicates); returns the new size."""
    for j in range(m):
        if codes[j] == code:
            probs[j] += prob
            return m
    if m == codes.shape[0]:
        return m  # full (more than MAX_MESSAGE distinct predictions): the mass is dropped
    codes[m] = code
    probs[m] = prob
    terminal[m] = is_terminal
    return m + 1


@njit(cache=True, inline="always")
def predict_counted(
    arrays, p, owner, row, action, code, prob, is_terminal, codes, probs, terminal, m
):
    """The D-RR-QL family's prediction: robot ``owner``'s counted one-move model of (row,
    action) spreads the entry's mass over the next states seen; returns the message's size."""
    model_next, model_count = arrays.model_next, arrays.model_count
    total = 0
    if row >= 0:
        for k in range(model_next.shape[3]):
            total += model_count[owner, row, action, k]
    if total == 0:
        return add_entry(codes, probs, terminal, m, code, prob, is_terminal)
    for k in range(model_next.shape[3]):
        c = model_next[owner, row, action, k]
        if c == -1:
            break
        ends = c == UTS_CODE or arrays.model_reward[owner, row, action, k] > 0.0
        share = prob * model_count[owner, row, action, k] / total
        m = add_entry(codes, probs, terminal, m, c, share, ends)
    return m


@njit(cache=True)
def compose_robot(lay, disc, disc_index, p, i, arrays, message, m, out, rows, verts, scratch):
    """Robot i's part of Eq. 15: its action maximizing Σ_j P̂(s_j) Q_i(s_j, a) over its safe
    actions in every non-terminal entry of the received ``message`` (codes, probs, terminal; its
    first ``m`` entries), and the message it sends on, predicted by its counted one-move model
    (:func:`predict_counted`) into ``out``; returns (action, size of the new message)."""
    codes, probs, terminal = message
    codes2, probs2, terminal2 = out
    n = lay.n_robots
    owner = owner_of(p.variant, i)
    allowed = (1 << N_ACTIONS) - 1
    values = np.zeros(N_ACTIONS)
    live = 0
    for j in range(m):
        rows[j] = -1
        if terminal[j]:
            continue
        live += 1
        decode_state_into(codes[j], lay, disc, verts)
        row = find_row(arrays.keys, arrays.rowmap, owner, key_of(p.variant, codes[j], i, n))
        rows[j] = row
        robot_flags = (
            arrays.flags[owner, row] if row >= 0 else obstacle_flags(verts, i, lay, scratch)
        )
        allowed &= safe_actions(
            arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts, i,
            robot_flags, lay, disc_index,
        )  # fmt: skip
        if row >= 0:
            for a in range(N_ACTIONS):
                values[a] += probs[j] * arrays.q[owner, row, a]
    best = np.int64(NONE)  # not the literal: one specialization of the callees
    if live > 0:
        top = -np.inf
        for a in range(N_ACTIONS):
            if allowed >> a & 1 and values[a] > top:
                top = values[a]
                best = a
    m2 = np.int64(0)
    for j in range(m):
        if terminal[j]:
            m2 = add_entry(codes2, probs2, terminal2, m2, codes[j], probs[j], True)
        else:
            m2 = predict_counted(
                arrays, p, owner, rows[j], best, codes[j], probs[j], False, codes2, probs2,
                terminal2, m2,
            )  # fmt: skip
    return best, m2


@njit(cache=True, inline="always")
def composed_actions(lay, disc, disc_index, p, code0, arrays, actions, buffers):
    """Fill ``actions`` (N,) with the composed joint action at state ``code0`` (Eq. 15):
    :func:`compose_robot` for each robot in turn, each on the message of the one before.
    (The model is called by name, not passed in: numba's cache cannot save a function taking a
    compiled function as an argument once its index holds two.)"""
    codes, probs, terminal, codes2, probs2, terminal2, rows, verts, scratch = buffers
    codes[0], probs[0], terminal[0] = code0, 1.0, False
    m = np.int64(1)
    message, out = (codes, probs, terminal), (codes2, probs2, terminal2)
    for i in range(lay.n_robots):
        actions[i], m2 = compose_robot(
            lay, disc, disc_index, p, i, arrays, message, m, out, rows, verts, scratch
        )
        for j in range(m2):
            codes[j], probs[j], terminal[j] = codes2[j], probs2[j], terminal2[j]
        m = m2


def message_buffers(task) -> tuple:
    """Scratch arrays for :func:`composed_actions`."""
    size = min(5**task.n_robots, MAX_MESSAGE)
    return (
        np.empty(size, dtype=np.int64),
        np.empty(size),
        np.empty(size, dtype=np.bool_),
        np.empty(size, dtype=np.int64),
        np.empty(size),
        np.empty(size, dtype=np.bool_),
        np.empty(size, dtype=np.int64),
        np.empty((task.n_robots + 1, 2), dtype=np.int64),
        np.empty((task.n_robots + 1, 2), dtype=np.int64),
    )


@njit(cache=True)
def evaluate_composed(lay, disc, disc_index, start, p, max_steps, rng, arrays, buffers):
    """One episode of the composed joint policy: (return Σ γ^{N·j} r_j, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    gamma_n = p.gamma**n
    ret = 0.0
    discount = 1.0
    outcome = OK
    steps = 0
    for _ in range(max_steps):
        code = encode_state(verts, lay, disc_index)
        composed_actions(lay, disc, disc_index, p, code, arrays, actions, buffers)
        for r in range(n):
            executed[r] = slip_action(actions[r], lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= gamma_n
        steps += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps
