"""Pictures and animations of the hose task: the grid, the source, the hose, the robots, the goal.

Everything here draws on a :class:`matplotlib.figure.Figure` with an explicit Agg canvas (no
pyplot, no global backend change); matplotlib is imported inside the functions so that
``import drrql`` stays fast and the core works without it.

What is drawn (cell centres are the integer points; y grows upwards):

* the grid cells (light lines) and its bounds (a dark frame);
* the source, a dark box ``S`` over the hose's fixed end (labelled in the cell's corner when a
  robot stands on it);
* the goal cell, a green square labelled ``G`` in its upper-left corner (framed when reached);
* the hose, a thick blue polyline source → R1 → … → RN under the robots;
* the robots, numbered discs R1 … RN; the tip robot RN is gold, the others light blue; robots
  sharing a cell are drawn smaller, side by side;
* with ``previous`` positions, each moved robot's old cell as a dashed ghost and an arrow to it.

Violations (names from :data:`drrql.VIOLATION_NAMES`) are highlighted in red; which robot or
segment is at fault is found by running the compiled rules (:mod:`drrql.rules`) on
sub-configurations, never by a second copy of the rules:

* ``out_of_bounds`` — the robots off the grid are red;
* ``collision`` — the robots sharing a cell (or swapping cells) are red;
* ``overstretch`` — the over-long segments are red and dashed, their length written beside them;
* ``hose_crossing`` — the hose segments that touch each other are red, the points where they touch
  are marked (a red cross, or a red ring when the point is a robot's cell); when a moving robot's
  path meets the old hose, the old hose is drawn dashed grey, the segment it met dashed red, the
  robot's ghost and arrow red.

Files are written atomically: to a temporary file in the target's directory, then
:func:`os.replace`; on failure the temporary file is removed and the target is left untouched.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from . import rules
from .constants import (
    ACTION_DELTAS,
    ACTION_NAMES,
    COLLISION_BIT,
    N_ACTIONS,
    NONE,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
    VIOLATION_NAMES,
    violation_names,
)
from .task import HoseTask, MoveResult, check_action

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

#: A frame of an episode: the robots' positions and the move that led there (None at the start).
Frame = tuple[np.ndarray, MoveResult | None]

MODES = ("joint", "round_robin")

# Colours: red is reserved for violations.
_GRID = "#d9d9d9"
_BOUNDS = "#333333"
_HOSE = "#1f5fa8"
_HOSE_OLD = "#9a9a9a"
_GHOST = "#666666"
_ROBOT = "#cfe3f7"
_TIP = "#f5c542"
_EDGE = "#1a1a1a"
_GOAL = "#7bc67b"
_SOURCE = "#3b3b3b"
_BAD = "#d62728"
_BAD_FILL = "#ff9896"
_GOOD_TEXT = "#2a7a2a"

_ROBOT_RADIUS = 0.34
_SHARED_RADIUS = 0.27  # robots sharing a cell
_GHOST_RADIUS = 0.2  # where a moved robot came from
_CELL_INCHES = 0.42  # figure size per cell, clamped below
_HOLD_LAST = 3.0  # the last GIF frame lasts this many frame durations (at least 1 s)


# --------------------------------------------------------------------------- analysis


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


def _check_violations(violations: Sequence[str]) -> tuple[str, ...]:
    if isinstance(violations, str):
        violations = (violations,)
    out = tuple(violations)
    for v in out:
        if v not in VIOLATION_NAMES:
            raise ValueError(
                f"violations: {v!r} is not a violation class; allowed: {', '.join(VIOLATION_NAMES)}"
            )
    return out


def _vertices(task: HoseTask, pos: np.ndarray) -> np.ndarray:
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
    lay, verts = task.layout, _vertices(task, pos)
    return [
        v - 1
        for v in range(1, task.n_robots + 1)
        if _sub_bits(lay, verts, verts, [0, v]) & OUT_OF_BOUNDS_BIT
    ]


def colliding_robots(task: HoseTask, pos: np.ndarray, previous: np.ndarray | None) -> list[int]:
    """0-based robots in a ``collision`` (same cell, or swapping cells when ``previous`` is given)."""
    lay, new = task.layout, _vertices(task, pos)
    old = new if previous is None else _vertices(task, previous)
    bad: set[int] = set()
    for v in range(1, task.n_robots + 1):
        for w in range(v + 1, task.n_robots + 1):
            if _sub_bits(lay, old, new, [0, v, w]) & COLLISION_BIT:
                bad.update((v - 1, w - 1))
    return sorted(bad)


def overstretched_segments(task: HoseTask, pos: np.ndarray) -> list[int]:
    """1-based hose segments k (joining V_{k-1} and V_k) longer than ``max_segment``."""
    lay, verts = task.layout, _vertices(task, pos)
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
    verts = _vertices(task, pos)
    points: list[tuple[float, float]] = []
    segments: set[int] = set()
    # the new polyline: adjacent segments folding back (the kernel on the two-segment sub-hose) ...
    for k in range(1, n):
        if not rules.polyline_is_simple(np.ascontiguousarray(verts[[k - 1, k, k + 1]])):
            segments.update((k, k + 1))
            u, w = verts[k - 1] - verts[k], verts[k + 1] - verts[k]
            # the overlap runs from the joint to the nearer of the two far vertices
            near = verts[k - 1] if u @ u <= w @ w else verts[k + 1]
            points += [tuple(map(float, verts[k])), tuple(map(float, near))]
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
        old = _vertices(task, previous)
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
    verts = _vertices(task, as_positions(task, positions))
    return violation_names(int(rules.violated_classes(verts, verts, task.layout)))


def outcome_text(task: HoseTask, pos: np.ndarray, violations: Sequence[str]) -> str:
    """``UTS: …`` when a class is violated, ``goal`` when the tip is on the goal, else ``ok``."""
    if violations:
        return "UTS: " + " + ".join(violations)
    if tuple(map(int, pos[-1])) == task.goal:
        return "goal"
    return "ok"


# --------------------------------------------------------------------------- drawing


def _limits(task: HoseTask, *position_sets: np.ndarray) -> tuple[float, float, float, float]:
    """Axis limits: the grid plus half a cell, widened to show robots off the grid."""
    x0, x1 = -task.half_width - 0.5, task.half_width + 0.5
    y0, y1 = -task.half_height - 0.5, task.half_height + 0.5
    for pos in position_sets:
        if pos is None or len(pos) == 0:
            continue
        x0 = min(x0, float(pos[:, 0].min()) - 0.5)
        x1 = max(x1, float(pos[:, 0].max()) + 0.5)
        y0 = min(y0, float(pos[:, 1].min()) - 0.5)
        y1 = max(y1, float(pos[:, 1].max()) + 0.5)
    pad = 0.35
    return x0 - pad, x1 + pad, y0 - pad, y1 + pad


def _figure(limits: tuple[float, float, float, float]):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x0, x1, y0, y1 = limits
    w = min(max((x1 - x0) * _CELL_INCHES, 4.0), 11.0)
    h = min(max((y1 - y0) * _CELL_INCHES, 4.0), 11.0)
    scale = min(w / (x1 - x0), h / (y1 - y0))  # keep cells square
    fig = Figure(figsize=((x1 - x0) * scale + 1.0, (y1 - y0) * scale + 1.3), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes(
        (
            0.6 / fig.get_figwidth(),
            0.5 / fig.get_figheight(),
            (x1 - x0) * scale / fig.get_figwidth(),
            (y1 - y0) * scale / fig.get_figheight(),
        )
    )
    return fig, ax


def _cell_points(ax) -> float:
    """The size of one cell in points (for font sizes and line widths)."""
    fig = ax.figure
    bbox = ax.get_position()
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    w_in = bbox.width * fig.get_figwidth()
    h_in = bbox.height * fig.get_figheight()
    return 72.0 * min(w_in / abs(x1 - x0), h_in / abs(y1 - y0))


def _display_offsets(pos: np.ndarray) -> np.ndarray:
    """Small display offsets so robots sharing a cell are all visible."""
    off = np.zeros((len(pos), 2))
    cells: dict[tuple[int, int], list[int]] = {}
    for r, p in enumerate(pos):
        cells.setdefault((int(p[0]), int(p[1])), []).append(r)
    for rows in cells.values():
        if len(rows) > 1:
            for i, r in enumerate(rows):
                angle = math.pi * 0.75 - 2 * math.pi * i / len(rows)
                off[r] = 0.26 * math.cos(angle), 0.26 * math.sin(angle)
    return off


def draw(
    task: HoseTask,
    positions: Any = None,
    *,
    violations: Sequence[str] = (),
    ax: Axes | None = None,
    title: str | None = None,
    previous: Any = None,
    limits: tuple[float, float, float, float] | None = None,
) -> Axes:
    """Draw one configuration of ``task`` (robots at ``positions``, default the start).

    ``violations``: class names to highlight (see the module docstring). ``previous``: the
    positions before the move, to draw moving robots' paths and find swaps and path crossings.
    ``ax``: an Axes to draw into (a new Agg figure when None). ``limits``: (x0, x1, y0, y1), to
    keep frames of an animation aligned. The title gets the outcome (``ok``, ``goal`` or the UTS
    classes) as its last line. Returns the Axes.
    """
    from matplotlib.patches import Circle, FancyArrowPatch, Rectangle

    pos = as_positions(task, positions)
    prev = None if previous is None else as_positions(task, previous, "previous")
    viol = _check_violations(violations)
    if limits is None:
        limits = _limits(task, pos, prev)
    if ax is None:
        _, ax = _figure(limits)
    x0, x1, y0, y1 = limits
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)  # y grows upwards, as in the task
    ax.set_aspect("equal", adjustable="box")
    cell_pt = _cell_points(ax)
    font = float(np.clip(cell_pt * 0.33, 4.5, 12.0))
    hose_lw = float(np.clip(cell_pt * 0.18, 1.5, 6.0))
    hw, hh = task.half_width, task.half_height
    n = task.n_robots

    # grid: light cell lines, dark bounds
    for x in range(math.floor(x0 - 0.5), math.ceil(x1 + 0.5) + 1):
        ax.axvline(x - 0.5, color=_GRID, lw=0.6, zorder=0)
    for y in range(math.floor(y0 - 0.5), math.ceil(y1 + 0.5) + 1):
        ax.axhline(y - 0.5, color=_GRID, lw=0.6, zorder=0)
    ax.add_patch(
        Rectangle(
            (-hw - 0.5, -hh - 0.5), 2 * hw + 1, 2 * hh + 1, fill=False, ec=_BOUNDS, lw=1.8, zorder=1
        )
    )
    if x1 - x0 > 2 * hw + 2 or y1 - y0 > 2 * hh + 2:  # off-grid space shown: shade it
        ax.set_facecolor("#f3f3f3")
        ax.add_patch(
            Rectangle(
                (-hw - 0.5, -hh - 0.5), 2 * hw + 1, 2 * hh + 1, fc="white", ec="none", zorder=-1
            )
        )
    step = 1 if max(hw, hh) <= 6 else 3
    ax.set_xticks(range(-(hw // step) * step, hw + 1, step))
    ax.set_yticks(range(-(hh // step) * step, hh + 1, step))
    ax.tick_params(labelsize=max(font * 0.9, 6), length=2)
    ax.set_xlabel("x", fontsize=max(font, 7), labelpad=1)
    ax.set_ylabel("y", fontsize=max(font, 7), labelpad=1, rotation=0)

    # goal and source cells
    gx, gy = task.goal
    corner_font = min(font * 0.75, cell_pt * 0.24)  # fits the cell corner beside a robot
    reached = not viol and tuple(map(int, pos[-1])) == task.goal
    ax.add_patch(
        Rectangle(
            (gx - 0.5, gy - 0.5), 1, 1, fc=_GOAL, ec="#2e7d32", lw=2.5 if reached else 1.2, zorder=1
        )
    )
    ax.text(
        gx - 0.46,
        gy + 0.46,
        "G",
        ha="left",
        va="top",
        fontsize=corner_font,
        fontweight="bold",
        color="#1b5e20",
        zorder=6,
    )
    sx, sy = task.source
    # the source box sits on top of the hose's fixed end
    ax.add_patch(Rectangle((sx - 0.3, sy - 0.3), 0.6, 0.6, fc=_SOURCE, ec="none", zorder=3.5))
    covered = bool(np.any(np.all(pos == np.array(task.source), axis=1)))
    if covered:  # a robot stands on the source: label it in the cell's corner
        ax.text(
            sx - 0.46,
            sy - 0.46,
            "S",
            ha="left",
            va="bottom",
            fontsize=corner_font,
            fontweight="bold",
            color="white",
            zorder=7,
            bbox=dict(boxstyle="square,pad=0.08", fc=_SOURCE, ec="none"),
        )
    else:
        ax.text(
            sx,
            sy,
            "S",
            ha="center",
            va="center",
            fontsize=font * 0.95,
            fontweight="bold",
            color="white",
            zorder=3.6,
        )

    # what is at fault
    verts = _vertices(task, pos).astype(float)
    bad_robots: set[int] = set()
    if "out_of_bounds" in viol:
        bad_robots.update(off_grid_robots(task, pos))
    if "collision" in viol:
        bad_robots.update(colliding_robots(task, pos, prev))
    stretched = overstretched_segments(task, pos) if "overstretch" in viol else []
    crossing = "hose_crossing" in viol
    cross = hose_crossings(task, pos, prev) if crossing else Crossings([], [], [], [])

    # the old hose, when a moving robot stepped over it; the segments it met in red
    if prev is not None and cross.movers:
        old = _vertices(task, prev).astype(float)
        ax.plot(old[:, 0], old[:, 1], color=_HOSE_OLD, lw=hose_lw * 0.55, ls=(0, (3, 2)), zorder=2)
        for k in cross.old_segments:
            ax.plot(
                old[k - 1 : k + 1, 0],
                old[k - 1 : k + 1, 1],
                color=_BAD,
                lw=hose_lw * 0.5,
                ls=(0, (2, 1.5)),
                zorder=3.3,  # over the new hose, which may lie on it
            )

    # the hose, one line per segment so that a segment can be singled out
    for k in range(1, n + 1):
        a, b = verts[k - 1], verts[k]
        if k in stretched:
            ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                color=_BAD,
                lw=hose_lw,
                ls=(0, (2, 1.2)),
                dash_capstyle="butt",
                zorder=3,
            )
            length = math.hypot(*(b - a))
            mid = (a + b) / 2
            normal = np.array([-(b - a)[1], (b - a)[0]]) / max(length, 1e-9)
            ax.text(
                *(mid + 0.5 * normal),
                f"{length:.2f} > {task.max_segment:g}",
                ha="center",
                va="center",
                fontsize=font * 0.9,
                color=_BAD,
                fontweight="bold",
                zorder=8,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=_BAD, lw=0.8),
            )
        elif k in cross.segments:
            ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                color=_BAD,
                lw=hose_lw * 1.15,
                solid_capstyle="round",
                zorder=3.1,
            )
        else:
            ax.plot(
                [a[0], b[0]],
                [a[1], b[1]],
                color=_HOSE,
                lw=hose_lw,
                solid_capstyle="round",
                zorder=3,
            )

    # where moved robots came from: a dashed ghost and an arrow
    if prev is not None:
        for r in range(n):
            if np.array_equal(prev[r], pos[r]):
                continue
            bad = r in cross.movers
            color = _BAD if bad else _GHOST
            ax.add_patch(
                Circle(
                    tuple(prev[r].astype(float)),
                    _GHOST_RADIUS,
                    fill=False,
                    ec=color,
                    lw=1.0,
                    ls=(0, (2, 1.5)),
                    zorder=4,
                )
            )
            ax.add_patch(
                FancyArrowPatch(
                    tuple(prev[r].astype(float)),
                    tuple(pos[r].astype(float)),
                    arrowstyle="-|>",
                    mutation_scale=max(cell_pt * 0.3, 5),
                    color=color,
                    lw=1.5 if bad else 1.1,
                    shrinkA=cell_pt * _GHOST_RADIUS,
                    shrinkB=cell_pt * _ROBOT_RADIUS,
                    zorder=4.5,
                )
            )

    # crossing points not on a robot: crosses under the robots
    robot_cells = {tuple(map(float, p)) for p in pos}
    free_points = [p for p in cross.points if p not in robot_cells]
    if free_points:
        pts = np.array(free_points)
        ax.scatter(
            pts[:, 0],
            pts[:, 1],
            marker="X",
            s=(cell_pt * 0.42) ** 2,
            c=_BAD,
            edgecolors="white",
            linewidths=0.8,
            zorder=4.8,
        )

    # robots; several in one cell are drawn smaller, side by side
    offsets = _display_offsets(pos)
    shared = np.any(offsets != 0, axis=1)
    ringed = {p for p in cross.points if p in robot_cells}
    for r in range(n):
        c = pos[r].astype(float) + offsets[r]
        tip = r == n - 1
        bad = r in bad_robots
        radius = _SHARED_RADIUS if shared[r] else _ROBOT_RADIUS
        if tuple(map(float, pos[r])) in ringed:  # the hose touches itself at this robot
            ax.add_patch(Circle(tuple(c), radius + 0.1, fill=False, ec=_BAD, lw=2.2, zorder=5))
        ax.add_patch(
            Circle(
                tuple(c),
                radius,
                fc=_BAD_FILL if bad else (_TIP if tip else _ROBOT),
                ec=_BAD if bad else _EDGE,
                lw=2.0 if (bad or tip) else 1.0,
                zorder=5.1,
            )
        )
        ax.text(
            c[0],
            c[1],
            f"R{r + 1}",
            ha="center",
            va="center",
            fontsize=font * (0.78 if shared[r] else 0.9),
            fontweight="bold",
            color="#7f0000" if bad else "black",
            zorder=6,
        )

    outcome = outcome_text(task, pos, viol)
    full = outcome if not title else f"{title}\n{outcome}"
    color = _BAD if viol else (_GOOD_TEXT if outcome == "goal" else "black")
    ax.set_title(full, fontsize=max(font * 1.1, 8), color=color, pad=4)
    return ax


# --------------------------------------------------------------------------- files


@contextlib.contextmanager
def _atomic_path(path: str | os.PathLike[str]):
    """Yield a temporary path beside ``path``; on success move it onto ``path`` atomically."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    _, ext = os.path.splitext(base)
    fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=f".tmp{ext}", dir=directory)
    os.close(fd)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def save_png(
    task: HoseTask,
    path: str | os.PathLike[str],
    positions: Any = None,
    violations: Sequence[str] = (),
    title: str | None = None,
    *,
    previous: Any = None,
    dpi: int = 110,
) -> str:
    """Draw one configuration (see :func:`draw`) into a PNG file, atomically. Returns the path."""
    ax = draw(task, positions, violations=violations, title=title, previous=previous)
    with _atomic_path(path) as tmp:
        ax.figure.savefig(tmp, format="png", dpi=dpi)
    return os.fspath(path)


