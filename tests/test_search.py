"""Tests of drrql.search: optima known by hand, replay of the returned sequences, the A*
heuristic's consistency, and a slow pure-Python breadth-first search over HoseTask.move as the
reference on tiny hand-made and random tasks."""

from __future__ import annotations

import itertools
import math
from collections import deque

import numba
import numpy as np
import pytest

from drrql import HoseTask
from drrql.constants import N_ACTIONS
from drrql.errors import ConfigError
from drrql.search import (
    SearchLimitError,
    SearchResult,
    _heuristic,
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


# --------------------------------------------------------------------------- A* against BFS


def random_task(rng: np.random.Generator) -> HoseTask:
    """A random small valid task: 1–4 robots, a grid of at most 7 × 5 cells (5 × 3 for 4 robots),
    short segments; the goal mostly within the hose's reach of the source, sometimes anywhere."""
    while True:
        n = int(rng.integers(1, 5))
        hw = int(rng.integers(1, 4 if n < 4 else 3))
        hh = int(rng.integers(1, 3 if n < 4 else 2))
        max_segment = float(rng.choice([1.0, 1.5, 2.0, 2.3]))
        cells = [(x, y) for x in range(-hw, hw + 1) for y in range(-hh, hh + 1)]
        source = cells[rng.integers(len(cells))]
        chain = [source]
        for _ in range(n):
            near = [
                c
                for c in cells
                if c not in chain[1:]
                and (c[0] - chain[-1][0]) ** 2 + (c[1] - chain[-1][1]) ** 2 <= max_segment**2
            ]
            if not near:
                break
            chain.append(near[rng.integers(len(near))])
        if len(chain) < n + 1:
            continue  # boxed in
        reach = (n * max_segment) ** 2
        goals = [
            c
            for c in cells
            if rng.random() < 0.2 or (c[0] - source[0]) ** 2 + (c[1] - source[1]) ** 2 <= reach
        ]
        try:
            return HoseTask(
                half_width=hw,
                half_height=hh,
                source=source,
                start=tuple(chain[1:]),
                goal=goals[rng.integers(len(goals))],
                max_segment=max_segment,
                check_crossing=bool(rng.integers(2)),
            )
        except ConfigError:
            continue  # the tip starts on the goal, or the start crosses itself


RANDOM_TASKS = [random_task(np.random.default_rng(seed)) for seed in range(48)]


def test_random_tasks_cover_the_cases():
    robots = {t.n_robots for t in RANDOM_TASKS}
    crossing = {t.check_crossing for t in RANDOM_TASKS}
    assert robots == {1, 2, 3, 4} and crossing == {True, False}


#: Random tasks whose reference joint BFS takes seconds (task 15: 4 robots, 9 s of the 48 tasks'
#: 12 s): run with ``-m slow``.
SLOW_RANDOM_TASKS = {15}


@pytest.mark.parametrize(
    "index",
    [
        pytest.param(i, marks=pytest.mark.slow) if i in SLOW_RANDOM_TASKS else i
        for i in range(len(RANDOM_TASKS))
    ],
)
def test_astar_equals_python_bfs_on_random_tasks(index):
    task = RANDOM_TASKS[index]
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert rr.length == python_bfs_round_robin(task), task
    assert joint.length == python_bfs_joint(task), task
    assert_valid(task, rr, joint)
    for search, res in ((fewest_round_robin_moves, rr), (fewest_joint_steps, joint)):
        for other in (search(task, dense=False), search(task, skip_seen=False)):
            assert (other.length, other.actions) == (res.length, res.actions)


def test_random_tasks_include_unreachable_goals():
    # A* must exhaust the reachable nodes to report −1, exactly as BFS does.
    rr = [fewest_round_robin_moves(t).reachable for t in RANDOM_TASKS]
    joint = [fewest_joint_steps(t).reachable for t in RANDOM_TASKS]
    assert 0 < sum(rr) < len(rr) and 0 < sum(joint) < len(joint)
    assert sum(rr) < sum(joint)  # some goals only joint moves reach


def _heuristic_is_consistent_on_a_walk(task: HoseTask, steps: int, seed: int) -> int:
    """Check h(u) ≤ 1 + h(v) on every move u → v (h = 0 on reaching the goal) along a random walk
    of valid states, round-robin and joint; return the moves checked."""
    rng = np.random.default_rng(seed)
    n, lay = task.n_robots, task.layout
    all_joint = joint_actions(n)
    pos = task.start_positions
    checked = 0
    for t in range(steps):
        turn = t % n
        verts = task.vertices(pos)
        h_rr = _heuristic(verts, True, turn, lay)
        h_joint = _heuristic(verts, False, 0, lay)
        assert h_rr >= 1 and h_joint >= 1  # the tip is never on the goal in a valid state
        for a in range(N_ACTIONS):
            res = task.local_move(pos, turn, a)
            if res.outcome in ("ok", "goal"):
                after = 0 if res.outcome == "goal" else None
                if after is None:
                    after = _heuristic(task.vertices(res.positions), True, (turn + 1) % n, lay)
                assert h_rr <= 1 + after
                checked += 1
        for acts in all_joint[rng.choice(len(all_joint), min(len(all_joint), 40), replace=False)]:
            res = task.move(pos, acts)
            if res.outcome == "ok":
                assert h_joint <= 1 + _heuristic(task.vertices(res.positions), False, 0, lay)
            elif res.outcome == "goal":
                assert h_joint <= 1
            checked += 1
        nxt = [
            r.positions
            for a in range(N_ACTIONS)
            if (r := task.local_move(pos, turn, a)).outcome == "ok"
        ]
        pos = nxt[rng.integers(len(nxt))] if nxt else task.start_positions
    return checked


@pytest.mark.parametrize("check_crossing", [True, False])
def test_heuristic_is_consistent(check_crossing):
    checked = _heuristic_is_consistent_on_a_walk(
        HoseTask(check_crossing=check_crossing), 400, seed=int(check_crossing)
    )
    for i, task in enumerate(RANDOM_TASKS[:16]):
        checked += _heuristic_is_consistent_on_a_walk(task, 60, seed=i)
    assert checked > 10_000


def test_round_robin_heuristic_counts_turns():
    # The tip (robot N) moves at local steps N − 1, 2N − 1, …: from robot 1's turn and d = 3 with
    # N = 4, the tip needs 3 + 1 + 2 · 4 = 12 local moves at least.
    task = HoseTask()
    lay = task.layout
    verts = task.vertices(((0, 1), (1, 1), (1, 0), (0, -1)))  # tip 3 cells from (−2, −2)
    assert [_heuristic(verts, True, turn, lay) for turn in range(4)] == [12, 11, 10, 9]
    assert _heuristic(verts, False, 0, lay) == 3
    assert _heuristic(task.start_vertices, True, 0, lay) == 44  # the paper task's optimum


@pytest.mark.parametrize("check_crossing", [True, False])
def test_paper_task_meets_the_manhattan_bound(check_crossing):
    # The tip is 4 + 7 = 11 cells from the goal and moves on every N-th local move only, so no
    # sequence is shorter than 4 · 11 = 44 local moves (11 joint steps); the search finds one that
    # long, and A* dives straight to it: the bound is h(start).
    task = HoseTask(check_crossing=check_crossing)
    rr, joint = fewest_round_robin_moves(task), fewest_joint_steps(task)
    assert (rr.length, rr.cycles, joint.length) == (44, 11, 11)
    assert rr.states_expanded < 1_000 and joint.states_expanded < 1_000
    assert_valid(task, rr, joint)
