"""The GEDS hose world: the grid's task with the hose simulated as a GEDS spline (docs/spec.md §4.6).

:class:`GedsHoseWorld` keeps the grid's action and outcome vocabulary; its moves are the compiled
step of :mod:`drrql.geds.step` (read its docstring for how each class is read off the spline).

* **Robots and cells.** Robot positions are grid cells — the *commanded* cells; robot k (1-based)
  holds the hose at the rest arc parameter u_k = k / N, so each piece between neighbouring
  attachments has rest length L cells (the hose is N·L·``CELL`` m long). The attachment points
  are pulled toward the cell centres × ``CELL`` by the model's bounded spring forces
  (k = 1e5 N/m here, so a robot gives way by millimetres).
* **Attachments** (``attachment``). ``"hinged"`` (default): the spline has a C0 joint at every
  robot (:func:`drrql.geds.spline.jointed_knots`) — each robot holds the hose in a swivel clamp,
  so the hose may turn there as the grid's polyline does, and a taut straight piece of chord L is
  unstrained whatever its neighbours do. ``"smooth"``: one C² curve through the attachments (the
  hose keeps its tangent through a clamp); a taut piece must then bend near the robot and
  stretches by about 1–2 % at converged resolution. docs/geds_report.md measures both; under
  ``"hinged"`` every configuration the grid allows settles unstrained.
* **Overstretch threshold.** A piece whose attachments are d cells apart has mean strain at least
  d / L − 1 (less the springs' give); the shortest chord the grid calls overstretch is
  √(⌊L²⌋ + 1) cells (3.1 % for L = 4). The default threshold is half of that
  (:func:`strain_threshold`, 1.54 % for L = 4): hinged legal pieces read below 0.1 %,
  overstretched ones at least 2.4 % (measured, docs/geds_report.md).
* **States and flags.** The state code is the grid's code of the commanded cells
  (:func:`drrql.rules.encode_state`), so grid-trained tables transfer unchanged. The obstacle
  flags are the grid kernel's flags of the cells (``flags="grid"``, what grid tables and collision
  vetoes are keyed by) or read off the spline (``flags="spline"``,
  :func:`drrql.geds.step.spline_flags`).
* **Start shape.** Each piece starts on the circular arc of its rest length through its two
  attachments (:func:`arc_control_points`), bulging to its left, and the quasi-static solve takes
  it from there; :meth:`GedsHoseWorld.settle_at` does the same for any configuration.
"""

from __future__ import annotations

import itertools
import math
import numbers
from typing import Any

import numpy as np

from .. import rules
from ..errors import ConfigError
from ..task import HoseTask, check_action
from . import elastica, readout, spline, step
from .model import GedsHose, HoseParams
from .readout import CELL

#: The world's default hose: the model's defaults with stiffer robot springs (1e5 N/m), so that
#: the robots hold their cells within millimetres.
DEFAULT_PARAMS = HoseParams(robot_k=1.0e5)
#: Spans of the spline per piece between robots in the hinged world (n = N·(m + 2) + 1 control
#: points for cubics): 6 — see docs/geds_report.md for the resolution study.
SPANS_PER_PIECE = 6
ATTACHMENTS = ("hinged", "smooth")
FLAG_SOURCES = {"grid": step.GRID_FLAGS, "spline": step.SPLINE_FLAGS}
MODES = {"static": step.STATIC, "dynamic": step.DYNAMIC}


def strain_threshold(
    task: HoseTask, fraction: float = 0.5, slack: float = 0.0, params: HoseParams | None = None
) -> float:
    """The overstretch threshold equivalent to the grid's L: ``fraction`` of the mean strain
    √(⌊L²⌋ + 1) / (L (1 + slack)) − 1 of the shortest chord the grid calls overstretch, for
    pieces of rest length L (1 + slack) (1.54 % for L = 4 without slack) — but at most
    ``fraction`` of F_max / ES, the strain at which the robots' bounded pull gives out (beyond it
    the hose drags the robots off their cells instead of stretching further: 5.1 % with the
    defaults, which caps the threshold only for short L)."""
    p = params or DEFAULT_PARAMS
    grid = math.sqrt(task.layout.max_d2 + 1) / (task.max_segment * (1 + slack)) - 1.0
    return fraction * min(grid, p.robot_fmax / p.axial_stiffness)