# --------------------------------------------------------------------------- episodes


def _check_mode(mode: str) -> str:
    if mode not in MODES:
        raise ValueError(f"mode: {mode!r} is not allowed; allowed: {', '.join(MODES)}")
    return mode


def episode_frames(
    task: HoseTask, actions: Sequence[Any], *, mode: str = "joint", start: Any = None
) -> list[Frame]:
    """Play ``actions`` from the start (or ``start``) and return the frames.

    ``mode="joint"``: each action is a joint vector of N actions. ``mode="round_robin"``: each
    action is one robot's, robot ``t mod N`` moving at local step t (the others ``none``).
    The first frame is (start positions, None); every move adds (positions after it, its
    MoveResult); play stops after the first terminal move (goal or a violation).
    """
    _check_mode(mode)
    pos = task.start_positions if start is None else task.check_positions(start, "start")
    frames: list[Frame] = [(pos, None)]
    for t, a in enumerate(actions):
        if mode == "joint":
            try:
                result = task.move(pos, a)
            except ValueError as err:
                raise ValueError(f"actions[{t}]: {err}") from None
        else:
            result = task.local_move(pos, t % task.n_robots, check_action(a, f"actions[{t}]"))
        frames.append((result.positions, result))
        if result.terminal:
            break
        pos = result.positions
    return frames


