"""The Python shell of the D-RR-QL family: :class:`RoundRobinLearner` over the compiled
:mod:`.kernel`, with the composed joint policy of :mod:`.compose` (docs/spec.md §2.1–§2.6).

One class serves the four registry rows (``drrql-msav``, ``drrql``, ``drrql-comm``,
``centralized``): the row's ``variant`` option picks the update, the config's ``vetoes`` (or the
row's default) switches MSAV. Robot i's state is its own part of every array
(``owner{i}.*`` and ``robot{i}.*`` in :meth:`RoundRobinLearner.state_arrays`), so each robot can be
saved, loaded and run on its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ...constants import N_ACTIONS
from ...explore import EPSILON_GREEDY, SOFTMAX
from ...tables import RowTable
from ...vetoes import check_key_layout, key_layout, new_vetoes
from ..base import TrainingRecord
from .kernel import (
    CENTRALIZED,
    COMMUNICATING,
    COMMUNICATION_FREE,
    FLAGS_LATER,
    RRArrays,
    RRParams,
    evaluate_round_robin,
    fill_flags,
    new_buffers,
    new_pending,
    train_episodes,
)

VARIANT_CODES = {
    "communication_free": COMMUNICATION_FREE,
    "communicating": COMMUNICATING,
    "centralized": CENTRALIZED,
}


def make_params(task: Any, cfg: Any, variant_name: str = "communication_free") -> RRParams:
    """Kernel parameters from a HoseTask, a LearnerConfig and the variant's name."""
    n = task.n_robots
    variant = VARIANT_CODES[variant_name]
    one_step = variant != COMMUNICATION_FREE
    authors_traces = cfg.trace_style == "authors"
    if variant == COMMUNICATION_FREE:
        trace_decay = cfg.gamma * cfg.lam if authors_traces else cfg.gamma**n * cfg.lam
    else:
        trace_decay = cfg.gamma * cfg.lam
    exploration = {"softmax": SOFTMAX, "epsilon": EPSILON_GREEDY}[cfg.exploration]
    temp0, temp_min = (
        (cfg.tau0, cfg.tau_min) if exploration == SOFTMAX else (cfg.epsilon0, cfg.epsilon_min)
    )
    return RRParams(
        variant=variant,
        vetoes=cfg.uses_vetoes,
        alpha=cfg.alpha,
        gamma=cfg.gamma,
        bootstrap_discount=cfg.gamma if (one_step or cfg.bootstrap == "step") else cfg.gamma**n,
        lam=cfg.lam,
        trace_init=cfg.lam if authors_traces else 1.0,
        trace_decay=trace_decay,
        max_traces=cfg.max_traces,
        watkins=cfg.watkins,
        exploration=exploration,
        temp0=temp0,
        temp_min=temp_min,
        n_episodes=cfg.episodes,
        veto_threshold=cfg.veto_threshold,
        veto_z=0.0,
        optimistic=cfg.optimistic,
        update_on_failure=cfg.update_on_failure,
        goal_bootstrap=cfg.goal_bootstrap,
        lowest_ties=cfg.tie_break == "lowest",
        model_slots=1 if task.slip == 0.0 else N_ACTIONS,
    )


