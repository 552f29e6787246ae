"""drrql-plus's joint planner for the composed policy under noise (docs/spec.md §6.4): values by
hand on a scripted model, and an independent value iteration over a trained one."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from drrql import HoseTask
from drrql.config import LearnerConfig
from drrql.constants import DOWN, GOAL, LEFT, N_ACTIONS, NONE, RIGHT, UP
from drrql.learners.plus import PlusLearner
from drrql.learners.plus import kernel as plus_kernel
from drrql.learners.plus.arrays import ALL_ACTIONS, TERMINAL, UNKNOWN
from drrql.learners.plus.joint_plan import (
    EXPANSION_BYTES,
    backup,
    joint_plan,
    model_step,
    node_of,
    planned_action,
    slip_mix,
)
from drrql.learners.plus.values import node_values, slip_estimate
from drrql.rules import decode_state_into, valid_obstacle_flags
from drrql.tables import find_row
from drrql.vetoes import COLLISION_MODULE, module_keys


def plus(task: HoseTask, **fields) -> PlusLearner:
    return PlusLearner(task, LearnerConfig(learner="drrql-plus", **fields))


def test_slip_mix_is_the_expectation_over_every_robots_slip():
    """Q_J(c) = Σ_b Π_k P(b_k | c_k) W(b), P(b | c) = 0.9 [b = c] + 0.02, summed out directly."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 3):
        w = rng.normal(size=N_ACTIONS**n)
        mixed = w.copy()
        slip_mix(mixed, n, 0.1)
        for c in range(N_ACTIONS**n):
            want = 0.0
            for b in range(N_ACTIONS**n):
                prob = 1.0
                for k in range(n):
                    ck, bk = c // N_ACTIONS**k % N_ACTIONS, b // N_ACTIONS**k % N_ACTIONS
                    prob *= 0.9 * (bk == ck) + 0.02
                want += prob * w[b]
            assert mixed[c] == pytest.approx(want, abs=1e-12)


def test_one_robot_plan_by_hand():
    """One robot at (1, 0), slipping 10 % of the time (p̂ = 1.25 · 8/100). Its model of the start
    s: up reached the goal (+10), down broke the hose (−1), right and none are proven safe but
    unseen, left is unproven; its modules prove nothing else, except that its collision module
    saw every move succeed with the start's flags. So, γ = γ_J:

    - at r (right of s, no row) every move but none breaks something: W_r = (−1, −1, −1, −1,
      γ V_r), so V_r = 0.92 γ V_r − 0.08, V_r = −0.08 / (1 − 0.92 γ);
    - at s, W = (10, γ V_r, −1, −1, γ V_s) and up is best: V_s = 9 + 0.02 (8 + γ V_r + γ V_s).

    The trials visit r through slips, and the values reach that fixed point."""
    task = HoseTask(half_width=3, start=[(1, 0)], goal=(1, 2), max_segment=2.0, slip=0.1)
    agent = plus(task)
    a, lay = agent.arrays(), task.layout
    verts = task.vertices(task.start)
    scratch = np.empty_like(verts)
    code = task.encode(task.start)
    root = plus_kernel.node_row(
        a, 0, verts, code, 0, agent.params, lay, task.disc_index, scratch, True
    )
    a.nxt[0, root] = (TERMINAL, UNKNOWN, TERMINAL, UNKNOWN, UNKNOWN)
    a.rew[0, root] = a.q[0, root] = (10.0, 0.0, -1.0, 0.0, 0.0)
    a.proven[0, root] = 1 << RIGHT | 1 << NONE
    a.veto_tries[0, a.veto_base[COLLISION_MODULE] + a.flags[0, root]] = 1
    a.slips[0] = (100, 8)
    p_slip = slip_estimate(a, 0)
    assert p_slip == pytest.approx(0.1)
    gamma = agent.params.joint_gamma
    v_r = -0.08 / (1 - 0.92 * gamma)
    v_s = (9 + 0.02 * (8 + gamma * v_r)) / (1 - 0.02 * gamma)
    plan = joint_plan(1, EXPANSION_BYTES)
    p = agent.params._replace(joint_trials=3000)
    prefix = np.zeros(1, dtype=np.int64)
    assert planned_action(a, plan, 0, code, prefix, ALL_ACTIONS, p, p_slip, lay) == UP
    w = [10.0, gamma * v_r, -1.0, -1.0, gamma * v_s]
    np.testing.assert_allclose(plan.scores, [0.9 * x + 0.02 * sum(w) for x in w], atol=1e-9)
    right = plus_kernel.displaced_code(a, code, 0, RIGHT)
    node_r = find_row(plan.keys, plan.rowmap, 0, right)
    assert plan.value[0, node_r] == pytest.approx(v_r, abs=1e-9)
    no_up = ALL_ACTIONS & ~(1 << UP)  # the next best allowed action
    assert planned_action(a, plan, 0, code, prefix, no_up, p, p_slip, lay) == NONE
    assert (DOWN, LEFT) == (2, 3)


