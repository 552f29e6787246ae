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
(The learners of :mod:`drrql.learners` do not use these environments; they call the kernel.)

This module is ``drrql.envs.hose_v0``; ``drrql.env`` re-exports it under the old import path.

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

An action is a Python int, a NumPy integer or a 0-d integer array (``np.array(2)``, what
``Discrete(5).sample()`` and vectorized clients hand back). Anything else (7, −1, 2.5, "up",
``np.array([1])``, a bool, None for a live robot …) raises ``ValueError`` and changes nothing.
In the parallel env a live robot missing from the actions dict does ``none``.

Observation space
-----------------
``observation="dict"`` (the default): a ``Dict`` per robot, the paper's state variables
(docs/spec.md §1.5):

* ``"offsets"`` — ``Box(int64, (N, 2))``: every robot's offset from its predecessor (the source
  for robot_1), row k = robot_{k+1}. Shared by all robots. Bounds ±(2·half_width + 2) in x and
  ±(2·half_height + 2) in y, wide enough for the violating state that ends an episode.
* ``"cell"`` — ``Box(int64, (2,))``: this robot's own absolute cell, bounds ±(half + 1) per axis
  (a robot that has just stepped off the grid is still inside the space).
* ``"flags"`` — ``MultiBinary(4)`` (int8): obstacle flags up, right, down, left: ``flags[d]`` is 1
  when this robot's single move d would cause ``collision`` or ``hose_crossing``
  (``rules.obstacle_flags``).

``observation="box"``: the same numbers as one flat ``Box(float32, (2N + 6,))``, for clients and
wrappers that take only Box observations (SuperSuit's, SB3's): ``[dx_1, dy_1, …, dx_N, dy_N,
x, y, up, right, down, left]`` — the offsets row by row, the own cell, the four flags — with the
bounds above: ±(2·half_width + 2) / ±(2·half_height + 2) for the offsets' x / y, ±(half_width + 1)
/ ±(half_height + 1) for the cell, [0, 1] for the flags. Every value is an integer, exact in
float32. ``env.observation_slices`` names the three parts (``{"offsets": slice(0, 2N), …}``).

``observation="masked"``: PettingZoo's classic convention for legal-action masks (what
Tianshou's ``PettingZooEnv`` reads): ``Dict({"observation": <the box above>, "action_mask":
Box(int8, (5,), 0, 1)})``, the mask being ``infos[agent]["action_mask"]`` (below).

The global state (``state()``, ``state_space``) is the flat int64 vector of all positions
(x_1, y_1, …, x_N, y_N), bounds ±(half + 1) per axis.