def random_actions(task: HoseTask, n_steps: int, seed: int, mode: str = "joint") -> list[Any]:
    """``n_steps`` uniformly random actions from ``np.random.default_rng(seed)``: joint vectors
    (lists of N ints) in joint mode, single ints in round-robin mode."""
    _check_mode(mode)
    if isinstance(n_steps, bool) or int(n_steps) != n_steps or n_steps < 0:
        raise ValueError(f"n_steps: {n_steps!r} is not allowed; must be an integer ≥ 0")
    rng = np.random.default_rng(seed)
    if mode == "joint":
        return rng.integers(0, N_ACTIONS, size=(int(n_steps), task.n_robots)).tolist()
    return rng.integers(0, N_ACTIONS, size=int(n_steps)).tolist()


def _move_label(
    task: HoseTask, result: MoveResult | None, prev: np.ndarray, turn: int | None = None
) -> str:
    """A short description of what moved: ``R2 right`` or ``R1 up, R3 left``; ``turn``: the
    0-based robot whose round-robin turn it was (named even when it did not move)."""
    if result is None:
        return "start"
    parts = []
    for r in range(task.n_robots):
        d = result.positions[r] - prev[r]
        for a in range(N_ACTIONS):
            if a != NONE and np.array_equal(d, ACTION_DELTAS[a]):
                parts.append(f"R{r + 1} {ACTION_NAMES[a]}")
    if not parts:
        return "no move" if turn is None else f"R{turn + 1} none"
    return ", ".join(parts)


