"""The training protocol (docs/spec.md §3): ``train(config, seed) -> RunResult``.

n_e training episodes run in the compiled kernel; from episode ``eval_start`` on, every
``eval_every`` episodes, the greedy policies are evaluated without learning — for the D-RR-QL
family the round-robin greedy policy and the composed joint policy (Eq. 15), for the joint-action
baselines their own joint greedy policy — recording the discounted return (local clock: a joint
step j counts as t = N·j), the outcome and the length; the tip-cell count is recorded at the same
points. Python sees only arrays at evaluation points.

Randomness: ``np.random.SeedSequence(seed).spawn(2)`` gives the training stream and the
evaluation stream (used only by slip noise in evaluations), so a run is a function of
(config, seed) and evaluations never perturb training.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import RunConfig
from .constants import OUTCOME_NAMES
from .learners import registry
from .learners.base import Learner
from .npzio import load_npz, save_npz


@dataclass
class Evaluation:
    """One greedy evaluation episode."""

    episode: int  # training episodes done before it
    policy: str  # round_robin, composed or joint
    ret: float  # discounted return on the local clock
    outcome: str
    length: int  # local moves (round_robin) or joint steps (composed, joint)
    cycles: int  # round-robin cycles (ceil(moves / N)) or joint steps


@dataclass
class RunResult:
    """Everything a run produced, as plain data (the learner's arrays in ``learner``)."""

    config: RunConfig
    seed: int
    evaluations: list[Evaluation] = field(default_factory=list)
    tip_cells: list[tuple[int, int]] = field(default_factory=list)  # (episode, count)
    local_moves: int = 0
    train_seconds: float = 0.0
    compile_seconds: float = 0.0
    eval_seconds: float = 0.0
    first_train_goal: int = -1  # first training episode (1-based count) whose tip reached the goal
    learner: Learner | None = None

    def first_goal(self, policy: str) -> Evaluation | None:
        """The first evaluation of ``policy`` that reached the goal."""
        return next(
            (e for e in self.evaluations if e.policy == policy and e.outcome == "goal"), None
        )


def make_learner(config: RunConfig) -> Learner:
    """A fresh learner for the config: its registry row's class, built with the row's options."""
    spec = registry.get(config.learner.learner)
    return spec.load()(config.task, config.learner, **spec.options)


def policies_of(learner: Learner) -> tuple[str, ...]:
    """The greedy policies a learner is evaluated with."""
    return tuple(learner.POLICIES)


def eval_episodes(config: RunConfig) -> int:
    """Evaluation episodes per point: the field, else 1 when deterministic and 10 with slip."""
    if config.learner.eval_episodes:
        return config.learner.eval_episodes
    return 1 if config.task.slip == 0.0 else 10


def warm_up(config: RunConfig) -> float:
    """Compile (or load from numba's cache) every kernel the run uses; returns the seconds spent."""
    t0 = time.perf_counter()
    tiny = RunConfig(task=config.task, learner=config.learner, preset=config.preset)
    learner = make_learner(tiny)
    rng = np.random.default_rng(0)
    learner.train(0, 1, rng)
    for policy in policies_of(learner):
        learner.evaluate(policy, 1, rng)
    return time.perf_counter() - t0


def train(
    config: RunConfig,
    seed: int,
    *,
    progress: bool | None = None,
    on_evaluation: Callable[[RunResult], None] | None = None,
    checkpoint: str | Path | None = None,
    checkpoint_every: int = 0,
) -> RunResult:
    """Run the protocol for one (config, seed); see the module docstring.

    With ``checkpoint`` (a file path) and ``checkpoint_every`` = K > 0, the learner's arrays, both
    random streams and the metrics so far are saved atomically every K episodes; a later call
    with the same arguments resumes from that file and gives results identical to an
    uninterrupted run (timings aside).
    """
    cfg = config.learner
    result = RunResult(config=config, seed=int(seed))
    result.compile_seconds = warm_up(config)
    train_seq, eval_seq = np.random.SeedSequence(int(seed)).spawn(2)
    rng, eval_rng = np.random.default_rng(train_seq), np.random.default_rng(eval_seq)
    learner = make_learner(config)
    result.learner = learner
    n = config.task.n_robots
    points = cfg.eval_points()
    saves = (
        set(range(checkpoint_every, cfg.episodes, checkpoint_every))
        if checkpoint and checkpoint_every > 0
        else set()
    )
    stops = sorted(set(points) | saves | {cfg.episodes})
    done = 0
    if checkpoint is not None and Path(checkpoint).exists():
        done = load_checkpoint(checkpoint, result, learner, rng, eval_rng)
    bar = _progress_bar(cfg.episodes, f"{cfg.learner} seed {seed}", progress)
    if bar is not None:
        bar.update(done)
    for stop in stops:
        if stop <= done:
            continue
        t0 = time.perf_counter()
        learner.train(done, stop, rng)
        result.train_seconds += time.perf_counter() - t0
        if bar is not None:
            bar.update(stop - done)
        done = stop
        if stop in saves and stop not in points and checkpoint is not None:
            save_checkpoint(checkpoint, result, learner, stop, rng, eval_rng)
        if stop not in points:
            continue
        t0 = time.perf_counter()
        for policy in policies_of(learner):
            for _ in range(eval_episodes(config)):
                ret, outcome, length = learner.evaluate(policy, cfg.eval_cycles, eval_rng)
                cycles = -(-length // n) if policy == "round_robin" else length
                result.evaluations.append(
                    Evaluation(
                        stop, policy, float(ret), OUTCOME_NAMES[outcome], int(length), int(cycles)
                    )
                )
        result.tip_cells.append((stop, learner.tip_cells))
        result.eval_seconds += time.perf_counter() - t0
        if bar is not None:
            bar.set_postfix(tip_cells=learner.tip_cells, states=learner.visited_states())
        if stop in saves and checkpoint is not None:
            save_checkpoint(checkpoint, result, learner, stop, rng, eval_rng)
        if on_evaluation is not None:
            on_evaluation(result)
    if bar is not None:
        bar.close()
    result.local_moves = learner.local_moves
    result.first_train_goal = learner.first_train_goal
    return result


def _progress_bar(total: int, desc: str, enabled: bool | None) -> Any:
    """A tqdm bar on a terminal (or when asked), else None."""
    import sys

    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", dynamic_ncols=True, leave=False)


CHECKPOINT_VERSION = 1


def save_checkpoint(
    path: str | Path,
    result: RunResult,
    learner: Learner,
    episode: int,
    rng: np.random.Generator,
    eval_rng: np.random.Generator,
) -> None:
    """Save the run's state after ``episode`` episodes (atomically)."""
    meta = {
        "version": CHECKPOINT_VERSION,
        "episode": episode,
        "config": result.config.to_dict(),
        "seed": result.seed,
        "rng": rng.bit_generator.state,
        "eval_rng": eval_rng.bit_generator.state,
        "evaluations": [vars(e) for e in result.evaluations],
        "tip_cells": result.tip_cells,
        "train_seconds": result.train_seconds,
        "eval_seconds": result.eval_seconds,
    }
    arrays = {f"learner.{k}": v for k, v in learner.state_arrays().items()}
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    save_npz(path, arrays)


def load_checkpoint(
    path: str | Path,
    result: RunResult,
    learner: Learner,
    rng: np.random.Generator,
    eval_rng: np.random.Generator,
) -> int:
    """Restore a checkpoint into ``result``, ``learner`` and the two streams; returns its episode."""
    arrays = load_npz(path)
    meta = json.loads(arrays["meta"].tobytes().decode())
    if meta.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {meta.get('version')} is not supported")
    if meta["config"] != result.config.to_dict() or meta["seed"] != result.seed:
        raise ValueError(f"{path}: the checkpoint belongs to another config or seed")
    learner.load_state_arrays(
        {k[len("learner.") :]: v for k, v in arrays.items() if k.startswith("learner.")}
    )
    rng.bit_generator.state = meta["rng"]
    eval_rng.bit_generator.state = meta["eval_rng"]
    result.evaluations = [Evaluation(**e) for e in meta["evaluations"]]
    result.tip_cells = [tuple(t) for t in meta["tip_cells"]]
    result.train_seconds = meta["train_seconds"]
    result.eval_seconds = meta["eval_seconds"]
    return int(meta["episode"])
