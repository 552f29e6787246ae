"""Tests of drrql.limits: exact agreement with a plain recursive expectimax over positions (pure
Python, HoseTask.local_move / HoseTask.move for the rules) on tiny tasks, the slip-free limit
against the BFS optimum on both sides of the boundary, monotonicity in the slip, input checks,
and (slow) the paper task's figures."""

from __future__ import annotations

import itertools
import json
from functools import cache

import numpy as np
import pytest

from drrql import HoseTask
from drrql.limits import (
    MAX_JOINT_ROBOTS,
    LimitResult,
    MemoryBudgetError,
    main,
    success_limit,
    success_limits,
)
from drrql.search import fewest_joint_steps, fewest_round_robin_moves

ONE_ROBOT = """
.....
.G...
..S..
...1.
.....
"""
TWO_ROBOTS = """
.....
.G...
..S1.
...2.
.....
"""
THREE_ROBOTS = """
.......
.......
..G....
...S1..
.....2.
....3..
.......
"""


def tiny(text: str, **fields) -> HoseTask:
    fields.setdefault("max_segment", 2.0)
    return HoseTask.from_map(text, **fields)


def slip_probability(p: float, commanded: int, executed: int) -> float:
    return (1.0 - p + p / 5.0) if executed == commanded else p / 5.0


def expectimax_round_robin(task: HoseTask, cycles: int) -> tuple[list[float], list[float]]:
    """(V_{cN}(start) for c = 0 … cycles, value of each first command) by plain recursion."""
    n, p = task.n_robots, task.slip

    @cache
    def move(pos, robot, b):
        res = task.local_move(np.array(pos), robot, b)
        return res.outcome, tuple(map(tuple, res.positions.tolist()))

    def q(pos, turn, left, a):
        total = 0.0
        for b in range(5):
            outcome, new = move(pos, turn, b)
            if outcome == "goal":
                u = 1.0
            elif outcome != "ok":
                u = 0.0
            else:
                u = value(new, (turn + 1) % n, left - 1)
            total += slip_probability(p, a, b) * u
        return total

    @cache
    def value(pos, turn, left):
        if left == 0:
            return 0.0
        return max(q(pos, turn, left, a) for a in range(5))

    start = tuple(task.start)
    curve = [value(start, 0, c * n) for c in range(cycles + 1)]
    return curve, [q(start, 0, cycles * n, a) for a in range(5)]


def expectimax_joint(task: HoseTask, steps: int) -> list[float]:
    """V_k(start) for k = 0 … steps, every robot commanding and slipping each step."""
    n, p = task.n_robots, task.slip
    joint = list(itertools.product(range(5), repeat=n))

    @cache
    def move(pos, b):
        res = task.move(np.array(pos), list(b))
        return res.outcome, tuple(map(tuple, res.positions.tolist()))

    @cache
    def value(pos, left):
        if left == 0:
            return 0.0
        u = {}
        for b in joint:
            outcome, new = move(pos, b)
            u[b] = 1.0 if outcome == "goal" else 0.0 if outcome != "ok" else value(new, left - 1)
        best = 0.0
        for a in joint:
            total = 0.0
            for b in joint:
                prob = 1.0
                for r in range(n):
                    prob *= slip_probability(p, a[r], b[r])
                total += prob * u[b]
            best = max(best, total)
        return best

    start = tuple(task.start)
    return [value(start, k) for k in range(steps + 1)]


# --------------------------------------------------------------------------- against brute force


@pytest.mark.parametrize(
    ("text", "cycles", "slip"),
    [(ONE_ROBOT, 5, 0.2), (TWO_ROBOTS, 6, 0.2), (TWO_ROBOTS, 7, 0.5), (THREE_ROBOTS, 6, 0.2)],
)
def test_round_robin_matches_expectimax(text, cycles, slip):
    task = tiny(text, slip=slip)
    res = success_limit(task, cycles)
    curve, first = expectimax_round_robin(task, cycles)
    assert 0.0 < res.probability < 1.0
    assert res.probability == pytest.approx(curve[-1], abs=1e-12)
    assert res.by_cycle == pytest.approx(curve, abs=1e-12)
    assert res.first_action_values == pytest.approx(first, abs=1e-12)
    assert res.first_action == int(np.argmax(res.first_action_values))
    assert res.horizon_moves == cycles * task.n_robots


def test_round_robin_without_crossing_check_matches_expectimax():
    task = tiny(THREE_ROBOTS, slip=0.3, check_crossing=False)
    res = success_limit(task, 5)
    assert res.probability == pytest.approx(expectimax_round_robin(task, 5)[0][-1], abs=1e-12)


@pytest.mark.parametrize(("text", "steps", "slip"), [(ONE_ROBOT, 5, 0.2), (TWO_ROBOTS, 5, 0.3)])
def test_joint_matches_expectimax(text, steps, slip):
    task = tiny(text, slip=slip)
    res = success_limit(task, steps, mode="joint")
    curve = expectimax_joint(task, steps)
    assert 0.0 < res.probability < 1.0
    assert res.by_cycle == pytest.approx(curve, abs=1e-12)
    assert len(res.first_action) == task.n_robots
    assert res.first_action_values is None


def test_a_longer_horizon_extends_the_curve():
    """The depth-limited updates of a short horizon give the same curve as a long one's prefix."""
    task = tiny(TWO_ROBOTS, slip=0.2)
    short, long = success_limit(task, 6), success_limit(task, 40)
    assert short.cut_by_horizon and not long.cut_by_horizon
    assert long.by_cycle[:7] == pytest.approx(short.by_cycle, abs=1e-15)
    assert long.reachable_nodes > short.reachable_nodes
    assert all(b >= a for a, b in itertools.pairwise(long.by_cycle))