class RoundRobinLearner(TrainingRecord):
    """A D-RR-QL-family learner: per-robot sparse tables (one table when centralized), the MSAV
    modules, traces, the learned model and the tip-cell record."""

    POLICIES: tuple[str, ...] = ("round_robin", "composed")
    #: tables.npz format: 2 saves the veto key layout; 3 saves the model's next-state codes as
    #: int32 when every key fits (versions 1 and 2 still load).
    FORMAT_VERSION = 3
    READABLE_VERSIONS = (1, 2, 3)

    def __init__(self, task: Any, cfg: Any, variant: str | None = None, rows: int = 4096) -> None:
        """``variant``: the registry row's option (default: the config's learner's)."""
        self.task, self.cfg = task, cfg
        self.variant = variant or cfg.variant
        self.params = make_params(task, cfg, self.variant)
        n = task.n_robots
        owners = 1 if self.params.variant == CENTRALIZED else n
        k = self.params.model_slots
        key_space = task.n_offsets**n * (n if self.params.variant == CENTRALIZED else 1)
        code_type = "int32" if key_space < 2**31 - 1 else "int64"
        # Without vetoes the obstacle flags are never read while training: rows get them when
        # the tables are saved (FLAGS_LATER marks a row that has none yet).
        self.table = RowTable(
            owners,
            {
                "q": ((N_ACTIONS,), "float64", 0.0),
                "model_next": ((N_ACTIONS, k), code_type, -1),
                "model_count": ((N_ACTIONS, k), "int32", 0),
                "model_reward": ((N_ACTIONS, k), "float32", 0.0),
                "flags": ((), "int8", 0 if self.params.vetoes else FLAGS_LATER),
            },
            rows=rows,
            key_space=key_space,
            groups=[("model_next", "model_count", "model_reward")],
        )
        self.vetoes = new_vetoes(task)
        self.veto_noisy = np.zeros(n, dtype=np.bool_)  # the threshold rule ignores it
        self.trace_pair = np.zeros((owners, cfg.max_traces), dtype=np.int64)
        self.trace_e = np.zeros((owners, cfg.max_traces))
        self.trace_len = np.zeros(owners, dtype=np.int64)
        self.pending = new_pending(n)
        self._buffers = new_buffers(task.start_vertices)
        self._new_record(task)

    def arrays(self) -> RRArrays:
        """The kernels' view of every array (fetch again after the table grew)."""
        t, v = self.table, self.vetoes
        return RRArrays.of(
            t.keys, t.rowmap, t.size, t["q"], t["flags"], t["model_next"], t["model_count"],
            t["model_reward"], v.fails, v.tries, v.base, self.veto_noisy, self.trace_pair, self.trace_e,
            self.trace_len, self.tip_seen, self.counters,
        )  # fmt: skip

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        """Run training episodes first_episode … last_episode − 1 in the kernel."""
        task = self.task
        headroom = task.max_cycles * task.n_robots + 2
        episode = first_episode
        while episode < last_episode:
            self.table.reserve(headroom)
            episode = train_episodes(
                task.layout, task.disc_index, task.start_vertices, self.params, episode,
                last_episode, rng, self.arrays(), self.pending, self._buffers,
            )  # fmt: skip

    def evaluate_round_robin(
        self, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy round-robin episode: (discounted return, outcome code, local moves)."""
        task = self.task
        return evaluate_round_robin(
            task.layout, task.disc_index, task.start_vertices, self.params, max_cycles, rng,
            self.arrays(),
        )  # fmt: skip

    def evaluate_composed(self, max_steps: int, rng: np.random.Generator) -> tuple[float, int, int]:
        """One episode of the composed joint policy (Eq. 15): (return, outcome code, joint steps)."""
        from .compose import evaluate_composed, message_buffers

        task = self.task
        return evaluate_composed(
            task.layout, task.disc, task.disc_index, task.start_vertices, self.params, max_steps,
            rng, self.arrays(), message_buffers(task),
        )  # fmt: skip

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        """One greedy evaluation episode of ``policy`` (round_robin or composed)."""
        if policy == "round_robin":
            return self.evaluate_round_robin(max_cycles, rng)
        if policy == "composed":
            return self.evaluate_composed(max_cycles, rng)
        raise ValueError(f"policy: {policy!r} is not allowed; choose round_robin or composed")

    def q_values(self, robot: int, positions: Any) -> np.ndarray:
        """Q_i(s, ·) of robot i at positions (zeros for an unvisited state)."""
        code = self.task.encode(positions)
        key = code * self.task.n_robots + robot if self.params.variant == CENTRALIZED else code
        owner = 0 if self.params.variant == CENTRALIZED else robot
        row = self.table.row(owner, key)
        return self.table["q"][owner, row].copy() if row >= 0 else np.zeros(N_ACTIONS)

    def visited_states(self) -> int:
        """Rows in all tables together."""
        return int(self.table.size.sum())

    def nbytes(self) -> int:
        """Bytes of every array the learner holds."""
        extra = self.trace_pair.nbytes + self.trace_e.nbytes + self.tip_seen.nbytes
        return self.table.nbytes() + self.vetoes.fails.nbytes + self.vetoes.tries.nbytes + extra

    # ------------------------------------------------------------------ save / load

    def complete_flags(self) -> None:
        """Give every row its obstacle flags (rows inserted without vetoes have none yet)."""
        task, t = self.task, self.table
        for owner in range(t.owners):
            n = int(t.size[owner])
            if n and (t["flags"][owner, :n] == FLAGS_LATER).any():
                fill_flags(
                    t.visited_keys(owner), t["flags"][owner, :n], self.params.variant, owner,
                    task.layout, task.disc,
                )  # fmt: skip

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Every array of the learner, each robot's (owner's) part under its own prefix."""
        self.complete_flags()
        out: dict[str, np.ndarray] = {"format_version": np.array(self.FORMAT_VERSION)}
        for owner in range(self.table.owners):
            out.update(self.table.owner_arrays(owner, prefix=f"owner{owner}."))
            out[f"owner{owner}.trace_pair"] = self.trace_pair[owner]
            out[f"owner{owner}.trace_e"] = self.trace_e[owner]
            out[f"owner{owner}.trace_len"] = self.trace_len[owner : owner + 1]
        for robot in range(self.task.n_robots):
            out[f"robot{robot}.veto_fails"] = self.vetoes.fails[robot]
            out[f"robot{robot}.veto_tries"] = self.vetoes.tries[robot]
        out.update(key_layout(self.task))
        out["tip_seen"] = self.tip_seen
        out["counters"] = self.counters
        return out

    def load_state_arrays(self, arrays: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_arrays` gave (format 1 or 2); training then continues
        exactly where it stopped."""
        version = int(arrays["format_version"])
        if version not in self.READABLE_VERSIONS:
            raise ValueError(
                f"format_version: {version} is not supported (readable: {self.READABLE_VERSIONS})"
            )
        check_key_layout(self.task, arrays)
        for owner in range(self.table.owners):
            next_codes = np.asarray(arrays[f"owner{owner}.model_next"])
            if next_codes.size and next_codes.max() > np.iinfo(self.table["model_next"].dtype).max:
                raise ValueError(f"owner{owner}.model_next: a state code outside this task's")
            self.table.load_owner(owner, arrays, prefix=f"owner{owner}.")
            self.trace_pair[owner] = arrays[f"owner{owner}.trace_pair"]
            self.trace_e[owner] = arrays[f"owner{owner}.trace_e"]
            self.trace_len[owner] = int(arrays[f"owner{owner}.trace_len"][0])
        for robot in range(self.task.n_robots):
            self.vetoes.fails[robot] = arrays[f"robot{robot}.veto_fails"]
            self.vetoes.tries[robot] = arrays[f"robot{robot}.veto_tries"]
        self.tip_seen[:] = arrays["tip_seen"]
        self.counters[:] = arrays["counters"]
