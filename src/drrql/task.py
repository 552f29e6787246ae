"""`HoseTask`: the frozen, validated configuration of the hose task (docs/spec.md §1), and its Python shell.

The defaults are the paper's experiment as the authors ran it: a 19×19 grid (−9 … 9), the source
at (0, 0), four robots starting at R1 (1,2), R2 (3,1), R3 (2,3), R4 (2,5), the tip's goal at
(−2,−2), segments of at most L = 4 cells, rewards +10 / −1 / 0, 400 training cycles.

Tasks are changed with :func:`dataclasses.replace` (which validates again), never mutated.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import operator
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np

from . import rules
from .constants import (
    ACTION_NAMES,
    MOVES,
    N_ACTIONS,
    NONE,
    OUTCOME_NAMES,
    VIOLATION_NAMES,
    violation_names,
)
from .errors import ConfigError, shown

PAPER_START: tuple[tuple[int, int], ...] = ((1, 2), (3, 1), (2, 3), (2, 5))
#: Bounds of the fields (what the tables, the tip-cell record and 64-bit state codes allow).
MAX_HALF_SIZE = 1000
MAX_CYCLES = 1_000_000
MAX_SEGMENT = 100.0
MAX_REWARD = 1e6
#: Most robots: a state code has N digits in base D ≥ 2 and must fit in 62 bits.
MAX_ROBOTS = 62
PAPER_GOAL: tuple[int, int] = (-2, -2)
#: Characters of an ASCII map (rows from top = largest y; the centre cell is (0, 0)).
MAP_LEGEND = {"S": "source", "G": "goal", ".": "free cell", "1-9": "robot k in hose order"}


@dataclass(frozen=True)
class MoveResult:
    """What one (joint or round-robin) move did."""

    positions: np.ndarray  # (N, 2) int64, the robots after the move (possibly violating)
    reward: float  # the global reward of the move
    outcome: str  # "ok", "goal" or the first violated class
    violations: tuple[str, ...]  # every violated class, in the spec's order
    bits: int  # the violations as a bitmask (bit c = VIOLATION_NAMES[c])

    @property
    def terminal(self) -> bool:
        """Whether the episode ends here (goal or an undesired terminal state)."""
        return self.outcome != "ok"


def _cell(value: Any, name: str) -> tuple[int, int]:
    """Normalize a cell given as any length-2 integer sequence."""
    if isinstance(value, str | bytes | dict | set | frozenset):
        raise ConfigError(name, f"{shown(value)} is not a cell; expected two integers (x, y)")
    try:
        x, y = value
    except (TypeError, ValueError):
        raise ConfigError(
            name, f"{shown(value)} is not a cell; expected two integers (x, y)"
        ) from None
    for v in (x, y):
        if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Integral):
            raise ConfigError(name, f"{shown(value)} is not a cell; coordinates must be integers")
    return int(x), int(y)


def _bounded_int(value: Any, name: str, lo: int, hi: int) -> int:
    if (
        isinstance(value, bool | np.bool_)
        or not isinstance(value, numbers.Integral)
        or not lo <= int(value) <= hi
    ):
        raise ConfigError(
            name, f"{shown(value)} is not allowed; must be an integer in {lo} … {hi:,}"
        )
    return int(value)


def disc_size(max_d2: int) -> int:
    """D, the number of integer offsets (dx, dy) with dx² + dy² ≤ max_d2, counted in O(√max_d2)."""
    import math

    radius = math.isqrt(max_d2)
    return sum(2 * math.isqrt(max_d2 - dx * dx) + 1 for dx in range(-radius, radius + 1))


def reach_problem(source: tuple[int, int], goal: tuple[int, int], n: int, max_d2: int) -> bool:
    """Whether the tip can never stand on ``goal``: the tip is the source plus N segment
    offsets, each a lattice point of the disc dx² + dy² ≤ max_d2, so (every lattice polygon
    having the integer decomposition property) it reaches exactly the lattice points of N times
    the convex hull of those offsets; the goal must be one of them."""
    import math

    gx, gy = goal[0] - source[0], goal[1] - source[1]
    radius = math.isqrt(max_d2)
    if radius == 0:
        return (gx, gy) != (0, 0)
    points = []
    for dx in range(-radius, radius + 1):
        dy = math.isqrt(max_d2 - dx * dx)
        points += [(dx, -dy), (dx, dy)]
    points = sorted(set(points))

    def cross(o: tuple[int, int], a: tuple[int, int], b: tuple[int, int]) -> int:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[int, int]] = []
    upper: list[tuple[int, int]] = []
    for p in points:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(points):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = lower[:-1] + upper[:-1]  # counter-clockwise
    for a, b in zip(hull, hull[1:] + hull[:1], strict=True):
        # (g − N·a) × (N·b − N·a) ≥ 0 on the outer side of edge a → b
        if (b[0] - a[0]) * (gy - n * a[1]) - (b[1] - a[1]) * (gx - n * a[0]) < 0:
            return True
    return False


@dataclass(frozen=True)
class HoseTask:
    """The hose transportation task: grid, source, robots, goal, hose length, noise, caps.

    Every field has the paper's default; any combination is validated on construction and an
    invalid one raises :class:`drrql.ConfigError` naming the field and what is allowed.
    """

    half_width: int = 9
    """The grid's cells run −half_width … half_width in x (9: the paper's 19×19 grid)."""
    half_height: int = None  # type: ignore[assignment]  # None on input: the same as half_width
    """Cells −half_height … half_height in y; None means the same as ``half_width``."""
    source: tuple[int, int] = (0, 0)
    """The fixed end of the hose, V_0. Not an obstacle: a robot may stand on it."""
    start: tuple[tuple[int, int], ...] = PAPER_START
    """Start cells of robots R1 … RN in hose order; RN holds the tip. N = len(start)."""
    goal: tuple[int, int] = PAPER_GOAL
    """The cell the tip (RN) must reach."""
    max_segment: float = 4.0
    """L: the longest allowed hose segment, Euclidean between cell centres."""
    check_crossing: bool = True
    """Check the ``hose_crossing`` class (the authors' code never did; the paper lists it)."""
    slip: float = 0.0
    """Probability that an acting robot's action is replaced by a uniform random one (0 = the paper)."""
    max_cycles: int = 400
    """Training episode cap in cycles (N local moves, or one joint step) before truncation."""
    goal_reward: float = 10.0
    """Reward on reaching the goal (paper: +10)."""
    violation_reward: float = -1.0
    """Reward on an undesired terminal state (paper: −1)."""
    penalty_per_class: bool = False
    """Give ``violation_reward`` once per violated class (the authors' code) instead of once."""

    _square: bool = field(init=False, repr=False, compare=False)
    _layout: rules.Layout = field(init=False, repr=False, compare=False)
    _disc: np.ndarray = field(init=False, repr=False, compare=False)
    _disc_index: np.ndarray = field(init=False, repr=False, compare=False)
    _unsolvable: str | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # cheap checks first (types and bounds), then the ones that build or run anything
        set_ = object.__setattr__
        for name in ("half_width", "max_cycles"):
            hi = MAX_HALF_SIZE if name == "half_width" else MAX_CYCLES
            set_(self, name, _bounded_int(getattr(self, name), name, 1, hi))
        set_(self, "_square", self.half_height is None)
        if self.half_height is None:
            set_(self, "half_height", self.half_width)
        set_(self, "half_height", _bounded_int(self.half_height, "half_height", 1, MAX_HALF_SIZE))
        set_(self, "source", _cell(self.source, "source"))
        set_(self, "goal", _cell(self.goal, "goal"))
        if isinstance(self.start, str | bytes | dict) or not isinstance(
            self.start, Sequence | np.ndarray
        ):
            raise ConfigError("start", f"{shown(self.start)} is not a list of cells")
        if len(self.start) > MAX_ROBOTS:
            raise ConfigError(
                "start", f"{len(self.start)} robots; at most {MAX_ROBOTS} (64-bit state codes)"
            )
        start = tuple(_cell(c, f"start[{i}]") for i, c in enumerate(self.start))
        if len(start) < 1:
            raise ConfigError("start", "needs at least one robot (N ≥ 1)")
        set_(self, "start", start)
        for name in ("max_segment", "slip", "goal_reward", "violation_reward"):
            value = getattr(self, name)
            if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
                raise ConfigError(name, f"{shown(value)} is not a number")
            try:
                finite = math.isfinite(float(value))
            except OverflowError:  # an integer beyond any float
                raise ConfigError(name, f"{shown(value)} is too large for a number") from None
            if not finite:
                raise ConfigError(name, f"{shown(value)} is not allowed; must be finite")
            set_(self, name, float(value))
        if not 0 < self.max_segment <= MAX_SEGMENT:
            raise ConfigError(
                "max_segment",
                f"{self.max_segment} is not allowed; must lie in (0, {MAX_SEGMENT:g}]",
            )
        if not 0.0 <= self.slip <= 1.0:
            raise ConfigError("slip", f"{self.slip} is not allowed; must lie in [0, 1]")
        if not 0 < self.goal_reward <= MAX_REWARD:
            raise ConfigError(
                "goal_reward", f"{self.goal_reward} is not allowed; must lie in (0, {MAX_REWARD:g}]"
            )
        if not -MAX_REWARD <= self.violation_reward < 0:
            raise ConfigError(
                "violation_reward",
                f"{self.violation_reward} is not allowed; must lie in [−{MAX_REWARD:g}, 0)",
            )
        for name in ("check_crossing", "penalty_per_class"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ConfigError(name, f"{shown(value)} is not allowed; must be true or false")
            set_(self, name, bool(value))
        self._check_cells()
        max_d2 = int(Fraction(self.max_segment) ** 2)  # ⌊L²⌋, exactly
        offsets = disc_size(max_d2)
        if offsets > 1 and math.log2(offsets) * self.n_robots >= 62:
            raise ConfigError(
                "start",
                f"{self.n_robots} robots with max_segment {self.max_segment} give "
                f"{offsets}^{self.n_robots} offset tuples, too many for 64-bit state codes",
            )
        set_(self, "_layout", self._build_layout())
        self._check_start()
        set_(self, "_unsolvable", self._goal_problem(max_d2))

    # ------------------------------------------------------------------ validation

    def _grid_text(self) -> str:
        return f"−{self.half_width} ≤ x ≤ {self.half_width}, −{self.half_height} ≤ y ≤ {self.half_height}"

    def in_grid(self, cell: Sequence[int]) -> bool:
        """Whether a cell lies on the grid."""
        return abs(cell[0]) <= self.half_width and abs(cell[1]) <= self.half_height

    def _check_cells(self) -> None:
        if not self.in_grid(self.source):
            raise ConfigError(
                "source", f"{shown(self.source)} is off the grid ({self._grid_text()})"
            )
        if not self.in_grid(self.goal):
            raise ConfigError("goal", f"{shown(self.goal)} is off the grid ({self._grid_text()})")
        for i, cell in enumerate(self.start):
            if not self.in_grid(cell):
                raise ConfigError(
                    f"start[{i}]", f"{shown(cell)} is off the grid ({self._grid_text()})"
                )
        if self.start[-1] == self.goal:
            raise ConfigError(
                "goal", f"{self.goal} is the tip's start cell; the task would be done"
            )

    def _goal_problem(self, max_d2: int) -> str | None:
        """Why the tip can never stand on the goal, or None."""
        n = self.n_robots
        if self.goal == self.source and n > 1 and self.check_crossing:
            return (
                f"{self.goal} is the source: with {n} robots the tip there closes the hose on "
                "itself (a hose_crossing), so it can never be reached"
            )
        if reach_problem(self.source, self.goal, n, max_d2):
            gap = math.dist(self.source, self.goal)
            return (
                f"{self.goal} is beyond the hose's reach: {n} segment(s) of at most "
                f"L = {self.max_segment:g} cannot span the {gap:.2f} cells from the source "
                f"{self.source}"
            )
        return None

    @property
    def solvability_problem(self) -> str | None:
        """Why no episode can ever reach the goal (the goal is the source and the hose crossing
        is checked, or the goal lies beyond the hose's reach), or None. Such a task is a valid
        board for the rules and the search (which answers "unreachable"), but nothing to learn."""
        return self._unsolvable

    def check_solvable(self) -> None:
        """Raise ConfigError naming ``goal`` when :attr:`solvability_problem` is set (training
        configs, :class:`drrql.config.RunConfig`, call this)."""
        if self._unsolvable:
            raise ConfigError("goal", self._unsolvable)

    def _check_start(self) -> None:
        start = self.start_vertices
        bits = rules.violated_classes(start, start, self._layout)
        if bits:
            raise ConfigError(
                "start",
                f"{list(self.start)} already violates {', '.join(violation_names(bits))}; "
                "the start must satisfy every rule (distinct cells, segments ≤ max_segment"
                + (", a simple hose polyline)" if self.check_crossing else ")"),
            )

    def _build_layout(self) -> rules.Layout:
        max_d2 = int(Fraction(self.max_segment) ** 2)  # ⌊L²⌋, exactly
        disc, disc_index, radius = rules.build_disc(max_d2)
        disc.setflags(write=False)
        disc_index.setflags(write=False)
        if float(disc.shape[0]) ** self.n_robots >= 2.0**62:  # checked before; kept exact
            raise ConfigError(
                "start",
                f"{self.n_robots} robots with max_segment {self.max_segment} give "
                f"{disc.shape[0]}^{self.n_robots} offset tuples, too many for 64-bit state codes",
            )
        set_ = object.__setattr__
        set_(self, "_disc", disc)
        set_(self, "_disc_index", disc_index)
        return rules.Layout(
            n_robots=self.n_robots,
            half_width=self.half_width,
            half_height=self.half_height,
            source_x=self.source[0],
            source_y=self.source[1],
            goal_x=self.goal[0],
            goal_y=self.goal[1],
            max_d2=max_d2,
            check_crossing=self.check_crossing,
            max_cycles=self.max_cycles,
            slip=self.slip,
            goal_reward=self.goal_reward,
            violation_reward=self.violation_reward,
            penalty_per_class=self.penalty_per_class,
            disc_radius=radius,
            n_offsets=int(disc.shape[0]),
        )

    # ------------------------------------------------------------------ properties

    @property
    def n_robots(self) -> int:
        """N, the number of robots."""
        return len(self.start)

    @property
    def layout(self) -> rules.Layout:
        """The task as the compiled kernel sees it."""
        return self._layout

    @property
    def start_positions(self) -> np.ndarray:
        """The start cells as an (N, 2) int64 array (a fresh copy)."""
        return np.array(self.start, dtype=np.int64).reshape(-1, 2)

    @property
    def start_vertices(self) -> np.ndarray:
        """The start as the kernel's (N + 1, 2) hose vertex array (row 0 = the source)."""
        return rules.hose_vertices(self.start_positions, self._layout)

    def vertices(self, positions: Any) -> np.ndarray:
        """Validated robot positions (N, 2) as the kernel's (N + 1, 2) vertex array."""
        return rules.hose_vertices(self.check_positions(positions), self._layout)

    @property
    def disc(self) -> np.ndarray:
        """(D, 2) int64: the offsets a segment may take, in state-code digit order (read-only)."""
        return self._disc

    @property
    def disc_index(self) -> np.ndarray:
        """(2R+1, 2R+1) int64: digit of offset (dx + R, dy + R), −1 outside the disc (read-only)."""
        return self._disc_index

    @property
    def n_offsets(self) -> int:
        """D, the number of integer offsets a segment may take (49 for L = 4)."""
        return self._layout.n_offsets

    @property
    def n_states(self) -> int:
        """D^N, the number of offset tuples (state codes run 0 … D^N − 1)."""
        return self.n_offsets**self.n_robots

    def replace(self, **changes: Any) -> HoseTask:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self) if f.init}
        if unknown:
            raise ConfigError(
                sorted(unknown)[0], f"unknown field; allowed: {', '.join(task_fields())}"
            )
        if "half_width" in changes and "half_height" not in changes and self._square:
            changes["half_height"] = None  # a square grid stays square
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ the shell over the kernel

    def check_positions(self, positions: Any, name: str = "positions") -> np.ndarray:
        """Validate robot positions: an (N, 2) array of integer cells on the grid."""
        arr = np.asarray(positions)
        if arr.shape != (self.n_robots, 2):
            raise ValueError(
                f"{name}: shape {arr.shape} is not allowed; expected ({self.n_robots}, 2)"
            )
        if arr.dtype == bool or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"{name}: cells must be integers, got dtype {arr.dtype}")
        arr = arr.astype(np.int64)
        off = ~((np.abs(arr[:, 0]) <= self.half_width) & (np.abs(arr[:, 1]) <= self.half_height))
        if off.any():
            r = int(np.flatnonzero(off)[0])
            raise ValueError(
                f"{name}[{r}]: {tuple(int(v) for v in arr[r])} is off the grid ({self._grid_text()})"
            )
        return arr

    def check_actions(self, actions: Any) -> np.ndarray:
        """Validate a joint action: a length-N sequence of integers 0 … 4."""
        try:
            ndim = np.ndim(actions)
        except ValueError:  # a ragged sequence, e.g. one action given as a list
            ndim = -1
        if isinstance(actions, (str, bytes)) or ndim != 1:
            raise ValueError(
                f"actions: {actions!r} is not allowed; expected a sequence of {self.n_robots} actions"
            )
        if len(actions) != self.n_robots:
            raise ValueError(
                f"actions: length {len(actions)} is not allowed; expected {self.n_robots} "
                "(one per robot; a round-robin move has 4 = none elsewhere)"
            )
        out = np.empty(self.n_robots, dtype=np.int64)
        for i, a in enumerate(actions):
            out[i] = check_action(a, f"actions[{i}]")
        return out

    def move(self, positions: Any, actions: Sequence[int]) -> MoveResult:
        """Apply one joint move (deterministically: slip is the environments' and learners' job)."""
        verts = self.vertices(positions)
        acts = self.check_actions(actions)
        new = np.empty_like(verts)
        outcome, bits = rules.joint_move_into(verts, acts, self._layout, new)
        return MoveResult(
            positions=new[1:].copy(),
            reward=float(rules.reward_of(outcome, bits, self._layout)),
            outcome=OUTCOME_NAMES[outcome],
            violations=violation_names(int(bits)),
            bits=int(bits),
        )

    def local_move(self, positions: Any, robot: int, action: int) -> MoveResult:
        """Round-robin move of 0-based ``robot``: the joint move with ``none`` elsewhere."""
        robot = self.check_robot(robot)
        actions = [NONE] * self.n_robots
        actions[robot] = check_action(action, "action")
        return self.move(positions, actions)

    def obstacle_flags(self, positions: Any, robot: int) -> tuple[bool, bool, bool, bool]:
        """(up, right, down, left): whether that single move of ``robot`` would collide or cross."""
        verts = self.vertices(positions)
        robot = self.check_robot(robot)
        bits = rules.obstacle_flags(verts, robot, self._layout, np.empty_like(verts))
        return tuple(bool(bits >> d & 1) for d in range(len(MOVES)))  # type: ignore[return-value]

    def encode(self, positions: Any) -> int:
        """State code of the offset tuple of ``positions`` (see :func:`drrql.rules.encode_state`)."""
        code = int(rules.encode_state(self.vertices(positions), self._layout, self._disc_index))
        if code < 0:
            raise ValueError("positions: a segment is longer than max_segment; no state code")
        return code

    def decode(self, code: int) -> np.ndarray:
        """Positions (N, 2) of a state code."""
        index = as_index(code)
        if index is None:
            raise ValueError(f"code: {code!r} is not an integer")
        if not 0 <= index < self.n_states:
            raise ValueError(f"code: {code} is not allowed; must lie in 0 … {self.n_states - 1}")
        verts = np.empty((self.n_robots + 1, 2), dtype=np.int64)
        rules.decode_state_into(np.int64(index), self._layout, self._disc, verts)
        return verts[1:].copy()

    def check_robot(self, robot: Any) -> int:
        """Validate a 0-based robot index."""
        index = as_index(robot)
        if index is None:
            raise ValueError(f"robot: {robot!r} is not a robot index")
        if not 0 <= index < self.n_robots:
            raise ValueError(f"robot: {robot} is not allowed; must lie in 0 … {self.n_robots - 1}")
        return index

    # ------------------------------------------------------------------ ASCII maps

    @classmethod
    def from_map(cls, text: str, **fields: Any) -> HoseTask:
        """A task from an ASCII map: ``S`` source, ``1``…``9`` robots, ``G`` goal, ``.`` free.

        The top row is the largest y. The map must have an odd number of rows and of columns,
        all rows the same length; its centre cell is (0, 0). Whitespace around rows is ignored.
        Other fields (``max_segment``, ``slip`` …) are passed through.
        """
        for key in ("start", "goal", "source", "half_width", "half_height"):
            if key in fields:
                raise ConfigError(key, "is given by the map; do not pass it as well")
        rows = [line.strip() for line in text.strip("\n").splitlines() if line.strip()]
        if not rows:
            raise ConfigError("map", "is empty")
        width = len(rows[0])
        for y, row in enumerate(rows):
            if len(row) != width:
                raise ConfigError(
                    "map",
                    f"row {y + 1} has {len(row)} cells, row 1 has {width}; rows must be equal",
                )
        if width % 2 == 0 or len(rows) % 2 == 0:
            raise ConfigError(
                "map",
                f"is {width}×{len(rows)}; width and height must be odd (centre cell = (0, 0))",
            )
        hw, hh = width // 2, len(rows) // 2
        robots: dict[int, tuple[int, int]] = {}
        source = goal = None
        for r, row in enumerate(rows):
            for c, ch in enumerate(row):
                cell = (c - hw, hh - r)
                if ch == ".":
                    continue
                if ch == "S" or ch == "G":
                    if (source if ch == "S" else goal) is not None:
                        raise ConfigError("map", f"has more than one {ch!r}")
                    if ch == "S":
                        source = cell
                    else:
                        goal = cell
                elif ch in "123456789":
                    if int(ch) in robots:
                        raise ConfigError("map", f"has robot {ch} twice")
                    robots[int(ch)] = cell
                else:
                    raise ConfigError(
                        "map",
                        f"unknown character {ch!r} at row {r + 1}, column {c + 1}; allowed: "
                        + ", ".join(f"{k} ({v})" for k, v in MAP_LEGEND.items()),
                    )
        if source is None or goal is None:
            raise ConfigError("map", f"needs exactly one {'S' if source is None else 'G'}")
        if not robots:
            raise ConfigError("map", "has no robots (1 … 9)")
        missing = [k for k in range(1, max(robots) + 1) if k not in robots]
        if missing:
            raise ConfigError(
                "map", f"robots must be numbered 1 … N without gaps; missing {missing}"
            )
        start = tuple(robots[k] for k in sorted(robots))
        return cls(half_width=hw, half_height=hh, source=source, goal=goal, start=start, **fields)

    def to_map(self, positions: Any | None = None) -> str:
        """The ASCII map of this task (robots at ``positions``, default the start)."""
        pos = self.start_positions if positions is None else self.check_positions(positions)
        if self.n_robots > 9:
            raise ValueError("to_map: a map can show at most 9 robots")
        grid = [["."] * (2 * self.half_width + 1) for _ in range(2 * self.half_height + 1)]

        def put(cell: Sequence[int], ch: str) -> None:
            grid[self.half_height - int(cell[1])][int(cell[0]) + self.half_width] = ch

        put(self.goal, "G")
        put(self.source, "S")
        for k, cell in enumerate(pos):
            put(cell, str(k + 1))
        return "\n".join("".join(row) for row in grid)


def check_action(action: Any, name: str = "action") -> int:
    """Validate one action: an integer 0 … 4 (up, right, down, left, none)."""
    value = as_index(action)
    if value is None or not 0 <= value < N_ACTIONS:
        allowed = ", ".join(f"{i} {n}" for i, n in enumerate(ACTION_NAMES))
        raise ValueError(f"{name}: {action!r} is not an action; allowed: {allowed}")
    return value


def as_index(value: Any) -> int | None:
    """``value`` as a Python int when it is an integer (int, NumPy integer, 0-d integer array;
    never a bool), else None."""
    if isinstance(value, bool | np.bool_) or (
        isinstance(value, np.ndarray) and value.dtype == np.bool_
    ):
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def task_fields() -> tuple[str, ...]:
    """The names of HoseTask's configuration fields."""
    return tuple(f.name for f in dataclasses.fields(HoseTask) if f.init)


__all__ = ["HoseTask", "MoveResult", "check_action", "task_fields", "VIOLATION_NAMES"]
