"""One robot's share of the D-RR-QL family's compiled loop (docs/spec.md §2.1–§2.5).

:func:`drrql.learners.round_robin.kernel.train_episode` runs every robot in one loop; these
functions are the same steps split by who performs them, built from the same helpers, so that a
robot process that performs its steps in its own order of events reproduces its part of the
inline run exactly. A robot touches only its own part of the arrays (``owner`` = ``robot``).
Centralized C-RR-SG (one table for all robots) has no such split.
"""

from __future__ import annotations

from numba import njit

from ..constants import GOAL, OK
from ..explore import is_greedy, max_allowed, select
from ..learners.base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS, mark_tip
from ..learners.round_robin.kernel import (
    COMMUNICATION_FREE,
    UTS_CODE,
    after_value,
    greedy_action,
    record_model,
    row_of,
    safe_actions,
    td_update,
)
from ..rules import (
    copy_vertices,
    encode_state,
    joint_move_into,
    local_move_into,
    reward_of,
    slip_action,
    valid_local_move_into,
)
from ..vetoes import record


@njit(cache=True)
def choose(lay, disc_index, p, robot, verts, code, temperature, rng, arrays, pend, scratch):
    """Robot's turn up to its move: its row, the Eq. 12 update of its closing cycle, the
    exploratory choice and the slip; returns (row, commanded action, executed action)."""
    q = arrays.q
    row = row_of(
        arrays.keys, arrays.rowmap, arrays.size, arrays.flags, p.variant, verts, code, robot, lay,
        scratch,
    )  # fmt: skip
    allowed = safe_actions(
        arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts, robot,
        arrays.flags[robot, row], lay, disc_index,
    )  # fmt: skip
    if p.variant == COMMUNICATION_FREE and pend.row[robot] >= 0:
        target = pend.ret[robot] + p.bootstrap_discount * max_allowed(q[robot, row], allowed)
        td_update(
            q, robot, pend.row[robot], pend.action[robot], target, p, arrays.trace_pair,
            arrays.trace_e, arrays.trace_len,
        )  # fmt: skip
    action = select(q[robot, row], allowed, p.exploration, temperature, rng, p.lowest_ties)
    if p.lam > 0.0 and p.watkins and not is_greedy(q[robot, row], allowed, action):
        arrays.trace_len[robot] = 0
    return row, action, slip_action(action, lay, rng)


@njit(cache=True)
def own_move_seen(
    lay, disc_index, p, robot, verts, row, action, bits, next_code, reward, arrays, pend
):
    """The mover's bookkeeping once the broadcast of its move arrives: its veto modules, its
    model, and (communication-free) the opening of its new cycle."""
    if p.vetoes:
        record(
            arrays.veto_fails, arrays.veto_tries, arrays.veto_base, robot, verts,
            arrays.flags[robot, row], lay, disc_index, action, bits,
        )  # fmt: skip
    record_model(
        arrays.model_next, arrays.model_count, arrays.model_reward, robot, row, action, next_code,
        reward,
    )  # fmt: skip
    if p.variant == COMMUNICATION_FREE:
        pend.row[robot] = row
        pend.action[robot] = action
        pend.ret[robot] = 0.0
        pend.discount[robot] = 1.0


@njit(cache=True)
def collect(p, robot, reward, pend):
    """Every robot: the broadcast reward joins its open cycle (communication-free)."""
    if p.variant == COMMUNICATION_FREE and pend.row[robot] >= 0:
        pend.ret[robot] += pend.discount[robot] * reward
        pend.discount[robot] *= p.gamma


@njit(cache=True)
def episode_ends(p, robot, mover, outcome, reward, row, action, arrays, pend):
    """Every robot at the move that ends the episode (goal or UTS): the communication-free
    close of its open cycle on the reward sum; the one-step variants' mover learns r alone."""
    if outcome == GOAL and robot == mover:
        pend.after_code[robot] = -1
    if not (p.update_on_failure or reward >= 0.0):
        return
    q = arrays.q
    if p.variant == COMMUNICATION_FREE:
        if pend.row[robot] >= 0:
            target = pend.ret[robot]
            if outcome == GOAL and p.goal_bootstrap and pend.after_code[robot] >= 0:
                target += p.gamma * after_value(
                    q, arrays.keys, arrays.rowmap, p.variant, robot, pend.after_code[robot],
                    pend.row.shape[0],
                )  # fmt: skip
            td_update(
                q, robot, pend.row[robot], pend.action[robot], target, p, arrays.trace_pair,
                arrays.trace_e, arrays.trace_len,
            )  # fmt: skip
    elif robot == mover:
        td_update(
            q, robot, row, action, reward, p, arrays.trace_pair, arrays.trace_e, arrays.trace_len
        )


