"""drrql-plus's joint lookahead for the composed policy under noise (docs/spec.md §6.4):
hand-computed values on a scripted model, and an independent expectimax over a trained one."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from drrql import HoseTask
from drrql.config import LearnerConfig
from drrql.constants import DOWN, LEFT, N_ACTIONS, NONE, RIGHT, UP
from drrql.learners.plus import PlusLearner
from drrql.learners.plus import kernel as plus_kernel
from drrql.learners.plus.arrays import ALL_ACTIONS, TERMINAL, UNKNOWN
from drrql.learners.plus.joint import lookahead_action, lookahead_buffers, slip_mix
from drrql.learners.plus.values import node_values, slip_estimate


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


def test_one_robot_lookahead_by_hand():
    """One robot at (1, 0), its model of the start node: up reached the goal (+10), down broke
    the hose (−1), right and none are proven safe but unseen (none leads back to the node itself,
    right to a node without a row), left is unproven; it slips 10 % of the time (p̂ = 1.25 · 8/100).

    V^e = 0.9 · 10 + 0.02 · (10 + 0 − 1 − 1 + 0) = 9.16, and W = (10, 0, −1, −1, 0.99 V) with
    V = V^e one step ahead and V = max Q_J(·) two steps ahead; Q_J(c) = 0.9 W(c) + 0.02 Σ W."""
    task = HoseTask(half_width=3, start=[(1, 0)], goal=(1, 2), max_segment=2.0, slip=0.1)
    agent = plus(task)
    a, lay = agent.arrays(), task.layout
    verts = task.vertices(task.start)
    scratch = np.empty_like(verts)
    code = task.encode(task.start)
    root = plus_kernel.node_row(a, 0, verts, code, 0, lay, task.disc_index, scratch, True)
    a.nxt[0, root] = (TERMINAL, UNKNOWN, TERMINAL, UNKNOWN, UNKNOWN)
    a.rew[0, root] = a.q[0, root] = (10.0, 0.0, -1.0, 0.0, 0.0)
    a.proven[0, root] = 1 << RIGHT | 1 << NONE
    a.slips[0] = (100, 8)
    p_slip = slip_estimate(a, 0)
    assert p_slip == pytest.approx(0.1)
    assert node_values(a, 0, root, agent.params, p_slip, lay)[0] == pytest.approx(9.16)

    def q_j(v_next: float) -> list[float]:
        w = [10.0, 0.0, -1.0, -1.0, 0.99 * v_next]
        return [0.9 * x + 0.02 * sum(w) for x in w]

    one = q_j(9.16)
    assert one == pytest.approx([9.341368, 0.341368, -0.558632, -0.558632, 8.502928])
    two = q_j(max(one))
    for depth, want in ((1, one), (2, two)):
        p = agent.params._replace(joint_lookahead=depth)
        memo, stack, values = lookahead_buffers(1, depth, a.q.shape[1])
        prefix = np.zeros(1, dtype=np.int64)
        action = lookahead_action(
            a, 0, root, prefix, ALL_ACTIONS, p, p_slip, lay, memo[0], stack, values
        )
        assert action == UP
        assert values.tolist() == pytest.approx(want, abs=1e-12)
        no_up = ALL_ACTIONS & ~(1 << UP)  # the next best allowed action
        action = lookahead_action(a, 0, root, prefix, no_up, p, p_slip, lay, memo[0], stack, values)
        assert action == NONE
    assert (DOWN, LEFT) == (2, 3)


def _reference_values(agent: PlusLearner, i: int, root: int, depth: int) -> list[float]:
    """Q_J of every joint command at robot i's turn-0 row ``root``, ``depth`` joint steps ahead,
    by plain recursion in Python: each executed joint action walked through the model (an unseen
    entry inferred as robot i would fill it), every slip combination weighed explicitly."""
    task, a, p, lay = agent.task, agent.arrays(), agent.params, agent.task.layout
    n, gamma = task.n_robots, p.plan_gamma
    p_slip = slip_estimate(a, i)

    def unseen(row: int, b: int) -> tuple[int, float]:
        if not int(a.proven[i, row]) >> b & 1:
            return TERMINAL, lay.violation_reward
        turn = int(a.turn[i, row])
        moved = plus_kernel.displaced_code(a, int(a.code[i, row]), turn, b)
        if moved < 0:
            return UNKNOWN, 0.0
        goal = int(a.goal_cell[i])
        if goal >= 0 and turn == n - 1 and b != NONE:
            height = 2 * task.half_height + 1
            x = int(a.tip[i, row]) // height - task.half_width + (1 if b == RIGHT else -1 if b == LEFT else 0)  # fmt: skip
            y = int(a.tip[i, row]) % height - task.half_height + (1 if b == UP else -1 if b == DOWN else 0)  # fmt: skip
            if (x + task.half_width) * height + y + task.half_height == goal:
                return TERMINAL, lay.goal_reward
        key = moved * n + (turn + 1) % n
        found = agent.table.row(i, key)
        return (found, 0.0) if found >= 0 else (UNKNOWN, 0.0)

    def value(row: int, level: int) -> float:
        if level == 0:
            return float(node_values(a, i, row, p, p_slip, lay)[0])
        return max(command_values(row, level))

    def executed_return(row: int, executed: tuple[int, ...], level: int) -> float:
        ret, disc = 0.0, 1.0
        for b in executed:
            nxt, reward = int(a.nxt[i, row, b]), float(a.rew[i, row, b])
            if nxt == UNKNOWN:
                nxt, reward = unseen(row, b)
            ret += disc * reward
            if nxt < 0:
                return ret
            row, disc = nxt, disc * gamma
        return ret + disc * value(row, level - 1)

    def command_values(row: int, level: int) -> list[float]:
        """Indexed by the joint index: digit k (robot 0 fastest) is robot k's command."""
        outcomes = list(itertools.product(range(N_ACTIONS), repeat=n))  # (b_0, …, b_N−1)
        w = {b: executed_return(row, b, level) for b in outcomes}
        out = [0.0] * N_ACTIONS**n
        for c in outcomes:
            total = 0.0
            for b in outcomes:
                prob = 1.0
                for bk, ck in zip(b, c, strict=True):
                    prob *= (1 - p_slip) * (bk == ck) + p_slip / N_ACTIONS
                total += prob * w[b]
            out[sum(ck * N_ACTIONS**k for k, ck in enumerate(c))] = total
        return out

    return command_values(root, depth)


