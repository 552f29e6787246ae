"""The GEDS hose world: the grid's round-robin task with the hose simulated as a GEDS spline.

:class:`GedsHoseWorld` keeps the grid's action and outcome vocabulary (docs/spec.md §1, §4.6):

* **Robots and cells.** Robot positions are grid cells — the *commanded* cells. Robot k
  (1-based) holds the hose at the rest arc parameter u_k = k / N, so each hose piece between
  neighbouring attachment points has rest length L cells (the hose is N·L·``CELL`` m long; the
  ``length`` of the given :class:`HoseParams` is replaced by it).
  ``overstretch`` is read per piece: the mean strain of a piece (its length over L·CELL, minus
  one; :meth:`GedsHoseWorld.piece_strain`) above the threshold. The peak strain
  (:func:`readout.overstretched`) is not used: with 32 control points a tight slack loop (2 m of
  hose over a 0.5 m chord) reads a spurious local 3 % where the spline cannot follow the shape. The attachment points are pulled
  toward the cell centres × ``CELL`` (0.5 m) by the model's bounded spring forces.
* **A local move** commands one robot one cell (or ``none``); the hose shape is then the
  quasi-static equilibrium (:meth:`GedsHose.solve_static`, warm-started from the previous shape)
  or, in ``mode="dynamic"``, the shape after :meth:`GedsHose.settle` (implicit Euler at 1 ms).
* **Rule classes.** ``out_of_bounds`` and ``collision`` come from the robots' cells through the
  grid kernel itself (:func:`drrql.rules.local_move_into`; only those two bits of its answer are
  kept). ``overstretch`` is the strain read-out (per piece, below), and
  ``hose_crossing`` (only when the task's ``check_crossing`` is on, as on the grid) is a
  self-intersection of the sampled centreline or the moving robot's straight path (its old
  attachment point → its new commanded point) over the old curve away from its own attachment
  (:func:`readout.path_crosses_hose`). Outcome and reward: the grid's
  :func:`drrql.rules.outcome_of` and :func:`drrql.rules.reward_of`.
* **Overstretch mapping (L → strain threshold).** A hose piece of rest length L cells whose
  attachment points are d cells apart has mean engineering strain at least d / L − 1, so its peak
  strain exceeds any threshold below d / L − 1. The shortest chord the grid calls overstretch is
  √(⌊L²⌋ + 1) cells (√17 ≈ 4.123 for L = 4: 3.1 % mean strain if the robots held their cells
  exactly). The robots give way a little under the tension (spring k = 1e5 N/m, force cap
  F_max = 1 kN), which lowers the piece's mean strain to about 2.6 % (measured, 32 control
  points); a taut piece of chord exactly L that turns 90° at a robot shows about 1.0 % (the
  spline rounds the corner; 1.75 % peak). The default threshold is therefore
  0.7 × (√(⌊L²⌋ + 1) / L − 1) = 2.16 % for L = 4 (:func:`strain_threshold`): every move the
  grid calls overstretch is overstretch here, and taut legal pieces are not (both checked by
  the tests). 32 control points are the default because
  16 cannot hold the slack of the paper's start (2 m of hose over 1.1 m chords) without a
  spurious strain of 4–8 % (measured: 16 → 8.1 %, 24 → 1.5 %, 32 → 0.54 % at the start).
  A move that the spline does not flag but whose cells the grid's state code cannot represent
  (a segment longer than L) is counted as overstretch too — the table has no row for it.
* **States.** The state code is the grid's offset-tuple code of the commanded cells
  (:func:`drrql.rules.encode_state`), so tables trained on the grid transfer unchanged. The
  obstacle flags are the grid kernel's flags of the commanded cells
  (:func:`drrql.rules.obstacle_flags`) — an *approximation* of the GEDS hose (the spline's
  curve is not consulted), chosen because it is cheap, a function of the discretized state, and
  identical to what the grid-trained tables and collision vetoes are keyed by.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .. import rules
from ..constants import (
    ACTION_DELTAS,
    COLLISION_BIT,
    HOSE_CROSSING_BIT,
    NONE,
    OUT_OF_BOUNDS_BIT,
    OVERSTRETCH_BIT,
)
from ..task import HoseTask, check_action
from . import readout, spline
from .model import GedsHose, HoseParams
from .readout import CELL

GRID_BITS = OUT_OF_BOUNDS_BIT | COLLISION_BIT  # the classes taken from the robots' cells
#: The world's default hose: the model's defaults with stiffer robot springs (1e5 N/m), so that
#: the robots hold their cells within millimetres and the strain read-out separates the grid's
#: classes (see "Overstretch mapping").
DEFAULT_PARAMS = HoseParams(robot_k=1.0e5)


def strain_threshold(task: HoseTask, fraction: float = 0.7) -> float:
    """The overstretch threshold equivalent to the grid's L: ``fraction`` of the mean strain
    √(⌊L²⌋ + 1) / L − 1 of the shortest chord the grid calls overstretch (2.16 % for L = 4)."""
    return fraction * (math.sqrt(task.layout.max_d2 + 1) / task.max_segment - 1.0)


def initial_control_points(verts_m: np.ndarray, hose: GedsHose, bulge: float = 0.01) -> np.ndarray:
    """A guess of the hose over the polyline ``verts_m`` (N + 1, 2) in metres: each control point
    on its piece at its Greville abscissa, bulged sideways by a half sine whose amplitude roughly
    takes up the piece's slack (so the Newton solve starts on the buckled branch)."""
    n = verts_m.shape[0] - 1
    piece = hose.params.length / n
    xi = spline.greville(hose.knots, hose.params.degree)
    out = np.empty((len(xi), 2))
    for j, s in enumerate(xi * n):
        k = min(int(s), n - 1)
        f = s - k
        a, b = verts_m[k], verts_m[k + 1]
        d = b - a
        c = float(np.hypot(*d))
        amp = 0.0
        if c < piece:
            amp = bulge * (c / math.pi) * 2.0 * math.sqrt(piece / max(c, 1e-3) - 1.0)
        normal = np.array([-d[1], d[0]]) / c if c > 0 else np.array([0.0, 1.0])
        out[j] = a + f * d + amp * math.sin(math.pi * f) * normal
    return out


