"""Learning on the GEDS hose, from scratch or from tables and vetoes transferred from the grid.

:func:`train_on_geds` runs the D-RR-QL family (drrql-msav, drrql, drrql-comm, centralized; any
preset) on :class:`~drrql.geds.env.GedsHoseWorld` through the compiled loop of
:mod:`drrql.geds.loop` — the grid kernel's update with the GEDS step in place of the grid move —
over the very arrays of a :class:`~drrql.learners.round_robin.RoundRobinLearner`. What is left in
Python is what runs once per evaluation point: growing the tables, the greedy evaluation call and
the bookkeeping of this result.

``init_from``: a grid run folder written by ``drrql train``; its ``tables.npz`` is loaded with
:meth:`RoundRobinLearner.load_state_arrays` (Q tables, obstacle flags, model, vetoes) and its
manifest's config must describe the same task and learner kind. The exploration schedule then
restarts over the GEDS budget (``config.learner.episodes``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config import RunConfig
from ..constants import OUTCOME_NAMES
from ..learners.base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS
from ..learners.round_robin import RoundRobinLearner
from ..npzio import load_npz
from ..protocol import Evaluation, RunResult
from ..vetoes import vetoed_pairs
from . import loop, step
from .env import GedsHoseWorld

#: The learners the compiled GEDS loop runs (the D-RR-QL family's kernel, :mod:`.loop`); a
#: learner with a kernel of its own (drrql-plus) needs its GEDS loop first.
GEDS_LEARNERS = ("drrql-msav", "drrql", "drrql-comm", "centralized")


@dataclass
class GedsRunResult(RunResult):
    """A GEDS run: a :class:`~drrql.protocol.RunResult` plus what the transfer study records."""

    init_from: str | None = None
    relearned_vetoes: int = 0  # (module key, action) pairs newly vetoed on GEDS
    vetoes_at_start: int = 0
    simulated_seconds: float = 0.0  # training moves × nominal settle time (or dynamic time)
    wall_seconds: float = 0.0
    outcomes: dict[str, int] = field(default_factory=dict)  # training move outcomes
    eval_train_seconds: list[float] = field(default_factory=list)  # training time at each eval
    unconverged_solves: int = 0  # solves stopped at the iteration cap above 100 × tolerance
    world: dict[str, Any] = field(default_factory=dict)  # GedsHoseWorld.describe()

    @property
    def first_goal_episode(self) -> int | None:
        """Training episodes on GEDS before the greedy policy first reached the goal (or None)."""
        first = self.first_goal("round_robin")
        return first.episode if first else None

    def summary(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "init_from": self.init_from,
            "episodes": self.config.learner.episodes,
            "first_greedy_goal_episode": self.first_goal_episode,
            "first_train_goal_episode": self.first_train_goal,
            "relearned_vetoes": self.relearned_vetoes,
            "vetoes_at_start": self.vetoes_at_start,
            "local_moves": self.local_moves,
            "simulated_seconds": self.simulated_seconds,
            "wall_seconds": self.wall_seconds,
            "train_seconds": self.train_seconds,
            "moves_per_second": self.local_moves / self.train_seconds
            if self.train_seconds
            else 0.0,
            "train_outcomes": self.outcomes,
            "unconverged_solves": self.unconverged_solves,
            "world": self.world,
            "evaluations": [
                {
                    "episode": e.episode,
                    "outcome": e.outcome,
                    "length": e.length,
                    "return": e.ret,
                    "train_seconds": s,
                }
                for e, s in zip(self.evaluations, self.eval_train_seconds, strict=True)
            ],
        }


def _vetoed(learner: RoundRobinLearner) -> np.ndarray:
    return vetoed_pairs(learner.vetoes, learner.cfg.veto_threshold)


def load_grid_tables(learner: RoundRobinLearner, run_dir: str | Path) -> None:
    """Load a grid run folder's tables.npz into ``learner`` (checking that the task matches)."""
    run_dir = Path(run_dir)
    manifest = json.loads((run_dir / "manifest.json").read_text(encoding="utf-8"))
    grid = RunConfig.from_dict(manifest["config"])
    if grid.task.replace(max_cycles=learner.task.max_cycles) != learner.task:
        raise ValueError(f"--init-from {run_dir}: the grid run's task differs from this one")
    if grid.learner.variant != learner.cfg.variant:
        raise ValueError(f"--init-from {run_dir}: learner {grid.learner.learner} is another kind")
    arrays = load_npz(run_dir / "tables.npz")
    learner.load_state_arrays(arrays)