def _arc_angle(ratio: float) -> float:
    """θ ∈ (0, 2π] with sin(θ/2) / (θ/2) = ratio (the arc of length 1 over a chord ``ratio``)."""
    if ratio <= 1e-12:
        return 2.0 * math.pi
    lo, hi = 1e-12, 2.0 * math.pi
    for _ in range(80):  # bisection: the function falls monotonically on (0, 2π)
        mid = 0.5 * (lo + hi)
        if math.sin(mid / 2) / (mid / 2) > ratio:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _loop_heading(verts_m: np.ndarray, k: int, side: float) -> np.ndarray:
    """The chord direction to use for piece k of length 0 (both ends on one point P): the one
    whose loop (to ``side``) points away from the neighbouring pieces' chords at P."""
    p, away = verts_m[k], np.zeros(2)
    for j in (k - 1, k + 2):
        if 0 <= j < len(verts_m):
            d = verts_m[j] - p
            if np.hypot(*d) > 1e-12:
                away -= d / np.hypot(*d)
    norm = float(np.hypot(*away))
    away = away / norm if norm > 1e-12 else np.array([0.0, 1.0])
    return side * np.array([away[1], -away[0]])


def arc_control_points(
    verts_m: np.ndarray, knots: np.ndarray, degree: int, piece: float, sides: Any = 1.0
) -> np.ndarray:
    """Control points (n, 2) that put each piece of the polyline ``verts_m`` (N + 1, 2; m) on the
        circular arc of length ``piece`` through its two ends, bulging to the left of its chord
        (``sides`` = +1) or to the right (−1), per piece or for all; a piece of chord ``piece`` or
        more is straight, one of chord 0 a full circle pointing away from its neighbours (or toward them
    for the other side). Each
        control point sits at its Greville abscissa along its piece's arc, so the guess has (almost)
        the rest length: the quasi-static solve starts unstrained, on the buckled branch."""
    n = verts_m.shape[0] - 1
    sides = np.broadcast_to(np.asarray(sides, dtype=np.float64), (n,))
    xi = spline.greville(knots, degree)
    out = np.empty((len(xi), 2))
    arcs = []
    for k in range(n):
        a, d = verts_m[k], verts_m[k + 1] - verts_m[k]
        c = float(np.hypot(*d))
        e = d / c if c > 1e-12 else _loop_heading(verts_m, k, sides[k])
        theta = 0.0 if c >= piece * (1 - 1e-12) else _arc_angle(c / piece)
        arcs.append((a, d, e, theta, sides[k]))
    for j, s in enumerate(xi * n):
        k = min(int(s), n - 1)
        f = s - k
        a, d, e, theta, side = arcs[k]
        if theta == 0.0:
            out[j] = a + f * d
            continue
        radius = piece / theta
        normal = side * np.array([-e[1], e[0]])
        # the arc leaves a at angle −side·θ/2 from the chord and turns by side·θ
        centre = a + 0.5 * d - normal * radius * math.cos(theta / 2)
        start = math.atan2(*(a - centre)[::-1])
        ang = start - side * theta * f
        out[j] = centre + radius * np.array([math.cos(ang), math.sin(ang)])
    return out


