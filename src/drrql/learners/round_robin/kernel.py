"""The compiled training and evaluation loops of the D-RR-QL family (docs/spec.md §2.1–§2.3).

Robots act in round-robin order δ(t) = t mod N; robot i keeps its own Q_i(s, a) over its five
actions, keyed by the offset-tuple state code (the absolute cell and flags are functions of it).

**Communication-free** (paper Eq. 12): robot i observes the shared rewards of the whole cycle
and, when its turn comes again at t + N, updates

    Q_i(s_t, a_t) ← (1 − α) Q_i(s_t, a_t) + α [Σ_{k=0}^{N−1} γ^k r_{t+k} + γ^N max_{a'∈A^e} Q_i(s_{t+N}, a')].

The open cycle of each robot (its last state, action and the discounted reward sum so far) is
its *pending* update. If the episode ends inside the cycle the target is the reward sum, no
bootstrap. At truncation robot 1's cycle is complete and bootstraps on the last state; the other
robots' cycles are incomplete and are dropped — they have no value for a mid-cycle state without
communicating [ours].

**Communicating** (paper, the first D-RR-QL rule): right after its move robot i updates with
r_t + γ max_{a'∈A^e} Q_{i+1}(s_{t+1}, a'), the next robot's value being the message.
**Centralized** (Eq. 11): the same update on one table Q(s, a, i) (keys s·N + i); it gives the
communicating variant's values on identical draws, which the tests check.

**Eligibility traces** (λ > 0; replacing): each owner keeps up to ``max_traces`` (state, action)
pairs; each TD error δ is applied to all of them with weight e, then e decays by γ^N λ per cycle
(communication-free: one update per own turn) or γλ per move (centralized). Watkins-style
(``watkins``): traces are cut when the action taken is exploratory (not greedy).

Departures of the authors' code, each a field (docs/spec.md §2.8): the γ bootstrap, optimistic
δ > 0 only, no update on failure, the goal bootstrap, the authors' traces, lowest ties.

**Learned model** for the composition (Eq. 15): for each visited (state, action) of each robot,
the next-state codes seen (up to 5 with slip, 1 without) with counts and the reward of the move;
a UTS is recorded as the next state :data:`UTS_CODE`.

The learner's arrays travel as one :class:`RRArrays` to the batch kernels (once per call); the
per-move helpers get the arrays they touch one by one and are inlined.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ...constants import ACTION_DELTAS, GOAL, N_ACTIONS, OK
from ...explore import (
    LOWEST_TIES,
    SOFTMAX,
    greedy,
    is_greedy,
    max_allowed,
    schedule,
    select_refcounted,
)
from ...kernel_struct import KernelStruct, KernelStructType, define_kernel_struct
from ...rules import (
    copy_vertices,
    decode_state_into,
    encode_state,
    local_move_into,
    obstacle_flags,
    reward_of,
    slip_action,
    slip_refcounted,
    valid_local_move_into,
    valid_obstacle_flags,
)
from ...tables import find_or_insert, find_row, prefetch_key, prefetch_row
from ...vetoes import ALL_ACTIONS, allowed_actions, record
from ..base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS, mark_tip

COMMUNICATION_FREE, COMMUNICATING, CENTRALIZED = 0, 1, 2
#: drrql-plus: every robot's own table holds every robot's nodes, keyed by state · N + robot.
REPLICATED = 3
UTS_CODE = -2  # model: the move ended in an undesired terminal state
#: flags of a row whose obstacle flags are not computed yet (no vetoes: they are filled in when
#: the tables are saved, :func:`fill_flags`; a row's flags are a function of its key).
FLAGS_LATER = -1


class RRParams(NamedTuple):
    """Scalar parameters of the kernel, derived from a LearnerConfig (see ``shell.make_params``)."""

    variant: int
    vetoes: bool
    alpha: float
    gamma: float
    bootstrap_discount: float  # γ^N (Eq. 12) or γ (authors); γ for the one-step variants
    lam: float
    trace_init: float  # e of a new trace: 1 (paper) or λ (authors)
    trace_decay: float  # per update: γ^N λ or γλ
    max_traces: int
    watkins: bool
    exploration: int
    temp0: float
    temp_min: float
    n_episodes: int
    veto_threshold: float
    veto_z: float  # 0: the threshold rule; > 0: the confidence rule (drrql.vetoes)
    optimistic: bool
    update_on_failure: bool
    goal_bootstrap: bool
    lowest_ties: bool
    model_slots: int


class RRArrays(KernelStruct):
    """Every array of a D-RR-QL-family learner (owners = N robots, or 1 when centralized). A
    kernel struct (one pointer, see :mod:`drrql.kernel_struct`); build it with ``of``."""

    FIELDS = (
        "keys",  # (owners, D^N) int32 direct index (row + 1), or (owners, slots) int64 hash
        "rowmap",  # (owners, 0) when direct, else (owners, slots) int64 row of each slot
        "size",  # (owners,) int64 rows used
        "q",  # (owners, rows, 5) float64
        "flags",  # (owners, rows) int8 obstacle flags of the row's robot in its state
        "model_next",  # (owners, rows, 5, K) int32 (int64 past 2^31 keys) next-state codes
        "model_count",  # (owners, rows, 5, K) int32
        "model_reward",  # (owners, rows, 5, K) float32
        "veto_fails",  # (N, keys, 5) int32, see drrql.vetoes
        "veto_tries",  # (N, keys, 5) int32
        "veto_base",  # (modules,) int64 first key of each veto module
        "veto_noisy",  # (N,) bool: the robot has seen its own move give two outcomes
        "trace_pair",  # (owners, max_traces) int64: row · 5 + action
        "trace_e",  # (owners, max_traces) float64
        "trace_len",  # (owners,) int64
        "tip_seen",  # (2w+1, 2h+1) bool: tip cells met in non-violating states
        "counters",  # (N_COUNTERS,) int64
    )


class RRArraysType(KernelStructType):
    """numba's type of :class:`RRArrays`."""