def _reference_step(agent: PlusLearner, i: int, code: int, mover: int, b: int):
    """Robot i's model of one move, written out in Python: (next code or None, reward)."""
    task, a, lay = agent.task, agent.arrays(), agent.task.layout
    n = task.n_robots
    row = agent.table.row(i, code * n + mover)
    if row >= 0 and int(a.nxt[i, row, b]) == TERMINAL:
        return None, float(a.rew[i, row, b])
    if row >= 0 and int(a.nxt[i, row, b]) != UNKNOWN:
        return int(a.code[i, int(a.nxt[i, row, b])]), 0.0
    verts = np.empty_like(task.start_vertices)
    decode_state_into(code, lay, task.disc, verts)
    if row >= 0:  # the proven set as the robot last saw the node
        proven = int(a.proven[i, row]) >> b & 1
    else:
        fails = a.veto_fails if mover == i else a.team_fails[i]
        tries = a.veto_tries if mover == i else a.team_tries[i]
        flags = valid_obstacle_flags(verts, mover, lay, np.empty_like(verts))
        keys = module_keys(verts, mover, flags, lay, task.disc_index, a.veto_base)
        proven = b == NONE or all(tries[mover, k, b] > fails[mover, k, b] for k in keys)
    if not proven:
        return None, lay.violation_reward
    moved = plus_kernel.displaced_code(a, code, mover, b)
    if moved < 0:
        return None, lay.violation_reward
    if mover == n - 1 and b != NONE:
        dx, dy = {UP: (0, 1), RIGHT: (1, 0), DOWN: (0, -1), LEFT: (-1, 0)}[b]
        x, y = int(verts[n, 0]) + dx, int(verts[n, 1]) + dy
        if (x + task.half_width) * (2 * task.half_height + 1) + y + task.half_height == int(
            a.goal_cell[i]
        ):
            return None, lay.goal_reward
    return moved, 0.0


def _reference_values(
    agent: PlusLearner, i: int, states: set[int], sweeps: int
) -> dict[int, float]:
    """V_J of ``states`` by value iteration over robot i's model, every other state held at its
    V_0: each executed joint action walked through :func:`_reference_step` (a move its
    collision module does not prove safe at the step's start a violation), every slip
    combination weighed explicitly."""
    task, a, lay, p = agent.task, agent.arrays(), agent.task.layout, agent.params
    n, gamma, p_slip = task.n_robots, p.joint_gamma, slip_estimate(a, i)
    outcomes = list(itertools.product(range(N_ACTIONS), repeat=n))

    def collision_proven(code: int) -> list[set[int]]:
        start = np.empty_like(task.start_vertices)
        decode_state_into(code, lay, task.disc, start)
        out = []
        for k in range(n):
            fails = a.veto_fails if k == i else a.team_fails[i]
            tries = a.veto_tries if k == i else a.team_tries[i]
            key = a.veto_base[COLLISION_MODULE] + valid_obstacle_flags(start, k, lay, np.empty_like(start))  # fmt: skip
            out.append({NONE} | {b for b in range(N_ACTIONS - 1) if tries[k, key, b] > fails[k, key, b]})  # fmt: skip
        return out

    chains: dict[int, dict[tuple[int, ...], tuple[int | None, float]]] = {}
    ends = set()
    for code in states:
        proven = collision_proven(code)
        chains[code] = {}
        for bs in outcomes:
            state, ret = code, 0.0
            for k, b in enumerate(bs):
                nxt, reward = (
                    _reference_step(agent, i, state, k, b)
                    if b in proven[k]
                    else (None, lay.violation_reward)
                )
                if nxt is None:
                    ret = reward * gamma**k
                    break
                state = nxt
            chains[code][bs] = (nxt, ret)
            ends.add(nxt)
    value = {}
    for code in states | (ends - {None}):
        row = agent.table.row(i, code * n)
        value[code] = float(node_values(a, i, row, p, p_slip, lay)[0]) if row >= 0 else 0.0
    for _ in range(sweeps):
        for code in sorted(states):
            chain = chains[code]
            w = {bs: ret + (gamma**n * value[nxt] if nxt is not None else 0.0) for bs, (nxt, ret) in chain.items()}  # fmt: skip
            best = -np.inf
            for c in outcomes:
                total = 0.0
                for bs in outcomes:
                    prob = 1.0
                    for bk, ck in zip(bs, c, strict=True):
                        prob *= (1 - p_slip) * (bk == ck) + p_slip / N_ACTIONS
                    total += prob * w[bs]
                best = max(best, total)
            value[code] = best
    return value