def frame_title(task: HoseTask, frames: Sequence[Frame], i: int, mode: str | None) -> str:
    """``move i/n · what moved`` for frame ``i`` of an episode."""
    result = frames[i][1]
    turn = (i - 1) % task.n_robots if mode == "round_robin" and i else None
    label = _move_label(task, result, frames[i - 1][0] if i else frames[0][0], turn)
    return f"move {i}/{len(frames) - 1} · {label}"


def save_gif(
    task: HoseTask,
    frames: Sequence[Frame],
    path: str | os.PathLike[str],
    fps: float = 4,
    *,
    title: Callable[[int], str] | str | None = None,
    mode: str | None = None,
    dpi: int = 80,
) -> str:
    """An animated GIF of an episode, one frame per entry of ``frames`` (see
    :func:`episode_frames`), the last one (showing the goal or the violation highlighted) held
    for longer. ``title``: a prefix, or a function of the frame index giving the whole title
    (default ``move i/n · what moved``); ``mode="round_robin"`` names the robot whose turn it was
    even when it stayed. Written atomically. Returns the path."""
    from matplotlib.animation import PillowWriter

    if not frames:
        raise ValueError("frames: empty; expected at least the start frame")
    if isinstance(fps, bool) or not (
        isinstance(fps, int | float) and math.isfinite(fps) and fps > 0
    ):
        raise ValueError(f"fps: {fps!r} is not allowed; must be a number > 0")
    frame_ms = max(int(round(1000 / fps)), 20)
    durations = [frame_ms] * len(frames)
    durations[-1] = max(int(frame_ms * _HOLD_LAST), 1000, frame_ms)

    class _Writer(PillowWriter):
        def finish(self) -> None:  # per-frame durations: hold the last frame
            if not self._frames:  # failed before the first frame: nothing to write
                return
            self._frames[0].save(
                self.outfile,
                save_all=True,
                append_images=self._frames[1:],
                duration=durations,
                loop=0,
                format="GIF",
            )

    all_pos = [as_positions(task, p, f"frames[{i}]") for i, (p, _) in enumerate(frames)]
    limits = _limits(task, *all_pos)
    fig, ax = _figure(limits)
    writer = _Writer(fps=fps)
    with _atomic_path(path) as tmp, writer.saving(fig, tmp, dpi):
        for i, (pos, result) in enumerate(frames):
            ax.clear()
            if callable(title):
                text = title(i)
            else:
                text = frame_title(task, frames, i, mode)
                if title:
                    text = f"{title} · {text}"
            draw(
                task,
                pos,
                violations=result.violations if result is not None else (),
                ax=ax,
                title=text,
                previous=all_pos[i - 1] if i else None,
                limits=limits,
            )
            writer.grab_frame()
    return os.fspath(path)


__all__ = [
    "MODES",
    "Crossings",
    "as_positions",
    "frame_title",
    "static_violations",
    "colliding_robots",
    "draw",
    "episode_frames",
    "hose_crossings",
    "off_grid_robots",
    "outcome_text",
    "overstretched_segments",
    "random_actions",
    "save_gif",
    "save_png",
]
