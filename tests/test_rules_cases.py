"""Hand-worked cases of the rules (docs/spec.md §1.3), checked on the pure-Python reference
(tests/reference_rules.py) and on the compiled kernel (through drrql.HoseTask) alike.

Every case uses the default task: grid -9..9 x -9..9, source (0,0), goal (-2,-2), L = 4.0,
crossing check on unless stated.  Configurations are written R1..R4; segment k is s_k =
[R(k-1), Rk] with R0 = source.  The expected answer in each comment was worked out by hand
before running the code.
"""

import random
from fractions import Fraction
from types import SimpleNamespace

import kernel_adapter
import pytest
from reference_rules import (
    CLASSES,
    DEFAULT_START,
    DEFAULT_TASK,
    reference_flags,
    reference_local_move,
    reference_move,
    reference_reward,
    reference_state_valid,
    segments_share_point,
)

from drrql.constants import VIOLATION_NAMES

UP, RIGHT, DOWN, LEFT, NONE = 0, 1, 2, 3, 4


@pytest.fixture(params=["reference", "kernel"])
def impl(request):
    """The implementation under test: the same four functions from either side."""
    if request.param == "reference":
        return SimpleNamespace(
            move=reference_move,
            local_move=reference_local_move,
            flags=reference_flags,
            state_valid=reference_state_valid,
        )
    return SimpleNamespace(
        move=kernel_adapter.kernel_move,
        local_move=kernel_adapter.kernel_local_move,
        flags=kernel_adapter.kernel_flags,
        state_valid=kernel_adapter.kernel_state_valid,
    )


def task(**overrides):
    t = dict(DEFAULT_TASK)
    t.update(overrides)
    return t


def local(impl, positions, robot_1based, action, **overrides):
    return impl.local_move(positions, robot_1based - 1, action, **task(**overrides))


# ---------------------------------------------------------------------------------------------
# 1. The start, nobody moves -> ok
# ---------------------------------------------------------------------------------------------


def test_start_none_everywhere_is_ok(impl):
    # s1 (0,0)-(1,2), s2 (1,2)-(3,1), s3 (3,1)-(2,3), s4 (2,3)-(2,5): lengths sqrt5, sqrt5,
    # sqrt5, 2 (all <= 4).  Non-adjacent pairs: s1 has x in [0,1] while s3 has x in [2,3] and s4
    # has x = 2; s2 meets x = 2 at y = 1.5 while s4 has y in [3,5].  Simple, in bounds, no shared
    # cell, tip (2,5) != goal -> ok, reward 0.
    new, outcome, violations = impl.move(DEFAULT_START, [NONE] * 4, **task())
    assert new == DEFAULT_START
    assert (outcome, violations) == ("ok", ())
    assert impl.state_valid(DEFAULT_START, **task()) == ()
    assert reference_reward(outcome) == 0


def test_start_flags_all_clear(impl):
    # Worked for R3 (2,3) and R4 (2,5) (the others similarly): R4 to (2,6)/(3,5)/(2,4)/(1,5) only
    # changes s4, which stays away from s1, s2; R3 up lands on (2,4), a point of its own s4
    # (attached, allowed); R3 down to (2,2): new s4 is x = 2, y in [2,5], s2 crosses x = 2 at
    # y = 1.5 -> no contact; R3 left to (1,3): new s3 lies on x + y = 4, s1 has x + y <= 3.
    # No move of any robot from the start causes collision or crossing.
    for robot in range(4):
        assert impl.flags(DEFAULT_START, robot, **task()) == (False,) * 4


# ---------------------------------------------------------------------------------------------
# 2. hose_crossing
# ---------------------------------------------------------------------------------------------

FOLD = [(0, 1), (0, 2), (1, 4), (0, 3)]


