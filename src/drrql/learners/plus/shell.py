"""The Python shell of drrql-plus: :class:`PlusLearner` over :mod:`.kernel`.

Evaluation follows the D-RR-QL family's kernels: the round-robin greedy policy is the argmax of
Q^e over the safe actions (ties to the lowest), and the composed joint policy is Eq. 15 with the
robot's one-move model, or, once a robot has seen its action slip and the goal, its joint
planner (:mod:`.joint_plan`); at a node a robot has no row for, the actions its vetoes prove
safe are valued by where their displacement leads (:mod:`.greedy`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...constants import N_ACTIONS
from ...errors import MemoryBudgetError
from ...explore import EPSILON_GREEDY, SOFTMAX
from ...tables import SparseTable
from ...vetoes import check_key_layout, key_layout, new_vetoes
from ..base import TrainingRecord
from ..round_robin.compose import message_buffers
from .arrays import row_headroom
from .greedy import evaluate_composed_plus, evaluate_round_robin_plus
from .joint_plan import EXPANSION_BYTES, MAX_PLAN_ROBOTS, JointPlan, joint_plan
from .kernel import (
    DIRECTED,
    EDGES_PER_MOVE,
    PLAN_DYNA,
    PLAN_NONE,
    PLAN_PRIORITIZED,
    REPLICATED,
    UNKNOWN,
    PlusArrays,
    PlusParams,
    new_buffers,
    train_episodes,
)

PLAN_CODES = {"none": PLAN_NONE, "dyna": PLAN_DYNA, "prioritized": PLAN_PRIORITIZED}


def make_plus_params(task: Any, cfg: Any) -> PlusParams:
    """Kernel parameters from a HoseTask and a LearnerConfig."""
    confidence = cfg.noise_proof_vetoes and not cfg.veto_executed
    exploration = (
        DIRECTED
        if cfg.directed
        else {"softmax": SOFTMAX, "epsilon": EPSILON_GREEDY}[cfg.exploration]
    )
    temp0, temp_min = (
        (cfg.tau0, cfg.tau_min) if cfg.exploration == "softmax" else (cfg.epsilon0, cfg.epsilon_min)
    )
    return PlusParams(
        variant=REPLICATED,
        vetoes=cfg.uses_vetoes,
        gamma=cfg.gamma,
        plan_gamma=cfg.plan_gamma,
        fear_slips=cfg.fear_slips,
        imagine=cfg.imagine,
        imagine_depth=cfg.imagine_depth,
        plan=PLAN_CODES[cfg.plan],
        budget=cfg.plan_budget,
        threshold=cfg.plan_threshold,
        optimism=cfg.optimism,
        caution=cfg.caution,
        optimism_after_goal=cfg.optimism_after_goal,
        on_policy_noise=cfg.on_policy_noise,
        infer_safe=cfg.infer_safe,
        greedy_unseen=cfg.greedy_unseen,
        simultaneous_safe=cfg.simultaneous_safe,
        sensed_flags=cfg.sensed_flags,
        joint_gamma=cfg.joint_gamma,
        joint_trials=cfg.joint_trials if task.n_robots <= MAX_PLAN_ROBOTS else 0,
        exploration=exploration,
        temp0=temp0,
        temp_min=temp_min,
        n_episodes=cfg.episodes,
        # blamed on the executed action, a failure is proof, noise or not; blamed on the command,
        # it is evidence, weighed by the confidence rule once noise is seen
        veto_threshold=cfg.veto_confidence if confidence else cfg.veto_threshold,
        veto_z=cfg.veto_z if confidence else 0.0,
        veto_executed=cfg.veto_executed,
        lowest_ties=cfg.tie_break == "lowest",
    )


class PlusLearner(TrainingRecord):
    """drrql-plus: per-robot tables of nodes (state, turn) with two value heads and the executed
    model, predecessor edges, a priority queue, tip counts, an actuator-slip estimate and
    noise-proof vetoes (see :mod:`.kernel`)."""

    POLICIES: tuple[str, ...] = ("round_robin", "composed")
    FORMAT_VERSION = 1
    #: Per-robot arrays outside the table (row-independent), saved under ``robot{i}.``.
    ROBOT_ARRAYS = (
        "edge_row", "edge_next", "edge_count", "heap_size", "tip_count", "tip_head", "goal_cell",
        "slips", "own_exec", "team_fails", "team_tries", "veto_noisy",
    )  # fmt: skip

    def __init__(self, task: Any, cfg: Any, rows: int = 4096) -> None:
        self.task, self.cfg = task, cfg
        self.params = make_plus_params(task, cfg)
        n = task.n_robots
        self.table = SparseTable(
            n,
            {
                "q": ((N_ACTIONS,), "float64", 0.0),
                "qx": ((N_ACTIONS,), "float64", 0.0),
                "nxt": ((N_ACTIONS,), "int32", UNKNOWN),
                "rew": ((N_ACTIONS,), "float32", 0.0),
                "code": ((), "int64", -1),
                "turn": ((), "int8", 0),
                "flags": ((), "int8", 0),
                "tip": ((), "int32", 0),
                "tip_next": ((), "int32", -1),
                "safe": ((), "int8", 0),
                "proven": ((), "int8", 0),
                "taken": ((), "int8", 0),
                "real": ((), "int8", 0),
                "pred_head": ((), "int32", -1),
                "heap_row": ((), "int32", -1),
                "heap_pri": ((), "float64", 0.0),
                "heap_pos": ((), "int32", -1),
            },
            rows=rows,
        )
        self.edge_row = np.full((n, rows), -1, dtype=np.int32)
        self.edge_next = np.full((n, rows), -1, dtype=np.int32)
        self.edge_count = np.zeros(n, dtype=np.int64)
        self.heap_size = np.zeros(n, dtype=np.int64)
        cells = (2 * task.half_width + 1) * (2 * task.half_height + 1)
        self.tip_count = np.zeros((n, cells), dtype=np.int32)
        self.tip_head = np.full((n, cells), -1, dtype=np.int32)
        self.goal_cell = np.full(n, -1, dtype=np.int64)
        self.slips = np.zeros((n, 2), dtype=np.int64)
        self.own_exec = np.zeros((n, N_ACTIONS, N_ACTIONS), dtype=np.int64)
        self.vetoes = new_vetoes(task)
        self.team_fails = np.zeros((n, *self.vetoes.fails.shape), dtype=np.int32)
        self.team_tries = np.zeros((n, *self.vetoes.fails.shape), dtype=np.int32)
        self.veto_noisy = np.zeros(n, dtype=np.bool_)
        self.scratch = np.empty((2, *task.start_vertices.shape), dtype=task.start_vertices.dtype)
        self._new_record(task)
        self._plan: JointPlan | None = None  # the joint planner (see joint_plan)

    def arrays(self) -> PlusArrays:
        """The kernels' view of every array (fetch again after the tables grew)."""
        t, v = self.table, self.vetoes
        return PlusArrays.of(
            t.keys, t.rowmap, t.size, t["q"], t["qx"], t["nxt"], t["rew"], t["code"], t["turn"],
            t["flags"],
            t["tip"], t["tip_next"], t["safe"], t["proven"], t["taken"], t["real"], t["pred_head"], self.edge_row,
            self.edge_next,
            self.edge_count, t["heap_row"], t["heap_pri"], self.heap_size, t["heap_pos"],
            self.tip_count, self.tip_head, self.goal_cell, self.slips, self.own_exec,
            self.team_fails, self.team_tries, v.fails, v.tries, v.base, self.veto_noisy,
            self.tip_seen, self.counters, self.task.disc, self.task.disc_index,
            self.scratch,
        )  # fmt: skip

    def _reserve_edges(self, headroom: int) -> None:
        need = int(self.edge_count.max()) + headroom
        if need <= self.edge_row.shape[1]:
            return
        size = max(need, 2 * self.edge_row.shape[1])
        for name in ("edge_row", "edge_next"):
            old = getattr(self, name)
            grown = np.full((old.shape[0], size), -1, dtype=old.dtype)
            grown[:, : old.shape[1]] = old
            setattr(self, name, grown)

    def reserve(self, headroom: int, episode: int) -> None:
        """Make room for ``headroom`` more rows per robot (and their edges) before ``episode``;
        a growth (each doubles) that would pass ``memory_budget_gb`` is refused."""
        self._check_memory(headroom, episode)
        self.table.reserve(headroom)
        self._reserve_edges(EDGES_PER_MOVE * headroom)

    def _check_memory(self, headroom: int, episode: int) -> None:
        rows = int(self.table.size.max()) + headroom > self.table.row_capacity
        edges = int(self.edge_count.max()) + EDGES_PER_MOVE * headroom > self.edge_row.shape[1]
        budget = self.cfg.memory_budget_gb * 2**30
        if (rows or edges) and 2 * self.nbytes() > budget:
            raise MemoryBudgetError(
                f"memory_budget_gb: drrql-plus's arrays hold {self.nbytes() / 2**30:.2f} GiB "
                f"after {episode} episodes and must double, over the budget of "
                f"{self.cfg.memory_budget_gb:g} GiB; raise it or use a smaller task"
            )

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        """Run training episodes first_episode … last_episode − 1 in the kernel."""
        task = self.task
        headroom = row_headroom(
            task.max_cycles,
            task.n_robots,
            task.slip,
            self.params.imagine,
            self.params.imagine_depth,
        )
        self.models_changed()
        episode = first_episode
        buffers = new_buffers(task.start_vertices, task.max_cycles)
        while episode < last_episode:
            self.reserve(headroom, episode)
            episode = train_episodes(
                task.layout, task.disc_index, task.start_vertices, self.params, episode,
                last_episode, rng, self.arrays(), buffers,
            )  # fmt: skip

    def models_changed(self) -> None:
        """Drop the joint planner's values: the robots' models are about to change."""
        self._plan = None

    def joint_plan(self) -> JointPlan:
        """The composed policy's joint planners (:mod:`.joint_plan`), kept until
        :meth:`models_changed`; a store of one node when no robot can plan (no trials, or no
        noise)."""
        if self._plan is None:
            used = (
                self.params.joint_trials > 0
                and self.params.vetoes
                and not self.params.sensed_flags
                and self.task.slip > 0.0
            )
            self._plan = joint_plan(self.task.n_robots, EXPANSION_BYTES if used else 0)
        return self._plan

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy evaluation episode of ``policy`` (round_robin or composed)."""
        task = self.task
        if policy == "round_robin":
            return evaluate_round_robin_plus(
                task.layout, task.disc_index, task.start_vertices, self.params, max_cycles, rng,
                self.arrays(),
            )  # fmt: skip
        if policy == "composed":
            return evaluate_composed_plus(
                task.layout, task.disc, task.disc_index, task.start_vertices, self.params,
                max_cycles, rng, self.arrays(), message_buffers(task), self.joint_plan(),
            )  # fmt: skip
        raise ValueError(f"policy: {policy!r} is not allowed; choose round_robin or composed")

    def q_values(self, robot: int, positions: Any, head: str = "q") -> np.ndarray:
        """Q^e (``head="q"``) or Q^x (``"qx"``) of robot i at positions (zeros when unvisited)."""
        row = self.table.row(robot, self.task.encode(positions) * self.task.n_robots + robot)
        return self.table[head][robot, row].copy() if row >= 0 else np.zeros(N_ACTIONS)

    def visited_states(self) -> int:
        """Rows in all robots' tables together."""
        return int(self.table.size.sum())

    def nbytes(self) -> int:
        """Bytes of every array the learner holds (allocated capacity included)."""
        extra = sum(getattr(self, name).nbytes for name in self.ROBOT_ARRAYS)
        extra += self.vetoes.fails.nbytes + self.vetoes.tries.nbytes + self.tip_seen.nbytes
        return self.table.nbytes() + extra

    # ------------------------------------------------------------------ save / load

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the learner, each robot's part under its own prefix."""
        out: dict[str, np.ndarray] = {"format_version": np.array(self.FORMAT_VERSION)}
        for i in range(self.task.n_robots):
            out.update(self.table.owner_arrays(i, prefix=f"owner{i}."))
            edges = int(self.edge_count[i])
            out[f"robot{i}.edge_row"] = self.edge_row[i, :edges]
            out[f"robot{i}.edge_next"] = self.edge_next[i, :edges]
            out[f"robot{i}.heap_size"] = self.heap_size[i : i + 1]
            out[f"robot{i}.tip_count"] = self.tip_count[i]
            out[f"robot{i}.slips"] = self.slips[i]
            out[f"robot{i}.own_exec"] = self.own_exec[i]
            out[f"robot{i}.goal_cell"] = self.goal_cell[i : i + 1]
            out[f"robot{i}.team_fails"] = self.team_fails[i]
            out[f"robot{i}.team_tries"] = self.team_tries[i]
            out[f"robot{i}.tip_head"] = self.tip_head[i]
            out[f"robot{i}.veto_noisy"] = self.veto_noisy[i : i + 1]
            out[f"robot{i}.veto_fails"] = self.vetoes.fails[i]
            out[f"robot{i}.veto_tries"] = self.vetoes.tries[i]
        out.update(key_layout(self.task))
        out["tip_seen"] = self.tip_seen
        out["counters"] = self.counters
        return out

    def load_state_arrays(self, arrays: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_arrays` gave; training then continues exactly where it stopped."""
        version = int(arrays["format_version"])
        if version != self.FORMAT_VERSION:
            raise ValueError(
                f"format_version: {version} is not supported (expected {self.FORMAT_VERSION})"
            )
        check_key_layout(self.task, arrays)
        self.models_changed()
        for i in range(self.task.n_robots):
            self.table.load_owner(i, arrays, prefix=f"owner{i}.")
            edges = len(arrays[f"robot{i}.edge_row"])
            self._reserve_edges(edges - int(self.edge_count.max()))
            self.edge_row[i] = -1
            self.edge_next[i] = -1
            self.edge_row[i, :edges] = arrays[f"robot{i}.edge_row"]
            self.edge_next[i, :edges] = arrays[f"robot{i}.edge_next"]
            self.edge_count[i] = edges
            self.heap_size[i] = int(arrays[f"robot{i}.heap_size"][0])
            self.tip_count[i] = arrays[f"robot{i}.tip_count"]
            self.slips[i] = arrays[f"robot{i}.slips"]
            self.own_exec[i] = arrays[f"robot{i}.own_exec"]
            self.goal_cell[i] = int(arrays[f"robot{i}.goal_cell"][0])
            self.team_fails[i] = arrays[f"robot{i}.team_fails"]
            self.team_tries[i] = arrays[f"robot{i}.team_tries"]
            self.tip_head[i] = arrays[f"robot{i}.tip_head"]
            self.veto_noisy[i] = bool(arrays[f"robot{i}.veto_noisy"][0])
            self.vetoes.fails[i] = arrays[f"robot{i}.veto_fails"]
            self.vetoes.tries[i] = arrays[f"robot{i}.veto_tries"]
        self.tip_seen[:] = arrays["tip_seen"]
        self.counters[:] = arrays["counters"]
