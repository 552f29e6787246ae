"""Drawing one configuration: one helper per layer (grid, goal and source, old hose, hose, moves,
crossing points, robots), stacked by :func:`draw` in that order."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..task import HoseTask
from .faults import (
    Crossings,
    as_positions,
    check_violations,
    colliding_robots,
    hose_crossings,
    hose_vertices,
    off_grid_robots,
    outcome_text,
    overstretched_segments,
)

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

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


class Style(NamedTuple):
    """Sizes derived from the cell size on screen, shared by the layers."""

    cell_pt: float  # one cell in points
    font: float
    hose_lw: float


def _limits(task: HoseTask, *position_sets: np.ndarray | None) -> tuple[float, float, float, float]:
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


def frame_limits(task: HoseTask) -> tuple[float, float, float, float]:
    """Axis limits that hold every frame of an episode: the grid and one cell all round (a move
    ends at most one cell off the grid, and ends the episode there), so frames keep one size."""
    hw, hh = task.half_width + 1, task.half_height + 1
    return _limits(task, np.array([[-hw, -hh], [hw, hh]]))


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


def _draw_grid(ax: Axes, task: HoseTask, limits: tuple[float, ...], style: Style) -> None:
    """Light cell lines, the dark bounds, the off-grid space shaded, ticks and labels."""
    from matplotlib.patches import Rectangle

    x0, x1, y0, y1 = limits
    hw, hh = task.half_width, task.half_height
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
    ax.tick_params(labelsize=max(style.font * 0.9, 6), length=2)
    ax.set_xlabel("x", fontsize=max(style.font, 7), labelpad=1)
    ax.set_ylabel("y", fontsize=max(style.font, 7), labelpad=1, rotation=0)


def _draw_goal_and_source(
    ax: Axes, task: HoseTask, pos: np.ndarray, reached: bool, style: Style
) -> None:
    """The goal cell (framed when reached) and the source box over the hose's fixed end."""
    from matplotlib.patches import Rectangle

    gx, gy = task.goal
    corner_font = min(style.font * 0.75, style.cell_pt * 0.24)  # fits the corner beside a robot
    ax.add_patch(
        Rectangle(
            (gx - 0.5, gy - 0.5), 1, 1, fc=_GOAL, ec="#2e7d32", lw=2.5 if reached else 1.2, zorder=1
        )
    )
    ax.text(
        gx - 0.46, gy + 0.46, "G", ha="left", va="top", fontsize=corner_font, fontweight="bold",
        color="#1b5e20", zorder=6,
    )  # fmt: skip
    sx, sy = task.source
    ax.add_patch(Rectangle((sx - 0.3, sy - 0.3), 0.6, 0.6, fc=_SOURCE, ec="none", zorder=3.5))
    if bool(np.any(np.all(pos == np.array(task.source), axis=1))):  # a robot stands on it
        ax.text(
            sx - 0.46, sy - 0.46, "S", ha="left", va="bottom", fontsize=corner_font,
            fontweight="bold", color="white", zorder=7,
            bbox=dict(boxstyle="square,pad=0.08", fc=_SOURCE, ec="none"),
        )  # fmt: skip
    else:
        ax.text(
            sx, sy, "S", ha="center", va="center", fontsize=style.font * 0.95, fontweight="bold",
            color="white", zorder=3.6,
        )  # fmt: skip


def _draw_old_hose(
    ax: Axes, task: HoseTask, prev: np.ndarray | None, cross: Crossings, style: Style
) -> None:
    """The old hose, when a moving robot stepped over it; the segments it met in red."""
    if prev is None or not cross.movers:
        return
    old = hose_vertices(task, prev).astype(float)
    ax.plot(
        old[:, 0], old[:, 1], color=_HOSE_OLD, lw=style.hose_lw * 0.55, ls=(0, (3, 2)), zorder=2
    )
    for k in cross.old_segments:
        ax.plot(
            old[k - 1 : k + 1, 0], old[k - 1 : k + 1, 1], color=_BAD, lw=style.hose_lw * 0.5,
            ls=(0, (2, 1.5)), zorder=3.3,  # over the new hose, which may lie on it
        )  # fmt: skip


def _draw_hose(
    ax: Axes,
    task: HoseTask,
    pos: np.ndarray,
    stretched: Sequence[int],
    cross: Crossings,
    style: Style,
) -> None:
    """The hose, one line per segment: over-long ones dashed red with their length, crossing
    ones red, the others blue."""
    verts = hose_vertices(task, pos).astype(float)
    for k in range(1, task.n_robots + 1):
        a, b = verts[k - 1], verts[k]
        xs, ys = [a[0], b[0]], [a[1], b[1]]
        if k in stretched:
            ax.plot(
                xs, ys, color=_BAD, lw=style.hose_lw, ls=(0, (2, 1.2)), dash_capstyle="butt",
                zorder=3,
            )  # fmt: skip
            length = math.hypot(*(b - a))
            normal = np.array([-(b - a)[1], (b - a)[0]]) / max(length, 1e-9)
            label_x, label_y = (a + b) / 2 + 0.5 * normal
            ax.text(
                label_x, label_y, f"{length:.2f} > {task.max_segment:g}",
                ha="center", va="center", fontsize=style.font * 0.9, color=_BAD,
                fontweight="bold", zorder=8,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=_BAD, lw=0.8),
            )  # fmt: skip
        elif k in cross.segments:
            ax.plot(xs, ys, color=_BAD, lw=style.hose_lw * 1.15, solid_capstyle="round", zorder=3.1)
        else:
            ax.plot(xs, ys, color=_HOSE, lw=style.hose_lw, solid_capstyle="round", zorder=3)


