"""Independent learners (docs/spec.md §2): Distributed Q-learning and hysteretic Q-learning.


**Distributed Q-learning (D-QL)** — Lauer & Riedmiller (2000), "An algorithm for distributed
reinforcement learning in cooperative multi-agent systems", ICML 2000, pp. 535–542. Robot i keeps
Q_i(s, a_i), initialized to 0, and a policy table π_i(s) (−1 = not yet set):

    Q_i(s, a_i) ← max{Q_i(s, a_i), r + γ^N max_a' Q_i(s', a')}             (no α: deterministic rule)
    π_i(s) ← a_i   only when max_a Q_i(s, a) strictly increased by that update

(their policy rule; the max increases only when the new Q_i(s, a_i) exceeds the old maximum, and
then a_i is the argmax). Each robot explores on its own: Soft-Max over Q_i(s, ·), or ε-greedy whose
greedy part is π_i(s) (while π_i(s) is unset, the argmax of Q_i(s, ·) with ties broken by
``tie_break``).
The greedy joint policy is (π_1(s), …, π_N(s)), an unset π_i(s) (equivalently Q_i(s, ·) all 0, see
below) read as the lowest-index argmax of Q_i(s, ·), i.e. ``up``. The update rule itself is
:func:`dql_update`, which the tests also drive on the climbing game.

*Guarantees on this task.* Lauer & Riedmiller prove, for deterministic cooperative multi-agent
MDPs with Q_i initialized to a lower bound (0 with non-negative rewards) and every (s, a) tried
infinitely often, that Q_i(s, a_i) converges to max_{a: a_i} Q*(s, a) and the π rule makes the
joint policy optimal (the strict-improvement rule resolves coordination among equally good joint
actions, since all robots see the same transitions). Here, with ``slip = 0``, the task is a
deterministic cooperative MDP with absorbing terminal states (goal, UTS), which the proof admits,
and truncation bootstraps, so the values are those of the untruncated task. Rewards are not
non-negative (−1 on a UTS), but a target below the initial 0 is never applied, so Q_i converges
to max(0, max_{a: a_i} Q*(s, a)): wherever the goal is reachable (V*(s) > 0) the limit and the
greedy joint policy are optimal; from states with V* ≤ 0 (every continuation fails) all values
stay 0 and π is the arbitrary ``up`` — harmless, as no policy does better there. What does *not*
hold: (1) with ``slip > 0`` the task is stochastic and the max rule keeps the luckiest outcome
ever seen: values overestimate and the convergence result is void (Lauer & Riedmiller say so
themselves); (2) the infinite-visits assumption: a finite n_e with decaying Soft-Max/ε-greedy
explores nowhere near every (s, a) of 49^N · 5 pairs; until a training episode reaches the goal
every Q_i stays exactly 0 (failures teach D-QL nothing), so on the paper's task it may never leave
the arbitrary initial policy; (3) the guarantee is asymptotic — no rate.

**Hysteretic Q-learning** — Matignon, Laurent & Le Fort-Piat (2007), "Hysteretic Q-learning: an
algorithm for decentralized reinforcement learning in cooperative multi-agent teams", IROS 2007,
pp. 64–69. Independent learners Q_i(s, a_i) with two rates:

    δ_i = r + γ^N max_a' Q_i(s', a') − Q_i(s, a_i)        (r − Q_i(s, a_i) at a terminal step)
    Q_i(s, a_i) ← Q_i(s, a_i) + α δ_i  if δ_i ≥ 0,  else + β δ_i,   β < α

β is ``cfg.hysteretic_beta`` when the LearnerConfig has that field, else α/10 [ours]; β = α is plain
independent Q-learning (Claus & Boutilier 1998). Each robot explores on its own (Soft-Max /
ε-greedy over Q_i); the greedy joint policy is each robot's lowest argmax. The rule is
:func:`hysteretic_update`. Deviations: none beyond the shared conventions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import GOAL, N_ACTIONS, OK
from ...explore import LOWEST_TIES, SOFTMAX, greedy, schedule, select, softmax
from ...rules import copy_vertices, encode_state, joint_move_into, reward_of
from ...tables import SparseTable, find_or_insert, find_row
from ..base import LOCAL_MOVES, mark_tip
from .base import JointLearner, note_goal, row_max, slip_all


@njit(cache=True)
def dql_update(q, pi, owner, row, action, target) -> bool:
    """Lauer & Riedmiller's rule on Q_i = q[owner], π_i = pi[owner]; returns whether Q rose.

    Q_i(s, a) ← max(Q_i(s, a), target); π_i(s) ← a only when max_b Q_i(s, b) strictly increased.
    """
    if target > q[owner, row, action]:
        old_max = row_max(q[owner, row])
        q[owner, row, action] = target
        if target > old_max:
            pi[owner, row] = action
        return True
    return False


@njit(cache=True)
def hysteretic_update(q, owner, row, action, target, alpha, beta) -> float:
    """Matignon et al.'s rule: δ = target − Q; Q += α δ if δ ≥ 0 else β δ. Returns δ."""
    delta = target - q[owner, row, action]
    if delta >= 0.0:
        q[owner, row, action] += alpha * delta
    else:
        q[owner, row, action] += beta * delta
    return delta


DQL, HYSTERETIC = 0, 1


