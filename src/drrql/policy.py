"""A trained run's greedy policy, loaded from its run folder and played in the environments.

:func:`load_policy` reads a run folder (checked against its manifest first), rebuilds the
learner from the manifest's config and ``tables.npz``, and returns a :class:`Policy`:

* ``policy.act(observation, agent)`` — the greedy action (an int in 0 … 4) of ``agent``
  (``"robot_k"`` or the robot's index) for an observation of :mod:`drrql.envs.hose_v0` in any
  of its forms (``"dict"``, ``"box"``, ``"masked"``). A robot's state is the offsets, which every
  observation holds, so the policy needs nothing else;
* ``policy.rollout(env)`` — one greedy episode in an environment of the run's task, returned as
  a :class:`Rollout` (positions after every move, actions, rewards, the outcome and the
  discounted return); ``policy.make_env()`` builds that environment.

The D-RR-QL family (``drrql-msav``, ``drrql``, ``drrql-comm``, ``centralized``) plays the
round-robin game, :func:`drrql.envs.hose_v0.env`: ``act`` is the compiled kernel's own greedy
choice (``learners.round_robin.kernel.greedy_action``: the largest Q_i over the actions that no
veto module forbids, ties to the lowest index), so a rollout on a deterministic task repeats the
run's ``round_robin`` evaluation move for move. ``drrql-plus`` plays it with its own greedy
choice (``learners.plus.greedy.greedy_plus``: the largest Q^e over its safe actions, ties to the
lowest; at a node without a row, the moves its vetoes prove safe valued by where they lead). Its
exploring rule remembers the episode; its greedy policy does not. The joint-action baselines
``team-ql``, ``distributed-ql`` and ``hysteretic-ql`` play the joint game,
:func:`~drrql.envs.hose_v0.parallel_env`, with their evaluation's greedy joint action (``act``
gives the agent's part of it). ``coordinated-rl`` (variable elimination) and GEDS runs are
refused by name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import RunConfig
from .constants import N_ACTIONS
from .task import HoseTask

#: The learners :func:`load_policy` plays, by the game they play.
ROUND_ROBIN_LEARNERS = ("drrql-msav", "drrql", "drrql-comm", "centralized", "drrql-plus")
JOINT_LEARNERS = ("team-ql", "distributed-ql", "hysteretic-ql")


class PolicyError(ValueError):
    """A run folder whose policy cannot be loaded or played, or an environment it cannot play."""


@dataclass
class Rollout:
    """One greedy episode: what :meth:`Policy.rollout` returns."""

    positions: list[np.ndarray] = field(default_factory=list)  # (N, 2) at the start, then per move
    actions: list[Any] = field(default_factory=list)  # per move: an int (AEC) or a joint vector
    executed: list[Any] = field(default_factory=list)  # the same after slip (what moved)
    movers: list[int] = field(default_factory=list)  # AEC: the robot of each move
    rewards: list[float] = field(default_factory=list)  # the global reward of each move
    outcome: str = "ok"  # "goal", a violation, or "ok" when truncated
    ret: float = 0.0  # discounted return on the local clock (as evaluations.csv records it)
    violations: tuple[str, ...] = ()  # the last move's violated classes

    @property
    def length(self) -> int:
        """Moves made: local moves (AEC) or joint steps (parallel)."""
        return len(self.rewards)


def _vertices_from(observation: Any, task: HoseTask) -> np.ndarray:
    """The hose vertices (source, robot 1 … N) an observation implies, from its offsets."""
    n = task.n_robots
    if isinstance(observation, dict):
        if "offsets" in observation:
            offsets = np.asarray(observation["offsets"])
        elif "observation" in observation:
            offsets = np.asarray(observation["observation"])[: 2 * n]
        else:
            raise PolicyError(
                "observation: a dict without 'offsets' or 'observation' (not a hose_v0 observation)"
            )
    else:
        offsets = np.asarray(observation).reshape(-1)[: 2 * n]
    if offsets.size != 2 * n:
        raise PolicyError(
            f"observation: {offsets.size} offset values, expected {2 * n} (N = {n} robots)"
        )
    rounded = np.rint(offsets.astype(np.float64))
    if not np.array_equal(rounded, offsets.astype(np.float64)):
        raise PolicyError("observation: the offsets are not whole cells")
    offsets = rounded.astype(np.int64).reshape(n, 2)
    source = np.asarray(task.source, dtype=np.int64)
    return np.vstack([source, source + np.cumsum(offsets, axis=0)])


class Policy:
    """The greedy policy of one run (see the module docstring)."""

    def __init__(self, run_dir: Path, manifest: dict[str, Any], config: RunConfig, learner: Any):
        self.run_dir = run_dir
        self.manifest = manifest
        self.config = config
        self.learner = learner
        self.task: HoseTask = config.task
        self.learner_name: str = config.learner.learner
        #: ``"round_robin"`` (plays :func:`hose_v0.env`) or ``"joint"`` (:func:`parallel_env`).
        self.game = "round_robin" if self.learner_name in ROUND_ROBIN_LEARNERS else "joint"
        self.agents = [f"robot_{k}" for k in range(1, self.task.n_robots + 1)]
        self._rng = np.random.default_rng(0)  # ties are broken to the lowest: never drawn from
        self._scratch = np.empty((self.task.n_robots + 1, 2), dtype=np.int64)
        self._values = np.zeros(N_ACTIONS)  # drrql-plus's greedy values at a node

    def __repr__(self) -> str:
        return f"Policy({self.learner_name}, seed {self.manifest.get('seed')}, {self.run_dir})"

    def robot_index(self, agent: Any) -> int:
        """The robot index (0-based) of ``"robot_k"`` or of an index."""
        if isinstance(agent, str):
            if agent in self.agents:
                return self.agents.index(agent)
            raise PolicyError(f"agent: {agent!r} is not one of {', '.join(self.agents)}")
        return self.task.check_robot(agent)

    def act(self, observation: Any, agent: Any) -> int:
        """The greedy action (0 … 4) of ``agent`` for a hose_v0 observation."""
        robot = self.robot_index(agent)
        verts = _vertices_from(observation, self.task)
        if self.game == "round_robin":
            return self._act_round_robin(verts, robot)
        return int(self.joint_action(verts)[robot])

    def _act_round_robin(self, verts: np.ndarray, robot: int) -> int:
        from . import rules
        from .learners.round_robin.kernel import greedy_action

        task, a = self.task, self.learner.arrays()
        code = rules.encode_state(verts, task.layout, task.disc_index)
        if self.learner_name == "drrql-plus":
            from .learners.plus.greedy import greedy_plus

            return int(
                greedy_plus(
                    a, self.learner.params, verts, code, robot, task.layout, task.disc_index,
                    self._scratch, self._values, self._rng,
                )
            )  # fmt: skip
        return int(
            greedy_action(
                a, self.learner.params, verts, code, robot, task.layout, task.disc_index,
                self._scratch, self._rng,
            )
        )  # fmt: skip

    def joint_action(self, verts: np.ndarray) -> np.ndarray:
        """The joint learner's greedy joint action at hose vertices ``verts`` (N actions)."""
        n = self.task.n_robots
        positions = verts[1:]
        if self.learner_name == "team-ql":
            q = self.learner.q_values(positions)
            joint = int(np.argmax(q))  # the first maximum: ties to the lowest, as evaluated
            return np.array([(joint // N_ACTIONS**i) % N_ACTIONS for i in range(n)])
        code = self.task.encode(positions)
        pi = self.learner.policy(positions) if self.learner_name == "distributed-ql" else None
        out = np.zeros(n, dtype=np.int64)
        for i in range(n):
            if self.learner.table.row(i, code) < 0:
                continue  # an unvisited state: action 0, as the evaluation kernel does
            if pi is not None and pi[i] >= 0:
                out[i] = pi[i]
            else:
                out[i] = int(np.argmax(self.learner.q_values(i, positions)))
        return out

    def make_env(self, **kwargs: Any) -> Any:
        """The environment of this run's task and game (keyword arguments: ``render_mode``,
        ``observation``)."""
        from .envs import hose_v0

        make = hose_v0.env if self.game == "round_robin" else hose_v0.parallel_env
        return make(task=self.task, **kwargs)

    def _check_env(self, env: Any) -> Any:
        from .envs.hose_v0 import HoseAECEnv, HoseParallelEnv

        base = getattr(env, "unwrapped", env)
        wanted = HoseAECEnv if self.game == "round_robin" else HoseParallelEnv
        if not isinstance(base, wanted):
            maker = "hose_v0.env()" if self.game == "round_robin" else "hose_v0.parallel_env()"
            raise PolicyError(
                f"env: {type(base).__name__} is not the game {self.learner_name} plays; "
                f"use {maker} (or policy.make_env())"
            )
        if base.task.replace(max_cycles=self.task.max_cycles) != self.task:  # any cap will do
            ours, theirs = self.task, base.task
            differ = [
                name
                for name in ours.__dataclass_fields__
                if not name.startswith("_")
                and name != "max_cycles"
                and getattr(ours, name) != getattr(theirs, name)
            ]
            raise PolicyError(
                f"env: its task differs from the run's in {', '.join(differ)}; "
                "use policy.make_env() or pass task=policy.task"
            )
        return base

    def rollout(
        self, env: Any = None, *, seed: int | None = None, max_cycles: int | None = None
    ) -> Rollout:
        """Play one greedy episode in ``env`` (default: :meth:`make_env`), from ``reset(seed)``;
        ``max_cycles`` caps it (cycles, or joint steps; default: the env's own cap). The run's
        evaluations used ``policy.config.learner.eval_cycles``."""
        if env is None:
            env = self.make_env()
        if max_cycles is not None:
            getattr(env, "unwrapped", env).max_cycles = max_cycles
        base = self._check_env(env)
        gamma = self.config.learner.gamma
        out = Rollout()
        if self.game == "round_robin":
            env.reset(seed=seed)
            out.positions.append(base.positions)
            discount = 1.0
            for agent in env.agent_iter():
                obs, _, terminated, truncated, _ = env.last()
                if terminated or truncated:
                    env.step(None)
                    continue
                action = self.act(obs, agent)
                env.step(action)
                info: dict[str, Any] = base.infos.get(agent) or {}
                reward = float(base.rewards.get(agent, 0.0))
                out.actions.append(action)
                out.executed.append(int(info.get("executed_action", action)))
                out.movers.append(self.robot_index(agent))
                out.rewards.append(reward)
                out.positions.append(base.positions)
                out.ret += discount * reward
                discount *= gamma
                out.outcome = str(info.get("outcome", "ok"))
                out.violations = _named(info)
            return out
        observations, _ = env.reset(seed=seed)
        out.positions.append(base.positions)
        step_discount = gamma**self.task.n_robots
        discount = 1.0
        while env.agents:
            joint = self.joint_action(_vertices_from(observations[env.agents[0]], self.task))
            actions = {agent: int(joint[self.robot_index(agent)]) for agent in env.agents}
            observations, rewards, _, _, infos = env.step(actions)
            reward = float(next(iter(rewards.values()), 0.0))
            info = next(iter(infos.values()), {})
            out.actions.append(joint)
            out.executed.append(
                [
                    int(infos.get(a, {}).get("executed_action", joint[k]))
                    for k, a in enumerate(self.agents)
                ]
            )
            out.rewards.append(reward)
            out.positions.append(base.positions)
            out.ret += discount * reward
            discount *= step_discount
            out.outcome = str(info.get("outcome", "ok"))
            out.violations = _named(info)
        return out


def _named(info: dict[str, Any]) -> tuple[str, ...]:
    from .constants import VIOLATION_NAMES

    flags = info.get("violations")
    if flags is None:
        return ()
    return tuple(name for name, hit in zip(VIOLATION_NAMES, flags, strict=False) if hit)


def load_policy(run_dir: str | Path) -> Policy:
    """The greedy policy of a finished run folder (``drrql train --out`` or an experiment's
    ``runs/<run_id>``); see the module docstring. Raises
    :class:`drrql.results.RunIntegrityError` for a damaged run folder and :class:`PolicyError`
    for a learner or a task model it cannot play."""
    from .npzio import load_npz
    from .protocol import make_learner
    from .results import verify_run

    run_dir = Path(run_dir)
    if not (run_dir / "manifest.json").is_file():
        raise PolicyError(f"run_dir: {run_dir} is not a run folder (no manifest.json)")
    manifest = verify_run(run_dir)
    if manifest.get("task_model") == "geds":
        raise PolicyError(f"run_dir: {run_dir} is a GEDS run; load_policy plays grid runs only")
    config = RunConfig.from_dict(manifest["config"])
    name = config.learner.learner
    if name not in ROUND_ROBIN_LEARNERS + JOINT_LEARNERS:
        raise PolicyError(
            f"learner: {name!r} cannot be loaded as a policy yet; loadable: "
            + ", ".join(ROUND_ROBIN_LEARNERS + JOINT_LEARNERS)
        )
    learner = make_learner(config)
    learner.load_state_arrays(load_npz(run_dir / "tables.npz"))
    return Policy(run_dir, manifest, config, learner)


__all__ = ["Policy", "PolicyError", "Rollout", "load_policy"]
