"""The D-RR-QL family: communication-free D-RR-QL (Algorithm 1, Eq. 12), its communicating
one-step variant, and the centralized C-RR-SG learner (Eq. 11), with MSAV and eligibility traces.

Robots act in round-robin order δ(t) = t mod N; robot i keeps its own Q_i(s, a) over its five
actions, keyed by the offset-tuple state code (the absolute cell and flags are functions of it).

Communication-free (paper Eq. 12): robot i observes the shared rewards of the whole cycle and,
when its turn comes again at t + N, updates

    Q_i(s_t, a_t) ← (1 − α) Q_i(s_t, a_t) + α [Σ_{k=0}^{N−1} γ^k r_{t+k} + γ^N max_{a'∈A^e} Q_i(s_{t+N}, a')].

If the episode ends inside the cycle the target is the discounted reward sum, no bootstrap. At
truncation (max_cycles · N moves) robot 1's cycle is complete and bootstraps on s_M; the other
robots' cycles are incomplete and are dropped — they have no value for a mid-cycle state without
communicating [ours].

Communicating (paper, the first D-RR-QL rule): right after its move robot i updates with
r_t + γ max_{a'∈A^e} Q_{i+1}(s_{t+1}, a'), the next robot's value being the message.
Centralized (Eq. 11): the same update on one table Q(s, a, i) (keys s·N + i) — the two give
identical values on identical draws, which the tests check.

Eligibility traces (λ > 0; replacing): each owner keeps up to ``max_traces`` (state, action)
pairs; each TD error δ is applied to all of them with weight e, then e decays by γ^N λ per cycle
(communication-free: one update per own turn) or γλ per move (centralized). Watkins-style
(``watkins``): traces are cut when the next action taken is exploratory (not greedy).
The communicating variant has no traces (config refuses λ > 0 there).

MSAV: see :mod:`drrql.vetoes`; Safe Soft-Max, greedy and max range over non-vetoed actions.

Departures of the authors' code (each a config field; see :mod:`drrql.config`): γ bootstrap,
optimistic δ > 0 only, no update on failure, goal bootstrap, authors' traces, lowest ties.

Learned model for composition (Eq. 15): for each visited (state, action) of each robot, the
next-state codes seen (up to 5 with slip, 1 without) with counts and the reward of the move;
a UTS is recorded as the next state ``UTS_CODE``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from ..constants import GOAL, N_ACTIONS, OK
from ..explore import EPSILON_GREEDY, SOFTMAX, greedy, is_greedy, max_allowed, schedule, select
from ..rules import (
    copy_vertices,
    encode_state,
    local_move_into,
    obstacle_flags,
    reward_of,
    slip_action,
    valid_local_move_into,
)
from ..tables import SparseTable, find_or_insert, find_row
from ..vetoes import ALL_ACTIONS, allowed_actions, new_vetoes, record
from .common import (
    FIRST_TRAIN_GOAL,
    LOCAL_MOVES,
    TRAIN_GOALS,
    TrainingRecord,
    mark_tip,
)

COMMUNICATION_FREE, COMMUNICATING, CENTRALIZED = 0, 1, 2
UTS_CODE = -2  # model: the move ended in an undesired terminal state


class RRParams(NamedTuple):
    """Scalar parameters of the kernel, derived from a LearnerConfig (see :func:`make_params`)."""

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
    optimistic: bool
    update_on_failure: bool
    goal_bootstrap: bool
    lowest_ties: bool
    model_slots: int


# The learner's arrays, passed to the kernels one by one (numba reference-counts every array of a
# tuple at each call, which would cost more than a move):
#   keys: (owners, slots) int64 hash index
#   rowmap: (owners, slots) int64
#   size: (owners,) int64 rows used
#   q: (owners, rows, 5) float64
#   flags: (owners, rows) int8: obstacle flags of the row's robot in the row's state
#   model_next: (owners, rows, 5, K) int64 next-state codes (−1 empty, UTS_CODE)
#   model_count: (owners, rows, 5, K) int32
#   model_reward: (owners, rows, 5, K) float32
#   veto_fails: (N, keys, 5) int32 (see drrql.vetoes)
#   veto_tries: (N, keys, 5) int32
#   trace_pair: (owners, max_traces) int64: row · 5 + action
#   trace_e: (owners, max_traces) float64
#   trace_len: (owners,) int64
#   tip_seen: (2w+1, 2h+1) bool: tip cells met in non-violating states
#   counters: (N_COUNTERS,) int64


@njit(cache=True, inline="always")
def owner_of(variant, robot):
    return 0 if variant == CENTRALIZED else robot


@njit(cache=True, inline="always")
def key_of(variant, code, robot, n):
    return code * n + robot if variant == CENTRALIZED else code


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


@njit(cache=True)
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
        flags[owner, row] = obstacle_flags(verts, robot, lay, scratch, True)
    return row


@njit(cache=True, inline="always")
def safe_actions(veto_fails, veto_tries, p, verts, robot, flags, lay, disc_index) -> int:
    """A^e: the non-vetoed actions of robot in ``verts`` (all five without vetoes)."""
    if not p.vetoes:
        return ALL_ACTIONS
    return allowed_actions(
        veto_fails, veto_tries, robot, verts, flags, lay, disc_index, p.veto_threshold
    )


@njit(cache=True)
def train_episodes(
    lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, flags, model_next, model_count, model_reward,
    veto_fails, veto_tries, trace_pair, trace_e, trace_len, tip_seen, counters,
):  # fmt: skip
    """Train episodes first_episode … last_episode − 1; returns the next episode to run.

    Stops early (returning the episode it stopped before) when the tables may not hold another
    episode's new rows: the caller grows them and calls again.
    """
    n = lay.n_robots
    max_moves = lay.max_cycles * n
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    scratch = np.empty_like(start)
    pend_row = np.empty(n, dtype=np.int64)
    pend_action = np.empty(n, dtype=np.int64)
    pend_return = np.empty(n)
    pend_discount = np.empty(n)
    pend_after_row = np.full(n, -1, dtype=np.int64)  # goal_bootstrap: row after own last move
    for episode in range(first_episode, last_episode):
        if size.max() + max_moves + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        code = encode_state(verts, lay, disc_index)
        pend_row[:] = -1
        pend_after_row[:] = -1
        trace_len[:] = 0
        mark_tip(verts, lay, tip_seen, counters)
        terminal = False
        for t in range(max_moves):
            i = t % n
            owner = owner_of(p.variant, i)
            row = row_of(keys, rowmap, size, flags, p.variant, verts, code, i, lay, scratch)
            allowed = safe_actions(
                veto_fails, veto_tries, p, verts, i, flags[owner, row], lay, disc_index
            )
            if p.variant == COMMUNICATION_FREE and pend_row[i] >= 0:
                target = pend_return[i] + p.bootstrap_discount * max_allowed(q[owner, row], allowed)
                td_update(
                    q, owner, pend_row[i], pend_action[i], target, p, trace_pair, trace_e, trace_len
                )
            action = select(q[owner, row], allowed, p.exploration, temperature, rng, p.lowest_ties)
            if p.lam > 0.0 and p.watkins and not is_greedy(q[owner, row], allowed, action):
                trace_len[owner] = 0
            executed = slip_action(action, lay, rng)
            outcome, bits = valid_local_move_into(verts, i, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += 1
            if p.vetoes:
                record(
                    veto_fails,
                    veto_tries,
                    i,
                    verts,
                    flags[owner, row],
                    lay,
                    disc_index,
                    action,
                    bits,
                )
            next_code = UTS_CODE if bits else encode_state(new, lay, disc_index)
            record_model(
                model_next, model_count, model_reward, owner, row, action, next_code, reward
            )
            if p.variant == COMMUNICATION_FREE:
                pend_row[i] = row
                pend_action[i] = action
                pend_return[i] = 0.0
                pend_discount[i] = 1.0
                for j in range(n):
                    if pend_row[j] >= 0:
                        pend_return[j] += pend_discount[j] * reward
                        pend_discount[j] *= p.gamma
            learn = p.update_on_failure or reward >= 0.0
            if outcome != OK:
                terminal = True
                if outcome == GOAL:
                    counters[TRAIN_GOALS] += 1
                    if counters[FIRST_TRAIN_GOAL] < 0:
                        counters[FIRST_TRAIN_GOAL] = episode
                    mark_tip(new, lay, tip_seen, counters)
                    pend_after_row[i] = -1  # the mover's own move ended the episode
                if not learn:
                    break
                if p.variant == COMMUNICATION_FREE:
                    for j in range(n):
                        if pend_row[j] < 0:
                            continue
                        oj = owner_of(p.variant, j)
                        target = pend_return[j]
                        if outcome == GOAL and p.goal_bootstrap and pend_after_row[j] >= 0:
                            target += p.gamma * q[oj, pend_after_row[j]].max()
                        td_update(
                            q,
                            oj,
                            pend_row[j],
                            pend_action[j],
                            target,
                            p,
                            trace_pair,
                            trace_e,
                            trace_len,
                        )
                else:
                    td_update(q, owner, row, action, reward, p, trace_pair, trace_e, trace_len)
                break
            if p.variant == COMMUNICATION_FREE:
                if p.goal_bootstrap:
                    pend_after_row[i] = row_of(
                        keys, rowmap, size, flags, p.variant, new, next_code, i, lay, scratch
                    )
            else:
                j = (t + 1) % n
                row_next = row_of(
                    keys, rowmap, size, flags, p.variant, new, next_code, j, lay, scratch
                )
                o_next = owner_of(p.variant, j)
                allowed_next = safe_actions(
                    veto_fails, veto_tries, p, new, j, flags[o_next, row_next], lay, disc_index
                )
                if learn:
                    target = reward + p.gamma * max_allowed(q[o_next, row_next], allowed_next)
                    td_update(q, owner, row, action, target, p, trace_pair, trace_e, trace_len)
            copy_vertices(new, verts)
            code = next_code
            mark_tip(verts, lay, tip_seen, counters)
        if not terminal and p.variant == COMMUNICATION_FREE and pend_row[0] >= 0:
            row = row_of(keys, rowmap, size, flags, p.variant, verts, code, 0, lay, scratch)
            allowed = safe_actions(
                veto_fails, veto_tries, p, verts, 0, flags[0, row], lay, disc_index
            )
            target = pend_return[0] + p.bootstrap_discount * max_allowed(q[0, row], allowed)
            td_update(q, 0, pend_row[0], pend_action[0], target, p, trace_pair, trace_e, trace_len)
    return last_episode


@njit(cache=True)
def greedy_action(
    keys,
    rowmap,
    q,
    flags,
    veto_fails,
    veto_tries,
    p,
    verts,
    code,
    robot,
    lay,
    disc_index,
    scratch,
    rng,
):
    """The greedy action of robot over its safe actions, ties to the lowest (tables untouched)."""
    owner = owner_of(p.variant, robot)
    row = find_row(keys, rowmap, owner, key_of(p.variant, code, robot, lay.n_robots))
    if row >= 0:
        robot_flags = flags[owner, row]
        values = q[owner, row]
    else:
        robot_flags = obstacle_flags(verts, robot, lay, scratch)
        values = np.zeros(N_ACTIONS)
    allowed = safe_actions(veto_fails, veto_tries, p, verts, robot, robot_flags, lay, disc_index)
    return greedy(values, allowed, rng, True)


@njit(cache=True)
def evaluate_round_robin(
    lay, disc_index, start, p, max_cycles, rng, keys, rowmap, q, flags, veto_fails, veto_tries
):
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
        action = greedy_action(
            keys,
            rowmap,
            q,
            flags,
            veto_fails,
            veto_tries,
            p,
            verts,
            code,
            i,
            lay,
            disc_index,
            scratch,
            rng,
        )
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


# --------------------------------------------------------------------------- the Python shell

VARIANT_CODES = {
    "communication_free": COMMUNICATION_FREE,
    "communicating": COMMUNICATING,
    "centralized": CENTRALIZED,
}


def make_params(task, cfg) -> RRParams:
    """Kernel parameters from a HoseTask and a LearnerConfig."""
    n = task.n_robots
    variant = VARIANT_CODES[cfg.variant]
    one_step = variant != COMMUNICATION_FREE
    authors_traces = cfg.trace_style == "authors"
    if variant == COMMUNICATION_FREE:
        trace_decay = cfg.gamma * cfg.lam if authors_traces else cfg.gamma**n * cfg.lam
    else:
        trace_decay = cfg.gamma * cfg.lam
    exploration = {"softmax": SOFTMAX, "epsilon": EPSILON_GREEDY}[cfg.exploration]
    temp0, temp_min = (
        (cfg.tau0, cfg.tau_min) if exploration == SOFTMAX else (cfg.epsilon0, cfg.epsilon_min)
    )
    return RRParams(
        variant=variant,
        vetoes=cfg.uses_vetoes,
        alpha=cfg.alpha,
        gamma=cfg.gamma,
        bootstrap_discount=cfg.gamma if (one_step or cfg.bootstrap == "step") else cfg.gamma**n,
        lam=cfg.lam,
        trace_init=cfg.lam if authors_traces else 1.0,
        trace_decay=trace_decay,
        max_traces=cfg.max_traces,
        watkins=cfg.watkins,
        exploration=exploration,
        temp0=temp0,
        temp_min=temp_min,
        n_episodes=cfg.episodes,
        veto_threshold=cfg.veto_threshold,
        optimistic=cfg.optimistic,
        update_on_failure=cfg.update_on_failure,
        goal_bootstrap=cfg.goal_bootstrap,
        lowest_ties=cfg.tie_break == "lowest",
        model_slots=1 if task.slip == 0.0 else N_ACTIONS,
    )


class RoundRobinLearner(TrainingRecord):
    """A D-RR-QL-family learner: per-robot sparse tables (one table when centralized), the MSAV
    modules, traces, the learned model and the tip-cell record. Robot i's state is its own rows
    of every array (``robot_arrays``), so each robot can be saved, loaded and run on its own."""

    FORMAT_VERSION = 1

    def __init__(self, task, cfg, rows: int = 4096) -> None:
        self.task, self.cfg = task, cfg
        self.params = make_params(task, cfg)
        n = task.n_robots
        owners = 1 if self.params.variant == CENTRALIZED else n
        k = self.params.model_slots
        self.table = SparseTable(
            owners,
            {
                "q": ((N_ACTIONS,), "float64", 0.0),
                "flags": ((), "int8", 0),
                "model_next": ((N_ACTIONS, k), "int64", -1),
                "model_count": ((N_ACTIONS, k), "int32", 0),
                "model_reward": ((N_ACTIONS, k), "float32", 0.0),
            },
            rows=rows,
        )
        self.vetoes = new_vetoes(task)
        self.trace_pair = np.zeros((owners, cfg.max_traces), dtype=np.int64)
        self.trace_e = np.zeros((owners, cfg.max_traces))
        self.trace_len = np.zeros(owners, dtype=np.int64)
        self._new_record(task)

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        """Run training episodes first_episode … last_episode − 1 in the kernel."""
        task, t = self.task, self.table
        headroom = task.max_cycles * task.n_robots + 2
        episode = first_episode
        while episode < last_episode:
            t.reserve(headroom)
            episode = train_episodes(
                task.layout, task.disc_index, task.start_vertices, self.params, episode, last_episode, rng,
                t.keys, t.rowmap, t.size, t["q"], t["flags"], t["model_next"], t["model_count"], t["model_reward"],
                self.vetoes.fails, self.vetoes.tries, self.trace_pair, self.trace_e, self.trace_len,
                self.tip_seen, self.counters,
            )  # fmt: skip

    def evaluate_round_robin(
        self, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy round-robin episode: (discounted return, outcome code, local moves)."""
        t, task = self.table, self.task
        return evaluate_round_robin(
            task.layout, task.disc_index, task.start_vertices, self.params, max_cycles, rng,
            t.keys, t.rowmap, t["q"], t["flags"], self.vetoes.fails, self.vetoes.tries,
        )  # fmt: skip

    def q_values(self, robot: int, positions) -> np.ndarray:
        """Q_i(s, ·) of robot i at positions (zeros for an unvisited state)."""
        code = self.task.encode(positions)
        key = code * self.task.n_robots + robot if self.params.variant == CENTRALIZED else code
        owner = 0 if self.params.variant == CENTRALIZED else robot
        row = self.table.row(owner, key)
        return self.table["q"][owner, row].copy() if row >= 0 else np.zeros(N_ACTIONS)

    def visited_states(self) -> int:
        """Rows in all tables together."""
        return int(self.table.size.sum())

    def nbytes(self) -> int:
        """Bytes of every array the learner holds."""
        extra = self.trace_pair.nbytes + self.trace_e.nbytes + self.tip_seen.nbytes
        return self.table.nbytes() + self.vetoes.fails.nbytes + self.vetoes.tries.nbytes + extra

    def evaluate_composed(self, max_steps: int, rng: np.random.Generator) -> tuple[float, int, int]:
        """One episode of the composed joint policy (Eq. 15): (return, outcome code, joint steps)."""
        from ..compose import evaluate_composed, message_buffers

        t, task = self.table, self.task
        return evaluate_composed(
            task.layout, task.disc, task.disc_index, task.start_vertices, self.params, max_steps, rng,
            t.keys, t.rowmap, t["q"], t["flags"], t["model_next"], t["model_count"], t["model_reward"],
            self.vetoes.fails, self.vetoes.tries, message_buffers(task),
        )  # fmt: skip

    POLICIES = ("round_robin", "composed")

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy evaluation episode of ``policy`` (round_robin or composed)."""
        if policy == "round_robin":
            return self.evaluate_round_robin(max_cycles, rng)
        if policy == "composed":
            return self.evaluate_composed(max_cycles, rng)
        raise ValueError(f"policy: {policy!r} is not allowed; choose round_robin or composed")

    # ------------------------------------------------------------------ save / load

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the learner, each robot's (owner's) part under its own prefix."""
        out: dict[str, np.ndarray] = {"format_version": np.array(self.FORMAT_VERSION)}
        for owner in range(self.table.owners):
            out.update(self.table.owner_arrays(owner, prefix=f"owner{owner}."))
            out[f"owner{owner}.trace_pair"] = self.trace_pair[owner]
            out[f"owner{owner}.trace_e"] = self.trace_e[owner]
            out[f"owner{owner}.trace_len"] = self.trace_len[owner : owner + 1]
        for robot in range(self.task.n_robots):
            out[f"robot{robot}.veto_fails"] = self.vetoes.fails[robot]
            out[f"robot{robot}.veto_tries"] = self.vetoes.tries[robot]
        out["tip_seen"] = self.tip_seen
        out["counters"] = self.counters
        return out

    def load_state_arrays(self, arrays) -> None:
        """Restore what :meth:`state_arrays` gave; training then continues exactly where it stopped."""
        version = int(arrays["format_version"])
        if version != self.FORMAT_VERSION:
            raise ValueError(
                f"format_version: {version} is not supported (expected {self.FORMAT_VERSION})"
            )
        for owner in range(self.table.owners):
            self.table.load_owner(owner, arrays, prefix=f"owner{owner}.")
            self.trace_pair[owner] = arrays[f"owner{owner}.trace_pair"]
            self.trace_e[owner] = arrays[f"owner{owner}.trace_e"]
            self.trace_len[owner] = int(arrays[f"owner{owner}.trace_len"][0])
        for robot in range(self.task.n_robots):
            self.vetoes.fails[robot] = arrays[f"robot{robot}.veto_fails"]
            self.vetoes.tries[robot] = arrays[f"robot{robot}.veto_tries"]
        self.tip_seen[:] = arrays["tip_seen"]
        self.counters[:] = arrays["counters"]
