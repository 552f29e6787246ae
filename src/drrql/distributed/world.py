"""The environment process: the hose world that every robot acts on.

It applies each move it receives from the robot whose turn it is (or, in the composed joint
policy, the N moves of one joint step), and broadcasts the new state and the global reward to
every robot (paper: the state and reward broadcast). It keeps the team's record — the tip cells
met and the counters of local moves and goals — and the return of an evaluation episode. It
learns the turn order from the robots' agreement; it never sets it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ..config import RunConfig
from ..constants import OK
from ..learners.base import FIRST_TRAIN_GOAL, N_COUNTERS
from . import robot_kernel as rk
from .messages import Gate, Msg
from .robot import (
    COMPOSED,
    COORDINATOR,
    HELLO,
    ORPHAN_CHECK_SECONDS,
    TRAIN,
    WORLD,
    orphaned,
    robot_name,
)
from .transport import Endpoint, heartbeat_thread, member_process_signals


class World:
    """The state and event handlers of the environment process."""

    def __init__(self, spec: dict[str, Any]) -> None:
        self.spec = spec
        self.config = RunConfig.from_dict(spec["config"])
        self.task = self.config.task
        self.n = self.task.n_robots
        self.lay, self.disc_index = self.task.layout, self.task.disc_index
        self.ep = Endpoint(WORLD, spec["address"], spec["authkey"])
        self.ep.directory[COORDINATOR] = spec["coordinator"]
        self.gate = Gate()
        self.order = [robot_name(k) for k in range(self.n)]
        self.tip_seen = np.zeros(
            (2 * self.task.half_width + 1, 2 * self.task.half_height + 1), bool
        )
        self.counters = np.zeros(N_COUNTERS, dtype=np.int64)
        self.counters[FIRST_TRAIN_GOAL] = -1
        self.snapshots = {0: (self.tip_seen.copy(), self.counters.copy())}
        self.verts = self.task.start_vertices.copy()
        self.new = np.empty_like(self.verts)
        self.start = self.task.start_vertices
        self.job = -1
        self.request = HELLO  # the coordinator's command being handled
        self.mode: str | None = None
        self.running = True
        self.moves: list[list[int]] = []  # an evaluation episode's executed actions
        #: whether the robots read the executed action off the broadcast (drrql-plus)
        self.mover_cell = self.robot_class().OBSERVES_MOVER_CELL

    def robot_class(self) -> type[Any]:
        from ..learners import registry

        return registry.get(self.config.learner.learner).robot_class()

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every step before saying hello."""
        tip_seen, counters = self.tip_seen.copy(), self.counters.copy()
        verts, new = self.verts.copy(), self.new
        for training in (True, False):
            rk.world_start(self.start, verts, self.lay, tip_seen, counters, training)
            rk.world_local_move(
                self.lay, self.disc_index, verts, new, 0, 4, 0, training, tip_seen, counters
            )
        rk.world_joint_move(self.lay, self.disc_index, verts, new, np.full(self.n, 4))
        rk.accumulate(0.0, 1.0, 0.0, rk.joint_discount(0.9, self.n))

    def run(self) -> None:
        self.warm_up()
        self.reply("hello", (self.ep.address, os.getpid()))
        heartbeat_thread(self.ep, COORDINATOR, self.spec["heartbeat"])
        while self.running and not orphaned(self.spec):
            msg = self.ep.recv(timeout=ORPHAN_CHECK_SECONDS)
            if msg is not None:
                self.handle(msg)
        self.ep.close()

    def reply(self, op: str, data: Any = None, request: int | None = None) -> None:
        """Answer the coordinator's command ``request`` (default: the one being handled)."""
        tag = self.request if request is None else request
        self.ep.send(COORDINATOR, self.ep.make("reply", tag, 0, 0, (op, data)))

    def handle(self, msg: Msg) -> None:
        if msg.kind == "command":
            self.request = msg.job
            self.command(*msg.body)
        elif msg.kind == "agreement":
            if msg.body[0] == "commit":
                self.order = list(msg.body[2])
        elif msg.kind == "action":
            expected = None
            if msg.job == self.job and self.mode != COMPOSED:
                expected = self.order[msg.step % self.n]
            if self.gate.offer(msg, expected):
                self.progress()

    def command(self, op: str, args: Any) -> None:
        if op == "directory":
            for name in args.get("replaced", ()):
                self.ep.forget(name)
            self.ep.directory.update(args["addresses"])
            self.reply("directory")
        elif op == "train":
            self.start_job(args["job"], TRAIN, args["first"], args["last"], self.task.max_cycles)
        elif op == "evaluate":
            self.start_job(args["job"], args["policy"], 0, 1, args["max_cycles"])
        elif op == "snapshot":
            self.snapshots[args[0]] = (self.tip_seen.copy(), self.counters.copy())
            for old in sorted(self.snapshots)[:-2]:
                del self.snapshots[old]
            self.reply("snapshot")
        elif op == "rollback":
            self.tip_seen[:], self.counters[:] = self.snapshots[args]
            self.mode = None
            self.reply("rollback")
        elif op == "state":
            self.reply(
                "state", {"tip_seen": self.tip_seen.copy(), "counters": self.counters.copy()}
            )
        elif op == "load":
            self.tip_seen[:] = args["tip_seen"]
            self.counters[:] = args["counters"]
            self.reply("load")
        elif op == "counts":
            self.reply("counts", (self.ep.counts, dict(self.gate.rejected)))
        elif op == "log":
            self.reply("log", self.ep.log)
            self.ep.log = [] if args else None
        elif op == "status":
            held = sorted(k[:4] + (k[4],) for k in self.gate.held)
            where = {"job": self.job, "mode": self.mode, "episode": getattr(self, "episode", None)}
            self.reply("status", {**where, "step": getattr(self, "t", None), "held": held})
        elif op == "stop":
            self.running = False

    def start_job(self, job: int, mode: str, first: int, last: int, max_cycles: int) -> None:
        self.job, self.mode = job, mode
        self.gate.forget_before(job)
        self.first, self.last = first, last
        self.limit = max_cycles if mode == COMPOSED else max_cycles * self.n
        self.moves = []
        self.gamma = self.config.learner.gamma
        self.new_episode(first)
        self.progress()  # the first move may have arrived before the command

    def new_episode(self, episode: int) -> None:
        self.episode, self.t = episode, 0
        self.ret, self.discount = 0.0, 1.0
        rk.world_start(
            self.start, self.verts, self.lay, self.tip_seen, self.counters, self.mode == TRAIN
        )

    def progress(self) -> None:
        while self.mode is not None and self.step_once():
            pass

    def step_once(self) -> bool:
        if self.mode == COMPOSED:
            executed = np.empty(self.n, dtype=np.int64)
            for k in range(self.n):
                name = robot_name(k)
                if (self.gate.held.get(("action", self.job, self.episode, self.t, name))) is None:
                    return False
            for k in range(self.n):
                msg = self.gate.take("action", self.job, self.episode, self.t, robot_name(k))
                assert msg is not None
                executed[k] = msg.body
            outcome, bits, reward, next_code = rk.world_joint_move(
                self.lay, self.disc_index, self.verts, self.new, executed
            )
            self.ret, self.discount = rk.accumulate(
                self.ret, self.discount, reward, rk.joint_discount(self.gamma, self.n)
            )
            mover = -1
            played = executed.tolist()
        else:
            mover_name = self.order[self.t % self.n]
            msg = self.gate.take("action", self.job, self.episode, self.t, mover_name)
            if msg is None:
                return False
            mover = self.order.index(mover_name)
            played = [mover, int(msg.body)]
            outcome, bits, reward, next_code = rk.world_local_move(
                self.lay, self.disc_index, self.verts, self.new, mover, msg.body, self.episode,
                self.mode == TRAIN, self.tip_seen, self.counters,
            )  # fmt: skip
            if self.mode != TRAIN:
                self.ret, self.discount = rk.accumulate(self.ret, self.discount, reward, self.gamma)
        truncated = outcome == OK and self.t + 1 == self.limit
        body: tuple[Any, ...] = (
            mover, int(outcome), int(bits), float(reward), int(next_code), truncated
        )  # fmt: skip
        if self.mover_cell and self.mode == TRAIN:  # the mover's cell after the move
            body += (int(self.new[mover + 1, 0]), int(self.new[mover + 1, 1]))
        for k in range(self.n):
            self.ep.send(
                robot_name(k), self.ep.make("observation", self.job, self.episode, self.t, body)
            )
        if self.mode != TRAIN:
            self.moves.append(played)
        if outcome == OK and not truncated:
            self.t += 1
            return True
        if self.mode != TRAIN:
            self.mode = None
            self.reply(
                "evaluated", (self.ret, int(outcome), self.t + 1, self.moves), request=self.job
            )
        elif self.episode + 1 < self.last:
            self.new_episode(self.episode + 1)
        else:
            self.mode = None
            self.reply("done", self.counters.copy(), request=self.job)
        return True


def world_main(spec: dict[str, Any]) -> None:
    """Entry point of the environment process."""
    member_process_signals()
    world = World(spec)
    try:
        world.run()
    finally:
        world.ep.close()
