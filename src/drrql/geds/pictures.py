"""Pictures of the GEDS hose: one configuration as PNG, a round-robin episode as animated GIF.

Drawn like the grid's (:mod:`drrql.render`): grid units, the goal, the robots numbered in hose
order; here the hose is the spline centreline with its control polygon (:func:`readout.draw`).
Files are written atomically (a temporary sibling, then renamed).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..constants import ACTION_NAMES, OK, OUTCOME_NAMES
from .env import GedsHoseWorld
from .readout import draw


def _frame(world: GedsHoseWorld, title: str, dpi: int) -> np.ndarray:
    """The world drawn to an RGB array (an Agg canvas of its own; no global figure)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 5), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    half = max(world.task.half_width, world.task.half_height)
    draw(world.hose, ax=ax, goal=world.task.goal, half=half)
    ax.set_title(title, fontsize=9)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def save_png(
    world: GedsHoseWorld, path: str | os.PathLike[str], title: str = "GEDS hose", dpi: int = 100
) -> Path:
    """The world's current configuration as a PNG."""
    from PIL import Image

    image = Image.fromarray(_frame(world, title, dpi))
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG")
    return Path(path)


def save_episode_gif(
    world: GedsHoseWorld,
    actions: Sequence[int],
    path: str | os.PathLike[str],
    fps: float = 4,
    dpi: int = 70,
) -> Path:
    """Play ``actions`` in round-robin order (robot t mod N at local move t) from the start, one
    frame per move, stopping at the first terminal move, and write an animated GIF."""
    from PIL import Image

    if not fps > 0:
        raise ValueError(f"fps: {fps!r} is not allowed; must be > 0")
    n = world.task.n_robots
    world.reset()
    frames = [_frame(world, "start", dpi)]
    for t, action in enumerate(actions):
        robot = t % n
        outcome, _, _ = world.local_move(robot, int(action))
        frames.append(
            _frame(
                world,
                f"move {t + 1}: R{robot + 1} {ACTION_NAMES[action]} → {OUTCOME_NAMES[outcome]}",
                dpi,
            )
        )
        if outcome != OK:
            break
    images = [Image.fromarray(f) for f in frames]
    durations = [int(1000 / fps)] * len(images)
    durations[-1] = max(1000, 3 * durations[-1])  # hold the outcome

    with atomic_path(path) as tmp:
        images[0].save(
            tmp, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
        )
    return Path(path)
