"""Team-QL (docs/spec.md §2): one Q over states × 5^N joint actions.

**Team-QL** — Littman (2001), "Value-function reinforcement learning in Markov games",
Cognitive Systems Research 2(1):55–66 (team games). One table over states × 5^N joint actions
(a = Σ_i a_i·5^i, robot 1 least significant), rows allocated when a state is first seen:

    Q(s, a) ← Q(s, a) + α [r + γ^N max_a' Q(s', a') − Q(s, a)]          (r alone at a terminal step)

Soft-Max over the 5^N joint values (stable: exp((Q − max Q)/τ)) or ε-greedy (a uniform joint action
= each robot uniform). Deviations: none beyond the shared conventions.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ...constants import GOAL, N_ACTIONS, OK
from ...explore import LOWEST_TIES, schedule
from ...rules import copy_vertices, encode_state, joint_move_into, reward_of
from ...tables import SparseTable, find_or_insert, find_row
from ..base import LOCAL_MOVES, mark_tip
from .base import JointLearner, decode_joint, joint_select, note_goal, row_greedy, row_max, slip_all


@njit(cache=True)
def train_team(
    lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, tip_seen, counters,
):  # fmt: skip
    """Team-QL episodes first_episode … last_episode − 1; returns the next episode to run
    (early when the table may not hold another episode's rows: grow and call again)."""
    n = lay.n_robots
    row_capacity = min(q.shape[1], keys.shape[1] // 2)
    verts = np.empty_like(start)
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    for episode in range(first_episode, last_episode):
        if size.max() + lay.max_cycles + 2 > row_capacity:
            return episode
        temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
        copy_vertices(start, verts)
        row, _ = find_or_insert(keys, rowmap, size, 0, encode_state(verts, lay, disc_index))
        mark_tip(verts, lay, tip_seen, counters)
        for _ in range(lay.max_cycles):
            values = q[0, row]
            joint = joint_select(values, p.exploration, temperature, rng, p.lowest_ties)
            decode_joint(joint, actions)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            if outcome != OK:
                values[joint] += p.alpha * (reward - values[joint])
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            next_row, _ = find_or_insert(keys, rowmap, size, 0, encode_state(new, lay, disc_index))
            target = reward + p.discount * row_max(q[0, next_row])
            values[joint] += p.alpha * (target - values[joint])
            copy_vertices(new, verts)
            row = next_row
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_team(lay, disc_index, start, p, max_steps, rng, keys, rowmap, q):
    """One greedy Team-QL episode (ties lowest, no learning): (return, outcome, joint steps)."""
    n = lay.n_robots
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        row = find_row(keys, rowmap, 0, encode_state(verts, lay, disc_index))
        joint = row_greedy(q[0, row], rng, LOWEST_TIES) if row >= 0 else 0
        decode_joint(joint, actions)
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps


class TeamQLearner(JointLearner):
    """Team-QL (Littman 2001): one Q(s, a) over 5^N joint actions; see the module docstring."""

    NAME = "team-ql"

    def _build(self) -> SparseTable:
        n_joint = N_ACTIONS**self.task.n_robots
        return SparseTable(
            1, {"q": ((n_joint,), "float64", 0.0)}, rows=self._initial_rows(8 * n_joint)
        )

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_team(
            task.layout, task.disc_index, task.start_vertices, self.params, first, last, rng,
            t.keys, t.rowmap, t.size, t["q"], self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_team(
            task.layout, task.disc_index, task.start_vertices, self.params, max_steps, rng,
            t.keys, t.rowmap, t["q"],
        )  # fmt: skip

    def q_values(self, positions) -> np.ndarray:
        """Q(s, ·) over the 5^N joint actions (zeros for an unvisited state)."""
        row = self.table.row(0, self.task.encode(positions))
        q = self.table["q"]
        return q[0, row].copy() if row >= 0 else np.zeros(q.shape[2])