def test_fold_back_of_adjacent_segments(impl):
    # Before: s1 (0,0)-(0,1), s2 (0,1)-(0,2), s3 (0,2)-(1,4), s4 (1,4)-(0,3): valid.
    # R3 left -> (0,4).  New s3 = (0,2)-(0,4) (length 2), s4 = (0,4)-(0,3) (length 1): both on
    # x = 0, and from the joint (0,4) both go down -> s4 lies on top of s3 -> fold-back.
    # Nothing else: non-adjacent pairs (s1,s3) (s1,s4) (s2,s4) have disjoint y ranges; R3's
    # path (1,4)-(0,4) is far from s1, s2 (the old segments not attached to R3).
    # So the fold-back alone makes hose_crossing; with the switch off it is ok.
    assert impl.state_valid(FOLD, **task()) == ()
    new, outcome, violations = local(impl, FOLD, 3, LEFT)
    assert new == [(0, 1), (0, 2), (0, 4), (0, 3)]
    assert (outcome, violations) == ("hose_crossing", ("hose_crossing",))
    assert local(impl, FOLD, 3, LEFT, check_crossing=False)[1:] == ("ok", ())


LAND = [(2, 1), (3, 0), (3, 2), (3, 4)]


def test_robot_landing_on_a_segment(impl):
    # Before: s1 (0,0)-(2,1), s2 (2,1)-(3,0), s3 (3,0)-(3,2), s4 (3,2)-(3,4): valid.
    # R1 right -> (3,1), the middle of s3 (x = 3, y in [0,2]).  New s1 (0,0)-(3,1) touches
    # s3 at (3,1) (non-adjacent, |1-3| = 2); new s2 (3,1)-(3,0) folds back on s3; and R1's path
    # (2,1)-(3,1) ends on old s3, which is not attached to R1.  Lengths sqrt10, 1, 2, 2 <= 4.
    # -> hose_crossing only, reward -1.
    assert impl.state_valid(LAND, **task()) == ()
    new, outcome, violations = local(impl, LAND, 1, RIGHT)
    assert new == [(3, 1), (3, 0), (3, 2), (3, 4)]
    assert (outcome, violations) == ("hose_crossing", ("hose_crossing",))
    assert reference_reward(outcome) == -1


OVER_CELL = [(1, 0), (0, 1), (1, 2), (2, -1)]


def test_new_segment_passes_over_another_robots_cell(impl):
    # Before: s1 (0,0)-(1,0), s2 (1,0)-(0,1), s3 (0,1)-(1,2), s4 (1,2)-(2,-1).  s4 crosses
    # y = 0 at x = 5/3 (s1 has x <= 1); s2 lies on x + y = 1 which s4 meets only at (2,-1),
    # outside s2 -> valid.
    # R4 left -> (1,-1).  New s4 = (1,2)-(1,-1), length 3, runs straight through R1's cell
    # (1,0), i.e. touches s1 and s2 (both non-adjacent to s4) -> polyline not simple.
    # R4's path (2,-1)-(1,-1) is at y = -1, away from old s1..s3, so only part (a) fires.
    assert impl.state_valid(OVER_CELL, **task()) == ()
    new, outcome, violations = local(impl, OVER_CELL, 4, LEFT)
    assert new == [(1, 0), (0, 1), (1, 2), (1, -1)]
    assert (outcome, violations) == ("hose_crossing", ("hose_crossing",))


STEP_OVER = [(-1, -2), (2, -1), (1, 2), (-1, -1)]


def test_stepping_over_the_hose_without_new_polyline_crossing(impl):
    # Before: s1 (0,0)-(-1,-2), s2 (-1,-2)-(2,-1), s3 (2,-1)-(1,2), s4 (1,2)-(-1,-1).
    # (s1,s3): x ranges [-1,0] and [1,2]. (s1,s4): lines meet at t = 1 of s4 = (1,2) with s1's
    # parameter -1 -> no. (s2,s4): s4 = (-1,-1)+t(2,3), s2 = (-1,-2)+u(3,1) give u < 0 -> no.
    # Valid.  R4 right -> (0,-1).  Its path y = -1, x in [-1,0] crosses s1 (the line y = 2x) at
    # (-1/2,-1): s1 is not attached to R4 -> part (b).  The new polyline is still simple: the
    # source lies inside the triangle R3, old R4, new R4, and new s4 = (1,2)-(0,-1) misses s1
    # (meeting parameter -1) and s2 (parameter -1/4).  Lengths sqrt5, sqrt10, sqrt10, sqrt10.
    # So this is a pure "robot steps over the hose": hose_crossing, and ok with the switch off.
    assert impl.state_valid(STEP_OVER, **task()) == ()
    new, outcome, violations = local(impl, STEP_OVER, 4, RIGHT)
    assert new == [(-1, -2), (2, -1), (1, 2), (0, -1)]
    assert (outcome, violations) == ("hose_crossing", ("hose_crossing",))
    assert impl.state_valid(new, **task()) == ()  # (a) does not fire
    assert local(impl, STEP_OVER, 4, RIGHT, check_crossing=False)[1:] == ("ok", ())


