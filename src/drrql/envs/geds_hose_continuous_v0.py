"""PettingZoo environments of the hose task with continuous actions on the GEDS spline hose.

Description
-----------
The paper's stated future work: continuous state-action spaces. The task is the grid's (docs/spec.md
§1: a hose held at the source and by N robots in hose order, the tip to be brought to the goal)
but a robot is anywhere in the plane and commands a bounded planar displacement each turn; the
hose is the hinged GEDS spline of :class:`drrql.geds.env.GedsHoseWorld` (docs/spec.md §4.6),
relaxed quasi-statically after every move by the compiled step
(:func:`drrql.geds.step.continuous_bits`). :func:`env` is the round-robin game (AEC: robot_1 …
robot_N move in turn, one each), :func:`parallel_env` the concurrent one (all move at once).
Lengths below are in grid cells (0.5 m).

Action space
------------
``Box(-1, 1, (2,), float32)`` for every robot: the displacement (dx, dy) in units of
``max_step`` cells (default 1, the grid's step); actions outside the box are clipped to it.

Observation space
-----------------
``Box(float32, (17 + N,))`` per robot, every entry clipped to the space's bounds:

=========  ================================================================================
index      meaning
=========  ================================================================================
0–1        the robot's position (x, y)
2–3        its offset from its predecessor (the source for robot_1)
4–5        its successor's offset from it (0 for the tip)
6          1 when it has a successor, else 0
7–8        mean strain of its two hose pieces, in percent (0 for the tip's missing one)
9–12       unit tangents of the hose arriving at the robot and leaving it (0 for the tip's)
13–14      signed bulge of its two pieces: the largest distance of the centreline from the
           piece's chord, positive to the chord's left
15–16      the goal's offset from the tip (the same for every robot)
17…        one-hot robot index (so that one shared policy can tell the robots apart)
=========  ================================================================================

Episode end and rewards
-----------------------
The four violation classes end the episode, read as on the GEDS grid world but in the plane:
``out_of_bounds`` — a robot beyond the grid's edge (|x| > half_width + ½); ``collision`` — two
robots' centres closer than ``robot_diameter`` (default ½ cell; the source is no obstacle);
``overstretch`` — a piece's mean strain above the GEDS threshold (1.54 % for L = 4);
``hose_crossing`` (with the task's ``check_crossing``) — a mover's path over the hose or the
centreline crossing itself. The goal: the tip within ``goal_radius`` (default ½ cell) of the
goal cell's centre, with no violation. Truncation after ``max_cycles`` cycles (AEC) or joint
steps (parallel).

``reward="sparse"`` (default): the grid's rewards (``goal_reward`` +10, ``violation_reward`` −1 or
per class, 0 otherwise), to every robot. ``reward="shaped"``: plus the potential difference
Φ(s′) − Φ(s), Φ = −(tip–goal distance) / (its value at the start), so the shaping adds up to at most
+1 over an episode that reaches the goal and cannot pay for a violation.

Infos: ``outcome`` (one of ``drrql.OUTCOME_NAMES``), ``violations`` (bool (4,), the classes in
order), ``strain`` (float (N,), each piece's mean strain), ``tip_distance`` (cells).

Arguments: any :class:`drrql.HoseTask` field or ``task=``; ``reward``, ``max_step``,
``robot_diameter``, ``goal_radius``, ``n_control`` (the spline's control points, default the
world's) and ``render_mode`` (None or ``"rgb_array"``: the spline hose drawn on an Agg canvas).

Version history
---------------
* v0: initial version (``drrql_geds_hose_continuous_v0``).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import AgentSelector

from .. import rules
from ..constants import (
    COLLISION_BIT,
    GOAL,
    OK,
    OUTCOME_NAMES,
    VIOLATION_NAMES,
    violation_names,
)
from ..errors import ConfigError
from ..geds import step
from ..geds.env import GedsHoseWorld
from ..task import HoseTask
from ._render import figure_rgb
from .hose_v0 import _make_task

METADATA: dict[str, Any] = {
    "name": "drrql_geds_hose_continuous_v0",
    "render_modes": ["rgb_array"],
    "render_fps": 4,
}
REWARDS = ("sparse", "shaped")
N_FEATURES = 17


class _ContinuousShell:
    """What both environments share: the task, the hose world, spaces, the move, observations."""

    metadata = METADATA

    def _setup(
        self,
        task: HoseTask | None,
        fields: dict[str, Any],
        reward: str,
        max_step: float,
        robot_diameter: float,
        goal_radius: float,
        n_control: int | None,
        render_mode: str | None,
    ) -> None:
        if reward not in REWARDS:
            raise ConfigError("reward", f"{reward!r} is not allowed; choose sparse or shaped")
        for name, value in (
            ("max_step", max_step),
            ("robot_diameter", robot_diameter),
            ("goal_radius", goal_radius),
        ):
            real = isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_)
            if not (real and np.isfinite(value) and value > 0):
                raise ConfigError(name, f"{value!r} is not allowed; must be a finite number > 0")
        if render_mode not in (None, *METADATA["render_modes"]):
            raise ConfigError("render_mode", f"{render_mode!r} is not allowed; choose rgb_array")
        self.task = _make_task(task, fields, type(self))
        self.reward_mode, self.render_mode = reward, render_mode
        self.max_step, self.robot_diameter = float(max_step), float(robot_diameter)
        self.goal_radius = float(goal_radius)
        self.world = GedsHoseWorld(self.task, n_control=n_control)
        self._lay = self.task.layout
        n = self.task.n_robots
        self.possible_agents = [f"robot_{k}" for k in range(1, n + 1)]
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        half = np.array([self.task.half_width, self.task.half_height], dtype=np.float64)
        reach = half + 2.0 + self.max_step  # a robot leaves the grid by less than one step
        high = np.concatenate(
            [reach, 2 * reach, 2 * reach, [1.0], [10.0, 10.0], np.ones(4), [5.0, 5.0],
             2 * reach, np.ones(n)]
        ).astype(np.float32)  # fmt: skip
        low = -high
        low[6] = 0.0
        low[N_FEATURES:] = 0.0
        self._high, self._low = high, low
        self.observation_spaces = {
            a: spaces.Box(low, high, dtype=np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32) for a in self.possible_agents
        }
        self._start = self.task.start_vertices.astype(np.float64)
        self._pos = self._start.copy()
        self._goal = np.array(self.task.goal, dtype=np.float64)
        self._d0 = float(np.hypot(*(self._start[-1] - self._goal)))
        at_rest = step.continuous_bits(
            self._lay, self.world.arrays, self._start, self._start, self.robot_diameter
        )
        if at_rest & COLLISION_BIT:
            raise ConfigError(
                "robot_diameter",
                f"{robot_diameter!r} is not allowed: robots of that size collide at the start",
            )
        if self._d0 <= self.goal_radius:
            raise ConfigError(
                "goal_radius",
                f"{goal_radius!r} is not allowed: the tip starts {self._d0:.3g} cells from the goal",
            )
        self._steps = 0
        self._caption = "start"
        self.np_random: np.random.Generator | None = None

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.action_spaces[agent]

    @property
    def positions(self) -> np.ndarray:
        """The robots' positions (N, 2) in cells (a copy)."""
        return self._pos[1:].copy()

    def state(self) -> np.ndarray:
        return self._pos[1:].ravel().astype(np.float32)

    def _reset_world(self, seed: int | None) -> None:
        if seed is not None or self.np_random is None:
            self.np_random, _ = seeding.np_random(seed)
        self.world.reset()
        self._pos = self._start.copy()
        self.agents = self.possible_agents[:]
        self._steps = 0
        self._caption = "start"

    def _move(self, displacement: np.ndarray) -> tuple[int, int, float]:
        """Apply (N, 2) displacements in cells: (outcome, bits, reward)."""
        new = self._pos.copy()
        new[1:] += displacement
        bits = int(step.continuous_bits(self._lay, self.world.arrays, self._pos, new,
                                        self.robot_diameter))  # fmt: skip
        before = float(np.hypot(*(self._pos[-1] - self._goal)))
        after = float(np.hypot(*(new[-1] - self._goal)))
        self._pos = new
        outcome = OK
        for c in range(len(VIOLATION_NAMES)):
            if bits >> c & 1:
                outcome = OUTCOME_NAMES.index(VIOLATION_NAMES[c])
                break
        else:
            if after <= self.goal_radius:
                outcome = GOAL
        reward = float(rules.reward_of(outcome, bits, self._lay))
        if self.reward_mode == "shaped" and self._d0 > 0:
            reward += (before - after) / self._d0
        return outcome, bits, reward

    def _action(self, action: Any, name: str) -> np.ndarray:
        a = np.asarray(action)
        if a.shape != (2,) or a.dtype.kind not in "iuf" or not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: {action!r} is not a finite (dx, dy) pair of numbers")
        return np.clip(a.astype(np.float64), -1.0, 1.0) * self.max_step

    def _observe(self, robot: int) -> np.ndarray:
        n, pos = self.task.n_robots, self._pos
        v = robot + 1
        w = self.world.arrays
        pts = step.sample_curve(w) / w.cell
        strain = self.world.piece_strain()
        spp = w.spp
        obs = np.zeros(N_FEATURES + n)
        obs[0:2] = pos[v]
        obs[2:4] = pos[v] - pos[v - 1]
        obs[7] = 100 * strain[robot]
        i = v * spp
        obs[9:11] = _unit(pts[i] - pts[i - 1])
        obs[13] = _bulge(pts[i - spp : i + 1])
        if v < n:
            obs[4:6] = pos[v + 1] - pos[v]
            obs[6] = 1.0
            obs[8] = 100 * strain[robot + 1]
            obs[11:13] = _unit(pts[i + 1] - pts[i])
            obs[14] = _bulge(pts[i : i + spp + 1])
        obs[15:17] = self._goal - pos[n]
        obs[N_FEATURES + robot] = 1.0
        return np.clip(obs, self._low, self._high).astype(np.float32)

    def _infos(self, outcome: int, bits: int) -> dict[str, dict[str, Any]]:
        info = {
            "outcome": OUTCOME_NAMES[outcome],
            "violations": np.array([bool(bits >> c & 1) for c in range(4)]),
            "strain": self.world.piece_strain(),
            "tip_distance": float(np.hypot(*(self._pos[-1] - self._goal))),
        }
        return {a: {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in info.items()}
                for a in self.agents}  # fmt: skip

    def render(self) -> np.ndarray | None:
        """The spline hose as an (H, W, 3) uint8 array (``render_mode="rgb_array"``)."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without a render_mode")
            return None
        from matplotlib.figure import Figure

        from ..geds.readout import draw

        figure = Figure(figsize=(6, 6), dpi=80)
        ax = figure.add_subplot()
        half = max(self.task.half_width, self.task.half_height)
        draw(self.world.hose, ax=ax, goal=self.task.goal, half=half)
        ax.set_title(self._caption, fontsize=9)
        return figure_rgb(figure)

    def close(self) -> None:
        pass


def _unit(d: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*d))
    return d / n if n > 0 else np.zeros(2)


def _bulge(piece: np.ndarray) -> float:
    """Signed largest distance of the sampled piece from its chord (left positive), cells."""
    chord = piece[-1] - piece[0]
    c = float(np.hypot(*chord))
    rel = piece - piece[0]
    if c == 0.0:
        return float(np.hypot(rel[:, 0], rel[:, 1]).max())
    side = (chord[0] * rel[:, 1] - chord[1] * rel[:, 0]) / c
    return float(side[np.argmax(np.abs(side))])


class GedsContinuousAECEnv(_ContinuousShell, AECEnv):
    """Round-robin turns: the selected robot moves by its (clipped) displacement."""

    #: Not parallelizable: a violation may end an episode inside a cycle (as on the grid).
    metadata = {**METADATA, "is_parallelizable": False}

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        reward: str = "sparse",
        max_step: float = 1.0,
        robot_diameter: float = 0.5,
        goal_radius: float = 0.5,
        n_control: int | None = None,
        render_mode: str | None = None,
        **task_fields: Any,
    ) -> None:
        AECEnv.__init__(self)
        self._setup(task, task_fields, reward, max_step, robot_diameter, goal_radius, n_control,
                    render_mode)  # fmt: skip
        self._selector = AgentSelector(self.possible_agents)
        self.agent_selection = self.possible_agents[0]
        self.rewards: dict[str, float] = {}
        self._cumulative_rewards: dict[str, float] = {}
        self.terminations: dict[str, bool] = {}
        self.truncations: dict[str, bool] = {}
        self.infos: dict[str, dict[str, Any]] = {}

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        self._reset_world(seed)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        self.infos = self._infos(OK, 0)
        self._selector.reinit(self.agents)
        self.agent_selection = self._selector.reset()

    def observe(self, agent: str) -> np.ndarray:
        return self._observe(self._index[agent])

    def step(self, action: Any) -> None:
        if not self.agents:
            raise RuntimeError("step: the episode is over (or was never reset); call reset()")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        robot = self._index[agent]
        displacement = np.zeros((self.task.n_robots, 2))
        displacement[robot] = self._action(action, "action")
        outcome, bits, reward = self._move(displacement)
        self._steps += 1
        terminated = outcome != OK
        truncated = not terminated and self._steps >= self.task.max_cycles * self.task.n_robots
        self._cumulative_rewards[agent] = 0.0
        self.rewards = dict.fromkeys(self.agents, reward)
        self.terminations = dict.fromkeys(self.agents, terminated)
        self.truncations = dict.fromkeys(self.agents, truncated)
        self.infos = self._infos(outcome, bits)
        self._caption = f"move {self._steps}: {agent} → {OUTCOME_NAMES[outcome]}"
        self.agent_selection = self._selector.next()
        self._accumulate_rewards()


class GedsContinuousParallelEnv(_ContinuousShell, ParallelEnv):
    """Concurrent moves: every robot's (clipped) displacement at once."""

    metadata = {**METADATA, "is_parallelizable": True}

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        reward: str = "sparse",
        max_step: float = 1.0,
        robot_diameter: float = 0.5,
        goal_radius: float = 0.5,
        n_control: int | None = None,
        render_mode: str | None = None,
        **task_fields: Any,
    ) -> None:
        ParallelEnv.__init__(self)
        self._setup(task, task_fields, reward, max_step, robot_diameter, goal_radius, n_control,
                    render_mode)  # fmt: skip

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        self._reset_world(seed)
        return {a: self._observe(k) for k, a in enumerate(self.agents)}, self._infos(OK, 0)

    def step(self, actions: Mapping[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """One concurrent move; a live robot missing from ``actions`` stays where it is.
        After the end, ``step({})`` returns five empty dicts (as SuperSuit's wrappers call it)."""
        if not self.agents:
            if self._steps and isinstance(actions, Mapping) and not actions:
                return {}, {}, {}, {}, {}
            raise RuntimeError("step: the episode is over (or was never reset); call reset()")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions: {actions!r} is not a dict of agent → action")
        displacement = np.zeros((self.task.n_robots, 2))
        for agent, action in actions.items():
            if agent not in self._index:
                raise ValueError(f"actions: {agent!r} is not an agent")
            displacement[self._index[agent]] = self._action(action, f"actions[{agent!r}]")
        outcome, bits, reward = self._move(displacement)
        self._steps += 1
        terminated = outcome != OK
        truncated = not terminated and self._steps >= self.task.max_cycles
        agents = self.agents
        obs = {a: self._observe(self._index[a]) for a in agents}
        infos = self._infos(outcome, bits)
        self._caption = (
            f"step {self._steps}: {', '.join(violation_names(bits)) or OUTCOME_NAMES[outcome]}"
        )
        out = (
            obs,
            dict.fromkeys(agents, reward),
            dict.fromkeys(agents, terminated),
            dict.fromkeys(agents, truncated),
            infos,
        )
        if terminated or truncated:
            self.agents = []
        return out


#: PettingZoo's name for the (unwrapped) AEC environment class.
raw_env = GedsContinuousAECEnv


def env(**kwargs: Any) -> GedsContinuousAECEnv:
    """The continuous-action round-robin environment (see the module docstring)."""
    return GedsContinuousAECEnv(**kwargs)


def parallel_env(**kwargs: Any) -> GedsContinuousParallelEnv:
    """The continuous-action concurrent environment (see the module docstring)."""
    return GedsContinuousParallelEnv(**kwargs)


__all__ = ["GedsContinuousAECEnv", "GedsContinuousParallelEnv", "env", "parallel_env", "raw_env"]