def test_lookahead_agrees_with_plain_recursion_on_a_trained_noisy_model():
    """Two robots trained under slip 0.1: at the start node and at other turn-0 nodes, each
    depth's Q_J (memo and all) equals the plain recursion, for each robot's own model."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.1)  # fmt: skip
    agent = plus(task)
    agent.train(0, 200, np.random.default_rng(7))
    a, lay = agent.arrays(), task.layout
    assert a.slips[:, 1].min() > 0 and a.goal_cell.min() >= 0  # noise and the goal were seen
    checked = 0
    for i in range(task.n_robots):
        roots = [r for r in range(int(a.size[i])) if a.turn[i, r] == 0][:: max(1, int(a.size[i]) // 40)][:4]  # fmt: skip
        for depth in (1, 2, 3):
            p = agent.params._replace(joint_lookahead=depth)
            memo, stack, values = lookahead_buffers(task.n_robots, depth, a.q.shape[1])
            for root in roots:
                prefix = np.zeros(task.n_robots, dtype=np.int64)
                lookahead_action(
                    a, i, root, prefix, ALL_ACTIONS, p, slip_estimate(a, i), lay, memo[i], stack,
                    values,
                )  # fmt: skip
                want = _reference_values(agent, i, root, depth)
                np.testing.assert_allclose(values, want, rtol=0, atol=1e-9)
                checked += 1
    assert checked == 24


def test_the_lookahead_needs_noise():
    """Without noise no robot sees its action slip and none looks ahead: the composed policy's
    evaluations are Eq. 15's, whatever ``joint_lookahead`` says."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40)  # fmt: skip
    runs = []
    for depth in (0, 2):
        agent = plus(task, joint_lookahead=depth)
        agent.train(0, 100, np.random.default_rng(7))
        rng = np.random.default_rng(1)
        runs.append([agent.evaluate("composed", 40, rng) for _ in range(5)])
    assert runs[0] == runs[1]


def test_the_depth_is_cut_where_the_joint_commands_explode():
    """N · d ≤ 12: the chosen depth on the paper's four robots, less for six and for seven."""
    four, six = HoseTask(), HoseTask(start=[(1, 2), (3, 1), (2, 3), (2, 5), (4, 6), (6, 5)])
    assert plus(four, joint_lookahead=3).params.joint_lookahead == 3
    assert plus(four).params.joint_lookahead == 2
    assert plus(six, joint_lookahead=3).params.joint_lookahead == 2
    seven = HoseTask(start=[(k, 0) for k in range(1, 8)])
    assert plus(seven).params.joint_lookahead == 1
