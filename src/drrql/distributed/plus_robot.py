"""A drrql-plus robot process (docs/spec.md §6, docs/distributed.md).

drrql-plus's robots already learn apart: each keeps its own model of the round-robin game and
reads everything it learns off the broadcast states and rewards. The inline loop
(:func:`drrql.learners.plus.kernel.train_episode`) performs each robot's steps in turn; this
process performs robot i's same steps as their messages arrive — its row of each node, its
sweeps and choice on its turn, and its reading of each broadcast move — so that its arrays are
the inline run's robot i's, byte for byte.

To read which action the mover executed, the robots need the mover's cell after the move: the
state code says it after an ordinary move, but after one that breaks the hose there is no code
(UTS). The environment's broadcast therefore also carries the mover's cell while training
(:attr:`PlusRobot.OBSERVES_MOVER_CELL`): the positions are the shared state the robots observe.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..constants import N_ACTIONS, OK
from ..learners.plus.arrays import row_headroom
from ..learners.plus.greedy import compose_robot_plus, greedy_plus
from ..learners.plus.joint_plan import joint_plan
from ..learners.plus.kernel import (
    forget_visits,
    learn_move,
    mover_acts,
    see_move,
    see_node,
    see_tip,
)
from ..rules import slip_action
from .robot import Robot


class PlusRobot(Robot):
    """One drrql-plus robot: its own model, sweeps and vetoes (see the module docstring)."""

    OBSERVES_MOVER_CELL = True

    def __init__(self, spec: dict[str, Any]) -> None:
        self.values = np.zeros(N_ACTIONS)  # greedy values at a node (evaluation)
        super().__init__(spec)

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every step on a scratch learner."""
        from ..learners import registry

        row_spec = registry.get(self.config.learner.learner)
        scratch = row_spec.load()(self.task, self.config.learner, **row_spec.options)
        a, p, i, lay, di = scratch.arrays(), self.p, self.index, self.lay, self.disc_index
        verts, new, code = (
            self.verts.copy(),
            self.new.copy(),
            int(self.task.encode(self.task.start_positions)),
        )
        touched = np.full(self.task.max_cycles * self.n, -1, dtype=np.int64)
        rng = np.random.default_rng(0)
        see_tip(a, i, verts, lay, p)
        row = see_node(a, i, verts, code, i, p, lay, di, self.scratch)
        commanded, executed = mover_acts(a, i, row, p, lay, 1.0, rng, touched, i)
        executed = learn_move(a, i, i, row, commanded, verts, verts, 0, p, lay, di)
        see_move(a, i, row, executed, verts, code, i, OK, 0.0, p, lay, di, self.scratch)
        forget_visits(a, i, touched)
        greedy_plus(a, p, verts, code, i, lay, di, self.scratch, self.values, rng)
        slip_action(0, lay, rng)
        message = (np.array([code]), np.ones(1), np.zeros(1, dtype=np.bool_))
        size = self.buffers_size()
        out = (np.empty(size, dtype=np.int64), np.empty(size), np.empty(size, dtype=np.bool_))
        rows, safe = np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64)
        compose_robot_plus(
            lay, self.disc, di, p, i, a, verts, np.int64(code), np.zeros(self.n, dtype=np.int64),
            message, 1, out, rows, safe, new, self.scratch, joint_plan(self.n, 0),
        )  # fmt: skip

    # ------------------------------------------------------------------ training

    def start_training_episode(self) -> None:
        """Room for the episode's rows, then robot i at the start node: its tip count and row."""
        task, learner = self.task, self.learner
        headroom = row_headroom(
            task.max_cycles, self.n, task.slip, self.p.imagine, self.p.imagine_depth
        )
        learner.models_changed()
        learner.reserve(headroom, self.episode)
        self.arrays = learner.arrays()
        self.touched = np.full(task.max_cycles * self.n, -1, dtype=np.int64)
        see_tip(self.arrays, self.index, self.verts, self.lay, self.p)
        self.see_next_node(0)

    def see_next_node(self, turn: int) -> None:
        self.row = see_node(
            self.arrays, self.index, self.verts, self.code, turn, self.p, self.lay,
            self.disc_index, self.scratch,
        )  # fmt: skip

    def choose(self) -> tuple[int, int, int]:
        commanded, executed = mover_acts(
            self.arrays, self.index, self.row, self.p, self.lay, self.temperature, self.rng,
            self.touched, self.t,
        )  # fmt: skip
        return self.row, commanded, executed

    def learn(self, mine: bool, body: tuple[Any, ...]) -> bool:
        """The move of step t: the executed action read off the mover's cell, then the
        vetoes (own or modelled) and the model entry it reveals."""
        mover, outcome, bits, reward, next_code, _, x, y = body
        self.new[:] = self.verts
        self.new[mover + 1] = x, y
        commanded = self.moved[1] if mine and self.moved else -1
        a, p, lay, di = self.arrays, self.p, self.lay, self.disc_index
        executed = learn_move(
            a, self.index, mover, self.row, commanded, self.verts, self.new, bits, p, lay, di
        )
        see_move(
            a, self.index, self.row, executed, self.new, next_code, mover, outcome, reward, p, lay,
            di, self.scratch,
        )  # fmt: skip
        return True

    def moved_on(self, body: tuple[Any, ...]) -> None:
        """The state moved on: robot i counts its tip cell and, unless the episode was cut
        there, finds the next node."""
        see_tip(self.arrays, self.index, self.verts, self.lay, self.p)
        if not body[5]:
            self.see_next_node((body[0] + 1) % self.n)

    def training_episode_over(self) -> None:
        forget_visits(self.arrays, self.index, self.touched)

    # ------------------------------------------------------------------ evaluation

    def greedy(self) -> tuple[int, int]:
        action = greedy_plus(
            self.arrays, self.p, self.verts, self.code, self.index, self.lay, self.disc_index,
            self.scratch, self.values, self.rng,
        )  # fmt: skip
        return action, slip_action(action, self.lay, self.rng)

    def compose(
        self,
        message: tuple[np.ndarray, ...],
        m: int,
        out: tuple[np.ndarray, ...],
        commands: list[int],
    ) -> tuple[int, int]:
        rows = np.empty(max(m, 1), dtype=np.int64)
        safe = np.empty(max(m, 1), dtype=np.int64)
        prefix = np.zeros(self.n, dtype=np.int64)
        prefix[: len(commands)] = commands
        return compose_robot_plus(
            self.lay, self.disc, self.disc_index, self.p, self.index, self.arrays, self.verts,
            np.int64(self.code), prefix, message, m, out, rows, safe, np.empty_like(self.verts),
            self.scratch, self.learner.joint_plan(),
        )  # fmt: skip