class GedsHoseWorld:
    """The grid task with a GEDS hose; see the module docstring.

    Parameters
    ----------
    task:
        The grid's :class:`HoseTask` (cells, source, start, goal, L, check_crossing, rewards).
    params:
        :class:`HoseParams`; ``length``, ``n_ctrl`` and ``pieces`` are set by the world.
    n_control:
        Control points of the spline. Hinged: rounded to the nearest count N·(m + p − 1) + 1 with
        m ≥ 1 spans per piece (default m = :data:`SPANS_PER_PIECE`); smooth: exact (default 32).
    attachment:
        ``"hinged"`` or ``"smooth"`` (module docstring).
    max_strain:
        The overstretch threshold on a piece's mean strain (default :func:`strain_threshold`).
    mode:
        ``"static"`` (quasi-static Newton solve per move) or ``"dynamic"`` (implicit Euler at
        1 ms until every control-point speed is below 1 mm/s, at most 10 s).
    settle_time:
        Nominal seconds a move takes in the static mode (for the simulated-time count).
    n_samples:
        Centreline samples for the crossing read-outs (rounded to a multiple of N).
    flags:
        ``"grid"`` or ``"spline"``: which obstacle flags :meth:`flags` and the learners see.
    tol:
        Tolerance of the quasi-static solve (N, on the largest free generalized force).
    slack:
        Pieces of rest length L·(1 + slack) cells instead of L (0 by default; the study of
        docs/geds_report.md compares).
    """

    def __init__(
        self,
        task: HoseTask,
        params: HoseParams | None = None,
        n_control: int | None = None,
        attachment: str = "hinged",
        max_strain: float | None = None,
        mode: str = "static",
        settle_time: float = 1.0,
        n_samples: int = 160,
        flags: str = "grid",
        tol: float = 1e-4,
        slack: float = 0.0,
    ) -> None:
        for name, value, allowed in (
            ("attachment", attachment, ATTACHMENTS),
            ("mode", mode, tuple(MODES)),
            ("flags", flags, tuple(FLAG_SOURCES)),
        ):
            if value not in allowed:
                raise ConfigError(name, f"{value!r} is not allowed; choose {' or '.join(allowed)}")
        p = params or DEFAULT_PARAMS
        fewest = 1 if attachment == "hinged" else p.degree + 1  # smooth: one span at least
        if n_control is not None and not (
            isinstance(n_control, numbers.Integral)
            and not isinstance(n_control, bool | np.bool_)
            and n_control >= fewest
        ):
            raise ConfigError(
                "n_control", f"{n_control!r} is not allowed; must be an integer ≥ {fewest} or None"
            )
        self.task = task
        self.lay = task.layout
        self.attachment, self.mode, self.flag_source = attachment, mode, flags
        n = task.n_robots
        if attachment == "hinged":
            per = SPANS_PER_PIECE
            if n_control is not None:
                per = max(1, round((int(n_control) - 1) / n) - p.degree + 1)
            n_ctrl, pieces = n * (per + p.degree - 1) + 1, n
        else:
            n_ctrl, pieces = 32 if n_control is None else int(n_control), 1
        if not 0.0 <= slack < 1.0:
            raise ConfigError("slack", f"{slack!r} is not allowed; must be in [0, 1)")
        self.slack = float(slack)
        length = n * task.max_segment * (1.0 + slack) * CELL
        self.params = p.replace(length=length, n_ctrl=n_ctrl, pieces=pieces)
        self.max_strain = float(
            strain_threshold(task, slack=slack, params=p) if max_strain is None else max_strain
        )
        self.robot_u = np.arange(1, n + 1) / n
        src = np.array(task.source, dtype=np.float64) * CELL
        self.hose = h = GedsHose(self.params, source=tuple(src), robot_u=tuple(self.robot_u))
        self.verts = task.start_vertices
        self.arrays = self._arrays(n_samples, settle_time, tol)
        self.settle_at(self.verts, max_iter=2000)
        self.arrays.start_x[:] = h.x
        self.arrays.start_targets[:] = h.targets
        self._start_verts = self.verts.copy()
        self._new = np.empty_like(self.verts)
        self.reset()
        self.arrays.counters[:] = 0
        self.arrays.outcomes[:] = 0
        self.arrays.clock[0] = 0.0

    def describe(self) -> dict[str, Any]:
        """The world's settings (for run manifests and reports)."""
        return {
            "attachment": self.attachment,
            "n_control": self.params.n_ctrl,
            "slack": self.slack,
            "max_strain": self.max_strain,
            "mode": self.mode,
            "flags": self.flag_source,
            "tol": float(self.arrays.tol),
            "robot_k": float(self.params.robot_k),
        }

    def with_physics(self, physics: int) -> GedsHoseWorld:
        """This world with its ``physics`` code replaced (:data:`drrql.geds.step.GRID_RULES` runs
        the grid's own rules through the GEDS step: the parity tests)."""
        self.arrays = self.arrays.replace(physics=int(physics))
        return self

    def _arrays(self, n_samples: int, settle_time: float, tol: float) -> step.GedsArrays:
        h, n = self.hose, self.task.n_robots
        q = h.quad
        q_piece = np.minimum((q.u * n).astype(np.int64), n - 1)
        spp = max(1, int(n_samples) // n)
        us = np.concatenate([np.linspace(k / n, (k + 1) / n, spp + 1)[:-1] for k in range(n)])
        samples = spline.tables_at(np.append(us, 1.0), h.knots, h.params.degree)
        p = h.params
        piece_ctrl = (p.n_ctrl - 1) // n if p.pieces == n else 0
        table = (
            elastica.piece_table(piece_ctrl - p.degree + 1, p.degree)
            if piece_ctrl
            else np.zeros((2, 1, 2))
        )
        return step.GedsArrays.of(
            x=h.x, v=h.v, targets=h.targets, start_x=h.x.copy(), start_targets=h.targets.copy(),
            xi=spline.greville(h.knots, h.params.degree), first=q.first, b1=q.b1, b2=q.b2,
            ws=h.ws, a0=h.a0, k0=h.k0, f_ext=h.f_ext, fixed=h.fixed, att_first=h.att_first,
            att_b0=h.att_b0, robot_k=h.robot_k, robot_c=h.robot_c, robot_fmax=h.robot_fmax,
            q_piece=q_piece, piece_rest=np.bincount(q_piece, weights=h.ws, minlength=n),
            s_first=samples.first, s_b0=samples.b0, pts=np.zeros((len(samples.u), 2)), x_before=h.x.copy(),
            targets_before=h.targets.copy(),
            mband=h.mband, elastica=table, counters=np.zeros(4, dtype=np.int64), outcomes=np.zeros(6, dtype=np.int64), clock=np.zeros(1), ES=h.ES,
            EI=h.EI, alpha=p.alpha, beta=p.beta, n_pieces=n, piece_ctrl=piece_ctrl, spp=spp,
            tol=float(tol), max_iter=50, max_step=0.25 * h.params.span_length,
            max_strain=self.max_strain, cell=CELL, reach=0.5 * p.diameter, settle_time=float(settle_time), dt=1e-3,
            v_tol=1e-3, max_time=10.0, physics=MODES[self.mode],
            flag_source=FLAG_SOURCES[self.flag_source],
        )  # fmt: skip

    # ------------------------------------------------------------------ state
    def reset(self) -> np.ndarray:
        """Back to the start cells and the start equilibrium; returns the positions."""
        rules.copy_vertices(self._start_verts, self.verts)
        step.geds_reset(self.arrays)
        return self.positions

    def settle_at(self, verts: np.ndarray, sides: Any = None, max_iter: int = 2000) -> bool:
        """Put the robots on the cells of ``verts`` (N + 1, 2) and the hose at rest there.

        Each piece starts on its arc (:func:`arc_control_points`) bulging to ``sides`` (+1 left,
        −1 right, per piece or for all), then the quasi-static solve runs. ``sides=None`` tries
        every pattern (N ≤ 8; else all-left and alternating) and keeps the rest shape of least
        potential energy among those whose centreline does not cross itself (of all, if none
        is simple). Returns whether the shape kept is simple."""
        h, n = self.hose, self.task.n_robots
        verts = np.asarray(verts, dtype=np.int64)
        verts_m = verts.astype(np.float64) * CELL
        piece = self.params.length / n
        if sides is None:
            patterns = (
                [np.array(p_) for p_ in itertools.product((1.0, -1.0), repeat=n)]
                if n <= 8
                else [np.ones(n), (-1.0) ** np.arange(n)]
            )
        else:
            patterns = [np.broadcast_to(np.asarray(sides, dtype=np.float64), (n,))]
        best: tuple[bool, float, np.ndarray] | None = None
        for pattern in patterns:
            h.x[:] = arc_control_points(verts_m, h.knots, h.params.degree, piece, pattern).ravel()
            h.targets[:] = verts_m[1:]
            h.solve_static(tol=self.arrays.tol, max_iter=max_iter)
            key = (not self.self_intersects(), -float(h.potential()[0]), h.x.copy())
            if best is None or key[:2] > best[:2]:
                best = key
        assert best is not None
        h.x[:] = best[2]
        h.v[:] = 0.0
        h.targets[:] = verts_m[1:]
        rules.copy_vertices(verts, self.verts)
        return best[0]

    @property
    def positions(self) -> np.ndarray:
        """The robots' commanded cells (N, 2) int64 (a copy)."""
        return self.verts[1:].copy()

    @property
    def moves(self) -> int:
        """Moves made since the world was built."""
        return int(self.arrays.counters[step.MOVES])

    @property
    def sim_time(self) -> float:
        """Simulated seconds: solves × ``settle_time`` (static) or integrated time (dynamic)."""
        return float(self.arrays.clock[0])

    @sim_time.setter
    def sim_time(self, value: float) -> None:
        self.arrays.clock[0] = value

    def code(self) -> int:
        """The grid's offset-tuple state code of the commanded cells."""
        return int(rules.encode_state(self.verts, self.lay, self.task.disc_index))

    def flags(self, robot: int) -> int:
        """The obstacle flags of ``robot`` the learner sees (``flags``: grid or spline)."""
        return int(step.geds_flags(self.lay, self.arrays, self.verts, int(robot), self._new))

    def spline_flags(self, robot: int) -> int:
        """The obstacle flags of ``robot`` read off the spline (whatever ``flags`` says)."""
        return int(step.spline_flags(self.lay, self.arrays, self.verts, int(robot)))

    def shape(self, n: int = 200) -> np.ndarray:
        """The sampled centreline (n, 2) in metres."""
        return self.hose.points(n)

    def strain(self) -> float:
        """The largest engineering strain along the hose now (at the quadrature points)."""
        return float(self.hose.stretch().max())

    def piece_strain(self) -> np.ndarray:
        """Mean engineering strain of each hose piece between attachment points, (N,)."""
        return step.piece_strains(self.arrays, np.empty(self.task.n_robots))

    def self_intersects(self) -> bool:
        """Whether the sampled centreline crosses itself now."""
        return bool(step.curve_self_intersects(step.sample_curve(self.arrays)))

    # ------------------------------------------------------------------ the move
    def move(self, actions) -> tuple[int, int, float]:
        """A joint move: (outcome code, violation bits, reward). The robots' cells advance to the
        commanded ones whatever the outcome; after a terminal outcome call :meth:`reset`."""
        acts = self.task.check_actions(actions)
        outcome, bits, reward = step.geds_joint_move(
            self.lay, self.task.disc_index, self.arrays, self.verts, acts, self._new
        )
        rules.copy_vertices(self._new, self.verts)
        return int(outcome), int(bits), float(reward)

    def local_move(self, robot: int, action: int) -> tuple[int, int, float]:
        """Robot (0-based) does ``action``, everybody else ``none``: (outcome, bits, reward)."""
        robot = self.task.check_robot(robot)
        action = check_action(action)
        outcome, bits, reward = step.geds_local_move(
            self.lay, self.task.disc_index, self.arrays, self.verts, robot, action, self._new
        )
        rules.copy_vertices(self._new, self.verts)
        return int(outcome), int(bits), float(reward)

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
    "ATTACHMENTS",
    "GedsHoseWorld",
    "arc_control_points",
    "strain_threshold",
]
