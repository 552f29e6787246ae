"""drrql-plus's greedy policies (docs/spec.md §6): the round-robin one and the composed joint
policy (Eq. 15 with the learned executed-action model, :func:`predict_executed`; under noise the
joint planner of :mod:`.joint_plan`). At a node a
robot has no row for, each move its vetoes prove safe is valued by where it leads
(:func:`unseen_node_values`) instead of 0 for every action.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import N_ACTIONS, NONE, OK
from ...explore import LOWEST_TIES, greedy
from ...rules import (
    copy_vertices,
    decode_state_into,
    encode_state,
    joint_move_into,
    local_move_into,
    reward_of,
    slip_action,
    valid_obstacle_flags,
)
from ...tables import find_row
from ...vetoes import COLLISION_MODULE, allowed_actions, key_allowed
from ..round_robin.compose import add_entry
from ..round_robin.kernel import UTS_CODE
from .arrays import ALL_ACTIONS, TERMINAL, UNKNOWN
from .joint_plan import planned_action
from .kernel import displaced_code, proof_counts, proven_moves
from .values import cell_index, node_values, slip_estimate, task_value, tip_reaches_goal


@njit(cache=True)
def predict_executed(
    arrays, p, owner, row, safe, action, code, prob, is_terminal, codes, probs, terminal, m
):
    """drrql-plus's prediction for the composition (Eq. 15): commanding ``action`` at robot
    ``owner``'s node (its row, −1 when it has none; ``safe`` its safe set there) executes each b
    with probability (1 − p̂)[b = action] + p̂/5, and each executed b leads where the robot saw
    it lead. An entry never seen (every entry at a node without a row) leads to a UTS when the
    safe set forbids it, else to the node its displacement gives (with ``infer_safe``; else it
    keeps the state, as the composition does for a state without a row)."""
    if not p.infer_safe and (row < 0 or arrays.nxt[owner, row, action] == UNKNOWN):
        return add_entry(codes, probs, terminal, m, code, prob, is_terminal)
    p_slip = slip_estimate(arrays, owner)
    for b in range(N_ACTIONS):
        share = prob * ((1.0 - p_slip) * (b == action) + p_slip / N_ACTIONS)
        if share == 0.0:
            continue
        nxt = arrays.nxt[owner, row, b] if row >= 0 else UNKNOWN
        if nxt == UNKNOWN:
            moved = code
            if p.infer_safe:
                if not (safe >> b & 1):
                    m = add_entry(codes, probs, terminal, m, UTS_CODE, share, True)
                    continue
                moved = displaced_code(arrays, code, owner, b)
            if moved < 0:
                m = add_entry(codes, probs, terminal, m, UTS_CODE, share, True)
            else:
                m = add_entry(codes, probs, terminal, m, moved, share, False)
        elif nxt == TERMINAL:
            m = add_entry(codes, probs, terminal, m, UTS_CODE, share, True)
        else:
            m = add_entry(codes, probs, terminal, m, arrays.code[owner, nxt], share, False)
    return m


# --------------------------------------------------------------------------- greedy policies


@njit(cache=True, inline="always")
def own_flags(verts, i, lay, scratch) -> int:
    """Robot i's obstacle flags in ``verts`` as its greedy choices read them: at a real state its
    sensor's; at a state Eq. 15 predicts, the function of that state that D-RR-QL's composition
    reads too (docs/spec.md §2.5). (In training, and of a teammate, flags are known only where
    sensed: :func:`.kernel.known_flags`.)"""
    return valid_obstacle_flags(verts, i, lay, scratch)


@njit(cache=True)
def unseen_node_values(a, i, verts, code, p, lay, disc_index, scratch, values) -> int:
    """Robot i's greedy values at its own node (``code``, turn i) that it has no row for: the
    safe set from its vetoes and its obstacle flags there (:func:`own_flags`), and for each action
    its modules
    prove safe (``infer_safe``) the value of where its displacement leads — R_goal onto the goal
    cell it saw, γ_p · V^e of a node it has a row for, else 0 — and for an action they do not
    prove safe the violation reward, as :func:`.kernel.task_value` (``greedy_unseen``; else 0
    throughout). Returns the safe set; ``values`` (5,) is filled."""
    n = lay.n_robots
    flags = own_flags(verts, i, lay, scratch)
    allowed = ALL_ACTIONS
    if p.vetoes:
        allowed = allowed_actions(
            a.veto_fails, a.veto_tries, a.veto_base, i, verts, flags, lay, disc_index,
            p.veto_threshold, p.veto_z, a.veto_noisy[i],
        )  # fmt: skip
    values[:] = 0.0
    if not p.greedy_unseen:
        return allowed
    proof_fails, proof_tries = proof_counts(a, i, i, p)
    proven = proven_moves(proof_fails, proof_tries, a.veto_base, i, verts, flags, lay, disc_index)
    p_slip = slip_estimate(a, i)
    tip = cell_index(verts[n, 0], verts[n, 1], lay)
    for b in range(N_ACTIONS):
        if not (allowed >> b & 1):
            continue
        if not (proven >> b & 1):
            values[b] = lay.violation_reward  # it may fail (kernel.task_value)
            continue
        if tip_reaches_goal(a, i, tip, i, b, lay):
            values[b] = lay.goal_reward
            continue
        moved = displaced_code(a, code, i, b)
        if moved < 0:
            continue
        row = find_row(a.keys, a.rowmap, i, moved * n + (i + 1) % n)
        if row >= 0:
            values[b] = p.plan_gamma * node_values(a, i, row, p, p_slip, lay)[0]
    return allowed


@njit(cache=True)
def greedy_plus(a, p, verts, code, i, lay, disc_index, scratch, values, rng) -> int:
    """Robot i's greedy action at its own node: the argmax of Q^e over its safe actions, ties to
    the lowest (:func:`unseen_node_values` at a node it has no row for)."""
    row = find_row(a.keys, a.rowmap, i, code * lay.n_robots + i)
    if row < 0:
        allowed = unseen_node_values(a, i, verts, code, p, lay, disc_index, scratch, values)
        return greedy(values, allowed, rng, LOWEST_TIES)
    allowed = ALL_ACTIONS
    if p.vetoes:
        allowed = allowed_actions(
            a.veto_fails, a.veto_tries, a.veto_base, i, verts, own_flags(verts, i, lay, scratch),
            lay, disc_index, p.veto_threshold, p.veto_z, a.veto_noisy[i],
        )  # fmt: skip
    for b in range(N_ACTIONS):
        values[b] = task_value(a, i, row, b, lay)
    return greedy(values, allowed, rng, LOWEST_TIES)


@njit(cache=True)
def evaluate_round_robin_plus(lay, disc_index, start, p, max_cycles, rng, a):
    """One greedy round-robin episode without learning: (return on the local clock, outcome,
    moves), as the D-RR-QL family's evaluation but with :func:`greedy_plus`."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    scratch = np.empty_like(start)
    values = np.zeros(N_ACTIONS)
    code = encode_state(verts, lay, disc_index)
    ret, discount, outcome, moves = 0.0, 1.0, OK, 0
    for t in range(max_cycles * n):
        i = t % n
        action = greedy_plus(a, p, verts, code, i, lay, disc_index, scratch, values, rng)
        executed = slip_action(action, lay, rng)
        outcome, bits = local_move_into(verts, i, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.gamma
        moves += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
        code = encode_state(verts, lay, disc_index)
    return ret, outcome, moves


@njit(cache=True)
def compose_robot_plus(
    lay, disc, disc_index, p, i, a, start, code0, prefix, message, m, out, rows, safe, verts,
    scratch, plan,
):  # fmt: skip
    """Robot i's part of the composed joint action (Eq. 15, as :mod:`..round_robin.compose`)
    with drrql-plus's prediction (:func:`predict_executed`) and, at a predicted state robot i has
    no row for, :func:`unseen_node_values`. ``message`` (codes, probs, terminal; its first ``m``
    entries) holds the states its predecessors' actions may lead to from ``start``; returns
    (its action, the size of the message it sends on, written into ``out``).

    Under noise the predicted states are many: robot i chooses among the actions safe in the
    likeliest one, by the expected value over all of them, an action its vetoes forbid in a
    state counting the violation reward there (demanding it be safe in every state a slip
    might have led to leaves only ``none``). Ties go to the lowest action, except that robot i
    waits when ``none`` ties at a value ≤ 0: no route to the goal is known through any of the
    tied moves, and a blind joint step can start a cycle. With ``simultaneous_safe``, robot i waits
    (``none``) when its composed action fails its collision module in ``start``: the robots
    move at once, so the ones composed before it may not have left their cells yet.

    With ``joint_trials`` > 0, once robot i has seen its own action slip and the goal, it
    chooses instead by its joint planner (:mod:`.joint_plan`, ``plan``) among the same actions
    (safe in the likeliest state, and at the start with ``simultaneous_safe``), given its
    predecessors' commands (``prefix``), at the step's state ``code0``. Either way the message
    it sends on predicts its action."""
    codes, probs, terminal = message
    codes2, probs2, terminal2 = out
    n = lay.n_robots
    values = np.zeros(N_ACTIONS)
    seen = np.zeros(N_ACTIONS)
    allowed, likeliest = ALL_ACTIONS, 0.0
    live = 0
    for j in range(m):
        rows[j] = -1
        if terminal[j]:
            continue
        live += 1
        decode_state_into(codes[j], lay, disc, verts)
        row = find_row(a.keys, a.rowmap, i, codes[j] * n + i)
        rows[j] = row
        if row >= 0:
            safe[j] = ALL_ACTIONS
            if p.vetoes:
                safe[j] = allowed_actions(
                    a.veto_fails, a.veto_tries, a.veto_base, i, verts,
                    own_flags(verts, i, lay, scratch), lay, disc_index, p.veto_threshold, p.veto_z,
                    a.veto_noisy[i],
                )  # fmt: skip
            for b in range(N_ACTIONS):
                seen[b] = task_value(a, i, row, b, lay)
        else:
            safe[j] = unseen_node_values(a, i, verts, codes[j], p, lay, disc_index, scratch, seen)
        for b in range(N_ACTIONS):  # where the vetoes say b fails, it earns the violation
            values[b] += probs[j] * (seen[b] if safe[j] >> b & 1 else lay.violation_reward)
        if probs[j] > likeliest:  # choose among the actions safe in the likeliest state
            allowed, likeliest = safe[j], probs[j]
    start_safe = ALL_ACTIONS
    if p.vetoes and p.simultaneous_safe:  # wait while the move is unsafe at the start
        key = a.veto_base[COLLISION_MODULE] + valid_obstacle_flags(start, i, lay, scratch)
        start_safe = key_allowed(
            a.veto_fails, a.veto_tries, i, key, p.veto_threshold, p.veto_z, a.veto_noisy[i]
        )
    best = np.int64(-1)  # not the literal: one specialization of the callees
    p_slip = slip_estimate(a, i)
    # the planner's safety proofs are the veto modules' and need every mover's flags: without
    # vetoes, or with flags known only where sensed (a teammate's unseen moves would all count as
    # violations to it), Eq. 15 alone
    if (
        live > 0
        and p.vetoes
        and not p.sensed_flags
        and p.joint_trials > 0
        and p_slip > 0.0
        and a.goal_cell[i] >= 0
    ):
        best = planned_action(a, plan, i, code0, prefix, allowed & start_safe, p, p_slip, lay)
    if best < 0:
        best = NONE
        if live > 0:
            top = -np.inf
            for b in range(N_ACTIONS):
                if allowed >> b & 1 and values[b] > top:
                    top, best = values[b], b
            if top <= 0.0 and allowed >> NONE & 1 and values[NONE] == top:
                best = NONE  # no route to the goal known: a blind move is not worth a joint step
            if not (start_safe >> best & 1):
                best = NONE
    m2 = np.int64(0)
    for j in range(m):
        if terminal[j]:
            m2 = add_entry(codes2, probs2, terminal2, m2, codes[j], probs[j], True)
        else:
            m2 = predict_executed(
                a, p, i, rows[j], safe[j], best, codes[j], probs[j], False, codes2, probs2,
                terminal2, m2,
            )  # fmt: skip
    return best, m2


@njit(cache=True)
def composed_actions_plus(lay, disc, disc_index, p, code0, a, actions, buffers, plan):
    """The composed joint action at ``code0``: :func:`compose_robot_plus` for each robot in
    turn, each on the message of the one before (``plan``: the robots' joint planners)."""
    codes, probs, terminal, codes2, probs2, terminal2, rows, verts, scratch = buffers
    codes[0], probs[0], terminal[0] = code0, 1.0, False
    m = np.int64(1)
    start = np.empty_like(verts)
    decode_state_into(code0, lay, disc, start)
    safe = np.empty(rows.shape[0], dtype=np.int64)  # robot i's safe set at each predicted state
    message, out = (codes, probs, terminal), (codes2, probs2, terminal2)
    for i in range(lay.n_robots):
        actions[i], m2 = compose_robot_plus(
            lay, disc, disc_index, p, i, a, start, code0, actions, message, m, out, rows, safe,
            verts, scratch, plan,
        )  # fmt: skip
        for j in range(m2):
            codes[j], probs[j], terminal[j] = codes2[j], probs2[j], terminal2[j]
        m = m2


@njit(cache=True)
def evaluate_composed_plus(lay, disc, disc_index, start, p, max_steps, rng, a, buffers, plan):
    """One episode of the composed joint policy (:func:`composed_actions_plus`): (return
    Σ γ^{N·j} r_j, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    gamma_n = p.gamma**n
    ret, discount, outcome, steps = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        code = encode_state(verts, lay, disc_index)
        composed_actions_plus(lay, disc, disc_index, p, code, a, actions, buffers, plan)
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
