"""Slow, independent pure-Python reference of the hose-task rules.

Derived only from the specification's section 1 (docs/spec.md §1) ("The hose task (line-segment model)").  It is meant to be
read next to the spec; every check quotes the sentence it implements.  All geometry is exact:
cell centres are integer points, orientation tests are integer cross products, and the only
non-integer quantity (the max segment length L) is turned into an exact Fraction.

Conventions used throughout
---------------------------
* ``positions`` is a list of N ``(x, y)`` integer tuples; index 0 is robot R1, index N-1 is RN
  (the tip).
* The hose polyline is P0 = source, P1 .. PN = robots in order (spec table, row "hose":
  "polyline source->R1->...->RN, segment k joins R(k-1) and Rk (R0 = source)").
* Segment k (k = 1..N) is the closed segment [P(k-1), Pk].  Robot k (1-based) is attached to
  segments k and k+1 (segment N+1 does not exist).
"""

from fractions import Fraction

# Spec table, row "actions": 0 up (y+1), 1 right (x+1), 2 down (y-1), 3 left (x-1), 4 none.
ACTIONS = {0: (0, 1), 1: (1, 0), 2: (0, -1), 3: (-1, 0), 4: (0, 0)}
NONE = 4

# Spec, "One rule set for every move", list order 1..4.
CLASSES = ("out_of_bounds", "collision", "overstretch", "hose_crossing")


# ---------------------------------------------------------------------------------------------
# Exact geometry on integer points
# ---------------------------------------------------------------------------------------------


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1])


def _cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1]


def _orient(a, b, c):
    """Sign of the cross product (b - a) x (c - a): +1 left turn, -1 right turn, 0 collinear."""
    z = _cross(_sub(b, a), _sub(c, a))
    return (z > 0) - (z < 0)


def _on_segment(a, b, p):
    """True when p, already known to be collinear with a and b, lies in the closed segment [a, b].

    Works for a degenerate segment a == b as well (then p must equal a)."""
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def segments_share_point(p1, p2, q1, q2):
    """True when the closed segments [p1, p2] and [q1, q2] have at least one common point.

    Classic orientation test (Cormen et al., "Introduction to Algorithms", 33.1), exact on
    integers.  Touching at an endpoint counts; a segment may be degenerate (a single point)."""
    d1 = _orient(q1, q2, p1)
    d2 = _orient(q1, q2, p2)
    d3 = _orient(p1, p2, q1)
    d4 = _orient(p1, p2, q2)
    if d1 * d2 < 0 and d3 * d4 < 0:  # proper crossing
        return True
    if d1 == 0 and _on_segment(q1, q2, p1):
        return True
    if d2 == 0 and _on_segment(q1, q2, p2):
        return True
    if d3 == 0 and _on_segment(p1, p2, q1):
        return True
    return d4 == 0 and _on_segment(p1, p2, q2)


def adjacent_segments_fold_back(a, joint, b):
    """Segments [a, joint] and [joint, b] overlap in more than the single point `joint`.

    Spec: "two adjacent segments overlap beyond their joint, i.e. the hose folds back on itself".
    Two segments that share the endpoint `joint` intersect in more than that point exactly when
    both have positive length, they are collinear, and they leave the joint in the same direction
    (the direction joint->a and joint->b have positive dot product).  [Interpretation] a
    zero-length segment is the single point `joint`, so it never folds back."""
    u = _sub(a, joint)
    v = _sub(b, joint)
    if u == (0, 0) or v == (0, 0):
        return False
    return _cross(u, v) == 0 and _dot(u, v) > 0


# ---------------------------------------------------------------------------------------------
# The hose polyline
# ---------------------------------------------------------------------------------------------


def polyline(positions, source):
    """[P0, P1, ..., PN] with P0 = source (spec table, row "hose")."""
    return [tuple(source)] + [tuple(p) for p in positions]


def segments(points):
    """{k: (P(k-1), Pk)} for k = 1..N (segment k joins R(k-1) and Rk)."""
    return {k: (points[k - 1], points[k]) for k in range(1, len(points))}


def polyline_is_simple(points):
    """Spec, class 4, first half: the polyline is NOT simple when "two non-adjacent segments
    share a point, or two adjacent segments overlap beyond their joint".

    Non-adjacent means |j - k| >= 2 (closed segments, touching counts); adjacent means
    |j - k| == 1, and for those only the fold-back test applies (they always share their joint).
    """
    segs = segments(points)
    n = len(segs)
    for j in range(1, n + 1):
        for k in range(j + 2, n + 1):  # non-adjacent pairs
            if segments_share_point(*segs[j], *segs[k]):
                return False
    for k in range(1, n):  # adjacent pairs (k, k+1), joint Pk
        if adjacent_segments_fold_back(points[k - 1], points[k], points[k + 1]):
            return False
    return True


def attached_segments(robot_1based, n):
    """Robot k holds the hose at Pk, so it is attached to segment k (P(k-1)-Pk) and to segment
    k+1 (Pk-P(k+1)) when k < N."""
    return {s for s in (robot_1based, robot_1based + 1) if 1 <= s <= n}


# ---------------------------------------------------------------------------------------------
# The four classes, each evaluated on its own
# ---------------------------------------------------------------------------------------------


def _out_of_bounds(new, half_width, half_height):
    """Spec class 1: "a robot outside the grid"; grid cells (x, y) with -hw <= x <= hw,
    -hh <= y <= hh (table, row "grid", generalised by "Scaling")."""
    return any(
        not (-half_width <= x <= half_width and -half_height <= y <= half_height) for (x, y) in new
    )


