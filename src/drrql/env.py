"""PettingZoo environments of the multirobot hose task: round-robin (AEC) and joint (parallel).

Description
-----------
A hose is fixed at one end to a source cell; N robots ``robot_1`` … ``robot_N`` hold it at fixed
points, in hose order, and ``robot_N`` carries the tip. The robots must bring the tip to a goal
cell without breaking the hose (docs/spec.md §1, the line-segment model). :func:`env` gives the
round-robin game of the paper's D-RR-QL: the robots take turns, one local move each, in the fixed
order robot_1, robot_2, …, robot_N (one *cycle*). :func:`parallel_env` gives the concurrent game
of the joint-action baselines: all robots act at once (one *joint step*).

Both environments are thin shells over the compiled rules in :mod:`drrql.rules`: a turn is
``rules.local_move_into`` (the acting robot's action, ``none`` for everybody else), a joint step
is ``rules.joint_move_into``, and the reward is ``rules.reward_of``. No rule is restated here.

Action space
------------
``Discrete(5)`` for every robot:

=====  ========  ======================
index  name      cell change (dx, dy)
=====  ========  ======================
0      up        (0, +1)
1      right     (+1, 0)
2      down      (0, −1)
3      left      (−1, 0)
4      none      (0, 0)
=====  ========  ======================

Anything else (7, −1, 2.5, "up", None for a live robot …) raises ``ValueError`` and changes
nothing. In the parallel env a live robot missing from the actions dict does ``none``.

Observation space
-----------------
A ``Dict`` per robot (the paper's state variables, docs/spec.md §1.5):

* ``"offsets"`` — ``Box(int64, (N, 2))``: every robot's offset from its predecessor (the source
  for robot_1), row k = robot_{k+1}. Shared by all robots. Bounds ±(2·half_width + 2) in x and
  ±(2·half_height + 2) in y, wide enough for the violating state that ends an episode.
* ``"cell"`` — ``Box(int64, (2,))``: this robot's own absolute cell, bounds ±(half + 1) per axis
  (a robot that has just stepped off the grid is still inside the space).
* ``"flags"`` — ``MultiBinary(4)`` (int8): obstacle flags up, right, down, left: ``flags[d]`` is 1
  when this robot's single move d would cause ``collision`` or ``hose_crossing``
  (``rules.obstacle_flags``).

The global state (``state()``, ``state_space``) is the flat int64 vector of all positions
(x_1, y_1, …, x_N, y_N), bounds ±(half + 1) per axis.

Starting state
--------------
The robots stand on ``task.start`` (the paper: R1 (1,2), R2 (3,1), R3 (2,3), R4 (2,5)). The start
is deterministic; only the slip noise is random.

Rewards
-------
The task is cooperative: the global reward of every move goes to every robot — ``goal_reward``
(+10) when the tip reaches the goal, ``violation_reward`` (−1, or −1 per violated class with
``penalty_per_class``) on an undesired terminal state, 0 otherwise. A move that violates and
reaches the goal is a violation. In the AEC env rewards accumulate in the standard PettingZoo way:
``last()`` gives a robot the sum of the rewards of every move since its previous turn (its own
move and the N − 1 moves after it).

Episode end
-----------
* Termination: any violation (``out_of_bounds``, ``collision``, ``overstretch``,
  ``hose_crossing``) or the goal ends the episode for all robots at once.
* Truncation: AEC after ``max_cycles`` full cycles (``max_cycles · N`` local moves); parallel after
  ``max_cycles`` joint steps. A move that terminates is not also reported as truncated.

In the AEC env every robot is then stepped once more with ``None`` (PettingZoo's dead step) and
leaves ``agents``; in the parallel env ``agents`` is empty after the last step.

``infos[agent]`` holds ``"outcome"`` (one of :data:`drrql.OUTCOME_NAMES`; ``"ok"`` after reset),
``"violations"`` (tuple of violated class names in spec order; ``()`` after reset) and ``"state"``
(``rules.encode_state``, −1 for a state off the offset disc). After a move it also holds
``"executed_action"``: the action this robot actually executed (after slip; ``none`` for the
robots that did not move in a round-robin turn), and in the AEC env ``"mover"``, the name of the
robot that moved.

Arguments
---------
``env(**task_fields)`` and ``parallel_env(**task_fields)`` take the fields of
:class:`drrql.HoseTask` (``start``, ``goal``, ``half_width``, ``max_segment``, ``slip``,
``max_cycles`` …), or ``task=HoseTask(...)`` instead (not both), and ``render_mode=None`` (the only
mode so far). Bad fields raise :class:`drrql.ConfigError` naming the field.

``slip`` p: each acting robot's action (AEC: the mover's; parallel: every robot's) is replaced,
with probability p, by a uniform random action in 0 … 4, drawn by ``rules.slip_action`` from
``self.np_random`` (seeded by ``reset(seed=...)``). Nothing is drawn when p = 0.

``max_cycles`` may also be set on an environment (``env.max_cycles = 50``), which replaces its
task by ``task.replace(max_cycles=50)``.

Note: PettingZoo's ``aec_to_parallel(env())`` turns one *cycle* of local moves into one parallel
step; that is not the joint move of :func:`parallel_env`.

References
----------
B. Fernandez-Gauna, I. Etxeberria-Agiriano, M. Graña, "Learning Multirobot Hose Transportation and
Deployment by Distributed Round-Robin Q-Learning", PLoS ONE 10(7): e0127129, 2015.
doi:10.1371/journal.pone.0127129

Version history
---------------
* v0: initial version (``drrql_hose_v0``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils import AgentSelector

from . import rules
from .constants import MOVES, N_ACTIONS, NONE, OK, OUTCOME_NAMES, violation_names
from .errors import ConfigError
from .task import HoseTask, check_action, task_fields

METADATA: dict[str, Any] = {"render_modes": [], "name": "drrql_hose_v0", "is_parallelizable": True}

ObsType = dict[str, np.ndarray]


def _make_task(task: HoseTask | None, fields: dict[str, Any]) -> HoseTask:
    """The task of an environment: ``task`` as given, or one built from HoseTask fields."""
    if task is not None:
        if fields:
            raise ConfigError(
                "task",
                f"pass either task=HoseTask(...) or task fields, not both (got {sorted(fields)})",
            )
        if not isinstance(task, HoseTask):
            raise ConfigError("task", f"{task!r} is not a HoseTask")
        return task
    allowed = task_fields()
    unknown = sorted(set(fields) - set(allowed))
    if unknown:
        raise ConfigError(
            unknown[0], f"unknown task field; allowed: {', '.join(allowed)}, task, render_mode"
        )
    return HoseTask(**fields)


class _HoseShell:
    """What both environments share: the task, the spaces, observations, infos and the RNG."""

    metadata = METADATA

    def _setup(
        self, task: HoseTask | None, render_mode: str | None, fields: dict[str, Any]
    ) -> None:
        if render_mode is not None:
            raise ConfigError(
                "render_mode", f"{render_mode!r} is not supported; only None is (no rendering yet)"
            )
        self._task = _make_task(task, fields)
        self._lay = self._task.layout
        self.render_mode = render_mode
        n = self._task.n_robots
        self.possible_agents: list[str] = [f"robot_{k}" for k in range(1, n + 1)]
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []

        hw, hh = self._task.half_width, self._task.half_height
        cell_bound = np.array([hw + 1, hh + 1], dtype=np.int64)
        offset_bound = np.tile(np.array([2 * hw + 2, 2 * hh + 2], dtype=np.int64), (n, 1))
        self.observation_spaces: dict[str, spaces.Dict] = {
            agent: spaces.Dict(
                {
                    "offsets": spaces.Box(-offset_bound, offset_bound, dtype=np.int64),
                    "cell": spaces.Box(-cell_bound, cell_bound, dtype=np.int64),
                    "flags": spaces.MultiBinary(len(MOVES)),
                }
            )
            for agent in self.possible_agents
        }
        self.action_spaces: dict[str, spaces.Discrete] = {
            agent: spaces.Discrete(N_ACTIONS) for agent in self.possible_agents
        }
        state_bound = np.tile(cell_bound, n)
        self.state_space = spaces.Box(-state_bound, state_bound, dtype=np.int64)

        # The kernel works on hose vertex arrays: (N + 1, 2) int64, row 0 the source, row k robot k.
        self._verts = self._task.start_vertices  # the current hose
        self._next = np.empty_like(self._verts)  # the kernel's output buffer
        self._scratch = np.empty_like(self._verts)  # for obstacle flags
        self.np_random: np.random.Generator | None = None
        self.np_random_seed: int | None = None

    # ------------------------------------------------------------------ configuration

    @property
    def task(self) -> HoseTask:
        """The task this environment plays."""
        return self._task

    @property
    def max_cycles(self) -> int:
        """The episode cap: cycles (AEC) or joint steps (parallel) before truncation."""
        return self._task.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self._task = self._task.replace(max_cycles=value)
        self._lay = self._task.layout

    # ------------------------------------------------------------------ spaces and views

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        """The observation space of ``agent`` (the same object on every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        """The action space of ``agent`` (the same object on every call)."""
        return self.action_spaces[agent]

    @property
    def positions(self) -> np.ndarray:
        """The robots' current cells, an (N, 2) int64 copy."""
        return self._verts[1:].copy()

    def state(self) -> np.ndarray:
        """The global state: all positions, flattened to (2N,) int64."""
        return self._verts[1:].reshape(-1).copy()

    def _observe(self, robot: int) -> ObsType:
        verts = self._verts
        bits = rules.obstacle_flags(verts, robot, self._lay, self._scratch)
        return {
            "offsets": np.diff(verts, axis=0),
            "cell": verts[robot + 1].copy(),
            "flags": np.array([bits >> d & 1 for d in range(len(MOVES))], dtype=np.int8),
        }

    def _reset_common(self, seed: int | None) -> None:
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        self.agents = self.possible_agents[:]
        self._verts = self._task.start_vertices
        self._steps = 0

    def _info(self, outcome: int, bits: int) -> dict[str, Any]:
        return {
            "outcome": OUTCOME_NAMES[outcome],
            "violations": violation_names(bits),
            "state": int(rules.encode_state(self._verts, self._lay, self._task.disc_index)),
        }

    def _slip(self, action: int) -> int:
        if self._lay.slip > 0.0:  # rules.slip_action draws nothing at slip 0; skip the call too
            return int(rules.slip_action(action, self._lay, self.np_random))
        return action

    def render(self) -> None:
        """No rendering yet (``render_mode`` must be None)."""
        return None

    def close(self) -> None:
        """Nothing to release."""


class HoseAECEnv(_HoseShell, AECEnv):
    """The round-robin hose task: robots take turns, one local move each (see the module doc)."""

    def __init__(
        self, *, task: HoseTask | None = None, render_mode: str | None = None, **task_fields: Any
    ) -> None:
        AECEnv.__init__(self)
        self._setup(task, render_mode, task_fields)
        self._selector = AgentSelector(self.possible_agents)
        self.agent_selection = self.possible_agents[0]
        self.rewards: dict[str, float] = {}
        self._cumulative_rewards: dict[str, float] = {}
        self.terminations: dict[str, bool] = {}
        self.truncations: dict[str, bool] = {}
        self.infos: dict[str, dict[str, Any]] = {}

    def reset(self, seed: int | None = None, options: dict | None = None) -> None:
        """Put the robots on the start cells; ``seed`` reseeds the slip noise."""
        self._reset_common(seed)
        self.rewards = dict.fromkeys(self.agents, 0.0)
        self._cumulative_rewards = dict.fromkeys(self.agents, 0.0)
        self.terminations = dict.fromkeys(self.agents, False)
        self.truncations = dict.fromkeys(self.agents, False)
        info = self._info(OK, 0)
        self.infos = {agent: dict(info) for agent in self.agents}
        self._selector.reinit(self.agents)
        self.agent_selection = self._selector.reset()
        self._skip_agent_selection = None

    def observe(self, agent: str) -> ObsType:
        """``agent``'s observation of the current positions."""
        return self._observe(self._index[agent])

    def _local_move(self, robot: int, action: int) -> tuple[int, int]:
        """The hose model's move (the grid kernel here): updates the positions; (outcome, bits)."""
        outcome, bits = rules.local_move_into(self._verts, robot, action, self._lay, self._next)
        self._verts, self._next = self._next, self._verts
        return int(outcome), int(bits)

    def step(self, action: int | None) -> None:
        """The selected robot's local move (or its dead step, with ``None``, after the end)."""
        if not self.agents:
            raise RuntimeError("step: the episode is over (or was never reset); call reset()")
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        robot = self._index[agent]
        chosen = check_action(action)
        executed = self._slip(chosen)
        outcome, bits = self._local_move(robot, executed)
        reward = float(rules.reward_of(outcome, bits, self._lay))
        self._steps += 1

        terminated = outcome != OK
        truncated = not terminated and self._steps >= self._task.max_cycles * len(
            self.possible_agents
        )
        self._cumulative_rewards[agent] = 0.0
        self.rewards = dict.fromkeys(self.agents, reward)
        self.terminations = dict.fromkeys(self.agents, terminated)
        self.truncations = dict.fromkeys(self.agents, truncated)
        info = self._info(outcome, bits)
        info["mover"] = agent
        for other in self.agents:
            self.infos[other] = {**info, "executed_action": executed if other == agent else NONE}
        self.agent_selection = self._selector.next()
        self._accumulate_rewards()


class HoseParallelEnv(_HoseShell, ParallelEnv):
    """The joint-move hose task: all robots act at once (see the module doc)."""

    def __init__(
        self, *, task: HoseTask | None = None, render_mode: str | None = None, **task_fields: Any
    ) -> None:
        ParallelEnv.__init__(self)
        self._setup(task, render_mode, task_fields)

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, ObsType], dict[str, dict[str, Any]]]:
        """Put the robots on the start cells; ``seed`` reseeds the slip noise."""
        self._reset_common(seed)
        observations = {agent: self._observe(k) for k, agent in enumerate(self.agents)}
        info = self._info(OK, 0)
        return observations, {agent: dict(info) for agent in self.agents}

    def _joint_move(self, actions: np.ndarray) -> tuple[int, int]:
        """The hose model's joint move (the grid kernel here): updates the positions."""
        outcome, bits = rules.joint_move_into(self._verts, actions, self._lay, self._next)
        self._verts, self._next = self._next, self._verts
        return int(outcome), int(bits)

    def step(
        self, actions: dict[str, int]
    ) -> tuple[
        dict[str, ObsType],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """One joint move; a live robot missing from ``actions`` does ``none``."""
        if not self.agents:
            raise RuntimeError("step: the episode is over (or was never reset); call reset()")
        if not isinstance(actions, Mapping):
            raise ValueError(f"actions: {actions!r} is not a dict of agent → action")
        chosen = np.full(len(self.possible_agents), NONE, dtype=np.int64)
        for agent, action in actions.items():
            if agent not in self._index:
                raise ValueError(
                    f"actions: {agent!r} is not an agent; allowed: {', '.join(self.agents)}"
                )
            chosen[self._index[agent]] = check_action(action, f"actions[{agent!r}]")
        executed = np.array([self._slip(int(a)) for a in chosen], dtype=np.int64)
        outcome, bits = self._joint_move(executed)
        reward = float(rules.reward_of(outcome, bits, self._lay))
        self._steps += 1

        terminated = outcome != OK
        truncated = not terminated and self._steps >= self._task.max_cycles
        agents = self.agents
        observations = {agent: self._observe(self._index[agent]) for agent in agents}
        rewards = dict.fromkeys(agents, reward)
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        info = self._info(outcome, bits)
        infos = {
            agent: {**info, "executed_action": int(executed[self._index[agent]])}
            for agent in agents
        }
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


def env(
    *, task: HoseTask | None = None, render_mode: str | None = None, **task_fields: Any
) -> HoseAECEnv:
    """The round-robin (AEC) hose environment; keyword arguments are HoseTask fields."""
    return HoseAECEnv(task=task, render_mode=render_mode, **task_fields)


def parallel_env(
    *, task: HoseTask | None = None, render_mode: str | None = None, **task_fields: Any
) -> HoseParallelEnv:
    """The joint-move (parallel) hose environment; keyword arguments are HoseTask fields."""
    return HoseParallelEnv(task=task, render_mode=render_mode, **task_fields)


__all__ = ["HoseAECEnv", "HoseParallelEnv", "env", "parallel_env"]