# ---------------------------------------------------------------------------------------------
# 3. collision
# ---------------------------------------------------------------------------------------------

ADJ = [(1, 2), (3, 1), (2, 3), (2, 4)]  # the start with R4 one cell lower (s4 length 1)


def test_two_robots_swapping_cells(impl):
    # Joint move R3 up, R4 down: R3 (2,3)->(2,4), R4 (2,4)->(2,3): both moved, onto each other's
    # old cell -> collision.  Also hose_crossing: R4's path (2,4)-(2,3) ends at (2,3), a point of
    # old s3 = (3,1)-(2,3), which is not attached to R4 (only s4 is).  New polyline itself is
    # simple: s3 (3,1)-(2,4), s4 (2,4)-(2,3) not collinear, far from s1, s2.
    # With the switch off: collision only.
    new, outcome, violations = impl.move(ADJ, [NONE, NONE, UP, DOWN], **task())
    assert new == [(1, 2), (3, 1), (2, 4), (2, 3)]
    assert (outcome, violations) == ("collision", ("collision", "hose_crossing"))
    off = impl.move(ADJ, [NONE, NONE, UP, DOWN], **task(check_crossing=False))
    assert off[1:] == ("collision", ("collision",))


def test_two_robots_in_one_cell(impl):
    # R3 up onto R4's cell (2,4): same cell -> collision.  s4 becomes the single point (2,4),
    # which never folds back and is away from s1, s2; R3's path (2,3)-(2,4) lies on old s4,
    # attached to R3; the only non-attached old segments are s1, s2 -> collision only.
    assert local(impl, ADJ, 3, UP)[1:] == ("collision", ("collision",))
    # The reverse, R4 down onto R3's cell (2,3): collision, and the path ends on old s3 (not
    # attached to R4) -> also hose_crossing.
    assert local(impl, ADJ, 4, DOWN)[1:] == ("collision", ("collision", "hose_crossing"))
    # Flags reflect both: R3's "up" and R4's "down".
    assert impl.flags(ADJ, 2, **task()) == (True, False, False, False)
    assert impl.flags(ADJ, 3, **task()) == (False, False, True, False)


def test_following_robot_is_not_a_collision(impl):
    # Joint move R3 up and R4 up from ADJ: R4 (2,4)->(2,5), R3 (2,3)->(2,4), R4's old cell.
    # No shared cell, no swap -> no collision.  But R3's path ends at old R4 = (2,4), which lies
    # only on old s4 (attached to R3) -> no (b) from R3; R4's path (2,4)-(2,5) touches only old
    # s4 (attached).  New polyline s3 (3,1)-(2,4), s4 (2,4)-(2,5) simple -> ok.
    new, outcome, violations = impl.move(ADJ, [NONE, NONE, UP, UP], **task())
    assert new == [(1, 2), (3, 1), (2, 4), (2, 5)]
    assert (outcome, violations) == ("ok", ())


SRC = [(0, 1), (1, 2), (2, 3), (2, 5)]