@njit(cache=True)
def after_own_move(p, robot, next_code, pend):
    """Communication-free: the state after the mover's move, which the authors' goal bootstrap
    reads if the goal ends its cycle."""
    if p.variant == COMMUNICATION_FREE:
        pend.after_code[robot] = next_code


@njit(cache=True)
def value_message(lay, disc_index, p, robot, new, next_code, arrays, scratch):
    """Communicating variant: the next robot's max over its safe actions at the new state (the
    one value message; its row is created as in the inline loop)."""
    row = row_of(
        arrays.keys, arrays.rowmap, arrays.size, arrays.flags, p.variant, new, next_code, robot,
        lay, scratch,
    )  # fmt: skip
    allowed = safe_actions(
        arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, new, robot,
        arrays.flags[robot, row], lay, disc_index,
    )  # fmt: skip
    return max_allowed(arrays.q[robot, row], allowed)


@njit(cache=True)
def learn_from_value(p, robot, row, action, reward, value, arrays):
    """Communicating variant: the mover's one-step update with the received value."""
    if p.update_on_failure or reward >= 0.0:
        td_update(
            arrays.q, robot, row, action, reward + p.gamma * value, p, arrays.trace_pair,
            arrays.trace_e, arrays.trace_len,
        )  # fmt: skip


@njit(cache=True)
def truncation(lay, disc_index, p, verts, code, arrays, pend, scratch):
    """Robot 1 (index 0) at truncation: its cycle is whole, Eq. 12 bootstraps on the last state."""
    if p.variant != COMMUNICATION_FREE or pend.row[0] < 0:
        return
    row = row_of(
        arrays.keys, arrays.rowmap, arrays.size, arrays.flags, p.variant, verts, code, 0, lay,
        scratch,
    )  # fmt: skip
    allowed = safe_actions(
        arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts, 0,
        arrays.flags[0, row], lay, disc_index,
    )  # fmt: skip
    target = pend.ret[0] + p.bootstrap_discount * max_allowed(arrays.q[0, row], allowed)
    td_update(
        arrays.q, 0, pend.row[0], pend.action[0], target, p, arrays.trace_pair, arrays.trace_e,
        arrays.trace_len,
    )  # fmt: skip


@njit(cache=True)
def greedy_choice(lay, disc_index, p, robot, verts, code, rng, arrays, scratch):
    """Evaluation: the robot's greedy action over its safe actions (ties to the lowest) and the
    executed one after slip; the tables are untouched."""
    action = greedy_action(arrays, p, verts, code, robot, lay, disc_index, scratch, rng)
    return action, slip_action(action, lay, rng)


# --------------------------------------------------------------------------- the environment


@njit(cache=True)
def world_start(start, verts, lay, tip_seen, counters, training):
    """A new episode: the start configuration (counted as a tip cell when training)."""
    copy_vertices(start, verts)
    if training:
        mark_tip(verts, lay, tip_seen, counters)


@njit(cache=True)
def world_local_move(
    lay, disc_index, verts, new, robot, executed, episode, training, tip_seen, counters
):
    """The environment applies one local move; returns (outcome, bits, reward, next state code
    or UTS_CODE); ``verts`` becomes the new configuration when the move violates nothing."""
    if training:
        outcome, bits = valid_local_move_into(verts, robot, executed, lay, new)
    else:
        outcome, bits = local_move_into(verts, robot, executed, lay, new)
    reward = reward_of(outcome, bits, lay)
    next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
    if training:
        counters[LOCAL_MOVES] += 1
        if outcome == GOAL:
            counters[TRAIN_GOALS] += 1
            if counters[FIRST_TRAIN_GOAL] < 0:
                counters[FIRST_TRAIN_GOAL] = episode
        if not bits:  # the goal or an ordinary move: a tip cell met
            mark_tip(new, lay, tip_seen, counters)
    if outcome == OK:
        copy_vertices(new, verts)
    return outcome, bits, reward, next_code


@njit(cache=True)
def world_joint_move(lay, disc_index, verts, new, executed):
    """The environment applies one joint move (composition); as :func:`world_local_move`."""
    outcome, bits = joint_move_into(verts, executed, lay, new)
    reward = reward_of(outcome, bits, lay)
    next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
    if outcome == OK:
        copy_vertices(new, verts)
    return outcome, bits, reward, next_code


@njit(cache=True)
def accumulate(ret, discount, reward, factor):
    """An evaluation's return on the local clock: (ret + discount · r, discount · factor)."""
    ret += discount * reward
    discount *= factor
    return ret, discount


@njit(cache=True)
def joint_discount(gamma, n):
    """γ^N, computed as the composed evaluation's kernel computes it."""
    return gamma**n