_pack_rr_arrays = define_kernel_struct(RRArraysType, RRArrays)


@njit(cache=True)
def _new_rr_arrays(arrays):
    return _pack_rr_arrays(arrays)


RRArrays.build = _new_rr_arrays


class Pending(NamedTuple):
    """The open cycle of each robot (communication-free): what its next turn will update."""

    row: np.ndarray  # (N,) int64 row of its last turn's state, −1 when none is open
    action: np.ndarray  # (N,) int64 its action then
    ret: np.ndarray  # (N,) float64 Σ γ^k r_{t+k} so far
    discount: np.ndarray  # (N,) float64 γ^k for the next reward
    after_code: np.ndarray  # (N,) int64 goal_bootstrap: code of the state after its own last move


def new_buffers(start: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scratch vertex arrays for :func:`train_episodes` (it allocates nothing itself)."""
    return np.empty_like(start), np.empty_like(start), np.empty_like(start)


def new_pending(n: int) -> Pending:
    """Open cycles for n robots, all closed."""
    return Pending(
        np.full(n, -1, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        np.zeros(n),
        np.ones(n),
        np.full(n, -1, dtype=np.int64),
    )


@njit(cache=True, inline="always")
def owner_of(variant, robot):
    return 0 if variant == CENTRALIZED else robot


@njit(cache=True, inline="always")
def key_of(variant, code, robot, n):
    return code * n + robot if variant in (CENTRALIZED, REPLICATED) else code


@njit(cache=True)
def td_update(q, owner, row, action, target, p, trace_pair, trace_e, trace_len):
    """Q ← Q + α δ e over the owner's traces (just the pair itself when λ = 0)."""
    delta = target - q[owner, row, action]
    apply = delta > 0.0 or not p.optimistic
    if p.lam == 0.0:
        if apply:
            q[owner, row, action] += p.alpha * delta
        return
    pair = row * N_ACTIONS + action
    n = trace_len[owner]
    drop = -1  # replacing traces: the pair's old trace goes; else the oldest when full
    for k in range(n):
        if trace_pair[owner, k] == pair:
            drop = k
            break
    if drop < 0 and n == p.max_traces:
        drop = 0
    if drop >= 0:
        for m in range(drop, n - 1):
            trace_pair[owner, m] = trace_pair[owner, m + 1]
            trace_e[owner, m] = trace_e[owner, m + 1]
        n -= 1
    trace_pair[owner, n] = pair
    trace_e[owner, n] = p.trace_init
    n += 1
    trace_len[owner] = n
    for k in range(n):
        if apply:
            pk = trace_pair[owner, k]
            q[owner, pk // N_ACTIONS, pk % N_ACTIONS] += p.alpha * delta * trace_e[owner, k]
        trace_e[owner, k] *= p.trace_decay


@njit(cache=True, inline="always")
def record_model(model_next, model_count, model_reward, owner, row, action, next_code, reward):
    """Count the transition (row, action) → next_code in the learned model."""
    for k in range(model_next.shape[3]):
        c = model_next[owner, row, action, k]
        if c == next_code:
            model_count[owner, row, action, k] += 1
            return
        if c == -1:
            model_next[owner, row, action, k] = next_code
            model_count[owner, row, action, k] = 1
            model_reward[owner, row, action, k] = reward
            return


@njit(cache=True)
def row_of(keys, rowmap, size, flags, variant, verts, code, robot, lay, scratch):
    """Find or insert robot's row for state ``code`` (its obstacle flags computed on insertion)."""
    owner = owner_of(variant, robot)
    row, inserted = find_or_insert(
        keys, rowmap, size, owner, key_of(variant, code, robot, lay.n_robots)
    )
    if inserted:
        flags[owner, row] = valid_obstacle_flags(verts, robot, lay, scratch)
    return row


@njit(cache=True)
def new_row(keys, rowmap, size, flags, p, verts, code, robot, lay, scratch):
    """:func:`row_of` for the grid kernel: without vetoes the flags of a new row are left for
    later (:data:`FLAGS_LATER`), as nothing reads them while training."""
    owner = owner_of(p.variant, robot)
    row, inserted = find_or_insert(
        keys, rowmap, size, owner, key_of(p.variant, code, robot, lay.n_robots)
    )
    if inserted and p.vetoes:
        flags[owner, row] = valid_obstacle_flags(verts, robot, lay, scratch)
    return row


@njit(cache=True)
def fill_flags(keys, flags, variant, owner, lay, disc):
    """Compute the flags of every row of ``owner`` marked :data:`FLAGS_LATER` (``keys`` in row
    order, ``flags`` the owner's (rows,) part)."""
    n = lay.n_robots
    verts = np.empty((n + 1, 2), dtype=np.int64)
    scratch = np.empty_like(verts)
    for row in range(keys.shape[0]):
        if flags[row] != FLAGS_LATER:
            continue
        key = keys[row]
        robot = owner
        if variant in (CENTRALIZED, REPLICATED):
            robot = key % n
            key //= n
        decode_state_into(key, lay, disc, verts)
        flags[row] = valid_obstacle_flags(verts, robot, lay, scratch)


@njit(cache=True)
def safe_actions(
    veto_fails, veto_tries, veto_base, veto_noisy, p, verts, robot, flags, lay, disc_index
):
    """A^e: the non-vetoed actions of robot in ``verts`` (all five without vetoes)."""
    if not p.vetoes:
        return ALL_ACTIONS
    return allowed_actions(
        veto_fails, veto_tries, veto_base, robot, verts, flags, lay, disc_index,
        p.veto_threshold, p.veto_z, veto_noisy[robot],
    )  # fmt: skip


# --------------------------------------------------------------------------- per-move steps


@njit(cache=True, inline="always")
def row_max(q, owner, row, allowed):
    """:func:`drrql.explore.max_allowed` of ``q[owner, row]``, without making the view (a view
    costs two atomic reference counts)."""
    best = -np.inf
    for a in range(N_ACTIONS):
        if allowed >> a & 1 and q[owner, row, a] > best:
            best = q[owner, row, a]
    return best


@njit(cache=True, inline="always")
def _weight(q, owner, row, a, allowed, top, tau):
    return np.exp((q[owner, row, a] - top) / tau) if allowed >> a & 1 else 0.0


@njit(cache=True, inline="always")
def choose(q, owner, row, allowed, p, temperature, rng):
    """:func:`drrql.explore.select` on ``q[owner, row]``: the same Soft-Max, each weight
    computed once instead of twice (the same arithmetic in the same order, so the same draws
    and choices); ε-greedy through ``select``."""
    if p.exploration != SOFTMAX:
        return select_refcounted(
            q[owner, row], allowed, p.exploration, temperature, rng, p.lowest_ties
        )
    top = row_max(q, owner, row, allowed)
    w0 = _weight(q, owner, row, 0, allowed, top, temperature)
    w1 = _weight(q, owner, row, 1, allowed, top, temperature)
    w2 = _weight(q, owner, row, 2, allowed, top, temperature)
    w3 = _weight(q, owner, row, 3, allowed, top, temperature)
    w4 = _weight(q, owner, row, 4, allowed, top, temperature)
    u = rng.random() * ((((w0 + w1) + w2) + w3) + w4)  # 0 + w0 = w0: the loop's sum
    last = 0
    if allowed & 1:
        u -= w0
        if u < 0.0:
            return 0
    if allowed >> 1 & 1:
        last = 1
        u -= w1
        if u < 0.0:
            return 1
    if allowed >> 2 & 1:
        last = 2
        u -= w2
        if u < 0.0:
            return 2
    if allowed >> 3 & 1:
        last = 3
        u -= w3
        if u < 0.0:
            return 3
    if allowed >> 4 & 1:
        last = 4
        u -= w4
        if u < 0.0:
            return 4
    return last  # rounding: u landed on the total


@njit(cache=True, inline="always")
def open_cycle(pend, i, row, action, reward, gamma):
    """Robot i's new cycle starts at (row, action); every open cycle collects the move's reward."""
    pend.row[i] = row
    pend.action[i] = action
    pend.ret[i] = 0.0
    pend.discount[i] = 1.0
    for j in range(pend.row.shape[0]):
        if pend.row[j] >= 0:
            pend.ret[j] += pend.discount[j] * reward
            pend.discount[j] *= gamma


@njit(cache=True, inline="always")
def after_value(q, keys, rowmap, variant, robot, code, n):
    """The goal bootstrap's max_a Q of robot's row at state ``code``: 0 when it has no row, what
    a new row holds. The row is looked up at the goal instead of created at the move, so rows
    exist only where robots acted (the same targets with about a fifth fewer rows)."""
    owner = owner_of(variant, robot)
    row = find_row(keys, rowmap, owner, key_of(variant, code, robot, n))
    return row_max(q, owner, row, ALL_ACTIONS) if row >= 0 else 0.0


@njit(cache=True)
def close_cycles_at_end(outcome, q, keys, rowmap, pend, p, trace_pair, trace_e, trace_len):
    """Eq. 12 at a terminal move: every open cycle's target is its reward sum (plus, with the
    authors' goal bootstrap, γ max Q at the state after the robot's own last move)."""
    n = pend.row.shape[0]
    for j in range(n):
        if pend.row[j] < 0:
            continue
        target = pend.ret[j]
        if outcome == GOAL and p.goal_bootstrap and pend.after_code[j] >= 0:
            target += p.gamma * after_value(q, keys, rowmap, p.variant, j, pend.after_code[j], n)
        td_update(q, j, pend.row[j], pend.action[j], target, p, trace_pair, trace_e, trace_len)


@njit(cache=True, inline="always")
def note_goal(episode, counters):
    counters[TRAIN_GOALS] += 1
    if counters[FIRST_TRAIN_GOAL] < 0:
        counters[FIRST_TRAIN_GOAL] = episode


# --------------------------------------------------------------------------- training


@njit(cache=True, _nrt=False, inline="always")
def train_episode(lay, disc_index, start, p, episode, rng, arrays, pend, buffers):
    """One training episode of the D-RR-QL family (see the module docstring).

    Compiled without numba's reference counting (``_nrt=False``: it allocates nothing): every
    array view and every array handed to an inlined helper would otherwise cost two atomic
    operations, which serialize the memory accesses — most of a move's time.
    """
    verts, new, scratch = buffers
    n = lay.n_robots
    variant = p.variant
    q, flags = arrays.q, arrays.flags
    trace_pair, trace_e, trace_len = arrays.trace_pair, arrays.trace_e, arrays.trace_len
    temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
    copy_vertices(start, verts)
    code = encode_state(verts, lay, disc_index)
    pend.row[:] = -1
    pend.after_code[:] = -1
    trace_len[:] = 0
    mark_tip(verts, lay, arrays.tip_seen, arrays.counters)
    for t in range(lay.max_cycles * n):
        i = t % n
        owner = owner_of(variant, i)
        row = new_row(
            arrays.keys, arrays.rowmap, arrays.size, flags, p, verts, code, i, lay, scratch
        )
        allowed = safe_actions(
            arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts, i,
            flags[owner, row] if p.vetoes else 0, lay, disc_index,
        )  # fmt: skip
        if variant == COMMUNICATION_FREE and pend.row[i] >= 0:  # robot i's cycle closes: Eq. 12
            target = pend.ret[i] + p.bootstrap_discount * row_max(q, owner, row, allowed)
            td_update(
                q, owner, pend.row[i], pend.action[i], target, p, trace_pair, trace_e, trace_len
            )
        action = choose(q, owner, row, allowed, p, temperature, rng)
        if p.lam > 0.0 and p.watkins and not is_greedy(q[owner, row], allowed, action):
            trace_len[owner] = 0
        executed = slip_refcounted(action, lay, rng) if lay.slip > 0.0 else action
        # the state code the move leads to unless it violates something; its index entry for the
        # next robot starts loading while the rules are checked (speed only)
        copy_vertices(verts, new)
        new[i + 1, 0] += ACTION_DELTAS[executed, 0]
        new[i + 1, 1] += ACTION_DELTAS[executed, 1]
        reached = encode_state(new, lay, disc_index)
        j = (t + 1) % n
        prefetch_key(
            arrays.keys, arrays.rowmap, owner_of(variant, j), key_of(variant, reached, j, n)
        )
        outcome, bits = valid_local_move_into(verts, i, executed, lay, new)
        if bits == 0:  # the next robot's row (if it has one) starts loading too (speed only)
            o_ahead = owner_of(variant, j)
            ahead = find_row(arrays.keys, arrays.rowmap, o_ahead, key_of(variant, reached, j, n))
            if ahead >= 0:
                prefetch_row(q, o_ahead, ahead, q.strides[1])
        reward = reward_of(outcome, bits, lay)
        arrays.counters[LOCAL_MOVES] += 1
        if p.vetoes:
            record(
                arrays.veto_fails, arrays.veto_tries, arrays.veto_base, i, verts,
                np.int64(flags[owner, row]), lay, disc_index, action, bits,
            )  # fmt: skip
        next_code = UTS_CODE if bits else reached  # encode_state(new): the same positions
        record_model(
            arrays.model_next,
            arrays.model_count,
            arrays.model_reward,
            owner,
            row,
            action,
            next_code,
            reward,
        )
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
            row_next = new_row(
                arrays.keys, arrays.rowmap, arrays.size, flags, p, new, next_code, j, lay, scratch
            )
            o_next = owner_of(variant, j)
            allowed_next = safe_actions(
                arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, new,
                j, np.int64(flags[o_next, row_next]), lay, disc_index,
            )  # fmt: skip
            if learn:
                target = reward + p.gamma * max_allowed(q[o_next, row_next], allowed_next)
                td_update(q, owner, row, action, target, p, trace_pair, trace_e, trace_len)
        copy_vertices(new, verts)
        code = next_code
        mark_tip(verts, lay, arrays.tip_seen, arrays.counters)
    if variant == COMMUNICATION_FREE and pend.row[0] >= 0:  # truncation: robot 1's cycle is whole
        first = np.int64(0)  # not the literal 0: no extra specialization of the helpers below
        row = new_row(
            arrays.keys, arrays.rowmap, arrays.size, flags, p, verts, code, first, lay, scratch
        )
        allowed = safe_actions(
            arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts,
            first, flags[first, row] if p.vetoes else 0, lay, disc_index,
        )  # fmt: skip
        target = pend.ret[first] + p.bootstrap_discount * row_max(q, first, row, allowed)
        td_update(
            q, first, pend.row[first], pend.action[first], target, p, trace_pair, trace_e, trace_len
        )


@njit(cache=True, _nrt=False)
def train_episodes(
    lay, disc_index, start, p, first_episode, last_episode, rng, arrays, pend, buffers
):
    """Train episodes first_episode … last_episode − 1; returns the next episode to run.

    ``buffers``: three scratch vertex arrays shaped like ``start`` (:func:`new_buffers`). Stops
    early (returning the episode it stopped before) when the tables may not hold another
    episode's new rows: the caller grows them and calls again.
    """
    row_capacity = min(arrays.q.shape[1], arrays.keys.shape[1] // 2)
    headroom = lay.max_cycles * lay.n_robots + 2
    for episode in range(first_episode, last_episode):
        largest = 0
        for owner in range(arrays.size.shape[0]):
            largest = max(largest, arrays.size[owner])
        if largest + headroom > row_capacity:
            return episode
        train_episode(lay, disc_index, start, p, episode, rng, arrays, pend, buffers)
    return last_episode


# --------------------------------------------------------------------------- evaluation


@njit(cache=True)
def greedy_action(arrays, p, verts, code, robot, lay, disc_index, scratch, rng):
    """The greedy action of robot over its safe actions, ties to the lowest (tables untouched)."""
    owner = owner_of(p.variant, robot)
    key = key_of(p.variant, code, robot, lay.n_robots)
    row = find_row(arrays.keys, arrays.rowmap, owner, key)
    if row >= 0:
        robot_flags = arrays.flags[owner, row]
        values = arrays.q[owner, row]
    else:
        robot_flags = obstacle_flags(verts, robot, lay, scratch)
        values = np.zeros(N_ACTIONS)
    allowed = safe_actions(
        arrays.veto_fails, arrays.veto_tries, arrays.veto_base, arrays.veto_noisy, p, verts, robot,
        robot_flags, lay, disc_index,
    )  # fmt: skip
    return greedy(values, allowed, rng, LOWEST_TIES)


@njit(cache=True)
def evaluate_round_robin(lay, disc_index, start, p, max_cycles, rng, arrays):
    """One greedy round-robin episode without learning: (return on the local clock, outcome, moves)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    scratch = np.empty_like(start)
    code = encode_state(verts, lay, disc_index)
    ret = 0.0
    discount = 1.0
    outcome = OK
    moves = 0
    for t in range(max_cycles * n):
        i = t % n
        action = greedy_action(arrays, p, verts, code, i, lay, disc_index, scratch, rng)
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