def test_source_is_not_an_obstacle(impl):
    # Before: s1 (0,0)-(0,1), s2 (0,1)-(1,2), s3 (1,2)-(2,3) (same direction as s2, no fold),
    # s4 (2,3)-(2,5): valid.  R1 down -> (0,0), the source.  Not a robot -> no collision; s1
    # becomes a point (never folds back); s2 = (0,0)-(1,2), s3, s4 as before, simple; R1's path
    # touches only s1, s2 (attached) -> ok, and R1's "down" flag is clear.
    assert impl.state_valid(SRC, **task()) == ()
    new, outcome, violations = local(impl, SRC, 1, DOWN)
    assert new == [(0, 0), (1, 2), (2, 3), (2, 5)]
    assert (outcome, violations) == ("ok", ())
    assert impl.flags(SRC, 0, **task())[DOWN] is False


# ---------------------------------------------------------------------------------------------
# 4. overstretch, out_of_bounds, goal
# ---------------------------------------------------------------------------------------------

LINE = [(0, 1), (0, 2), (0, 3), (0, 7)]  # s4 has length exactly 4 = L


def test_overstretch_strictly_longer_than_max_segment(impl):
    # Length exactly L is allowed: the state is valid.  R4 up -> (0,8): s4 length 5 > 4;
    # R4 right -> (1,7): s4 length sqrt17 > 4; R4 down -> (0,6): length 3 -> ok.
    assert impl.state_valid(LINE, **task()) == ()
    assert local(impl, LINE, 4, UP)[1:] == ("overstretch", ("overstretch",))
    assert local(impl, LINE, 4, RIGHT)[1:] == ("overstretch", ("overstretch",))
    assert local(impl, LINE, 4, DOWN)[1:] == ("ok", ())
    # Overstretch does not set an obstacle flag; R4 has no colliding/crossing move here.
    assert impl.flags(LINE, 3, **task()) == (False, False, False, False)
    # R2 (0,2): up onto R3 and down onto R1 are collisions.
    assert impl.flags(LINE, 1, **task()) == (True, False, True, False)


def test_out_of_bounds_alone_and_together_with_overstretch(impl):
    # R1 (1,2), R2 (2,5), R3 (2,8), R4 (2,9): R4 up -> (2,10), y > 9 -> out_of_bounds;
    # s4 length 2 is fine -> out_of_bounds only.
    alone = [(1, 2), (2, 5), (2, 8), (2, 9)]
    assert impl.state_valid(alone, **task()) == ()
    assert local(impl, alone, 4, UP)[1:] == ("out_of_bounds", ("out_of_bounds",))
    # R1 (0,1), R2 (0,3), R3 (0,5), R4 (0,9): R4 up -> (0,10): out of the grid AND s4 = 5 > 4.
    # Both are reported; the outcome is the first in spec order.
    both = [(0, 1), (0, 3), (0, 5), (0, 9)]
    assert impl.state_valid(both, **task()) == ()
    new, outcome, violations = local(impl, both, 4, UP)
    assert new[-1] == (0, 10)
    assert (outcome, violations) == ("out_of_bounds", ("out_of_bounds", "overstretch"))


def test_move_reaching_the_goal(impl):
    # R1 (-1,0), R2 (-2,0), R3 (-3,0), R4 (-2,-1); R4 down -> (-2,-2) = goal.  New s4 =
    # (-3,0)-(-2,-2), length sqrt5; s1..s3 on y = 0, s4 meets y = 0 only at R3 (joint with s3);
    # path (-2,-1)-(-2,-2) is below y = 0 -> no violation -> goal, reward +10.
    g = [(-1, 0), (-2, 0), (-3, 0), (-2, -1)]
    assert impl.state_valid(g, **task()) == ()
    new, outcome, violations = local(impl, g, 4, DOWN)
    assert new[-1] == (-2, -2)
    assert (outcome, violations) == ("goal", ())
    assert reference_reward(outcome) == 10


def test_goal_with_violation_is_a_failure(impl):
    # R1 (0,1), R2 (0,2), R3 (-1,2), R4 (-2,-1) (s4 = sqrt10).  R4 down -> (-2,-2): tip on the
    # goal, but s4 = (-1,2)-(-2,-2) has length sqrt17 > 4 -> overstretch wins ("A move that both
    # violates and reaches the goal is a UTS"), reward -1.
    g = [(0, 1), (0, 2), (-1, 2), (-2, -1)]
    assert impl.state_valid(g, **task()) == ()
    new, outcome, violations = local(impl, g, 4, DOWN)
    assert new[-1] == (-2, -2)
    assert (outcome, violations) == ("overstretch", ("overstretch",))
    assert reference_reward(outcome) == -1