def test_dense_and_hashed_index_agree():
    task = tiny(THREE_ROBOTS, slip=0.1)
    dense, hashed = success_limit(task, 12, dense=True), success_limit(task, 12, dense=False)
    assert dense.dense_index and not hashed.dense_index
    assert dense.reachable_nodes == hashed.reachable_nodes
    assert dense.by_cycle == hashed.by_cycle


# --------------------------------------------------------------------------- no slip: the optimum


@pytest.mark.parametrize("text", [ONE_ROBOT, TWO_ROBOTS, THREE_ROBOTS])
def test_no_slip_is_certain_exactly_when_the_optimum_fits(text):
    task = tiny(text)
    best = fewest_round_robin_moves(task).cycles
    assert best >= 2
    fits, short = success_limit(task, best), success_limit(task, best - 1)
    assert fits.probability == 1.0
    assert short.probability == 0.0 and short.first_action is None
    assert fits.by_cycle == tuple([0.0] * best + [1.0])
    assert success_limit(task, best + 3).by_cycle == tuple([0.0] * best + [1.0] * 4)


def test_joint_no_slip_is_certain_exactly_when_the_optimum_fits():
    task = tiny(TWO_ROBOTS)
    best = fewest_joint_steps(task).length
    assert success_limit(task, best, mode="joint").probability == 1.0
    assert success_limit(task, best - 1, mode="joint").probability == 0.0


# --------------------------------------------------------------------------- monotone in the slip


def test_monotone_non_increasing_in_slip():
    task = tiny(THREE_ROBOTS)
    slips = [0.0, 0.01, 0.05, 0.1, 0.2, 0.4, 0.7, 1.0]
    values = [r.probability for r in success_limits(task, slips, 10)]
    assert values[0] == 1.0
    assert all(b <= a for a, b in itertools.pairwise(values)), values
    assert values[-1] > 0.0  # a random walk gets there sometimes
    for p, v in zip(slips, values, strict=True):  # the shared search gives the single answers
        assert success_limit(task.replace(slip=p), 10).probability == v


# --------------------------------------------------------------------------- inputs and limits


def test_bad_arguments_are_named():
    task = tiny(ONE_ROBOT)
    with pytest.raises(ValueError, match="^task:"):
        success_limit("paper")
    with pytest.raises(ValueError, match="^eval_cycles:"):
        success_limit(task, 0)
    with pytest.raises(ValueError, match="^eval_cycles:"):
        success_limit(task, True)
    with pytest.raises(ValueError, match="^mode:"):
        success_limit(task, mode="concurrent")
    with pytest.raises(ValueError, match="^memory_budget:"):
        success_limit(task, memory_budget=0)
    with pytest.raises(ValueError, match="^dense:"):
        success_limit(task, dense="yes")
    with pytest.raises(ValueError, match=r"^slips\[1\]:"):
        success_limits(task, [0.1, 1.5])
    with pytest.raises(ValueError, match="^slips:"):
        success_limits(task, [])


def test_memory_budget_is_enforced():
    task = tiny(THREE_ROBOTS)
    with pytest.raises(MemoryBudgetError, match="memory_budget"):
        success_limit(task, 20, memory_budget=2_000, dense=False)
    with pytest.raises(MemoryBudgetError, match="dense"):
        success_limit(task, 20, memory_budget=2_000, dense=True)


def test_joint_refuses_large_tasks():
    five = HoseTask(start=((1, 0), (2, 0), (3, 0), (4, 0), (5, 0)), goal=(0, 3))
    assert five.n_robots > MAX_JOINT_ROBOTS
    with pytest.raises(ValueError, match="^mode: 'joint' is limited"):
        success_limit(five, mode="joint")
    with pytest.raises(MemoryBudgetError, match="round_robin"):
        success_limit(HoseTask(slip=0.05), mode="joint")  # the paper's task: 49^4 states


def test_result_is_json_friendly_and_cli_runs(capsys):
    res = success_limit(tiny(TWO_ROBOTS, slip=0.1), 6)
    assert isinstance(res, LimitResult)
    assert json.loads(json.dumps(res.to_dict()))["by_cycle"][-1] == res.probability
    assert "by_cycle" not in res.to_dict(curve=False)
    assert main(["--eval-cycles", "1", "--slip", "0.1", "--no-curve"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["slip_0.1"]["probability"] == 0.0  # the tip is 11 cells from the goal


def test_cli_refuses_joint_over_the_budget_before_any_work(capsys):
    """The paper's task in joint mode needs 13.5 GiB (every code reachable): refused at once
    with the default 4 GiB, naming the budget and the way out, exit 1 (a budget passed); a bad
    budget is a bad argument, exit 2."""
    assert main(["--mode", "joint", "--slip", "0.1"]) == 1
    err = capsys.readouterr().err
    assert "memory_budget" in err and "round_robin" in err
    assert main(["--mode", "joint", "--memory-budget-gb", "0"]) == 2
    assert "memory_budget" in capsys.readouterr().err


# --------------------------------------------------------------------------- the paper's task


@pytest.mark.slow
def test_paper_task_figures():
    """99.1 % at slip 0.05 and 95.7 % at slip 0.1 (crossing check on, 120 cycles): ~40–70 s on 2 cores."""
    low, high = success_limits(HoseTask(), [0.05, 0.1], 120)
    assert round(100 * low.probability, 1) == 99.1
    assert round(100 * high.probability, 1) == 95.7
    assert not low.cut_by_horizon
    assert low.by_cycle[10] == 0.0 < low.by_cycle[11]  # the optimum: 11 cycles
