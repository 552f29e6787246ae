"""Where the runs of an experiment execute: one run into its folder (:func:`run_one`), a spawn
process pool of long-lived workers, or Ray tasks; the sweep (:mod:`drrql.sweep`) hands them out.

A run checkpoints every :func:`checkpoint_spacing` episodes and appends its evaluations to a live
log as they happen; it stops at its next stop point when the sweep's stop file appears
(:data:`STOP_NAME`, how Ray workers hear of an interrupt) or the pool's pipe asks.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .atomic import atomic_write
from .errors import (
    ConfigError,
    TrainingStoppedError,
)
from .experiment_file import RunSpec

#: Default checkpoint spacing: every max(5000, n_e / 20) episodes (at most ~20 saves per run),
#: and at most one save per DEFAULT_CHECKPOINT_SECONDS of the run's time.
DEFAULT_CHECKPOINT_EVERY: int | None = None
#: With the default spacing, a point closer than this to the last save is skipped: a run that
#: trains in seconds (exp2's Team-QL) spent 26 of its 32 s writing 19 checkpoints of its tables.
DEFAULT_CHECKPOINT_SECONDS = 60.0
#: The file an interrupted sweep writes to ask every running run to stop.
STOP_NAME = ".drrql-stop"


def checkpoint_spacing(checkpoint_every: int | None, episodes: int) -> int:
    """Episodes between checkpoints: the given K, or the default for a run of ``episodes``."""
    if checkpoint_every is None:
        return max(5000, episodes // 20)
    return checkpoint_every


@contextmanager
def _ignoring_signals() -> Iterator[None]:
    """SIGINT and SIGTERM ignored meanwhile: a process started now inherits that (so a worker
    is never hit by a Ctrl-C meant for the sweep while it starts)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def checkpoint_path(out: Path, run_id: str) -> Path:
    """Where a run's checkpoint lives in an experiment folder."""
    return out / "checkpoints" / f"{run_id}.npz"


def run_one(
    spec: RunSpec,
    out_dir: str,
    experiment: str,
    checkpoint_every: int | None = DEFAULT_CHECKPOINT_EVERY,
    should_stop: Callable[[], bool] | None = None,
    stop_file: str | None = None,
    tensorboard: str | None = None,
) -> dict[str, Any]:
    """Run one spec into ``out_dir/runs/<run_id>`` (resuming its checkpoint); returns its summary.

    ``should_stop`` (a callable) or ``stop_file`` (a path whose existence asks to stop) make
    the run save a checkpoint and return early, with ``status`` "stopped" (or "not started").
    ``tensorboard``: a folder; the run's evaluations are also logged to ``<it>/<run_id>``
    (:class:`drrql.tblog.TensorBoardLog`).
    """
    from .protocol import remove_checkpoint, train
    from .results import LiveLog, live_path, write_run
    from .tblog import chain

    def stop() -> bool:
        return bool(
            (should_stop is not None and should_stop())
            or (stop_file is not None and os.path.exists(stop_file))
        )

    if stop():
        return {"run_id": spec.run_id, "status": "not started"}
    out = Path(out_dir)
    target = out / "runs" / spec.run_id
    checkpoint = checkpoint_path(out, spec.run_id)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    live = LiveLog(live_path(out, spec.run_id))
    live.open()
    board = None
    if tensorboard is not None:
        from .tblog import TensorBoardLog

        board = TensorBoardLog(Path(tensorboard) / spec.run_id)
    t0 = time.perf_counter()
    try:
        result = train(
            spec.config(),
            spec.seed,
            progress=False,
            on_evaluation=chain(live, board),
            checkpoint=checkpoint,
            checkpoint_every=checkpoint_spacing(checkpoint_every, spec.episodes),
            checkpoint_seconds=DEFAULT_CHECKPOINT_SECONDS if checkpoint_every is None else 0.0,
            should_stop=stop,
            on_event=notes.append,
        )
    except TrainingStoppedError as stopped:
        if board is not None:
            board.close()
        return {
            "run_id": spec.run_id,
            "status": "stopped",
            "episode": stopped.episode,
            "episodes": spec.episodes,
            "checkpoint": stopped.checkpoint,
            "notes": notes,
        }
    extra = {
        "experiment": {
            "name": experiment,
            "run_id": spec.run_id,
            "label": spec.label,
            "preset": spec.preset,
        }
    }
    write_run(target, result, time.perf_counter() - t0, overwrite=True, extra=extra)
    remove_checkpoint(checkpoint)
    live.remove()
    if board is not None:
        board.close()
    firsts = {
        p: (e.episode if (e := result.first_goal(p)) else None)
        for p in ("round_robin", "composed", "joint")
    }
    return {
        "run_id": spec.run_id,
        "status": "done",
        "skipped": False,
        "seconds": time.perf_counter() - t0,
        "local_moves": result.local_moves,
        "tip_cells": result.tip_cells_final,
        "first_goal": {p: e for p, e in firsts.items() if e is not None},
        "notes": notes,
    }