def test_planner_values_are_the_value_iteration_of_its_model():
    """Two robots trained under slip 0.1. Each robot's trials from the start expand the nodes
    its greedy plans and their slips reach; value iteration of its own model over those nodes
    (every other node held at its V_0; the chains written out in Python, every slip combination
    summed) is the fixed point of its backups over them, and the trials have come close to it
    at the start, where its choice is the best command. (With every node's flags known,
    ``sensed_flags = false``, so that the model proves teammates' moves and the trials reach
    far; by default a teammate's unseen moves are violations to it and they barely leave the
    start.)"""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    agent = plus(task, sensed_flags=False)
    agent.train(0, 200, np.random.default_rng(7))
    a, lay = agent.arrays(), task.layout
    assert a.slips[:, 1].min() > 0 and a.goal_cell.min() >= 0  # noise and the goal were seen
    code = int(task.encode(task.start))
    for i in range(task.n_robots):
        plan = joint_plan(task.n_robots, EXPANSION_BYTES)
        p = agent.params._replace(joint_trials=3000)
        p_slip = slip_estimate(a, i)
        prefix = np.zeros(task.n_robots, dtype=np.int64)
        action = planned_action(a, plan, i, code, prefix, ALL_ACTIONS, p, p_slip, lay)
        best = int(np.argmax(plan.scores))
        assert action == best // N_ACTIONS**i % N_ACTIONS
        if i > 0:  # told robot 0's command c0, it picks the best command c0 + 5 k
            for c0 in range(N_ACTIONS):
                prefix[0] = c0
                told = planned_action(
                    a, plan, i, code, prefix, ALL_ACTIONS, p._replace(joint_trials=0), p_slip, lay
                )
                assert told == int(np.argmax(plan.scores[c0::N_ACTIONS]))
        expanded = {int(plan.code[i, k]): k for k in range(int(plan.size[i])) if plan.place[i, k] >= 0}  # fmt: skip
        assert len(expanded) > 5
        want = _reference_values(agent, i, set(expanded), sweeps=300)
        root = expanded[code]
        assert plan.value[i, root] == pytest.approx(want[code], abs=1e-3)
        for _ in range(300):
            for k in expanded.values():
                backup(a, plan, i, k, p, p_slip, lay)
        for state, k in expanded.items():
            assert plan.value[i, k] == pytest.approx(want[state], abs=1e-6)


def test_model_step_follows_the_entries_seen():
    """Where robot i saw a move, the model gives what it saw, whatever its vetoes say."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    agent = plus(task)
    agent.train(0, 50, np.random.default_rng(2))
    a, lay = agent.arrays(), task.layout
    verts, scratch = np.empty_like(task.start_vertices), np.empty_like(task.start_vertices)
    checked = 0
    for row in range(int(a.size[0])):
        for b in range(N_ACTIONS):
            nxt = int(a.nxt[0, row, b])
            if nxt == UNKNOWN:
                continue
            code, turn = int(a.code[0, row]), int(a.turn[0, row])
            got = model_step(a, 0, code, turn, b, agent.params, lay, verts, scratch)
            if nxt == TERMINAL:
                assert (got[0], got[2]) == (-1, True) and got[1] == pytest.approx(a.rew[0, row, b])
            else:
                assert got == (int(a.code[0, nxt]), 0.0, False)
            checked += 1
    assert checked > 100


def test_the_planner_needs_noise():
    """Without noise no robot sees its action slip and none plans: the composed policy's
    evaluations are Eq. 15's, whatever ``joint_trials`` says."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40)  # fmt: skip
    runs = []
    for trials in (0, 30):
        agent = plus(task, joint_trials=trials)
        agent.train(0, 100, np.random.default_rng(7))
        rng = np.random.default_rng(1)
        runs.append([agent.evaluate("composed", 40, rng) for _ in range(5)])
    assert runs[0] == runs[1]