def _collision(old, new):
    """Spec class 2: "two robots in one cell, or two moving robots swapping cells".

    The source is not a robot, so standing on it is never a collision (table, row "source":
    "not an obstacle: a robot may stand on it").  [Interpretation] "swapping" means robot i ends
    on robot j's old cell and robot j ends on robot i's old cell, both having moved."""
    n = len(new)
    for i in range(n):
        for j in range(i + 1, n):
            if new[i] == new[j]:
                return True
            moved_i = new[i] != old[i]
            moved_j = new[j] != old[j]
            if moved_i and moved_j and new[i] == old[j] and new[j] == old[i]:
                return True
    return False


def _overstretch(new, source, max_segment):
    """Spec class 3: "any hose segment longer than L", L Euclidean between cell centres.

    Strictly longer: a segment of length exactly L is fine.  Compared exactly as squared
    integer length > L**2 with L as a Fraction (Fraction(4.0) == 4)."""
    limit_sq = Fraction(max_segment) ** 2
    for a, b in segments(polyline(new, source)).values():
        d = _sub(b, a)
        if _dot(d, d) > limit_sq:
            return True
    return False


def _hose_crossing(old, new, source):
    """Spec class 4: "the new polyline is not simple (...), or a moving robot's path (old cell
    centre -> new cell centre) shares a point with a segment of the old polyline not attached to
    that robot".

    [Interpretation] the path is the closed segment [old cell, new cell]; a robot whose action
    leaves it in place (none) has no path.  The old polyline is used as given, even in a joint
    move where other robots move at the same time (the spec says "old polyline")."""
    if not polyline_is_simple(polyline(new, source)):
        return True
    old_segs = segments(polyline(old, source))
    n = len(old)
    for i in range(n):
        if new[i] == old[i]:
            continue
        k = i + 1  # 1-based robot number
        attached = attached_segments(k, n)
        for s, (a, b) in old_segs.items():
            if s in attached:
                continue
            if segments_share_point(old[i], new[i], a, b):
                return True
    return False


# ---------------------------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------------------------


def reference_move(
    positions, actions, *, half_width, half_height, source, goal, max_segment, check_crossing=True
):
    """Apply a joint move (spec: "A move is a vector of N actions applied at once") and classify.

    Returns (new_positions, outcome, violations).  "After the move the new positions are
    checked; every violated class is reported"; violations are listed in CLASSES order.
    "The outcome is the first class in the order above, else `goal` when the tip is on the goal,
    else `ok`" -- so a move that violates and reaches the goal is a violation (UTS).
    `check_crossing=False` is the spec's "switch [that] turns this class off"."""
    old = [tuple(p) for p in positions]
    if len(actions) != len(old):
        raise ValueError("actions must have one entry per robot")
    new = []
    for (x, y), a in zip(old, actions, strict=True):
        dx, dy = ACTIONS[a]
        new.append((x + dx, y + dy))
    source = tuple(source)
    found = {
        "out_of_bounds": _out_of_bounds(new, half_width, half_height),
        "collision": _collision(old, new),
        "overstretch": _overstretch(new, source, max_segment),
        "hose_crossing": bool(check_crossing) and _hose_crossing(old, new, source),
    }
    violations = tuple(c for c in CLASSES if found[c])
    if violations:
        outcome = violations[0]
    elif new[-1] == tuple(goal):
        outcome = "goal"
    else:
        outcome = "ok"
    return new, outcome, violations


def reference_local_move(positions, robot, action, **task):
    """Round-robin (local) move of 0-based `robot`: spec "the vector with `none` for everyone
    else"."""
    actions = [NONE] * len(positions)
    actions[robot] = action
    return reference_move(positions, actions, **task)


def reference_flags(positions, robot, **task):
    """Obstacle flags (up, right, down, left) of 0-based `robot`.

    Spec, "State variables": "four obstacle flags (up, right, down, left), a flag being set when
    that single move of this robot would cause `collision` or `hose_crossing`".  Out of bounds
    and overstretch do not set a flag.  hose_crossing is only ever reported when check_crossing
    is on, so with the switch off the flags are collision-only."""
    flags = []
    for d in (0, 1, 2, 3):
        _, _, violations = reference_local_move(positions, robot, d, **task)
        flags.append("collision" in violations or "hose_crossing" in violations)
    return tuple(flags)


def reference_reward(outcome):
    """Spec table, row "rewards": +10 goal; -1 undesired terminal state (any violation); 0
    otherwise."""
    if outcome == "goal":
        return 10
    if outcome in CLASSES:
        return -1
    if outcome == "ok":
        return 0
    raise ValueError(f"unknown outcome {outcome!r}")


def reference_state_valid(positions, **task):
    """Violations of the static configuration: the move in which every robot does `none`.

    With nobody moving there are no paths and no swaps, so this reports out_of_bounds, shared
    cells, overstretch and a non-simple polyline.  An empty tuple means the state is valid."""
    _, _, violations = reference_move(positions, [NONE] * len(positions), **task)
    return violations


# The default task (spec table, "[code]" defaults), for tests.
DEFAULT_TASK = dict(
    half_width=9, half_height=9, source=(0, 0), goal=(-2, -2), max_segment=4.0, check_crossing=True
)
DEFAULT_START = [(1, 2), (3, 1), (2, 3), (2, 5)]
