"""Experiments executed on a local pool or on Ray: every run of an experiment file
(:mod:`drrql.experiment_file`) written into an output folder.

Output folder: ``experiment.json`` (the expanded runs), ``runs/<run_id>/`` (one run folder each,
written atomically by :func:`drrql.results.write_run`; its manifest records every file's size
and SHA-256), and while runs are in flight ``checkpoints/`` and ``live/<run_id>/evaluations.csv``
(each running run's evaluations so far, appended as they happen: :class:`drrql.results.LiveLog`;
removed once the run folder is written, which holds the same file). ``--out`` must be new, empty, or
this experiment's folder, and writable; one sweep at a time holds it (``.drrql-lock``).
Rerunning the same command skips finished runs, recomputes a run whose files fail their
manifest's checks (the damaged folder is moved to ``quarantine/``, and the line says why), and
resumes unfinished ones from their last checkpoint; the result files are identical to those of
an uninterrupted sweep (timings aside), on either backend.

Interrupts: the first SIGINT (Ctrl-C) or SIGTERM stops handing out runs and asks the running
ones to save a checkpoint and stop; :class:`drrql.errors.SweepInterruptedError` then says what
is kept. A second one ends the workers at once (the last checkpoints still resume correctly).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from .atomic import atomic_write, is_temp_of, writable_problem
from .errors import (
    ConfigError,
    SweepFailedError,
    SweepInterruptedError,
)
from .experiment_file import Experiment, RunSpec
from .learners import registry
from .sweep_workers import (
    DEFAULT_CHECKPOINT_EVERY,
    STOP_NAME,
    checkpoint_path,
    error_text,
    run_on_pool,
    run_on_ray,
    run_one,
    summary_line,
)
from .task import HoseTask, task_fields

#: Most parallel workers.
MAX_WORKERS = 1024
#: The estimate's range around the registry's measured cost per episode: runs with noise or on
#: a harder task take longer, short runs of a learner that soon reaches the goal shorter.
ESTIMATE_RANGE = (0.5, 3.0)
#: Seconds each run adds beyond training: evaluations, checkpoints, the result files (measured:
#: a Team-QL run of 5·10^5 episodes, 5.9 s wall for 2.7 s of training).
RUN_OVERHEAD_SECONDS = 3.0
LOCK_NAME = ".drrql-lock"


# --------------------------------------------------------------------------- running


class _Signals:
    """Counts SIGINT and SIGTERM while a sweep runs (only in the main thread). With
    ``raise_second`` (runs in this process), the second one raises KeyboardInterrupt."""

    def __init__(self, raise_second: bool) -> None:
        self.raise_second = raise_second
        self.count = 0
        self.first: int | None = None
        self._old: dict[int, Any] = {}

    def handle(self, signum: int, frame: Any) -> None:
        self.count += 1
        if self.first is None:
            self.first = signum
        if self.count >= 2 and self.raise_second:
            raise KeyboardInterrupt

    def install(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGINT, signal.SIGTERM):
            old = signal.signal(signum, self.handle)
            self._old.setdefault(signum, old)

    def restore(self) -> None:
        for signum, old in self._old.items():
            signal.signal(signum, old)
        self._old.clear()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    if seconds < 2 * 86400:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def _frozen(value: Any) -> Any:
    """Lists as tuples, recursively, so that an override compares equal to a task default."""
    return tuple(_frozen(v) for v in value) if isinstance(value, (list, tuple)) else value


def off_paper_task(run: RunSpec) -> bool:
    """Whether a run's overrides change the paper's task (a layout, the grid, the robots, the
    hose, noise, the caps or the rewards): its cost per episode was not measured."""
    default = HoseTask()
    return any(
        key in task_fields() and _frozen(value) != _frozen(getattr(default, key))
        for key, value in run.overrides.items()
    )


def estimate_text(runs: tuple[RunSpec, ...] | list[RunSpec], workers: int) -> str:
    """A rough time estimate for ``runs`` on ``workers`` workers: each run's episodes times its
    learner's measured cost per episode (``LearnerSpec.episode_seconds``) and
    :data:`RUN_OVERHEAD_SECONDS`, spread over the workers, within :data:`ESTIMATE_RANGE`. The
    costs were measured on the paper's task; runs on another task or under noise are counted and
    said to be slower, not guessed (measured before the kernel struct: 10^4 episodes of
    drrql-plus's ablations took 5.5–30 s on the paper's task, 67–169 s at slip 0.05 and 18–26 min
    on the 29×29 grid)."""
    episodes = sum(r.episodes for r in runs)
    seconds = sum(
        r.episodes * registry.get(r.learner).episode_seconds + RUN_OVERHEAD_SECONDS for r in runs
    )
    lanes = max(1, min(workers, len(runs)))
    lo, hi = (seconds * c / lanes for c in ESTIMATE_RANGE)
    text = (
        f"{episodes:,} training episodes; estimate {_duration(lo)} – {_duration(hi)} on "
        f"{lanes} worker(s) (each learner's time per episode on the paper's task here)"
    )
    other = sum(off_paper_task(r) for r in runs)
    if other:
        text += (
            f"; {other} of the {len(runs)} runs use another task or noise, where an episode can "
            "cost many times more: expect longer"
        )
    return text


def run_experiment(
    experiment: Experiment,
    out_dir: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    checkpoint_every: int | None = DEFAULT_CHECKPOINT_EVERY,
    progress: bool | None = None,
    echo: Any = print,
    tensorboard: str | Path | None = None,
) -> list[dict[str, Any]]:
    """Run every unfinished run of ``experiment`` into ``out_dir`` (see the module docstring).

    ``tensorboard``: a folder; each run's evaluations are also logged to ``<it>/<run_id>`` for
    TensorBoard (needs tensorboardX or torch: ``pip install 'drrql[tensorboard]'``).

    Returns the summaries of the runs done now. Raises :class:`drrql.errors.ConfigError` before
    any work for a bad argument or ``--out``, :class:`drrql.errors.SweepInterruptedError` after
    SIGINT / SIGTERM, and :class:`drrql.errors.SweepFailedError` when some runs failed (the
    others are kept).
    """
    if backend not in ("local", "ray"):
        raise ConfigError("backend", f"{backend!r} is not allowed; choose local or ray")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS
    ):
        raise ConfigError("workers", f"{workers!r} is not allowed; must be in 1 … {MAX_WORKERS}")
    if address is not None and backend != "ray":
        raise ConfigError("address", "is for a Ray cluster: use it with --backend ray")
    if checkpoint_every is not None and (
        isinstance(checkpoint_every, bool)
        or not isinstance(checkpoint_every, int)
        or checkpoint_every < 0
    ):
        raise ConfigError(
            "checkpoint_every", f"{checkpoint_every!r} is not allowed; must be an integer ≥ 0"
        )
    if not experiment.runs:
        raise ConfigError("experiment", f"{experiment.name} has no runs")
    board = None
    if tensorboard is not None:
        from .tblog import summary_writer_class

        try:
            summary_writer_class()
        except ImportError as err:
            raise ConfigError("tensorboard", str(err)) from None
        board = str(Path(tensorboard).resolve())
    out = Path(out_dir)
    text = experiment.to_json()
    _check_out(out, text)
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out):
        atomic_write(out / "experiment.json", text)
        (out / STOP_NAME).unlink(missing_ok=True)
        todo = _unfinished(experiment, out, echo)
        lanes = workers or os.cpu_count() or 1
        total = len(experiment.runs)
        echo(
            f"{experiment.name}: {total} runs, {total - len(todo)} already done, "
            f"{len(todo)} to go" + (f"; {estimate_text(todo, lanes)}" if todo else "")
        )
        summaries = _run_todo(
            experiment, out, todo, backend, workers, address, checkpoint_every, progress, echo,
            board,
        )  # fmt: skip
    return summaries


def _check_out(out: Path, text: str) -> None:
    """Refuse an ``--out`` that is not new, empty or this experiment's folder, or not writable."""
    if out.exists() and not out.is_dir():
        raise ConfigError("out", f"{out} exists and is not a folder")
    if out.is_dir():
        path = out / "experiment.json"
        if path.is_file():
            try:
                same = path.read_text(encoding="utf-8") == text
            except (OSError, UnicodeDecodeError):
                same = False
            if not same:
                raise ConfigError(
                    "out",
                    f"{out} holds another experiment (its experiment.json differs); "
                    "choose another --out",
                )
        elif any(p.name not in (LOCK_NAME, STOP_NAME) for p in out.iterdir()):
            raise ConfigError(
                "out",
                f"{out} is not empty and holds no experiment.json (not an experiment folder); "
                "choose a new or empty --out",
            )
    problem = writable_problem(out / "experiment.json")
    if problem:
        raise ConfigError("out", f"{out} cannot be written: {problem}")


@contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold ``OUT/.drrql-lock`` (an advisory lock, freed by the kernel when the process dies)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    path = out / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise ConfigError(
                "out",
                f"{out} is in use by another drrql experiment (pid {holder}); wait for it to "
                "end, or choose another --out",
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def _unfinished(experiment: Experiment, out: Path, echo: Any) -> list[RunSpec]:
    """The runs still to do: those without a run folder that passes its checks. A damaged or
    foreign run folder is moved to ``OUT/quarantine/`` and reported."""
    from .protocol import remove_checkpoint
    from .results import RunIntegrityError, verify_run

    todo = []
    for spec in experiment.runs:
        target = out / "runs" / spec.run_id
        if not target.exists():
            todo.append(spec)
            continue
        try:
            verify_run(
                target,
                {"config": spec.config().to_dict(), "seed": spec.seed, "run_id": spec.run_id},
            )
            remove_checkpoint(checkpoint_path(out, spec.run_id))  # left by a kill after the write
        except RunIntegrityError as err:
            if err.file == "manifest.json" and not (target / "manifest.json").exists():
                todo.append(spec)  # an empty or partial folder: nothing to keep
                continue
            moved = _quarantine(out, target)
            echo(f"{spec.run_id}: {err.file}: {err.problem}; recomputing it (moved to {moved})")
            todo.append(spec)
    return todo


def _quarantine(out: Path, target: Path) -> Path:
    folder = out / "quarantine"
    folder.mkdir(exist_ok=True)
    k = 1
    while (moved := folder / f"{target.name}.{k}").exists():
        k += 1
    os.replace(target, moved)
    return moved


def _run_todo(
    experiment: Experiment,
    out: Path,
    todo: list[RunSpec],
    backend: str,
    workers: int | None,
    address: str | None,
    checkpoint_every: int | None,
    progress: bool | None,
    echo: Any,
    tensorboard: str | None = None,
) -> list[dict[str, Any]]:
    total = len(experiment.runs)
    bar = _bar(total, total - len(todo), experiment.name, progress) if todo else None
    summaries: list[dict[str, Any]] = []

    def say(line: str) -> None:
        if bar is not None:
            bar.write(line)
        else:
            echo(line)

    def finished(summary: dict[str, Any]) -> None:
        summaries.append(summary)
        for note in summary.get("notes") or ():
            say(f"{summary['run_id']}: {note}")
        if summary.get("status") != "not started":
            say(summary_line(summary))
        if bar is not None and summary.get("status") == "done":
            bar.update(1)

    # the longest runs first, so the pool's tail is short
    todo = sorted(todo, key=lambda s: (-s.episodes, s.run_id))
    lanes = workers or os.cpu_count() or 1
    in_process = backend == "local" and (lanes == 1 or len(todo) == 1)
    signals = _Signals(raise_second=in_process)
    signals.install()
    killed = False
    try:
        if not todo:
            pass
        elif backend == "ray":
            killed = run_on_ray(
                todo,
                out,
                experiment.name,
                workers,
                address,
                (checkpoint_every, tensorboard),
                finished,
                signals,
                say,
            )
        elif in_process:
            killed = _run_here(
                todo, out, experiment.name, (checkpoint_every, tensorboard), finished, signals, say
            )
        else:
            killed = run_on_pool(
                todo, out, experiment.name, lanes, (checkpoint_every, tensorboard), finished,
                signals, say,
            )  # fmt: skip
    finally:
        signals.restore()
        if bar is not None:
            bar.close()
        if not (killed and backend == "ray"):
            _cleanup(out, experiment)
    failures = {s["run_id"]: s["error"] for s in summaries if s.get("status") == "failed"}
    if signals.first is not None:
        done = sum(1 for s in experiment.runs if (out / "runs" / s.run_id).is_dir())
        kept = sum(
            1
            for s in experiment.runs
            if not (out / "runs" / s.run_id).is_dir()
            and any(
                p.exists()
                for p in (
                    checkpoint_path(out, s.run_id),
                    checkpoint_path(out, s.run_id).with_name(f"{s.run_id}.prev.npz"),
                )
            )
        )
        raise SweepInterruptedError(signals.first, done, total, kept, str(out))
    if failures:
        raise SweepFailedError(failures)
    return summaries


def _run_here(todo, out, name, options, finished, signals, say) -> bool:
    """Every run in this process, one after the other; returns whether it was ended at once.
    ``options``: (checkpoint_every, tensorboard) of :func:`run_one`."""
    checkpoint_every, tensorboard = options
    asked = [False]

    def should_stop() -> bool:
        if signals.count and not asked[0]:
            asked[0] = True
            say("interrupt: no new runs; saving the running run's checkpoint (again: at once)")
        return signals.count > 0

    for spec in todo:
        if signals.count:
            break
        try:
            summary = run_one(
                spec, str(out), name, checkpoint_every, should_stop=should_stop,
                tensorboard=tensorboard,
            )  # fmt: skip
        except KeyboardInterrupt:
            finished({"run_id": spec.run_id, "status": "killed"})
            return True
        except Exception as err:
            summary = {"run_id": spec.run_id, "status": "failed", "error": error_text(err)}
        finished(summary)
    return False


def _cleanup(out: Path, experiment: Experiment) -> None:
    """Remove what this sweep's own writers may have left half-written: the temporary siblings
    of its run folders and checkpoints, the stop request, the live logs of finished runs, then
    ``checkpoints/`` and ``live/`` when empty. Nothing else is touched."""
    ids = [s.run_id for s in experiment.runs]
    runs = out / "runs"
    if runs.is_dir():
        for entry in runs.iterdir():
            if entry.name.startswith(".") and any(
                is_temp_of(entry.name, i) or _is_old_of(entry.name, i) for i in ids
            ):
                shutil.rmtree(entry, ignore_errors=True)
    checkpoints = out / "checkpoints"
    if checkpoints.is_dir():
        stems = [f"{i}.npz" for i in ids] + [f"{i}.prev.npz" for i in ids]
        for entry in checkpoints.iterdir():
            if entry.name.startswith(".") and any(is_temp_of(entry.name, s) for s in stems):
                entry.unlink(missing_ok=True)
        if not any(checkpoints.iterdir()):
            checkpoints.rmdir()
    live = out / "live"
    if live.is_dir():
        for i in ids:
            if (runs / i / "manifest.json").is_file() and (live / i).is_dir():
                (live / i / "evaluations.csv").unlink(missing_ok=True)
                for entry in (live / i).iterdir():
                    if is_temp_of(entry.name, "evaluations.csv"):
                        entry.unlink(missing_ok=True)
                with contextlib.suppress(OSError):
                    (live / i).rmdir()
        with contextlib.suppress(OSError):
            live.rmdir()
    (out / STOP_NAME).unlink(missing_ok=True)


def _is_old_of(name: str, run_id: str) -> bool:
    """Whether ``name`` is :func:`drrql.results.write_run`'s ``.<run_id>.old-<pid>``."""
    prefix = f".{run_id}.old-"
    return name.startswith(prefix) and name[len(prefix) :].isdigit()


def _bar(total: int, initial: int, name: str, enabled: bool | None) -> Any:
    import sys

    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"{name} runs", unit="run", dynamic_ncols=True)
