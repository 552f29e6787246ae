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

import hashlib
import json
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import RunConfig
from .constants import OUTCOME_NAMES
from .errors import CheckpointError, TrainingStoppedError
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
    #: training seconds done at each evaluation point (episode -> seconds): a timing, like
    #: ``train_seconds``; the time to the first greedy goal is read off it
    train_seconds_at: dict[int, float] = field(default_factory=dict)
    compile_seconds: float = 0.0
    eval_seconds: float = 0.0
    first_train_goal: int = -1  # first training episode (1-based count) whose tip reached the goal
    learner: Learner | None = None

    @property
    def tip_cells_final(self) -> int:
        """Distinct tip cells after all the episodes trained (the last evaluation point's count
        when no learner is attached)."""
        if self.learner is not None:
            return self.learner.tip_cells
        return self.tip_cells[-1][1] if self.tip_cells else 0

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


#: With a ``should_stop`` request, training pauses to ask it at least every this many episodes.
STOP_CHECK_EPISODES = 250


def _next_after(done: int, start: int, every: int) -> int | None:
    """The smallest ``start + k·every`` (k ≥ 0) above ``done``, or None when ``every`` ≤ 0."""
    if every <= 0:
        return None
    if done < start:
        return start
    return start + ((done - start) // every + 1) * every


def train(
    config: RunConfig,
    seed: int,
    *,
    progress: bool | None = None,
    on_evaluation: Callable[[RunResult], None] | None = None,
    checkpoint: str | Path | None = None,
    checkpoint_every: int = 0,
    checkpoint_seconds: float = 0.0,
    should_stop: Callable[[], bool] | None = None,
    on_event: Callable[[str], None] | None = None,
    learner_factory: Callable[[RunConfig], Learner] | None = None,
) -> RunResult:
    """Run the protocol for one (config, seed); see the module docstring.

    With ``checkpoint`` (a file path) and ``checkpoint_every`` = K > 0, the learner's arrays, both
    random streams and the metrics so far are saved atomically every K episodes (the one before
    is kept as ``<name>.prev.npz``); a later call with the same arguments resumes from that file
    and gives results identical to an uninterrupted run (timings aside). With
    ``checkpoint_seconds`` > 0, such a point is skipped while less than that many seconds have
    passed since the last save (or the call's start): writing a large learner's arrays can cost
    more than training between points, and a save is worth it only when it spares that much
    work on a resume. A checkpoint that cannot
    be used (unreadable, corrupted, of another version, config or seed) is reported through
    ``on_event`` (default: stderr) with its path, moved aside to ``<name>.bad-<k>.npz``, and the
    run resumes from the previous checkpoint, else from scratch.

    ``should_stop`` is asked between batches of episodes (at least every
    :data:`STOP_CHECK_EPISODES`); when it returns true, the state is saved to ``checkpoint`` (if
    given) and :class:`drrql.errors.TrainingStoppedError` is raised. Asking it changes no result.

    ``learner_factory`` builds the learner instead of :func:`make_learner` (the distributed
    team, :mod:`drrql.distributed`).
    """
    cfg = config.learner
    report = on_event or _to_stderr
    compile_seconds = warm_up(config)
    n = config.task.n_robots

    def fresh() -> tuple[RunResult, Learner, np.random.Generator, np.random.Generator]:
        result = RunResult(config=config, seed=int(seed))
        result.compile_seconds = compile_seconds
        train_seq, eval_seq = np.random.SeedSequence(int(seed)).spawn(2)
        learner = (learner_factory or make_learner)(config)
        result.learner = learner
        return result, learner, np.random.default_rng(train_seq), np.random.default_rng(eval_seq)

    result, learner, rng, eval_rng = fresh()
    save_every = checkpoint_every if checkpoint is not None and checkpoint_every > 0 else 0
    done = 0
    if checkpoint is not None:
        for candidate in (Path(checkpoint), previous_checkpoint(checkpoint)):
            if not candidate.exists():
                continue
            try:
                done = load_checkpoint(candidate, result, learner, rng, eval_rng)
            except CheckpointError as err:
                moved = set_aside(candidate)
                report(f"{err}; moved to {moved}")
                result, learner, rng, eval_rng = fresh()
                done = 0
                continue
            if candidate != Path(checkpoint):
                report(f"{candidate}: resumed from the previous checkpoint (episode {done})")
            break
    saved_at = done
    saved_time = time.perf_counter()
    bar = _progress_bar(cfg.episodes, f"{cfg.learner} seed {seed}", progress)
    try:
        if bar is not None:
            bar.update(done)
        while done < cfg.episodes:
            if should_stop is not None and should_stop():
                kept = None
                if checkpoint is not None and done > 0:
                    if done > saved_at or not Path(checkpoint).exists():
                        save_checkpoint(checkpoint, result, learner, done, rng, eval_rng)
                    kept = str(checkpoint)
                raise TrainingStoppedError(done, kept)
            candidates = [
                cfg.episodes,
                _next_after(done, cfg.eval_start, cfg.eval_every),
                _next_after(done, 0, save_every),
            ]
            if should_stop is not None:
                candidates.append(_next_after(done, 0, STOP_CHECK_EPISODES))
            stop = min(c for c in candidates if c is not None)
            is_point = stop >= cfg.eval_start and (stop - cfg.eval_start) % cfg.eval_every == 0
            is_save = save_every > 0 and stop % save_every == 0 and stop < cfg.episodes
            t0 = time.perf_counter()
            learner.train(done, stop, rng)
            result.train_seconds += time.perf_counter() - t0
            if bar is not None:
                bar.update(stop - done)
            done = stop
            if is_point:
                t0 = time.perf_counter()
                for policy in policies_of(learner):
                    for _ in range(eval_episodes(config)):
                        ret, outcome, length = learner.evaluate(policy, cfg.eval_cycles, eval_rng)
                        cycles = -(-length // n) if policy == "round_robin" else length
                        result.evaluations.append(
                            Evaluation(
                                stop,
                                policy,
                                float(ret),
                                OUTCOME_NAMES[outcome],
                                int(length),
                                int(cycles),
                            )
                        )
                result.tip_cells.append((stop, learner.tip_cells))
                result.train_seconds_at[stop] = result.train_seconds
                result.eval_seconds += time.perf_counter() - t0
                if bar is not None:
                    bar.set_postfix(tip_cells=learner.tip_cells, states=learner.visited_states())
            due = time.perf_counter() - saved_time >= checkpoint_seconds
            if is_save and checkpoint is not None and due:
                save_checkpoint(checkpoint, result, learner, stop, rng, eval_rng)
                saved_at, saved_time = stop, time.perf_counter()
            if is_point and on_evaluation is not None:
                on_evaluation(result)
    finally:
        if bar is not None:
            bar.close()
    result.local_moves = learner.local_moves
    result.first_train_goal = learner.first_train_goal
    return result


def _to_stderr(message: str) -> None:
    import sys

    print(message, file=sys.stderr)


def _progress_bar(total: int, desc: str, enabled: bool | None) -> Any:
    """A tqdm bar on a terminal (or when asked), else None."""
    import sys

    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="ep", dynamic_ncols=True, leave=False)


CHECKPOINT_VERSION = 2


def previous_checkpoint(path: str | Path) -> Path:
    """Where the checkpoint before the latest one is kept: ``<name>.prev.npz``."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def set_aside(path: str | Path) -> Path:
    """Move an unusable checkpoint to ``<name>.bad-<k>.npz`` (the first free k); returns it."""
    path = Path(path)
    k = 1
    while (moved := path.with_name(f"{path.stem}.bad-{k}{path.suffix}")).exists():
        k += 1
    os.replace(path, moved)
    return moved


def remove_checkpoint(path: str | Path) -> None:
    """Remove a run's checkpoint and the one before it (once the run is written)."""
    Path(path).unlink(missing_ok=True)
    previous_checkpoint(path).unlink(missing_ok=True)


def _array_digest(array: np.ndarray) -> list[Any]:
    """[dtype, shape, SHA-256 of the C-order bytes], hashed in place (no copy of the bytes)."""
    array = np.ascontiguousarray(array)
    return [
        array.dtype.str,
        list(array.shape),
        hashlib.sha256(array.reshape(-1).view(np.uint8).data).hexdigest(),
    ]


def save_checkpoint(
    path: str | Path,
    result: RunResult,
    learner: Learner,
    episode: int,
    rng: np.random.Generator,
    eval_rng: np.random.Generator,
) -> None:
    """Save the run's state after ``episode`` episodes (atomically; the previous checkpoint is
    kept as :func:`previous_checkpoint`). The file records the dtype, shape and SHA-256 of every
    array it holds."""
    arrays = {f"learner.{k}": v for k, v in learner.state_arrays().items()}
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
        "train_seconds_at": [[e, s] for e, s in result.train_seconds_at.items()],
        "eval_seconds": result.eval_seconds,
        "arrays": {name: _array_digest(a) for name, a in arrays.items()},
    }
    if hasattr(learner, "checkpoint_meta"):  # a learner's own record beyond its arrays
        meta["learner"] = learner.checkpoint_meta()
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    path = Path(path)
    if path.exists():
        os.replace(path, previous_checkpoint(path))
    save_npz(path, arrays)