class GedsHoseWorld:
    """The grid task with a GEDS hose; see the module docstring.

    Parameters
    ----------
    task:
        The grid's :class:`HoseTask` (cells, source, start, goal, L, check_crossing, rewards).
    params:
        :class:`HoseParams`; ``length`` and ``n_ctrl`` are set from the task and ``n_control``.
    n_control:
        Control points of the spline.
    max_strain:
        The overstretch threshold on the engineering strain (see "Overstretch mapping").
    mode:
        ``"static"`` (quasi-static Newton solve per move) or ``"dynamic"`` (settle by implicit Euler).
    settle_time:
        Nominal seconds a move takes in the static mode (for the simulated-time count).
    n_samples:
        Centreline samples for the crossing read-outs.
    """

    def __init__(
        self,
        task: HoseTask,
        params: HoseParams | None = None,
        n_control: int = 32,
        max_strain: float | None = None,
        mode: str = "static",
        settle_time: float = 1.0,
        n_samples: int = 160,
    ) -> None:
        if mode not in ("static", "dynamic"):
            raise ValueError(f"mode: {mode!r} is not allowed; choose static or dynamic")
        self.task = task
        self.lay = task.layout
        n = task.n_robots
        p = params or DEFAULT_PARAMS
        self.params = p.replace(length=n * task.max_segment * CELL, n_ctrl=int(n_control))
        self.max_strain = float(strain_threshold(task) if max_strain is None else max_strain)
        self.mode = mode
        self.settle_time = float(settle_time)
        self.n_samples = int(n_samples)
        src = np.array(task.source, dtype=np.float64) * CELL
        self.robot_u = np.arange(1, n + 1) / n
        self.hose = GedsHose(self.params, source=tuple(src), robot_u=tuple(self.robot_u))
        self._start_verts = task.start_vertices
        start_m = self._start_verts.astype(np.float64) * CELL
        self.hose.x[:] = initial_control_points(start_m, self.hose).ravel()
        self.hose.targets[:] = start_m[1:]
        self.hose.solve_static(max_iter=2000)
        self._start_x = self.hose.x.copy()
        self.verts = self._start_verts.copy()
        self._new = np.empty_like(self.verts)
        self.moves = 0
        self.sim_time = 0.0
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> np.ndarray:
        """Back to the start cells and the start equilibrium; returns the positions."""
        rules.copy_vertices(self._start_verts, self.verts)
        self.hose.x[:] = self._start_x
        self.hose.v[:] = 0.0
        self.hose.targets[:] = self.verts[1:].astype(np.float64) * CELL
        return self.positions

    @property
    def positions(self) -> np.ndarray:
        """The robots' commanded cells (N, 2) int64 (a copy)."""
        return self.verts[1:].copy()

    def code(self) -> int:
        """The grid's offset-tuple state code of the commanded cells."""
        return int(rules.encode_state(self.verts, self.lay, self.task.disc_index))

    def flags(self, robot: int) -> int:
        """The grid kernel's obstacle flags of ``robot`` at the commanded cells (see docstring)."""
        return int(rules.obstacle_flags(self.verts, robot, self.lay, np.empty_like(self.verts)))

    def shape(self, n: int = 200) -> np.ndarray:
        """The sampled centreline (n, 2) in metres."""
        return self.hose.points(n)

    def strain(self) -> float:
        """The largest engineering strain along the hose now."""
        return float(self.hose.stretch().max())

    def piece_strain(self) -> np.ndarray:
        """Mean engineering strain of each hose piece between attachment points, (N,): its
        length over its rest length L·CELL, minus one (from the strain at the quadrature points)."""
        q = self.hose.quad
        piece = np.minimum((q.u * self.task.n_robots).astype(np.int64), self.task.n_robots - 1)
        w = self.hose.ws
        num = np.bincount(piece, weights=w * self.hose.stretch(), minlength=self.task.n_robots)
        return num / np.bincount(piece, weights=w, minlength=self.task.n_robots)

    # ------------------------------------------------------------------ the move
    def _relax(self) -> None:
        if self.mode == "static":
            self.hose.solve_static()
            self.sim_time += self.settle_time
        else:
            self.sim_time += self.hose.settle(dt=1e-3, max_time=10.0, v_tol=1e-3)

    def classes(self, actions: np.ndarray) -> tuple[int, np.ndarray]:
        """Apply a joint move (one action per robot) to the hose — targets, equilibrium — and
        return (violation bits, new vertices). A round-robin move is the joint move with ``none``
        elsewhere, as on the grid."""
        lay = self.lay
        new = self._new
        _, grid_bits = rules.joint_move_into(self.verts, actions, lay, new)
        bits = int(grid_bits) & GRID_BITS
        old_points = self.hose.robot_points().copy()
        crossing = False
        if lay.check_crossing:
            for robot, action in enumerate(actions):
                if action == NONE or crossing:
                    continue
                target = (self.verts[robot + 1] + ACTION_DELTAS[action]).astype(np.float64) * CELL
                crossing = readout.path_crosses_hose(
                    self.hose, old_points[robot], target, exclude_u=float(self.robot_u[robot]),
                    margin_u=1.0 / self.task.n_robots, n_samples=self.n_samples,
                )  # fmt: skip
        self.hose.targets[:] = new[1:].astype(np.float64) * CELL
        self._relax()
        self.moves += 1
        if self.piece_strain().max() > self.max_strain:
            bits |= OVERSTRETCH_BIT
        if lay.check_crossing and (
            crossing or readout.self_intersects(self.hose, n_samples=self.n_samples)
        ):
            bits |= HOSE_CROSSING_BIT
        if not bits & OVERSTRETCH_BIT and rules.encode_state(new, lay, self.task.disc_index) < 0:
            bits |= OVERSTRETCH_BIT  # the state code cannot represent it (see docstring)
        return bits, new

    def move(self, actions) -> tuple[int, int, float]:
        """A joint move: (outcome code, violation bits, reward). The robots' cells advance to the
        commanded ones whatever the outcome; after a terminal outcome call :meth:`reset`."""
        acts = self.task.check_actions(actions)
        bits, new = self.classes(acts)
        outcome = int(rules.outcome_of(bits, new, self.lay))
        reward = float(rules.reward_of(outcome, bits, self.lay))
        rules.copy_vertices(new, self.verts)
        return outcome, bits, reward

    def local_move(self, robot: int, action: int) -> tuple[int, int, float]:
        """Robot (0-based) does ``action``, everybody else ``none``: (outcome, bits, reward)."""
        robot = self.task.check_robot(robot)
        actions = [NONE] * self.task.n_robots
        actions[robot] = check_action(action)
        return self.move(actions)

    def draw(self, ax=None):
        """The spline hose, robots and goal in grid units (matplotlib axes)."""
        return readout.draw(
            self.hose, ax=ax, goal=self.task.goal,
            half=max(self.task.half_width, self.task.half_height),
        )  # fmt: skip


#: The PettingZoo environments moved to :mod:`drrql.envs.geds_hose_v0`; these names still import
#: from here (loaded on first use, so this module does not import the environments).
_MOVED = ("GedsAECEnv", "GedsParallelEnv", "geds_env", "geds_parallel_env")


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        from ..envs import geds_hose_v0

        return getattr(geds_hose_v0, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "GedsHoseWorld",
    "initial_control_points",
    "strain_threshold",
]
