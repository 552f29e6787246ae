"""A robot process: one learner of the D-RR-QL family, holding only its own tables.

The robot answers the coordinator's commands (agree on the turn order, train a batch of
episodes, evaluate, snapshot, roll back, report its arrays) and otherwise reacts to the
messages of its peers: the environment's state-and-reward broadcast after every move, the turn
hand-over from its predecessor, the communicating variant's value message and the composition
messages. Its learner object is laid out for the whole team so that the shared compiled steps
apply, but only its own part (``owner{i}.*``, ``robot{i}.*``) is ever written or sent.

The turn hand-over carries the state of the run's training (or evaluation) random stream: the
inline learner draws every robot's exploration and slip from one stream in turn order, and the
baton lets each robot draw exactly its own part of it (docs/distributed.md).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from ..config import RunConfig
from ..constants import OK
from ..explore import schedule
from ..learners.round_robin.compose import compose_robot
from ..npzio import load_npz, save_npz
from ..rules import decode_state_into
from . import robot_kernel as rk
from .agreement import Agreement
from .messages import Gate, Msg, baton_of, state_of
from .transport import Endpoint, heartbeat_thread, member_process_signals

COORDINATOR, WORLD = "coordinator", "env"
HELLO = -1  # the request number of a member's hello (before any command)
TRAIN, ROUND_ROBIN, COMPOSED = "train", "round_robin", "composed"


#: Seconds between a member's checks that the coordinator that started it is still there.
ORPHAN_CHECK_SECONDS = 1.0


def orphaned(spec: dict[str, Any]) -> bool:
    """Whether the coordinator process that started this member (``spec["parent"]``, None for
    Ray actors, which Ray stops with their driver) has gone."""
    return spec.get("parent") is not None and os.getppid() != spec["parent"]


def robot_name(index: int) -> str:
    """The identifier of the robot at hose position ``index`` (0-based): R1 … RN."""
    return f"R{index + 1}"


def own_arrays(arrays: dict[str, np.ndarray], index: int) -> dict[str, np.ndarray]:
    """Robot ``index``'s part of a learner's saved arrays (copies)."""
    mine = (f"owner{index}.", f"robot{index}.")
    return {k: np.array(v) for k, v in arrays.items() if k.startswith(mine)}


class Robot:
    """The state and event handlers of one robot process."""

    #: Whether the environment's training broadcast must also carry the mover's cell after the
    #: move (a learner that reads the executed action off it; D-RR-QL does not).
    OBSERVES_MOVER_CELL = False

    def __init__(self, spec: dict[str, Any]) -> None:
        from ..learners import registry

        self.spec = spec
        self.index: int = spec["index"]
        self.name = robot_name(self.index)
        self.config = RunConfig.from_dict(spec["config"])
        self.task = self.config.task
        self.n = self.task.n_robots
        row = registry.get(self.config.learner.learner)
        self.learner = row.load()(self.task, self.config.learner, **row.options)
        self.p = self.learner.params
        self.lay, self.disc, self.disc_index = (
            self.task.layout,
            self.task.disc,
            self.task.disc_index,
        )
        self.ep = Endpoint(self.name, spec["address"], spec["authkey"])
        self.ep.directory[COORDINATOR] = spec["coordinator"]
        self.gate = Gate()
        self.order: list[str] = []
        self.agreement = Agreement(self)
        self.job = -1
        self.request = HELLO  # the coordinator's command being handled
        self.mode: str | None = None
        self.running = True
        self.verts = self.task.start_vertices.copy()
        self.new = np.empty_like(self.verts)
        self.scratch = np.empty_like(self.verts)
        self.arrays = self.learner.arrays()
        self.pend: Any = getattr(self.learner, "pending", None)  # D-RR-QL's open cycles (Eq. 12)
        self.tamper_plan: dict[str, Any] = spec.get("faults") or {}
        if spec.get("restore"):
            self.load(load_npz(spec["checkpoint"]))
        #: committed versions of this robot's state (the latest two), to roll back to
        self.snapshots = {spec.get("version", 0): self.state()}
        self.warm_up()

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) every step on a scratch learner, before saying
        hello: compiling holds the interpreter, and would silence the heartbeat mid-run."""
        from ..learners import registry

        row = registry.get(self.config.learner.learner)
        scratch = row.load()(self.task, self.config.learner, **row.options)
        arrays, pend, p, i = scratch.arrays(), scratch.pending, self.p, self.index
        lay, di, verts, new = self.lay, self.disc_index, self.verts.copy(), self.new
        rng = np.random.default_rng(0)
        code = int(self.task.encode(self.task.start_positions))
        row_, action, _ = rk.choose(lay, di, p, i, verts, code, 1.0, rng, arrays, pend, new)
        rk.own_move_seen(lay, di, p, i, verts, row_, action, 0, code, 0.0, arrays, pend)
        rk.collect(p, i, 0.0, pend)
        rk.after_own_move(p, i, code, pend)
        value = rk.value_message(lay, di, p, i, verts, code, arrays, new)
        rk.learn_from_value(p, i, row_, action, 0.0, value, arrays)
        rk.truncation(lay, di, p, verts, code, arrays, pend, new)
        rk.episode_ends(p, i, i, OK, 0.0, row_, action, arrays, pend)
        rk.greedy_choice(lay, di, p, i, verts, code, rng, arrays, new)
        rk.slip_action(0, lay, rng)
        size = self.buffers_size()
        message = (np.array([code]), np.ones(1), np.zeros(1, dtype=np.bool_))
        out = (np.empty(size, dtype=np.int64), np.empty(size), np.empty(size, dtype=np.bool_))
        rows = np.empty(1, dtype=np.int64)
        compose_robot(self.lay, self.disc, di, p, i, arrays, message, 1, out, rows, new, verts)
        decode_state_into(code, lay, self.disc, verts)

    # ------------------------------------------------------------------ state

    def state(self) -> dict[str, np.ndarray]:
        """This robot's own arrays (copies)."""
        return own_arrays(self.learner.state_arrays(), self.index)

    def load(self, mine: dict[str, np.ndarray]) -> None:
        """Replace this robot's own arrays (the others keep their initial values)."""
        arrays = self.learner.state_arrays()
        arrays.update(mine)
        self.learner.load_state_arrays(arrays)
        self.arrays = self.learner.arrays()

    def foreign_rows(self) -> int:
        """Rows and veto counts this process holds of other robots (always 0)."""
        t, v = self.learner.table, self.learner.vetoes
        others = [k for k in range(self.n) if k != self.index]
        rows = int(sum(int(t.size[k]) for k in others))
        return rows + int(sum(int(v.tries[k].sum()) for k in others))

    # ------------------------------------------------------------------ sending

    def send(self, dst: str, kind: str, episode: int, step: int, body: Any) -> None:
        """Send a message of the current job (to itself: held at once, not sent)."""
        msg = self.ep.make(kind, self.job, episode, step, body)
        if dst == self.name:
            self.gate.offer(msg, None)
        else:
            self.ep.send(dst, msg)

    def reply(self, op: str, data: Any = None, request: int | None = None) -> None:
        """Answer the coordinator's command ``request`` (default: the one being handled)."""
        tag = self.request if request is None else request
        self.ep.send(COORDINATOR, self.ep.make("reply", tag, 0, 0, (op, data)))

    def broadcast_robots(self, kind: str, episode: int, step: int, body: Any) -> None:
        for k in range(self.n):
            if k != self.index:
                self.send(robot_name(k), kind, episode, step, body)

    # ------------------------------------------------------------------ main loop

    def run(self) -> None:
        """Serve messages until told to stop."""
        self.reply("hello", (self.ep.address, os.getpid()))
        heartbeat_thread(self.ep, COORDINATOR, self.spec["heartbeat"])
        while self.running and not orphaned(self.spec):
            due = self.agreement.retry_in()
            msg = self.ep.recv(timeout=ORPHAN_CHECK_SECONDS if due is None else due)
            if msg is not None:
                self.handle(msg)
            if self.agreement.retry_in() == 0.0:
                self.agreement.retry()
        self.ep.close()

    def handle(self, msg: Msg) -> None:
        if msg.kind == "command":
            self.request = msg.job
            self.command(*msg.body)
        elif msg.kind == "agreement":
            self.agreement.receive(msg)
        elif msg.kind == "heartbeat":
            return
        else:
            self.gate.offer(msg, self.expected(msg))
            self.progress()

    def expected(self, msg: Msg) -> str | None:
        """Who may send this message for its step (None: any peer)."""
        if msg.job != self.job:
            return None
        if msg.kind == "observation":
            return WORLD
        if msg.kind == "turn":
            if self.mode == COMPOSED:
                return self.order[-1] if msg.step > 0 else None
            return self.order[(msg.step - 1) % self.n] if msg.step > 0 else None
        if msg.kind == "value":
            return self.order[(msg.step + 1) % self.n]
        if msg.kind == "compose":
            return self.order[self.order.index(self.name) - 1]
        return None

    # ------------------------------------------------------------------ commands

    def command(self, op: str, args: Any) -> None:
        if op == "directory":
            for name in args.get("replaced", ()):
                self.ep.forget(name)
            self.ep.directory.update(args["addresses"])
            self.reply("directory")
        elif op == "agree":
            self.agreement.start(*args)
        elif op == "train":
            self.start_job(args["job"], TRAIN, args["first"], args["last"])
        elif op == "evaluate":
            self.start_job(args["job"], args["policy"], 0, 1, args["max_cycles"])
        elif op == "snapshot":
            self.take_snapshot(args)
        elif op == "rollback":
            self.load(self.snapshots[args])
            self.mode = None
            self.reply("rollback")
        elif op == "state":
            self.reply("state", {"arrays": self.state(), "foreign": self.foreign_rows()})
        elif op == "load":
            self.load(args)
            self.reply("load")
        elif op == "log":
            self.reply("log", self.ep.log)
            self.ep.log = [] if args else None
        elif op == "counts":
            self.reply("counts", (self.ep.counts, dict(self.gate.rejected)))
        elif op == "status":
            self.reply("status", self.status())
        elif op == "stop":
            self.running = False

    def status(self) -> dict[str, Any]:
        """Where this robot stands (for a stalled team's error message)."""
        return {
            "job": self.job,
            "mode": self.mode,
            "episode": getattr(self, "episode", None),
            "step": getattr(self, "t", None),
            "moved": getattr(self, "moved", None) is not None,
            "holds_turn": getattr(self, "rng", None) is not None,
            "held": sorted(k[:4] for k in self.gate.held),
        }

    def take_snapshot(self, args: tuple[int, str]) -> None:
        """Keep this robot's state as committed version ``args[0]``: in memory (to roll back
        to) and in its own checkpoint file ``args[1]`` (a replacement starts from it)."""
        version, path = args
        state = self.state()
        save_npz(path, state)
        self.snapshots[version] = state
        for old in sorted(self.snapshots)[:-2]:
            del self.snapshots[old]
        self.reply("snapshot")

    # ------------------------------------------------------------------ jobs

    def start_job(self, job: int, mode: str, first: int, last: int, max_cycles: int = 0) -> None:
        self.job, self.mode = job, mode
        self.gate.forget_before(job)
        self.first, self.last, self.max_cycles = first, last, max_cycles
        self.new_episode(first)
        self.progress()

    def new_episode(self, episode: int) -> None:
        self.episode, self.t = episode, 0
        self.moved: tuple[int, int, int] | None = None  # (row, action, executed) of my move
        self.obs: Msg | None = None
        self.baton: Any = None
        self.rng: np.random.Generator | None = None
        self.message: tuple[Any, ...] | None = None
        self.verts[:] = self.task.start_vertices
        self.code = int(self.task.encode(self.task.start_positions))
        if self.mode == TRAIN:
            self.temperature = schedule(self.p.temp0, self.p.temp_min, episode, self.p.n_episodes)
            self.start_training_episode()

    def start_training_episode(self) -> None:
        """This robot's part of a training episode's start: its open cycle and traces reset."""
        self.pend.row[self.index] = -1
        self.pend.after_code[self.index] = -1
        self.learner.trace_len[self.index] = 0
        if self.learner.table.reserve(self.task.max_cycles * self.n + 2):
            self.arrays = self.learner.arrays()

    def mover_of(self, step: int) -> str:
        return self.order[step % self.n]

    def progress(self) -> None:
        """Do everything the messages held so far allow."""
        while self.mode is not None and self.step_once():
            pass

    def take_baton(self, kind: str) -> bool:
        if self.rng is None:
            msg = self.gate.take(kind, self.job, self.episode, self.t, None)
            if msg is None:
                return False
            body = msg.body
            self.rng = np.random.Generator(np.random.PCG64())
            self.rng.bit_generator.state = state_of(body if kind == "turn" else body[3])
            if kind == "compose":
                self.message = body
        return True

    def pass_baton(self, ended: bool) -> None:
        """Hand the turn (and the random stream) on: to the next mover, to robot 1 for the next
        episode, or back to the coordinator after the job's last episode."""
        assert self.rng is not None
        baton = baton_of(self.rng.bit_generator.state)
        self.rng = None
        if not ended:
            nxt = self.order[0] if self.mode == COMPOSED else self.mover_of(self.t + 1)
            self.send(nxt, "turn", self.episode, self.t + 1, baton)
        elif self.episode + 1 < self.last:
            self.send(self.order[0], "turn", self.episode + 1, 0, baton)
        else:
            self.send(COORDINATOR, "turn", self.last, 0, baton)

    def step_once(self) -> bool:
        """One piece of progress; False when waiting for a message."""
        if self.mode == COMPOSED:
            return self.composed_step()
        mine = self.mover_of(self.t) == self.name
        if mine and self.moved is None:
            if not self.take_baton("turn"):
                return False
            self.act()
            return True
        if self.obs is None:
            self.obs = self.gate.take("observation", self.job, self.episode, self.t, WORLD)
            if self.obs is None:
                return False
        return self.observe(mine)

    def act(self) -> None:
        """My turn: choose and execute (the move goes to the environment)."""
        if self.mode == TRAIN:
            row, action, executed = self.choose()
        else:
            (action, executed), row = self.greedy(), -1
        self.moved = (int(row), int(action), int(executed))
        self.send(WORLD, "action", self.episode, self.t, int(executed))
        self.tamper_after_action()

    def choose(self) -> tuple[int, int, int]:
        """Training: (my row, commanded action, executed action) at the current state."""
        return rk.choose(
            self.lay, self.disc_index, self.p, self.index, self.verts, self.code,
            self.temperature, self.rng, self.arrays, self.pend, self.scratch,
        )  # fmt: skip

    def greedy(self) -> tuple[int, int]:
        """Evaluation: (my greedy action, the executed one after slip)."""
        return rk.greedy_choice(
            self.lay, self.disc_index, self.p, self.index, self.verts, self.code, self.rng,
            self.arrays, self.scratch,
        )  # fmt: skip

    def observe(self, mine: bool) -> bool:
        """The broadcast of step t: learn from it, hand the turn on if I moved."""
        assert self.obs is not None
        body = self.obs.body
        outcome, next_code, truncated = body[1], body[4], body[5]
        ended = outcome != OK or truncated
        if self.mode == TRAIN and not self.learn(mine, body):
            return False  # waiting for the value message
        if outcome == OK:
            decode_state_into(next_code, self.lay, self.disc, self.verts)
            self.code = int(next_code)
            if self.mode == TRAIN:
                self.moved_on(body)
        if ended and self.mode == TRAIN:
            self.training_episode_over()
        if mine:
            self.pass_baton(ended)
        self.obs, self.moved = None, None
        if not ended:
            self.t += 1
        else:
            self.end_episode()
        return True

    def learn(self, mine: bool, body: tuple[Any, ...]) -> bool:
        """Training: learn from the broadcast of step t (``body``: mover, outcome, bits, reward,
        next state code, truncated); False while a message it needs is missing."""
        mover, outcome, bits, reward, next_code, _ = body
        if mine:
            return self.learn_own(outcome, bits, reward, next_code)
        rk.collect(self.p, self.index, reward, self.pend)
        if outcome != OK:
            rk.episode_ends(
                self.p, self.index, mover, outcome, reward, -1, -1, self.arrays, self.pend
            )
        elif self.p.variant == 1 and self.mover_of(self.t + 1) == self.name:
            decode_state_into(next_code, self.lay, self.disc, self.new)
            value = rk.value_message(
                self.lay, self.disc_index, self.p, self.index, self.new, next_code, self.arrays,
                self.scratch,
            )  # fmt: skip
            self.send(self.mover_of(self.t), "value", self.episode, self.t, float(value))
        return True

    def moved_on(self, body: tuple[Any, ...]) -> None:
        """Training: the state has moved on to ``self.verts`` (robot 1 closes its cycle at
        truncation, Eq. 12 bootstrapping on the last state)."""
        if body[5] and self.index == 0:
            rk.truncation(
                self.lay, self.disc_index, self.p, self.verts, self.code, self.arrays, self.pend,
                self.scratch,
            )  # fmt: skip

    def training_episode_over(self) -> None:
        """Training: the episode ended (nothing to do for D-RR-QL)."""

    def learn_own(self, outcome: int, bits: int, reward: float, next_code: int) -> bool:
        """The mover's learning from its own move; False while the value message is missing."""
        assert self.moved is not None
        row, action, _ = self.moved
        p = self.p
        if p.variant == 1 and outcome == OK:  # communicating: wait for the next robot's value
            src = self.mover_of(self.t + 1)
            if src == self.name:
                decode_state_into(next_code, self.lay, self.disc, self.new)
                rk.own_move_seen(
                    self.lay, self.disc_index, p, self.index, self.verts, row, action, bits,
                    next_code, reward, self.arrays, self.pend,
                )  # fmt: skip
                value = rk.value_message(
                    self.lay, self.disc_index, p, self.index, self.new, next_code, self.arrays,
                    self.scratch,
                )  # fmt: skip
                rk.learn_from_value(p, self.index, row, action, reward, value, self.arrays)
                return True
            msg = self.gate.take("value", self.job, self.episode, self.t, src)
            if msg is None:
                return False
            rk.own_move_seen(
                self.lay, self.disc_index, p, self.index, self.verts, row, action, bits, next_code,
                reward, self.arrays, self.pend,
            )  # fmt: skip
            rk.learn_from_value(p, self.index, row, action, reward, msg.body, self.arrays)
            return True
        rk.own_move_seen(
            self.lay, self.disc_index, p, self.index, self.verts, row, action, bits, next_code,
            reward, self.arrays, self.pend,
        )  # fmt: skip
        rk.collect(p, self.index, reward, self.pend)
        if outcome != OK:
            rk.episode_ends(
                p, self.index, self.index, outcome, reward, row, action, self.arrays, self.pend
            )
        else:
            rk.after_own_move(p, self.index, next_code, self.pend)
        return True

    def end_episode(self) -> None:
        if self.episode + 1 < self.last:
            self.new_episode(self.episode + 1)
            return
        self.mode = None
        self.reply("done", request=self.job)

    # ------------------------------------------------------------------ composition (Eq. 15)

    def composed_step(self) -> bool:
        """One joint step of the composed policy: my action from the predecessor's message."""
        first = self.order[0] == self.name
        if self.moved is None:
            if not self.take_baton("turn" if first else "compose"):
                return False
            size = self.buffers_size()
            if first:
                message = (np.array([self.code]), np.ones(1), np.zeros(1, dtype=np.bool_))
                m, commands = 1, []
            else:
                assert self.message is not None
                codes, probs, terminal, _, commands = self.message
                message = (
                    np.array(codes, dtype=np.int64),
                    np.array(probs),
                    np.array(terminal, dtype=np.bool_),
                )
                m = len(codes)
            out = (np.empty(size, dtype=np.int64), np.empty(size), np.empty(size, dtype=np.bool_))
            action, m2 = self.compose(message, m, out, commands)
            assert self.rng is not None
            executed = int(rk.slip_action(action, self.lay, self.rng))
            self.moved = (-1, int(action), executed)
            self.send(WORLD, "action", self.episode, self.t, executed)
            last = self.order[-1] == self.name
            if not last:
                nxt = self.order[self.order.index(self.name) + 1]
                baton = baton_of(self.rng.bit_generator.state)
                self.rng = None
                body = (
                    out[0][:m2].tolist(),
                    out[1][:m2].tolist(),
                    out[2][:m2].tolist(),
                    baton,
                    [*commands, int(action)],
                )
                self.send(nxt, "compose", self.episode, self.t, body)
            return True
        if self.obs is None:
            self.obs = self.gate.take("observation", self.job, self.episode, self.t, WORLD)
            if self.obs is None:
                return False
        _, outcome, _, _, next_code, truncated = self.obs.body
        ended = outcome != OK or truncated
        if outcome == OK:
            decode_state_into(next_code, self.lay, self.disc, self.verts)
            self.code = int(next_code)
        if self.rng is not None:
            self.pass_baton(ended)
        self.obs, self.moved, self.message = None, None, None
        if ended:
            self.end_episode()
        else:
            self.t += 1
        return True

    def compose(
        self,
        message: tuple[np.ndarray, ...],
        m: int,
        out: tuple[np.ndarray, ...],
        commands: list[int],
    ) -> tuple[int, int]:
        """My part of Eq. 15 on the received ``message`` (its first ``m`` entries; ``commands``:
        my predecessors' actions, which the message also carries): (my action, the size of the
        message to send on, written into ``out``)."""
        rows = np.empty(max(m, 1), dtype=np.int64)
        return compose_robot(
            self.lay, self.disc, self.disc_index, self.p, self.index, self.arrays, message, m,
            out, rows, np.empty_like(self.verts), self.scratch,
        )  # fmt: skip

    def buffers_size(self) -> int:
        from ..learners.round_robin.compose import MAX_MESSAGE

        return min(5**self.n, MAX_MESSAGE)

    # ------------------------------------------------------------------ fault injection (tests)

    def tamper_after_action(self) -> None:
        """Injected faults: every k-th move of this robot, resend its action (a duplicate),
        send an action for the next step although it is not its turn (out of turn), or resend
        a message of an earlier job (late)."""
        plan = self.tamper_plan
        every = plan.get("every", 0)
        if not every or self.mode != TRAIN:
            return
        self.tampered = getattr(self, "tampered", 0) + 1
        if self.tampered % every:
            return
        executed = self.moved[2] if self.moved else 0
        if plan.get("duplicate"):
            self.ep.send(WORLD, self.ep.make("action", self.job, self.episode, self.t, executed))
        if plan.get("out_of_turn") and self.mover_of(self.t + 1) != self.name:
            msg = self.ep.make("action", self.job, self.episode, self.t + 1, 4)
            self.ep.send(WORLD, msg)
        if plan.get("late") and self.job > 0:
            self.ep.send(WORLD, self.ep.make("action", self.job - 1, self.episode, self.t, 4))


def robot_main(spec: dict[str, Any]) -> None:
    """Entry point of a robot process (``multiprocessing`` target or Ray actor method)."""
    from ..learners import registry

    member_process_signals()
    robot = registry.get(spec["config"]["learner"]["learner"]).robot_class()(spec)
    try:
        robot.run()
    finally:
        robot.ep.close()


def wait_ready(deadline: float) -> float:
    """Seconds left until ``deadline`` (at least 0)."""
    return max(0.0, deadline - time.monotonic())