def load_checkpoint(
    path: str | Path,
    result: RunResult,
    learner: Learner,
    rng: np.random.Generator,
    eval_rng: np.random.Generator,
) -> int:
    """Restore a checkpoint into ``result``, ``learner`` and the two streams; returns its episode.

    Raises :class:`drrql.errors.CheckpointError` (naming the file) for any checkpoint that cannot
    be used; ``result``, ``learner`` and the streams may then be partly changed.
    """
    where = str(path)
    try:
        arrays = load_npz(path)
    except Exception as err:  # zipfile, zlib, numpy and OS errors alike
        raise CheckpointError(where, f"not a readable checkpoint ({err})") from None
    try:
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except Exception as err:
        raise CheckpointError(where, f"no readable metadata ({err})") from None
    version = meta.get("version") if isinstance(meta, dict) else None
    if version not in (1, CHECKPOINT_VERSION):  # version 1: the same without array digests
        raise CheckpointError(where, f"checkpoint version {version!r} is not supported")
    config = json.loads(json.dumps(result.config.to_dict()))
    if meta.get("config") != config or meta.get("seed") != result.seed:
        raise CheckpointError(where, "the checkpoint belongs to another config or seed")
    episode = meta.get("episode")
    if (
        isinstance(episode, bool)
        or not isinstance(episode, int)
        or not 0 < episode <= result.config.learner.episodes
    ):
        raise CheckpointError(where, f"episode {episode!r} is not a point of this run")
    digests = meta.get("arrays", {}) if version == 1 else meta.get("arrays")
    if version != 1 and (not isinstance(digests, dict) or sorted(digests) != sorted(arrays)):
        raise CheckpointError(where, "its arrays are not the ones it records")
    for name, array in arrays.items() if version != 1 else ():
        if _array_digest(array) != digests[name]:
            raise CheckpointError(where, f"array {name} does not match its SHA-256")
    try:
        learner.load_state_arrays(
            {k[len("learner.") :]: v for k, v in arrays.items() if k.startswith("learner.")}
        )
        rng.bit_generator.state = meta["rng"]
        eval_rng.bit_generator.state = meta["eval_rng"]
        result.evaluations = [Evaluation(**e) for e in meta["evaluations"]]
        result.tip_cells = [(int(t[0]), int(t[1])) for t in meta["tip_cells"]]
        result.train_seconds = float(meta["train_seconds"])
        result.train_seconds_at = {int(e): float(t) for e, t in meta.get("train_seconds_at", [])}
        result.eval_seconds = float(meta["eval_seconds"])
        if "learner" in meta and hasattr(learner, "restore_checkpoint_meta"):
            learner.restore_checkpoint_meta(meta["learner"])
    except Exception as err:
        raise CheckpointError(where, f"cannot be restored ({type(err).__name__}: {err})") from None
    return int(episode)