def test_static_state_validity(impl):
    # R2 on the source: s1 (0,0)-(1,2) and s3 (0,0)-(2,3) are non-adjacent and share the
    # source point -> the static state is a hose_crossing (only R1 can stand on the source
    # without one, since s1 and s2 are adjacent).
    assert impl.state_valid([(1, 2), (0, 0), (2, 3), (2, 5)], **task()) == ("hose_crossing",)
    # R1 and R3 on one cell (2,2): collision, and s1, s4 (non-adjacent) share (2,2).
    assert impl.state_valid([(2, 2), (3, 1), (2, 2), (2, 5)], **task()) == (
        "collision",
        "hose_crossing",
    )
    assert impl.state_valid([(2, 2), (3, 1), (2, 2), (2, 5)], **task(check_crossing=False)) == (
        "collision",
    )


# ---------------------------------------------------------------------------------------------
# 5. The geometric primitive against a second, independent method
# ---------------------------------------------------------------------------------------------


def _share_point_parametric(p1, p2, q1, q2):
    """Independent check: solve p1 + t (p2 - p1) = q1 + s (q2 - q1) exactly with Fractions."""
    r = (p2[0] - p1[0], p2[1] - p1[1])
    d = (q2[0] - q1[0], q2[1] - q1[1])
    w = (q1[0] - p1[0], q1[1] - p1[1])
    den = r[0] * d[1] - r[1] * d[0]
    if den != 0:
        t = Fraction(w[0] * d[1] - w[1] * d[0], den)
        s = Fraction(w[0] * r[1] - w[1] * r[0], den)
        return 0 <= t <= 1 and 0 <= s <= 1

    # Parallel (or degenerate): they meet iff some endpoint of one lies on the other.
    def on(a, b, p):
        if (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) != 0:
            return False
        if a == b:
            return p == a
        k = Fraction(
            (p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1]),
            (b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2,
        )
        return 0 <= k <= 1

    return on(p1, p2, q1) or on(p1, p2, q2) or on(q1, q2, p1) or on(q1, q2, p2)


def test_segment_primitive_matches_parametric_solution():
    rng = random.Random(12345)

    def pt():
        return (rng.randint(-3, 3), rng.randint(-3, 3))

    for _ in range(20000):
        a, b, c, d = pt(), pt(), pt(), pt()
        assert segments_share_point(a, b, c, d) == _share_point_parametric(a, b, c, d), (a, b, c, d)


def test_classes_order():
    """The reference and the kernel name the classes in the same order (each defines its own)."""
    assert CLASSES == VIOLATION_NAMES


def test_following_the_predecessor_in_a_joint_move_is_a_crossing(impl):
    # Two robots in a row: S (0,0), R1 (1,1), R2 (2,1); joint move both left: R1 -> (0,1),
    # R2 -> (1,1), the cell R1 leaves. No shared cell, no swap, segments 1 and 1 long. But R2's
    # path (2,1)-(1,1) ends on old segment 1 = (0,0)-(1,1), which is not attached to R2 (R2 holds
    # segment 2 only) -> hose_crossing, as docs/spec.md §1.3 rule 4 reads. Round-robin, the same move of R2
    # alone would land on R1: a collision.
    small = dict(half_width=3, half_height=3, source=(0, 0), goal=(-3, 3), max_segment=4.0)
    new, outcome, violations = impl.move([(1, 1), (2, 1)], [LEFT, LEFT], **small)
    assert new == [(0, 1), (1, 1)]
    assert (outcome, violations) == ("hose_crossing", ("hose_crossing",))
    assert impl.move([(1, 1), (2, 1)], [LEFT, LEFT], check_crossing=False, **small)[1] == "ok"