@njit(cache=True, inline="always")
def independent_action(rule, values, policy, p, temperature, rng) -> int:
    """Robot i's own training-time choice over Q_i(s, ·)."""
    if p.exploration == SOFTMAX:
        return softmax(values, p.all_actions, temperature, rng)
    if rule == DQL:
        if rng.random() < temperature:
            return rng.integers(0, N_ACTIONS)
        if policy >= 0:
            return policy
        return greedy(values, p.all_actions, rng, p.lowest_ties)
    return select(values, p.all_actions, p.exploration, temperature, rng, p.lowest_ties)


@njit(cache=True, inline="always")
def independent_update(rule, q, pi, owner, row, action, target, p):
    if rule == DQL:
        dql_update(q, pi, owner, row, action, target)
    else:
        hysteretic_update(q, owner, row, action, target, p.alpha, p.beta)


@njit(cache=True)
def train_independent(
    rule, lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, pi, tip_seen, counters,
):  # fmt: skip
    """D-QL (``rule`` DQL) or hysteretic (HYSTERETIC) episodes; see :func:`train_team`.

    Robot i owns q[i] (rows, 5) and, for D-QL, pi[i] (rows,); hysteretic passes a dummy pi.
    """
    n = lay.n_robots
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    rows = np.empty(n, dtype=np.int64)
    for episode in range(first_episode, last_episode):
        if size.max() + lay.max_cycles + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        code = encode_state(verts, lay, disc_index)
        for i in range(n):
            rows[i], _ = find_or_insert(keys, rowmap, size, i, code)
        mark_tip(verts, lay, tip_seen, counters)
        for _ in range(lay.max_cycles):
            for i in range(n):
                policy = pi[i, rows[i]] if rule == DQL else -1
                actions[i] = independent_action(rule, q[i, rows[i]], policy, p, temperature, rng)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            if outcome != OK:
                for i in range(n):
                    independent_update(rule, q, pi, i, rows[i], actions[i], reward, p)
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            code = encode_state(new, lay, disc_index)
            for i in range(n):
                next_row, _ = find_or_insert(keys, rowmap, size, i, code)
                target = reward + p.discount * row_max(q[i, next_row])
                independent_update(rule, q, pi, i, rows[i], actions[i], target, p)
                rows[i] = next_row
            copy_vertices(new, verts)
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_independent(rule, lay, disc_index, start, p, max_steps, rng, keys, rowmap, q, pi):
    """Greedy joint policy of independent learners: π_i(s) for D-QL (lowest argmax of Q_i when
    unset), the lowest argmax of Q_i for hysteretic. (return, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        code = encode_state(verts, lay, disc_index)
        for i in range(n):
            row = find_row(keys, rowmap, i, code)
            a = 0
            if row >= 0:
                a = pi[i, row] if rule == DQL else -1
                if a < 0:
                    a = greedy(q[i, row], p.all_actions, rng, LOWEST_TIES)
            actions[i] = a
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps


class _IndependentLearner(JointLearner):
    RULE = DQL
    _dummy_pi: np.ndarray  # hysteretic: a stand-in for D-QL's policy table

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_independent(
            self.RULE, task.layout, task.disc_index, task.start_vertices, self.params, first,
            last, rng, t.keys, t.rowmap, t.size, t["q"], self._pi(), self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_independent(
            self.RULE, task.layout, task.disc_index, task.start_vertices, self.params, max_steps,
            rng, t.keys, t.rowmap, t["q"], self._pi(),
        )  # fmt: skip

    def _pi(self) -> np.ndarray:
        return self._dummy_pi

    def q_values(self, robot: int, positions) -> np.ndarray:
        """Q_i(s, ·) of robot i (zeros for an unvisited state)."""
        row = self.table.row(robot, self.task.encode(positions))
        return self.table["q"][robot, row].copy() if row >= 0 else np.zeros(N_ACTIONS)


class DistributedQLearner(_IndependentLearner):
    """Distributed Q-learning (Lauer & Riedmiller 2000); see the module docstring."""

    NAME = "distributed-ql"
    RULE = DQL

    def _build(self) -> SparseTable:
        n = self.task.n_robots
        return SparseTable(
            n,
            {"q": ((N_ACTIONS,), "float64", 0.0), "pi": ((), "int8", -1)},
            rows=self._initial_rows(n * (8 * N_ACTIONS + 1)),
        )

    def _pi(self) -> np.ndarray:
        return self.table["pi"]

    def policy(self, positions) -> np.ndarray:
        """(π_1(s), …, π_N(s)); −1 where unset (the greedy policy then uses argmax Q_i)."""
        code = self.task.encode(positions)
        out = np.full(self.task.n_robots, -1, dtype=np.int64)
        for i in range(self.task.n_robots):
            row = self.table.row(i, code)
            if row >= 0:
                out[i] = self.table["pi"][i, row]
        return out


class HystereticQLearner(_IndependentLearner):
    """Hysteretic Q-learning (Matignon et al. 2007); see the module docstring."""

    NAME = "hysteretic-ql"
    RULE = HYSTERETIC

    def _beta(self, cfg) -> float:
        """β: the field (validated against α by the config), else α/10 [ours]."""
        return cfg.alpha / 10 if cfg.hysteretic_beta is None else cfg.hysteretic_beta

    def _build(self) -> SparseTable:
        n = self.task.n_robots
        self._dummy_pi = np.full((n, 1), -1, dtype=np.int8)
        return SparseTable(
            n, {"q": ((N_ACTIONS,), "float64", 0.0)}, rows=self._initial_rows(n * 8 * N_ACTIONS)
        )
