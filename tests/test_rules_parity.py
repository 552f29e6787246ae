"""Parity of the compiled rules with the slow pure-Python reference, and property tests.

The reference (tests/reference_rules.py) was written separately from the specification's §1 alone (docs/spec.md §1). Here the two
are run side by side on more than 10^5 random local and joint moves over several layouts
(N = 1 … 6, other L, grids and sources), from reachable states and from arbitrary ones, and every
violation class must be met on the way.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_rules import reference_flags, reference_move

from drrql import VIOLATION_NAMES, HoseTask
from drrql.constants import NONE

LAYOUTS = {
    "paper": HoseTask(),
    "paper-no-crossing": HoseTask(check_crossing=False),
    "n1": HoseTask(half_width=3, start=[(1, 1)], goal=(-2, 0), max_segment=1.5),
    "n2-small": HoseTask(half_width=4, start=[(1, 0), (2, 1)], goal=(-3, 3), max_segment=2.5),
    "n3-rect": HoseTask(
        half_width=6,
        half_height=4,
        source=(1, -1),
        start=[(2, -1), (3, 0), (3, 2)],
        goal=(-4, 3),
        max_segment=3.0,
    ),
    "n5": HoseTask(
        half_width=7, start=[(1, 1), (2, 3), (4, 2), (5, 4), (3, 5)], goal=(-5, -5), max_segment=4.0
    ),
    "n6": HoseTask(
        start=[(0, 2), (2, 3), (3, 1), (5, 2), (6, 4), (4, 6)], goal=(-6, 0), max_segment=3.2
    ),
}
MOVES_PER_LAYOUT = 16_000  # 7 layouts: > 10^5 moves in all


def reference_task(task: HoseTask) -> dict:
    return dict(
        half_width=task.half_width,
        half_height=task.half_height,
        source=task.source,
        goal=task.goal,
        max_segment=task.max_segment,
        check_crossing=task.check_crossing,
    )


def random_cells(task: HoseTask, rng: np.random.Generator) -> list[tuple[int, int]]:
    """Arbitrary on-grid positions near the source (often violating: that is the point)."""
    spread = int(np.ceil(task.max_segment)) + 1
    cells = []
    for _ in range(task.n_robots):
        x = int(
            np.clip(
                task.source[0] + rng.integers(-spread, spread + 1) * 2,
                -task.half_width,
                task.half_width,
            )
        )
        y = int(
            np.clip(
                task.source[1] + rng.integers(-spread, spread + 1) * 2,
                -task.half_height,
                task.half_height,
            )
        )
        cells.append((x, y))
    return cells


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_kernel_matches_reference_on_random_moves(name):
    task = LAYOUTS[name]
    ref = reference_task(task)
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    n = task.n_robots
    seen = {c: 0 for c in VIOLATION_NAMES} | {"ok": 0, "goal": 0}
    pos = [tuple(c) for c in task.start]
    for step in range(MOVES_PER_LAYOUT):
        if step % 50 == 0 and rng.random() < 0.3:
            pos = random_cells(task, rng)  # an arbitrary, maybe invalid, state now and then
        if rng.random() < 0.5:
            actions = [NONE] * n
            actions[int(rng.integers(n))] = int(rng.integers(5))
        else:
            actions = [int(a) for a in rng.integers(0, 5, size=n)]
        got = task.move(pos, actions)
        want_pos, want_outcome, want_violations = reference_move(pos, actions, **ref)
        context = (name, pos, actions)
        assert [tuple(map(int, p)) for p in got.positions] == want_pos, context
        assert (got.outcome, got.violations) == (want_outcome, want_violations), context
        seen[want_outcome] += 1
        for v in want_violations:
            seen[v] += 1
        if step % 10 == 0 and all(task.in_grid(c) for c in pos):
            robot = int(rng.integers(n))
            assert task.obstacle_flags(pos, robot) == reference_flags(pos, robot, **ref), context
        on_grid = all(task.in_grid(c) for c in want_pos)
        pos = want_pos if want_outcome == "ok" and on_grid else [tuple(c) for c in task.start]
    must_see = [c for c in VIOLATION_NAMES if task.check_crossing or c != "hose_crossing"]
    if n == 1:
        must_see.remove("collision")  # one robot cannot collide
        if "hose_crossing" in must_see:
            must_see.remove("hose_crossing")  # one segment cannot cross itself
    assert all(seen[c] > 0 for c in must_see), seen
    assert seen["ok"] > 0


# ------------------------------------------------------------------ property tests


def valid_states(task: HoseTask):
    """Hypothesis strategy: states reached by a random walk of non-violating local moves."""

    @st.composite
    def walk(draw):
        pos = task.start_positions
        for _ in range(draw(st.integers(0, 60))):
            robot = draw(st.integers(0, task.n_robots - 1))
            result = task.local_move(pos, robot, draw(st.integers(0, 4)))
            if result.outcome == "ok":
                pos = result.positions
        return pos

    return walk()


PAPER = LAYOUTS["paper"]


@settings(max_examples=300, deadline=None)
@given(valid_states(PAPER))
def test_none_everywhere_never_violates(pos):
    result = PAPER.move(pos, [NONE] * PAPER.n_robots)
    assert result.violations == () and result.outcome in ("ok", "goal")
    assert np.array_equal(result.positions, pos)


@settings(max_examples=300, deadline=None)
@given(valid_states(PAPER), st.integers(0, 3))
def test_flags_agree_with_the_single_move(pos, robot):
    flags = PAPER.obstacle_flags(pos, robot)
    for d in range(4):
        result = PAPER.local_move(pos, robot, d)
        assert flags[d] == bool({"collision", "hose_crossing"} & set(result.violations))


@settings(max_examples=300, deadline=None)
@given(valid_states(PAPER), st.integers(0, 3), st.integers(0, 4))
def test_round_robin_move_is_the_joint_move_with_none_elsewhere(pos, robot, action):
    actions = [NONE] * PAPER.n_robots
    actions[robot] = action
    local, joint = PAPER.local_move(pos, robot, action), PAPER.move(pos, actions)
    assert np.array_equal(local.positions, joint.positions)
    assert (local.outcome, local.violations, local.reward) == (
        joint.outcome,
        joint.violations,
        joint.reward,
    )


@settings(max_examples=300, deadline=None)
@given(valid_states(PAPER))
def test_state_code_round_trips(pos):
    code = PAPER.encode(pos)
    assert 0 <= code < PAPER.n_states
    assert np.array_equal(PAPER.decode(code), pos)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, LAYOUTS["n3-rect"].n_states - 1))
def test_code_to_positions_to_code(code):
    task = LAYOUTS["n3-rect"]
    pos = task.decode(code)
    offsets = np.diff(np.vstack([task.source, pos]), axis=0)
    assert np.all((offsets**2).sum(axis=1) <= task.max_segment**2)
    if all(task.in_grid(c) for c in pos):
        assert task.encode(pos) == code


MIRROR = {0: 0, 1: 3, 2: 2, 3: 1, 4: 4}  # x → −x swaps right and left


@settings(max_examples=300, deadline=None)
@given(valid_states(PAPER), st.lists(st.integers(0, 4), min_size=4, max_size=4))
def test_rules_are_mirror_symmetric(pos, actions):
    """Reflecting the whole task in x = 0 (goal and robots; the source is on the axis) reflects
    every outcome: no rule prefers a side."""
    mirrored = PAPER.replace(
        goal=(-PAPER.goal[0], PAPER.goal[1]), start=[(-x, y) for x, y in PAPER.start]
    )
    flip = np.array([-1, 1])
    a = PAPER.move(pos, actions)
    b = mirrored.move(pos * flip, [MIRROR[x] for x in actions])
    assert np.array_equal(a.positions * flip, b.positions)
    assert (a.outcome, a.violations) == (b.outcome, b.violations)


def test_paper_disc_has_49_offsets():
    assert PAPER.n_offsets == 49 and PAPER.n_states == 49**4 == 5_764_801


@pytest.mark.parametrize("name", list(LAYOUTS))
def test_incremental_single_mover_check_matches_the_full_rules(name):
    """The learners' incremental check equals the full rule set on every move of valid states."""
    from drrql.rules import (
        local_move_into,
        obstacle_flags,
        valid_local_move_into,
        valid_obstacle_flags,
    )

    task = LAYOUTS[name]
    lay = task.layout
    rng = np.random.default_rng(zlib.crc32(name.encode()) + 1)
    verts = task.start_vertices
    full, fast = np.empty_like(verts), np.empty_like(verts)
    checked = 0
    for _ in range(700):
        for robot in range(task.n_robots):
            for action in range(5):
                a = local_move_into(verts, robot, action, lay, full)
                b = valid_local_move_into(verts, robot, action, lay, fast)
                assert a == b, (name, verts.tolist(), robot, action)
                checked += 1
            assert obstacle_flags(verts, robot, lay, full) == valid_obstacle_flags(
                verts, robot, lay, fast
            )
        robot, action = int(rng.integers(task.n_robots)), int(rng.integers(5))
        outcome, _ = local_move_into(verts, robot, action, lay, full)
        verts = full.copy() if outcome == 0 else task.start_vertices
    assert checked == 700 * task.n_robots * 5
