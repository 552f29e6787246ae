"""Learning on the GEDS hose, from scratch or from tables and vetoes transferred from the grid.

:func:`train_on_geds` runs the communication-free D-RR-QL (+MSAV) update of
:func:`drrql.learners.round_robin.kernel.train_episode` — the N-step target of Eq. 12 (or the authors'
departures, as the config says), Safe Soft-Max over the non-vetoed actions, the veto records —
over :class:`~drrql.geds.env.GedsHoseWorld`, with the very arrays of a
:class:`~drrql.learners.round_robin.RoundRobinLearner` and its numba helper kernels
(``row_of``, ``safe_actions``, ``select``, ``td_update``, ``open_cycle``, ``record`` …).

The loop is Python, one iteration per local move: the physics (a quasi-static Newton solve and
the strain and crossing read-outs, ≈ 2 ms per move) dominates the few microseconds of kernel
dispatch, so a compiled loop would not buy anything here. Its per-move bookkeeping (the open
cycles, the terminal updates) mirrors the body of ``train_episodes`` on purpose: factoring it into
shared numba functions was tried and measured 25 % slower on the grid (430 k vs 572 k local
moves/s, identical results), since the call or IR inlining of a function with ~30 array arguments
costs more than a grid move. The two are kept in step by a parity test that drives this loop over
the grid's own rules and compares every array with the compiled loop's.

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
from ..constants import GOAL, OK, OUTCOME_NAMES
from ..explore import is_greedy, max_allowed, schedule, select
from ..learners.base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TRAIN_GOALS, mark_tip
from ..learners.round_robin import RoundRobinLearner
from ..learners.round_robin.kernel import (
    COMMUNICATION_FREE,
    UTS_CODE,
    close_cycles_at_end,
    greedy_action,
    note_goal,
    open_cycle,
    record_model,
    row_of,
    safe_actions,
    td_update,
)
from ..npzio import load_npz
from ..protocol import Evaluation, RunResult
from ..rules import encode_state, slip_action
from ..vetoes import record, vetoed_pairs
from .env import GedsHoseWorld


@dataclass
class GedsRunResult(RunResult):
    """A GEDS run: a :class:`~drrql.protocol.RunResult` plus what the transfer study records."""

    init_from: str | None = None
    relearned_vetoes: int = 0  # (module key, action) pairs newly vetoed on GEDS
    vetoes_at_start: int = 0
    simulated_seconds: float = 0.0  # training moves × nominal settle time (or dynamic time)
    wall_seconds: float = 0.0
    outcomes: dict[str, int] = field(default_factory=dict)  # training move outcomes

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
            "train_outcomes": self.outcomes,
            "evaluations": [
                {"episode": e.episode, "outcome": e.outcome, "length": e.length, "return": e.ret}
                for e in self.evaluations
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
    task, t, p, v = learner.task, learner.table, learner.params, learner.vetoes
    lay, disc_index = task.layout, task.disc_index
    world.reset()
    scratch = np.empty_like(world.verts)
    ret, discount, outcome, moves = 0.0, 1.0, OK, 0
    for step in range(max_cycles * task.n_robots):
        i = step % task.n_robots
        code = encode_state(world.verts, lay, disc_index)
        action = greedy_action(
            t.keys, t.rowmap, t["q"], t["flags"], v.fails, v.tries, v.base, learner.veto_noisy, p,
            world.verts, code, i, lay, disc_index, scratch, rng,
        )  # fmt: skip
        outcome, _, reward = world.local_move(i, int(slip_action(action, lay, rng)))
        ret += discount * reward
        discount *= p.gamma
        moves += 1
        if outcome != OK:
            break
    world.reset()
    return ret, outcome, moves


def train_episode(learner, world, episode, rng, outcomes) -> None:
    """One communication-free training episode on GEDS (mirrors the kernel's ``train_episode``)."""
    task, t, p = learner.task, learner.table, learner.params
    lay, disc_index = task.layout, task.disc_index
    keys, rowmap, size = t.keys, t.rowmap, t.size
    q, flags = t["q"], t["flags"]
    mn, mc, mr = t["model_next"], t["model_count"], t["model_reward"]
    vf, vt, vb = learner.vetoes
    noisy = learner.veto_noisy
    tp, te, tl = learner.trace_pair, learner.trace_e, learner.trace_len
    counters, tip_seen = learner.counters, learner.tip_seen
    n = task.n_robots
    temperature = schedule(p.temp0, p.temp_min, episode, p.n_episodes)
    world.reset()
    verts = world.verts
    scratch = np.empty_like(verts)
    code = encode_state(verts, lay, disc_index)
    pend = learner.pending
    pend.row[:] = -1
    pend.after_row[:] = -1
    tl[:] = 0
    mark_tip(verts, lay, tip_seen, counters)
    terminal = False
    for step in range(task.max_cycles * n):
        i = step % n
        row = row_of(keys, rowmap, size, flags, p.variant, verts, code, i, lay, scratch)
        allowed = safe_actions(vf, vt, vb, noisy, p, verts, i, flags[i, row], lay, disc_index)
        if pend.row[i] >= 0:
            target = pend.ret[i] + p.bootstrap_discount * max_allowed(q[i, row], allowed)
            td_update(q, i, pend.row[i], pend.action[i], target, p, tp, te, tl)
        action = select(q[i, row], allowed, p.exploration, temperature, rng, p.lowest_ties)
        if p.lam > 0.0 and p.watkins and not is_greedy(q[i, row], allowed, action):
            tl[i] = 0
        executed = int(slip_action(action, lay, rng))
        before = verts.copy()  # the veto keys are of the state before the move
        outcome, bits, reward = world.local_move(i, executed)
        outcomes[OUTCOME_NAMES[outcome]] = outcomes.get(OUTCOME_NAMES[outcome], 0) + 1
        counters[LOCAL_MOVES] += 1
        if p.vetoes:
            record(vf, vt, vb, i, before, flags[i, row], lay, disc_index, action, bits)
        next_code = UTS_CODE if bits else encode_state(verts, lay, disc_index)
        record_model(mn, mc, mr, i, row, action, next_code, reward)
        open_cycle(pend, i, row, action, reward, p.gamma)
        learn = p.update_on_failure or reward >= 0.0
        if outcome != OK:
            terminal = True
            if outcome == GOAL:
                note_goal(episode, counters)
                mark_tip(verts, lay, tip_seen, counters)
                pend.after_row[i] = -1
            if learn:
                close_cycles_at_end(outcome, q, pend, p, tp, te, tl)
            break
        if p.goal_bootstrap:
            pend.after_row[i] = row_of(
                keys, rowmap, size, flags, p.variant, verts, next_code, i, lay, scratch
            )
        code = next_code
        mark_tip(verts, lay, tip_seen, counters)
    if not terminal and pend.row[0] >= 0:
        row = row_of(keys, rowmap, size, flags, p.variant, verts, code, 0, lay, scratch)
        allowed = safe_actions(vf, vt, vb, noisy, p, verts, 0, flags[0, row], lay, disc_index)
        target = pend.ret[0] + p.bootstrap_discount * max_allowed(q[0, row], allowed)
        td_update(q, 0, pend.row[0], pend.action[0], target, p, tp, te, tl)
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
    """Train the communication-free learner of ``config`` on GEDS for ``episodes`` episodes.

    Greedy round-robin evaluation on GEDS before training (episode 0) and every ``eval_every``
    episodes (default ``config.learner.eval_every``, capped at episodes / 10). Randomness as the
    grid protocol: ``SeedSequence(seed).spawn(2)`` gives the training and evaluation streams.
    """
    t_wall = time.perf_counter()
    if episodes is not None:
        config = config.with_overrides({"episodes": int(episodes)})
    cfg = config.learner
    learner = RoundRobinLearner(config.task, cfg)
    if learner.params.variant != COMMUNICATION_FREE:
        raise ValueError(f"learner {cfg.learner!r}: GEDS training supports drrql-msav and drrql")
    if init_from is not None:
        load_grid_tables(learner, init_from)
        learner.counters[LOCAL_MOVES] = 0
        learner.counters[FIRST_TRAIN_GOAL] = -1
        learner.counters[TRAIN_GOALS] = 0
    world = world or GedsHoseWorld(config.task, **(world_kwargs or {}))
    result = GedsRunResult(config=config, seed=int(seed), learner=learner)
    result.init_from = str(init_from) if init_from is not None else None
    vetoed0 = _vetoed(learner)
    result.vetoes_at_start = int(vetoed0.sum())
    train_seq, eval_seq = np.random.SeedSequence(int(seed)).spawn(2)
    rng, eval_rng = np.random.default_rng(train_seq), np.random.default_rng(eval_seq)
    every = eval_every or min(cfg.eval_every, max(1, cfg.episodes // 10))
    points = sorted({0, *range(every, cfg.episodes + 1, every), cfg.episodes})
    headroom = config.task.max_cycles * config.task.n_robots + 2
    n = config.task.n_robots
    done = 0
    for stop in points:
        t0 = time.perf_counter()
        sim0 = world.sim_time
        for episode in range(done, stop):
            learner.table.reserve(headroom)
            train_episode(learner, world, episode, rng, result.outcomes)
        result.simulated_seconds += world.sim_time - sim0
        result.train_seconds += time.perf_counter() - t0
        done = stop
        t0 = time.perf_counter()
        sim_before = world.sim_time
        ret, outcome, length = evaluate_geds(learner, world, cfg.eval_cycles, eval_rng)
        world.sim_time = sim_before  # evaluations do not count as training time
        result.evaluations.append(
            Evaluation(stop, "round_robin", float(ret), OUTCOME_NAMES[outcome], int(length),
                       -(-int(length) // n))
        )  # fmt: skip
        result.tip_cells.append((stop, learner.tip_cells))
        result.eval_seconds += time.perf_counter() - t0
    result.local_moves = learner.local_moves
    result.first_train_goal = learner.first_train_goal
    result.relearned_vetoes = int((_vetoed(learner) & ~vetoed0).sum())
    result.wall_seconds = time.perf_counter() - t_wall
    return result


__all__ = ["GedsRunResult", "evaluate_geds", "load_grid_tables", "train_on_geds"]
