"""Tests of drrql.search: optima known by hand, replay of the returned sequences, and a slow
pure-Python breadth-first search over HoseTask.move as the reference on tiny tasks."""

from __future__ import annotations

import itertools
import math
from collections import deque

import numba
import pytest

from drrql import HoseTask
from drrql.search import (
    SearchLimitError,
    SearchResult,
    fewest_joint_steps,
    fewest_round_robin_moves,
    joint_actions,
)


def replay_round_robin(task: HoseTask, actions) -> list[str]:
    """Outcomes of replaying round-robin ``actions`` (robot t mod N at step t) from the start."""
    pos = task.start_positions
    outcomes = []
    for t, a in enumerate(actions):
        res = task.local_move(pos, t % task.n_robots, a)
        outcomes.append(res.outcome)
        assert res.bits == 0, f"step {t} violates {res.violations}"
        pos = res.positions
    return outcomes


def replay_joint(task: HoseTask, actions) -> list[str]:
    pos = task.start_positions
    outcomes = []
    for t, acts in enumerate(actions):
        res = task.move(pos, acts)
        outcomes.append(res.outcome)
        assert res.bits == 0, f"step {t} violates {res.violations}"
        pos = res.positions
    return outcomes


def assert_valid(task: HoseTask, rr: SearchResult, joint: SearchResult) -> None:
    """Both results replay to the goal in exactly ``length`` moves, violating nothing."""
    assert rr.kind == "round_robin" and joint.kind == "joint"
    for res, replay in ((rr, replay_round_robin), (joint, replay_joint)):
        if not res.reachable:
            assert res.length == -1 and res.actions == ()
            continue
        assert len(res.actions) == res.length
        outcomes = replay(task, res.actions)
        assert outcomes == ["ok"] * (res.length - 1) + ["goal"]
    if rr.reachable:
        assert rr.cycles == math.ceil(rr.length / task.n_robots)
    assert joint.cycles is None
    # A round-robin move is the joint move with `none` for all but the mover, so a round-robin
    # sequence is a joint one: joint steps ≤ round-robin moves. Not the converse: a joint move
    # may have no sequential realization, so nothing is asserted about joint steps vs cycles.
    if rr.reachable:
        assert joint.reachable and joint.length <= rr.length


# --------------------------------------------------------------------------- the reference


def python_bfs_round_robin(task: HoseTask) -> int:
    """Fewest local moves by BFS over (positions, turn) with HoseTask.local_move; −1 if none."""
    n = task.n_robots
    start = (tuple(map(tuple, task.start_positions.tolist())), 0)
    seen = {start}
    queue = deque([(start, 0)])
    while queue:
        (pos, turn), depth = queue.popleft()
        for a in range(5):
            res = task.local_move(pos, turn, a)
            if res.outcome == "goal":
                return depth + 1
            if res.outcome != "ok":
                continue
            node = (tuple(map(tuple, res.positions.tolist())), (turn + 1) % n)
            if node not in seen:
                seen.add(node)
                queue.append((node, depth + 1))
    return -1


def python_bfs_joint(task: HoseTask) -> int:
    """Fewest joint steps by BFS over positions with HoseTask.move; −1 if none."""
    start = tuple(map(tuple, task.start_positions.tolist()))
    seen = {start}
    queue = deque([(start, 0)])
    all_actions = list(itertools.product(range(5), repeat=task.n_robots))
    while queue:
        pos, depth = queue.popleft()
        for acts in all_actions:
            res = task.move(pos, acts)
            if res.outcome == "goal":
                return depth + 1
            if res.outcome != "ok":
                continue
            node = tuple(map(tuple, res.positions.tolist()))
            if node not in seen:
                seen.add(node)
                queue.append((node, depth + 1))
    return -1


# --------------------------------------------------------------------------- known by hand


def test_one_robot_three_cells():
    task = HoseTask(half_width=5, start=((1, 0),), goal=(4, 0), max_segment=10.0)
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert (rr.length, rr.cycles, rr.reachable) == (3, 3, True)
    assert rr.actions == (1, 1, 1)
    assert (joint.length, joint.reachable) == (3, True)
    assert joint.actions == ((1,), (1,), (1,))
    assert_valid(task, rr, joint)


def test_tip_needs_robot_one_first():
    # L = 2: the tip at (3, 0) cannot reach (4, 0) before robot 1 leaves (1, 0).
    task = HoseTask(half_width=5, start=((1, 0), (3, 0)), goal=(4, 0), max_segment=2.0)
    assert task.local_move(task.start_positions, 1, 1).outcome == "overstretch"
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert (rr.length, rr.cycles) == (2, 1)
    assert rr.actions == (1, 1)
    assert joint.length == 1 and joint.actions == ((1, 1),)
    assert_valid(task, rr, joint)