def evaluate_geds(
    learner: RoundRobinLearner, world: GedsHoseWorld, max_cycles: int, rng: np.random.Generator
) -> tuple[float, int, int]:
    """One greedy round-robin episode on GEDS without learning: (return, outcome, local moves)."""
    task = learner.task
    clock = world.sim_time
    ret, outcome, moves = loop.evaluate_round_robin(
        task.layout, task.disc_index, task.start_vertices, learner.params, max_cycles, rng,
        learner.arrays(), world.arrays,
    )  # fmt: skip
    world.sim_time = clock  # evaluations do not count as training time
    world.reset()
    return float(ret), int(outcome), int(moves)


def train_geds_episodes(
    learner: RoundRobinLearner, world: GedsHoseWorld, first: int, last: int,
    rng: np.random.Generator,
) -> None:  # fmt: skip
    """Training episodes first … last − 1 on GEDS in the compiled loop (tables grown between)."""
    task = learner.task
    headroom = task.max_cycles * task.n_robots + 2
    episode = first
    while episode < last:
        learner.table.reserve(headroom)
        episode = loop.train_episodes(
            task.layout, task.disc_index, task.start_vertices, learner.params, episode, last,
            rng, learner.arrays(), learner.pending, world.arrays,
        )  # fmt: skip
    world.reset()


def train_on_geds(
    config: RunConfig,
    seed: int,
    episodes: int | None = None,
    init_from: str | Path | None = None,
    *,
    eval_every: int | None = None,
    world: GedsHoseWorld | None = None,
    world_kwargs: dict[str, Any] | None = None,
) -> GedsRunResult:
    """Train the D-RR-QL learner of ``config`` on GEDS for ``episodes`` episodes.

    Greedy round-robin evaluation on GEDS before training (episode 0) and every ``eval_every``
    episodes (default ``config.learner.eval_every``, capped at episodes / 10). Randomness as the
    grid protocol: ``SeedSequence(seed).spawn(2)`` gives the training and evaluation streams.
    """
    t_wall = time.perf_counter()
    if episodes is not None:
        config = config.with_overrides({"episodes": int(episodes)})
    cfg = config.learner
    if cfg.learner not in GEDS_LEARNERS:
        raise ValueError(
            f"learner {cfg.learner!r}: GEDS training supports {', '.join(GEDS_LEARNERS)}"
        )
    learner = RoundRobinLearner(config.task, cfg)
    if init_from is not None:
        load_grid_tables(learner, init_from)
        learner.counters[LOCAL_MOVES] = 0
        learner.counters[FIRST_TRAIN_GOAL] = -1
        learner.counters[TRAIN_GOALS] = 0
    world = world or GedsHoseWorld(config.task, **(world_kwargs or {}))
    result = GedsRunResult(config=config, seed=int(seed), learner=learner)
    result.init_from = str(init_from) if init_from is not None else None
    result.world = world.describe()
    vetoed0 = _vetoed(learner)
    result.vetoes_at_start = int(vetoed0.sum())
    train_seq, eval_seq = np.random.SeedSequence(int(seed)).spawn(2)
    rng, eval_rng = np.random.default_rng(train_seq), np.random.default_rng(eval_seq)
    every = eval_every or min(cfg.eval_every, max(1, cfg.episodes // 10))
    points = sorted({0, *range(every, cfg.episodes + 1, every), cfg.episodes})
    n = config.task.n_robots
    done = 0
    outcomes = np.zeros_like(world.arrays.outcomes)
    for stop in points:
        t0 = time.perf_counter()
        sim0, out0 = world.sim_time, world.arrays.outcomes.copy()
        train_geds_episodes(learner, world, done, stop, rng)
        outcomes += world.arrays.outcomes - out0
        result.simulated_seconds += world.sim_time - sim0
        result.train_seconds += time.perf_counter() - t0
        done = stop
        t0 = time.perf_counter()
        ret, outcome, length = evaluate_geds(learner, world, cfg.eval_cycles, eval_rng)
        result.evaluations.append(
            Evaluation(stop, "round_robin", float(ret), OUTCOME_NAMES[outcome], int(length),
                       -(-int(length) // n))
        )  # fmt: skip
        result.eval_train_seconds.append(result.train_seconds)
        result.tip_cells.append((stop, learner.tip_cells))
        result.eval_seconds += time.perf_counter() - t0
    result.outcomes = {OUTCOME_NAMES[k]: int(c) for k, c in enumerate(outcomes) if c}
    result.unconverged_solves = int(world.arrays.counters[step.UNCONVERGED])
    result.local_moves = learner.local_moves
    result.first_train_goal = learner.first_train_goal
    result.relearned_vetoes = int((_vetoed(learner) & ~vetoed0).sum())
    result.wall_seconds = time.perf_counter() - t_wall
    return result


__all__ = [
    "GEDS_LEARNERS",
    "GedsRunResult",
    "evaluate_geds",
    "load_grid_tables",
    "train_geds_episodes",
    "train_on_geds",
]
