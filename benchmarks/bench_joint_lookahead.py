"""How far a composition that values joint steps could take drrql-plus's composed policy.

A diagnostic, not a learner: it trains ``drrql-plus`` under slip, then plays two joint policies
on the same learned tables, each over the same ``--rollouts`` episodes (rng 12345):

- ``composed``: the shipped composition (Eq. 15 over each robot's round-robin values);
- ``lookahead``: at each joint step, the joint action maximizing the expected value of the step
  under the slip model, Σ_E P(E | A) · W(E) over the 5^N executed joint actions E, with the true
  rules for each outcome (``joint_move_into``): W = the violation reward on a UTS, the goal
  reward on the goal, else γ_p^N · V^e of the next state at robot 1's turn from robot 1's table
  (0 where it has no row). It knows the slip probability and the rules, which the learner does
  not: an upper bound on what a one-step joint lookahead over these values could do.

Prints one JSON object. Run:
``python benchmarks/bench_joint_lookahead.py [--seeds 0 1 2] [--slips 0.05 0.1] [--episodes 10000]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from numba import njit

from drrql.config import RunConfig
from drrql.constants import GOAL, N_ACTIONS, OK
from drrql.learners.plus.values import node_values, slip_estimate
from drrql.limits import contract_slips
from drrql.protocol import train
from drrql.rules import copy_vertices, encode_state, joint_move_into, slip_action
from drrql.tables import find_row


@njit(cache=True)
def _step_values(verts, lay, disc_index, p, a, values, executed, new):
    """W(E) of every executed joint action E (base-5 digits, robot 1 least significant)."""
    n = lay.n_robots
    gamma_n = p.plan_gamma**n
    for e in range(values.shape[0]):
        x = e
        for r in range(n):
            executed[r] = x % N_ACTIONS
            x //= N_ACTIONS
        outcome, bits = joint_move_into(verts, executed, lay, new)
        if bits:
            values[e] = lay.violation_reward
        elif outcome == GOAL:
            values[e] = lay.goal_reward
        else:
            row = find_row(a.keys, a.rowmap, 0, encode_state(new, lay, disc_index) * n)
            v = node_values(a, 0, row, p, slip_estimate(a, 0), lay)[0] if row >= 0 else 0.0
            values[e] = gamma_n * v


@njit(cache=True)
def lookahead_episode(lay, disc_index, start, p, a, max_steps, rng):
    """One episode of the lookahead joint policy: (outcome, joint steps)."""
    n = lay.n_robots
    verts, new = start.copy(), np.empty_like(start)
    executed = np.empty(n, dtype=np.int64)
    values = np.empty(N_ACTIONS**n)
    for step in range(max_steps):
        _step_values(verts, lay, disc_index, p, a, values, executed, new)
        contract_slips(values, n, 1.0 - lay.slip, lay.slip / N_ACTIONS)  # Σ_E P(E | A) W(E)
        best = np.argmax(values)  # the first maximum: ties to the lowest joint action
        for r in range(n):
            executed[r] = slip_action(best % N_ACTIONS, lay, rng)
            best //= N_ACTIONS
        outcome, _ = joint_move_into(verts, executed, lay, new)
        if outcome != OK:
            return outcome, step + 1
        copy_vertices(new, verts)
    return OK, max_steps


def one_case(seed: int, slip: float, episodes: int, rollouts: int) -> dict:
    cfg = RunConfig.from_overrides(
        {"learner": "drrql-plus", "episodes": episodes, "slip": slip}
        | {"eval_every": episodes, "eval_start": episodes, "eval_episodes": 1}
    )
    learner = train(cfg, seed, progress=False).learner
    task, cap = learner.task, cfg.learner.eval_cycles
    rng = np.random.default_rng(12345)
    composed = [learner.evaluate("composed", cap, rng)[1] == GOAL for _ in range(rollouts)]
    rng = np.random.default_rng(12345)
    t0 = time.perf_counter()
    arrays = learner.arrays()
    played = [
        lookahead_episode(
            task.layout, task.disc_index, task.start_vertices, learner.params, arrays, cap, rng
        )
        for _ in range(rollouts)
    ]
    steps = [s for outcome, s in played if outcome == GOAL]
    return {
        "seed": seed,
        "slip": slip,
        "episodes": episodes,
        "composed_success": sum(composed) / rollouts,
        "lookahead_success": len(steps) / rollouts,
        "lookahead_median_steps": float(np.median(steps)) if steps else None,
        "lookahead_seconds": time.perf_counter() - t0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--slips", type=float, nargs="+", default=[0.05, 0.1])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--rollouts", type=int, default=200)
    args = parser.parse_args()
    cases = [
        one_case(seed, slip, args.episodes, args.rollouts)
        for slip in args.slips
        for seed in args.seeds
    ]
    print(json.dumps({"benchmark": "bench_joint_lookahead", "cases": cases}, indent=1))


if __name__ == "__main__":
    main()
