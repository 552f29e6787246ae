"""Coordinated RL (docs/spec.md §2): edge factors on the hose chain, variable elimination.

**Coordinated RL (C-RL)** — Guestrin, Lagoudakis & Parr (2002), "Coordinated reinforcement
learning", ICML 2002, pp. 227–234. The joint value is a sum of factors over a coordination graph
E (default: the chain of hose neighbours (i, i+1); any list of edges — in fact any factor scopes,
each a tuple of distinct robots — may be given; a robot in no factor gets a unary factor Q_i(s, a_i),
so N = 1 is the single factor Q_1(s, a_1)):

    Q(s, a) = Σ_{e ∈ E} Q_e(s, a_e)
    δ = r + γ^N max_a' Q(s', a') − Q(s, a)        (r − Q(s, a) at a terminal step)
    Q_e(s, a_e) ← Q_e(s, a_e) + α δ               for every factor e (the shared global TD error)

max_a' by exact variable elimination (:class:`VEPlan`) over the graph, written for general graphs:
variables are eliminated one at a time in a given order (default: greedy min-degree, which on the
chain eliminates robot 1, 2, …), each elimination building a max-marginal factor over the
eliminated variable's neighbours (scopes of any size, as elimination creates them) and a table of
best responses; the joint action is recovered by a backward pass. Soft-Max exploration samples
the joint action *exactly* from p(a) ∝ exp(Q(s, a)/τ) by the same elimination in the (log-sum-exp,
sum-product) semiring followed by backward sampling — no 5^N enumeration; ε-greedy uses a uniform
joint action or the VE greedy action. The greedy evaluation uses VE (max-sum). Deviations: the
factors are tabular in the full state code (Guestrin et al. use linear value functions over state
features; the paper's baselines use the offsets only); every factor moves by αδ, so Q(s, a) moves
by |E|·α·δ; greedy ties inside VE are broken in the backward pass variable by variable (lowest
action, or uniformly among the tied values of that variable with ``tie_break = "random"``), which
yields *a* maximizer, not necessarily the lowest joint index. The authors' code used a depth-first
pass instead of VE (docs/spec.md §2.8); this is VE as the paper describes it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from ...constants import GOAL, N_ACTIONS, OK
from ...errors import ConfigError
from ...explore import SOFTMAX, schedule
from ...rules import copy_vertices, encode_state, joint_move_into, reward_of
from ...tables import SparseTable, find_or_insert, find_row
from ..base import LOCAL_MOVES, mark_tip
from ..variable_elimination import (
    VEPlan,
    factor_entry,
    factored_value,
    ve_argmax,
    ve_argmax_random,
    ve_logsumexp,
    ve_max,
    ve_sample,
)
from .base import JointLearner, note_goal, slip_all


@njit(cache=True)
def train_coordinated(
    lay, disc_index, start, p, first_episode, last_episode, rng,
    keys, rowmap, size, q, fscope, steps, smap, final, ws, choice, xd, vals, tip_seen, counters,
):  # fmt: skip
    """Coordinated-RL episodes (one owner; a row holds every factor of a state); see
    :func:`train_team`."""
    n = lay.n_robots
    n_factors = fscope.shape[0] - n
    n_init = q.shape[2]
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
            if p.exploration == SOFTMAX:
                ve_logsumexp(
                    values, 1.0 / temperature, n_init, fscope, steps, smap, final, ws, choice,
                    xd, vals,
                )  # fmt: skip
                ve_sample(fscope, steps, smap, ws, xd, vals, actions, rng)
            elif rng.random() < temperature:
                for i in range(n):
                    actions[i] = rng.integers(0, N_ACTIONS)
            else:
                ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals)
                if p.lowest_ties:
                    ve_argmax(fscope, steps, choice, xd, actions)
                else:
                    ve_argmax_random(fscope, steps, smap, ws, xd, vals, actions, rng)
            slip_all(actions, executed, lay, rng)
            outcome, bits = joint_move_into(verts, executed, lay, new)
            reward = reward_of(outcome, bits, lay)
            counters[LOCAL_MOVES] += n
            target = reward
            next_row = -1
            if outcome == OK:
                next_row, _ = find_or_insert(
                    keys, rowmap, size, 0, encode_state(new, lay, disc_index)
                )
                target += p.discount * ve_max(
                    q[0, next_row], n_init, fscope, steps, smap, final, ws, choice, xd, vals
                )
            step = p.alpha * (target - factored_value(values, fscope, n_factors, actions))
            for f in range(n_factors):
                values[factor_entry(fscope, f, actions)] += step
            if outcome != OK:
                if outcome == GOAL:
                    note_goal(episode, counters)
                    mark_tip(new, lay, tip_seen, counters)
                break
            copy_vertices(new, verts)
            row = next_row
            mark_tip(verts, lay, tip_seen, counters)
    return last_episode


@njit(cache=True)
def evaluate_coordinated(
    lay, disc_index, start, p, max_steps, rng, keys, rowmap, q,
    fscope, steps, smap, final, ws, choice, xd, vals,
):  # fmt: skip
    """Greedy C-RL episode: the VE joint action (ties lowest). (return, outcome, joint steps)."""
    n = lay.n_robots
    n_init = q.shape[2]
    zeros = np.zeros(n_init)
    verts = start.copy()
    new = np.empty_like(start)
    actions = np.empty(n, dtype=np.int64)
    executed = np.empty(n, dtype=np.int64)
    ret, discount, outcome, steps_done = 0.0, 1.0, OK, 0
    for _ in range(max_steps):
        row = find_row(keys, rowmap, 0, encode_state(verts, lay, disc_index))
        values = q[0, row] if row >= 0 else zeros
        ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals)
        ve_argmax(fscope, steps, choice, xd, actions)
        slip_all(actions, executed, lay, rng)
        outcome, bits = joint_move_into(verts, executed, lay, new)
        ret += discount * reward_of(outcome, bits, lay)
        discount *= p.discount
        steps_done += 1
        if outcome != OK:
            break
        copy_vertices(new, verts)
    return ret, outcome, steps_done


def chain_edges(n_robots: int) -> tuple[tuple[int, int], ...]:
    """The coordination graph of hose neighbours: edges (i, i + 1), 0-based."""
    return tuple((i, i + 1) for i in range(n_robots - 1))


class CoordinatedRLearner(JointLearner):
    """Coordinated RL (Guestrin, Lagoudakis & Parr 2002); see the module docstring.

    ``edges``: the coordination graph as factor scopes over 0-based robots (pairs, or any tuples
    of distinct robots); default ``cfg.coordination_edges`` when the config has that field, else
    the chain :func:`chain_edges`. A robot in no factor gets a unary factor. ``order``: the
    elimination order (default min-degree).
    """

    NAME = "coordinated-rl"

    def __init__(
        self,
        task,
        cfg,
        edges: Sequence[Sequence[int]] | None = None,
        order: Sequence[int] | None = None,
    ) -> None:
        self.plan = self._plan(task, cfg, edges, order)
        super().__init__(task, cfg)

    @classmethod
    def check(cls, task, cfg) -> None:
        """Refuse, by name, a config this learner cannot run (the coordination graph too), before
        any table is made."""
        super().check(task, cfg)
        cls._plan(task, cfg, None, None)

    @staticmethod
    def _plan(task, cfg, edges, order) -> VEPlan:
        """The elimination plan of the factor graph (``edges``, else the config's, else the chain),
        each edge checked."""
        n = task.n_robots
        if edges is None:
            edges = cfg.coordination_edges
        edges = chain_edges(n) if edges is None else edges
        scopes: list[tuple[int, ...]] = []
        for e, scope in enumerate(edges):
            s = tuple(sorted(int(v) for v in scope))
            if not s or len(set(s)) != len(s) or not all(0 <= v < n for v in s):
                raise ConfigError(
                    "coordination_edges",
                    f"edge {e} = {tuple(scope)} is not allowed; need distinct robots in 0 … {n - 1}",
                )
            if s in scopes:
                raise ConfigError("coordination_edges", f"edge {s} is given twice")
            scopes.append(s)
        covered = {v for s in scopes for v in s}
        scopes += [(v,) for v in range(n) if v not in covered]
        try:
            return VEPlan(n, scopes, order)
        except ValueError as err:
            raise ConfigError("coordination_order", str(err)) from None

    @property
    def scopes(self) -> tuple[tuple[int, ...], ...]:
        """The factor scopes (edges, plus unary factors of uncovered robots)."""
        return self.plan.scopes

    def _build(self) -> SparseTable:
        return SparseTable(
            1,
            {"q": ((self.plan.n_init,), "float64", 0.0)},
            rows=self._initial_rows(8 * self.plan.n_init),
        )

    def _plan_arrays(self):
        pl = self.plan
        return pl.fscope, pl.steps, pl.smap, pl.final, pl.ws, pl.choice, pl.xd, pl.vals

    def _train_kernel(self, first, last, rng):
        task, t = self.task, self.table
        return train_coordinated(
            task.layout, task.disc_index, task.start_vertices, self.params, first, last, rng,
            t.keys, t.rowmap, t.size, t["q"], *self._plan_arrays(), self.tip_seen, self.counters,
        )  # fmt: skip

    def _evaluate_kernel(self, max_steps, rng):
        task, t = self.task, self.table
        return evaluate_coordinated(
            task.layout, task.disc_index, task.start_vertices, self.params, max_steps, rng,
            t.keys, t.rowmap, t["q"], *self._plan_arrays(),
        )  # fmt: skip

    def nbytes(self) -> int:
        return super().nbytes() + self.plan.nbytes()

    def factor_values(self, positions) -> np.ndarray:
        """The flat row of every factor's values at positions (zeros when unvisited)."""
        row = self.table.row(0, self.task.encode(positions))
        return self.table["q"][0, row].copy() if row >= 0 else np.zeros(self.plan.n_init)

    def _extra_arrays(self) -> dict[str, np.ndarray]:
        return {"graph.fscope": self.plan.fscope[: len(self.plan.scopes)]}

    def _check_extra(self, arrays) -> None:
        saved = np.asarray(arrays["graph.fscope"])
        if not np.array_equal(saved, self.plan.fscope[: len(self.plan.scopes)]):
            raise ValueError("graph.fscope: the saved coordination graph differs from this one")
