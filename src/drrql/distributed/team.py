"""The coordinator: starts the environment and one process (or Ray actor) per robot, drives the
protocol through them, detects failed robots and replaces them.

:class:`DistributedLearner` satisfies :class:`drrql.learners.base.Learner`, so
:func:`drrql.protocol.train` runs the paper's protocol unchanged on a team: training batches and
evaluation episodes become *jobs* the team performs by messages; the coordinator only hands the
random streams' state to robot 1 at a job's start, takes it back at the end, and collects the
robots' arrays when the run is saved (it never sends one robot's arrays to another).

**Failure detection.** Every robot sends a heartbeat to the coordinator every
``heartbeat`` seconds; a robot heard from by no message for ``timeout`` seconds, or whose
process has exited, is declared failed — within ``timeout`` + :data:`POLL_SECONDS` of its last
message (a stopped process, e.g. SIGSTOP, stops beating and is treated alike). Without
``restart`` the team is stopped and :class:`RobotFailedError` raised (the protocol's last
checkpoint stays). With ``restart`` the robot is replaced by a new process that loads its own
checkpoint (written by the robot itself after every committed batch), the others roll back to
that same committed point (a coordinated checkpoint: no message is in flight at a batch's end),
the turn order is agreed again, and the batch is run again: the results equal an uninterrupted
run's.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunConfig
from ..errors import ConfigError
from ..learners.base import TrainingRecord
from .agreement import PROTOCOL_NAME
from .messages import CONTROL_KINDS, Counts, Msg, baton_of, state_of
from .robot import COORDINATOR, HELLO, WORLD, own_arrays, robot_main, robot_name
from .transport import Endpoint
from .world import world_main

POLL_SECONDS = 0.05
#: A new member may take this long to import and compile its kernels before it says hello
#: (the failure detector's timeout applies from then on).
STARTUP_SECONDS = 600.0
#: The longest a command's reply may take while every member is alive (a job's end included).
REPLY_SECONDS = 3600.0
BACKENDS = ("inline", "processes", "ray")


class DistributedError(RuntimeError):
    """The team cannot go on (the environment failed, or the team did not start)."""


class RobotFailedError(DistributedError):
    """A robot process died or stopped answering; ``robot`` names it, ``silent`` is how long it
    had been silent when detected, ``episode`` the local moves committed before."""

    def __init__(
        self, robot: str, reason: str, silent: float, episode: int, detected_at: float
    ) -> None:
        self.robot, self.reason, self.silent, self.episode = robot, reason, silent, episode
        self.detected_at = detected_at  # time.monotonic() when the failure was detected
        super().__init__(
            f"robot {robot} failed ({reason}; silent {silent:.2f} s) after {episode} committed "
            "local moves; the run's last checkpoint is kept"
        )


class _MemberLostError(Exception):
    def __init__(self, name: str, reason: str, silent: float) -> None:
        self.name, self.reason, self.silent = name, reason, silent
        self.detected_at = time.monotonic()


def check_distributable(config: RunConfig) -> None:
    """Refuse a learner that has no per-robot split."""
    from ..learners import registry

    name = config.learner.learner
    if not registry.get(name).robot:
        raise ConfigError(
            "agents",
            f"learner {name!r} cannot run one process per robot (choose one of "
            f"{', '.join(registry.distributable())}): "
            + (
                "centralized C-RR-SG keeps one table for all robots"
                if name == "centralized"
                else "it has no per-robot split"
            ),
        )


class Team:
    """The environment and the robots of one run, and the coordinator's end of their messages."""

    def __init__(
        self,
        config: RunConfig,
        *,
        agents: str = "processes",
        address: str | None = None,
        restart: bool = False,
        workdir: str | Path | None = None,
        heartbeat: float = 0.1,
        timeout: float = 2.0,
        faults: dict[str, dict[str, Any]] | None = None,
        on_job: Callable[[Team, int], None] | None = None,
    ) -> None:
        if agents not in ("processes", "ray"):
            raise ConfigError(
                "agents", f"{agents!r} is not a team backend; choose processes or ray"
            )
        check_distributable(config)
        if agents == "ray":
            try:
                import ray  # noqa: F401  (checked before any folder is made)
            except ImportError:
                raise ConfigError(
                    "agents", "ray is not installed; pip install 'drrql[ray]'"
                ) from None
        self.config, self.agents, self.restart = config, agents, restart
        self.n = config.task.n_robots
        self.heartbeat, self.timeout = heartbeat, timeout
        self.faults = faults or {}
        self.on_job = on_job
        self._tmp = Path(tempfile.mkdtemp(prefix="drrql-team-"))
        self.workdir = Path(workdir) if workdir is not None else self._tmp
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.authkey = secrets.token_bytes(16)
        self.ray_address = address
        self.incarnation = {robot_name(k): 0 for k in range(self.n)}
        self.procs: dict[str, Any] = {}
        self.runs: dict[str, Any] = {}  # ray: each member's running main loop
        self.pids: dict[str, int] = {}
        self.addresses: dict[str, Any] = {}
        self.last_heard: dict[str, float] = {}
        self.replies: dict[tuple[str, str, int], Any] = {}  # (member, op, request) → data
        self.request = 0  # the last command's number (a job's number is its command's)
        self.batons: dict[int, Any] = {}
        self.job = 0
        self.epoch = -1
        self.committed_order: list[str] = []
        self.agreements: list[dict[str, Any]] = []
        self.committed_version = 0
        self.restarts: list[dict[str, Any]] = []
        self.detections: list[float] = []
        self.stats: dict[str, dict[str, Any]] = {}  # committed jobs' messages, by job kind
        self.rejected: dict[str, dict[str, int]] = {}
        self._moves = 0
        self._ray_started = False  # this team started Ray, and shuts it down when it closes
        if agents == "ray":
            import ray

            from ..sweep_workers import ray_scratch_dir

            if not ray.is_initialized():
                scratch = ray_scratch_dir(self.workdir)  # Ray's files beside the run's, not /tmp
                scratch.mkdir(parents=True, exist_ok=True)
                kwargs: dict[str, Any] = {"address": address} if address else {
                    "num_cpus": max(2, self.n + 1), "include_dashboard": False,
                    "log_to_driver": False, "_temp_dir": str(scratch),
                }  # fmt: skip
                ray.init(**kwargs)
                self._ray_started = True
            host = ray.util.get_node_ip_address()
            self.ep = Endpoint(COORDINATOR, (host, 0), self.authkey)
        else:
            self.ep = Endpoint(COORDINATOR, str(self._tmp / "coordinator.sock"), self.authkey)
        try:
            self._start()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ processes

    def _spec(self, name: str, index: int, restore: bool) -> dict[str, Any]:
        if self.agents == "ray":
            address: Any = "tcp"
        else:
            address = str(self._tmp / f"{name}-{self.incarnation.get(name, 0)}.sock")
        return {
            "index": index,
            "config": self.config.to_dict(),
            "address": address,
            "authkey": self.authkey,
            "coordinator": self.ep.address,
            "heartbeat": self.heartbeat,
            "checkpoint": str(self.checkpoint_of(name, self.committed_version)),
            "version": self.committed_version,
            "restore": restore,
            "snapshots": self.restart,
            "faults": self.faults.get(name),
            "incarnation": self.incarnation.get(name, 0),
            "parent": os.getpid() if self.agents == "processes" else None,
        }

    def checkpoint_of(self, name: str, version: int) -> Path:
        """A robot's own checkpoint file of committed version ``version``."""
        return self.workdir / f"{name}.{version}.npz"

    def _launch(
        self, name: str, target: Callable[[dict[str, Any]], None], spec: dict[str, Any]
    ) -> None:
        if self.agents == "ray":
            actor = _ray_actor().options(num_cpus=0).remote()
            self.runs[name] = actor.run.remote(target, spec)
            self.procs[name] = actor
        else:
            import multiprocessing as mp

            proc = mp.get_context("spawn").Process(
                target=target, args=(spec,), daemon=True, name=name
            )
            proc.start()
            self.procs[name] = proc
        self.last_heard[name] = time.monotonic() + STARTUP_SECONDS

    def _start(self) -> None:
        self._launch(WORLD, world_main, self._spec(WORLD, -1, False))
        for k in range(self.n):
            self._launch(robot_name(k), robot_main, self._spec(robot_name(k), k, False))
        names = [WORLD, *(robot_name(k) for k in range(self.n))]
        hellos = self._wait_replies(names, "hello", startup=True)
        for name, (address, pid) in hellos.items():
            self.addresses[name] = address
            self.pids[name] = pid
            self.last_heard[name] = time.monotonic()
        self.ep.directory.update(self.addresses)
        self._directory(names, ())
        self._agree()

    def _directory(self, targets: list[str], replaced: tuple[str, ...]) -> None:
        addresses = {**self.addresses, COORDINATOR: self.ep.address}
        request = self._command(
            targets, "directory", {"addresses": addresses, "replaced": replaced}
        )
        self._wait_replies(targets, "directory", request)

    def _agree(self) -> None:
        self.epoch += 1
        members = [(robot_name(k), self.incarnation[robot_name(k)]) for k in range(self.n)]
        request = self._command(self.robot_names, "agree", (self.epoch, members))
        # every robot answers once it has the commit (so none starts a job without the order)
        views = self._wait_replies(self.robot_names, "agreed", request)
        orders = {(epoch, tuple(order)) for epoch, order in views.values()}
        if len(orders) != 1 or next(iter(orders))[0] != self.epoch:
            raise DistributedError(f"the robots committed different orders: {views}")
        self.committed_order = list(next(iter(orders))[1])
        if self.committed_order != self.robot_names:
            raise DistributedError(
                f"agreed order {self.committed_order} is not the hose order {self.robot_names}: "
                "the D-RR-QL kernels key states by hose position"
            )
        self.agreements.append(
            {
                "epoch": self.epoch,
                "order": list(self.committed_order),
                "members": [list(m) for m in members],
            }
        )

    @property
    def robot_names(self) -> list[str]:
        return [robot_name(k) for k in range(self.n)]

    # ------------------------------------------------------------------ messages

    def _command(self, targets: list[str], op: str, args: Any, request: int | None = None) -> int:
        """Send command ``op`` to the targets; returns its number (their replies carry it)."""
        if request is None:
            self.request += 1
            request = self.request
        for name in targets:
            self.ep.send(name, self.ep.make("command", request, 0, 0, (op, args)))
        return request

    def _poll(self) -> None:
        """Take the messages waiting (at most POLL_SECONDS) and check every member's liveness."""
        msg = self.ep.recv(timeout=POLL_SECONDS)
        while msg is not None:
            self._take(msg)
            msg = self.ep.recv(timeout=0)
        self._check()

    def _take(self, msg: Msg) -> None:
        self.last_heard[msg.src] = max(self.last_heard.get(msg.src, 0.0), time.monotonic())
        if msg.kind == "reply":
            op, data = msg.body
            self.replies[(msg.src, op, msg.job)] = data
        elif msg.kind == "turn" and msg.job == self.job:
            self.batons[msg.job] = msg.body

    def _check(self) -> None:
        now = time.monotonic()
        for name, proc in self.procs.items():
            exited = self._exited(name, proc)
            silent = now - self.last_heard.get(name, now)
            if exited is not None or silent > self.timeout:
                reason = exited or "no heartbeat"
                self.detections.append(max(0.0, silent))
                raise _MemberLostError(name, reason, max(0.0, silent))

    def status(self) -> dict[str, Any]:
        """Every member's own account of where it stands (job, mode, episode, step, the
        messages it holds), asked with a short wait."""
        names = [WORLD, *self.robot_names]
        request = self._command(names, "status", None)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and any(
            (name, "status", request) not in self.replies for name in names
        ):
            msg = self.ep.recv(timeout=POLL_SECONDS)
            if msg is not None:
                self._take(msg)
        return {name: self.replies.pop((name, "status", request), None) for name in names}

    def _exited(self, name: str, proc: Any) -> str | None:
        """Why a member's process is known to have ended, or None."""
        if self.agents == "processes":
            return None if proc.exitcode is None else f"exited with code {proc.exitcode}"
        import ray

        done, _ = ray.wait([self.runs[name]], timeout=0)
        if not done:
            return None
        try:
            ray.get(done[0])
        except Exception as err:  # the actor's error, whatever it was
            return f"its actor ended: {type(err).__name__}: {str(err)[-300:]}"
        return "its actor ended"

    def _wait_replies(
        self, targets: list[str], op: str, request: int = HELLO, startup: bool = False
    ) -> dict[str, Any]:
        """The targets' replies to command ``request`` (their hellos by default)."""
        deadline = time.monotonic() + (
            300.0 if startup else float(os.environ.get("DRRQL_WAIT", 600.0))
        )
        while any((name, op, request) not in self.replies for name in targets):
            try:
                self._poll()
            except _MemberLostError as failure:
                if startup and failure.name in targets:
                    raise DistributedError(
                        f"{failure.name} did not start ({failure.reason})"
                    ) from None
                if startup:
                    raise DistributedError(
                        f"{failure.name} was lost ({failure.reason}) while "
                        f"{', '.join(targets)} started"
                    ) from None
                raise
            if time.monotonic() > deadline:
                missing = [name for name in targets if (name, op, request) not in self.replies]
                raise DistributedError(
                    f"no {op!r} reply from {', '.join(missing)}; the members stand at "
                    f"{self.status()}"
                )
        return {name: self.replies.pop((name, op, request)) for name in targets}

    # ------------------------------------------------------------------ jobs

    def run_job(self, op: str, args: dict[str, Any], baton: Any) -> tuple[Any, Any]:
        """Run one job (``train`` or ``evaluate``) to its end, replacing failed robots when
        restarting; returns (the random stream's baton after it, the environment's reply)."""
        while True:
            everyone = [WORLD, *self.robot_names]
            try:
                start = self._gather_counts()
                self.request += 1
                self.job = job = self.request
                self._command(everyone, op, {**args, "job": job}, request=job)
                first = args.get("first", 0)
                self.ep.send(self.robot_names[0], self.ep.make("turn", job, first, 0, baton))
                if self.on_job is not None:
                    self.on_job(self, job)
                end = "done" if op == "train" else "evaluated"
                result = self._wait_replies([WORLD], end, job)[WORLD]
                self._wait_replies(self.robot_names, "done", job)
                while job not in self.batons:
                    self._poll()
                now = self._gather_counts()
                if op == "train" and self.restart:
                    self._snapshot()  # committed: no message may follow, or a loss would
                    # roll back to the state after this batch and train it again
            except _MemberLostError as failure:
                self._recover(failure)
                continue
            self._record(op, args, result, start, now)
            return self.batons.pop(job), result

    def _record(
        self, op: str, args: dict[str, Any], result: Any, start: Counts, now: Counts
    ) -> None:
        """Add a committed job's messages (``now`` less ``start``) to its kind's statistics."""
        from ..learners.base import LOCAL_MOVES

        if op == "train":
            key, units = "training", int(result[LOCAL_MOVES]) - self._moves
            self._moves = int(result[LOCAL_MOVES])
            episodes = args["last"] - args["first"]
        else:
            key, units, episodes = f"{args['policy']}_evaluation", int(result[2]), 1
        stats = self.stats.setdefault(
            key, {"jobs": 0, "units": 0, "episodes": 0, "counts": Counts()}
        )
        stats["jobs"] += 1
        stats["units"] += units
        stats["episodes"] += episodes
        for kind in now.messages:
            stats["counts"].add(kind, 0, now.messages[kind] - start.messages[kind])
            stats["counts"].bytes[kind] += now.bytes[kind] - start.bytes[kind]

    def _snapshot(self) -> None:
        """Every member keeps its state as the next committed version (robots: in their own
        checkpoint file too); the version is committed once all have replied."""
        version = self.committed_version + 1
        self.request += 1
        for name in self.robot_names:
            path = str(self.checkpoint_of(name, version))
            self._command([name], "snapshot", (version, path), request=self.request)
        self._command([WORLD], "snapshot", (version, None), request=self.request)
        self._wait_replies([WORLD, *self.robot_names], "snapshot", self.request)
        old, self.committed_version = self.committed_version, version
        for name in self.robot_names:
            self.checkpoint_of(name, old - 1).unlink(missing_ok=True)

    def _recover(self, failure: _MemberLostError) -> None:
        if failure.name == WORLD:
            self.close()
            raise DistributedError(f"the environment process failed ({failure.reason})")
        if not self.restart:
            self.close()
            raise RobotFailedError(
                failure.name, failure.reason, failure.silent, self._moves, failure.detected_at
            )
        self._kill(failure.name)
        name = failure.name
        self.incarnation[name] += 1
        index = self.robot_names.index(name)
        restore = self.checkpoint_of(name, self.committed_version).exists()
        self.replies = {k: v for k, v in self.replies.items() if k[0] != name}
        survivors = [WORLD, *(r for r in self.robot_names if r != name)]
        rollback = self._command(survivors, "rollback", self.committed_version)
        spec = self._spec(name, index, restore)
        self._launch(name, robot_main, spec)
        address, pid = self._wait_replies([name], "hello", startup=True)[name]
        self.addresses[name], self.pids[name] = address, pid
        self.last_heard[name] = time.monotonic()
        self.ep.forget(name)
        self.ep.directory[name] = address
        self._wait_replies(survivors, "rollback", rollback)
        self._directory([WORLD, *self.robot_names], (name,))
        self._agree()
        self.restarts.append(
            {
                "robot": name,
                "reason": failure.reason,
                "silent_seconds": round(failure.silent, 3),
                "committed_version": self.committed_version,
                "epoch": self.epoch,
            }
        )

    def _kill(self, name: str) -> None:
        proc = self.procs.pop(name, None)
        if self.agents == "ray" and proc is not None:
            import ray

            ray.kill(proc)
        pid = self.pids.get(name)
        if pid is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        if self.agents == "processes" and proc is not None:
            proc.join(timeout=5)

    # ------------------------------------------------------------------ counts

    def _gather_counts(self) -> Counts:
        """Messages sent so far by every member (not counting the counting itself)."""
        total = Counts()
        total.merge(self.ep.counts)
        request = self._command([WORLD, *self.robot_names], "counts", None)
        replies = self._wait_replies([WORLD, *self.robot_names], "counts", request)
        for name, (counts, rejected) in replies.items():
            total.merge(counts)
            self.rejected[name] = rejected
        for kind in CONTROL_KINDS:  # commands, replies: the counting's own are left out
            total.messages.pop(kind, None)
            total.bytes.pop(kind, None)
        return total

    def set_logging(self, members: list[str], on: bool) -> list[tuple[Any, ...]]:
        """Start (``on``) or stop logging every message the members and the coordinator send;
        returns what was logged until now."""

        def ask() -> dict[str, Any]:
            return self._wait_replies(members, "log", self._command(members, "log", on))

        logged = [row for rows in self.robust(ask).values() for row in rows or ()]
        logged += self.ep.log or []
        self.ep.log = [] if on else None
        return logged

    def rejected_total(self) -> dict[str, int]:
        """Messages rejected by the receivers' gates so far, by reason."""
        self.robust(self._gather_counts)
        out: dict[str, int] = {}
        for reasons in self.rejected.values():
            for reason, count in reasons.items():
                out[reason] = out.get(reason, 0) + count
        return out

    # ------------------------------------------------------------------ state

    def robust(self, action: Callable[[], Any]) -> Any:
        """Run a coordinator operation to its end, replacing failed robots when restarting
        (else :class:`RobotFailedError`)."""
        while True:
            try:
                return action()
            except _MemberLostError as failure:
                self._recover(failure)

    def gather(self) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
        """Every robot's own arrays and the environment's record."""

        def ask() -> dict[str, Any]:
            request = self._command([WORLD, *self.robot_names], "state", None)
            return self._wait_replies([WORLD, *self.robot_names], "state", request)

        replies = self.robust(ask)
        return {r: replies[r] for r in self.robot_names}, replies[WORLD]

    def load(self, arrays: dict[str, np.ndarray]) -> None:
        """Give every robot its own part of a learner's arrays (and the environment its record)."""
        self.robust(lambda: self._load(arrays))

    def _load(self, arrays: dict[str, np.ndarray]) -> None:
        self.request += 1
        for k, name in enumerate(self.robot_names):
            self._command([name], "load", own_arrays(arrays, k), request=self.request)
        record = {"tip_seen": arrays["tip_seen"], "counters": arrays["counters"]}
        self._command([WORLD], "load", record, request=self.request)
        self._wait_replies([WORLD, *self.robot_names], "load", self.request)
        from ..learners.base import LOCAL_MOVES

        self._moves = int(arrays["counters"][LOCAL_MOVES])
        if self.restart:
            self._snapshot()

    def close(self) -> None:
        """Stop every process and remove the team's files."""
        for name in list(self.procs):
            with contextlib.suppress(OSError, KeyError, EOFError):
                self.ep.send(name, self.ep.make("command", self.job, 0, 0, ("stop", None)))
        deadline = time.monotonic() + 3.0
        for name, proc in list(self.procs.items()):
            if self.agents == "processes":
                proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if self.agents == "ray" or proc.exitcode is None:
                self._kill(name)
        self.procs.clear()
        self.ep.close()
        if self._ray_started:
            import ray

            ray.shutdown()
            self._ray_started = False
        shutil.rmtree(self._tmp, ignore_errors=True)


