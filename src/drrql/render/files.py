"""Pictures and animations on disk: a PNG of one configuration, episodes played from actions,
and animated GIFs. Files are written atomically (:mod:`drrql.atomic`)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..atomic import atomic_path
from ..constants import ACTION_DELTAS, ACTION_NAMES, N_ACTIONS, NONE
from ..task import HoseTask, MoveResult, check_action
from .draw import _figure, _limits, draw
from .faults import as_positions

#: A frame of an episode: the robots' positions and the move that led there (None at the start).
Frame = tuple[np.ndarray, MoveResult | None]

MODES = ("joint", "round_robin")
_HOLD_LAST = 3.0  # the last GIF frame lasts this many frame durations (at least 1 s)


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
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    ax = draw(task, positions, violations=violations, title=title, previous=previous)
    with atomic_path(path) as tmp:
        figure = ax.get_figure(root=True)
        assert figure is not None  # draw() always draws on a figure
        FigureCanvasAgg(figure)
        figure.savefig(tmp, format="png", dpi=dpi)
    return os.fspath(path)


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
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    if not frames:
        raise ValueError("frames: empty; expected at least the start frame")
    if isinstance(fps, bool) or not (
        isinstance(fps, int | float) and math.isfinite(fps) and fps > 0
    ):
        raise ValueError(f"fps: {fps!r} is not allowed; must be a number > 0")
    frame_ms = max(int(round(1000 / fps)), 20)
    durations = [frame_ms] * len(frames)
    durations[-1] = max(int(frame_ms * _HOLD_LAST), 1000, frame_ms)

    all_pos = [as_positions(task, p, f"frames[{i}]") for i, (p, _) in enumerate(frames)]
    limits = _limits(task, *all_pos)
    fig, ax = _figure(limits)
    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    images = []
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
        canvas.draw()
        images.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    with atomic_path(path) as tmp:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        )
    return os.fspath(path)
