"""The compiled D-RR-QL training and evaluation loops on the GEDS hose (docs/spec.md §4.8).

The bodies of :func:`drrql.learners.round_robin.kernel.train_episode` and ``evaluate_round_robin``
with two changes: a move is :func:`drrql.geds.step.geds_local_move` (the spline hose relaxes
inside it) and the obstacle flags come from :func:`drrql.geds.step.geds_flags` — the grid's flags
of the cells, cached per table row exactly as the grid kernel does, or the spline's, read at every
move (a row then keeps the flags of its first visit). Everything else — the N-step target of
Eq. 12 or the one-step variants, Safe Soft-Max, traces, the veto records, the learned model, the
authors' departures — is the grid kernel's own numba helpers, called with the learner's
:class:`~drrql.learners.round_robin.kernel.RRArrays`.

The body is a copy, not a shared function, for the grid kernel's speed: its move is inlined into
a loop compiled without reference counting, where a move passed in as a function would be an
indirect call, not inlined, at every move (not measured); the parity test runs this loop with
``physics = GRID_RULES`` (the hose untouched, the grid's rules inside the step) and checks that
every array ends exactly as the grid kernel leaves it, for each preset and variant.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..constants import GOAL, N_ACTIONS, OK
from ..explore import LOWEST_TIES, greedy, is_greedy, max_allowed, schedule, select
from ..learners.base import LOCAL_MOVES, mark_tip
from ..learners.round_robin.kernel import (
    COMMUNICATION_FREE,
    UTS_CODE,
    close_cycles_at_end,
    key_of,
    note_goal,
    open_cycle,
    owner_of,
    record_model,
    row_of,
    safe_actions,
    td_update,
)
from ..rules import copy_vertices, encode_state, obstacle_flags, slip_action
from ..tables import find_or_insert, find_row
from ..vetoes import record
from .step import GRID_FLAGS, GRID_RULES, geds_local_move, geds_reset, spline_flags


@njit(cache=True, inline="always")
def _grid_flags(w):
    return w.flag_source == GRID_FLAGS or w.physics == GRID_RULES


@njit(cache=True)
def geds_row(arrays, variant, verts, code, robot, lay, scratch, w):
    """:func:`~drrql.learners.round_robin.kernel.row_of` with the world's flags on insertion."""
    if _grid_flags(w):
        return row_of(
            arrays.keys, arrays.rowmap, arrays.size, arrays.flags, variant, verts, code, robot,
            lay, scratch,
        )  # fmt: skip
    owner = owner_of(variant, robot)
    row, inserted = find_or_insert(
        arrays.keys, arrays.rowmap, arrays.size, owner, key_of(variant, code, robot, lay.n_robots)
    )
    if inserted:
        arrays.flags[owner, row] = spline_flags(lay, w, verts, robot)
    return row


@njit(cache=True, inline="always")
def flags_now(arrays, owner, row, lay, w, verts, robot):
    """The flags the robot sees now: its row's (grid) or the spline's of the hose now."""
    if _grid_flags(w):
        return arrays.flags[owner, row]
    return spline_flags(lay, w, verts, robot)


