"""Which robot or segment is at fault in a configuration: found by running the compiled rules
(:mod:`drrql.rules`) on sub-configurations, never by a second copy of the rules."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from .. import rules
from ..constants import (
    COLLISION_BIT,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
    VIOLATION_NAMES,
    violation_names,
)
from ..task import HoseTask


def as_positions(task: HoseTask, positions: Any, name: str = "positions") -> np.ndarray:
    """An (N, 2) int64 array of cells; unlike HoseTask.check_positions, cells may be off the grid
    (a move's result after an ``out_of_bounds`` violation is drawn too)."""
    if positions is None:
        return task.start_positions
    arr = np.asarray(positions)
    if arr.shape != (task.n_robots, 2):
        raise ValueError(f"{name}: shape {arr.shape} is not allowed; expected ({task.n_robots}, 2)")
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: cells must be integers, got dtype {arr.dtype}")
    return np.ascontiguousarray(arr, dtype=np.int64)


def check_violations(violations: Sequence[str]) -> tuple[str, ...]:
    if isinstance(violations, str):
        violations = (violations,)
    out = tuple(violations)
    for v in out:
        if v not in VIOLATION_NAMES:
            raise ValueError(
                f"violations: {v!r} is not a violation class; allowed: {', '.join(VIOLATION_NAMES)}"
            )
    return out


def hose_vertices(task: HoseTask, pos: np.ndarray) -> np.ndarray:
    """The kernel's hose vertex array: row 0 the source, row k robot k (cells may be off grid)."""
    return np.ascontiguousarray(
        np.vstack([np.array(task.source, dtype=np.int64)[None, :], pos]), dtype=np.int64
    )


def _sub_bits(lay: rules.Layout, old: np.ndarray, new: np.ndarray, rows: Sequence[int]) -> int:
    """The kernel's violation bits of the sub-hose made of vertex rows ``rows`` of the vertex
    arrays ``old`` and ``new`` (its first row stands in for the source)."""
    idx = list(rows)
    return int(
        rules.violated_classes(np.ascontiguousarray(old[idx]), np.ascontiguousarray(new[idx]), lay)
    )


def off_grid_robots(task: HoseTask, pos: np.ndarray) -> list[int]:
    """0-based robots that stand off the grid (``out_of_bounds``)."""
    lay, verts = task.layout, hose_vertices(task, pos)
    return [
        v - 1
        for v in range(1, task.n_robots + 1)
        if _sub_bits(lay, verts, verts, [0, v]) & OUT_OF_BOUNDS_BIT
    ]


def colliding_robots(task: HoseTask, pos: np.ndarray, previous: np.ndarray | None) -> list[int]:
    """0-based robots in a ``collision`` (same cell, or swapping cells when ``previous`` is given)."""
    lay, new = task.layout, hose_vertices(task, pos)
    old = new if previous is None else hose_vertices(task, previous)
    bad: set[int] = set()
    for v in range(1, task.n_robots + 1):
        for w in range(v + 1, task.n_robots + 1):
            if _sub_bits(lay, old, new, [0, v, w]) & COLLISION_BIT:
                bad.update((v - 1, w - 1))
    return sorted(bad)


def overstretched_segments(task: HoseTask, pos: np.ndarray) -> list[int]:
    """1-based hose segments k (joining V_{k-1} and V_k) longer than ``max_segment``."""
    lay, verts = task.layout, hose_vertices(task, pos)
    return [
        k
        for k in range(1, task.n_robots + 1)
        if _sub_bits(lay, verts, verts, [k - 1, k]) & OVERSTRETCH_BIT
    ]


def _segment_contact(a, b, c, d) -> list[tuple[float, float]]:
    """Points where closed segments a–b and c–d meet (they are known to touch): the crossing
    point, or the ends of their overlap when they are collinear."""
    a, b, c, d = (np.asarray(p, dtype=np.int64) for p in (a, b, c, d))
    r, s = b - a, d - c
    denom = int(r[0] * s[1] - r[1] * s[0])
    if denom != 0:
        t = int((c - a)[0] * s[1] - (c - a)[1] * s[0]) / denom
        p = a + t * r
        return [(float(p[0]), float(p[1]))]
    # collinear (or degenerate) overlap: the endpoints that lie on the other segment
    return sorted(
        {
            (float(p[0]), float(p[1]))
            for p, (u, w) in ((a, (c, d)), (b, (c, d)), (c, (a, b)), (d, (a, b)))
            if rules.segments_touch(p[0], p[1], p[0], p[1], u[0], u[1], w[0], w[1])
        }
    )


class Crossings(NamedTuple):
    """Where the hose crosses itself or is stepped over."""

    points: list[tuple[float, float]]  # contact points
    segments: list[int]  # 1-based segments of the new hose that touch each other
    movers: list[int]  # 0-based robots whose path old → new meets the old hose
    old_segments: list[int]  # 1-based segments of the old hose those paths meet


def hose_crossings(task: HoseTask, pos: np.ndarray, previous: np.ndarray | None) -> Crossings:
    """Where and why ``hose_crossing`` holds for the move ``previous`` → ``pos``."""
    n = task.n_robots
    verts = hose_vertices(task, pos)
    points: list[tuple[float, float]] = []
    segments: set[int] = set()
    # the new polyline: adjacent segments folding back (the kernel on the two-segment sub-hose) ...
    for k in range(1, n):
        if not rules.polyline_is_simple(np.ascontiguousarray(verts[[k - 1, k, k + 1]])):
            segments.update((k, k + 1))
            u, w = verts[k - 1] - verts[k], verts[k + 1] - verts[k]
            # the overlap runs from the joint to the nearer of the two far vertices
            near = verts[k - 1] if u @ u <= w @ w else verts[k + 1]
            points += [(float(verts[k, 0]), float(verts[k, 1])), (float(near[0]), float(near[1]))]
    # ... and non-adjacent segments touching
    for k in range(1, n + 1):
        for j in range(k + 2, n + 1):
            a, b, c, d = verts[k - 1], verts[k], verts[j - 1], verts[j]
            if rules.segments_touch(a[0], a[1], b[0], b[1], c[0], c[1], d[0], d[1]):
                segments.update((k, j))
                points += _segment_contact(a, b, c, d)
    # a moving robot's path over the old hose
    movers: list[int] = []
    old_segments: set[int] = set()
    if previous is not None:
        old = hose_vertices(task, previous)
        for v in range(1, n + 1):
            if np.array_equal(old[v], verts[v]) or not rules.path_meets_old_hose(old, verts, v):
                continue
            movers.append(v - 1)
            # the old segments it meets: vertex v's own segments (v and v + 1) are not checked
            for k in set(range(1, n + 1)) - {v, v + 1}:
                p, q, a, b = old[v], verts[v], old[k - 1], old[k]
                if rules.segments_touch(p[0], p[1], q[0], q[1], a[0], a[1], b[0], b[1]):
                    old_segments.add(k)
                    points += _segment_contact(p, q, a, b)
    return Crossings(sorted(set(points)), sorted(segments), movers, sorted(old_segments))


def static_violations(task: HoseTask, positions: Any) -> tuple[str, ...]:
    """The classes a configuration violates on its own (no move: old = new), by the kernel."""
    verts = hose_vertices(task, as_positions(task, positions))
    return violation_names(int(rules.violated_classes(verts, verts, task.layout)))


def outcome_text(task: HoseTask, pos: np.ndarray, violations: Sequence[str]) -> str:
    """``UTS: …`` when a class is violated, ``goal`` when the tip is on the goal, else ``ok``."""
    if violations:
        return "UTS: " + " + ".join(violations)
    if tuple(map(int, pos[-1])) == task.goal:
        return "goal"
    return "ok"