def test_tip_waits_a_cycle():
    # Robot 1 cannot move right at first (robot 2 is there): it waits, the tip moves, then robot
    # 1 follows and the tip moves again: 4 local moves (2 cycles); jointly both move twice.
    task = HoseTask(half_width=5, start=((1, 0), (2, 0)), goal=(4, 0), max_segment=2.0)
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert (rr.length, rr.cycles) == (4, 2)
    assert rr.actions[1::2] == (1, 1)  # the tip moves right on both of its turns
    assert rr.actions[2] == 1  # robot 1 follows in between
    assert joint.length == 2
    assert_valid(task, rr, joint)


@pytest.mark.parametrize("check_crossing", [True, False])
def test_goal_beyond_total_hose_length_is_unreachable(check_crossing):
    # N · L = 4 < 5 = the goal's distance from the source.
    task = HoseTask(
        half_width=6,
        start=((1, 0), (2, 0)),
        goal=(5, 0),
        max_segment=2.0,
        check_crossing=check_crossing,
    )
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    for res in (rr, joint):
        assert (res.reachable, res.length, res.actions) == (False, -1, ())
        assert res.states_expanded > 1
    assert rr.cycles is None
    assert_valid(task, rr, joint)


def test_sparse_visited_set_agrees_with_dense():
    task = HoseTask(half_width=3, start=((1, 0), (1, 1)), goal=(-2, -1), max_segment=2.0)
    for search in (fewest_round_robin_moves, fewest_joint_steps):
        dense, sparse = search(task, dense=True), search(task, dense=False)
        assert dense.length == sparse.length > 0
        assert dense.states_expanded == sparse.states_expanded
        assert dense.actions == sparse.actions


def test_result_independent_of_threads_and_skipping():
    task = HoseTask(half_width=4, start=((1, 0), (1, 1), (2, 2)), goal=(-2, -1), max_segment=2.0)
    for search in (fewest_round_robin_moves, fewest_joint_steps):
        base = search(task, skip_seen=False)
        threads = numba.get_num_threads()
        numba.set_num_threads(1)
        try:
            single = search(task)
        finally:
            numba.set_num_threads(threads)
        for other in (single, search(task, dense=False)):
            assert other.length == base.length > 0
            assert other.states_expanded == base.states_expanded
            assert other.actions == base.actions


def test_node_limit_raises():
    task = HoseTask(half_width=6, start=((1, 0), (2, 0)), goal=(5, 0), max_segment=2.0)
    with pytest.raises(SearchLimitError, match="max_nodes"):
        fewest_round_robin_moves(task, max_nodes=10)
    with pytest.raises(SearchLimitError, match="max_nodes"):
        fewest_joint_steps(task, max_nodes=10, dense=False)


def test_joint_action_order():
    joint = joint_actions(2)
    assert joint.shape == (25, 2)
    assert joint[1].tolist() == [1, 0] and joint[5].tolist() == [0, 1]


def test_result_to_dict_is_json_friendly():
    task = HoseTask(half_width=5, start=((1, 0), (3, 0)), goal=(4, 0), max_segment=2.0)
    d = fewest_joint_steps(task).to_dict()
    assert d["actions"] == [[1, 1]] and d["kind"] == "joint" and d["cycles"] is None


# --------------------------------------------------------------------------- against the reference

REFERENCE_TASKS = {
    # Two robots must fold the hose round the source to bring the tip behind it.
    "two_round_source": dict(half_width=2, start=((1, 0), (2, 0)), goal=(-2, 0), max_segment=2.0),
    "two_diagonal": dict(half_width=2, start=((0, 1), (1, 2)), goal=(1, -2), max_segment=1.5),
    "three_tight": dict(
        half_width=2, half_height=1, start=((1, 0), (1, 1), (2, 1)), goal=(-1, -1), max_segment=1.5
    ),
}


@pytest.mark.parametrize("check_crossing", [True, False])
@pytest.mark.parametrize("name", sorted(REFERENCE_TASKS))
def test_against_python_bfs(name, check_crossing):
    task = HoseTask(**REFERENCE_TASKS[name], check_crossing=check_crossing)
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert rr.length == python_bfs_round_robin(task)
    assert joint.length == python_bfs_joint(task)
    assert_valid(task, rr, joint)


def test_joint_moves_reach_what_round_robin_cannot():
    # With the crossing check, no sequence of single moves in this 5 × 3 grid folds the hose to
    # the goal, but moving the robots together (follow-the-leader) does it in 5 joint steps.
    task = HoseTask(**REFERENCE_TASKS["three_tight"], check_crossing=True)
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert not rr.reachable and rr.length == -1
    assert joint.reachable and joint.length == 5


@pytest.mark.slow
def test_paper_task_round_robin_meets_the_manhattan_bound():
    # The tip is 4 + 7 = 11 cells from the goal and moves on every N-th local move only, so no
    # sequence is shorter than 4 · 11 = 44 local moves; the search finds one that long.
    task = HoseTask()  # (without the crossing check: also 44, in ~10 s more)
    rr = fewest_round_robin_moves(task)
    assert (rr.length, rr.cycles) == (44, 11)
    assert replay_round_robin(task, rr.actions)[-1] == "goal"