def _ray_actor() -> Any:
    import ray

    @ray.remote
    class Member:
        """A Ray actor that runs one member's main loop."""

        def run(self, target: Callable[[dict[str, Any]], None], spec: dict[str, Any]) -> None:
            target(spec)

    return Member


class DistributedLearner(TrainingRecord):
    """A learner whose robots are a :class:`Team`'s processes (see the module docstring); the
    record's counters are the team's, gathered after each job."""

    POLICIES: tuple[str, ...] = ("round_robin", "composed")

    def __init__(self, team: Team) -> None:
        from ..protocol import make_learner

        self.team = team
        self.template = make_learner(team.config).state_arrays()
        self.counters = np.asarray(self.template["counters"]).copy()
        self._state: tuple[Any, Any] | None = None

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        baton, counters = self.team.run_job(
            "train",
            {"first": first_episode, "last": last_episode},
            baton_of(rng.bit_generator.state),
        )
        rng.bit_generator.state = state_of(baton)
        self.counters = np.asarray(counters)
        self._state = None

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        if policy not in self.POLICIES:
            raise ValueError(f"policy: {policy!r} is not allowed; choose round_robin or composed")
        baton, (ret, outcome, length, _) = self.team.run_job(
            "evaluate",
            {"policy": policy, "max_cycles": max_cycles},
            baton_of(rng.bit_generator.state),
        )
        rng.bit_generator.state = state_of(baton)
        return ret, outcome, length

    def _gathered(self) -> tuple[Any, Any]:
        if self._state is None:
            self._state = self.team.gather()
        return self._state

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The team's arrays in the inline learner's layout (collected for saving only)."""
        robots, world = self._gathered()
        out = dict(self.template)
        for part in robots.values():
            out.update(part["arrays"])
        out["tip_seen"] = world["tip_seen"]
        out["counters"] = world["counters"]
        return out

    def load_state_arrays(self, arrays: Mapping[str, Any]) -> None:
        arrays = {k: np.asarray(v) for k, v in arrays.items()}
        self.team.load(arrays)
        self.counters = np.asarray(arrays["counters"]).copy()
        self._state = None

    def foreign_rows(self) -> int:
        """Rows of other robots held by the robot processes (0: each holds only its own)."""
        robots, _ = self._gathered()
        return int(sum(part["foreign"] for part in robots.values()))

    def visited_states(self) -> int:
        robots, _ = self._gathered()
        return int(
            sum(len(part["arrays"][f"owner{k}.keys"]) for k, part in enumerate(robots.values()))
        )

    def nbytes(self) -> int:
        return int(sum(np.asarray(a).nbytes for a in self.state_arrays().values()))

    def checkpoint_meta(self) -> dict[str, Any]:
        """What a checkpoint keeps beyond the arrays: the committed jobs' message statistics and
        the restarts, so that a resumed run's ``messages`` count the whole run."""
        stats = {
            key: {**{k: v for k, v in s.items() if k != "counts"}, "counts": s["counts"].as_dict()}
            for key, s in self.team.stats.items()
        }
        return {"stats": stats, "restarts": self.team.restarts}

    def restore_checkpoint_meta(self, meta: Mapping[str, Any]) -> None:
        """Continue the statistics :meth:`checkpoint_meta` saved."""
        for key, s in meta["stats"].items():
            counts = Counts()
            counts.messages.update(s["counts"]["messages"])
            counts.bytes.update(s["counts"]["bytes"])
            self.team.stats[key] = {
                **{k: v for k, v in s.items() if k != "counts"},
                "counts": counts,
            }
        self.team.restarts = list(meta["restarts"])

    def messages(self) -> dict[str, Any]:
        """The manifest's ``messages`` object (see :func:`drrql.distributed.summary`)."""
        from .summary import messages_summary

        return messages_summary(self.team, self.local_moves)

    def agreement(self) -> dict[str, Any]:
        """The manifest's ``agreement`` object: the protocol and every round's order."""
        return {
            "protocol": PROTOCOL_NAME,
            "rounds": self.team.agreements,
        }