def _draw_moves(
    ax: Axes, pos: np.ndarray, prev: np.ndarray | None, cross: Crossings, style: Style
) -> None:
    """Where moved robots came from: a dashed ghost and an arrow (red when it crossed the hose)."""
    from matplotlib.patches import Circle, FancyArrowPatch

    if prev is None:
        return
    for r in range(len(pos)):
        if np.array_equal(prev[r], pos[r]):
            continue
        bad = r in cross.movers
        color = _BAD if bad else _GHOST
        ax.add_patch(
            Circle(
                tuple(prev[r].astype(float)), _GHOST_RADIUS, fill=False, ec=color, lw=1.0,
                ls=(0, (2, 1.5)), zorder=4,
            )
        )  # fmt: skip
        ax.add_patch(
            FancyArrowPatch(
                tuple(prev[r].astype(float)), tuple(pos[r].astype(float)), arrowstyle="-|>",
                mutation_scale=max(style.cell_pt * 0.3, 5), color=color, lw=1.5 if bad else 1.1,
                shrinkA=style.cell_pt * _GHOST_RADIUS, shrinkB=style.cell_pt * _ROBOT_RADIUS,
                zorder=4.5,
            )
        )  # fmt: skip


def _draw_crossing_points(ax: Axes, pos: np.ndarray, cross: Crossings, style: Style) -> None:
    """Crossing points that are not a robot's cell: red crosses under the robots."""
    robot_cells = {tuple(map(float, p)) for p in pos}
    free_points = [p for p in cross.points if p not in robot_cells]
    if free_points:
        pts = np.array(free_points)
        ax.scatter(
            pts[:, 0], pts[:, 1], marker="X", s=(style.cell_pt * 0.42) ** 2, c=_BAD,
            edgecolors="white", linewidths=0.8, zorder=4.8,
        )  # fmt: skip


def _draw_robots(
    ax: Axes, pos: np.ndarray, bad_robots: set[int], cross: Crossings, style: Style
) -> None:
    """Numbered discs (the tip gold); robots at fault red; several in one cell drawn smaller, side
    by side; a red ring where the hose touches itself at a robot."""
    from matplotlib.patches import Circle

    n = len(pos)
    offsets = _display_offsets(pos)
    shared = np.any(offsets != 0, axis=1)
    robot_cells = {tuple(map(float, p)) for p in pos}
    ringed = {p for p in cross.points if p in robot_cells}
    for r in range(n):
        c = pos[r].astype(float) + offsets[r]
        tip = r == n - 1
        bad = r in bad_robots
        radius = _SHARED_RADIUS if shared[r] else _ROBOT_RADIUS
        if tuple(map(float, pos[r])) in ringed:
            ax.add_patch(Circle(tuple(c), radius + 0.1, fill=False, ec=_BAD, lw=2.2, zorder=5))
        ax.add_patch(
            Circle(
                tuple(c), radius, fc=_BAD_FILL if bad else (_TIP if tip else _ROBOT),
                ec=_BAD if bad else _EDGE, lw=2.0 if (bad or tip) else 1.0, zorder=5.1,
            )
        )  # fmt: skip
        ax.text(
            c[0], c[1], f"R{r + 1}", ha="center", va="center",
            fontsize=style.font * (0.78 if shared[r] else 0.9), fontweight="bold",
            color="#7f0000" if bad else "black", zorder=6,
        )  # fmt: skip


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

    ``violations``: class names to highlight (see :mod:`drrql.render`). ``previous``: the
    positions before the move, to draw moving robots' paths and find swaps and path crossings.
    ``ax``: an Axes to draw into (a new Agg figure when None). ``limits``: (x0, x1, y0, y1), to
    keep frames of an animation aligned. The title gets the outcome (``ok``, ``goal`` or the UTS
    classes) as its last line. Returns the Axes.
    """
    pos = as_positions(task, positions)
    prev = None if previous is None else as_positions(task, previous, "previous")
    viol = check_violations(violations)
    if limits is None:
        limits = _limits(task, pos, prev)
    if ax is None:
        _, ax = _figure(limits)
    x0, x1, y0, y1 = limits
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)  # y grows upwards, as in the task
    ax.set_aspect("equal", adjustable="box")
    cell_pt = _cell_points(ax)
    style = Style(
        cell_pt, float(np.clip(cell_pt * 0.33, 4.5, 12.0)), float(np.clip(cell_pt * 0.18, 1.5, 6.0))
    )
    # what is at fault
    bad_robots: set[int] = set()
    if "out_of_bounds" in viol:
        bad_robots.update(off_grid_robots(task, pos))
    if "collision" in viol:
        bad_robots.update(colliding_robots(task, pos, prev))
    stretched = overstretched_segments(task, pos) if "overstretch" in viol else []
    cross = (
        hose_crossings(task, pos, prev) if "hose_crossing" in viol else Crossings([], [], [], [])
    )
    reached = not viol and tuple(map(int, pos[-1])) == task.goal
    _draw_grid(ax, task, limits, style)
    _draw_goal_and_source(ax, task, pos, reached, style)
    _draw_old_hose(ax, task, prev, cross, style)
    _draw_hose(ax, task, pos, stretched, cross, style)
    _draw_moves(ax, pos, prev, cross, style)
    _draw_crossing_points(ax, pos, cross, style)
    _draw_robots(ax, pos, bad_robots, cross, style)
    outcome = outcome_text(task, pos, viol)
    full = outcome if not title else f"{title}\n{outcome}"
    color = _BAD if viol else (_GOOD_TEXT if outcome == "goal" else "black")
    ax.set_title(full, fontsize=max(style.font * 1.1, 8), color=color, pad=4)
    return ax
