"""PettingZoo environments of the hose task with the GEDS spline hose underneath.

The same agents, action space, observation options (``"dict"``, ``"box"``, ``"masked"``),
action masks, infos, truncation, rendering modes and conversion rules as the grid's
:mod:`drrql.envs.hose_v0` (read its docstring); only the move differs: a round-robin turn is
:meth:`drrql.geds.env.GedsHoseWorld.local_move` and a joint step
:meth:`~drrql.geds.env.GedsHoseWorld.move` (docs/spec.md §4.6), the compiled GEDS step. Observations
are those of the commanded cells; the obstacle flags in them (and the action masks) are the grid
kernel's flags of the cells (``flags="grid"``, default) or read off the spline (``flags="spline"``:
what the robot's move would hit, :func:`drrql.geds.step.spline_flags`).

* ``metadata["is_parallelizable"]`` is False for the AEC env, for the grid's reason: a violation
  may end an episode inside a cycle; :func:`parallel_env` is the native parallel version.
* ``render_mode="rgb_array"`` draws the spline hose (:func:`drrql.geds.readout.draw`: centreline,
  control polygon, attachment points, commanded cells, goal) on an Agg canvas, titled with the
  last move and its outcome; ``"human"`` shows that frame in a matplotlib window when a display
  is available (as on the grid).

Arguments: any :class:`drrql.HoseTask` field or ``task=``, ``render_mode``, ``observation``,
``n_control`` (the spline's control points, default the world's: 6 spans per hinged piece, 33 for
N = 4; other counts are rounded to the nearest the hinges allow), ``flags`` (``"grid"`` or
``"spline"``) and ``attachment`` (``"hinged"`` or ``"smooth"``).

The old names ``drrql.geds.env.geds_env`` / ``geds_parallel_env`` / ``GedsAECEnv`` /
``GedsParallelEnv`` still import (they are these).

Version history
---------------
* v0: initial version (``drrql_geds_hose_v0``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..constants import violation_names
from ..geds.env import GedsHoseWorld
from ..task import HoseTask
from ._render import figure_rgb
from .hose_v0 import AEC_METADATA, PARALLEL_METADATA, HoseAECEnv, HoseParallelEnv


def _geds_frame(world: GedsHoseWorld, caption: str, bits: int) -> np.ndarray:
    """The world's spline hose drawn on an Agg canvas, as an (H, W, 3) uint8 array."""
    from matplotlib.figure import Figure

    from ..geds.readout import draw
    from ..render import outcome_text

    task = world.task
    figure = Figure(figsize=(6, 6), dpi=100)
    ax = figure.add_subplot()
    draw(world.hose, ax=ax, goal=task.goal, half=max(task.half_width, task.half_height))
    outcome = outcome_text(task, world.positions, violation_names(bits))
    ax.set_title(f"{caption}\n{outcome}", fontsize=9, color="#d62728" if bits else "black")
    return figure_rgb(figure)


class GedsAECEnv(HoseAECEnv):
    """The round-robin PettingZoo environment of the grid (:class:`HoseAECEnv`) with the GEDS
    hose underneath: the same agents, spaces, observations (of the commanded cells), infos and
    truncation; each local move is :meth:`GedsHoseWorld.local_move`."""

    metadata = {**AEC_METADATA, "name": "drrql_geds_hose_v0"}

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        n_control: int | None = None,
        render_mode: str | None = None,
        observation: str = "dict",
        flags: str = "grid",
        attachment: str = "hinged",
        **task_fields: Any,
    ) -> None:
        super().__init__(task=task, render_mode=render_mode, observation=observation, **task_fields)
        self.world = GedsHoseWorld(
            self.task, n_control=n_control, flags=flags, attachment=attachment
        )

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Back to the start cells and the start equilibrium of the hose."""
        self.world.reset()
        super().reset(seed=seed, options=options)

    def _local_move(self, robot: int, action: int) -> tuple[int, int]:
        outcome, bits, _ = self.world.local_move(robot, action)
        self._verts = self.world.verts.copy()
        return int(outcome), int(bits)

    def _flag_bits(self, robot: int) -> int:
        return self.world.flags(robot)

    def _frame(self) -> np.ndarray:
        return _geds_frame(self.world, self._caption, self._last_bits)


class GedsParallelEnv(HoseParallelEnv):
    """The joint-move PettingZoo environment of the grid (:class:`HoseParallelEnv`) with the
    GEDS hose underneath; each step is :meth:`GedsHoseWorld.move`."""

    metadata = {**PARALLEL_METADATA, "name": "drrql_geds_hose_v0"}

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        n_control: int | None = None,
        render_mode: str | None = None,
        observation: str = "dict",
        flags: str = "grid",
        attachment: str = "hinged",
        **task_fields: Any,
    ) -> None:
        super().__init__(task=task, render_mode=render_mode, observation=observation, **task_fields)
        self.world = GedsHoseWorld(
            self.task, n_control=n_control, flags=flags, attachment=attachment
        )

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
        """Back to the start cells and the start equilibrium of the hose."""
        self.world.reset()
        return super().reset(seed=seed, options=options)

    def _joint_move(self, actions: np.ndarray) -> tuple[int, int]:
        outcome, bits, _ = self.world.move(actions)
        self._verts = self.world.verts.copy()
        return int(outcome), int(bits)

    def _flag_bits(self, robot: int) -> int:
        return self.world.flags(robot)

    def _frame(self) -> np.ndarray:
        return _geds_frame(self.world, self._caption, self._last_bits)


#: PettingZoo's name for the (unwrapped) AEC environment class.
raw_env = GedsAECEnv


def env(**kwargs: Any) -> GedsAECEnv:
    """The GEDS round-robin environment; any HoseTask field, or ``task=``, plus ``n_control``,
    ``render_mode``, ``observation``, ``flags`` and ``attachment``."""
    return GedsAECEnv(**kwargs)


def parallel_env(**kwargs: Any) -> GedsParallelEnv:
    """The GEDS joint-move environment; any HoseTask field, or ``task=``, plus ``n_control``,
    ``render_mode``, ``observation``, ``flags`` and ``attachment``."""
    return GedsParallelEnv(**kwargs)


#: The names under which :mod:`drrql.geds.env` first exported the factories.
geds_env = env
geds_parallel_env = parallel_env

__all__ = [
    "GedsAECEnv",
    "GedsParallelEnv",
    "env",
    "geds_env",
    "geds_parallel_env",
    "parallel_env",
    "raw_env",
]