@njit(cache=True)
def train_episode(lay, disc_index, start, p, episode, rng, arrays, pend, buffers, w):
    """One training episode of the D-RR-QL family on GEDS (the grid kernel's, module docstring)."""
    verts, new, scratch = buffers
    n = lay.n_robots
    variant = p.variant
    q = arrays.q
    trace_pair, trace_e, trace_len = arrays.trace_pair, arrays.trace_e, arrays.trace_len
    vf, vt, vb, vn = arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy
    temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
    geds_reset(w)
    copy_vertices(start, verts)
    code = encode_state(verts, lay, disc_index)
    pend.row[:] = -1
    pend.after_code[:] = -1
    trace_len[:] = 0
    mark_tip(verts, lay, arrays.tip_seen, arrays.counters)
    for t in range(lay.max_cycles * n):
        i = t % n
        owner = owner_of(variant, i)
        row = geds_row(arrays, variant, verts, code, i, lay, scratch, w)
        fl = flags_now(arrays, owner, row, lay, w, verts, i)
        allowed = safe_actions(vf, vt, vb, vn, p, verts, i, fl, lay, disc_index)
        if variant == COMMUNICATION_FREE and pend.row[i] >= 0:  # robot i's cycle closes: Eq. 12
            target = pend.ret[i] + p.bootstrap_discount * max_allowed(q[owner, row], allowed)
            td_update(
                q, owner, pend.row[i], pend.action[i], target, p, trace_pair, trace_e, trace_len
            )
        action = select(q[owner, row], allowed, p.exploration, temperature, rng, p.lowest_ties)
        if p.lam > 0.0 and p.watkins and not is_greedy(q[owner, row], allowed, action):
            trace_len[owner] = 0
        executed = slip_action(action, lay, rng)
        outcome, bits, reward = geds_local_move(lay, disc_index, w, verts, i, executed, new)
        arrays.counters[LOCAL_MOVES] += 1
        if p.vetoes:
            record(vf, vt, vb, i, verts, fl, lay, disc_index, action, bits)
        next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
        record_model(
            arrays.model_next, arrays.model_count, arrays.model_reward, owner, row, action,
            next_code, reward,
        )  # fmt: skip
        if variant == COMMUNICATION_FREE:
            open_cycle(pend, i, row, action, reward, p.gamma)
        learn = p.update_on_failure or reward >= 0.0
        if outcome != OK:
            if outcome == GOAL:
                note_goal(episode, arrays.counters)
                mark_tip(new, lay, arrays.tip_seen, arrays.counters)
                pend.after_code[i] = -1  # the mover's own move ended the episode
            if learn:
                if variant == COMMUNICATION_FREE:
                    close_cycles_at_end(
                        outcome, q, arrays.keys, arrays.rowmap, pend, p, trace_pair, trace_e,
                        trace_len,
                    )  # fmt: skip
                else:
                    td_update(q, owner, row, action, reward, p, trace_pair, trace_e, trace_len)
            return
        if variant == COMMUNICATION_FREE:
            pend.after_code[i] = next_code  # read by the goal bootstrap only
        else:  # one-step target with the next robot's max (the message, or the shared table)
            j = (t + 1) % n
            row_next = geds_row(arrays, variant, new, next_code, j, lay, scratch, w)
            o_next = owner_of(variant, j)
            fl_next = flags_now(arrays, o_next, row_next, lay, w, new, j)
            allowed_next = safe_actions(vf, vt, vb, vn, p, new, j, fl_next, lay, disc_index)
            if learn:
                target = reward + p.gamma * max_allowed(q[o_next, row_next], allowed_next)
                td_update(q, owner, row, action, target, p, trace_pair, trace_e, trace_len)
        copy_vertices(new, verts)
        code = next_code
        mark_tip(verts, lay, arrays.tip_seen, arrays.counters)
    if variant == COMMUNICATION_FREE and pend.row[0] >= 0:  # truncation: robot 1's cycle is whole
        first = np.int64(0)  # not the literal 0: no extra specialization of the helpers below
        row = geds_row(arrays, variant, verts, code, first, lay, scratch, w)
        fl = flags_now(arrays, first, row, lay, w, verts, first)
        allowed = safe_actions(vf, vt, vb, vn, p, verts, first, fl, lay, disc_index)
        target = pend.ret[first] + p.bootstrap_discount * max_allowed(q[first, row], allowed)
        td_update(
            q, first, pend.row[first], pend.action[first], target, p, trace_pair, trace_e, trace_len
        )


@njit(cache=True)
def train_episodes(lay, disc_index, start, p, first_episode, last_episode, rng, arrays, pend, w):
    """Train episodes first_episode … last_episode − 1 on GEDS; returns the next episode to run
    (early, like the grid kernel's, when the tables may not hold another episode's rows)."""
    row_capacity = min(arrays.q.shape[1], arrays.keys.shape[1] // 2)
    headroom = lay.max_cycles * lay.n_robots + 2
    buffers = (np.empty_like(start), np.empty_like(start), np.empty_like(start))
    for episode in range(first_episode, last_episode):
        if arrays.size.max() + headroom > row_capacity:
            return episode
        train_episode(lay, disc_index, start, p, episode, rng, arrays, pend, buffers, w)
    return last_episode


@njit(cache=True)
def evaluate_round_robin(lay, disc_index, start, p, max_cycles, rng, arrays, w):
    """One greedy round-robin episode on GEDS without learning: (return on the local clock,
    outcome, local moves); the world is back at its start afterwards."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    scratch = np.empty_like(start)
    geds_reset(w)
    code = encode_state(verts, lay, disc_index)
    ret = 0.0
    discount = 1.0
    outcome = OK
    moves = 0
    for t in range(max_cycles * n):
        i = t % n
        owner = owner_of(p.variant, i)
        row = find_row(arrays.keys, arrays.rowmap, owner, key_of(p.variant, code, i, n))
        if row >= 0:
            values = arrays.q[owner, row]
            fl = flags_now(arrays, owner, row, lay, w, verts, i)
        else:
            values = np.zeros(N_ACTIONS)
            fl = (
                obstacle_flags(verts, i, lay, scratch)
                if _grid_flags(w)
                else spline_flags(lay, w, verts, i)
            )
        allowed = safe_actions(
            arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts,
            i, fl, lay, disc_index,
        )  # fmt: skip
        action = greedy(values, allowed, rng, LOWEST_TIES)
        executed = slip_action(action, lay, rng)
        outcome, bits, reward = geds_local_move(lay, disc_index, w, verts, i, executed, new)
        ret += discount * reward
        discount *= p.gamma
        moves += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
        code = encode_state(verts, lay, disc_index)
    geds_reset(w)
    return ret, outcome, moves