def summary_line(summary: dict[str, Any]) -> str:
    """The one-line report of a run's outcome."""
    run_id = summary["run_id"]
    status = summary.get("status", "skipped" if summary.get("skipped") else "done")
    if status == "skipped":
        return f"{run_id}: already done"
    if status == "not started":
        return f"{run_id}: not started"
    if status == "stopped":
        kept = (
            "checkpoint kept" if summary.get("checkpoint") else "nothing to keep yet (no episode)"
        )
        return (
            f"{run_id}: stopped after {summary['episode']:,} of {summary['episodes']:,} "
            f"episodes; {kept}"
        )
    if status == "failed":
        return f"{run_id}: FAILED: {summary['error']}"
    if status == "killed":
        return f"{run_id}: ended at once; its last checkpoint (if any) is kept"
    goal = (
        ", ".join(f"{p} goal at {e}" for p, e in summary["first_goal"].items())
        or "greedy never reached the goal"
    )
    return (
        f"{run_id}: {summary['seconds']:.1f} s, {summary['local_moves']:,} local moves, "
        f"tip cells {summary['tip_cells']}, {goal}"
    )


def error_text(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


def _pool_worker(conn: Any, out: str, name: str, options: tuple[int | None, str | None]) -> None:
    """A pool worker: runs the specs its pipe brings, one at a time, and sends back summaries.

    It ignores SIGINT (the sweep coordinates: a "stop" message asks the running run to save a
    checkpoint and stop) and takes SIGTERM, or the sweep's end of the pipe closing, as "stop".
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    checkpoint_every, tensorboard = options
    flag = [False]

    def on_term(signum: int, frame: Any) -> None:
        flag[0] = True

    signal.signal(signal.SIGTERM, on_term)

    def should_stop() -> bool:
        try:
            while not flag[0] and conn.poll():
                if conn.recv() in ("stop", None):
                    flag[0] = True
        except (EOFError, OSError):
            flag[0] = True  # the sweep is gone
        return flag[0]

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError, KeyboardInterrupt):
            return
        if not isinstance(msg, RunSpec):
            return
        try:
            summary = run_one(
                msg, out, name, checkpoint_every, should_stop=should_stop, tensorboard=tensorboard
            )
        except Exception as err:
            summary = {"run_id": msg.run_id, "status": "failed", "error": error_text(err)}
        try:
            conn.send(summary)
        except (OSError, ValueError):
            return
        if flag[0]:
            return


class _Worker:
    def __init__(self, ctx: Any, out: Path, name: str, options: Any) -> None:
        self.conn, child = ctx.Pipe(duplex=True)
        with _ignoring_signals():
            self.proc = ctx.Process(
                target=_pool_worker, args=(child, str(out), name, options), daemon=True
            )
            self.proc.start()
        child.close()
        self.spec: RunSpec | None = None

    def send(self, msg: Any) -> bool:
        try:
            self.conn.send(msg)
            return True
        except (OSError, ValueError):
            return False

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()


def run_on_pool(todo, out, name, lanes, options, finished, signals, say) -> bool:
    """Every run on ``lanes`` spawned worker processes, handed out one at a time; returns
    whether the workers were ended at once (a second signal)."""
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    context = mp.get_context("spawn")  # no forked numba or thread state
    queue = deque(todo)
    pool = [_Worker(context, out, name, options) for _ in range(min(lanes, len(todo)))]
    seen = 0
    stopping = killed = False
    try:
        while True:
            for w in pool:
                if w.spec is None and queue and not stopping:
                    spec = queue.popleft()
                    if w.send(spec):
                        w.spec = spec
                    else:
                        queue.appendleft(spec)
            busy = [w for w in pool if w.spec is not None]
            if not busy:
                if stopping or not queue:
                    break
                pool = [w for w in pool if w.proc.is_alive()] or [
                    _Worker(context, out, name, options)
                ]
                continue
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=0.1)
            for w in busy:
                assert w.spec is not None
                summary = None
                if w.conn in ready or w.proc.sentinel in ready:
                    try:
                        summary = w.conn.recv() if w.conn.poll() else None
                    except (EOFError, OSError):
                        summary = None
                    if summary is None and not w.proc.is_alive():
                        w.proc.join()
                        summary = {
                            "run_id": w.spec.run_id,
                            "status": "failed",
                            "error": f"its worker died (exit code {w.proc.exitcode})",
                        }
                if summary is not None:
                    w.spec = None
                    finished(summary)
            dead = [w for w in pool if w.spec is None and not w.proc.is_alive()]
            for w in dead:
                pool.remove(w)
                w.proc.join()
                w.conn.close()
                if queue and not stopping:
                    pool.append(_Worker(context, out, name, options))
            if signals.count > seen:
                if seen == 0:
                    stopping = True
                    running = [w for w in pool if w.spec is not None]
                    say(
                        f"interrupt: no new runs; asking {len(running)} running run(s) to save a "
                        "checkpoint and stop (again: end them at once)"
                    )
                    for w in running:
                        w.send("stop")
                if signals.count >= 2:
                    killed = True
                    for w in pool:
                        w.kill()
                    for w in pool:
                        if w.spec is not None:
                            finished({"run_id": w.spec.run_id, "status": "killed"})
                            w.spec = None
                    break
                seen = signals.count
    finally:
        for w in pool:
            w.send(None)
        deadline = time.monotonic() + 10
        for w in pool:
            w.proc.join(max(0.0, deadline - time.monotonic()))
            w.kill()
            w.proc.join()
            w.conn.close()
    return killed


def run_on_ray(todo, out, name, workers, address, options, finished, signals, say) -> bool:
    checkpoint_every, tensorboard = options
    try:
        import ray
    except ImportError:
        raise ConfigError("backend", "ray is not installed; pip install 'drrql[ray]'") from None
    scratch = ray_scratch_dir(out)
    scratch.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RAY_TMPDIR", str(scratch))
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address:
            kwargs["address"] = address
        else:
            kwargs["_temp_dir"] = str(scratch)
            if workers:
                kwargs["num_cpus"] = workers
        ray.init(**kwargs)
    signals.install()  # after ray.init, which may set its own handlers
    stop_file = str((out / STOP_NAME).resolve())
    killed = False
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        pending = {
            remote.remote(
                spec, str(out.resolve()), name, checkpoint_every, None, stop_file, tensorboard
            ): spec
            for spec in todo
        }
        seen = 0
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    summary = ray.get(ref)
                except Exception as err:
                    summary = {"run_id": spec.run_id, "status": "failed", "error": error_text(err)}
                finished(summary)
            if signals.count > seen:
                if seen == 0:
                    atomic_write(stop_file, "stop\n")
                    say(
                        f"interrupt: no new runs; asking {len(pending)} pending run(s) to save a "
                        "checkpoint and stop (again: end them at once)"
                    )
                if signals.count >= 2:
                    killed = True
                    for ref, spec in pending.items():
                        ray.cancel(ref, force=True)
                        finished({"run_id": spec.run_id, "status": "killed"})
                    break
                seen = signals.count
    finally:
        Path(stop_file).unlink(missing_ok=True)
        if started_here:
            ray.shutdown()
    return killed


def ray_scratch_dir(out: Path) -> Path:
    """Ray's scratch folder: ``OUT/ray-tmp``, unless that path is too long for the Unix sockets Ray
    puts under it (107 bytes in all), then a short folder in the system's temp named after OUT."""
    scratch = (out / "ray-tmp").resolve()
    if len(str(scratch)) <= 40:
        return scratch
    import hashlib
    import tempfile

    digest = hashlib.sha1(str(scratch).encode()).hexdigest()[:10]
    return Path(tempfile.gettempdir()) / f"drrql-ray-{digest}"