def test_planned_evaluations_repeat_from_a_fresh_planner():
    """The planner's generator starts anew with its values (at every change of the model): the
    same tables and evaluation stream give the same composed episodes (with every node's flags
    known: with sensed flags the planner is off)."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    agent = plus(task, joint_trials=10, sensed_flags=False)
    agent.train(0, 200, np.random.default_rng(7))
    runs = []
    for _ in range(2):
        agent.models_changed()
        rng = np.random.default_rng(4)
        runs.append([agent.evaluate("composed", 40, rng) for _ in range(5)])
    assert runs[0] == runs[1]
    planned = agent.joint_plan()
    assert int(planned.places_used.sum()) > 0  # it did plan
    agent.train(200, 205, np.random.default_rng(8))  # training changes the model: a new planner
    fresh = agent.joint_plan()
    assert fresh is not planned
    assert int(fresh.size.sum()) == 0 and int(fresh.places_used.sum()) == 0
    assert fresh.rng.tolist() == joint_plan(task.n_robots, 0).rng.tolist()


def test_without_vetoes_the_planner_is_off():
    """The planner's proofs of safety are the veto modules': without vetoes the composed
    policy is Eq. 15's under slip too (with them, its trials would count every move as a
    violation, and the robots would wait until a slip broke the hose)."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    runs = []
    for trials in (0, 30):
        agent = plus(task, vetoes=False, joint_trials=trials)
        agent.train(0, 300, np.random.default_rng(7))
        rng = np.random.default_rng(1)
        runs.append([agent.evaluate("composed", 40, rng) for _ in range(10)])
        assert int(agent.joint_plan().places_used.sum()) == 0
    assert runs[0] == runs[1]
    assert sum(outcome == GOAL for _, outcome, _ in runs[1]) >= 5


def test_with_sensed_flags_the_planner_is_off():
    """The planner proves a teammate's move safe through the teammate's flags; with flags known
    only where sensed it would count every teammate move it has not seen as a violation, so
    the composed policy is Eq. 15's (measured: 5–6 % composed success at slip 0.1 with the
    planner, 50–63 % without, seeds 0–2, docs/beyond_report.md)."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    runs = []
    for trials in (0, 30):
        agent = plus(task, joint_trials=trials)
        agent.train(0, 300, np.random.default_rng(7))
        assert agent.goal_cell.min() >= 0 and agent.veto_noisy.all()  # where it would plan
        rng = np.random.default_rng(1)
        runs.append([agent.evaluate("composed", 40, rng) for _ in range(10)])
        assert int(agent.joint_plan().places_used.sum()) == 0
    assert runs[0] == runs[1]


def test_the_planner_stops_where_the_joint_commands_explode():
    """Up to six robots (a backup costs 5^N); seven compose by Eq. 15."""
    six = HoseTask(start=[(1, 2), (3, 1), (2, 3), (2, 5), (4, 6), (6, 5)])
    assert plus(six).params.joint_trials == 30
    seven = HoseTask(start=[(k, 0) for k in range(1, 8)])
    assert plus(seven).params.joint_trials == 0


def test_a_new_node_starts_at_the_robots_round_robin_value():
    """V_0 = V^e of robot i's row of (s, turn 0), 0 where it has none."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    agent = plus(task)
    agent.train(0, 100, np.random.default_rng(7))
    a, lay, p = agent.arrays(), task.layout, agent.params
    plan = joint_plan(task.n_robots, EXPANSION_BYTES)
    code = int(task.encode(task.start))
    p_slip = slip_estimate(a, 0)
    node = node_of(a, plan, 0, code, p, p_slip, lay)
    row = agent.table.row(0, code * task.n_robots)
    assert plan.value[0, node] == node_values(a, 0, row, p, p_slip, lay)[0]
    unseen = next(c for c in range(10**6) if agent.table.row(0, c * task.n_robots) < 0)
    assert plan.value[0, node_of(a, plan, 0, unseen, p, p_slip, lay)] == 0.0


def test_the_retired_lookahead_field():
    """A config saved with ``joint_lookahead`` (an earlier version's) loads without it; a new
    config naming it is an error that names the field and its replacement."""
    from drrql.config import RunConfig
    from drrql.errors import ConfigError

    saved = RunConfig.from_overrides({"learner": "drrql-plus"}).to_dict()
    saved["learner"]["joint_lookahead"] = 2
    assert RunConfig.from_dict(saved).learner.joint_trials == 30
    with pytest.raises(ConfigError, match="joint_lookahead.*joint_trials"):
        RunConfig.from_overrides({"learner": "drrql-plus", "joint_lookahead": 2})