Action mask
-----------
``infos[agent]["action_mask"]`` (np.int8, length 5; also in the ``"masked"`` observation) is
``1 − flags`` for the four moves and 1 for ``none``: a move is masked (0) exactly when the
robot's single move would cause ``collision`` or ``hose_crossing`` from the current positions
(``rules.obstacle_flags``, the kernel's local move), and ``none`` is always allowed. It does
**not** mask ``out_of_bounds`` or ``overstretch``. Why only these two: they are what the paper's
robots perceive (the obstacle flags of §1.5), so the mask is a function of the robot's own
observation; the other two classes are what the MSAV vetoes (§2.3) must *learn* — a mask that
removed every violating move would take that problem away (a masked sampler could then never
reach an undesired terminal state in the AEC game). In the parallel env the mask is the same
single-move check with the other robots standing still; a joint move can still collide or
cross when two robots move at once. After a terminal move the mask is computed the same way
from the final (violating) positions and means nothing: the robots are done.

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
  ``hose_crossing``) or the goal ends the episode for all robots at once — in the AEC env at the
  local move that causes it, which may be in the middle of a cycle (docs/spec.md §2.1, "End of
  an episode inside a cycle").
* Truncation: AEC after ``max_cycles`` full cycles (``max_cycles · N`` local moves); parallel after
  ``max_cycles`` joint steps. A move that terminates is not also reported as truncated.

In the AEC env every robot is then stepped once more with ``None`` (PettingZoo's dead step) and
leaves ``agents``; in the parallel env ``agents`` is empty after the last step, and a further
``step({})`` (no actions) returns five empty dicts, as PettingZoo's converted parallel envs do;
any other step raises ``RuntimeError`` until ``reset()``. (SuperSuit 3.11's ``black_death_v3``
makes that call: it ANDs terminations with truncations, so it reports the end one step late —
SuperSuit issue #254 — and the extra step must not raise.)

Infos
-----
``infos[agent]`` holds, after reset and after every move (fixed keys and shapes, so that
clients stacking infos into arrays — Tianshou's buffers — can):

* ``"outcome"`` — one of :data:`drrql.OUTCOME_NAMES` (``"ok"`` after reset);
* ``"violations"`` — ``np.ndarray(bool, (4,))``: the violated classes in the order of
  :data:`drrql.VIOLATION_NAMES` (out_of_bounds, collision, overstretch, hose_crossing); all
  False after reset. Names: ``[n for n, v in zip(VIOLATION_NAMES, info["violations"]) if v]``;
* ``"state"`` — ``rules.encode_state`` of the positions, −1 for a state off the offset disc;
* ``"action_mask"`` — see above;
* ``"executed_action"`` — the action this robot actually executed in the last move (after slip;
  ``none`` for the robots that did not move in a round-robin turn, and after reset);
* AEC only: ``"mover"`` — the robot that made the last move (``""`` after reset).

Conversions and other libraries
-------------------------------
``metadata["is_parallelizable"]`` is **False** for the round-robin env, so PettingZoo's
``aec_to_parallel(env())`` refuses at once with PettingZoo's message. ``aec_to_parallel`` needs
every agent to end only at the end of a cycle: it steps each robot of the cycle with its action,
and after a mid-cycle violation the next robot is already done, so its live action is refused
("when an agent is dead, the only valid action is None"; 196 of 200 uniformly random episodes of
the paper's task end inside a cycle, tests/test_interop.py). Ending episodes only at cycle
boundaries instead would make the remaining robots of the cycle observe and act in a state the
task calls terminal, and a learner would bootstrap from it; the task's round-robin semantics are
kept. The native parallel version is :func:`parallel_env` (the joint-move game;
``is_parallelizable`` True), which parallel clients and wrappers take; the AEC env is for AEC
clients (Tianshou's ``PettingZooEnv``, SuperSuit's AEC wrappers).

SuperSuit (tested with 3.11): its observation wrappers need ``observation="box"``;
``flatten_v0``, ``dtype_v0``, ``normalize_obs_v0``, ``pad_observations_v0``, ``frame_stack_v1``
and ``agent_indicator_v0`` work on both envs, ``black_death_v3`` (a parallel wrapper, which
SuperSuit would reach through ``aec_to_parallel``) on the parallel env only, and
``pettingzoo_env_to_vec_env_v1`` takes the parallel env (for SB3). Two SuperSuit 3.11 quirks:
``agent_indicator_v0`` bounds the indicator by ``min(high)`` but writes ``max(high)``, so put it
after ``normalize_obs_v0`` (bounds all 1) for observations inside the wrapped space; and its SB3
vector env has no ``seed()``, so do not pass ``seed=`` to an SB3 algorithm on it.

Rendering
---------
``render_mode="rgb_array"``: ``render()`` returns the current configuration as an (H, W, 3)
uint8 array of one size for the task (the grid and one cell around it), drawn by
:func:`drrql.render.draw` on an Agg canvas (the hose, the robots, the goal; the last move's
violations in red, moved robots' previous cells as ghosts).
``render_mode="human"``: every reset and move is shown in a matplotlib window at
``metadata["render_fps"]`` frames per second, and ``render()`` returns None; without a display or
an interactive matplotlib backend nothing is shown (one warning per process). ``None`` (the
default): no rendering. matplotlib is imported only when a frame is drawn.

Arguments
---------
``env(**task_fields)`` and ``parallel_env(**task_fields)`` take the fields of
:class:`drrql.HoseTask` (``start``, ``goal``, ``half_width``, ``max_segment``, ``slip``,
``max_cycles`` …), or ``task=HoseTask(...)`` instead (not both), ``render_mode`` (None,
"human", "rgb_array") and ``observation`` ("dict", "box", "masked"). Bad fields raise
:class:`drrql.ConfigError` naming the field. ``raw_env`` is the AEC class; :func:`env` returns it
unwrapped (it checks its own inputs and order of calls).

``slip`` p: each acting robot's action (AEC: the mover's; parallel: every robot's) is replaced,
with probability p, by a uniform random action in 0 … 4, drawn by ``rules.slip_action`` from
``self.np_random`` (seeded by ``reset(seed=...)``). Nothing is drawn when p = 0.

``max_cycles`` may also be set on an environment (``env.max_cycles = 50``), which replaces its
task by ``task.replace(max_cycles=50)``.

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

import inspect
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
    ACTION_NAMES,
    MOVES,
    N_ACTIONS,
    N_CLASSES,
    NONE,
    OK,
    OUTCOME_NAMES,
    violation_names,
)
from ..errors import ConfigError
from ..task import HoseTask, check_action, task_fields
from ._render import RENDER_FPS, RENDER_MODES, HumanRendering, figure_rgb

#: The observation options (see the module doc).
OBSERVATIONS = ("dict", "box", "masked")

AEC_METADATA: dict[str, Any] = {
    "render_modes": list(RENDER_MODES),
    "render_fps": RENDER_FPS,
    "name": "drrql_hose_v0",
    "is_parallelizable": False,  # a violation may end the episode inside a cycle (module doc)
}
PARALLEL_METADATA: dict[str, Any] = {**AEC_METADATA, "is_parallelizable": True}

ObsType = dict[str, np.ndarray] | np.ndarray


def _make_task(task: HoseTask | None, fields: dict[str, Any], env: type) -> HoseTask:
    """The task of an environment of class ``env``: ``task`` as given, or one built from
    HoseTask fields (an unknown one is named, with the fields and ``env``'s own arguments)."""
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
        own = [
            name
            for name, param in inspect.signature(env).parameters.items()
            if param.kind is not inspect.Parameter.VAR_KEYWORD
        ]
        raise ConfigError(
            unknown[0],
            f"unknown argument; allowed: the task fields {', '.join(allowed)}, and "
            f"{', '.join(own)}",
        )
    return HoseTask(**fields)


#: Row ``bits``: the violation bitmask as a bool array in the order of VIOLATION_NAMES.
_VIOLATION_ROWS = np.array(
    [[bool(bits >> c & 1) for c in range(N_CLASSES)] for bits in range(1 << N_CLASSES)]
)
#: Row ``flag bits``: the action mask (1 allowed): the moves whose flag is clear, and ``none``.
_MASK_ROWS = np.array(
    [[0 if bits >> d & 1 else 1 for d in MOVES] + [1] for bits in range(1 << len(MOVES))],
    dtype=np.int8,
)


class _HoseShell:
    """What both environments share: the task, the spaces, observations, infos, the RNG and
    rendering."""

    metadata: dict[str, Any] = AEC_METADATA

    def _setup(
        self,
        task: HoseTask | None,
        render_mode: str | None,
        observation: str,
        fields: dict[str, Any],
    ) -> None:
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ConfigError(
                "render_mode",
                f"{render_mode!r} is not supported; allowed: None, {', '.join(RENDER_MODES)}",
            )
        if observation not in OBSERVATIONS:
            raise ConfigError(
                "observation", f"{observation!r} is not allowed; allowed: {', '.join(OBSERVATIONS)}"
            )
        self._task = _make_task(task, fields, type(self))
        self._lay = self._task.layout
        self.render_mode = render_mode
        self.observation_mode = observation
        n = self._task.n_robots
        self.possible_agents: list[str] = [f"robot_{k}" for k in range(1, n + 1)]
        self._index = {agent: k for k, agent in enumerate(self.possible_agents)}
        self.agents: list[str] = []

        hw, hh = self._task.half_width, self._task.half_height
        cell_bound = np.array([hw + 1, hh + 1], dtype=np.int64)
        offset_bound = np.tile(np.array([2 * hw + 2, 2 * hh + 2], dtype=np.int64), (n, 1))
        n_flags = len(MOVES)
        self.observation_slices: dict[str, slice] = {
            "offsets": slice(0, 2 * n),
            "cell": slice(2 * n, 2 * n + 2),
            "flags": slice(2 * n + 2, 2 * n + 2 + n_flags),
        }
        box_high = np.concatenate([offset_bound.ravel(), cell_bound, np.ones(n_flags, np.int64)])
        box_low = np.concatenate([-offset_bound.ravel(), -cell_bound, np.zeros(n_flags, np.int64)])

        def space() -> spaces.Space:
            box = spaces.Box(box_low.astype(np.float32), box_high.astype(np.float32))
            if observation == "box":
                return box
            if observation == "masked":
                mask = spaces.Box(0, 1, shape=(N_ACTIONS,), dtype=np.int8)
                return spaces.Dict({"observation": box, "action_mask": mask})
            return spaces.Dict(
                {
                    "offsets": spaces.Box(-offset_bound, offset_bound, dtype=np.int64),
                    "cell": spaces.Box(-cell_bound, cell_bound, dtype=np.int64),
                    "flags": spaces.MultiBinary(n_flags),
                }
            )

        self.observation_spaces: dict[str, spaces.Space] = {
            agent: space() for agent in self.possible_agents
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
        self._steps = 0
        self._last_bits = 0  # the last move's violations (for rendering)
        self._previous: np.ndarray | None = None  # positions before the last move (rendering)
        self._caption = "start"  # what the last move was (rendering)
        self._human = HumanRendering(self.metadata["name"]) if render_mode == "human" else None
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

    def _flag_bits(self, robot: int) -> int:
        return int(rules.obstacle_flags(self._verts, robot, self._lay, self._scratch))

    def _action_mask(self, bits: int) -> np.ndarray:
        """1 for each allowed action: the moves whose obstacle flag is clear, and ``none``."""
        return _MASK_ROWS[bits].copy()

    def _observe(self, robot: int) -> ObsType:
        verts = self._verts
        bits = self._flag_bits(robot)
        offsets = np.diff(verts, axis=0)
        flags = np.array([bits >> d & 1 for d in MOVES], dtype=np.int8)
        if self.observation_mode == "dict":
            return {"offsets": offsets, "cell": verts[robot + 1].copy(), "flags": flags}
        box = np.concatenate([offsets.ravel(), verts[robot + 1], flags]).astype(np.float32)
        if self.observation_mode == "box":
            return box
        return {"observation": box, "action_mask": self._action_mask(bits)}

    def _reset_common(self, seed: int | None) -> None:
        if seed is not None or self.np_random is None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        self.agents = self.possible_agents[:]
        self._verts = self._task.start_vertices
        self._steps = 0
        self._last_bits = 0
        self._previous = None
        self._caption = "start"

    def _infos(
        self, outcome: int, bits: int, executed: Mapping[str, int], extra: dict[str, Any]
    ) -> dict[str, dict[str, Any]]:
        """Every live robot's info after a move (or reset): see "Infos" in the module doc."""
        outcome_name = OUTCOME_NAMES[outcome]
        state = int(rules.encode_state(self._verts, self._lay, self._task.disc_index))
        return {
            agent: {
                "outcome": outcome_name,
                "violations": _VIOLATION_ROWS[bits].copy(),
                "state": state,
                "action_mask": self._action_mask(self._flag_bits(self._index[agent])),
                "executed_action": int(executed.get(agent, NONE)),
                **extra,
            }
            for agent in self.agents
        }

    def _slip(self, action: int) -> int:
        if self._lay.slip > 0.0:  # rules.slip_action draws nothing at slip 0; skip the call too
            return int(rules.slip_action(action, self._lay, self.np_random))
        return action

    # ------------------------------------------------------------------ rendering

    def _frame(self) -> np.ndarray:
        """The current configuration as an (H, W, 3) uint8 array (see "Rendering")."""
        from ..render import draw, frame_limits

        ax = draw(
            self._task,
            self._verts[1:],
            violations=violation_names(self._last_bits),
            previous=self._previous,
            title=self._caption,
            limits=frame_limits(self._task),
        )
        return figure_rgb(ax.figure)

    def render(self) -> np.ndarray | None:
        """The current frame for ``"rgb_array"``; shows it and returns None for ``"human"``;
        None (with a warning) when the environment was made without a render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; make the environment with "
                'render_mode="rgb_array" or "human"'
            )
            return None
        if self.render_mode == "rgb_array":
            return self._frame()
        self._show()
        return None

    def _show(self) -> None:
        if self._human is not None:
            self._human.show(self._frame, self.metadata["render_fps"])

    def _moved(self, previous: np.ndarray, bits: int, caption: str) -> None:
        """Bookkeeping after a move, for rendering; shows the move in "human" mode."""
        self._previous = previous
        self._last_bits = bits
        self._caption = caption
        if self.render_mode == "human":
            self._show()

    def close(self) -> None:
        """Close the "human" window, if one is open."""
        if self._human is not None:
            self._human.close()


class HoseAECEnv(_HoseShell, AECEnv):
    """The round-robin hose task: robots take turns, one local move each (see the module doc)."""

    metadata = AEC_METADATA

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        render_mode: str | None = None,
        observation: str = "dict",
        **task_fields: Any,
    ) -> None:
        AECEnv.__init__(self)
        self._setup(task, render_mode, observation, task_fields)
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
        self.infos = self._infos(OK, 0, {}, {"mover": ""})
        self._selector.reinit(self.agents)
        self.agent_selection = self._selector.reset()
        self._skip_agent_selection = None
        if self.render_mode == "human":
            self._show()

    def observe(self, agent: str) -> ObsType:
        """``agent``'s observation of the current positions."""
        return self._observe(self._index[agent])

    def _local_move(self, robot: int, action: int) -> tuple[int, int]:
        """The hose model's move (the grid kernel here): updates the positions; (outcome, bits)."""
        outcome, bits = rules.local_move_into(self._verts, robot, action, self._lay, self._next)
        self._verts, self._next = self._next, self._verts
        return int(outcome), int(bits)

    def step(self, action: Any) -> None:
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
        previous = self.positions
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
        self.infos = self._infos(outcome, bits, {agent: executed}, {"mover": agent})
        self.agent_selection = self._selector.next()
        self._accumulate_rewards()
        self._moved(previous, bits, f"local move {self._steps} · {agent} {ACTION_NAMES[executed]}")


class HoseParallelEnv(_HoseShell, ParallelEnv):
    """The joint-move hose task: all robots act at once (see the module doc)."""

    metadata = PARALLEL_METADATA

    def __init__(
        self,
        *,
        task: HoseTask | None = None,
        render_mode: str | None = None,
        observation: str = "dict",
        **task_fields: Any,
    ) -> None:
        ParallelEnv.__init__(self)
        self._setup(task, render_mode, observation, task_fields)

    def reset(
        self, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, ObsType], dict[str, dict[str, Any]]]:
        """Put the robots on the start cells; ``seed`` reseeds the slip noise."""
        self._reset_common(seed)
        observations = {agent: self._observe(k) for k, agent in enumerate(self.agents)}
        infos = self._infos(OK, 0, {}, {})
        if self.render_mode == "human":
            self._show()
        return observations, infos

    def _joint_move(self, actions: np.ndarray) -> tuple[int, int]:
        """The hose model's joint move (the grid kernel here): updates the positions."""
        outcome, bits = rules.joint_move_into(self._verts, actions, self._lay, self._next)
        self._verts, self._next = self._next, self._verts
        return int(outcome), int(bits)

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, ObsType],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """One joint move; a live robot missing from ``actions`` does ``none``. After the end of
        an episode, ``step({})`` returns five empty dicts (see "Episode end")."""
        if not self.agents:
            if self._steps and isinstance(actions, Mapping) and not actions:
                return {}, {}, {}, {}, {}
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
        previous = self.positions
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
        executed_by = {agent: int(executed[self._index[agent]]) for agent in agents}
        infos = self._infos(outcome, bits, executed_by, {})
        self._moved(previous, bits, f"joint step {self._steps}")
        if terminated or truncated:
            self.agents = []
        return observations, rewards, terminations, truncations, infos


#: PettingZoo's name for the (unwrapped) AEC environment class.
raw_env = HoseAECEnv


def env(
    *,
    task: HoseTask | None = None,
    render_mode: str | None = None,
    observation: str = "dict",
    **task_fields: Any,
) -> HoseAECEnv:
    """The round-robin (AEC) hose environment; keyword arguments are HoseTask fields."""
    return HoseAECEnv(task=task, render_mode=render_mode, observation=observation, **task_fields)


def parallel_env(
    *,
    task: HoseTask | None = None,
    render_mode: str | None = None,
    observation: str = "dict",
    **task_fields: Any,
) -> HoseParallelEnv:
    """The joint-move (parallel) hose environment; keyword arguments are HoseTask fields."""
    return HoseParallelEnv(
        task=task, render_mode=render_mode, observation=observation, **task_fields
    )


__all__ = [
    "OBSERVATIONS",
    "HoseAECEnv",
    "HoseParallelEnv",
    "env",
    "parallel_env",
    "raw_env",
]
